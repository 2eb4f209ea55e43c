"""Alignment in motion aided by GNSS (imu.drive, imu.navigation, imu.aided): the simulated drive's
readings against python-ins' independent differentiation of the same trajectory, the strapdown
against the trajectory it integrates, and the filter's answer against the truth within its own
1 sigma, over seeds, for the issue's MEMS IMU and a navigation-grade one."""

import json
import subprocess
import sys

import numpy as np
import pytest
import scipy.stats

from odfdist.errors import InputError
from odfdist.imu.aided import AidedOptions, align_in_motion
from odfdist.imu.drive import Segment, drive_truth, profile, simulate_drive
from odfdist.imu.grade import Grade
from odfdist.imu.navigation import Navigator
from odfdist.imu.samples import ImuLog
from odfdist.imu.strapdown import combine, sample_increments

MEMS = Grade("mems-drive", 30.0, 0.15, 1000.0, 100.0)        # the issue's: tens of deg/h, 0.15 deg/rt-h, 1 mg
NAVIGATION = Grade("navigation", 0.0035, 0.002, 25.0, 5.0)


@pytest.fixture(scope="module")
def car():
    return drive_truth(profile("car"), 100.0, 45.0, 10.0, 100.0, 30.0)


def heading_wrapped(e):
    e = np.array(e, dtype=float)
    e[..., 2] = (e[..., 2] + 180.0) % 360.0 - 180.0
    return e


def test_the_drives_readings_equal_python_ins_differentiation_of_its_trajectory(car):
    """pyins.sim.generate_imu differentiates the trajectory (positions, velocities, attitude) by
    splines: its gyro equals ours to 1e-9 rad/s and its accelerometer to 3e-4 m/s^2 (its splines'
    own smoothing; the Coriolis term is 7.7e-4 here, the transport rate's 3.5e-5 per axis at most,
    gravity 9.8) away from the instants the controls change."""
    import pyins.sim

    lla = np.column_stack([car.lat_deg, car.lon_deg, car.height_m])
    _, imu = pyins.sim.generate_imu(car.time_s, lla, car.euler_deg, car.vel_ned_m_s, sensor_type="rate")
    bounds = np.concatenate([[0.0], np.cumsum([s.duration_s for s in profile("car")])])
    far = np.all(np.abs(car.time_s[:, None] - bounds[None, :]) > 0.15, axis=1)
    far[:10] = far[-10:] = False
    gyro = imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()
    accel = imu[["accel_x", "accel_y", "accel_z"]].to_numpy()
    assert np.abs(gyro - car.gyro_rad_s)[far].max() < 1e-9
    assert np.abs(accel - car.accel_m_s2)[far].max() < 3e-4
    # and the drive does what its profile says: 90 deg right, 90 left, 48 right (slalom nets zero), then 90 more
    assert car.euler_deg[-1, 2] == pytest.approx((30.0 + 90 - 90 + 90) % 360, abs=1e-9)


def test_the_strapdown_follows_the_trajectory_it_integrates(car):
    """Perfect readings through the navigation equations: after five minutes of the car's drive the
    attitude within 1e-4 deg, the velocity 0.02 m/s, the position 0.3 m of the truth (what is left is
    the trapezoid of a rate that jumps where the controls change)."""
    log = ImuLog(car.time_s, car.gyro_rad_s, car.accel_m_s2, "rate", "drive", "csv")
    theta, dv, _ = sample_increments(log)
    phi, dv_b0 = combine(theta, dv, 10)
    start = np.array([[np.cos(np.radians(30.0)), -np.sin(np.radians(30.0)), 0.0],
                      [np.sin(np.radians(30.0)), np.cos(np.radians(30.0)), 0.0], [0.0, 0.0, 1.0]])
    nav = Navigator(start, car.vel_ned_m_s[0], np.radians(45.0), np.radians(10.0), 100.0, 0.1)
    for k in range(len(phi)):
        nav.advance(phi[k], dv_b0[k])
    end = 10 * len(phi)
    assert np.abs(heading_wrapped(nav.euler_deg() - car.euler_deg[end])).max() < 1e-4
    assert np.abs(nav.velocity - car.vel_ned_m_s[end]).max() < 0.02
    north = np.radians(np.degrees(nav.lat_rad) - car.lat_deg[end]) * 6.37e6
    east = np.radians(np.degrees(nav.lon_rad) - car.lon_deg[end]) * 6.39e6 * np.cos(np.radians(45.0))
    assert abs(north) < 0.3 and abs(east) < 0.3 and abs(nav.height_m - 100.0) < 0.3


