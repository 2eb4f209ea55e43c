"""Aligning an IMU at rest: readers, coarse alignment, mechanization and fine alignment, checked
against python-ins (another tool), a log gnss-ins-sim wrote, closed forms and Monte Carlo."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from odfdist.cli import main
from odfdist.imu.align import (
    AlignmentOptions,
    angle_error_deg,
    prepare_alignment,
    run_filter,
    static_limits_deg,
    summarize,
)
from odfdist.imu.coarse import attitude_from_vectors, euler_deg
from odfdist.imu.grade import PRESETS, Grade
from odfdist.imu.log import ImuLog, read_log
from odfdist.imu.simulate import (
    StationaryTrajectory,
    simulate_stationary,
    stationary_draws,
    write_log,
)
from odfdist.model.earth import EARTH_RATE_RAD_S, normal_gravity

DATA = Path(__file__).resolve().parents[1] / "data" / "gnss-ins-sim-static-48N"
NAV = PRESETS["navigation"]


def as_log(sim, source="sim") -> ImuLog:
    from odfdist.imu.log import Truth

    t = sim.trajectory
    return ImuLog(sim.time_s, sim.gyro, sim.accel, sim.sensor_type, source, "sim",
                  Truth(t.roll_deg, t.pitch_deg, t.heading_deg % 360, t.lat_deg, t.lon_deg, t.height_m))


def align(sim, grade=NAV, names=("odf", "kalman"), gain="time-varying", coarse_s=60.0, every=1):
    t = sim.trajectory
    prep = prepare_alignment(as_log(sim), AlignmentOptions(t.lat_deg, t.lon_deg, t.height_m, grade, 10.0, coarse_s))
    return prep, {n: summarize(prep, run_filter(prep, n, gain), every) for n in names}


# ---------------------------------------------------------------- against python-ins
def test_normal_gravity_agrees_with_python_ins():
    earth = pytest.importorskip("pyins.earth")
    for lat, h in ((0, 0), (48.1, 520), (-33.9, 20), (75, 3000)):
        assert normal_gravity(lat, h) == pytest.approx(earth.gravity(lat, h), rel=1e-6)


def test_ideal_readings_agree_with_python_ins_generate_imu():
    sim = pytest.importorskip("pyins.sim")
    for lat, rph in ((45.0, (1.0, -2.0, 135.0)), (-35.0, (-4.0, 3.0, 290.0)), (10.0, (0.0, 0.0, 20.0))):
        t = np.arange(0, 2, 0.01)
        _, imu = sim.generate_imu(t, np.tile([lat, 10.0, 100.0], (len(t), 1)), np.tile(rph, (len(t), 1)),
                                  sensor_type="rate")
        w, f = StationaryTrajectory(lat, 10.0, 100.0, *rph).ideal_rates()
        np.testing.assert_allclose(imu[["gyro_x", "gyro_y", "gyro_z"]].values.mean(axis=0), w, atol=2e-9)
        np.testing.assert_allclose(imu[["accel_x", "accel_y", "accel_z"]].values.mean(axis=0), f, atol=1e-4)


# ---------------------------------------------------------------- readers
def test_the_gnss_ins_sim_log_reads_with_its_conventions_and_aligns():
    log = read_log(DATA)
    assert log.format == "gnss-ins-sim" and log.samples == 6000 and log.sensor_type == "rate"
    assert log.dt_s == pytest.approx(0.02)
    assert (log.truth.heading_deg, log.truth.pitch_deg, log.truth.roll_deg) == pytest.approx((75.0, 0.8, -1.2))
    assert log.truth.lat_deg == pytest.approx(48.1)
    # its accelerometer reads about -g on z when level, its gyro includes the Earth rate
    assert log.accel.mean(axis=0)[2] == pytest.approx(-9.80, abs=0.01)
    assert np.linalg.norm(log.gyro.mean(axis=0)) == pytest.approx(EARTH_RATE_RAD_S, rel=0.05)
    grade = Grade("gnss-ins-sim", 0.005, 0.002, 50.0, 10.0)   # the figures the log was made with
    prep = prepare_alignment(log, AlignmentOptions(48.1, 11.6, 520.0, grade, 10.0, 20.0))
    result = summarize(prep, run_filter(prep, "kalman", "time-varying"))
    err = angle_error_deg(result.attitude.euler_deg, [-1.2, 0.8, 75.0])
    assert np.all(np.abs(err) < 3 * result.attitude.sigma_deg), (err, result.attitude.sigma_deg)


@pytest.mark.parametrize("fmt, suffix, sensor_type", [
    ("csv", ".csv", "rate"), ("csv", ".csv", "increment"), ("gnss-ins-sim", "", "rate"),
    ("psins", ".txt", "increment"), ("psins", ".npy", "increment"), ("psins", ".mat", "increment"),
])
def test_each_format_round_trips_through_its_writer_and_auto_detection(tmp_path, fmt, suffix, sensor_type):
    sim = simulate_stationary(StationaryTrajectory(-30.0, 150.0, 50.0, 2.0, -1.0, 250.0), NAV, 30.0, 50.0, 7,
                              sensor_type)
    path = write_log(sim, fmt, tmp_path / f"log{suffix}", NAV, 7)
    log = read_log(path, "auto", sensor_type if fmt == "csv" else None)
    assert log.format == fmt and log.sensor_type == sensor_type
    np.testing.assert_allclose(log.time_s, sim.time_s, atol=1e-12)
    np.testing.assert_allclose(log.gyro, sim.gyro, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(log.accel, sim.accel, rtol=1e-12, atol=1e-15)
    assert (log.truth.roll_deg, log.truth.pitch_deg, log.truth.heading_deg, log.truth.lat_deg) == (2.0, -1.0, 250.0, -30.0)


def test_csv_units_in_the_header_are_honoured(tmp_path):
    sim = simulate_stationary(StationaryTrajectory(45.0, 0.0, 0.0, 0.0, 0.0, 10.0), NAV, 10.0, 10.0, 1)
    path = tmp_path / "units.csv"
    table = np.column_stack([sim.time_s, np.degrees(sim.gyro) * 3600, sim.accel / 9.80665])
    np.savetxt(path, table, delimiter=",", comments="",
               header="time (s),gyro_x (deg/h),gyro_y (deg/h),gyro_z (deg/h),accel_x (g),accel_y (g),accel_z (g)")
    log = read_log(path)
    np.testing.assert_allclose(log.gyro, sim.gyro, rtol=1e-12)
    np.testing.assert_allclose(log.accel, sim.accel, rtol=1e-12)


def write_csv(path, rows, header="time,gyro_x,gyro_y,gyro_z,accel_x,accel_y,accel_z"):
    np.savetxt(path, rows, delimiter=",", header=header, comments="")
    return str(path)


def good_rows(n=400, dt=0.01):
    t = np.arange(n) * dt
    return np.column_stack([t, np.full((n, 3), 1e-5), np.tile([0.0, 0.0, -9.81], (n, 1))])


@pytest.mark.parametrize("mutate, needle", [
    (lambda r: r, None),
    (lambda r: r[:, [0, 1, 2, 4, 5, 6]], "no column 'gyro_z'"),
    (lambda r: _set(r, (5, 2), np.nan), "row 7, column 'gyro_y': nan"),
    (lambda r: _set(r, (9, 0), r[8, 0]), "time does not increase at sample 9"),
    (lambda r: np.delete(r, range(100, 103), axis=0), "a gap at sample 100"),
    (lambda r: np.column_stack([r[:, :4], r[:, 4:] / 9.80665]), "is it in g?"),
    (lambda r: np.column_stack([r[:, :4], r[:, 4:] * 0.01]), "increments read as rates? `sensor_type` increment"),
])
def test_bad_logs_get_one_line_naming_the_file_and_the_value(tmp_path, mutate, needle):
    rows = mutate(good_rows())
    header = "time,gyro_x,gyro_y,gyro_z,accel_x,accel_y,accel_z"
    if rows.shape[1] == 6:
        header = "time,gyro_x,gyro_y,accel_x,accel_y,accel_z"
    path = write_csv(tmp_path / "bad.csv", rows, header)
    if needle is None:
        assert read_log(path).samples == 400
        return
    with pytest.raises(ValueError) as info:
        read_log(path)
    assert needle in str(info.value) and path in str(info.value) and "\n" not in str(info.value)


def _set(rows, where, value):
    rows = rows.copy()
    rows[where] = value
    return rows


def test_a_log_too_short_for_the_alignment_is_named(capsys, tmp_path):
    path = write_csv(tmp_path / "short.csv", good_rows(400))
    code = main(["align", path, "--lat-deg", "45", "--lon-deg", "0", "--height-m", "0", "--coarse-s", "3.5"])
    err = capsys.readouterr().err
    assert code == 2 and "--coarse-s: 3.5 s leaves" in err and len(err.strip().splitlines()) == 1


# ---------------------------------------------------------------- coarse alignment
@pytest.mark.parametrize("lat", [60.0, 5.0, -5.0, -60.0])
@pytest.mark.parametrize("heading", [10.0, 100.0, 190.0, 280.0, 359.0])
def test_coarse_alignment_recovers_any_heading_and_tilt_from_perfect_sensors(lat, heading):
    traj = StationaryTrajectory(lat, 0.0, 300.0, -4.0, 6.0, heading)
    w, f = traj.ideal_rates()
    est = euler_deg(attitude_from_vectors(f, w, traj.place))
    np.testing.assert_allclose(angle_error_deg(est, [-4.0, 6.0, heading % 360]), 0.0, atol=1e-7)


# ---------------------------------------------------------------- fine alignment
def draws(count):
    """Seeded places and attitudes: both hemispheres, headings in all four quadrants, tilts of a few deg."""
    return stationary_draws(count, 2026)


def test_fifty_navigation_grade_logs_errors_within_3_sigma_in_95_percent():
    """Per filter and angle: |error| <= 3 sigma in at least 95% of 50 seeded 5-minute logs (a Gaussian
    gives 99.7%); and the sigma is honest, not inflated: the mean squared error over sigma^2 is
    between 0.5 and 1.6 (its 90% range for 50 draws is about 0.7 to 1.3)."""
    ratios = {name: [] for name in ("odf", "kalman")}
    for seed, traj in draws(50):
        sim = simulate_stationary(traj, NAV, 300.0, 20.0, seed, "rate" if seed % 2 else "increment")
        _, results = align(sim, every=10**9)
        for name, r in results.items():
            err = angle_error_deg(r.attitude.euler_deg, [traj.roll_deg, traj.pitch_deg, traj.heading_deg % 360])
            ratios[name].append(err / r.attitude.sigma_deg)
    for name, r in ratios.items():
        r = np.array(r)
        inside = (np.abs(r) <= 3).mean(axis=0)
        assert np.all(inside >= 0.95), (name, inside)
        nees = (r ** 2).mean(axis=0)
        assert np.all((0.5 < nees) & (nees < 1.6)), (name, nees)


def test_the_kalman_heading_sigma_follows_the_closed_form_and_its_static_limit():
    """After T s at rest, the heading variance is the gyro-bias limit squared plus the angle random
    walk's share, (ARW / (Omega cos L))^2 / T; with ten minutes of a navigation-grade IMU at 45 deg
    the noise share still dominates, so sigma is about 1.7 times the static limit, not near it."""
    traj = StationaryTrajectory(45.0, 10.0, 100.0, 1.0, -2.0, 135.0)
    sim = simulate_stationary(traj, NAV, 600.0, 20.0, 11)
    prep, results = align(sim, names=("kalman",), every=10**9)
    sigma = results["kalman"].attitude.sigma_deg[2]
    limit = static_limits_deg(prep)["heading"]
    noise = math.degrees(NAV.arw_rad_rt_s / (EARTH_RATE_RAD_S * math.cos(math.radians(45.0)))) / math.sqrt(600.0)
    assert sigma == pytest.approx(math.hypot(limit, noise), rel=0.1)
    assert 1.3 < sigma / limit < 2.2
    level = results["kalman"].attitude.sigma_deg[0]
    assert level == pytest.approx(static_limits_deg(prep)["level"], rel=0.05)   # the level limit is reached


@pytest.mark.parametrize("grade", ["navigation", "tactical"])
def test_a_30_minute_log_keeps_the_errors_inside_3_sigma_throughout(grade):
    """Feed-forward: the mechanization runs uncorrected for 30 min; the linear model must hold all
    along (errors inside 3 sigma at every step), also with a tactical grade's degrees of heading error."""
    traj = StationaryTrajectory(-40.0, 20.0, 10.0, 3.0, -3.0, 222.0)
    sim = simulate_stationary(traj, PRESETS[grade], 1800.0, 20.0, 5)
    _, results = align(sim, PRESETS[grade], every=10)
    truth = [traj.roll_deg, traj.pitch_deg, traj.heading_deg]
    for r in results.values():
        err = angle_error_deg(r.history_euler_deg, truth)
        assert np.all(np.abs(err) <= 3 * r.history_sigma_deg), (r.filter, np.abs(err / r.history_sigma_deg).max(0))


