import sys

from swarmdock.services.charger.main import entry

sys.exit(entry(sys.argv[1:]))
