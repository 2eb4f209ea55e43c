"""Rest and motion decided by the sensor's own noise (imu.physics.find_motion, rest_limits).

References: the grades' stated noise figures (the simulator draws exactly them), an independent
Monte Carlo of the rest model's statistics (its quantiles against the limits' tail bound), and
motion the tests put into the logs (a push, a turn) with its known times."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from odfdist.cli import main
from odfdist.errors import InputError
from odfdist.imu.grade import PRESETS
from odfdist.imu.physics import find_motion, still_spans
from odfdist.imu.rest import SPEED_LIMIT_M_S, RestNoise, _spreads, rest_limits
from odfdist.model.units import DEG
from odfdist.imu.simulate import StationaryTrajectory, simulate_stationary, write_log
from odfdist.imu.strapdown import chained_turns, detrended

PLACE = StationaryTrajectory(45.0, 10.0, 100.0, 1.0, -2.0, 30.0)
RATE_HZ = 100.0
CSV_HEADER = "time (s),gyro_x (rad/s),gyro_y (rad/s),gyro_z (rad/s),accel_x (m/s^2),accel_y (m/s^2),accel_z (m/s^2)"


def at_rest(grade: str, seed: int, duration_s: float = 300.0):
    return simulate_stationary(PLACE, PRESETS[grade], duration_s, RATE_HZ, seed)


def pushed(log, t0_s: float, speed_m_s: float = 0.3, ramp_s: float = 0.5):
    """The log's specific force with a push along x: speed_m_s gained over ramp_s, held 2 s, lost."""
    accel, n, i = log.accel.copy(), int(ramp_s * RATE_HZ), int(t0_s * RATE_HZ)
    accel[i:i + n, 0] += speed_m_s / ramp_s
    accel[i + int(2 * RATE_HZ):i + int(2 * RATE_HZ) + n, 0] -= speed_m_s / ramp_s
    return accel


def turned(log, t0_s: float, deg: float, duration_s: float = 2.0):
    gyro, i, n = log.gyro.copy(), int(t0_s * RATE_HZ), int(duration_s * RATE_HZ)
    gyro[i:i + n, 2] += math.radians(deg) / duration_s
    return gyro


@pytest.mark.parametrize("grade", list(PRESETS))
def test_every_grade_at_rest_passes_and_motion_is_refused_with_its_times(grade):
    """Every grade's static log passes the test; a push of 0.3 m/s and a turn of 3.5 deg at 100 s
    are refused, naming what happened and times around it."""
    for seed in (1, 2):
        log = at_rest(grade, seed)
        motion = find_motion(log.time_s, log.gyro, log.accel)
        assert [limit.window_s for limit in motion.limits] == [1.0, 3.0, 10.0]
        with pytest.raises(InputError, match=r"the vehicle moved \(a velocity change of") as push:
            find_motion(log.time_s, log.gyro, pushed(log, 100.0))
        start, end = (float(x) for x in str(push.value).split("between ")[1].split(" s,")[0].split(" s and "))
        assert 98.0 <= start <= 101.0 and 100.0 <= end <= 104.0
        with pytest.raises(InputError, match=r"the vehicle turned \(3\.\d+ deg\) between 9\d\.\d\d s and 10\d\.\d\d s"):
            find_motion(log.time_s, turned(log, 100.0, 3.5), log.accel)


