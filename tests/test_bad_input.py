"""Plausible bad input: each gets one line naming the option (or the system) and the value,
a non-zero exit status, no traceback, and nothing left behind."""

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from odfdist.cli import main
from odfdist.cli.launchsummary import launch_summary

from .model.test_general import TOML as CARTS


def run_cli(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def one_error_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if line]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("argv, needles", [
    # a subsystem (or the full system) whose ARE has no stabilizing solution: which one, and why
    (["gains", "--q", "epsN=0"], ["full system", "epsN", "driven by no noise"]),
    (["gains", "--sensors", "aN=0,aE=0,bN=0,bE=0,bD=0"], ["full system", "not seen by the measurements"]),
    (["gains", "--lat-deg", "0"], ["decomposition 'odf', subsystem 1 of 2", "phiD", "at --lat-deg 0 ", "sin(lat) = 0 "]),
    (["gains", "--lat-deg", "89.99"], ["decomposition 'odf', subsystem 1 of 2", "phiD", "at --lat-deg 89.99 "]),
    (["simulate", "--q", "epsN=0", "--runs", "2", "--duration-s", "1"], ["full system", "epsN"]),
])
def test_an_unsolvable_are_names_the_system_and_the_modes(capsys, tmp_path, argv, needles):
    code, _, err = run_cli(capsys, *argv, *(["--out", str(tmp_path)] if argv[0] == "simulate" else []))
    line = one_error_line(err)
    assert code == 1 and all(n in line for n in needles), line


def test_analyze_reports_each_subsystem_are(capsys):
    code, out, _ = run_cli(capsys, "analyze", "--q", "epsN=0", "--json")
    report = json.loads(out)
    assert code == 0 and report["stabilizing_are"]["exists"] is False
    odf = report["decompositions"]["odf"]["subsystems"]
    # epsN belongs to subsystem 1 only: its ARE fails, subsystem 2's does not
    assert odf[0]["stabilizing_are"]["exists"] is False and "epsN" in odf[0]["stabilizing_are"]["reason"]
    assert odf[1]["stabilizing_are"]["exists"] is True


@pytest.mark.parametrize("argv, needle", [
    (["analyze", "--sensors", "aN=1e400"], "--sensors: aN=1e400"),
    (["analyze", "--q", "epsN=nan"], "--q"),
    (["analyze", "--lat-deg", "90"], "--lat-deg"),
    (["simulate", "--seed", "-1", "--runs", "1", "--duration-s", "1"], "--seed: -1"),
    (["simulate", "--duration-s", "0.15", "--rate-hz", "10"], "--duration-s * --rate-hz"),
    (["simulate", "--runs", "0"], "--runs: 0"),
    (["launch", "--seed", "-1"], "--seed: -1"),
    (["launch", "--run-id", "a/b"], "--run-id: 'a/b'"),
    (["launch", "--run-id", "x" * 65], "--run-id"),
    (["launch", "--dashboard", "70000"], "--dashboard: 70000"),
    (["launch", "--dashboard", "-1"], "--dashboard: -1"),
    (["launch", "--speed", "-1"], "--speed: -1"),
    (["launch", "--dashboard", "0", "--dashboard-hold-s", "-2"], "--dashboard-hold-s: -2"),
    (["launch", "--max-restarts", "-1"], "--max-restarts: -1"),
    (["launch", "--timeout-s", "-5"], "--timeout-s: -5"),
    (["launch", "--step-timeout-s", "0"], "--step-timeout-s: 0"),
    (["launch", "--subsystems", "7"], "--subsystems"),
    (["launch", "--decomposition", "nope"], "'nope'"),
    (["launch", "--service-zenoh-config", "/nonexistent.json5"], "--service-zenoh-config"),
    (["make-certs", "DIR", "--run-id", "r1", "--listen", "tcp/127.0.0.1:7447"], "--listen"),
    (["make-certs", "DIR", "--run-id", "r1", "--connect", "tcp/127.0.0.1:7447"], "--connect"),
    (["make-certs", "DIR", "--run-id", "bad id"], "--run-id"),
])
def test_bad_values_exit_2_with_one_line_naming_the_option(capsys, tmp_path, argv, needle):
    argv = [str(tmp_path / "certs") if a == "DIR" else a for a in argv]
    code, _, err = run_cli(capsys, *argv, *(["--run-id", "badvalue"] if argv[0] == "launch" and
                                            "--run-id" not in argv else []))
    line = one_error_line(err)
    assert code == 2 and needle in line, line
    assert list(Path(tempfile.gettempdir()).glob("odfdist-badvalue-*")) == []   # no run folder left behind
    assert not (tmp_path / "certs").exists()


