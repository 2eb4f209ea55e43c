"""A live stream's alignment: the model from the coarse window alone (no later sample changes it),
and the mechanization fed in any chunks equal, bit for bit, to the whole log's at once."""

from dataclasses import replace

import numpy as np
import pytest

from odfdist.imu.align import AlignmentOptions, prepare_alignment
from odfdist.imu.gradesource import load_grade
from odfdist.imu.live import LiveMechanization
from odfdist.imu.log import ImuLog
from odfdist.imu.simulate import Disturbance, StationaryTrajectory, simulate_stationary


def crop(log: ImuLog, n: int) -> ImuLog:
    return replace(log, time_s=log.time_s[:n], gyro=log.gyro[:n], accel=log.accel[:n])


@pytest.mark.parametrize("grade, coarse, sway", [("navigation", "auto", 0.0), ("tactical", "inertial", 0.05)])
def test_a_stream_fed_in_chunks_is_the_whole_log(grade, coarse, sway):
    g = load_grade(grade)
    sim = simulate_stationary(StationaryTrajectory(45.0, 10.0, 100.0, 1.0, -2.0, 135.0), g, 100.0, 100.0, 5, "rate",
                              Disturbance((sway, sway, sway), (3, 4, 6), (0, 0, 0), 0.0, (8, 30)))
    log = ImuLog(sim.time_s, sim.gyro, sim.accel, "rate", "sim", "sim")
    options = AlignmentOptions(45.0, 10.0, 100.0, g, 10.0, 30.0, coarse=coarse, model_window="coarse")
    whole = prepare_alignment(log, options)
    first = prepare_alignment(crop(log, 3200), options, planned_steps=whole.setup.steps)
    # the model is the coarse window's: the same from 32 s of the stream as from all of it
    np.testing.assert_array_equal(first.setup.P0, whole.setup.P0)
    np.testing.assert_array_equal(first.setup.model.Phi, whole.setup.model.Phi)
    assert first.zupt_sigma_m_s == whole.zupt_sigma_m_s and first.setup.steps == whole.steps
    live = LiveMechanization(first)
    rng = np.random.default_rng(0)
    k = 3200
    while k < len(log.time_s):
        n = int(rng.integers(1, 250))
        live.extend(log.time_s[k:k + n], log.gyro[k:k + n], log.accel[k:k + n])
        k += n
        assert live.steps_ready <= whole.steps
    now = live.prepared_now()
    assert live.complete and live.steps_ready == whole.steps
    np.testing.assert_array_equal(now.z, whole.z)
    np.testing.assert_array_equal(now.mechanization.attitude.as_quat(), whole.mechanization.attitude.as_quat())
    assert all(np.array_equal(live.z(i), whole.z[i]) for i in (0, 1, whole.steps - 1))


def test_the_whole_log_model_differs_from_the_window_model():
    """model_window log measures on every sample (a different ARW figure), so the two are not the same
    model: the coarse option is not a no-op."""
    g = load_grade("navigation")
    sim = simulate_stationary(StationaryTrajectory(45.0, 10.0, 100.0, 1.0, -2.0, 135.0), g, 100.0, 100.0, 5, "rate")
    log = ImuLog(sim.time_s, sim.gyro, sim.accel, "rate", "sim", "sim")
    options = AlignmentOptions(45.0, 10.0, 100.0, g, 10.0, 30.0)
    a = prepare_alignment(log, options)
    b = prepare_alignment(log, replace(options, model_window="coarse"))
    assert a.grade.gyro_arw_deg_rt_h != b.grade.gyro_arw_deg_rt_h
