import sys

from swarmdock.services.align.main import entry

sys.exit(entry(sys.argv[1:]))
