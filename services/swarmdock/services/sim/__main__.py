import sys

from swarmdock.services.sim.main import entry

sys.exit(entry(sys.argv[1:]))