def test_output_paths_that_are_files_or_unwritable_are_refused(capsys, tmp_path):
    a_file = tmp_path / "a-file"
    a_file.write_text("keep me")
    for argv, needle in ((["simulate", "--out", str(a_file)], "--out"),
                         (["simulate", "--out", "/proc/odfdist-out"], "--out: cannot create"),
                         (["bench", "--out", str(a_file)], "--out"),
                         (["launch", "--log-dir", str(a_file)], "--log-dir"),
                         (["make-certs", str(a_file), "--run-id", "r1"], "exists and is not a folder")):
        code, _, err = run_cli(capsys, *argv)
        assert code == 2 and needle in one_error_line(err), err
    assert a_file.read_text() == "keep me"                        # nothing already there is lost
    certs = tmp_path / "certs"
    certs.mkdir()
    (certs / "ca.key").write_text("an earlier run's key")
    code, _, err = run_cli(capsys, "make-certs", str(certs), "--run-id", "r1")
    assert code == 2 and "not empty" in one_error_line(err) and (certs / "ca.key").read_text() == "an earlier run's key"


def test_json_never_holds_nan_and_says_what_is_undefined(capsys):
    code, out, _ = run_cli(capsys, "gains", "--q", "nablaN=0", "--json")

    def no_constants(name):
        raise AssertionError(f"{name} in JSON")

    report = json.loads(out, parse_constant=no_constants)
    assert code == 0
    assert report["undefined"]["rms_ratio"] == ["nablaN"] and "0/0" in report["undefined"]["why"]
    assert report["filters"]["odf"]["rms_ratio"]["nablaN"] is None
    code, out, _ = run_cli(capsys, "gains", "--q", "nablaN=0")
    assert "ratio undefined for nablaN" in out


# the two-carts system of tests/model/test_general.py, with a decomposition whose first subsystem
# is p1 alone
UNDRIVEN_SUBSYSTEM = CARTS + 'lone = [["p1"], ["p1", "v1", "p2", "v2"]]\n'


def test_a_decomposition_without_a_stabilizing_subsystem_are_is_named_and_left_out(capsys, tmp_path):
    """gains answers for the full filter and the other decompositions where one named decomposition
    has a subsystem whose ARE has no stabilizing solution: 'lone''s first subsystem is p1 alone, an
    integrator (A = 0) with no noise input, whose Hamiltonian eigenvalues are exactly 0."""
    path = tmp_path / "carts.toml"
    path.write_text(UNDRIVEN_SUBSYSTEM)
    code, out, _ = run_cli(capsys, "gains", "--system", str(path), "--json")
    report = json.loads(out)
    assert code == 0 and set(report["filters"]) == {"full", "odf"}
    assert "subsystem 1 of 2 (states p1" in report["unsolvable"]["lone"]
    assert "no stabilizing solution" in report["unsolvable"]["lone"]
    code, out, _ = run_cli(capsys, "gains", "--system", str(path))
    assert code == 0 and "lone      left out: decomposition 'lone', subsystem 1 of 2" in out


