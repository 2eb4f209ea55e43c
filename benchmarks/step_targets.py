"""Benchmark: the distributed step's targets, this code against a baseline commit, in alternating runs.

    git worktree add /tmp/baseline <commit>
    python benchmarks/step_targets.py --baseline /tmp/baseline [--repeats 3] [--only GROUP ...] [--json]

The baseline runs with the same interpreter and libraries, its own source first on the path
(``PYTHONPATH=BASELINE/src``; launch hands the environment to its services).  Each repeat
runs every row once with this code and once with the baseline, alternating which goes first,
so that the machine's drift (tens of percent within minutes here) falls on both alike.  Rows:

* **INS lock-step**: ``launch`` on the paper scenario, time-varying, ``--window 1``: the median
  latency over the raw Zenoh round trip between two Python processes measured just before it
  (benchmarks/latency.py), and the critical-path ratio (the centralized step over the slowest
  subsystem's own step arithmetic);
* **IMU replay**: the README's main job (``launch --imu`` a 10-minute log): steps per second;
* **chain n = 400, K = 8, time-varying**: the speedup in latency (``--window 1 --check 10``) and
  in throughput (``--window 8``, the default check and ``--check off``), and every process's CPU
  a step as the report gives it (a baseline whose report has none: blank);
* **chain n = 800, K = 8, fixed**: the gain synthesis speedup end to end, and the peak resident
  memory of the subsystem services, read from /proc (VmHWM) while the run goes, the same way
  for both codes; **time-varying**: the same memory (a subsystem that solves no ARE).

Each ratio sits beside its two times: a change that speeds the centralized filter too (the
covariance step is shared code) lowers a ratio while both sides got faster.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

HERE = Path(__file__).resolve().parent


def peak_memory_mb(run_id: str, stop: threading.Event, out: dict) -> None:
    """Sample every subsystem service of ``run_id`` (VmHWM, MB) until stopped; out[pid] = peak."""
    while not stop.wait(0.2):
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
                if " subsystem " not in cmd or run_id not in cmd:
                    continue
                for line in (entry / "status").read_text().splitlines():
                    if line.startswith("VmHWM:"):
                        out[entry.name] = max(out.get(entry.name, 0.0), int(line.split()[1]) / 1024)
            except OSError:
                continue


def launch(args: list[str], baseline: Path | None, run_id: str) -> tuple[dict, dict]:
    """One ``launch --json`` run: (its report, {pid: peak MB} of its subsystem services)."""
    env = dict(os.environ)
    if baseline is not None:
        env["PYTHONPATH"] = str(baseline / "src")
    stop, memory = threading.Event(), {}
    sampler = threading.Thread(target=peak_memory_mb, args=(run_id, stop, memory), daemon=True)
    sampler.start()
    try:
        proc = subprocess.run([sys.executable, "-m", "odfdist", "launch", "--json", "--run-id", run_id, *args],
                              capture_output=True, text=True, timeout=1200, env=env)
    finally:
        stop.set()
        sampler.join()
    if proc.returncode != 0:
        raise SystemExit(f"launch {' '.join(args)} failed ({'baseline' if baseline else 'this code'}): "
                         f"{proc.stderr.strip()[-2000:]}")
    return json.loads(proc.stdout), memory


def raw_round_trip_ms() -> float:
    """benchmarks/latency.py's raw Zenoh round trip (median, ms; this code's script: the raw figure
    is Zenoh's alone), in a process of its own."""
    proc = subprocess.run([sys.executable, str(HERE / "latency.py"), "--floor-only", "--json"], capture_output=True,
                          text=True, timeout=300)
    if proc.returncode != 0:
        raise SystemExit(f"latency.py failed: {proc.stderr.strip()[-2000:]}")
    return json.loads(proc.stdout)["raw"]["median"]


GROUPS = ("ins", "imu", "chain400", "chain800")   # the rows' groups, in the order they run


def rows_once(baseline: Path | None, imu_log: Path, tag: str, groups: set[str]) -> dict:
    """Every row of ``groups`` once with one code (baseline None: this code); the others None."""
    out = dict.fromkeys(TARGETS)
    if "ins" in groups:
        out.update(ins_rows(baseline, tag))
    if "imu" in groups:
        imu, _ = launch(["--imu", str(imu_log), "--lat-deg", "45", "--lon-deg", "10", "--height-m", "100"], baseline,
                        f"{tag}-imu")
        out["imu_steps_per_s"] = imu["steps"] / imu["wall_s"]
        out["imu_max_rel_diff"] = imu["max_rel_diff"]
    if "chain400" in groups:
        out.update(chain400_rows(baseline, tag))
    if "chain800" in groups:
        out.update(chain800_rows(baseline, tag))
    return out


