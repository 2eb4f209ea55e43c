"""Benchmark: where a lock-step step's time goes, event by event, across the run's processes.

    python benchmarks/timeline.py [--duration-s 60] [--mode time-varying] [--subsystems 2] [--json]

Runs ``odfdist launch --window 1`` (lock-step: one measurement in flight) with every service
recording its events (runtime/transport/steptrace.py: each message's encoding, Zenoh callback, check and
decode, and hand-off to the main loop; each put; the subsystems' and the coordinator's own
milestones), then prints, for the middle 80 % of the steps, the median time of every event
after the source encoded the step's measurement z_k (the moment the run's latency counts
from), ms, in the order they happen.  Every process runs on this host, so one clock
(CLOCK_REALTIME) times them all.  The recording costs each event a list append.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from bisect import bisect_right
from pathlib import Path

from odfdist.runtime.transport.steptrace import TRACE_ENV


def run(duration_s: float, mode: str, subsystems: int, folder: Path) -> dict:
    env = {**os.environ, TRACE_ENV: str(folder)}
    proc = subprocess.run([sys.executable, "-m", "odfdist", "launch", "--duration-s", str(duration_s), "--mode", mode,
                           "--subsystems", str(subsystems), "--window", "1", "--json"],
                          capture_output=True, text=True, timeout=1800, env=env)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise SystemExit(f"timeline.py: launch failed: {last}")
    return json.loads(proc.stdout)


def timeline(folder: Path, steps: int) -> list[dict]:
    """[{event, median_ms, samples}] in the order of their medians: each event's time after z_k's
    encoding, over the steps from 10 % to 90 % of the run."""
    traces = {}
    for path in folder.glob("*.json"):
        service = path.stem.rsplit("-", 1)[0]
        if service != "router":
            traces[service] = [tuple(e) for e in json.loads(path.read_text())]
    if "coordinator" not in traces:
        raise SystemExit(f"timeline.py: no coordinator trace in {folder}")
    origin = {e[2]: e[4] for e in traces["coordinator"] if e[0] == "delivered" and e[1] == "measurement"}
    order = sorted(origin.items(), key=lambda item: item[1])
    origin_times = [t for _, t in order]
    first, last = steps // 10, steps - steps // 10
    offsets: dict[str, list[float]] = {}

    def add(label: str, k: int, t_ns: int) -> None:
        if first <= k < last and k in origin:
            offsets.setdefault(label, []).append((t_ns - origin[k]) / 1e6)

    for service, events in traces.items():
        current = None   # the step this service's main loop is at (what a put belongs to)
        for e in events:
            kind = e[0]
            if kind == "delivered":
                _, msg_type, step, sender, sent_ns, callback_ns, decoded_ns = e
                k = step - 1 if msg_type == "estimate" else step   # an estimate of x^_(k+1) completes step k
                if msg_type != "measurement":   # z_k's encoding is the origin itself
                    add(f"{sender}: {msg_type} for {service} encoded", k, sent_ns)
                add(f"{service}: {msg_type} from {sender} delivered (Zenoh's callback begins)", k, callback_ns)
                add(f"{service}: {msg_type} from {sender} checked and decoded", k, decoded_ns)
            elif kind == "taken":
                _, msg_type, step, sender, t_ns = e
                k = step - 1 if msg_type == "estimate" else step
                add(f"{service}: {msg_type} from {sender} taken by the main loop", k, t_ns)
                if msg_type == "measurement":
                    current = k
            elif kind == "mark":
                _, what, step, t_ns = e
                add(f"{service}: {what}", step, t_ns)
                current = step + 1 if what == "step completed" else step
            elif kind == "put":
                _, key, begin_ns, end_ns = e
                what = key.split("/")[2] if key.count("/") >= 2 else key
                if what == "measurement":   # the source: the step whose measurement it just encoded
                    i = bisect_right(origin_times, begin_ns) - 1
                    k = order[i][0] if i >= 0 else None
                else:
                    k = current - 1 if service == "coordinator" and current is not None else current
                if k is not None:
                    add(f"{service}: put on {what} begins", k, begin_ns)
                    add(f"{service}: put on {what} returns", k, end_ns)
    rows = [{"event": label, "median_ms": statistics.median(v), "samples": len(v)} for label, v in offsets.items()]
    return sorted(rows, key=lambda r: r["median_ms"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=60.0, help="seconds of data at 10 Hz (at least 5)")
    ap.add_argument("--mode", default="time-varying", choices=["fixed", "time-varying"])
    ap.add_argument("--subsystems", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if not args.duration_s >= 5:
        ap.error(f"--duration-s: {args.duration_s:g} (at least 5)")
    with tempfile.TemporaryDirectory(prefix="odfdist-timeline-") as folder:
        report = run(args.duration_s, args.mode, args.subsystems, Path(folder))
        rows = timeline(Path(folder), report["steps"])
    out = {"mode": args.mode, "subsystems": args.subsystems, "steps": report["steps"],
           "latency_ms": report["latency_ms"], "latency_parts_ms": report["latency_parts_ms"], "events": rows}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    lat, parts = report["latency_ms"], report["latency_parts_ms"]
    print(f"lock-step run, {args.mode}, {args.subsystems} subsystems, {report['steps']} steps: latency median "
          f"{lat['median']:.3f} ms ({parts['to_last_estimate']:.3f} until the last estimate left its subsystem, "
          f"{parts['estimate_trip']:.3f} its trip, {parts['coordinator']:.3f} the coordinator)")
    print("each event's median time after the source encoded z_k, ms (steps from 10 % to 90 % of the run):")
    for r in rows:
        print(f"  {r['median_ms']:7.3f}  {r['event']}")


if __name__ == "__main__":
    main()
