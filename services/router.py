"""Entry point of the odfdist router service: `python -m odfdist_services.router --help`."""

import sys

from odfdist.cli import main

if __name__ == "__main__":
    sys.exit(main(["router", *sys.argv[1:]]))