def ins_rows(baseline: Path | None, tag: str) -> dict:
    out = {}
    raw = raw_round_trip_ms()
    ins, _ = launch(["--duration-s", "60", "--mode", "time-varying", "--window", "1"], baseline, f"{tag}-ins")
    st = ins["speedup"]["step"]
    out["ins_latency_ms"] = ins["latency_ms"]["median"]
    out["raw_round_trip_ms"] = raw
    out["ins_latency_over_round_trip"] = ins["latency_ms"]["median"] / raw
    out["ins_critical_path"] = st["speedup_critical"]
    out["ins_centralized_ms"] = st["full_ms"]
    out["ins_subsystem_ms"] = st["critical_ms"]
    out["ins_max_rel_diff"] = ins["max_rel_diff"]
    return out


def chain400_rows(baseline: Path | None, tag: str) -> dict:
    out = {}
    chain = ["--system", "chain:n=400,k=8", "--mode", "time-varying", "--duration-s", "20"]
    lock, _ = launch([*chain, "--check", "10", "--window", "1"], baseline, f"{tag}-c4l")
    flow, _ = launch([*chain, "--window", "8"], baseline, f"{tag}-c4t")   # the default check: every step
    off, _ = launch([*chain, "--window", "8", "--check", "off"], baseline, f"{tag}-c4o")
    out["chain400_latency_speedup"] = lock["speedup"]["step"]["speedup_latency"]
    out["chain400_throughput_speedup"] = flow["speedup"]["step"]["speedup_throughput"]
    out["chain400_off_throughput_speedup"] = off["speedup"]["step"]["speedup_throughput"]
    out["chain400_latency_ms"] = lock["latency_ms"]["median"]
    out["chain400_steps_per_s"] = flow["steps"] / flow["wall_s"]
    out["chain400_centralized_ms"] = flow["speedup"]["step"]["full_ms"]
    # every process's CPU a step (runreport.cpu_fields; a baseline before it reports none)
    st = flow["speedup"]["step"]
    out["chain400_cpu_over_full"] = st.get("cpu_over_full_step")
    out["chain400_coordinator_cpu_ms"] = (st.get("process_cpu_ms") or {}).get("coordinator")
    out["chain400_source_cpu_ms"] = (st.get("process_cpu_ms") or {}).get("source")
    out["chain400_max_rel_diff"] = max(lock["max_rel_diff"], flow["max_rel_diff"])
    return out


def chain800_rows(baseline: Path | None, tag: str) -> dict:
    out = {}
    big, memory = launch(["--system", "chain:n=800,k=8", "--mode", "fixed", "--check", "10", "--duration-s", "5",
                          "--window", "1"], baseline, f"{tag}-c8f")
    out["chain800_gain_speedup"] = big["speedup"]["gain_synthesis"]["speedup_end_to_end"]
    out["chain800_gain_end_to_end_s"] = big["speedup"]["gain_synthesis"]["end_to_end_s"]
    out["chain800_centralized_are_s"] = big["speedup"]["gain_synthesis"]["full_s"]
    out["chain800_subsystem_peak_mb"] = max(memory.values()) if memory else None
    tv, memory = launch(["--system", "chain:n=800,k=8", "--mode", "time-varying", "--check", "10", "--duration-s",
                         "3", "--window", "1"], baseline, f"{tag}-c8t")
    out["chain800_tv_subsystem_peak_mb"] = max(memory.values()) if memory else None
    out["chain800_max_rel_diff"] = max(big["max_rel_diff"], tv["max_rel_diff"])
    return out


