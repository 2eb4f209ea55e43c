"""Fault table for docs/reliability.md: each fault injected into a real distributed run.

    python benchmarks/faults.py [--json]

Each row is one paced run of the paper scenario (400 steps at 50 per second, fixed gains
unless noted) under ``odfdist launch --restart``, with the fault injected about 2 s in.
Detection = from the kill to the coordinator noticing the lost liveliness token; pause =
from then until the run resumed; "lost" = measurements never applied (the final contracted
estimate is compared with the centralized one over every step).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time

from odfdist.runtime.run.processes import child_processes as children


def run(name: str, kill: str | None, extra=(), env=None) -> dict:
    log_dir = tempfile.mkdtemp(prefix="odfdist-fault-")
    proc = subprocess.Popen([sys.executable, "-m", "odfdist", "launch", "--duration-s", "40", "--speed", "5",
                             "--restart", "--json", "--log-dir", log_dir, *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, **(env or {})})
    killed_at = None
    if kill:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            target = [p for p, c in children(proc.pid).items() if kill in c]
            if target and any("subsystem" in c for c in children(proc.pid).values()):
                break
            time.sleep(0.1)
        time.sleep(2.0)
        killed_at = time.time()
        os.kill(target[0], signal.SIGKILL)
    out, err = proc.communicate(timeout=300)
    if proc.returncode != 0:
        return {"fault": name, "outcome": f"FAILED: {err.strip()[-200:]}"}
    r = json.loads(out)
    recov = r.get("recoveries", [])
    return {
        "fault": name,
        "detection_s": max(x["wall"] - killed_at for x in recov) if recov and killed_at else None,
        "pause_s": max(x["paused_s"] for x in recov) if recov else 0.0,
        "steps": f"{r['steps']}/{r['steps_planned']}",
        "max_rel_diff": r["max_rel_diff"],
        "measurements_lost": r["steps_planned"] - r["steps"],
        "restarts": r.get("restarts", {}),
        "rejected": r.get("rejected", {}),
        "nudges": r.get("nudges", 0),
        "faults_injected": r.get("faults_injected", {}),
        "outcome": "exact" if r["max_rel_diff"] < 1e-9 and r["steps"] == r["steps_planned"] else "NOT exact",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    faults = {"ODFDIST_FAULT_DROP": "exchange=0.02,estimate=0.02,measurement=0.02,control=0.02",
              "ODFDIST_FAULT_DUPLICATE": "exchange=0.03,measurement=0.03,estimate=0.03",
              "ODFDIST_FAULT_DELAY": "exchange=0.03", "ODFDIST_FAULT_SEED": "7"}
    rows = [
        run("none", None),
        run("kill -9 subsystem 2", "--index 2"),
        run("kill -9 subsystem 2 (time-varying)", "--index 2", ["--mode", "time-varying"]),
        run("kill -9 subsystem 1", "--index 1"),
        run("kill -9 source", " source "),
        run("kill -9 coordinator", " coordinator "),
        run("kill -9 coordinator (time-varying)", " coordinator ", ["--mode", "time-varying"]),
        run("kill -9 router (services as peers)", " router "),
        run("kill -9 router (services as clients)", " router ", ["--zenoh-mode", "client"]),
        run("2% lost, 3% duplicated, 3% reordered messages", None, env=faults),
    ]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print("| fault | detection (s) | pause (s) | steps | measurements lost | max rel diff | restarts | rejected | nudges | outcome |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if "steps" not in r:
            print(f"| {r['fault']} | | | | | | | | | {r['outcome']} |")
            continue
        det = f"{r['detection_s']:.3f}" if r["detection_s"] is not None else "-"
        print(f"| {r['fault']} | {det} | {r['pause_s']:.2f} | {r['steps']} | {r['measurements_lost']} | "
              f"{r['max_rel_diff']:.1e} | {r['restarts'] or '-'} | {r['rejected'] or '-'} | {r['nudges']} | {r['outcome']} |")


if __name__ == "__main__":
    main()
