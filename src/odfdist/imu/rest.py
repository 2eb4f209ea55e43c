"""Rest by the sensor's own noise: the limits a log at rest stays inside (docs/guide/alignment.md,
"At rest, by the sensor's own noise").

The turn and the detrended velocity spread of a sensor at rest over a window are, to first order,
suprema of centred Gaussian processes (white gyro and accelerometer noise, the window's bias
offset, gravity through the tilt); :func:`rest_limits` bounds them by the Borell-TIS tail bound
with a union over the log's windows, E S + s sqrt(2 ln(windows / share)), E S and the largest
difference standard deviation s from REST_DRAWS seeded draws of the rest model, the model's
figures (:class:`RestNoise`) from robust Allan deviations of the log itself.  The motion test
(imu.physics.find_motion) compares each window with them, never below the floors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.units import DEG, UG
from .strapdown import detrended

TURN_LIMIT_DEG = 3.0              # the floor: a turn beyond this within a window is motion, not sway
SPEED_LIMIT_M_S = 0.1             # the floor: a velocity change beyond this within a window is motion
MOTION_WINDOWS_S = (1.0, 3.0, 10.0)   # the motion test's window lengths (a short push, a long drift)
FALSE_REFUSAL = 1e-3              # the chance at most that a log at rest is refused as moved (its noise alone)
REST_TAU_S = 1.0                  # the white noise's robust Allan deviation is taken at this tau
REST_DRAWS = 256                  # simulated windows of the rest model behind each limit
#: the noisiest sensor at rest the motion test allows for (about twice a consumer MEMS IMU's
#: figures): a log noisier than this at rest moves through most of its length
REST_NOISE_CAP = {"gyro_white_rad_rt_s": 6.0 * DEG / 60.0, "gyro_offset_rad_s": 2.0 * DEG,
                  "accel_white_m_s_rt_s": 600.0 * UG}


@dataclass(frozen=True)
class RestNoise:
    """What a sensor at rest puts into the motion test, per axis at worst: gyro_white_rad_rt_s, the
    rate's white noise density (angle random walk, rad/rt-s); gyro_offset_rad_s (window length ->
    rad/s), the 1 sigma by which a window's mean rate departs from the log's (bias instability and
    rate random walk over that window); accel_white_m_s_rt_s, the specific force's white noise
    density (velocity random walk, m/s/rt-s); gravity_m_s2, what a tilt of the frame leaks into the
    velocity."""

    gyro_white_rad_rt_s: float
    gyro_offset_rad_s: dict[float, float]
    accel_white_m_s_rt_s: float
    gravity_m_s2: float

    @classmethod
    def measured(cls, gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray, dt_s: float,
                 windows_s: tuple[float, ...] = MOTION_WINDOWS_S) -> "RestNoise":
        """From the log itself, robustly: Allan deviations by the median of the squared differences of
        adjacent block means (a median, so that motion in a minority of the blocks does not raise
        them) at tau = REST_TAU_S for the white noise and at each window length for the offsets;
        capped at REST_NOISE_CAP (no sensor at rest is noisier: a log that is, moves through most
        of its length)."""
        white_g = min(_robust_adev(gyro_rad_s, dt_s, REST_TAU_S) * math.sqrt(REST_TAU_S),
                      REST_NOISE_CAP["gyro_white_rad_rt_s"])
        white_a = min(_robust_adev(accel_m_s2, dt_s, REST_TAU_S) * math.sqrt(REST_TAU_S),
                      REST_NOISE_CAP["accel_white_m_s_rt_s"])
        offsets = {w: min(_robust_adev(gyro_rad_s, dt_s, w), REST_NOISE_CAP["gyro_offset_rad_s"]) for w in windows_s}
        gravity = float(np.linalg.norm(np.median(accel_m_s2, axis=0)))
        return cls(white_g, offsets, white_a, gravity)


def _robust_adev(rate: np.ndarray, dt_s: float, tau_s: float) -> float:
    """The largest axis's Allan deviation of ``rate`` (N, 3) at ``tau_s``, robust to a minority of
    disturbed blocks: rt(median(d^2) / 0.455 / 2) of the differences d of adjacent tau-means (0.455:
    the median of chi-square with one degree of freedom); 0 where the log holds fewer than 5 blocks."""
    n = max(1, int(round(tau_s / dt_s)))
    blocks = len(rate) // n
    if blocks < 5:
        return 0.0
    means = rate[: blocks * n].reshape(blocks, n, -1).mean(axis=1)
    d = np.diff(means, axis=0)
    return float(np.sqrt(np.max(np.median(d ** 2, axis=0)) / 0.4549 / 2.0))


def _largest_difference_sd(series: np.ndarray, grid: int = 64) -> float:
    """The largest standard deviation over draws of X(t) - X(s), any axis, for t and s on ``grid``
    times spread over the window (endpoints included): series (draws, n, 3)."""
    at = np.unique(np.linspace(0, series.shape[1] - 1, grid).round().astype(int))
    x = series[:, at, :]
    differences = x[:, :, None, :] - x[:, None, :, :]
    return float(np.sqrt(np.max(np.var(differences, axis=0))))


def _spreads(blocks: np.ndarray) -> np.ndarray:
    """(M,) the norm over axes of each block's range (max - min) in time: blocks (M, n, 3)."""
    return np.linalg.norm(blocks.max(axis=1) - blocks.min(axis=1), axis=1)


