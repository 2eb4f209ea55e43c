"""What an alignment in motion says of logs that contradict its model (imu.motion.checks, report,
consistency): each fault a real receiver or a wrong option makes, put into a simulated drive, is
refused in one line naming it, or answered with a warning that names it; never a confident
answer without a word."""

import dataclasses

import numpy as np
import pytest

from odfdist.errors import InputError
from odfdist.imu.drive import Receiver, drive_truth, profile, simulate_drive
from odfdist.imu.gnss import GnssLog
from odfdist.imu.grade import PRESETS
from odfdist.imu.motion.attitude import wrap_deg
from odfdist.imu.motion.checks import check_logs
from odfdist.imu.motion.consistency import DOF, RunningConsistency, bound_ratio, verdict
from odfdist.imu.motion.driver import align_in_motion
from odfdist.imu.motion.options import AidedOptions

TACTICAL = PRESETS["tactical"]


@pytest.fixture(scope="module")
def drive():
    truth = drive_truth(profile("figure-eight"), 100.0, 45.0, 10.0, 100.0, 200.0)
    return truth, simulate_drive(truth, TACTICAL, 11)


def shifted(gnss: GnssLog, seconds: float) -> GnssLog:
    return dataclasses.replace(gnss, time_s=gnss.time_s + seconds)


@pytest.mark.parametrize("offset_s, leap", [(18.0, True), (5.0, False), (-7.5, False)])
def test_a_clock_offset_is_found_from_the_motion_and_named(drive, offset_s, leap):
    """The GNSS clock off the IMU's by seconds (GPS against UTC's leap seconds, or any offset): the
    turns and accelerations of the two logs match at that lag, and the line names it and the option
    that removes it."""
    _, sim = drive
    with pytest.raises(InputError) as err:
        check_logs(sim.imu, shifted(sim.gnss, offset_s), TACTICAL, 0.0, None)
    text = str(err.value)
    import re

    found = float(re.search(r"the GNSS clock is ([-+][0-9.]+) s", text).group(1))
    assert abs(found - offset_s) < 0.1 and "gnss_clock_offset_s" in text
    assert ("leap seconds" in text) == leap


def test_logs_on_two_clocks_that_never_overlap_are_named(drive):
    """GNSS stamped in GPS time of week, or Unix time, beside an IMU counting from boot: no overlap,
    both spans and what each clock looks like in one line."""
    _, sim = drive
    for offset, what in ((345600.0, "GPS time of week"), (1.7e9, "since 1970")):
        with pytest.raises(InputError, match=what) as err:
            check_logs(sim.imu, shifted(sim.gnss, offset), TACTICAL, 0.0, None)
        assert "does not overlap" in str(err.value)


def test_an_imu_that_stays_parked_while_the_gnss_drives_is_refused(drive):
    """The IMU of a parked vehicle (another log) beside a driving GNSS: their motions match at no lag."""
    _, sim = drive
    parked = simulate_drive(drive_truth(profile("figure-eight")[:1] * 7, 100.0, 45.0, 10.0, 100.0, 200.0), TACTICAL, 3)
    with pytest.raises(InputError, match="not the same drive"):
        check_logs(parked.imu, sim.gnss, TACTICAL, 0.0, None)


def test_gyros_in_deg_s_under_a_rad_s_header_and_a_left_handed_axis_set_are_refused(drive):
    """The figure-eight turns 720 deg: gyros 57.3x too large turn 57.3x the GNSS track; one axis
    negated (a left-handed set) turns the other way round."""
    _, sim = drive
    with pytest.raises(InputError, match="deg/s under a rad/s"):
        check_logs(dataclasses.replace(sim.imu, gyro=sim.imu.gyro * 180.0 / np.pi), sim.gnss, TACTICAL, 0.0, None)
    flipped = dataclasses.replace(sim.imu, gyro=sim.imu.gyro * [1.0, -1.0, 1.0], accel=sim.imu.accel * [1.0, -1.0, 1.0])
    with pytest.raises(InputError, match="left-handed"):
        check_logs(flipped, sim.gnss, TACTICAL, 0.0, None)
    mirrored = dataclasses.replace(sim.gnss, lat_deg=2 * sim.gnss.lat_deg[0] - sim.gnss.lat_deg,
                                   vel_ned_m_s=sim.gnss.vel_ned_m_s * [-1.0, 1.0, 1.0])
    with pytest.raises(InputError, match="mirrored"):
        check_logs(sim.imu, mirrored, TACTICAL, 0.0, None)


def test_an_imu_frozen_half_way_is_refused_naming_the_span(drive):
    _, sim = drive
    gyro, accel = sim.imu.gyro.copy(), sim.imu.accel.copy()
    gyro[3500:], accel[3500:] = gyro[3500], accel[3500]
    with pytest.raises(InputError, match=r"the same sample repeats from 35 to 70 s"):
        check_logs(dataclasses.replace(sim.imu, gyro=gyro, accel=accel), sim.gnss, TACTICAL, 0.0, None)


