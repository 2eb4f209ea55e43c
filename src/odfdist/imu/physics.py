"""The log's physics checked against what the user said: units, latitude, gravity, axes, rest.

A sensor at rest reads the Earth rate (Omega, 15.04 deg/h) on its gyros and normal gravity on its
accelerometers, both constant in the body frame.  What the log reads over the coarse window is
compared with what the place, the grade and the declared units and axes imply; each departure is
a :class:`LogWarning` naming the quantity, the value measured and the value expected, or an
:class:`~odfdist.errors.InputError` where the answer would be meaningless (a unit off by 57.3, a
latitude in the wrong hemisphere, a vehicle that moved).

Motion and disturbance are found in the samples themselves (:func:`find_motion`): the rates less
their median (which removes the bias and the Earth rate, constant for a sensor at rest) turn a
body-fixed frame, the specific force is integrated in it, and per window the turn and the
velocity are compared with what the log's own noise reaches at rest (:func:`rest_limits`, at a
false-refusal chance of FALSE_REFUSAL a log, never below the floors TURN_LIMIT_DEG and
SPEED_LIMIT_M_S) and, for the disturbed spans, with the quiet windows of the same log.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError
from ..model.earth import EARTH_RATE_RAD_S, Place
from ..model.units import DEG, DEG_H, UG
from .rest import (
    FALSE_REFUSAL,
    MOTION_WINDOWS_S,
    SPEED_LIMIT_M_S,
    TURN_LIMIT_DEG,
    RestLimits,
    RestNoise,
    _spreads,
    rest_limits,
)
from .strapdown import chained_turns, detrended

#: a sensor whose heading limit (gyro bias / (Omega cos lat)) exceeds this cannot find north:
#: it is levelled, and its heading is not answered (the small-angle error model would not hold)
LEVEL_ONLY_HEADING_LIMIT_DEG = 10.0
#: the gyro magnitudes a wrong unit gives, as multiples of the Earth rate
UNIT_MISTAKES = {"deg/s under a rad/s header? write gyro_x (deg/s)": 1 / DEG,
                 "rad/s under a deg/s header? write gyro_x (rad/s)": DEG,
                 "deg/h under a rad/s header? write gyro_x (deg/h)": 1 / DEG_H}
GRAVITY_ANOMALY_M_S2 = 3e-3       # |g - normal gravity| the Earth's anomalies and deflections reach
SPAN_WINDOW_S = 5.0               # disturbed spans: windows this long
DISTURBED_FACTOR = 3.0            # a window this many times the log's median rms is disturbed


@dataclass(frozen=True)
class LogWarning:
    """quantity: what was checked ("gyro magnitude", "latitude", ...); message: one line, plain numbers."""

    quantity: str
    message: str

    def to_dict(self) -> dict:
        return {"quantity": self.quantity, "message": self.message}


def hemisphere(lat_deg: float) -> str:
    return f"{abs(lat_deg):.2f} deg {'N' if lat_deg >= 0 else 'S'}"


# ---------------------------------------------------------------- units and the gyros' reach
@dataclass(frozen=True)
class GyroReading:
    """What the mean rate says: its ratio to the Earth rate, the least bias it implies (rad/s), and
    the bias the sensor must be taken to have (rad/s): the grade's, or that least bias where it is
    beyond the grade's reach."""

    ratio: float
    least_bias_rad_s: float
    bias_rad_s: float

    def heading_limit_deg(self, lat_deg: float) -> float:
        """The heading 1 sigma no alignment at ``lat_deg`` can beat: bias / (Omega cos lat), at most 180 deg."""
        return math.degrees(min(self.bias_rad_s / (EARTH_RATE_RAD_S * math.cos(math.radians(lat_deg))), math.pi))

    def can_gyrocompass(self, lat_deg: float) -> bool:
        return self.heading_limit_deg(lat_deg) <= LEVEL_ONLY_HEADING_LIMIT_DEG