def _errors(truth, grade, seeds):
    out = []
    for seed in seeds:
        sim = simulate_drive(truth, grade, seed)
        result = align_in_motion(sim.imu, sim.gnss, AidedOptions(grade))
        out.append((heading_wrapped(result.euler_deg[-1] - truth.euler_deg[-1]), result.sigma_deg[-1], result))
    return out


def test_a_mems_car_drive_aligns_within_its_own_sigma_over_seeds(car):
    """The issue's MEMS IMU (30 deg/h, 0.15 deg/rt-h, 1 mg) and 5 Hz GNSS (1 m, 0.05 m/s) on a five-minute
    car drive: heading 1 sigma <= 0.5 deg; over six seeds the squared errors over the filter's own
    variances (roll, pitch, heading) sum to a chi-square with 18 degrees of freedom: inside its
    0.1 % and 99.9 % quantiles (neither optimistic nor needlessly pessimistic)."""
    runs = _errors(car, MEMS, range(6))
    for error, sigma, result in runs:
        assert sigma[2] <= 0.5
        assert np.all(np.abs(error) <= 3.0 * sigma)
        assert result.coarse.end_s >= 20.0     # the car stands for 20 s: heading not claimed before it moves
    nees = sum(float(np.sum((error / sigma) ** 2)) for error, sigma, _ in runs)
    dof = 3 * len(runs)
    assert scipy.stats.chi2.ppf(0.001, dof) <= nees <= scipy.stats.chi2.ppf(0.999, dof)


def test_a_navigation_grade_drive_finds_heading_to_a_tenth_of_a_degree(car):
    """The same drive with a navigation-grade IMU: heading 1 sigma <= 0.1 deg, the errors within 3 sigma."""
    for error, sigma, _ in _errors(car, NAVIGATION, range(2)):
        assert sigma[2] <= 0.1
        assert np.all(np.abs(error) <= 3.0 * sigma)


def test_heading_is_not_claimed_standing_still_and_fades_driving_straight():
    """A MEMS IMU that never moves: refused in one line (heading needs motion); driving straight at
    constant speed after a start, the heading's sigma grows again (unobservable without
    accelerations), while roll and pitch stay known."""
    still = drive_truth((Segment(60.0),), 100.0, 45.0)
    sim = simulate_drive(still, MEMS, 1)
    with pytest.raises(InputError, match="heading needs motion"):
        align_in_motion(sim.imu, sim.gnss, AidedOptions(MEMS))
    straight = drive_truth(profile("straight"), 100.0, 45.0, 10.0, 100.0, 75.0)
    result = align_in_motion(simulate_drive(straight, MEMS, 2).imu, simulate_drive(straight, MEMS, 2).gnss,
                             AidedOptions(MEMS))
    after_start = np.searchsorted(result.time_s, 20.0)
    assert result.sigma_deg[-1, 2] > 3.0 * result.sigma_deg[after_start:, 2].min()
    assert result.sigma_deg[-1, :2].max() < 0.2


def _gnss_rows(gnss, rows):
    from odfdist.imu.gnss import GnssLog

    return GnssLog.from_table(gnss.source, gnss.table()[rows], gnss.sigma_source)


