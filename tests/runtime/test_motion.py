"""A moving-base run over the runtime (``launch --imu IMU --gnss GNSS``): the ODF's subsystems as
processes, their contracted gains equal to the expanded system's one recursion (the coordinator's
check) and the attitude to ``align --gnss --filter odf`` on the same logs, a hung subsystem restarted and given its covariance again, lost and repeated messages
survived, the subsystem's side of the protocol (answers, nudges, refusals) against the Kalman
recursion written out here, and bad options refused before any process starts."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from odfdist.imu.motion.gains import OdfStructure
from odfdist.runtime.services.motionsubsystem import MotionSubsystem
from odfdist.runtime.transport import wire
from odfdist.runtime.transport.keys import sender_fits


def odfdist(*args, env=None, timeout=240):
    return subprocess.run([sys.executable, "-m", "odfdist", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, **(env or {})})


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """The five-minute MEMS car drive, IMU csv and GNSS csv, written by imu-sim."""
    folder = tmp_path_factory.mktemp("drive")
    done = odfdist("imu-sim", folder / "drive.csv", "--drive", "car", "--grade", "mems", "--seed", "3")
    assert done.returncode == 0, done.stderr
    return folder / "drive.csv", folder / "drive.csv.gnss.csv"


@pytest.fixture(scope="module")
def short_drive(tmp_path_factory):
    """A 70-second MEMS figure-eight (292 GNSS epochs), csv, for the fault tests."""
    folder = tmp_path_factory.mktemp("figure-eight")
    done = odfdist("imu-sim", folder / "drive.csv", "--drive", "figure-eight", "--grade", "mems", "--seed", "4")
    assert done.returncode == 0, done.stderr
    aligned = odfdist("align", folder / "drive.csv", "--gnss", folder / "drive.csv.gnss.csv", "--grade", "mems", "--json",
                      "--filter", "odf")
    assert aligned.returncode == 0, aligned.stderr
    return folder / "drive.csv", folder / "drive.csv.gnss.csv", json.loads(aligned.stdout)


@pytest.fixture(scope="module")
def in_process(drive):
    """``align --gnss`` on the same logs in one process: the ODF and the Kalman filter beside it."""
    done = odfdist("align", drive[0], "--gnss", drive[1], "--grade", "mems", "--json", "--filter", "odf")
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_the_moving_base_odf_over_processes_equals_the_odf_in_one_process(drive, in_process):
    """Two subsystem processes (attitude and sensors; navigation with the position) answer every GNSS
    epoch; the coordinator's own check finds every contracted gain and every step's attitude and 1
    sigma equal to the expanded system's one recursion in its process (not the subsystems' code),
    and the answer equals what ``align --gnss --filter odf`` printed in another process, to the
    digit."""
    done = odfdist("launch", "--imu", drive[0], "--gnss", drive[1], "--grade", "mems", "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["kind"] == "motion" and report["steps"] == report["steps_planned"] == report["gnss"]["fixes_used"] > 1000
    assert report["max_rel_diff"] <= 1e-9 and report["gain_max_rel_diff"] <= 1e-9
    assert len({s["pid"] for s in report["subsystems"]}) == 2 and all(s["epochs"] == report["steps"]
                                                                      for s in report["subsystems"])
    for key in ("roll_deg", "pitch_deg", "heading_deg"):
        assert report[key] == pytest.approx(in_process[key], rel=0, abs=1e-9)
        assert report["kalman"][key] == pytest.approx(in_process["kalman"][key], rel=0, abs=1e-9)
    for axis in ("roll", "pitch", "heading"):
        assert report["sigma_deg"][axis] == pytest.approx(in_process["sigma_deg"][axis], rel=1e-9)
        # the ODF's 1 sigma is its own gain's actual covariance: never below the optimal filter's
        assert report["sigma_deg"][axis] >= 0.98 * report["kalman"]["sigma_deg"][axis]
    assert report["truth_error_deg"] == pytest.approx(in_process["truth_error_deg"], abs=1e-9)
    t = report["timing"]
    assert t["round_trip_ms"]["median"] > 0 and t["distributed_s"] > 0 and report["rejected_messages"] == 0


def test_a_hung_subsystem_is_restarted_and_sent_its_covariance_again(short_drive, tmp_path):
    """A subsystem hangs at epoch 150 (the first to get there; alive, answering nothing): launch
    --restart sees the epoch stuck and restarts it; the new process has no covariance, says so,
    and is sent the epoch again with the P~_i the coordinator kept from its last answer: the run
    ends exact, with align --gnss's answer."""
    marker = tmp_path / "hung-once"
    done = odfdist("launch", "--imu", short_drive[0], "--gnss", short_drive[1], "--grade", "mems", "--json",
                   "--restart", "--step-timeout-s", "4", env={"ODFDIST_FAULT_HANG": f"150:{marker}"})
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert marker.exists() and list(report["restarts"].values()) == [1]
    assert report["timing"]["restarts_served"] == 1 and report["timing"]["nudges"] >= 1
    assert report["max_rel_diff"] <= 1e-9
    assert report["heading_deg"] == pytest.approx(short_drive[2]["heading_deg"], rel=0, abs=1e-9)