def check_gyro_magnitude(w_mean_rad_s: np.ndarray, grade, sigma_mean_rad_s: float,
                         warnings: list[LogWarning]) -> GyroReading:
    """The mean rate's magnitude against the Earth rate: a wrong unit is an error where the grade rules
    out the bias it would take; a bias beyond the grade's is a warning; both set what the sensor can do.
    sigma_mean_rad_s: 1 sigma per axis of the mean rate's error from noise and sway (not the bias)."""
    magnitude = float(np.linalg.norm(w_mean_rad_s))
    ratio = magnitude / EARTH_RATE_RAD_S
    least_bias = abs(magnitude - EARTH_RATE_RAD_S)
    sigma = math.sqrt(3 * grade.gyro_bias_rad_s ** 2 + 3 * sigma_mean_rad_s ** 2)
    plausible = least_bias <= 5 * sigma
    if not plausible:
        for hint, factor in UNIT_MISTAKES.items():
            if abs(ratio / factor - 1) < 0.15 and grade.gyro_bias_rad_s < 0.1 * factor * EARTH_RATE_RAD_S:
                raise InputError(f"gyro magnitude: the gyros read {ratio:.4g}x the Earth rate at rest: {hint}")
        warnings.append(LogWarning(
            "gyro magnitude",
            f"the gyros read {ratio:.4g}x the Earth rate at rest ({magnitude / DEG:.4g} deg/s): a bias of at least "
            f"{least_bias / DEG_H:.4g} deg/h, beyond the grade {grade.name}'s {grade.gyro_bias_deg_h:.4g} deg/h "
            "(a MEMS sensor? `grade` mems or a TOML with its figures)"))
    return GyroReading(ratio, least_bias, max(grade.gyro_bias_rad_s, least_bias if not plausible else 0.0))


def grade_from_log(w_mean_rad_s: np.ndarray, sigma_mean_rad_s: float, arw_rad_rt_s: float | None,
                   noisier_factor: float) -> tuple:
    """(Grade, the line saying why): the preset a log at rest shows where no grade is given, the
    first of PRESETS (navigation, tactical, mems, consumer) whose gyro bias explains the mean rate's
    departure from the Earth rate within the magnitude check's 5 sigma (:func:`check_gyro_magnitude`)
    and whose ARW the measured one (rad/rt-s; None where the log's deviation is not the noise alone,
    a swaying base: then only the bias decides) does not exceed by ``noisier_factor``; else the
    noisiest preset.  A mean rate a wrong unit explains (57.3x, 1/57.3x, 206265x the Earth rate) is
    the error it is under any grade that gyrocompasses, not a grade to pick."""
    from .grade import PRESETS

    magnitude = float(np.linalg.norm(w_mean_rad_s))
    ratio = magnitude / EARTH_RATE_RAD_S
    least_bias = abs(magnitude - EARTH_RATE_RAD_S)
    for hint, factor in UNIT_MISTAKES.items():
        if abs(ratio / factor - 1) < 0.15:
            raise InputError(f"gyro magnitude: the gyros read {ratio:.4g}x the Earth rate at rest: {hint} (or, for a "
                             "sensor this biased, give `grade`)")
    presets = list(PRESETS.values())
    chosen = next((g for g in presets
                   if least_bias <= 5 * math.sqrt(3 * g.gyro_bias_rad_s ** 2 + 3 * sigma_mean_rad_s ** 2)
                   and (arw_rad_rt_s is None or arw_rad_rt_s <= noisier_factor * g.arw_rad_rt_s)), presets[-1])
    noise = "its noise is not resolved (the base sways)" if arw_rad_rt_s is None else \
        f"its ARW is {arw_rad_rt_s / DEG * 60:.4g} deg/rt-h"
    return chosen, (f"from the log: its gyros read {ratio:.4g}x the Earth rate, a bias of at least "
                    f"{least_bias / DEG_H:.4g} deg/h, and {noise}; `grade` sets it")


# ---------------------------------------------------------------- place
def latitude_from_gyros(w_mean_rad_s: np.ndarray, f_mean_m_s2: np.ndarray, sigma_w_rad_s: float) -> tuple[float, float]:
    """(latitude deg, 1 sigma deg) from the Earth rate's vertical component: sin L = w . f / (|f| Omega),
    the specific force pointing up at rest; sigma from a rate error ``sigma_w_rad_s`` on that component."""
    sin_lat = float(np.dot(w_mean_rad_s, f_mean_m_s2) / (np.linalg.norm(f_mean_m_s2) * EARTH_RATE_RAD_S))
    lat = math.degrees(math.asin(max(-1.0, min(1.0, sin_lat))))
    cos_lat = max(math.cos(math.radians(lat)), 1e-3)
    return lat, math.degrees(sigma_w_rad_s / EARTH_RATE_RAD_S / cos_lat)


def check_latitude_given(lat_deg: float, measured: tuple[float, float], option: str,
                         warnings: list[LogWarning]) -> None:
    """--lat-deg against the gyros' latitude: an error beyond 5 sigma + 0.5 deg, a warning beyond 3 sigma + 0.1."""
    lat, sigma = measured
    off = abs(lat - lat_deg)
    text = (f"the gyros put you at {abs(lat):.2f} +- {sigma:.2g} deg {'N' if lat >= 0 else 'S'}, not "
            f"{hemisphere(lat_deg)}")
    if off > 5 * sigma + 0.5:
        raise InputError(f"{option}: {lat_deg:g}: {text}; give the latitude of the place, or {option} auto")
    if off > 3 * sigma + 0.1:
        warnings.append(LogWarning("latitude", f"{option} {lat_deg:g}: {text}"))


