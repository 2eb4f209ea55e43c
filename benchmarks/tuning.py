"""Benchmark: what each process setting of runtime/services/tuning.py buys the parallel ODF gain synthesis.

    python benchmarks/tuning.py [--n 800] [--subsystems 8] [--rounds 7] [--json]

Two pools of gain workers run side by side, plain (``--tuning off``, not pinned) and tuned
(heap, SCHED_BATCH, one CPU each); the chain of n states with K overlapping subsystems is
solved end to end (as ``odfdist bench``'s ODF parallel) under four settings, which take turns
in every round (each run after two untimed ones), so that all see the machine alike:

1. plain workers; each W~_i = G~_i Q G~_i^T formed while the requests go out, with this
   process's default BLAS threads (the first version of the bench did this);
2. plain workers; the requests formed before the clock starts;
3. as 2, and this process limited to one BLAS thread (no spinning BLAS threads);
4. as 3, with the tuned workers.

Prints the median end-to-end time of each and its ratio to setting 1.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import tempfile
from pathlib import Path

from odfdist.bench.synthesis import SubsystemRequest, WorkerPool, chain_case, warmed
from odfdist.runtime.services.tuning import blas_threads


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=800)
    ap.add_argument("--subsystems", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    dec = chain_case(args.n, args.subsystems).decompositions["odf"]
    systems = [dec.subsystem_model(i) for i in range(len(dec.subsystems))]  # W~_i formed while sending
    requests = [SubsystemRequest.of(m) for m in systems]                    # W~_i formed already
    log_dir = Path(tempfile.mkdtemp(prefix="odfdist-tuning-"))
    (log_dir / "plain").mkdir()
    (log_dir / "tuned").mkdir()
    plain = WorkerPool(args.subsystems, log_dir / "plain", tuned=False)
    try:
        tuned = WorkerPool(args.subsystems, log_dir / "tuned", tuned=True)
        try:
            settings = [
                ("plain workers, W formed while sending, default BLAS threads here", plain, systems, None),
                ("plain workers, requests formed before the clock", plain, requests, None),
                ("  and one BLAS thread in this process", plain, requests, 1),
                ("  and tuned workers (heap, SCHED_BATCH, pinned)", tuned, requests, 1),
            ]
            times: dict[str, list[float]] = {name: [] for name, *_ in settings}
            for _ in range(args.rounds):
                for name, pool, models, threads in settings:
                    with blas_threads(threads) if threads else contextlib.nullcontext():
                        times[name].append(warmed(lambda: pool.solve_parallel(dec, models))[0])
        finally:
            tuned.close()
    finally:
        plain.close()
    base = statistics.median(times[settings[0][0]])
    rows = [{"setting": name, "median_s": statistics.median(t), "min_s": min(t), "max_s": max(t),
             "ratio_to_first": statistics.median(t) / base} for name, t in times.items()]
    if args.json:
        print(json.dumps({"n": args.n, "k": args.subsystems, "rounds": args.rounds, "rows": rows}, indent=2))
        return
    print(f"ODF parallel gain synthesis, end to end, n = {args.n}, K = {args.subsystems}, medians of {args.rounds}")
    for r in rows:
        print(f"  {r['setting']:<66} {r['median_s'] * 1e3:7.1f} ms  ({r['ratio_to_first']:.2f})")


if __name__ == "__main__":
    main()