def test_a_ros_bags_drive_runs_distributed_as_align_runs_it(tmp_path):
    """A tactical figure-eight as one ROS 2 bag (sensor_msgs/Imu, NavSatFix, TwistWithCovarianceStamped):
    the run reads the GNSS on the IMU bag's clock, as align does, and gives align's answer."""
    bag = tmp_path / "drive.mcap"
    done = odfdist("imu-sim", bag, "--drive", "figure-eight", "--grade", "tactical", "--format", "rosbag")
    assert done.returncode == 0, done.stderr
    aligned = odfdist("align", bag, "--gnss", bag, "--grade", "tactical", "--json", "--filter", "odf")
    assert aligned.returncode == 0, aligned.stderr
    launched = odfdist("launch", "--imu", bag, "--gnss", bag, "--grade", "tactical", "--json")
    assert launched.returncode == 0, launched.stderr
    a, r = json.loads(aligned.stdout), json.loads(launched.stdout)
    assert r["max_rel_diff"] <= 1e-9 and r["heading_deg"] == pytest.approx(a["heading_deg"], rel=0, abs=1e-9)
    assert r["gnss"]["fixes_used"] == a["gnss"]["fixes_used"]


def _epoch(rng, structure, i, epoch, steps, with_P):
    idx = structure.states[i]
    n = len(idx)
    F = rng.normal(size=(steps, n, n)) * 0.05
    Qc = np.array([np.diag(rng.uniform(0.1, 1.0, n)) for _ in range(steps)])
    m = len(structure.measurements[i])
    H = rng.normal(size=(m, n))
    G = rng.normal(size=(n, n))
    return wire.MotionEpoch(epoch, np.full(steps, 0.1), F, Qc, H, np.diag(rng.uniform(0.5, 2.0, m)),
                            G @ G.T + n * np.eye(n) if with_P else np.zeros((0, 0)))


