import sys

from swarmdock.services.camera.main import entry

sys.exit(entry(sys.argv[1:]))
