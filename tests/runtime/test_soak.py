"""The soak benchmark's short version: 20,000 unpaced steps of the INS model with every service
watched (benchmarks/soak.py): memory and descriptors flat, logs bounded, p99 stable, exact.
Latency windows of 500 steps, so that each tenth of the run holds four of them: the p99 of a
single window of a 2-core machine shared with other work is too noisy a figure to compare."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_twenty_thousand_steps_hold_memory_descriptors_logs_and_latency():
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "soak.py"), "--steps", "20000", "--every", "500",
                          "--chain-steps", "0", "--json"], capture_output=True, text=True, timeout=600)
    results = json.loads(out.stdout)
    (ins,) = results
    checks = ins["verdict"]["checks"]
    # every service was watched: the router, the coordinator, the source and both subsystems
    assert {"router", "coordinator", "source", "subsystem-1", "subsystem-2"} <= set(checks), checks
    assert len(ins["samples"]) >= 20 and len(ins["latency_windows"]) == 40
    assert ins["verdict"]["ok"], json.dumps(checks, indent=1)
    assert out.returncode == 0