def test_the_odf_is_close_to_the_kalman_filter_and_both_beat_the_coarse_alignment():
    traj = StationaryTrajectory(50.0, 5.0, 0.0, 0.5, 1.5, 60.0)
    sim = simulate_stationary(traj, NAV, 600.0, 20.0, 3)
    prep, results = align(sim, names=("odf", "kalman", "ordinary", "federated"), every=10**9)
    kalman = results["kalman"].attitude.sigma_deg
    for name, r in results.items():
        # the Kalman filter is optimal: no filter's actual sigma is below it
        assert np.all(r.attitude.sigma_deg >= kalman * (1 - 1e-6)), name
        assert r.attitude.sigma_deg[2] < prep.coarse_sigma_deg[2] / 2
    assert results["odf"].attitude.sigma_deg[2] < 1.25 * kalman[2]


def test_fixed_gains_need_bias_processes_and_then_run():
    traj = StationaryTrajectory(30.0, 5.0, 0.0, 0.5, 1.5, 300.0)
    sim = simulate_stationary(traj, NAV, 300.0, 20.0, 3)
    with pytest.raises(ValueError, match="random constants"):
        align(sim, gain="fixed")
    markov = Grade("gm", 0.0035, 0.002, 25.0, 5.0, gyro_bias_tau_s=3600.0, accel_bias_tau_s=3600.0)
    sim = simulate_stationary(traj, markov, 300.0, 20.0, 3)
    _, results = align(sim, markov, names=("odf",), gain="fixed")
    r = results["odf"]
    err = angle_error_deg(r.attitude.euler_deg, [0.5, 1.5, 300.0])
    assert r.gain == "fixed" and np.all(np.abs(err) < 4 * r.attitude.sigma_deg)


