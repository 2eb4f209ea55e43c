"""Entry point of the odfdist coordinator service: `python -m odfdist_services.coordinator --help`."""

import sys

from odfdist.cli import main

if __name__ == "__main__":
    sys.exit(main(["coordinator", *sys.argv[1:]]))
