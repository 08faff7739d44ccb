import sys

from swarmdock.swarm.broker.main import entry

sys.exit(entry(sys.argv[1:]))
