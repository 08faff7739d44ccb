import sys

from swarmdock.services.docking.main import entry

sys.exit(entry(sys.argv[1:]))