@dataclass(frozen=True)
class RestLimits:
    """The spreads in one window length (s) that count as motion: turn_rad, velocity_m_s, each the
    floor (TURN_LIMIT_DEG, SPEED_LIMIT_M_S) or, where larger, what this log's noise at rest
    exceeds in any of its ``windows`` such windows with chance at most its share of
    FALSE_REFUSAL (noise_turn_rad, noise_velocity_m_s)."""

    window_s: float
    windows: int
    noise_turn_rad: float
    noise_velocity_m_s: float

    @property
    def turn_rad(self) -> float:
        return max(TURN_LIMIT_DEG * DEG, self.noise_turn_rad)

    @property
    def velocity_m_s(self) -> float:
        return max(SPEED_LIMIT_M_S, self.noise_velocity_m_s)

    def to_dict(self) -> dict:
        return {"window_s": self.window_s, "turn_deg": self.turn_rad / DEG, "velocity_m_s": self.velocity_m_s,
                "noise_turn_deg": self.noise_turn_rad / DEG, "noise_velocity_m_s": self.noise_velocity_m_s}


def rest_limits(rest: RestNoise, dt_s: float, window_s: float, windows: int, share: float,
                draws: int = REST_DRAWS, seed: int = 0) -> RestLimits:
    """The motion test's limits for windows of ``window_s`` at rest (docs/alignment.md, "At rest").

    Each statistic S (the turn's and the detrended velocity's spread, as :func:`find_motion`
    computes them) is, to first order in the small tilt, the supremum of a centred Gaussian
    process: the angle is the integrated gyro noise (white, plus the window's offset), the
    velocity the integrated accelerometer noise plus gravity times the tilt.  Borell-TIS
    (Adler and Taylor, *Random Fields and Geometry*, 2007, thm. 2.1.1) bounds its tail,
    P(S > E S + u) <= exp(-u^2 / (2 s^2)), s^2 the largest variance of the process, here that of
    a difference of two of its values in time (on one axis: the axes are independent).  E S and s
    come from ``draws`` simulated windows of the noise (seeded: the same log gives the same
    limits), each with three of its standard errors added; a union over the log's ``windows`` windows sets
    u = s rt(2 ln(windows / share)), ``share`` the false-refusal chance this statistic and length
    may spend."""
    n = max(2, int(round(window_s / dt_s)))
    rng = np.random.default_rng(seed)
    offset = rest.gyro_offset_rad_s.get(window_s, 0.0)
    rate = rng.standard_normal((draws, n, 3)) * (rest.gyro_white_rad_rt_s / math.sqrt(dt_s)) \
        + rng.standard_normal((draws, 1, 3)) * offset
    angle = np.cumsum(rate, axis=1) * dt_s
    leak = rest.gravity_m_s2 * np.stack([angle[..., 1], -angle[..., 0], np.zeros_like(angle[..., 0])], axis=-1)
    force = rng.standard_normal((draws, n, 3)) * (rest.accel_white_m_s_rt_s / math.sqrt(dt_s)) + leak
    velocity = detrended(np.cumsum(force, axis=1) * dt_s)
    u = math.sqrt(2.0 * math.log(max(windows, 1) / share))
    out = []
    for series in (angle - angle[:, :1], velocity):
        spread = _spreads(series)
        expected = float(spread.mean() + 3.0 * spread.std(ddof=1) / math.sqrt(draws))
        s = _largest_difference_sd(series) * (1.0 + 3.0 / math.sqrt(2.0 * (draws - 1)))   # three standard errors
        out.append(expected + s * u)
    return RestLimits(window_s, windows, out[0], out[1])
