"""The coordinator's speedup report on general systems (real Zenoh sessions and processes): its
structure and sanity (never its speed), the exactness at the steps checked, --check, memory per
service, and K = 16 subsystem processes."""

import json
import subprocess
import sys

import pytest


def launch(*args, timeout=600):
    out = subprocess.run([sys.executable, "-m", "odfdist", "launch", *args], capture_output=True, text=True,
                         timeout=timeout)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    return out.stdout


def positive(*values):
    return all(isinstance(v, float) and v > 0 for v in values)


def test_a_fixed_chain_run_times_gain_synthesis_and_steps_side_by_side():
    report = json.loads(launch("--system", "chain:n=40,k=4", "--duration-s", "5", "--check", "5", "--json"))
    sp = report["speedup"]
    g, st = sp["gain_synthesis"], sp["step"]
    assert positive(g["full_s"], g["critical_s"], g["end_to_end_s"], g["speedup_critical"], g["speedup_end_to_end"])
    # the end to end time holds the slowest solve; each ratio is the centralized time over its own
    assert g["end_to_end_s"] >= g["critical_s"] * 0.999 and len(g["subsystem_solve_cpu_s"]) == 4
    assert g["speedup_end_to_end"] == pytest.approx(g["full_s"] / g["end_to_end_s"])
    assert g["gain_rel_diff"] <= 1e-9   # the services' gains are the coordinator's own solve
    # the run's gain judged on the full system: never better than the optimal filter, close on a chain
    assert 1 - 1e-9 <= g["suboptimality"]["trace_ratio"] < 1.05
    assert positive(st["full_ms"], st["latency_ms"], st["critical_ms"], st["speedup_critical"])
    # launch's default window: the latency holds the queue, so it is no speedup; the throughput is
    assert st["latency_window"] == 8 and st["speedup_latency"] is None and "--window 1" in st["latency_note"]
    assert st["speedup_throughput"] == pytest.approx(st["full_ms"] / st["wall_per_step_ms"])
    assert st["steps_per_s"] == pytest.approx(1e3 / st["wall_per_step_ms"])
    # the bound: the centralized step over the subsystems' own compute spread on the cores, never below it
    assert st["compute_bound"] <= st["speedup_critical"] * (1 + 1e-12)
    assert "steady-state estimator" in st["full_what"] and st["full_steps_timed"] == 50
    assert sp["cores"]["distributed"]["subsystems"] == 4 and sp["cores"]["centralized"] >= 1
    # every 5th step checked against the centralized update from the contracted prior
    assert report["check"]["every"] == "5" and report["check"]["steps_checked"] == 10
    assert report["max_rel_diff"] <= 1e-9
    assert all(report["memory_mb"][str(i)] > 10 for i in range(1, 5))   # MB per service, JSON keys
    # subsystems exchange with those whose Phi blocks matter only (neighbours at least), both ways;
    # per step: those exchanges, K estimates and one measurement, and an ack of the steps a tick completed
    # (at most one a step); the estimates and measurements of queued steps travel bundled, the exchanges
    # (which the neighbours wait for) alone
    peers = {s["index"]: set(s["peers"]) for s in report["subsystems"]}
    assert all((i in peers[j]) == (j in peers[i]) for i in peers for j in peers if i != j)
    assert all({i - 1, i + 1} & set(peers) <= peers[i] for i in peers)
    exchanges = sum(len(p) for p in peers.values())
    assert exchanges + 4 + 1 < report["messages_per_step"] < exchanges + 4 + 2 + 1
    assert exchanges <= report["puts_per_step"] < report["messages_per_step"]


def test_a_time_varying_chain_run_checks_every_nth_step_with_the_subsystems_gains():
    report = json.loads(launch("--system", "chain:n=40,k=4", "--mode", "time-varying", "--duration-s", "4",
                               "--check", "4", "--json"))
    st = report["speedup"]["step"]
    assert report["speedup"]["gain_synthesis"] is None and "time-varying" in report["speedup"]["gain_synthesis_note"]
    assert "full Kalman filter step, n = 40" in st["full_what"] and positive(st["full_ms"], st["critical_ms"])
    assert report["check"]["steps_checked"] == 10 and report["max_rel_diff"] <= 1e-9


def test_check_off_compares_nothing_and_says_so():
    out = launch("--system", "chain:n=20,k=2", "--duration-s", "2", "--check", "off")
    assert "not compared with the centralized filter (--check off)" in out
    assert "gain synthesis: centralized ARE" in out and "step: centralized" in out and "memory (peak resident)" in out


def test_sixteen_subsystem_processes_run_a_chain_exactly():
    report = json.loads(launch("--system", "chain:n=64,k=16", "--duration-s", "2", "--json", "--ready-timeout-s",
                               "300", timeout=900))
    assert report["steps"] == 20 and len(report["subsystems"]) == 16
    assert report["check"]["steps_checked"] == 20 and report["max_rel_diff"] <= 1e-9


@pytest.mark.parametrize("mode", ["fixed", "time-varying"])
def test_one_subsystem_process_runs_the_whole_system_exactly(mode):
    """K = 1: no neighbour sends it anything, so it never waits for an exchange (it used to hang)."""
    report = json.loads(launch("--system", "chain:n=20,k=1", "--mode", mode, "--duration-s", "2", "--json"))
    assert report["steps"] == 20 and len(report["subsystems"]) == 1
    assert report["check"]["steps_checked"] == 20 and report["max_rel_diff"] <= 1e-9


def test_a_bad_check_value_is_one_line():
    out = subprocess.run([sys.executable, "-m", "odfdist", "launch", "--check", "sometimes"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 2 and "--check: 'sometimes' must be every, off or a step interval N >= 1" in out.stderr


@pytest.mark.parametrize("design", ["structured", "weighted"])
def test_the_gain_designs_run_distributed_exactly(design):
    """Each subsystem service applies its rows of the design's gain (structured: the coordinator's
    central solve; weighted: its own weights from the complete holders' information), and the
    contracted estimate equals the centralized filter with that design's gain."""
    report = json.loads(launch("--duration-s", "20", "--design", design, "--json"))
    assert report["design"] == design and report["max_rel_diff"] <= 1e-9
    assert report["speedup"]["gain_synthesis"]["gain_rel_diff"] <= 1e-9
    paper = json.loads(launch("--duration-s", "20", "--json"))   # the same measurements, the paper's gain
    assert report["final_estimate"] != paper["final_estimate"]