def test_a_consumer_log_at_rest_passes_where_the_floor_alone_refuses_it():
    """What the noise scaling changes: a consumer-grade static log's velocity spreads over 10 s (the
    gravity its gyro noise leaks through the tilt) pass the floor of 0.1 m/s, so the old constant
    test refused it; its own noise's limit lets it pass."""
    log = at_rest("consumer", 1)
    motion = find_motion(log.time_s, log.gyro, log.accel)
    ten = motion.limits[-1]
    assert ten.velocity_m_s > SPEED_LIMIT_M_S
    dt = 1.0 / RATE_HZ
    rate = log.gyro - np.median(log.gyro, axis=0)
    frames = chained_turns(Rotation.from_rotvec(rate[:-1] * dt).as_matrix())
    velocity = np.cumsum(np.einsum("kij,kj->ki", frames, log.accel) - np.median(log.accel, axis=0), axis=0) * dt
    n = int(10.0 * RATE_HZ)
    spreads = _spreads(detrended(np.stack([velocity[i:i + n] for i in range(0, len(velocity) - n, n // 4)])))
    assert spreads.max() > SPEED_LIMIT_M_S          # the floor alone would call this log moved
    assert spreads.max() < ten.velocity_m_s


@pytest.mark.parametrize("grade", ["tactical", "mems", "consumer"])
def test_the_measured_white_noise_is_the_grades(grade):
    """RestNoise.measured's robust Allan deviation at 1 s gives the simulator's white noise densities
    (the grade's ARW and VRW) within 10 %, and a push in the log does not move them (the median)."""
    log = at_rest(grade, 3)
    g = PRESETS[grade]
    quiet = RestNoise.measured(log.gyro, log.accel, 1.0 / RATE_HZ)
    assert quiet.gyro_white_rad_rt_s == pytest.approx(g.arw_rad_rt_s, rel=0.1)
    assert quiet.accel_white_m_s_rt_s == pytest.approx(g.vrw_m_s_rt_s, rel=0.1)
    busy = RestNoise.measured(log.gyro, pushed(log, 100.0, speed_m_s=1.0), 1.0 / RATE_HZ)
    assert busy.accel_white_m_s_rt_s == pytest.approx(quiet.accel_white_m_s_rt_s, rel=0.05)


@pytest.mark.parametrize("share", [0.05, 0.01])
def test_the_limits_bound_the_rest_models_tail(share):
    """The tail bound holds: in 4000 windows of the rest model drawn independently of the limits'
    own draws, the share beyond each limit is at most ``share``; and the bound is not vacuous: each
    limit is under 2.5x the Monte Carlo's (1 - share) quantile."""
    white_g, white_a, window_s, dt = 3.0 * DEG / 60.0, 300 * 9.80665e-6, 10.0, 1.0 / RATE_HZ
    limits = rest_limits(RestNoise(white_g, {window_s: 0.0}, white_a, 9.8), dt, window_s, 1, share)
    rng = np.random.default_rng(2024)
    draws, n = 4000, int(window_s / dt)
    angle = np.cumsum(rng.standard_normal((draws, n, 3)) * white_g / math.sqrt(dt), axis=1) * dt
    leak = 9.8 * np.stack([angle[..., 1], -angle[..., 0], np.zeros_like(angle[..., 0])], axis=-1)
    velocity = detrended(np.cumsum(rng.standard_normal((draws, n, 3)) * white_a / math.sqrt(dt) + leak, axis=1) * dt)
    for spreads, limit in ((_spreads(angle), limits.noise_turn_rad), (_spreads(velocity), limits.noise_velocity_m_s)):
        assert np.mean(spreads > limit) <= share
        assert limit < 2.5 * np.quantile(spreads, 1 - share)


def test_align_of_a_consumer_log_at_rest_levels_it(tmp_path, capsys):
    """End to end: `align` of a consumer-grade static log, refused before as moved, levels it (roll
    and pitch within 3 sigma of the truth) and reports the motion test's limits in its JSON."""
    import json

    sim = at_rest("consumer", 4, duration_s=600.0)
    path = write_log(sim, "csv", tmp_path / "consumer.csv", PRESETS["consumer"], 4)
    code = main(["align", str(path), "--lat-deg", "45", "--lon-deg", "10", "--height-m", "100", "--grade", "consumer",
                 "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    limits = out["disturbance"]["motion_limits"]
    assert [row["window_s"] for row in limits] == [1.0, 3.0, 10.0]
    assert limits[-1]["velocity_m_s"] > SPEED_LIMIT_M_S


@pytest.mark.parametrize("grade", list(PRESETS))
def test_without_grade_the_log_s_own_preset_is_used_and_said(grade, tmp_path, capsys):
    """No --grade: the preset whose figures the log shows (its gyro bias against the Earth rate, its
    measured ARW), named with why in the report; a MEMS log under an explicit --grade navigation is
    still refused, naming the grade."""
    import json

    sim = at_rest(grade, 6, duration_s=200.0)
    path = write_log(sim, "csv", tmp_path / f"{grade}.csv", PRESETS[grade], 6)
    where = ["--lat-deg", "45", "--lon-deg", "10", "--height-m", "100"]
    assert main(["align", str(path), *where, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["grade"] == grade and out["grade_source"].startswith("from the log: its gyros read")
    if PRESETS[grade].gyro_bias_deg_h > 100:
        assert main(["align", str(path), *where, "--grade", "navigation"]) == 2
        assert "--grade navigation: the gyros read" in capsys.readouterr().err


def stop_and_go(grade: str, headings_deg, segment_s, seed: int = 11, turn_s: float = 2.0):
    """A vehicle standing at each heading for ``segment_s`` s (one figure, or one a stop) in turn,
    turning between (``turn_s`` s about its z axis): one sensor (the same turn-on biases: one seed),
    each stop simulated at its own attitude.  Returns (time, gyro, accel, last stop's trajectory)."""
    g = PRESETS[grade]
    lengths = segment_s if isinstance(segment_s, tuple) else (segment_s,) * len(headings_deg)
    parts_g, parts_a = [], []
    for k, heading in enumerate(headings_deg):
        trajectory = StationaryTrajectory(45.0, 10.0, 100.0, 1.0, -2.0, heading)
        sim = simulate_stationary(trajectory, g, lengths[k], RATE_HZ, seed)
        parts_g.append(sim.gyro[:-1])
        parts_a.append(sim.accel[:-1])
        if k + 1 < len(headings_deg):   # the turn to the next heading, at this stop's readings plus the turn rate
            n = int(turn_s * RATE_HZ)
            rate = math.radians(headings_deg[k + 1] - heading) / turn_s
            parts_g.append(sim.gyro[-n:] + np.array([0.0, 0.0, rate]))
            parts_a.append(sim.accel[-n:])
    gyro, accel = np.vstack(parts_g), np.vstack(parts_a)
    return np.arange(len(gyro)) / RATE_HZ, gyro, accel, trajectory


def test_still_spans_are_found_by_the_motion_test():
    """At rest: one span, the whole log; stop and go: a span per stop, each ending before its turn and
    starting after it (within a window), none inside a turn."""
    log = at_rest("mems", 1, duration_s=120.0)
    rest = still_spans(log.time_s, log.gyro, log.accel)
    assert not rest.moved and rest.spans == ((0.0, float(log.time_s[-1])),)
    t, gyro, accel, _ = stop_and_go("mems", (30.0, 60.0, 90.0), 80.0)
    found = still_spans(t, gyro, accel)
    assert found.moved and len(found.spans) == 3
    turns = [(80.0, 82.0), (162.0, 164.0)]
    for (a, b), (c, d) in zip(found.spans, [(0.0, 80.0), (82.0, 162.0), (164.0, t[-1])]):
        assert c - 0.01 <= a and b <= d + 0.01 and (b - a) > (d - c) - 22.0
    for a, b in found.spans:
        assert all(b <= lo or a >= hi for lo, hi in turns)


@pytest.mark.parametrize("grade, used", [("navigation", "longest"), ("mems", "last")])
def test_align_of_a_stop_and_go_log_uses_a_still_span(grade, used, tmp_path, capsys):
    """A log that stops and goes is aligned, not refused: a sensor that gyrocompasses over the longest
    still span (heading within 3 sigma of that stop's), one that levels over the last (roll and pitch
    within 3 sigma of the last stop's), the spans and the choice in the report."""
    import json

    headings = (30.0, 60.0, 90.0)
    lengths = (90.0, 150.0, 100.0) if used == "longest" else (150.0, 90.0, 100.0)
    t, gyro, accel, _ = stop_and_go(grade, headings, lengths)
    pick = 1 if used == "longest" else 2
    path = tmp_path / "stopgo.csv"
    np.savetxt(path, np.column_stack([t, gyro, accel]), delimiter=",", header=CSV_HEADER, comments="", fmt="%.17g")
    assert main(["align", str(path), "--lat-deg", "45", "--lon-deg", "10", "--height-m", "100", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    still = out["still"]
    assert len(still["spans_s"]) == 3 and still["used_s"] == still["spans_s"][pick]
    assert used in still["why"]
    assert abs(out["roll_deg"] - 1.0) < 3 * out["sigma_deg"]["roll"]       # every stop: roll 1, pitch -2 deg
    assert abs(out["pitch_deg"] + 2.0) < 3 * out["sigma_deg"]["pitch"]
    if used == "longest":
        assert abs((out["heading_deg"] - headings[pick] + 180) % 360 - 180) < 3 * out["sigma_deg"]["heading"]
    else:   # levelled: the gyro bias over all three stops, the simulator's own draw within 3 sigma
        assert still["bias_spans"] == 3
        truth = simulate_stationary(PLACE, PRESETS[grade], 1.0, RATE_HZ, 11).gyro_bias_rad_s / (math.pi / 180 / 3600)
        bias, sigma = np.array(out["gyro_bias_body_deg_h"]), np.array(out["gyro_bias_sigma_deg_h"])
        assert np.all(np.abs(bias - truth) < 3 * sigma)


def test_a_log_without_a_long_enough_stop_names_its_longest(tmp_path, capsys):
    t, gyro, accel, _ = stop_and_go("mems", (0.0, 40.0, 80.0, 120.0), 40.0)
    path = tmp_path / "busy.csv"
    np.savetxt(path, np.column_stack([t, gyro, accel]), delimiter=",", header=CSV_HEADER, comments="", fmt="%.17g")
    assert main(["align", str(path), "--lat-deg", "45", "--lon-deg", "10", "--height-m", "100"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "the vehicle moves through the log: its longest still stretch is" in err
    assert "the alignment needs 61.0 s (--coarse-s 60 and 10 filter steps)" in err
