import sys

from swarmdock.services.motion.main import entry

sys.exit(entry(sys.argv[1:]))
