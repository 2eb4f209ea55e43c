"""The ``odfdist`` command line.

Each command prints a readable table by default and a JSON object with ``--json``.  A bad
argument or input file exits with status 2 and one line naming the option or field and the
value; a run that fails exits with status 1 and says why; nothing else is expected to
escape (anything that does is a bug, and keeps its traceback).

The commands live by concern: :mod:`.align`, :mod:`.noise`, :mod:`.imusim`, :mod:`.analysis` (analyze, sweep,
gains, claims),
:mod:`.simulate`, :mod:`.distributed` (launch, the services, make-certs), :mod:`.bench`.
"""

from __future__ import annotations

import argparse
import os
import sys
from importlib import metadata
from typing import Sequence

from ..errors import InputError, OdfdistError
from . import align, analysis, bench, distributed, imusim, noise, simulate
from .common import UsageError
from .flags import as_flags

__all__ = ["main", "build_parser", "UsageError"]


def version() -> str:
    try:
        return metadata.version("odfdist")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="odfdist", description="The Overlapping Decomposed Filter (Park and Lee) for INS initial alignment: "
                                    "exact analysis, gains, simulation, and a distributed runtime over Zenoh.")
    parser.add_argument("--version", action="version", version=f"odfdist {version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    align.add_commands(sub)
    noise.add_commands(sub)
    imusim.add_commands(sub)
    analysis.add_commands(sub)
    simulate.add_commands(sub)
    distributed.add_commands(sub)
    bench.add_commands(sub)
    return parser


def _quiet_stdout() -> None:
    """After a closed pipe (``odfdist ... --json | head``): no second error when Python flushes at exit."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except InputError as exc:
        print(f"odfdist {args.command}: error: {as_flags(str(exc))}", file=sys.stderr)
        return 2
    except OdfdistError as exc:
        print(f"odfdist {args.command}: error: {as_flags(str(exc))}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        _quiet_stdout()
        return 0
    except KeyboardInterrupt:
        print(f"odfdist {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
