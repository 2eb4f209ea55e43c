"""The distributed run with real processes and real Zenoh sessions on loopback."""

import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from odfdist.cli import main


def processes_with(text: str) -> list[int]:
    """PIDs whose command line contains ``text`` (the run id), this test's own excluded."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmdline:
            found.append(int(entry.name))
    return found


def launch_json(capsys, *argv):
    code = main(["launch", *argv, "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return json.loads(captured.out)


@pytest.mark.parametrize("mode", ["fixed", "time-varying"])
def test_distributed_estimate_equals_centralized_and_shuts_down_cleanly(capsys, tmp_path, mode):
    run_id = f"t{mode[:3]}{os.getpid()}"
    report = launch_json(capsys, "--scenario", "paper", "--duration-s", "30", "--rate-hz", "10", "--mode", mode,
                         "--run-id", run_id, "--log-dir", str(tmp_path))
    assert report["steps"] == 300 and report["error"] is None
    assert report["max_rel_diff"] < 1e-9
    assert report["max_abs_diff"] < 1e-9
    # repeats happen only after a nudge (a step without progress for 0.25 s, e.g. on a loaded
    # machine), and then only as duplicates or late copies
    if report["nudges"] == 0:
        assert report["rejected"] == {}
    assert set(report["rejected"]) <= {"duplicate", "late"}
    # each subsystem is its own OS process, the one launch started
    pids = {s["pid"] for s in report["subsystems"]}
    assert pids == {report["processes"]["subsystem-1"], report["processes"]["subsystem-2"]}
    assert len(set(report["processes"].values())) == 5
    assert [s["states"] for s in report["subsystems"]] == [
        ["vE", "phiN", "epsN", "nablaE", "uN", "phiE", "phiD"], ["uN", "phiE", "phiD", "epsD", "epsE", "nablaN"]]
    # a measurement, two exchanges and two estimates a step, and the acks (one for the steps a tick completed);
    # launch's default window queues measurements, whose estimates and measurements travel bundled
    assert 5 < report["messages_per_step"] <= 6 + 1e-9 and report["bytes_per_step"] > 0
    assert 2 <= report["puts_per_step"] < report["messages_per_step"]
    # each part of a step's latency lies within it (one host, one clock), so each part's median within the
    # latency's median (every step is in the sample of so short a run)
    parts = report["latency_parts_ms"]
    assert set(parts) == {"to_last_estimate", "estimate_trip", "coordinator"}
    assert all(0 <= part <= report["latency_ms"]["median"] for part in parts.values())
    assert processes_with(run_id) == []


def test_three_subsystem_decomposition(capsys, tmp_path):
    report = launch_json(capsys, "--duration-s", "20", "--subsystems", "3", "--log-dir", str(tmp_path))
    assert len(report["subsystems"]) == 3 and report["steps"] == 200
    assert report["max_rel_diff"] < 1e-9


def test_subsystem_with_an_index_the_run_lacks_exits_with_a_clear_error(router):
    endpoint, cluster = router
    cluster.start("coordinator", ["coordinator", "--run-id", "wrongidx", "--connect", endpoint,
                                  "--duration-s", "5", "--ready-timeout-s", "30"])
    proc = subprocess.run([sys.executable, "-m", "odfdist", "subsystem", "--run-id", "wrongidx",
                           "--connect", endpoint, "--index", "5"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    assert "--index: 5 is not a subsystem of run 'wrongidx' (it has 2: 1 .. 2)" in proc.stderr


@pytest.mark.parametrize("argv, needle", [
    (["source", "--run-id", "r1", "--connect", "127.0.0.1:7447"], "--connect"),
    (["subsystem", "--run-id", "bad/id", "--index", "1"], "--run-id"),
    (["subsystem", "--run-id", "r1", "--index", "0"], "--index"),
])
def test_services_reject_bad_arguments(argv, needle):
    proc = subprocess.run([sys.executable, "-m", "odfdist", *argv], capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0 and needle in proc.stderr


def test_subsystem_without_coordinator_times_out_with_a_clear_error(router):
    endpoint, _ = router
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "odfdist", "subsystem", "--run-id", "lonely", "--index", "1",
                           "--connect", endpoint, "--config-timeout-s", "2"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    assert "no configuration for run 'lonely'" in proc.stderr
    assert time.monotonic() - t0 < 30


def test_launch_fails_clearly_when_a_service_fails(capsys, tmp_path):
    # a decomposition whose third subsystem has no noise on its attitude modes: its ARE has
    # no stabilizing solution, so the coordinator cannot build the run
    from importlib import resources
    text = resources.files("odfdist.scenarios").joinpath("paper.toml").read_text()
    text += '\nbroken = [["vE", "phiN", "epsN", "nablaE", "uN", "phiE", "phiD"], ' \
            '["uN", "phiE", "phiD", "epsD", "epsE"], ["uN", "phiE", "phiD", "nablaN"]]\n'
    scenario = tmp_path / "broken.toml"
    scenario.write_text(text)  # [decompositions] is the file's last table, so the key lands in it
    code = main(["launch", "--scenario", str(scenario), "--decomposition", "broken", "--duration-s", "5",
                 "--log-dir", str(tmp_path / "logs")])
    err = capsys.readouterr().err
    # found before any process starts, naming the subsystem and the modes to blame, on one line
    assert code == 1 and len(err.strip().splitlines()) == 1
    assert "subsystem 3 of 3" in err and "stabilizing" in err and "no noise" in err


def test_launch_prints_the_dashboard_address_for_any_port_and_removes_its_temporary_folder():
    proc = subprocess.run([sys.executable, "-m", "odfdist", "launch", "--duration-s", "2", "--dashboard", "0",
                           "--run-id", "dashaddr"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    match = re.search(r"^dashboard: http://127\.0\.0\.1:(\d+)/$", proc.stderr, re.M)
    assert match and 0 < int(match.group(1)) < 65536
    assert "logs removed (a temporary folder" in proc.stdout
    assert list(Path(tempfile.gettempdir()).glob("odfdist-dashaddr-*")) == []


def test_the_progress_reader_follows_the_coordinator_log(tmp_path):
    from odfdist.runtime.run.launch import Progress
    from odfdist.runtime.run.processes import Proc

    from odfdist.runtime.run.events import DashboardEvent, ProgressEvent, event_line

    log = tmp_path / "coordinator.log"
    second = event_line(ProgressEvent(4, 10, "running"))
    log.write_text(event_line(ProgressEvent(3, 10, "running")) + "\n" + second[:20])   # still being written
    seen, notices = [], []
    progress = Progress(Proc("coordinator", None, log), lambda k, n: seen.append((k, n)), notices.append)
    progress.poll()
    other_version = event_line(ProgressEvent(5, 10, "running")).replace('"v": 1', '"v": 99')
    with open(log, "a") as f:
        f.write(second[20:] + "\n2026-12-22 a log line\n" + other_version + "\n"
                + event_line(DashboardEvent("http://127.0.0.1:5/")) + "\n"
                + event_line(ProgressEvent(9, 10, "paused", ("subsystem-2",))) + "\n")
    progress.poll()
    assert seen == [(3, 10), (4, 10), (9, 10)] and notices == ["dashboard: http://127.0.0.1:5/"]
    assert progress.waiting == ["subsystem-2"]


def test_launch_imu_equals_the_in_process_alignment_and_shows_the_attitude_live(tmp_path):
    """The distributed run on an IMU log: the same attitude, 1 sigma and biases as odfdist align's
    ODF (the contracted estimate equals the centralized one), the Kalman filter beside it, and the
    dashboard plotting roll, pitch and heading in degrees with the static limits."""
    import urllib.request

    log = tmp_path / "imu.csv"
    assert main(["imu-sim", str(log), "--duration-s", "150", "--rate-hz", "20", "--heading-deg", "300",
                 "--lat-deg", "-20", "--seed", "9"]) == 0
    proc = subprocess.Popen([sys.executable, "-m", "odfdist", "launch", "--imu", str(log), "--json", "--dashboard",
                             "0", "--dashboard-hold-s", "8", "--run-id", "imulive"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stderr.readline()
    while line and not line.startswith("dashboard: "):
        line = proc.stderr.readline()
    url = line.split()[1]
    state = None
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        state = json.loads(urllib.request.urlopen(url + "state", timeout=5).read())
        if state["run"]["phase"] == "completed":
            break
        time.sleep(0.3)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    report = json.loads(out)
    assert report["max_rel_diff"] < 1e-9 and report["steps"] == 900
    assert report["mode"] == "time-varying"   # the run's gains, not overwritten by the alignment's fields
    meta = state["meta"]
    assert meta["states"][:3] == ["roll", "pitch", "heading"] and meta["units"]["heading"] == "deg"
    assert meta["limits"]["heading"] > 0 and state["series"]["x"][-1][2] == pytest.approx(report["heading_deg"])

    import contextlib
    import io

    from odfdist.cli import main as cli

    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        assert cli(["align", str(log), "--json"]) == 0
    local = json.loads(buffer.getvalue())
    for key in ("roll_deg", "pitch_deg", "heading_deg"):
        assert report[key] == pytest.approx(local[key], abs=1e-9)
        assert report["kalman"][key] == pytest.approx(local["kalman"][key], abs=1e-9)
    for angle in ("roll", "pitch", "heading"):
        assert report["sigma_deg"][angle] == pytest.approx(local["sigma_deg"][angle], rel=1e-6)
    np.testing.assert_allclose(report["gyro_drift_ned_deg_h"], local["gyro_drift_ned_deg_h"], atol=1e-9)
    assert set(local) - {"filter_wall_s", "files", "truth_deg"} <= set(report)
