import sys

from swarmdock.services.fusion.main import entry

sys.exit(entry(sys.argv[1:]))