@pytest.mark.parametrize("latency_s", [0.0, 0.13])
def test_a_stream_fed_in_any_chunks_aligns_to_the_bit_as_the_whole_log(latency_s):
    """InMotion fed as a live run feeds it (IMU rows in random chunks, each fix once it is due, the
    filter advanced to the last fix after every chunk, the heading searched for as the data come)
    gives the whole-log alignment's every step to the bit: the coarse window found over the fixes
    received so far is the one found in the whole log, and no step runs before its fixes are in.
    A fix that comes after the filter passed it is counted late and left out."""
    from odfdist.imu.aided import InMotion

    fig8 = drive_truth(profile("figure-eight"), 100.0, 45.0, 10.0, 100.0, 200.0)
    sim = simulate_drive(fig8, MEMS, 6)
    options = AidedOptions(MEMS, latency_s=latency_s)
    whole = align_in_motion(sim.imu, sim.gnss, options)
    imu, gnss = sim.imu, sim.gnss
    live = InMotion(options, imu.sensor_type, imu.time_s[0], imu.dt_s)
    rng = np.random.default_rng(0)
    i = f = 0
    while i < imu.samples:
        n = int(rng.integers(1, 60))
        live.add_samples(imu.time_s[i:i + n], imu.gyro[i:i + n], imu.accel[i:i + n])
        i += n
        due = int(np.searchsorted(gnss.time_s, imu.time_s[min(i, imu.samples) - 1], side="right"))
        assert live.add_fixes(_gnss_rows(gnss, slice(f, due))).all()
        f = due
        live.advance(gnss.time_s[f - 1] - latency_s if f else -np.inf)
        if live.coarse is None:
            assert "heading needs motion" in live.waiting_for or "fixes" in live.waiting_for \
                or "span" in live.waiting_for or "shorter" in live.waiting_for
    live.add_fixes(_gnss_rows(gnss, slice(f, None)))
    live.advance(np.inf)
    streamed = live.result()
    assert streamed.coarse.step == whole.coarse.step and streamed.fixes_used == whole.fixes_used
    for name in ("time_s", "euler_deg", "sigma_deg", "velocity_m_s", "gyro_bias_rad_s", "accel_bias_m_s2"):
        np.testing.assert_array_equal(getattr(streamed, name), getattr(whole, name), err_msg=name)
    assert streamed.position == whole.position
    # a fix older than the filter's last step is late: left out, counted
    assert not live.add_fixes(_gnss_rows(gnss, slice(gnss.fixes - 3, gnss.fixes))).any()


def test_imu_sim_drive_then_align_gnss_from_the_command_line(tmp_path):
    """The two commands a user runs: a simulated drive written as csv logs, aligned with --gnss; the
    JSON's attitude within 3 sigma of the truth file's."""
    imu = tmp_path / "drive.csv"
    run = [sys.executable, "-m", "odfdist"]
    subprocess.run(run + ["imu-sim", str(imu), "--drive", "figure-eight", "--grade", "tactical", "--seed", "3"],
                   check=True, capture_output=True)
    out = subprocess.run(run + ["align", str(imu), "--gnss", str(imu) + ".gnss.csv", "--grade", "tactical", "--json",
                                "--out", str(tmp_path / "out")], check=True, capture_output=True, text=True)
    payload = json.loads(out.stdout)
    truth = json.loads((tmp_path / "drive.csv.truth.json").read_text())
    for i, name in enumerate(("roll", "pitch", "heading")):
        error = (payload[f"{name}_deg"] - truth[f"{name}_deg"] + 180.0) % 360.0 - 180.0
        assert abs(error) <= 3.0 * payload["sigma_deg"][name]
    assert payload["heading_claimed_from_s"] >= 10.0 and payload["gnss"]["fixes_used"] > 0
    assert payload["filter"] == "odf" and payload["kalman"]["sigma_deg"]["heading"] <= payload["sigma_deg"]["heading"]
    history = np.loadtxt(tmp_path / "out" / "history.csv", delimiter=",", skiprows=1)
    assert history.shape[1] == 7 and np.allclose(history[-1, 4:], [payload["sigma_deg"][k] for k in
                                                                   ("roll", "pitch", "heading")], rtol=1e-6)
    assert (tmp_path / "out" / "history.png").stat().st_size > 10_000


