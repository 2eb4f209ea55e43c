"""Benchmark: per-step latency and traffic of the distributed ODF on loopback.

    python benchmarks/latency.py [--duration-s 600] [--repeats 3] [--window 1] [--json]

For each combination of filter mode (fixed, time-varying) and Zenoh mode (peer: the
services connect directly after the router introduces them; client: everything through
the router), runs ``odfdist launch`` on the paper scenario with two subsystems, as fast
as the filters go, and reports the median and 99th-percentile latency from the source
publishing z_k to the coordinator holding the contracted estimate x^_(k+1), with messages
and bytes per step and the steps per second.  ``--window 1`` (the default here) runs lock-step
(the source sends z_(k+1) when step k is acknowledged), so the latency is one step's own;
``--window 8`` (launch's default) lets measurements run ahead, for throughput, and the
latency then includes the wait in the queue.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys


def run_once(duration_s: float, mode: str, zenoh_mode: str, subsystems: int, window: int) -> dict:
    proc = subprocess.run([sys.executable, "-m", "odfdist", "launch", "--duration-s", str(duration_s),
                           "--mode", mode, "--zenoh-mode", zenoh_mode, "--subsystems", str(subsystems), "--json",
                           "--window", str(window)],
                          capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        raise SystemExit(f"launch failed: {proc.stderr}")
    return json.loads(proc.stdout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=600)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--subsystems", type=int, default=2)
    ap.add_argument("--window", type=int, default=1,
                    help="measurements in flight (1: lock-step, the per-step latency; 8: launch's default, throughput)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    for mode in ("fixed", "time-varying"):
        for zenoh_mode in ("peer", "client"):
            reports = [run_once(args.duration_s, mode, zenoh_mode, args.subsystems, args.window)
                       for _ in range(args.repeats)]
            med = [r["latency_ms"]["median"] for r in reports]
            p99 = [r["latency_ms"]["p99"] for r in reports]
            rows.append({
                "mode": mode, "zenoh_mode": zenoh_mode, "steps": reports[0]["steps"],
                "median_ms": {"min": min(med), "median": statistics.median(med), "max": max(med)},
                "p99_ms": {"min": min(p99), "median": statistics.median(p99), "max": max(p99)},
                "messages_per_step": reports[0]["messages_per_step"], "bytes_per_step": reports[0]["bytes_per_step"],
                "max_rel_diff": max(r["max_rel_diff"] for r in reports),
                "steps_per_s": statistics.median(r["steps"] / r["wall_s"] for r in reports),
            })
    if args.json:
        print(json.dumps({"subsystems": args.subsystems, "repeats": args.repeats, "rows": rows}, indent=2))
        return
    print(f"{args.subsystems} subsystems, {rows[0]['steps']} steps, {args.repeats} runs each "
          "(latency: min / median / max over runs of each run's median)")
    print(f"{'mode':<14}{'zenoh':<8}{'median ms':>24}{'p99 ms (median)':>17}{'msg/step':>10}{'B/step':>9}"
          f"{'steps/s':>9}{'max rel diff':>14}")
    for r in rows:
        m = r["median_ms"]
        print(f"{r['mode']:<14}{r['zenoh_mode']:<8}{m['min']:>8.3f}{m['median']:>8.3f}{m['max']:>8.3f}"
              f"{r['p99_ms']['median']:>17.3f}{r['messages_per_step']:>10.1f}{r['bytes_per_step']:>9.0f}"
              f"{r['steps_per_s']:>9.0f}{r['max_rel_diff']:>14.2e}")


if __name__ == "__main__":
    main()