TARGETS = {   # row: (what, the target)
    "ins_latency_ms": ("INS lock-step latency, median ms", ""),
    "raw_round_trip_ms": ("raw Zenoh round trip, median ms", ""),
    "ins_latency_over_round_trip": ("INS lock-step latency / raw round trip", "<= 4"),
    "ins_centralized_ms": ("INS centralized step, ms", ""),
    "ins_subsystem_ms": ("INS slowest subsystem step, ms (*)", ""),
    "ins_critical_path": ("INS critical path (centralized / subsystem)", ">= 2"),
    "imu_steps_per_s": ("IMU replay, steps per second", ">= 3x the baseline"),
    "chain400_centralized_ms": ("chain n=400 K=8 tv, centralized step, ms", ""),
    "chain400_latency_ms": ("chain n=400 K=8 tv, lock-step latency, ms", ""),
    "chain400_latency_speedup": ("chain n=400 K=8 tv, speedup lock-step (--check 10)", ""),
    "chain400_steps_per_s": ("chain n=400 K=8 tv, steps per second, window 8", ""),
    "chain400_throughput_speedup": ("chain n=400 K=8 tv, speedup throughput (default check)", ">= 6"),
    "chain400_off_throughput_speedup": ("chain n=400 K=8 tv, speedup throughput, --check off", ">= 8"),
    "chain400_cpu_over_full": ("chain n=400 K=8 tv, all processes' CPU / centralized step", "<= 0.3"),
    "chain400_coordinator_cpu_ms": ("chain n=400 K=8 tv, coordinator CPU a step, ms", "<= 0.5"),
    "chain400_source_cpu_ms": ("chain n=400 K=8 tv, source CPU a step, ms", "<= 0.2"),
    "chain800_centralized_are_s": ("chain n=800 K=8 fixed, centralized ARE, s", ""),
    "chain800_gain_end_to_end_s": ("chain n=800 K=8 fixed, gain phase end to end, s", ""),
    "chain800_gain_speedup": ("chain n=800 K=8 fixed, gain synthesis speedup", ">= 25"),
    "chain800_subsystem_peak_mb": ("chain n=800 K=8 fixed, peak resident per subsystem, MB", "<= 80"),
    "chain800_tv_subsystem_peak_mb": ("chain n=800 K=8 tv, peak resident per subsystem, MB", "<= 80"),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, required=True, help="a checkout of the baseline commit")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--only", nargs="+", choices=GROUPS, default=list(GROUPS), metavar="GROUP",
                    help=f"run these rows only: {', '.join(GROUPS)} (default all)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if not (args.baseline / "src" / "odfdist").is_dir():
        raise SystemExit(f"--baseline: {str(args.baseline)!r} holds no src/odfdist (git worktree add DIR COMMIT)")
    with tempfile.TemporaryDirectory() as tmp:
        imu_log = Path(tmp) / "imu.csv"
        subprocess.run([sys.executable, "-m", "odfdist", "imu-sim", str(imu_log), "--lat-deg", "45", "--lon-deg", "10",
                        "--height-m", "100"], check=True, capture_output=True)
        runs = {"new": [], "baseline": []}
        for r in range(args.repeats):
            order = ("new", "baseline") if r % 2 == 0 else ("baseline", "new")
            for which in order:
                runs[which].append(rows_once(args.baseline if which == "baseline" else None, imu_log, f"{which}{r}",
                                             set(args.only)))
                print(f"repeat {r + 1}/{args.repeats} {which}: done", file=sys.stderr, flush=True)
    table = {}
    for row in TARGETS:
        new = [x[row] for x in runs["new"] if x[row] is not None]
        old = [x[row] for x in runs["baseline"] if x[row] is not None]
        table[row] = {"new": new, "baseline": old,
                      "new_median": statistics.median(new) if new else None,
                      "baseline_median": statistics.median(old) if old else None}
    diffs = max(max(x[k] for k in x if k.endswith("max_rel_diff") and x[k] is not None) for x in runs["new"])
    if args.json:
        print(json.dumps({"repeats": args.repeats, "table": table, "runs": runs, "max_rel_diff": diffs}, indent=2))
        return
    print(f"{'target':<62}{'goal':>20}{'this code (runs)':>34}{'baseline (runs)':>34}")
    for row, (what, goal) in TARGETS.items():
        t = table[row]
        if not t["new"] and not t["baseline"]:
            continue   # a group --only left out
        print(f"{what:<62}{goal:>20}{' / '.join(f'{v:.3g}' for v in t['new']):>34}"
              f"{' / '.join(f'{v:.3g}' for v in t['baseline']):>34}")
    n, o = table["imu_steps_per_s"]["new_median"], table["imu_steps_per_s"]["baseline_median"]
    if n and o:
        print(f"IMU replay: {n / o:.2f}x the baseline's steps per second (medians)")
    print(f"largest difference from the centralized filter, this code, every run: {diffs:.2e} (relative)")
    print("(*) the subsystem's step arithmetic timed after the run as the centralized step is (a baseline before "
          "619ebf4 reported its in-run thread CPU, encoding and puts included, instead)")


if __name__ == "__main__":
    main()