def test_the_moving_base_decomposition_overlaps_in_attitude_and_velocity():
    """The ODF's subsystems (imu.aidedodf.SUBSYSTEMS): attitude with the gyro biases and velocity,
    navigation with attitude, velocity, position and the accelerometer biases; the velocity fixes
    go to both, the position fixes (attitude through the lever arm, position) to the second."""
    from odfdist.imu.aidedodf import MEASUREMENT_NAMES, OdfStructure

    dec = OdfStructure().dec
    first, second = (set(s.state_names) for s in dec.subsystems)
    assert first & second == {f"{b}_{a}" for b in ("psi", "dv") for a in "ned"}
    assert {"bg_x", "bg_y", "bg_z"} <= first - second and {"ba_x", "dp_n"} <= second - first
    assert [s.measurement_names for s in dec.subsystems] == [MEASUREMENT_NAMES[3:], MEASUREMENT_NAMES]


def test_the_odf_of_one_subsystem_holding_every_state_is_the_kalman_filter():
    """The ODF's machinery (each subsystem's block recursion, the contraction of eq. 3-13) with one
    subsystem of all 15 states gives the Kalman gain, step after step, to rounding: random error
    models, noise, measurement matrices and a covariance recursion of 30 steps."""
    from odfdist.imu.aidedodf import STATE_NAMES, KalmanGains, OdfGains, discrete

    rng = np.random.default_rng(4)
    G = rng.normal(size=(15, 15))
    P = G @ G.T
    odf, kalman = OdfGains(P, (STATE_NAMES,)), KalmanGains()
    for _ in range(30):
        F = rng.normal(size=(15, 15)) * 0.1
        Qc = np.diag(rng.uniform(0.1, 1.0, 15))
        Phi, Qd = discrete(F, Qc, 0.1)
        P = Phi @ P @ Phi.T + Qd
        odf.predict(F, Qc, 0.1)
        H = rng.normal(size=(6, 15))
        R = np.diag(rng.uniform(0.5, 2.0, 6))
        K_odf, K = odf.gain(P, H, R), kalman.gain(P, H, R)
        np.testing.assert_allclose(K_odf, K, rtol=0, atol=1e-9 * np.abs(K).max())
        I_KH = np.eye(15) - K @ H
        P = I_KH @ P @ I_KH.T + K @ R @ K.T


def test_the_odf_in_motion_is_honest_and_no_better_than_the_kalman_filter(car):
    """The ODF's gain (two overlapping subsystems) on the MEMS car drive: its 1 sigma is its gain's
    actual covariance, so the errors over four seeds sit inside its chi-square band, it is no smaller
    than the Kalman filter's on the same logs (the Kalman gain is the optimal one; 2 % for the two
    runs' different linearization points), and its heading sigma still meets the issue's 0.5 deg."""
    nees = 0.0
    for seed in range(4):
        sim = simulate_drive(car, MEMS, seed)
        odf = align_in_motion(sim.imu, sim.gnss, AidedOptions(MEMS, filter="odf"))
        kalman = align_in_motion(sim.imu, sim.gnss, AidedOptions(MEMS))
        error = heading_wrapped(odf.euler_deg[-1] - car.euler_deg[-1])
        nees += float(np.sum((error / odf.sigma_deg[-1]) ** 2))
        assert np.all(odf.sigma_deg[-1] >= 0.98 * kalman.sigma_deg[-1])
        assert odf.sigma_deg[-1, 2] <= 0.5
    assert scipy.stats.chi2.ppf(0.001, 12) <= nees <= scipy.stats.chi2.ppf(0.999, 12)


@pytest.fixture(scope="module")
def tactical_drive():
    truth = drive_truth(profile("figure-eight"), 100.0, 45.0, 10.0, 100.0, 30.0)
    return simulate_drive(truth, Grade("tactical", 1.0, 0.125, 1000.0, 50.0), 5)


