import sys

from swarmdock.services.nn.main import entry

sys.exit(entry(sys.argv[1:]))
