"""Benchmark: the paper-scenario Monte Carlo of all filters (issue target: under 20 s on 2 cores).

    python benchmarks/montecarlo.py [--duration-s 900] [--rate-hz 10] [--runs 200] [--repeats 3]

Prints the wall time of run_monte_carlo (filter preparation + the vectorized run loop)
and of the figures, as minimum / median / maximum over repeats, and JSON with --json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from odfdist.model import load_scenario
from odfdist.model.setup import prepare
from odfdist.simulation.figures import nees_figure, paper_figures, rms_figure
from odfdist.simulation.montecarlo import build_filters, run_monte_carlo


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=900)
    ap.add_argument("--rate-hz", type=float, default=10)
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    scenario = load_scenario("paper")
    times = {"prepare_filters_s": [], "monte_carlo_s": [], "figures_s": []}
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        build_filters(prepare(scenario, args.duration_s, args.rate_hz, args.runs))
        times["prepare_filters_s"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        result = run_monte_carlo(scenario, args.duration_s, args.rate_hz, args.runs, seed=1)
        times["monte_carlo_s"].append(time.perf_counter() - t0)
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            paper_figures(result, Path(d)), rms_figure(result, Path(d)), nees_figure(result, Path(d))
            times["figures_s"].append(time.perf_counter() - t0)
    stats = {k: {"min": min(v), "median": statistics.median(v), "max": max(v)} for k, v in times.items()}
    out = {"duration_s": args.duration_s, "rate_hz": args.rate_hz, "runs": args.runs,
           "steps": int(args.duration_s * args.rate_hz), "filters": len(result.rms), **stats}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"{out['runs']} runs x {out['steps']} steps x {out['filters']} filters, {args.repeats} repeats")
    for k, v in stats.items():
        print(f"  {k:<20} min {v['min']:6.2f}  median {v['median']:6.2f}  max {v['max']:6.2f}")
    print("(monte_carlo_s includes prepare_filters_s)")


if __name__ == "__main__":
    main()