@pytest.mark.parametrize("suffix", [".mcap", ".bag"])
def test_a_bags_navsatfix_and_velocity_align_as_the_csv_does(tmp_path, tactical_drive, suffix):
    """The drive written by rosbags as one bag (Imu on /imu/data in FLU, NavSatFix with its
    diagonal covariance on /fix, TwistWithCovarianceStamped in ENU on /fix_velocity; rosbag2 MCAP
    and ROS 1) read back as GNSS on the IMU's clock: the same fixes, velocities and sigmas as the
    simulation's to rounding, and the same alignment."""
    pytest.importorskip("rosbags")
    from odfdist.imu.drive import write_drive
    from odfdist.imu.gnssbag import read_gnss_rosbag
    from odfdist.imu.rosbag import read_rosbag

    path = write_drive(tactical_drive, tmp_path / f"drive{suffix}", Grade("tactical", 1.0, 0.125, 1000.0, 50.0), 5,
                       "figure-eight", "rosbag")[0]
    imu = read_rosbag(path)
    gnss = read_gnss_rosbag(path, imu.epoch_ns)
    want = tactical_drive.gnss
    assert gnss.fixes == want.fixes and gnss.sigma_source.startswith("the messages'")
    np.testing.assert_allclose(gnss.time_s, want.time_s, rtol=0, atol=2e-9)
    np.testing.assert_allclose(gnss.vel_ned_m_s, want.vel_ned_m_s, rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.c_[gnss.lat_deg, gnss.lon_deg], np.c_[want.lat_deg, want.lon_deg], rtol=0, atol=1e-12)
    np.testing.assert_allclose(gnss.sigma_pos_m, want.sigma_pos_m, rtol=1e-12)
    grade = Grade("tactical", 1.0, 0.125, 1000.0, 50.0)
    from_bag = align_in_motion(imu, gnss, AidedOptions(grade))
    direct = align_in_motion(tactical_drive.imu, want, AidedOptions(grade))
    np.testing.assert_allclose(from_bag.euler_deg[-1], direct.euler_deg[-1], rtol=0, atol=1e-5)


def test_a_bag_without_a_fix_or_with_two_velocity_topics_is_refused_in_one_line(tmp_path, tactical_drive):
    """A NavSatFix with status -1 (STATUS_NO_FIX) names its message and time; a bag with two
    velocity topics and none named lists them; GNSS from a bag needs the IMU's clock."""
    pytest.importorskip("rosbags")
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from odfdist.imu.gnssbag import read_gnss_rosbag, write_gnss_messages

    store = get_typestore(Stores.ROS2_JAZZY)
    gnss = tactical_drive.gnss
    folder = tmp_path / "two"
    with Writer(folder, version=9) as writer:
        write_gnss_messages(writer, store, gnss, 10**18, False)
        write_gnss_messages(writer, store, gnss, 10**18, False, "/fix2", "/vel2")
    with pytest.raises(InputError, match="holds 2 NavSatFix topics"):
        read_gnss_rosbag(folder, 10**18)
    with pytest.raises(InputError, match="'/nonesuch' is not a velocity topic"):
        read_gnss_rosbag(folder, 10**18, "/fix", "/nonesuch")
    with pytest.raises(InputError, match="same clock"):
        read_gnss_rosbag(folder, None, "/fix", "/fix_velocity")
    Fix = store.types["sensor_msgs/msg/NavSatFix"]
    Status, Header, Time = (store.types[t] for t in ("sensor_msgs/msg/NavSatStatus", "std_msgs/msg/Header",
                                                     "builtin_interfaces/msg/Time"))
    lost = tmp_path / "lost"
    with Writer(lost, version=9) as writer:
        write_gnss_messages(writer, store, gnss, 10**18, False, "/fix_good")
        conn = writer.add_connection("/fix", "sensor_msgs/msg/NavSatFix", typestore=store)
        for k in range(5):
            msg = Fix(header=Header(stamp=Time(sec=10**9 + k, nanosec=0), frame_id="gnss"),
                      status=Status(status=-1 if k == 3 else 0, service=1), latitude=45.0, longitude=10.0,
                      altitude=100.0, position_covariance=np.zeros(9), position_covariance_type=0)
            writer.write(conn, 10**18 + k * 10**9, store.serialize_cdr(msg, "sensor_msgs/msg/NavSatFix"))
    with pytest.raises(InputError, match=r"message 3 \(t = 3 s\): no fix \(status -1\)"):
        read_gnss_rosbag(lost, 10**18, "/fix", "/fix_velocity")
