from swarmdock.tools.cli import run

run()
