import sys

from swarmdock.tools.cli import main

sys.exit(main())