def test_a_gyro_bias_beyond_the_grade_is_refused_naming_it(drive):
    """A z gyro bias of 2 deg/s against the tactical grade's 1 deg/h: the gyros turn more than the GNSS
    track while the car moves; refused naming the bias and the grade."""
    _, sim = drive
    biased = dataclasses.replace(sim.imu, gyro=sim.imu.gyro + np.radians([0.0, 0.0, 2.0]))
    with pytest.raises(InputError, match=r"gyro bias: the gyros turn \+(1\.9|2\.0)"):
        check_logs(biased, sim.gnss, TACTICAL, 0.0, None)


def test_gnss_velocity_noise_above_its_stated_sigma_is_taken_at_its_scatter(drive):
    """A receiver whose velocity scatters 4x the sigma its log states: named, and the filter takes the
    scatter, so the answer stays inside 3 sigma of the truth."""
    truth, _ = drive
    noisy = simulate_drive(truth, TACTICAL, 12, sigma_vel_m_s=0.2)
    stated = dataclasses.replace(noisy.gnss, sigma_vel_m_s=np.full(noisy.gnss.fixes, 0.05))
    result = align_in_motion(noisy.imu, stated, AidedOptions(TACTICAL))
    assert "GNSS noise" in {w.quantity for w in result.warnings}
    error = result.euler_deg[-1] - truth.euler_deg[-1]
    error[2] = wrap_deg(error[2])
    assert np.all(np.abs(error) <= 3.0 * result.sigma_deg[-1])


@pytest.mark.parametrize("latency_s", [0.4, -0.2])
def test_an_undeclared_latency_is_estimated_and_named(drive, latency_s):
    """Tags late (or early) by a fraction of a second, declared 0: the filter's latency state finds it
    within 0.05 s and the run names it with the option to give; the attitude inside 4 sigma (not
    confidently wrong: the fault families' criterion, benchmarks/aided.py)."""
    truth, _ = drive
    late = simulate_drive(truth, TACTICAL, 13, receiver=Receiver(latency_s=latency_s))
    result = align_in_motion(late.imu, late.gnss, AidedOptions(TACTICAL))
    assert abs(result.estimates["latency_s"].value[0] - latency_s) < 0.05
    assert any(w.quantity == "GNSS latency" and "latency_s" in w.message for w in result.warnings)
    error = result.euler_deg[-1] - truth.euler_deg[-1]
    error[2] = wrap_deg(error[2])
    assert np.all(np.abs(error) <= 4.0 * result.sigma_deg[-1])


def test_a_wrong_lever_arm_is_named(drive):
    """The antenna 1.5 m forward and 1 m up, given as at the IMU (to 5 cm): the velocity innovations in
    the figure-eight's turns outgrow their covariance, and the run says so, naming the lever arm (in
    a steady turn a latency moves the velocity as a lever arm does: the latency absorbs part of it,
    and its warning names the lever arm beside it)."""
    truth, _ = drive
    sim = simulate_drive(truth, TACTICAL, 14, receiver=Receiver(lever_arm_m=(1.5, 0.0, -1.0)))
    result = align_in_motion(sim.imu, sim.gnss, AidedOptions(TACTICAL, lever_arm_m=(0.0, 0.0, 0.0)))
    assert result.warnings[0].quantity == "consistency"
    assert any("`lever_arm_m`" in w.message for w in result.warnings if w.quantity in ("lever arm", "GNSS latency"))


def test_a_grade_better_than_the_sensor_is_named(drive):
    """A MEMS drive aligned as navigation grade (its gyro bias on this seed inside what the GNSS
    course can bound, so not refused before the filter): the innovations contradict the model and
    the sensor errors are estimated beyond the grade, each named; never a confident answer without
    a word."""
    truth, _ = drive
    sim = simulate_drive(truth, PRESETS["mems"], 15)
    result = align_in_motion(sim.imu, sim.gnss, AidedOptions(PRESETS["navigation"]))
    quantities = [w.quantity for w in result.warnings]
    assert quantities[0] == "consistency" and "accelerometer bias" in quantities


def test_the_consistency_windows_and_claims_follow_their_definition():
    """The windowed NIS is the mean over the window's fixes; its bound the chi-square quantile of the
    independent fixes (at most one a second) it holds; a claim stands only while consistent."""
    t = np.arange(0.0, 100.0, 0.2)
    running = RunningConsistency()
    mean = np.array([running.fix(tk, DOF, DOF)[:2] for tk in t])     # NIS / DOF = 1 at every fix
    assert np.allclose(mean, 1.0) and len(running.window) == 100
    bound = bound_ratio(np.array([100]), np.array([19.8]))
    import scipy.stats

    assert bound[0] == pytest.approx(scipy.stats.chi2.ppf(0.999, 60) / 60)
    nis = np.full(len(t), 3.0)
    nis[(t > 50) & (t < 60)] = 30.0                 # ten seconds of innovations ten times their covariance
    v = verdict(t, nis, np.full(len(t), 3.0), t, np.full(len(t), 0.5), np.ones(len(t), dtype=int))
    span = v.position_spans[0]
    assert not v.consistent and 50.0 < span.start_s < 53.0 and span.end_s > 60.0 and not v.velocity_spans
    assert len(v.claims) == 2 and 50.0 < v.claims[0][1] < 53.0 and v.claims[1][1] is None
    assert v.heading_known_s == pytest.approx(span.end_s + 0.2)