def test_a_subsystem_answers_each_epoch_with_its_own_kalman_gain_and_never_applies_one_twice():
    """The subsystem's answer against the recursion written out here (Phi = I + F T + (F T)^2 / 2 +
    (F T)^3 / 6, Qd = Qc T + (F Qc + Qc F^T) T^2 / 2, K = P H^T inv(H P H^T + R) with the lever arm's
    consider rows zero, Joseph update) over three epochs of random blocks; a repeated epoch (the
    coordinator's nudge) gets the kept answer, the covariance unchanged; a restarted subsystem
    refuses an epoch without a covariance, an epoch out of order and blocks that do not fit."""
    rng = np.random.default_rng(7)
    structure = OdfStructure()
    names = structure.dec.subsystems[1].state_names
    lever = np.array([n.startswith("dl_") for n in names])
    assert lever.sum() == 3
    sub = MotionSubsystem(structure.consider[1])
    first = _epoch(rng, structure, 1, 1, 3, True)
    P = first.P
    for epoch in (1, 2, 3):
        body = first if epoch == 1 else _epoch(rng, structure, 1, epoch, 2, False)
        for F, Qc, T in zip(body.F, body.Qc, body.T):
            FT = F * T        # Phi to the third order, Qd to the second, as the error model discretizes
            Phi = np.eye(len(F)) + FT + FT @ FT / 2.0 + FT @ FT @ FT / 6.0
            Qd = Qc * T + (F @ Qc + Qc @ F.T) * T * T / 2.0
            P = Phi @ P @ Phi.T + Qd
        K = P @ body.H.T @ np.linalg.inv(body.H @ P @ body.H.T + body.R)
        K[lever] = 0.0
        I_KH = np.eye(len(P)) - K @ body.H
        P = I_KH @ P @ I_KH.T + K @ body.R @ K.T
        answer = sub.answer(body)
        assert answer.error == "" and answer.epoch == epoch
        np.testing.assert_allclose(answer.K, K, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(answer.P, P, rtol=1e-10, atol=1e-12)
        again = sub.answer(body)
        assert again is answer and np.array_equal(sub.own.P, answer.P)
    assert sub.answer(_epoch(rng, structure, 1, 9, 1, False)).error.startswith("epoch 9 after 3")
    restarted = MotionSubsystem()
    assert restarted.answer(_epoch(rng, structure, 1, 4, 1, False)).error == "no covariance"
    bad = _epoch(rng, structure, 1, 4, 1, True)
    wrong = wire.MotionEpoch(4, bad.T, bad.F[:, :5], bad.Qc, bad.H, bad.R, bad.P)
    assert "do not fit 19 states" in restarted.answer(wrong).error
    assert restarted.refused == {"state": 1, "shape": 1} and restarted.own is None


def test_only_the_coordinator_sends_epochs_and_only_subsystem_i_answers_on_its_key():
    """The keys' sender rule for a moving-base run (keys.sender_fits): an epoch from anyone but the
    coordinator, or an answer on gain/reply/1 from subsystem-2, is not acted on."""
    root = "odf/r"

    def message(kind, sender):
        body = {"motion_epoch": wire.MotionEpoch(1, np.zeros(0), np.zeros((0, 9, 9)), np.zeros((0, 9, 9)),
                                                 np.zeros((3, 9)), np.eye(3)),
                "motion_gain": wire.MotionGain(1, np.zeros((9, 3)), np.eye(9), 0.0, "")}[kind]
        return wire.Message("r", 1, sender, 0, body, 0)

    assert sender_fits(message("motion_epoch", "coordinator"), f"{root}/gain/request/1")
    assert not sender_fits(message("motion_epoch", "subsystem-2"), f"{root}/gain/request/1")
    assert sender_fits(message("motion_gain", "subsystem-1"), f"{root}/gain/reply/1")
    assert not sender_fits(message("motion_gain", "subsystem-2"), f"{root}/gain/reply/1")


@pytest.mark.parametrize("extra, needle", [
    ((), "--grade: give the sensor's grade with --gnss"),
    (("--grade", "mems", "--check", "off"), "--check off: a moving-base run checks every GNSS epoch"),
    (("--grade", "mems", "--system", "chain:n=10,k=2"), "--system chain:n=10,k=2: not for a moving-base run"),
    (("--grade", "mems", "--mode", "fixed"), "--mode fixed: not for a moving-base run"),
    (("--grade", "mems", "--lat-deg", "45"), "--lat-deg: with --gnss the place comes from the GNSS"),
    (("--grade", "mems", "--gnss-latency-s", "5"), "--gnss-latency-s: 5 must be <= 2"),
    (("--grade", "mems", "--lever-arm-m", "1,2"), "--lever-arm-m: '1,2' is not 3"),
    (("--grade", "nonesuch"), "--grade: 'nonesuch' is neither a preset"),
])
def test_a_moving_base_run_refuses_what_it_cannot_take_in_one_line_before_any_process(drive, capsys, extra, needle):
    """Each refusal names the option and its value, with no traceback and no process started."""
    from odfdist.cli import main

    code = main(["launch", "--imu", str(drive[0]), "--gnss", str(drive[1]), *extra])
    err = capsys.readouterr().err.strip()
    assert code != 0 and len(err.splitlines()) == 1 and "Traceback" not in err and needle in err, err


def test_a_moving_base_run_of_a_vehicle_that_never_moves_is_refused_before_any_process(drive, tmp_path, capsys):
    """GNSS standing still (the drive's first 20 s, at rest): heading needs motion, said in one line."""
    from odfdist.cli import main

    rows = open(drive[1]).read().splitlines()
    still = tmp_path / "still.gnss.csv"
    still.write_text("\n".join(rows[:100]) + "\n")
    code = main(["launch", "--imu", str(drive[0]), "--gnss", str(still), "--grade", "mems", "--end-s", "19.5"])
    err = capsys.readouterr().err.strip()
    assert code != 0 and len(err.splitlines()) == 1 and "heading needs motion" in err, err


def test_lost_and_repeated_messages_of_a_moving_base_run_leave_it_exact(short_drive):
    """Test-only faults (ODFDIST_FAULT_DROP, _DUPLICATE) on every service's messages: epochs and
    answers lost are published again (the nudge) and answered from the kept answer, never applied
    twice; repeated answers are counted stale; the run ends with the answer of the run without
    faults, exact."""
    done = odfdist("launch", "--imu", short_drive[0], "--gnss", short_drive[1], "--grade", "mems", "--json",
                   env={"ODFDIST_FAULT_DROP": "motion_epoch=0.02,motion_gain=0.02",
                        "ODFDIST_FAULT_DUPLICATE": "motion_gain=0.03,motion_epoch=0.03", "ODFDIST_FAULT_SEED": "5"})
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    t = report["timing"]
    assert t["nudges"] >= 3 and t["stale_answers"] >= 3 and report["max_rel_diff"] <= 1e-9
    assert report["heading_deg"] == pytest.approx(short_drive[2]["heading_deg"], rel=0, abs=1e-9)
    assert all(s["epochs"] == report["steps"] for s in report["subsystems"])   # each epoch applied once
