"""Benchmark: the large-ARE methods side by side (doubling, sign function, Schur), one BLAS thread.

    OPENBLAS_NUM_THREADS=1 python benchmarks/are_methods.py [--sizes 48,104,200,400,800] [--rounds 5] [--json]

For the oscillator chain of each size (``--system chain:n=N``'s model, scaled as a run solves
it), ``solve_filter_are`` with each method, the methods taking turns in every round so that the
machine's drift falls on all alike; prints the minimum and median milliseconds of each and the
largest difference of the doubling's P from the Schur method's (relative; the sign function's
where Schur does not run).
Schur runs up to 400 states (at 800 it takes tens of seconds).  104 states is the size of a
subsystem of ``chain:n=800,k=8``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from odfdist.filters import riccati
from odfdist.model.general import chain_system

SCHUR_UP_TO_N = 400


def sizes(text: str) -> list[int]:
    """--sizes: positive integers, comma-separated."""
    try:
        values = [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of integers") from None
    if not values or min(values) < 2:
        raise argparse.ArgumentTypeError(f"{text!r}: every size must be at least 2 (a chain of oscillators)")
    return values


def rounds(text: str) -> int:
    """--rounds: 1 to 100."""
    if not text.isdigit() or not 1 <= int(text) <= 100:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number from 1 to 100")
    return int(text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=sizes, default=[48, 104, 200, 400, 800], help="chain sizes, comma-separated")
    ap.add_argument("--rounds", type=rounds, default=5, help="rounds of every method (1 to 100)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    for n in args.sizes:
        s = chain_system(f"chain:n={n},k=8").system().scaled()
        methods = ["doubling", "sign"] + (["hamiltonian"] if n <= SCHUR_UP_TO_N else [])
        times: dict[str, list[float]] = {m: [] for m in methods}
        P = {m: riccati.solve_filter_are(s.A, s.W, s.C, s.R, s.state_scale, method=m).P for m in methods}
        for _ in range(args.rounds):
            for m in methods:
                t0 = time.perf_counter()
                riccati.solve_filter_are(s.A, s.W, s.C, s.R, s.state_scale, method=m)
                times[m].append(1e3 * (time.perf_counter() - t0))
        ref = P["hamiltonian"] if "hamiltonian" in P else P["sign"]
        rows.append({"n": n, **{f"{m}_ms": {"min": min(t), "median": statistics.median(t)} for m, t in times.items()},
                     "doubling_vs_reference": float(np.abs(P["doubling"] - ref).max() / np.abs(ref).max()),
                     "reference": "hamiltonian" if "hamiltonian" in P else "sign"})
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"{'n':>4} {'doubling min/median ms':>24} {'sign min/median ms':>22} {'Schur min/median ms':>22}"
          f" {'doubling vs ref':>16}")
    for r in rows:
        cells = [f"{r[k]['min']:>10.2f} /{r[k]['median']:>9.2f}" if k in r else f"{'-':>20}"
                 for k in ("doubling_ms", "sign_ms", "hamiltonian_ms")]
        print(f"{r['n']:>4} {cells[0]:>24} {cells[1]:>22} {cells[2]:>22} {r['doubling_vs_reference']:>9.1e} "
              f"({r['reference']})")


if __name__ == "__main__":
    main()
