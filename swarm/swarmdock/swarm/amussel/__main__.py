import sys

from swarmdock.swarm.amussel.main import entry

sys.exit(entry(sys.argv[1:]))
