"""Soak: a long unpaced distributed run, every service watched as it goes.

    python benchmarks/soak.py [--steps 1000000] [--every 10000] [--chain-steps 100000] [--json] [--figure PNG]

Runs ``launch`` (the paper's INS model, fixed gains, 8 measurements in flight, every 1000th step
checked against the centralized filter's update from the contracted prior), and then a chain
(n = 100, K = 4, time-varying, every step checked along the centralized trajectory), and samples at
every ``--every`` steps, for each service (router, coordinator, source, subsystems): its resident
memory (VmRSS), its open file descriptors, its log's size, and the coordinator's latency
percentiles of the window just ended (its ``latency:`` lines, ``--latency-window``).

It passes when, for every service, memory and descriptors do not grow (the mean of the last tenth
of the samples at most 10 % above the second tenth's: the first tenth is the warm-up; a fall, a
service closing what its start opened, is no leak), the logs grow
by no more than ``LOG_BYTES_PER_WINDOW`` a window (the coordinator's progress lines, a couple a
second, for launch; nothing per step), the windows' p99 latency stable (the last tenth's median
within a factor ``P99_FACTOR`` of the second tenth's), and the run exact (the contracted estimate
equal to the centralized one to 1e-9 at every checked step).  Exit status 1 when it does not.

Why the INS run checks the step and not the whole trajectory: over a million steps two float64
computations of the same fixed-gain recursion (the contracted distributed one and the centralized
one) drift apart by their rounding, carried along the closed loop's slowest mode (|eigenvalue|
0.9999931 for the paper's gains, a time constant of 146,000 steps): the whole-trajectory
comparison reached 1.4e-9 relative after 1,000,000 steps (docs/reliability.md).  The check from
the contracted prior compares each checked step's arithmetic alone, which is what exactness means.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from odfdist.runtime.run.events import LatencyEvent, parse_event
from odfdist.runtime.run.launch import launch
from odfdist.runtime.run.processes import child_processes
from odfdist.runtime.run.spec import LaunchSpec, RunSpec

GROWTH = 0.10                   # last tenth at most 10 % above the second tenth
P99_FACTOR = 1.5                # the windows' p99 (and median) latency: last tenth's within this factor of the second tenth's
LOG_BYTES_PER_WINDOW = 8192     # progress lines only: about 60 bytes, twice a second
EXACT = 1e-9


def service_name(cmdline: str) -> str | None:
    """The odfdist service a child process runs (router, coordinator, source, subsystem-i)."""
    parts = cmdline.split()
    if "odfdist" not in cmdline:
        return None
    for name in ("router", "coordinator", "source"):
        if name in parts:
            return name
    if "subsystem" in parts and "--index" in parts:
        return f"subsystem-{parts[parts.index('--index') + 1]}"
    return None


def proc_sample(pid: int) -> tuple[float | None, int | None]:
    """(VmRSS MB, open descriptors) of a process, None where it is gone."""
    try:
        rss = next(int(line.split()[1]) / 1024 for line in Path(f"/proc/{pid}/status").read_text().splitlines()
                   if line.startswith("VmRSS:"))
        fds = len(os.listdir(f"/proc/{pid}/fd"))
    except (OSError, StopIteration):
        return None, None
    return rss, fds


class Watcher:
    """launch's on_step: a sample of every service at the run's first progress line and each time the
    run passes a multiple of ``every`` (the services are gone by its last step).  A sample needs a
    progress line, at most every 0.5 s, so a run faster than ``every`` steps a half second is
    sampled less often than every ``every`` steps."""

    def __init__(self, log_dir: Path, every: int) -> None:
        self.log_dir, self.every = log_dir, every
        self.next = 0
        self.samples: list[dict] = []

    def __call__(self, step: int, steps: int) -> None:
        if step < self.next:
            return
        self.next = (step // self.every + 1) * self.every
        services = {}
        for pid, cmd in child_processes(os.getpid()).items():
            name = service_name(cmd)
            if name is None:
                continue
            rss, fds = proc_sample(pid)
            log = self.log_dir / f"{name}.log"
            services[name] = {"rss_mb": rss, "fds": fds, "log_bytes": log.stat().st_size if log.exists() else 0}
        self.samples.append({"step": step, "t": time.monotonic(), "services": services})


def latency_windows(log_dir: Path) -> list[dict]:
    out = []
    for line in (log_dir / "coordinator.log").read_text(errors="replace").splitlines():
        event = parse_event(line)
        if isinstance(event, LatencyEvent) and event.p99_ms is not None:
            out.append({"step": event.last, "median_ms": event.median_ms, "p99_ms": event.p99_ms,
                        "max_ms": event.max_ms})
    return out


def tenths(values: list[float]) -> tuple[float, float]:
    """(mean of the second tenth, mean of the last tenth) of a series of at least 10."""
    n = len(values)
    size = max(1, n // 10)
    second, last = values[size:2 * size], values[n - size:]
    return statistics.fmean(second), statistics.fmean(last)


def verdict(samples: list[dict], windows: list[dict], report: dict) -> dict:
    """What was held: per service memory, descriptors and log growth; p99 stability; exactness."""
    checks = {}
    names = sorted({name for s in samples for name in s["services"]})
    for name in names:
        series = [s["services"][name] for s in samples if name in s["services"] and s["services"][name]["rss_mb"]]
        if len(series) < 10:
            checks[name] = {"ok": False, "why": f"{len(series)} samples (at least 10 needed)"}
            continue
        rss2, rss10 = tenths([v["rss_mb"] for v in series])
        fd2, fd10 = tenths([float(v["fds"]) for v in series])
        logs = [v["log_bytes"] for v in series]
        growth = max(b - a for a, b in zip(logs, logs[1:])) if len(logs) > 1 else 0
        ok = rss10 - rss2 <= GROWTH * rss2 and fd10 - fd2 <= GROWTH * max(fd2, 1.0) and \
            growth <= LOG_BYTES_PER_WINDOW
        checks[name] = {"ok": ok, "rss_mb_second_tenth": rss2, "rss_mb_last_tenth": rss10, "fds_second_tenth": fd2,
                        "fds_last_tenth": fd10, "log_bytes_end": logs[-1], "log_growth_max_per_window": growth}
    for check, key in (("median_latency", "median_ms"), ("p99_latency", "p99_ms")):
        series = [w[key] for w in windows]
        if len(series) >= 10:
            second, last = tenths(series)
            checks[check] = {"ok": last <= P99_FACTOR * second, "second_tenth_ms": second, "last_tenth_ms": last,
                             "windows": len(series)}
        else:
            checks[check] = {"ok": False, "why": f"{len(series)} latency windows (at least 10 needed)"}
    rel = report.get("max_rel_diff")
    every = report["check"]["every"]
    wanted = report["steps"] if every == "every" else -(-report["steps"] // int(every))
    checks["exact"] = {"ok": rel is not None and rel <= EXACT and report["check"]["steps_checked"] >= wanted,
                       "max_rel_diff": rel, "steps_checked": report["check"]["steps_checked"]}
    checks["complete"] = {"ok": report["steps"] == report["steps_planned"], "steps": report["steps"]}
    return {"ok": all(c["ok"] for c in checks.values()), "checks": checks}


def soak(run: RunSpec, steps: int, every: int, label: str) -> dict:
    """One watched run of ``steps`` steps; its samples, latency windows, verdict (a run that fails
    keeps its logs and says why)."""
    import shutil

    from odfdist.runtime.run.launch import LaunchError

    tmp = Path(tempfile.mkdtemp(prefix="odfdist-soak-"))
    log_dir = tmp / "logs"
    watcher = Watcher(log_dir, every)
    t0 = time.perf_counter()
    try:
        report = launch(LaunchSpec(run=run, log_dir=str(log_dir), window=8, timeout_s=7 * 24 * 3600.0),
                        on_step=watcher)
    except LaunchError as exc:
        return {"label": label, "steps": steps, "every": every, "wall_s": time.perf_counter() - t0,
                "steps_per_s": None, "samples": watcher.samples, "latency_windows": [],
                "verdict": {"ok": False, "checks": {"run": {"ok": False, "why": str(exc).splitlines()[0]}}},
                "logs": str(log_dir)}
    wall = time.perf_counter() - t0
    windows = latency_windows(log_dir)
    shutil.rmtree(tmp, ignore_errors=True)
    return {"label": label, "steps": steps, "every": every, "wall_s": wall, "steps_per_s": steps / wall,
            "samples": watcher.samples, "latency_windows": windows, "verdict": verdict(watcher.samples, windows, report),
            "latency_ms": report["latency_ms"], "max_rel_diff": report["max_rel_diff"],
            "check": report["check"]["kind"]}


def table(result: dict) -> str:
    rate = f"{result['steps_per_s']:.0f} steps/s" if result["steps_per_s"] else "did not complete"
    lines = [f"{result['label']}: {result['steps']} steps in {result['wall_s']:.0f} s ({rate}), "
             f"sampled every {result['every']} steps: {'PASS' if result['verdict']['ok'] else 'FAIL'}"]
    for name, c in result["verdict"]["checks"].items():
        if "why" in c:
            lines.append(f"  {name:<14} {'ok' if c['ok'] else 'FAIL'}: {c['why']}")
        elif name in ("median_latency", "p99_latency"):
            lines.append(f"  {name:<14} {'ok' if c['ok'] else 'FAIL'}: second tenth {c['second_tenth_ms']:.3f} ms, "
                         f"last tenth {c['last_tenth_ms']:.3f} ms ({c['windows']} windows)")
        elif name == "exact":
            lines.append(f"  {name:<14} {'ok' if c['ok'] else 'FAIL'}: max rel diff {c['max_rel_diff']:.3g} over "
                         f"{c['steps_checked']} checked steps")
        elif name == "complete":
            lines.append(f"  {name:<14} {'ok' if c['ok'] else 'FAIL'}: {c['steps']} steps")
        else:
            lines.append(f"  {name:<14} {'ok' if c['ok'] else 'FAIL'}: resident {c['rss_mb_second_tenth']:.1f} -> "
                         f"{c['rss_mb_last_tenth']:.1f} MB, descriptors {c['fds_second_tenth']:.0f} -> "
                         f"{c['fds_last_tenth']:.0f}, log {c['log_bytes_end']} bytes (at most "
                         f"{c['log_growth_max_per_window']} a window)")
    return "\n".join(lines)


def figure(results: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 2, figsize=(11, 3.6 * len(results)), squeeze=False)
    for row, result in zip(axes, results):
        for name in sorted({n for s in result["samples"] for n in s["services"]}):
            xs = [s["step"] for s in result["samples"] if name in s["services"] and s["services"][name]["rss_mb"]]
            ys = [s["services"][name]["rss_mb"] for s in result["samples"]
                  if name in s["services"] and s["services"][name]["rss_mb"]]
            row[0].plot(xs, ys, label=name, lw=1)
        row[0].set_ylabel("resident memory (MB)")
        row[0].set_title(f"{result['label']}: every service's VmRSS", fontsize=9)
        row[0].legend(fontsize=7, ncol=2)
        w = result["latency_windows"]
        row[1].plot([x["step"] for x in w], [x["p99_ms"] for x in w], label="p99", lw=1)
        row[1].plot([x["step"] for x in w], [x["median_ms"] for x in w], label="median", lw=1)
        row[1].set_ylabel("latency per window (ms)")
        row[1].set_title(f"{result['label']}: step latency, each window of {result['every']} steps", fontsize=9)
        row[1].legend(fontsize=7)
        for ax in row:
            ax.set_xlabel("step")
            ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=1_000_000, help="the INS run's steps")
    parser.add_argument("--chain-steps", type=int, default=100_000, help="the chain run's steps (0: none)")
    parser.add_argument("--every", type=int, default=10_000, help="sample every this many steps")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--figure", default=None, help="write the memory and p99 figure here (PNG)")
    args = parser.parse_args()
    rate = 10.0
    runs = [(RunSpec(scenario="paper", duration_s=args.steps / rate, rate_hz=rate, mode="fixed",
                     latency_window=args.every, check_every=1000), args.steps,
             "INS model (paper), fixed gains, K = 2")]
    if args.chain_steps:
        runs.append((RunSpec(system="chain:n=100,k=4", duration_s=args.chain_steps / rate, rate_hz=rate,
                             mode="time-varying", latency_window=args.every), args.chain_steps,
                     "chain n = 100, K = 4, time-varying"))
    results = [soak(run, steps, args.every, label) for run, steps, label in runs]
    if args.figure:
        figure(results, args.figure)
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print("\n\n".join(table(r) for r in results))
    return 0 if all(r["verdict"]["ok"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
