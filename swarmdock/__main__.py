import sys

from swarmdock.cli import main

sys.exit(main())