# ---------------------------------------------------------------- the command
def test_align_json_holds_the_documented_keys_and_truth_error(capsys, tmp_path):
    assert main(["imu-sim", str(tmp_path / "log.csv"), "--duration-s", "180", "--rate-hz", "50", "--seed", "2"]) == 0
    capsys.readouterr()
    assert main(["align", str(tmp_path / "log.csv"), "--json", "--out", str(tmp_path / "out")]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("roll_deg", "pitch_deg", "heading_deg", "sigma_deg", "coarse", "limits_deg", "gyro_drift_ned_deg_h",
                "accel_bias_ne_ug", "filter", "samples", "duration_s", "wall_s", "truth_error_deg", "kalman"):
        assert key in out, key
    assert 0 <= out["heading_deg"] < 360 and len(out["gyro_drift_ned_deg_h"]) == 3
    assert len(out["accel_bias_ne_ug"]) == 2 and out["samples"] == 9001
    assert (tmp_path / "out" / "attitude.png").stat().st_size > 10_000
    history = np.genfromtxt(tmp_path / "out" / "history-odf.csv", delimiter=",", names=True)
    assert history["heading_deg"][-1] == pytest.approx(out["heading_deg"])


def test_a_tactical_grade_says_it_cannot_gyrocompass(capsys, tmp_path):
    assert main(["imu-sim", str(tmp_path / "t.csv"), "--duration-s", "120", "--rate-hz", "20",
                 "--grade", "tactical"]) == 0
    capsys.readouterr()
    assert main(["align", str(tmp_path / "t.csv"), "--grade", "tactical", "--coarse-s", "30"]) == 0
    assert "cannot gyrocompass" in capsys.readouterr().out


def test_the_gyro_drift_estimates_are_honest_for_a_gyrocompassing_grade():
    """North and down gyro drift (NED) against the drawn biases, over 15 half-hour navigation-grade
    logs: the mean of (error / sigma)^2 is about 1 (the east drift is not observable at rest)."""
    z = []
    for seed, traj in stationary_draws(15, 3):
        sim = simulate_stationary(traj, NAV, 1800.0, 10.0, seed)
        prep, results = align(sim, names=("kalman",), every=10**9)
        r = results["kalman"]
        truth = traj.attitude.apply(sim.gyro_bias_rad_s) * 180 / math.pi * 3600
        z.append((r.gyro_drift_ned_deg_h - truth) / r.gyro_drift_sigma_deg_h)
    nees = (np.array(z) ** 2).mean(axis=0)
    assert 0.3 < nees[0] < 2.5 and 0.3 < nees[2] < 2.5, nees
