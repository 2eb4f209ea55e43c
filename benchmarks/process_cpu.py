"""Benchmark: where a distributed run's CPU goes, service by service, while it steps.

    python benchmarks/process_cpu.py [--json] -- LAUNCH OPTIONS...
    python benchmarks/process_cpu.py -- --imu imu.csv --lat-deg 45 --lon-deg 10 --height-m 100

Runs ``odfdist launch --json`` with the options after ``--`` and samples every one of its
processes' CPU time (user + system, /proc/<pid>/stat) every 0.25 s.  The stepping part is
taken as the longest stretch of seconds in which the subsystems together use more than a
tenth of a core, cut to the run's own wall time (after it the subsystems time their arithmetic and the
coordinator checks the run), less its first and last second; where the report says when its stepping
began (``stepping_began_unix_s``), exactly its stepping less a second at either end; over it, each service's CPU in
cores and in milliseconds per step (at the run's steps per second), and the sum beside the
machine's cores: where the sum is near the cores, the run is bound by the CPU its messages
and steps cost, not by the trips in a row.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

INTERVAL_S = 0.25


def service_name(cmdline: str) -> str | None:
    """``coordinator``, ``source``, ``subsystem-<i>``, ``router`` or ``launch`` for an odfdist process."""
    words = cmdline.split()
    if "odfdist" not in cmdline or "process_cpu" in cmdline:
        return None
    for w in words:
        if w in ("coordinator", "source", "router", "launch"):
            return w
        if w == "subsystem":
            index = words[words.index("--index") + 1] if "--index" in words else "?"
            return f"subsystem-{index}"
    return None


ZENOH_THREAD = re.compile(r"^(rx|tx|app|net|acc)-\d+$")   # Zenoh's runtimes' threads (network, timers)


def cpu_s(stat: Path, ticks: int) -> float:
    """user + system CPU, s, of a /proc stat file (a process's or a thread's)."""
    fields = stat.read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / ticks


def thread_groups(entry: Path, ticks: int) -> dict[str, float]:
    """A process's CPU, s, by thread: ``main`` (the service's own loop), ``zenoh`` (Zenoh's runtimes'
    threads: the network), ``other`` (chiefly the Python threads zenoh-python runs each subscriber's
    callback on: the tag check and the decoding)."""
    out = {"main": 0.0, "zenoh": 0.0, "other": 0.0}
    for task in (entry / "task").iterdir():
        try:
            comm = (task / "comm").read_text().strip()
            group = "main" if task.name == entry.name else "zenoh" if ZENOH_THREAD.match(comm) else "other"
            out[group] += cpu_s(task / "stat", ticks)
        except (OSError, IndexError, ValueError):
            continue
    return out


def sample(stop: threading.Event, series: dict, names: dict, threads: dict) -> None:
    ticks = os.sysconf("SC_CLK_TCK")
    while not stop.wait(INTERVAL_S):
        now = time.time()   # the report's stepping_began_unix_s is on this clock
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                # read every time: a child seen between its fork and its exec still shows launch's command
                name = service_name((entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"))
                if name is None:
                    continue
                total = cpu_s(entry / "stat", ticks)
                groups = thread_groups(entry, ticks)
            except (OSError, IndexError, ValueError):
                continue
            names[entry.name] = name
            series[entry.name].append((now, total))
            for group, value in groups.items():
                threads[entry.name, group].append((now, value))


def cores_used(points: list, t0: float, t1: float) -> float:
    inside = [(t, c) for t, c in points if t0 <= t <= t1]
    if len(inside) < 2:
        return 0.0
    return (inside[-1][1] - inside[0][1]) / (inside[-1][0] - inside[0][0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("launch", nargs=argparse.REMAINDER, help="-- then launch's options")
    args = ap.parse_args()
    options = args.launch[1:] if args.launch[:1] == ["--"] else args.launch
    series: dict[str, list] = defaultdict(list)
    threads: dict[tuple[str, str], list] = defaultdict(list)
    names: dict[str, str] = {}
    stop = threading.Event()
    sampler = threading.Thread(target=sample, args=(stop, series, names, threads), daemon=True)
    sampler.start()
    try:
        proc = subprocess.run([sys.executable, "-m", "odfdist", "launch", "--json", *options], capture_output=True,
                              text=True, timeout=1800)
    finally:
        stop.set()
        sampler.join()
    if proc.returncode != 0:
        raise SystemExit(f"launch failed: {proc.stderr.strip()[-2000:]}")
    report = json.loads(proc.stdout)
    steps_per_s = report["steps"] / report["wall_s"]
    subsystems = [p for p, n in names.items() if n.startswith("subsystem-")]
    start = min(t for p in series for t, _ in series[p])
    end = max(t for p in series for t, _ in series[p])
    busy = [sum(cores_used(series[p], t, t + 1.0) for p in subsystems) > 0.1
            for t in (start + i for i in range(int(end - start) + 1))]
    first, length, i = 0, 0, 0
    while i < len(busy):   # the longest stretch of busy seconds (set-up is a shorter one before it)
        j = i
        while j < len(busy) and busy[j]:
            j += 1
        if j - i > length:
            first, length = i, j - i
        i = j + 1
    if length < 3:
        raise SystemExit("the run stepped for under 3 s: too short to measure (a longer log or --duration-s)")
    # the stepping is the stretch's first wall_s: after it the subsystems time their own step arithmetic
    # and the coordinator checks the run, both busy but no longer stepping
    t0, t1 = start + first + 1.0, min(start + first + length, start + first + report["wall_s"]) - 1.0
    began = report.get("stepping_began_unix_s")   # a report that says when its stepping began (02cab69's: not)
    if isinstance(began, (int, float)):
        t0, t1 = began + 1.0, began + report["wall_s"] - 1.0
    if t1 - t0 < 1.0:
        raise SystemExit("the run stepped for under 3 s: too short to measure (a longer log or --duration-s)")
    rows = sorted(((names[p], cores_used(series[p], t0, t1),
                    {g: 1e3 * cores_used(threads[p, g], t0, t1) / steps_per_s for g in ("main", "zenoh", "other")})
                   for p in series), key=lambda r: r[0])
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    out = {"steps_per_s": steps_per_s, "window_s": t1 - t0, "cores": cores,
           "services": {name: {"cores": c, "ms_per_step": 1e3 * c / steps_per_s, "threads_ms_per_step": by}
                        for name, c, by in rows},
           "total_cores": sum(c for _, c, _ in rows)}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"{steps_per_s:.1f} steps per second; CPU over {t1 - t0:.1f} s of stepping, {cores} cores "
          "(ms a step: all threads, then the main loop, Zenoh's network threads, the rest: chiefly the callbacks)")
    for name, c, by in rows:
        print(f"  {name:<14} {c:5.2f} cores  {1e3 * c / steps_per_s:6.3f} ms a step   main {by['main']:.3f}  "
              f"zenoh {by['zenoh']:.3f}  other {by['other']:.3f}")
    print(f"  {'all':<14} {out['total_cores']:5.2f} cores  {1e3 * out['total_cores'] / steps_per_s:6.3f} ms a step")


if __name__ == "__main__":
    main()
