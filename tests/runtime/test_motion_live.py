"""A live moving-base run over a real router: ``imu-sim --drive figure-eight --publish ros2:/imu/data``
in one process (the IMU as sensor_msgs/Imu, the GNSS as NavSatFix and TwistWithCovarianceStamped on
/fix and /fix_velocity, rmw_zenoh keys), ``launch --imu ros2:/imu/data --gnss ros2:/fix,/fix_velocity``
in another.  The subsystems' contracted gains equal the in-process ODF on the spools; ``align`` of the
spools in a third process gives the same attitude; the spools hold the simulated samples and fixes;
the attitude is within 3 sigma of the drive's truth; what cannot be a live moving-base run is refused
in one line."""

import json
import subprocess
import sys

import numpy as np
import pytest

from odfdist.imu.drive import drive_truth, profile, simulate_drive
from odfdist.imu.gradesource import load_grade

from .livestream import launch_beside_publisher

SEED, SPEED, DURATION_S = 4, 10, 55.0     # of the 70 s drive: 1.5 s of the publisher for launch to subscribe


def test_a_live_drive_aligns_in_motion_over_processes_as_align_aligns_its_spools(router, tmp_path):
    endpoint, _ = router
    run_dir = tmp_path / "run"
    returncode, out, err = launch_beside_publisher(
        ("--router", endpoint, "--imu", "ros2:/imu/data", "--gnss", "ros2:/fix,/fix_velocity", "--grade", "mems",
         "--duration-s", DURATION_S, "--log-dir", run_dir, "--json", "--timeout-s", 120),
        ("--drive", "figure-eight", "--grade", "mems", "--seed", SEED, "--publish", "ros2:/imu/data", "--connect",
         endpoint, "--speed", SPEED))
    assert returncode == 0, err
    report = json.loads(out)
    stream = report["stream"]
    assert report["kind"] == "motion" and report["timing"]["paced_by_stream"]
    assert report["max_rel_diff"] <= 1e-9 and report["gain_max_rel_diff"] <= 1e-9
    assert report["steps"] == report["steps_planned"] > 0 and report["gnss"]["fixes_used"] > 180
    assert stream["ended"].startswith("--duration-s") and stream["aligned_s"] == pytest.approx(DURATION_S, abs=0.011)
    assert "refused" not in stream["imu"] + stream["gnss"] and stream["late_fixes"] == 0
    assert "on 0/fix/sensor_msgs::msg::dds_::NavSatFix_/*" in stream["gnss"]

    # the spools: the simulated drive's samples and fixes from the first one the coordinator heard
    truth = drive_truth(profile("figure-eight"), 100.0, 45.0, 10.0, 100.0, 135.0)
    sim = simulate_drive(truth, load_grade("mems"), SEED)
    rows = np.loadtxt(run_dir / "stream.csv", delimiter=",", skiprows=1)
    first = int(np.argmin(np.abs(sim.imu.gyro[:, 0] - rows[0, 1]) + np.abs(sim.imu.gyro[:, 1] - rows[0, 2])))
    n = len(rows)
    np.testing.assert_array_equal(rows[:, 1:4], sim.imu.gyro[first:first + n])
    np.testing.assert_array_equal(rows[:, 4:7], sim.imu.accel[first:first + n])
    t0 = sim.imu.time_s[first]
    fixes = np.loadtxt(run_dir / "stream.gnss.csv", delimiter=",", skiprows=1)
    k = np.searchsorted(sim.gnss.time_s, fixes[0, 0] + t0 - 1e-6)
    m = len(fixes)
    np.testing.assert_allclose(fixes[:, 0] + t0, sim.gnss.time_s[k:k + m], rtol=0, atol=1e-8)
    np.testing.assert_array_equal(fixes[:, 1:4], np.column_stack([sim.gnss.lat_deg, sim.gnss.lon_deg,
                                                                  sim.gnss.height_m])[k:k + m])
    np.testing.assert_allclose(fixes[:, 4:7], sim.gnss.vel_ned_m_s[k:k + m], rtol=0, atol=1e-15)

    # align of the spools in another process: the same answer
    aligned = subprocess.run([sys.executable, "-m", "odfdist", "align", str(run_dir / "stream.csv"), "--gnss",
                              str(run_dir / "stream.gnss.csv"), "--grade", "mems", "--filter", "odf", "--passes", "1", "--end-s",
                              repr(stream["aligned_s"]), "--json"], capture_output=True, text=True, timeout=120)
    assert aligned.returncode == 0, aligned.stderr
    offline = json.loads(aligned.stdout)
    for key in ("roll_deg", "pitch_deg", "heading_deg"):
        assert report[key] == pytest.approx(offline[key], rel=0, abs=1e-9)
        assert report["kalman"][key] == pytest.approx(offline["kalman"][key], rel=0, abs=1e-9)
    for axis in ("roll", "pitch", "heading"):
        assert report["sigma_deg"][axis] == pytest.approx(offline["sigma_deg"][axis], rel=1e-9)

    # the truth at the last step, the last whole 0.1 s step of the samples aligned (the spool's t is the drive's t0 + t)
    end = int(round((t0 + np.floor(stream["aligned_s"] * 10.0 + 1e-6) / 10.0) * 100.0))
    error = np.array([report["roll_deg"], report["pitch_deg"], report["heading_deg"]]) - truth.euler_deg[end]
    error[2] = (error[2] + 180.0) % 360.0 - 180.0
    sigma = np.array([report["sigma_deg"][a] for a in ("roll", "pitch", "heading")])
    assert np.all(np.abs(error) <= 3.0 * sigma), (error, sigma)


@pytest.mark.parametrize("gnss, imu, needle", [
    ("ros2:/fix", "ros2:/imu/data", "--gnss ros2:/fix: a live GNSS is ros2:FIX,VELOCITY"),
    ("drive.gnss.csv", "ros2:/imu/data", "--gnss drive.gnss.csv: give the IMU with --imu, a recorded log"),
    ("ros2:/fix,/fix_velocity", "drive.csv", "a live stream beside the live GNSS"),
    ("ros2:/fix,fix_velocity", "ros2:/imu/data", "'fix_velocity' is not an absolute ROS 2 topic name"),
])
def test_what_cannot_be_a_live_moving_base_run_is_refused_in_one_line(capsys, gnss, imu, needle):
    from odfdist.cli import main

    code = main(["launch", "--imu", imu, "--gnss", gnss, "--grade", "mems"])
    err = capsys.readouterr().err.strip()
    assert code != 0 and len(err.splitlines()) == 1 and "Traceback" not in err and needle in err, err