def check_gravity(f_mean_m_s2: np.ndarray, place: Place, grade, vrw_m_s_rt_s: float,
                  window_s: float, warnings: list[LogWarning]) -> None:
    """The specific force's magnitude against normal gravity at the place (tolerance: 5 sigma of the grade's
    bias and the measured noise, plus what the Earth's gravity anomalies reach)."""
    measured = float(np.linalg.norm(f_mean_m_s2))
    expected = place.gravity_m_s2
    sigma = math.sqrt(grade.accel_bias_m_s2 ** 2 + vrw_m_s_rt_s ** 2 / window_s)
    if abs(measured - expected) > 5 * sigma + GRAVITY_ANOMALY_M_S2:
        warnings.append(LogWarning(
            "gravity",
            f"the accelerometers read {measured:.5f} m/s^2 at rest; normal gravity at {hemisphere(place.lat_deg)}, "
            f"{place.height_m:g} m is {expected:.5f} m/s^2 ({abs(measured - expected) / UG:.0f} ug apart): check `lat_deg`, "
            "`height_m` and the accelerometers' scale"))


def check_roll(roll_deg: float, warnings: list[LogWarning], axes_read: str = "frd") -> None:
    """A roll beyond 90 deg: the sensor upside down, or the log's axes not the ``axes_read`` (frd,
    flu, rfu) it was read in; the hint names the other axes (FRD and FLU differ by half a turn in
    roll, so the one of those two not given comes first)."""
    if abs(roll_deg) > 90.0:
        others = sorted({"frd", "flu", "rfu"} - {axes_read}, key=lambda a: a == "rfu")
        warnings.append(LogWarning(
            "roll", f"roll {roll_deg:.1f} deg: upside down, or the log's axes are not {axes_read.upper()} as read? "
                    f"declare them: `axes` {' or `axes` '.join(others)}"))


# ---------------------------------------------------------------- motion and disturbance
@dataclass(frozen=True)
class Span:
    """A stretch of the log (s, log time) and its rms rate (deg/s, less the log's median) and velocity (m/s)."""

    start_s: float
    end_s: float
    rms_rate_deg_s: float
    rms_velocity_m_s: float

    def to_dict(self) -> dict:
        return {"start_s": self.start_s, "end_s": self.end_s, "rms_rate_deg_s": self.rms_rate_deg_s,
                "rms_velocity_m_s": self.rms_velocity_m_s}


@dataclass(frozen=True)
class Motion:
    """The log's disturbance: spans (windows DISTURBED_FACTOR x the median), the whole log's rms rate
    (deg/s) and velocity (m/s), and sway_rad (3,): the rms per axis of the attitude's wobble (the
    integrated rate less its median and its best line), which corrupts a mean rate over T by up to
    rt-2 sway / T."""

    spans: tuple[Span, ...]
    rms_rate_deg_s: float
    rms_velocity_m_s: float
    sway_rad: np.ndarray
    limits: tuple["RestLimits", ...] = ()   # the motion test's, one per window length

    def mean_rate_sigma(self, window_s: float) -> np.ndarray:
        """(3,) rad/s: 1 sigma of a mean rate over ``window_s`` from the sway's net turn."""
        return np.sqrt(2.0) * self.sway_rad / window_s


def _windows(x: np.ndarray, n: int) -> np.ndarray:
    m = len(x) // n
    return x[: m * n].reshape(m, n, *x.shape[1:])


def _refuse_motion(what: str, time_s: np.ndarray, series: np.ndarray, spreads: np.ndarray, starts: np.ndarray,
                   n_motion: int, bound: float, limit: RestLimits) -> None:
    """The InputError for the first run of windows whose spread is beyond ``bound``: the whole turn
    (from its first window over the limit to its last) or the largest velocity change, its times,
    and the limit it passed."""
    first = int(np.argmax(spreads > bound))
    last = first
    while last + 1 < len(spreads) and spreads[last + 1] > bound:
        last += 1
    i, j = starts[first], starts[last] + n_motion - 1
    if what == "turned":
        turn = series[i:j + 1]
        detail = f"{np.degrees(np.linalg.norm(turn.max(axis=0) - turn.min(axis=0))):.3g} deg"
        beyond = f"{bound / DEG:.3g} deg"
        floor = bound <= TURN_LIMIT_DEG * DEG
    else:
        detail = f"a velocity change of {spreads[first:last + 1].max():.3g} m/s"
        beyond = f"{bound:.3g} m/s"
        floor = bound <= SPEED_LIMIT_M_S
    why = "the least counted as motion" if floor else \
        f"what this log's noise reaches at rest once in {1 / FALSE_REFUSAL:.0f} logs"
    raise InputError(f"IMU log: the vehicle {what} ({detail}) between {time_s[i]:.2f} s and {time_s[j]:.2f} s, "
                     f"beyond {beyond} within {limit.window_s:g} s ({why}); alignment needs it at rest: cut the log "
                     "with `start_s` and `end_s`")


