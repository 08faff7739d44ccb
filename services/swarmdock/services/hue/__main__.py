import sys

from swarmdock.services.hue.main import entry

sys.exit(entry(sys.argv[1:]))
