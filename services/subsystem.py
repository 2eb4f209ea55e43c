"""Entry point of the odfdist subsystem service: `python -m odfdist_services.subsystem --help`."""

import sys

from odfdist.cli import main

if __name__ == "__main__":
    sys.exit(main(["subsystem", *sys.argv[1:]]))
