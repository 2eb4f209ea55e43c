"""The soak benchmark's short version: 40,000 unpaced steps of the INS model with every service
watched (benchmarks/soak.py): memory and descriptors not growing, logs bounded, the latency not
growing, exact.  Latency windows of 1000 steps, so that each tenth of the run holds four of them;
a service is sampled at the coordinator's progress lines (at most every 0.5 s), so a machine that
runs 2,500 steps a second takes about 30 samples (20,000 steps gave 12 to 13 there, too few for
tenths).  Here the
latency that must not grow is the windows' median: work that grows with the step count raises
every step's latency, the median with it, while the p99 of a 30 s run on a 2-core machine shared
with other work moves with the machine (a run here failed on it at 1.53x with every resource
flat); the million-step soak benchmark judges the p99 too."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_forty_thousand_steps_hold_memory_descriptors_logs_and_latency():
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "soak.py"), "--steps", "40000", "--every", "1000",
                          "--chain-steps", "0", "--json"], capture_output=True, text=True, timeout=600)
    results = json.loads(out.stdout)
    (ins,) = results
    checks = ins["verdict"]["checks"]
    # every service was watched: the router, the coordinator, the source and both subsystems
    assert {"router", "coordinator", "source", "subsystem-1", "subsystem-2"} <= set(checks), checks
    assert len(ins["samples"]) >= 15 and len(ins["latency_windows"]) == 40
    assert all(c["ok"] for name, c in checks.items() if name != "p99_latency"), json.dumps(checks, indent=1)
    assert checks["p99_latency"]["windows"] == 40   # reported, judged by the benchmark