@dataclass(frozen=True)
class MotionTest:
    """The motion test of one log (:func:`motion_test`): rate less its median (N, 3) rad/s, the
    angle it turns and the velocity in the frame it keeps (N, 3), and each window length's limits;
    what :func:`still_spans` and :func:`find_motion` both judge, made once for a log."""

    dt_s: float
    rate: np.ndarray
    angle: np.ndarray
    velocity: np.ndarray
    limits: tuple[RestLimits, ...]

    def windows(self):
        """(what, window length's limits, starts, n, spreads (len(starts),), bound, series) for each
        statistic ("turned": the angle, "moved": the velocity less its best line) and length."""
        for limit in self.limits:
            n = max(2, int(round(limit.window_s / self.dt_s)))
            starts = np.arange(0, max(1, len(self.rate) - n), max(1, n // 4))
            for what, series, bound in (("turned", self.angle, limit.turn_rad),
                                        ("moved", self.velocity, limit.velocity_m_s)):
                blocks = np.stack([series[i:i + n] for i in starts])
                if what == "moved":   # a slow drift from an offset in the specific force (a frame turned by gyro noise)
                    blocks = detrended(blocks)
                yield what, limit, starts, n, _spreads(blocks), bound, series


def motion_test(time_s: np.ndarray, gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray) -> MotionTest:
    dt = float(np.median(np.diff(time_s)))
    rate = gyro_rad_s - np.median(gyro_rad_s, axis=0)
    frames = chained_turns(Rotation.from_rotvec(rate[:-1] * dt).as_matrix())   # the frame a sensor at rest keeps
    f_fixed = np.einsum("kij,kj->ki", frames, accel_m_s2)
    velocity = np.cumsum(f_fixed - np.median(f_fixed, axis=0), axis=0) * dt
    angle = np.cumsum(rate, axis=0) * dt
    duration = float(time_s[-1] - time_s[0])
    lengths = tuple(w for w in MOTION_WINDOWS_S if w <= duration) or (MOTION_WINDOWS_S[0],)
    rest = RestNoise.measured(gyro_rad_s, accel_m_s2, dt, lengths)
    share = FALSE_REFUSAL / (2 * len(lengths))   # each statistic at each length spends its share
    limits = []
    for window_s in lengths:
        n = max(2, int(round(window_s / dt)))
        limits.append(rest_limits(rest, dt, window_s, len(np.arange(0, max(1, len(time_s) - n), max(1, n // 4))), share))
    return MotionTest(dt, rate, angle, velocity, tuple(limits))


@dataclass(frozen=True)
class StillSpans:
    """A log's stretches at rest by the motion test (:func:`still_spans`): ``spans`` (start_s, end_s)
    in log time, in order, and ``moving_s`` how much of the log is covered by windows that moved."""

    spans: tuple[tuple[float, float], ...]
    moving_s: float

    @property
    def moved(self) -> bool:
        return self.moving_s > 0

    def longest(self) -> tuple[float, float] | None:
        return max(self.spans, key=lambda s: s[1] - s[0]) if self.spans else None


def still_spans(time_s: np.ndarray, gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray,
                test: MotionTest | None = None) -> StillSpans:
    """Where a log stands still: every sample of every window whose turn or velocity spread is beyond
    its limit (the motion test of :func:`find_motion`, the same noise-scaled limits) is moving; the
    still spans are the runs of the others.  A window reaches a little past the motion it holds,
    so the spans keep clear of it by up to a window.  ``test``: this log's :func:`motion_test`, where
    already made."""
    test = test or motion_test(time_s, gyro_rad_s, accel_m_s2)
    moving = np.zeros(len(time_s), dtype=bool)
    for _, _, starts, n, spreads, bound, _ in test.windows():
        for i in starts[spreads > bound]:
            moving[i:i + n] = True
    spans = []
    k = 0
    while k < len(moving):
        if moving[k]:
            k += 1
            continue
        j = k
        while j + 1 < len(moving) and not moving[j + 1]:
            j += 1
        if j > k:
            spans.append((float(time_s[k]), float(time_s[j])))
        k = j + 1
    return StillSpans(tuple(spans), float(moving.sum() * test.dt_s))


def find_motion(time_s: np.ndarray, gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray,
                test: MotionTest | None = None) -> Motion:
    """Refuse a log in which the vehicle moved (a turn or a velocity change beyond what the log's own
    noise at rest reaches, :func:`rest_limits`, and never less than the floors, in windows of each
    of MOTION_WINDOWS_S); return its disturbed spans and the limits used.  gyro, accel: rates (N,
    3) rad/s and m/s^2, body; ``test``: this log's :func:`motion_test`, where already made."""
    test = test or motion_test(time_s, gyro_rad_s, accel_m_s2)
    dt, rate, angle, velocity, limits = test.dt_s, test.rate, test.angle, test.velocity, test.limits
    for what, limit, starts, n_motion, spreads, bound, series in test.windows():
        if spreads.max() > bound:
            _refuse_motion(what, time_s, series, spreads, starts, n_motion, bound, limit)
    n_span = max(2, min(int(round(SPAN_WINDOW_S / dt)), len(time_s)))   # a log shorter than a span window: one window
    rate_w = _windows(rate, n_span)
    vel_w = _windows(velocity, n_span)
    rms_rate = np.sqrt(np.mean(np.sum(rate_w ** 2, axis=2), axis=1))
    vel_dev = detrended(vel_w)
    rms_vel = np.sqrt(np.mean(np.sum(vel_dev ** 2, axis=2), axis=1))
    disturbed = (rms_rate > DISTURBED_FACTOR * np.median(rms_rate)) | (rms_vel > DISTURBED_FACTOR * np.median(rms_vel))
    spans = []
    k = 0
    while k < len(disturbed):
        if not disturbed[k]:
            k += 1
            continue
        j = k
        while j + 1 < len(disturbed) and disturbed[j + 1]:
            j += 1
        sl = slice(k, j + 1)
        spans.append(Span(float(time_s[k * n_span]), float(time_s[min((j + 1) * n_span, len(time_s) - 1)]),
                          float(np.sqrt(np.mean(rms_rate[sl] ** 2)) / DEG), float(np.sqrt(np.mean(rms_vel[sl] ** 2)))))
        k = j + 1
    wobble = detrended(angle)
    return Motion(tuple(spans), float(np.sqrt(np.mean(rms_rate ** 2)) / DEG), float(np.sqrt(np.mean(rms_vel ** 2))),
                  np.sqrt(np.mean(wobble ** 2, axis=0)), tuple(limits))


def zupt_noise(z_m_s: np.ndarray, period_s: float, step_sigma_m_s: float, window_s: float = 30.0) -> float:
    """1 sigma (m/s) of the zero-velocity measurement's disturbance, from the mechanized velocity z
    (steps, 2) itself.  The velocity that sway at a lever arm and vibration add wanders and returns;
    the error states make it grow slowly.  So: the variance of z's departure from a local quadratic
    (Savitzky-Golay over ``window_s``, which follows the slow growth), less what the velocity random
    walk (``step_sigma_m_s`` per step, the filter's own VRW rt-T) leaves in that departure (exactly:
    the sum of the squared partial sums of the detrending's impulse response), on the worse axis;
    and never below the white-velocity term Q of the Allan analysis of z's rate of change
    (:mod:`.allan`) nor ``step_sigma_m_s`` itself."""
    from scipy.signal import savgol_coeffs, savgol_filter

    from .allan import axis_noise

    width = int(round(window_s / period_s)) | 1
    if len(z_m_s) < 3 * width:
        return step_sigma_m_s
    residual = z_m_s - savgol_filter(z_m_s, width, 2, axis=0, mode="interp")
    residual = residual[width // 2: len(z_m_s) - width // 2]
    response = -savgol_coeffs(width, 2)
    response[width // 2] += 1.0
    walk_share = float(np.sum(np.cumsum(response) ** 2))
    disturbance = float(np.max(np.mean(residual ** 2, axis=0))) - walk_share * step_sigma_m_s ** 2
    rate = np.diff(z_m_s, axis=0) / period_s
    q = [axis_noise(f"velocity {i}", rate[:, i], period_s).terms["quantization"].value for i in range(rate.shape[1])]
    return math.sqrt(max(step_sigma_m_s ** 2, max(q) ** 2, disturbance))
