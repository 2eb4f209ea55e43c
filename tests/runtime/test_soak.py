"""The soak benchmark's short version: 20,000 unpaced steps of the INS model with every service
watched (benchmarks/soak.py): memory and descriptors flat, logs bounded, p99 stable, exact."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_twenty_thousand_steps_hold_memory_descriptors_logs_and_latency():
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "soak.py"), "--steps", "20000", "--every", "2000",
                          "--chain-steps", "0", "--json"], capture_output=True, text=True, timeout=600)
    results = json.loads(out.stdout)
    (ins,) = results
    checks = ins["verdict"]["checks"]
    # every service was watched: the router, the coordinator, the source and both subsystems
    assert {"router", "coordinator", "source", "subsystem-1", "subsystem-2"} <= set(checks), checks
    assert len(ins["samples"]) >= 9 and len(ins["latency_windows"]) == 10
    assert ins["verdict"]["ok"], json.dumps(checks, indent=1)
    assert out.returncode == 0