def test_a_closed_pipe_ends_quietly():
    proc = subprocess.run(f"{sys.executable} -m odfdist gains --json | head -c 10", shell=True, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout == '{\n  "scena' and proc.stderr == ""


def test_an_unreachable_router_is_named_within_seconds(capsys):
    t0 = time.monotonic()
    code, _, err = run_cli(capsys, "launch", "--router", "tcp/127.0.0.1:1", "--duration-s", "1")
    assert code == 1 and "--router: nothing accepts connections at tcp/127.0.0.1:1" in err
    assert time.monotonic() - t0 < 5
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "odfdist", "subsystem", "--run-id", "r1", "--index", "1",
                           "--connect", "tcp/127.0.0.1:1"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1 and "no router reachable at --connect tcp/127.0.0.1:1" in proc.stderr
    assert "Traceback" not in proc.stderr and time.monotonic() - t0 < 15


def test_a_run_id_the_access_control_list_refuses_is_named_at_once(tmp_path):
    pytest.importorskip("zenoh")
    config = tmp_path / "service.json5"
    # what make-certs writes: its first line names the one run the router's ACL allows
    config.write_text('// odfdist access control for run: sec\n{mode: "client", connect: {endpoints: '
                      '["tcp/127.0.0.1:1"]}, scouting: {multicast: {enabled: false}}}\n')
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "odfdist", "source", "--run-id", "other", "--zenoh-config",
                           str(config)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and time.monotonic() - t0 < 15
    assert "--run-id: 'other' is refused by the access-control list" in proc.stderr and "'sec'" in proc.stderr


def test_a_restart_shows_in_the_text_summary():
    report = {"run_id": "r", "steps": 10, "rate_hz": 10.0, "mode": "fixed", "subsystems": [], "wall_s": 1.0,
              "window": 8,
              "max_rel_diff": None, "max_abs_diff": None, "latency_ms": {"median": None, "p99": None},
              "messages": 0, "puts": 0, "bytes": 0, "messages_per_step": 0, "puts_per_step": 0, "bytes_per_step": 0, "rejected": {},
              "restarts": {"subsystem-2": 1},
              "recoveries": [{"service": "subsystem-2", "paused_s": 0.8, "step": 4}], "log_dir": None,
              "check": {"every": "every", "steps_checked": 10, "kind": "the centralized filter's whole trajectory"},
              "memory_mb": {"coordinator": 100.0},
              "speedup": {"gain_synthesis": None, "gain_synthesis_note": None,
                          "cores": {"machine": 2, "centralized": None, "distributed": {"subsystems": 2}},
                          "step": {k: None for k in ("full_ms", "latency_ms", "critical_ms", "wall_per_step_ms",
                                                     "speedup_latency", "speedup_critical", "speedup_throughput",
                                                     "steps_per_s", "compute_bound", "verdict", "full_what")}
                          | {"full_steps_timed": 0, "latency_window": 8,
                             "latency_note": "with 8 measurements in flight the latency includes their wait"}}}
    text = launch_summary(report)
    assert "restarts: subsystem-2 1x; paused for subsystem-2 0.80 s at step 4" in text
    assert "largest difference undefined" in text and "logs removed" in text
    assert "8 measurements in flight" in text and "10 steps per second" in text


def test_a_subsystem_killed_without_restart_is_named_with_the_signal(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "odfdist", "launch", "--duration-s", "600", "--speed", "1",
                             "--run-id", "killme", "--log-dir", str(tmp_path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    from odfdist.runtime.run.processes import child_processes

    deadline = time.monotonic() + 60
    victim = None
    while victim is None and time.monotonic() < deadline:
        victim = next((pid for pid, cmd in child_processes(proc.pid).items() if "--index 2" in cmd), None)
        time.sleep(0.2)
    assert victim is not None
    time.sleep(3.0)
    os.kill(victim, 9)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1 and "Traceback" not in err
    assert "subsystem-2 was killed by SIGKILL at step" in err and "--restart" in err
    assert f"logs kept in {tmp_path}" in err
