"""A moving-base run's dashboard (``launch --imu IMU --gnss GNSS --dashboard PORT``): in a real
headless Chromium on a recorded drive, the attitude with its 3-sigma bands, the speed and turn
rate, the NIS against its bound, the hypotheses, heading's claim and its withdrawal, and the
run's warnings at the end; the page's running consistency and claims the same as the run's
verdict, its series bounded; a live run's page filling as the stream comes."""

import json
import os
import shutil
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from odfdist.runtime.run.processes import free_port

from .browser import chromium, get_json, needs_browser
from .livestream import launch_beside_publisher


# the antenna declared 1.5 m ahead, to 1 cm, where it is at the IMU: heading is claimed, the
# velocity innovations in the turns then outgrow their covariance and the claim is withdrawn
WRONG_LEVER = ("--lever-arm-m", "1.5,0,0", "--lever-arm-sigma-m", "0.01")


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """The 70-second MEMS figure-eight, IMU csv and GNSS csv."""
    folder = tmp_path_factory.mktemp("figure-eight")
    done = subprocess.run([sys.executable, "-m", "odfdist", "imu-sim", str(folder / "drive.csv"), "--drive",
                           "figure-eight", "--grade", "mems", "--seed", "3"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return folder / "drive.csv", folder / "drive.csv.gnss.csv"


@pytest.fixture
def browser(tmp_path):
    yield from chromium(tmp_path, 1400)


@needs_browser
def test_the_moving_base_dashboard_shows_the_alignment_as_it_goes_and_its_warnings_at_the_end(drive, browser,
                                                                                              tmp_path):
    """The page opened as the run starts fills over several events; once the run is done it shows
    roll, pitch and heading with a band at every step, the NIS and its bound at every fix, one
    hypothesis, heading's claims and their withdrawals where the report has them, and the
    report's warnings; /state holds the same, and the page stays up --dashboard-hold-s."""
    from selenium.webdriver.support.ui import WebDriverWait

    proc = subprocess.Popen([sys.executable, "-m", "odfdist", "launch", "--imu", str(drive[0]), "--gnss", str(drive[1]),
                             "--grade", "mems", *WRONG_LEVER, "--json", "--dashboard", "0", "--dashboard-hold-s", "7",
                             "--run-id", "motiondash"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()
        while line and not line.startswith("dashboard: "):
            line = proc.stderr.readline()
        assert line, proc.stderr.read()
        url = line.split()[1]
        browser.get(url)
        attr = lambda element_id, name: browser.execute_script(  # noqa: E731
            "const e = document.getElementById(arguments[0]); return e ? e.getAttribute(arguments[1]) : null;",
            element_id, name)
        text = lambda element_id: browser.execute_script(  # noqa: E731
            "const e = document.getElementById(arguments[0]); return e ? e.textContent : '';", element_id)
        WebDriverWait(browser, 60, poll_frequency=0.2).until(lambda d: attr("meta", "data-phase") == "completed")
        ended = time.monotonic()
        state = get_json(url + "state")
        steps, fixes = len(state["series"]["t"]), len(state["fixes"]["t"])
        for name in ("att-roll", "att-pitch", "att-heading"):
            assert int(attr(name, "data-points")) == steps >= fixes
            assert int(attr(name, "data-band-points")) == steps and attr(name, "data-band-sigma") == "3"
        for name in ("sigma-heading", "speed", "turn"):
            assert int(attr(name, "data-points")) == steps
        assert int(attr("nis", "data-points")) == int(attr("nis", "data-bound-points")) == fixes > 250
        assert int(attr("meta", "data-updates")) >= 3           # streamed as the run went, not in one piece
        assert text("hypotheses") == "1" and int(attr("hyp", "data-points")) >= 1
        shot = tmp_path / "dashboard-motion.png"
        browser.save_screenshot(str(shot))
        assert shot.stat().st_size > 10_000
        artifacts = os.environ.get("ODFDIST_ARTIFACTS")
        if artifacts:
            shutil.copy(shot, os.path.join(artifacts, "dashboard-motion.png"))
        marks = int(attr("att-heading", "data-claims")), int(attr("att-heading", "data-withdrawals"))
        claim = float(attr("claim", "data-from-s")), float(attr("claim", "data-withdrawn-s"))
        warnings, count = text("warnings"), int(attr("warnings", "data-count"))
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert time.monotonic() - ended > 4          # held after the run (7 s from the report on)
    report = json.loads(out)
    assert count == len(report["warnings"]) >= 1 and all(w["message"] in warnings for w in report["warnings"])
    assert any(w["quantity"] == "consistency" for w in report["warnings"])
    assert state["final"]["warnings"] == report["warnings"]
    claims = report["heading_claims"]
    assert state["final"]["heading_claims"] == claims and claims and claims[-1]["withdrawn_s"] is not None
    assert state["claims"] == claims       # the page's running claims are the run's verdict
    assert marks == (len(claims), sum(c["withdrawn_s"] is not None for c in claims))
    assert claim == (pytest.approx(claims[-1]["from_s"]), pytest.approx(claims[-1]["withdrawn_s"]))
    assert state["run"]["steps"] == steps and fixes == report["gnss"]["fixes_used"]
    for j, key in enumerate(("roll", "pitch", "heading")):
        assert state["series"]["euler_deg"][-1][j] == pytest.approx(report[f"{key}_deg"], abs=1e-9)
        assert state["series"]["sigma_deg"][-1][j] == pytest.approx(report["sigma_deg"][key], rel=1e-9)
    assert max(state["series"]["speed_m_s"]) > 5 and max(np.abs(state["series"]["turn_rate_deg_s"])) > 5


def test_the_page_side_consistency_and_claims_are_the_verdicts_and_its_series_stay_bounded(drive):
    """On the same drive in this process: the windowed NIS ratios and their bound at every fix equal
    imu.motion.consistency.verdict's to the bit, the running claims its claims; with room for 100
    points a series is thinned to every other point (a new generation, sent whole) and keeps
    the last step; the state is strict JSON."""
    from odfdist.imu.gnssbag import GnssSource
    from odfdist.imu.log import LogSource
    from odfdist.imu.motion.driver import align_in_motion
    from odfdist.runtime.run.spec import MotionSpec
    from odfdist.runtime.services.motiondashboard import MotionDashboardState

    spec = MotionSpec(LogSource(str(drive[0]), "csv"), GnssSource(str(drive[1])), "mems", (1.5, 0.0, 0.0), 0.0, None,
                      0.01)
    imu, gnss, options = spec.read(10.0)
    full = MotionDashboardState(run_id="r", live=False, grade="mems", rate_hz=10.0)
    small = MotionDashboardState(run_id="r", live=False, grade="mems", rate_hz=10.0, max_points=100)

    def both(view):
        full.on_step(view)
        small.on_step(view)

    result = align_in_motion(imu, gnss, options, passes=1, on_step=both)
    v = result.verdict
    snap = full.snapshot()
    np.testing.assert_array_equal(snap["fixes"]["t"], v.time_s)
    np.testing.assert_array_equal(snap["fixes"]["position_ratio"], v.position_ratio)
    np.testing.assert_array_equal(snap["fixes"]["velocity_ratio"], v.velocity_ratio)
    np.testing.assert_array_equal(snap["fixes"]["bound"], v.bound)
    assert [(c["from_s"], c["withdrawn_s"]) for c in snap["claims"]] == v.claims and len(v.claims) >= 1
    np.testing.assert_array_equal(snap["series"]["t"], result.time_s)
    np.testing.assert_array_equal(np.array(snap["series"]["sigma_deg"]), result.sigma_deg)

    thin = small.snapshot()
    assert thin["reset"] and thin["cursor"][0] >= 1 and 50 <= len(thin["series"]["t"]) < 100
    np.testing.assert_array_equal(thin["series"]["t"], result.time_s[::small.steps.every][:len(thin["series"]["t"])])
    assert small.snapshot(thin["cursor"])["series"]["t"] == []          # nothing new since the cursor
    assert not small.snapshot(thin["cursor"])["reset"] and small.snapshot([0, 0, 0])["reset"]
    small.finish({"warnings": [{"quantity": "q", "message": "m"}], "heading_claims": [], "error": None})
    end = small.snapshot()
    assert end["series"]["t"][-1] == result.time_s[-1] and end["run"]["phase"] == "completed"
    assert end["final"]["warnings"] == [{"quantity": "q", "message": "m"}]
    json.loads(json.dumps(end), parse_constant=lambda name: (_ for _ in ()).throw(AssertionError(name)))


def test_a_moving_base_run_takes_the_dashboard_and_names_a_bad_port():
    """A moving-base run's spec takes --dashboard; a bad port is named in one line."""
    from odfdist.errors import InputError
    from odfdist.imu.gnssbag import GnssSource
    from odfdist.imu.log import LogSource
    from odfdist.runtime.run.spec import DashboardSpec, MotionSpec, RunSpec

    motion = MotionSpec(LogSource("drive.csv", "csv"), GnssSource("drive.csv.gnss.csv"), "mems")
    spec = RunSpec(rate_hz=10.0, mode="time-varying", motion=motion, dashboard=DashboardSpec(0, hold_s=5.0))
    assert RunSpec.from_json(spec.to_json()).dashboard == DashboardSpec(0, hold_s=5.0)
    with pytest.raises(InputError, match="--dashboard: 70000"):
        DashboardSpec(70000)


def test_a_live_moving_base_runs_dashboard_fills_as_the_stream_comes(router, tmp_path):
    """launch --imu ros2:/imu/data --gnss ros2:/fix,/fix_velocity --dashboard PORT beside imu-sim
    --publish: /state read while the stream comes shows the run aligning with more steps each
    time; at the end the report's warnings and claims."""
    endpoint, _ = router
    port = free_port()
    url = f"http://127.0.0.1:{port}/state"
    seen: list[tuple[str, int]] = []
    final: list[dict] = []
    done = threading.Event()

    def watch():
        while not done.is_set():
            try:
                state = get_json(url)
            except OSError:
                time.sleep(0.2)
                continue
            seen.append((state["run"]["phase"], state["run"]["steps"]))
            if state["final"] is not None:
                final.append(state)
                return
            time.sleep(0.3)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        returncode, out, err = launch_beside_publisher(
            ("--router", endpoint, "--imu", "ros2:/imu/data", "--gnss", "ros2:/fix,/fix_velocity", "--grade", "mems",
             "--duration-s", 40, "--json", "--timeout-s", 120, "--dashboard", port, "--dashboard-hold-s", 3),
            ("--drive", "figure-eight", "--grade", "mems", "--seed", 4, "--publish", "ros2:/imu/data", "--connect",
             endpoint, "--speed", 5))
    finally:
        done.set()
        watcher.join(10)
    assert returncode == 0, err
    report = json.loads(out)
    aligning = [steps for phase, steps in seen if phase == "aligning"]
    assert len(set(aligning)) >= 3 and aligning == sorted(aligning)     # more steps at each look, as they came
    assert final and final[0]["meta"]["live"] and final[0]["final"]["warnings"] == report["warnings"]
    assert final[0]["final"]["heading_claims"] == report["heading_claims"]
    assert final[0]["run"]["steps"] == len(final[0]["series"]["t"]) > 50
