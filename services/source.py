"""Entry point of the odfdist source service: `python -m odfdist_services.source --help`."""

import sys

from odfdist.cli import main

if __name__ == "__main__":
    sys.exit(main(["source", *sys.argv[1:]]))
