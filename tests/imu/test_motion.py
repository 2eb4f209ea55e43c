"""Alignment in motion aided by GNSS (imu.drive, imu.motion): the simulated drive's readings
against python-ins' independent differentiation of the same trajectory, the strapdown against the
trajectory it integrates, the error model against the strapdown it linearizes, the IMU's own
stamps, and the filter's answer against the truth within its own 1 sigma over seeds, for grades
from navigation to consumer."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.stats
from scipy.spatial.transform import Rotation

from odfdist.errors import InputError
from odfdist.imu.drive import Receiver, Segment, drive_truth, profile, simulate_drive
from odfdist.imu.grade import PRESETS, Grade
from odfdist.imu.motion.attitude import wrap_deg
from odfdist.imu.motion.driver import InMotion, align_in_motion
from odfdist.imu.motion.errormodel import discrete, error_model, process_noise
from odfdist.imu.motion.navigation import Navigators
from odfdist.imu.motion.options import AidedOptions
from odfdist.imu.motion.states import CONSIDER, STATE_NAMES, STATES
from odfdist.imu.motion.timeline import Samples
from odfdist.imu.samples import ImuLog
from odfdist.imu.strapdown import combine, sample_increments

MEMS = Grade("mems-drive", 30.0, 0.15, 1000.0, 100.0)        # tens of deg/h, 0.15 deg/rt-h, 1 mg
NAVIGATION = PRESETS["navigation"]


@pytest.fixture(scope="module")
def car():
    return drive_truth(profile("car"), 100.0, 45.0, 10.0, 100.0, 30.0)


@pytest.fixture(scope="module")
def fig8():
    return drive_truth(profile("figure-eight"), 100.0, 45.0, 10.0, 100.0, 200.0)


def nav_at(truth, k) -> Navigators:
    C = Rotation.from_euler("ZYX", truth.euler_deg[k, ::-1], degrees=True).as_matrix()
    return Navigators(C[None], truth.vel_ned_m_s[k], np.radians(truth.lat_deg[k]), np.radians(truth.lon_deg[k]),
                      truth.height_m[k], np.zeros(3), 0.0)


def test_the_drives_readings_equal_python_ins_differentiation_of_its_trajectory(car):
    """pyins.sim.generate_imu differentiates the trajectory (positions, velocities, attitude) by
    splines: its gyro equals ours to 1e-9 rad/s and its accelerometer to 3e-4 m/s^2 (its splines'
    own smoothing) away from the instants the controls change."""
    import pyins.sim

    lla = np.column_stack([car.lat_deg, car.lon_deg, car.height_m])
    _, imu = pyins.sim.generate_imu(car.time_s, lla, car.euler_deg, car.vel_ned_m_s, sensor_type="rate")
    bounds = np.concatenate([[0.0], np.cumsum([s.duration_s for s in profile("car")])])
    far = np.all(np.abs(car.time_s[:, None] - bounds[None, :]) > 0.15, axis=1)
    far[:10] = far[-10:] = False
    assert np.abs(imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy() - car.gyro_rad_s)[far].max() < 1e-9
    assert np.abs(imu[["accel_x", "accel_y", "accel_z"]].to_numpy() - car.accel_m_s2)[far].max() < 3e-4
    assert car.euler_deg[-1, 2] == pytest.approx((30.0 + 90 - 90 + 90) % 360, abs=1e-9)


def test_the_strapdown_follows_the_trajectory_it_integrates(car):
    """Perfect readings through the navigation equations at 5 Hz steps: after five minutes of the car's
    drive the attitude within 2e-4 deg, the velocity 0.02 m/s, the position 0.3 m of the truth."""
    samples = Samples("rate")
    samples.add(car.time_s, car.gyro_rad_s, car.accel_m_s2)
    bounds = car.time_s[::20]
    phi, dv = samples.spans(bounds)
    nav = nav_at(car, 0)
    for k in range(len(phi)):
        nav.advance(phi[k], dv[k], float(bounds[k + 1] - bounds[k]))
    end = 20 * len(phi)
    euler = Rotation.from_matrix(nav.attitude[0]).as_euler("ZYX", degrees=True)[::-1]
    assert np.abs(wrap_deg(euler - car.euler_deg[end])).max() < 2e-4
    assert np.abs(nav.velocity[0] - car.vel_ned_m_s[end]).max() < 0.02
    north = np.radians(np.degrees(nav.lat_rad[0]) - car.lat_deg[end]) * 6.37e6
    east = np.radians(np.degrees(nav.lon_rad[0]) - car.lon_deg[end]) * 6.39e6 * np.cos(np.radians(45.0))
    assert abs(north) < 0.3 and abs(east) < 0.3 and abs(nav.height_m[0] - 100.0) < 0.3


def test_increments_at_the_stamps_are_python_ins_on_whole_intervals_and_compose_when_split():
    """Spans of whole sample intervals give strapdown.sample_increments + combine (python-ins' model)
    to rounding, however the samples were appended; a span split at any instant composes back."""
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.009, 0.011, 101))   # jittered stamps
    g = rng.normal(size=(101, 3)) * 0.1
    a = rng.normal(size=(101, 3)) * 0.1 + [0.0, 0.0, -9.8]
    s = Samples("rate")
    s.add(t[:37], g[:37], a[:37])
    s.add(t[37:], g[37:], a[37:])
    theta, dv, _ = sample_increments(ImuLog(t, g, a, "rate", "x", "csv"))
    phi, dvb = combine(theta, dv, 10)
    p2, d2 = s.spans(t[::10])
    np.testing.assert_allclose(p2, phi, rtol=0, atol=1e-16)
    np.testing.assert_allclose(d2, dvb, rtol=0, atol=1e-15)
    mid = 0.5 * (t[13] + t[14])
    (pa, pb), (da, db) = s.spans(np.array([t[10], mid, t[20]]))
    first = Rotation.from_rotvec(pa)
    np.testing.assert_allclose((first * Rotation.from_rotvec(pb)).as_rotvec(), phi[1], atol=2e-6)
    np.testing.assert_allclose(da + first.apply(db), dvb[1], atol=2e-5)


@pytest.mark.parametrize("start", [2000, 5500])   # the first acceleration; the right turn at 9 deg/s
def test_the_error_model_is_the_strapdowns_own_linearization(car, start):
    """Every error state put into the strapdown (the nonlinear equations) moves the solution over 2 s
    of the car's drive as the error model's transition (10 steps of 0.2 s, F at each step's middle)
    says, to 2 % of each column: the dynamics, the sensor model and the third-order discretization
    are the mechanization's.  The lever arm's consider states are the fixes', not the strapdown's."""
    samples = Samples("rate")
    samples.add(car.time_s, car.gyro_rad_s, car.accel_m_s2)
    noise = process_noise(PRESETS["mems"])
    eps = np.r_[[1e-3] * 3, [1e-2] * 3, [1.0] * 3, [1e-4] * 3, [1e-3] * 3, [1e-3] * 3, [1e-3] * 3, [1e-3], [1e-2] * 3]
    base = nav_at(car, start)
    pert = base.select(np.zeros(STATES, dtype=int))
    pert.correct(-np.diag(eps))
    Phi = np.eye(STATES)
    for j in range(10):
        t0, t1 = car.time_s[start + 20 * j], car.time_s[start + 20 * (j + 1)]
        phi, dv = samples.increments(t0, t1)
        motion = base.advance(phi, dv, t1 - t0)
        pert.advance(phi, dv, t1 - t0)
        step, _ = discrete(error_model(base, motion, noise)[0], noise[0], t1 - t0)
        Phi = step @ Phi
    estimated = [i for i in range(STATES) if i not in CONSIDER]
    D = {i: -Navigators.stack([base, pert.select(np.array([i]))]).difference(0)[1] / eps[i] for i in estimated}
    for i in estimated:
        assert np.abs(D[i] - Phi[:, i]).max() <= 0.02 * np.abs(Phi[:, i]).max() + 1e-6, STATE_NAMES[i]


def _errors(truth, grade, seeds, **kw):
    out = []
    for seed in seeds:
        sim = simulate_drive(truth, grade, seed)
        result = align_in_motion(sim.imu, sim.gnss, AidedOptions(grade, **kw))
        error = result.euler_deg[-1] - truth.euler_deg[-1]
        error[2] = wrap_deg(error[2])
        out.append((error, result.sigma_deg[-1], result))
    return out


def test_a_mems_car_drive_aligns_within_its_own_sigma_over_seeds(car):
    """The MEMS IMU (30 deg/h, 0.15 deg/rt-h, 1 mg, with scale factor errors and bias walks of its
    grade) and 5 Hz GNSS (1 m, 0.05 m/s) on the five-minute car drive: heading 1 sigma <= 0.5 deg;
    over four seeds the squared errors over the filter's own variances (roll, pitch, heading) sum
    to a chi-square with 12 degrees of freedom: inside its 0.1 % and 99.9 % quantiles; heading
    claimed only after the car moves and known to 1 deg at the end, the run consistent."""
    runs = _errors(car, MEMS, range(4))
    for error, sigma, result in runs:
        assert sigma[2] <= 0.5
        assert result.coarse.end_s >= 20.0     # the car stands for 20 s: heading not claimed before it moves
        assert result.verdict.heading_known_s is not None and result.verdict.consistent
    nees = sum(float(np.sum((error / sigma) ** 2)) for error, sigma, _ in runs)
    assert scipy.stats.chi2.ppf(0.001, 12) <= nees <= scipy.stats.chi2.ppf(0.999, 12)


def test_a_navigation_grade_drive_finds_heading_to_a_tenth_of_a_degree(car):
    """The same drive with a navigation-grade IMU: heading 1 sigma <= 0.1 deg, the errors within 3 sigma."""
    for error, sigma, _ in _errors(car, NAVIGATION, range(1)):
        assert sigma[2] <= 0.1
        assert np.all(np.abs(error) <= 3.0 * sigma)


def test_a_consumer_imu_whose_coarse_heading_is_unknown_converges_through_heading_hypotheses(fig8):
    """A consumer IMU (1 deg/s gyro bias): the coarse step's own Monte Carlo puts heading's 1 sigma at
    tens of degrees, so the fine filter starts as a bank of heading hypotheses (5 deg each, over 3
    sigma); the figure-eight's turns bring it to one, inside 3 sigma of the truth on every angle."""
    grade = PRESETS["consumer"]
    for seed in (2, 3):
        error, sigma, result = _errors(fig8, grade, [seed])[0]
        assert result.components[0] >= 5 and result.components[-1] == 1
        assert result.coarse.sigma_deg[2] > 10.0
        assert np.all(np.abs(error) <= 3.0 * sigma), (seed, error, sigma)


def test_straight_at_constant_speed_heading_is_not_claimed_and_its_sigma_grows():
    """A MEMS IMU driving five minutes straight after one acceleration: heading is seen only while the
    speed changes, then drifts with the gyro bias: its 1 sigma grows past 10 deg (hypotheses again),
    it is not known to 1 deg at the end, and the truth is inside 3 sigma; roll and pitch stay known."""
    straight = drive_truth(profile("straight"), 100.0, 45.0, 10.0, 100.0, 75.0)
    sim = simulate_drive(straight, PRESETS["mems"], 2)
    result = align_in_motion(sim.imu, sim.gnss, AidedOptions(PRESETS["mems"]))
    error = wrap_deg(result.euler_deg[-1, 2] - straight.euler_deg[-1, 2])
    assert result.sigma_deg[-1, 2] > 10.0 and result.verdict.heading_known_s is None
    assert abs(error) <= 3.0 * result.sigma_deg[-1, 2]
    assert result.sigma_deg[-1, :2].max() < 0.3


def test_standing_still_is_refused_in_one_line():
    """An IMU that never moves: refused (heading needs motion)."""
    still = drive_truth((Segment(60.0),), 100.0, 45.0)
    sim = simulate_drive(still, MEMS, 1)
    with pytest.raises(InputError, match="heading needs motion"):
        align_in_motion(sim.imu, sim.gnss, AidedOptions(MEMS))


def test_the_imus_own_stamps_are_integrated_not_a_nominal_rate():
    """An IMU whose clock runs 0.08 % slow against its nominal 100 Hz (a phone's: the median interval
    is not the mean) and jitters: the samples, taken at their true instants, are aligned on their
    stamps as well as evenly sampled ones (the errors within 3 sigma); read at the median interval
    instead, the IMU's time would fall 0.24 s behind the GNSS over the drive."""
    fine = drive_truth(profile("figure-eight"), 1000.0, 45.0, 10.0, 100.0, 200.0)
    sim = simulate_drive(fine, PRESETS["tactical"], 4)
    rng = np.random.default_rng(4)
    stamps = np.cumsum(np.r_[0.0, 0.010008 + rng.uniform(-0.0003, 0.0003, 6990)])
    idx = np.round(stamps / 0.001).astype(int)
    imu = ImuLog(fine.time_s[idx], sim.imu.gyro[idx], sim.imu.accel[idx], "rate", "jittered", "csv")
    result = align_in_motion(imu, sim.gnss, AidedOptions(PRESETS["tactical"]))
    k = idx[-1]
    error = result.euler_deg[-1] - fine.euler_deg[k]
    error[2] = wrap_deg(error[2])
    assert np.all(np.abs(error) <= 3.0 * result.sigma_deg[-1])
    assert result.verdict.consistent


def test_a_stream_fed_in_any_chunks_aligns_to_the_bit_as_the_whole_log(fig8):
    """InMotion fed as a live run feeds it (IMU rows in random chunks, each fix once it is due, the
    filter advanced to the last fix after every chunk) gives the whole log's every step to the bit
    (one pass, as a stream runs): no step runs before its samples and fixes are in, and a step's
    span depends on them alone.  A fix that comes after the filter passed it is left out."""
    sim = simulate_drive(fig8, MEMS, 6)
    options = AidedOptions(MEMS, latency_s=0.13)
    whole = align_in_motion(sim.imu, sim.gnss, options, passes=1)
    imu = sim.imu
    gnss = whole_gnss = sim.gnss
    live = InMotion(options, imu.sensor_type)
    rng = np.random.default_rng(0)
    i = f = 0
    rows = gnss.table()
    from odfdist.imu.gnss import GnssLog

    while i < imu.samples:
        n = int(rng.integers(1, 60))
        live.add_samples(imu.time_s[i:i + n], imu.gyro[i:i + n], imu.accel[i:i + n])
        i += n
        due = int(np.searchsorted(gnss.time_s, imu.time_s[min(i, imu.samples) - 1], side="right"))
        assert live.add_fixes(GnssLog.from_table(gnss.source, rows[f:due], "")).all()
        f = due
        live.advance(gnss.time_s[f - 1] - 0.13 if f else -np.inf)
    live.add_fixes(GnssLog.from_table(gnss.source, rows[f:], ""))
    live.advance(np.inf)
    streamed = live.result()
    assert streamed.coarse.step == whole.coarse.step and streamed.fixes_used == whole.fixes_used
    for name in ("time_s", "euler_deg", "sigma_deg", "velocity_m_s"):
        np.testing.assert_array_equal(getattr(streamed, name), getattr(whole, name), err_msg=name)
    assert streamed.position == whole.position
    assert not live.add_fixes(GnssLog.from_table(whole_gnss.source, rows[-3:], "")).any()


def test_a_stream_whose_fixes_end_at_the_coarse_windows_end_waits_for_the_next_one(fig8):
    """The coarse solution's covariance takes the GNSS velocity's rate of change at the window's end
    from the fixes around it: a stream searched when its last fix is at that instant has not the fix
    after it yet, and waits for it rather than taking the rate from the fixes before (which gave a
    live run another P0 than its spools, depending on when the search happened)."""
    from odfdist.imu.gnss import GnssLog

    sim = simulate_drive(fig8, MEMS, 4)
    options = AidedOptions(MEMS)
    whole = InMotion.for_log(sim.imu, options)
    whole.add_fixes(sim.gnss)
    coarse = whole.try_coarse(final=True)
    rows = sim.gnss.table()
    at_end = rows[:, 0] <= coarse.end_s + 1e-9
    stream = InMotion.for_log(sim.imu, options)
    stream.add_fixes(GnssLog.from_table(sim.gnss.source, rows[at_end], ""))
    assert stream.try_coarse(now=True) is None
    stream.add_fixes(GnssLog.from_table(sim.gnss.source, rows[~at_end], ""))
    found = stream.try_coarse(now=True)
    assert found.end_s == coarse.end_s
    np.testing.assert_array_equal(found.covariance, coarse.covariance)


def test_the_odf_of_one_subsystem_holding_every_state_is_the_kalman_filter():
    """The ODF's machinery (each subsystem's block recursion, the contraction of eq. 3-13) with one
    subsystem of all the states gives the Kalman gain, step after step, to rounding; and the
    expanded system's one recursion (the check's reference) gives the two-subsystem ODF's gain."""
    from odfdist.imu.motion.gains import ExpandedGains, KalmanGains, OdfGains

    rng = np.random.default_rng(4)
    G = rng.normal(size=(STATES, STATES))
    P = G @ G.T
    odf, kalman, odf2, expanded = OdfGains(P, (STATE_NAMES,)), KalmanGains(), OdfGains(P), ExpandedGains(P)
    for _ in range(30):
        F = rng.normal(size=(STATES, STATES)) * 0.1
        Qc = np.diag(rng.uniform(0.1, 1.0, STATES))
        Phi, Qd = discrete(F, Qc, 0.1)
        P = Phi @ P @ Phi.T + Qd
        for g in (odf, odf2, expanded):
            g.predict(F, Qc, 0.1)
        H = rng.normal(size=(6, STATES))
        R = np.diag(rng.uniform(0.5, 2.0, 6))
        K_odf, K = odf.gain(P, H, R), kalman.gain(P, H, R)
        np.testing.assert_allclose(K_odf, K, rtol=0, atol=1e-9 * np.abs(K).max())
        K2, K_expanded = odf2.gain(P, H, R), expanded.gain(P, H, R)
        np.testing.assert_allclose(K_expanded, K2, rtol=0, atol=1e-12 * np.abs(K2).max())
        I_KH = np.eye(STATES) - K @ H
        P = I_KH @ P @ I_KH.T + K @ R @ K.T


def test_the_moving_base_decomposition_keeps_each_bias_with_what_shows_it():
    """The ODF's subsystems: both hold the attitude, the velocity and the biases (a bias shows only
    through the attitude and the velocity it moves), the first alone the scale factors, the second
    alone the position; the velocity fixes go to both, the position fixes to the second."""
    from odfdist.imu.motion.gains import OdfStructure
    from odfdist.imu.motion.states import MEASUREMENT_NAMES, block_names

    first, second = (set(s.state_names) for s in OdfStructure().dec.subsystems)
    assert set(block_names("th", "dv", "bg", "ba", "tau")) <= first & second
    assert set(block_names("sg", "sa")) <= first - second and set(block_names("dp")) <= second - first
    assert [s.measurement_names for s in OdfStructure().dec.subsystems] == [MEASUREMENT_NAMES[3:], MEASUREMENT_NAMES]


def test_the_odf_in_motion_is_honest_and_close_to_the_kalman_filter(car):
    """The ODF's gain on the MEMS car drive: its 1 sigma the actual covariance under that gain (the
    errors inside 3 sigma), no smaller than the Kalman filter's on the same logs (2 %: the two runs'
    different linearization points), at most 1.5 times it."""
    sim = simulate_drive(car, MEMS, 1)
    odf = align_in_motion(sim.imu, sim.gnss, AidedOptions(MEMS, filter="odf"))
    kalman = align_in_motion(sim.imu, sim.gnss, AidedOptions(MEMS))
    error = odf.euler_deg[-1] - car.euler_deg[-1]
    error[2] = wrap_deg(error[2])
    assert np.all(np.abs(error) <= 3.0 * odf.sigma_deg[-1])
    assert np.all(odf.sigma_deg[-1] >= 0.98 * kalman.sigma_deg[-1])
    assert np.all(odf.sigma_deg[-1] <= 1.5 * kalman.sigma_deg[-1])


def test_a_receiver_with_a_lever_arm_latency_correlated_noise_and_an_outage(fig8):
    """The figure-eight with its GNSS antenna 1.5 m from the IMU (given), tags 0.25 s late (declared 0),
    a position error correlated over 60 s and an outage of 8 s in a turn: the latency is estimated and
    named, the outage named, the attitude inside 3 sigma of the truth."""
    receiver = Receiver((1.0, 0.5, -1.0), 0.25, 0.0, ((30.0, 38.0),), 60.0)
    sim = simulate_drive(fig8, PRESETS["tactical"], 7, receiver=receiver)
    result = align_in_motion(sim.imu, sim.gnss, AidedOptions(PRESETS["tactical"], lever_arm_m=(1.0, 0.5, -1.0)))
    latency = result.estimates["latency_s"]
    assert abs(latency.value[0] - 0.25) < 0.03
    quantities = {w.quantity for w in result.warnings}
    assert {"GNSS latency", "GNSS outages"} <= quantities
    error = result.euler_deg[-1] - fig8.euler_deg[-1]
    error[2] = wrap_deg(error[2])
    assert np.all(np.abs(error) <= 3.0 * result.sigma_deg[-1])


def test_imu_sim_drive_then_align_gnss_from_the_command_line(tmp_path):
    """The two commands a user runs: a simulated drive written as csv logs, aligned with --gnss; the
    JSON's attitude within 3 sigma of the truth file's, its consistency and claims, the Kalman filter
    the answer and the ODF beside it; --out's history, innovations and figure."""
    imu = tmp_path / "drive.csv"
    run = [sys.executable, "-m", "odfdist"]
    subprocess.run(run + ["imu-sim", str(imu), "--drive", "figure-eight", "--grade", "tactical", "--seed", "3"],
                   check=True, capture_output=True)
    out = subprocess.run(run + ["align", str(imu), "--gnss", str(imu) + ".gnss.csv", "--grade", "tactical", "--json",
                                "--out", str(tmp_path / "out")], check=True, capture_output=True, text=True)
    payload = json.loads(out.stdout)
    truth = json.loads((tmp_path / "drive.csv.truth.json").read_text())
    for name in ("roll", "pitch", "heading"):
        error = (payload[f"{name}_deg"] - truth[f"{name}_deg"] + 180.0) % 360.0 - 180.0
        assert abs(error) <= 3.0 * payload["sigma_deg"][name]
    assert payload["filter"] == "kalman" and "odf" in payload and payload["consistency"]["consistent"]
    assert payload["heading_known_1deg_s"] is not None and payload["heading_estimated_from_s"] >= 10.0
    assert "Traceback" not in out.stderr
    history = np.loadtxt(tmp_path / "out" / "history.csv", delimiter=",", skiprows=1)
    assert history.shape[1] == 8 and np.allclose(history[-1, 4:7], [payload["sigma_deg"][k] for k in
                                                                    ("roll", "pitch", "heading")], rtol=1e-6)
    innovations = np.loadtxt(tmp_path / "out" / "innovations.csv", delimiter=",", skiprows=1)
    assert innovations.shape[1] == 18 and len(innovations) == payload["gnss"]["fixes_used"]
    assert (tmp_path / "out" / "history.png").stat().st_size > 10_000


def test_imu_sim_drive_refuses_what_it_cannot_honour(tmp_path):
    """imu-sim --drive takes its length and attitude from the profile: --duration-s, --roll-deg and
    increments are refused in one line naming them."""
    run = [sys.executable, "-m", "odfdist", "imu-sim", str(tmp_path / "d.csv"), "--drive", "car"]
    for extra in (["--duration-s", "50"], ["--roll-deg", "3"], ["--sensor-type", "increment"]):
        out = subprocess.run(run + extra, capture_output=True, text=True)
        assert out.returncode == 2 and extra[0] in out.stderr and "Traceback" not in out.stderr
        assert len(out.stderr.strip().splitlines()) == 1


@pytest.fixture(scope="module")
def tactical_drive():
    truth = drive_truth(profile("figure-eight"), 100.0, 45.0, 10.0, 100.0, 30.0)
    return simulate_drive(truth, PRESETS["tactical"], 5)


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

    path = write_drive(tactical_drive, tmp_path / f"drive{suffix}", PRESETS["tactical"], 5, "figure-eight", "rosbag")[0]
    imu = read_rosbag(path)
    gnss = read_gnss_rosbag(path, imu.epoch_ns)
    want = tactical_drive.gnss
    assert gnss.fixes == want.fixes and gnss.sigma_source.startswith("the messages'")
    np.testing.assert_allclose(gnss.time_s, want.time_s, rtol=0, atol=2e-9)
    np.testing.assert_allclose(gnss.vel_ned_m_s, want.vel_ned_m_s, rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.c_[gnss.lat_deg, gnss.lon_deg], np.c_[want.lat_deg, want.lon_deg], rtol=0, atol=1e-12)
    from_bag = align_in_motion(imu, gnss, AidedOptions(PRESETS["tactical"]), passes=1)
    direct = align_in_motion(tactical_drive.imu, want, AidedOptions(PRESETS["tactical"]), passes=1)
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
