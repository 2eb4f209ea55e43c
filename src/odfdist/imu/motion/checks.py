"""What the two logs of an alignment in motion say of themselves before any filter runs: their
clocks, their units and axes, their sensors' reach, and the GNSS's own noise.

**Clocks.**  The IMU's and the GNSS's time spans must overlap; where they do not, the line says
what each clock looks like (GPS time of week, Unix time, a clock in ms) and by how much they
miss.  Where they do, the vehicle's own motion says how they are related: its turn rate about the
vertical (the gyros along the mean specific force, against the GNSS course's rate) and its
horizontal acceleration (the specific force off that vertical, against the GNSS velocity's rate),
on a GRID_HZ grid, are cross-correlated over lags of +-MAX_LAG_S.  A clear peak (a normalized
correlation of CLEAR_MATCH, or of LEAST_MATCH standing PROMINENCE standard deviations of the
correlation curve above the curve elsewhere; the turns or the accelerations large enough to
tell: MOTION_RMS) at a lag beyond the latency the filter estimates (options.MAX_LATENCY_S) is a clock offset, named
with the option that removes it (the GNSS clock ahead by 18 s: GPS time against UTC's leap
seconds); no peak where the GNSS shows the vehicle turning or changing speed is two logs that are
not the same drive, or an IMU that did not move with it.

**Physics.**  The turn rates' ratio (the gyros' turn about the vertical over the GNSS course's,
fitted over the turns) is 1 for gyros in rad/s, 57.3 for deg/s read as rad/s, -1 for a
left-handed axis set (one axis negated) or a GNSS mirrored north-south or east-west; the mean
specific force points up the body's -z in FRD; a run of identical samples is an IMU that froze;
the gyros' mean turn about the vertical beyond the GNSS course's, and the mean of the other two
axes over the drive, bound the gyro bias, checked against the grade.

**GNSS noise.**  Where a receiver's velocity scatters from fix to fix more than its stated 1 sigma
allows (the second difference of a smooth track is noise: its median absolute value, a Gaussian's
0.6745 sigma, over sqrt(6) estimates the sigma, the track's few jerks aside), the stated sigma
is raised to the scatter and the line says so; it is never lowered (a
receiver's errors are correlated, and a smooth series hides them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ...errors import InputError
from ...model.units import DEG
from ..gnss import GnssLog
from ..grade import Grade
from ..physics import LogWarning
from ..samples import ImuLog
from .options import MAX_LATENCY_S

GRID_HZ = 10.0          # the clock check's grid, Hz
MAX_LAG_S = 30.0        # lags searched, s (at most a third of the overlap)
PROMINENCE = 4.0        # a correlation peak this many of the curve's standard deviations above the rest is the logs' relation
CLEAR_MATCH = 0.7       # ... and one this high is, however broad (a smooth, periodic drive's curve)
LEAST_MATCH = 0.3       # below this no peak is
MIRROR_FACTOR = 3.0     # the reflection's misfit this many times smaller than the motion's own: a mirror image
MOTION_RMS = (0.02, 0.15)   # turn rate (rad/s) and horizontal acceleration (m/s^2) rms below which the motion says nothing
FROZEN_S = 0.5          # identical samples for this long are a frozen IMU
TURN_SPEED_M_S = 3.0    # the GNSS course's rate is used above this speed
BIAS_REFUSE_SIGMAS = 4.0    # a gyro bias beyond this many of the grade's 1 sigma is refused
BIAS_WARN_SIGMAS = 3.0      # ... and beyond this, named
NOISE_RAISE = 1.5       # the GNSS velocity's scatter beyond this many times its sigma raises the sigma
MAX_SCATTER_INTERVAL_S = 0.5   # ... judged only where the fixes come at least this often, s


@dataclass(frozen=True)
class ClockRelation:
    """What the motion says of the two clocks: lag_s (the GNSS tags late by this against the IMU's
    events, s), the peak's normalized correlation and its prominence (how many of the correlation
    curve's standard deviations it stands above the curve away from it; None where the motion was
    too little to tell); the logs' common time (s)."""

    lag_s: float | None
    match: float | None
    overlap_s: tuple[float, float]
    prominence: float | None = None
    reflected: bool = False      # the motions match as mirror images: one log's axes left-handed


@dataclass(frozen=True)
class Checked:
    """The logs as the filter will take them (the GNSS with its sigmas raised where its scatter
    says so), the clock relation found, and every note (imu.physics.LogWarning)."""

    gnss: GnssLog
    clock: ClockRelation
    warnings: list[LogWarning]
    turn_ratio: float | None


def _span(t: np.ndarray) -> str:
    return f"{t[0]:.6g} to {t[-1]:.6g} s"


def _clock_base(t0: float, span: float) -> str:
    if 1.0e17 < t0 < 3.0e18:
        return "nanoseconds since 1970 (ROS time in ns)"
    if 1.0e8 < t0 < 3.0e9:
        return "seconds since 1970 (Unix or absolute ROS time)"
    if 0.0 <= t0 < 604800.0 and t0 + span <= 605000.0 and t0 > 3600.0:
        return "GPS time of week"
    return ""


def check_overlap(imu: ImuLog, gnss: GnssLog, latency_s: float) -> tuple[float, float]:
    """(start, end) of the two logs' common time, s; InputError naming both spans and what each
    clock looks like where they do not overlap, or only by less than a second."""
    ti, tg = imu.time_s, gnss.time_s - latency_s
    lo, hi = max(ti[0], tg[0]), min(ti[-1], tg[-1])
    if hi - lo >= 1.0:
        return float(lo), float(hi)
    if hi > lo or (ti[0] <= tg[0] and tg[-1] <= ti[-1]):
        raise InputError(f"`gnss`: {gnss.fixes} fix(es) over {_span(tg)}, inside the IMU's {_span(ti)}: too few to "
                         "align on (a drive needs its velocity to change by 3 m/s within 10 s of fixes)")
    span_i, span_g = ti[-1] - ti[0], tg[-1] - tg[0]
    hints = []
    if span_i > 0 and 700 < span_g / span_i < 1400:
        hints.append("the GNSS spans about 1000x the IMU's time: its time in ms?")
    elif span_g > 0 and 700 < span_i / span_g < 1400:
        hints.append("the IMU spans about 1000x the GNSS's time: the IMU's time in ms? say so in its header: time (ms)")
    for name, t, span in (("GNSS", tg, span_g), ("IMU", ti, span_i)):
        base = _clock_base(float(t[0]), float(span))
        if base:
            hints.append(f"the {name} times look like {base}")
    if not hints:
        hints.append(f"the GNSS clock is {tg[0] - ti[0]:+.6g} s from the IMU's: two clocks; put the fixes on the "
                     "IMU's clock (`gnss_clock_offset_s`)")
    raise InputError(f"`gnss`: the GNSS log's time {_span(tg)} does not overlap the IMU's {_span(ti)} ("
                     + "; ".join(hints) + ")")


def imu_signals(imu: ImuLog, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """On ``grid`` (s, inside the IMU's span): the IMU's turn rate about the vertical (rad/s: the
    gyros along the mean specific force) and its specific force across that vertical as a complex
    number (its two components in a fixed frame of that plane, m/s^2), each averaged over the
    grid's cells and then over 0.5 s (a receiver's own smoothing).  The plane's frame turns with the
    body as the track's (along, right) does with the vehicle: the two complex series differ by a
    fixed rotation (the IMU's mount in yaw) for a right-handed IMU, by a reflection for a left-handed
    one."""
    gyro, accel = imu.rates()
    up = np.mean(accel, axis=0)          # the specific force's mean: up, in the body's axes
    up = up / np.linalg.norm(up)
    e1 = np.cross(up, [0.0, 0.0, 1.0] if abs(up[2]) < 0.9 else [1.0, 0.0, 0.0])
    e1 = e1 / np.linalg.norm(e1)
    e2 = np.cross(-up, e1)           # e1, e2, down right-handed, as the track's along, right, down
    edges = np.concatenate([grid - 0.5 / GRID_HZ, [grid[-1] + 0.5 / GRID_HZ]])
    idx = np.searchsorted(edges, imu.time_s) - 1
    inside = (idx >= 0) & (idx < len(grid))
    count = np.maximum(np.bincount(idx[inside], minlength=len(grid)), 1)
    mean = lambda x: np.bincount(idx[inside], weights=x[inside], minlength=len(grid)) / count   # noqa: E731
    return _smooth(mean(-(gyro @ up))), _smooth(mean(accel @ e1) + 1j * mean(accel @ e2))   # turns about down


def gnss_signals(gnss: GnssLog, grid: np.ndarray, latency_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """On ``grid`` (s, inside the GNSS's span less the latency): the course's rate (rad/s), the
    horizontal acceleration in the track's own frame as a complex number (along + i across the
    course, m/s^2; both 0 where the speed is below TURN_SPEED_M_S: no course), and where the
    vehicle moves."""
    tg = gnss.time_s - latency_s
    v = gnss.vel_ned_m_s
    speed = np.hypot(v[:, 0], v[:, 1])
    course = np.unwrap(np.arctan2(v[:, 1], v[:, 0]))
    mid, dt = 0.5 * (tg[1:] + tg[:-1]), np.diff(tg)
    moving = np.interp(grid, tg, speed) > TURN_SPEED_M_S
    rate = np.where(moving, np.interp(grid, mid, np.diff(course) / dt), 0.0)
    a_ne = np.interp(grid, mid, np.diff(v[:, 0]) / dt) + 1j * np.interp(grid, mid, np.diff(v[:, 1]) / dt)
    along = np.where(moving, a_ne * np.exp(-1j * np.interp(grid, tg, course)), 0.0)
    return _smooth(rate), _smooth(along), moving


def _smooth(x: np.ndarray) -> np.ndarray:
    width = max(1, int(round(0.5 * GRID_HZ)))
    return np.convolve(x, np.ones(width) / width, mode="same")


def _correlation(a: np.ndarray, b: np.ndarray, shift: int, lags: np.ndarray, mirrored: bool = False) -> np.ndarray:
    """|sum a[i] conj(b[i + shift + lag])| over the common indices, normalized by the two series'
    whole energies (the biased estimator: a short overlap at a far lag cannot score high), per lag:
    for complex series free of a fixed rotation between them (the IMU's mount in yaw is not known);
    mirrored: of the reflection, sum a[i] b[i + shift + lag]."""
    a, b = a - a.mean(), b - b.mean()
    norm = math.sqrt(float(np.sum(np.abs(a) ** 2)) * float(np.sum(np.abs(b) ** 2)))
    out = np.full(len(lags), np.nan)
    if norm <= 0:
        return out
    for k, lag in enumerate(lags):
        d = shift + lag
        i0, i1 = max(0, -d), min(len(a), len(b) - d)
        if i1 - i0 < 10 * GRID_HZ:
            continue
        x, y = a[i0:i1], b[i0 + d:i1 + d]
        out[k] = abs(np.sum(x * (y if mirrored else np.conj(y)))) / norm
    return out


def clock_relation(imu: ImuLog, gnss: GnssLog, latency_s: float, overlap: tuple[float, float]) -> ClockRelation:
    """The lag at which the vehicle's turns and accelerations in the two logs match best (the module
    docstring): the correlation curve's peak, where it stands PROMINENCE of the curve's spread
    above the curve away from it; lag None where the GNSS shows too little motion to tell."""
    step = 1.0 / GRID_HZ
    imu_grid = np.arange(imu.time_s[0], imu.time_s[-1], step)
    g0 = gnss.time_s[0] - latency_s
    gnss_grid = imu_grid[0] + step * np.arange(math.ceil((g0 - imu_grid[0]) / step),
                                               math.floor((gnss.time_s[-1] - latency_s - imu_grid[0]) / step) + 1)
    turn, f_h = imu_signals(imu, imu_grid)
    rate, a_g, _ = gnss_signals(gnss, gnss_grid, latency_s)
    shift = -int(round((gnss_grid[0] - imu_grid[0]) / step))    # imu index i is gnss index i + shift
    lags = np.arange(-int(MAX_LAG_S * GRID_HZ), int(MAX_LAG_S * GRID_HZ) + 1)
    noise_a, noise_rate = _signal_noise(gnss)
    shows = lambda y, floor, noise: _signal_rms(y, noise) >= max(floor, noise)   # noqa: E731
    moving = [(x, y) for x, y, floor, noise in ((turn, rate, MOTION_RMS[0], noise_rate), (f_h, a_g, MOTION_RMS[1], noise_a))
              if shows(y, floor, noise)]
    if not moving:
        return ClockRelation(None, None, overlap, None)
    reflected = False
    if shows(a_g, MOTION_RMS[1], noise_a):
        # a left-handed IMU (or a mirrored GNSS) matches the horizontal accelerations' reflection better
        # (the turn rates, a scalar, show it only as a sign: turn_ratio)
        direct = _finite_max(_correlation(f_h, a_g, shift, lags))
        mirror = _finite_max(_correlation(f_h, a_g, shift, lags, mirrored=True))
        # a drive whose accelerations lie along one line fits both alike; a mirror image leaves the
        # direct fit's misfit (1 - correlation) MIRROR_FACTOR times the reflection's
        reflected = mirror >= LEAST_MATCH and (1.0 - direct) > MIRROR_FACTOR * (1.0 - mirror)
    scores = [_correlation(x, y, shift, lags, mirrored=reflected and np.iscomplexobj(x)) for x, y in moving]
    score = _finite_mean(np.array(scores)) if len(scores) > 1 else scores[0]
    if np.all(np.isnan(score)):
        return ClockRelation(None, None, overlap, None)
    k = int(np.nanargmax(score))
    away = np.abs(lags - lags[k]) > 2.0 * GRID_HZ
    rest = score[away & np.isfinite(score)]
    prominence = float((score[k] - np.mean(rest)) / np.std(rest)) if len(rest) > 10 and np.std(rest) > 0 else None
    lag = float(lags[k])
    if 0 < k < len(score) - 1 and np.isfinite(score[k - 1]) and np.isfinite(score[k + 1]):
        denom = score[k - 1] - 2.0 * score[k] + score[k + 1]
        if denom < 0:
            lag += 0.5 * (score[k - 1] - score[k + 1]) / denom
    return ClockRelation(lag / GRID_HZ, float(score[k]), overlap, prominence, reflected)


def _signal_noise(gnss: GnssLog) -> tuple[float, float]:
    """The rms noise (m/s^2, rad/s) that the GNSS velocity's own 1 sigma puts on the smoothed
    acceleration and course rate of :func:`gnss_signals`: a mean of velocity differences over the
    smoothing's 0.5 s telescopes to one difference over it, sqrt(2) sigma_v / 0.5 s; the course's, that
    over the median speed."""
    v = gnss.vel_ned_m_s
    speed = np.hypot(v[:, 0], v[:, 1])
    window_s = max(0.5, float(np.median(np.diff(gnss.time_s))) if gnss.fixes > 1 else 0.5)
    noise_a = math.sqrt(2.0) * float(np.median(gnss.sigma_vel_m_s)) / window_s
    moving = speed[speed > TURN_SPEED_M_S]
    return noise_a, noise_a / float(np.median(moving)) if len(moving) else math.inf


def _signal_rms(y: np.ndarray, noise: float) -> float:
    """The rms of y's variation less the noise's share (0 where the noise explains it all)."""
    power = float(np.mean(np.abs(y - y.mean()) ** 2)) - noise ** 2
    return math.sqrt(power) if power > 0 else 0.0


def _finite_max(x: np.ndarray) -> float:
    """The largest finite value of x, nan where there is none (a lag with too little overlap is nan)."""
    finite = x[np.isfinite(x)]
    return float(finite.max()) if len(finite) else math.nan


def _finite_mean(x: np.ndarray) -> np.ndarray:
    """The mean over the first axis of the finite values, nan where a column has none."""
    ok = np.isfinite(x)
    count = ok.sum(axis=0)
    return np.where(count > 0, np.where(ok, x, 0.0).sum(axis=0) / np.maximum(count, 1), math.nan)


def check_clock(relation: ClockRelation, gnss_moves: bool, warnings: list[LogWarning]) -> None:
    """A clock offset beyond what the filter estimates, or no match where the GNSS moves: InputError."""
    if relation.lag_s is None:
        warnings.append(LogWarning("clocks", "the two logs' clocks could not be checked against each other: too "
                                             "little turning and speed change to match"))
        return
    clear = relation.match >= CLEAR_MATCH or (relation.match >= LEAST_MATCH and relation.prominence is not None
                                              and relation.prominence >= PROMINENCE)
    if clear and relation.reflected:
        raise InputError(f"axes: the IMU's horizontal accelerations are the GNSS track's in a mirror (correlation "
                         f"{relation.match:.2f} reflected): a left-handed axis set (one axis negated: `axes`), or a GNSS "
                         "log mirrored north-south or east-west (a latitude or longitude of the wrong sign)")
    if not clear:
        if gnss_moves:
            raise InputError(f"`gnss`: the IMU's turns and accelerations match the GNSS's at no time offset within "
                             f"+-{MAX_LAG_S:g} s (the best correlation, {relation.match:.2f} at {relation.lag_s:+.1f} s, "
                             f"stands {relation.prominence or 0:.1f} standard deviations above the rest): "
                             "not the same drive, or an IMU that did not move with the GNSS antenna")
        return
    if abs(relation.lag_s) > MAX_LATENCY_S:
        leap = " (the 18 leap seconds between GPS time and UTC?)" if abs(abs(relation.lag_s) - 18.0) < 0.6 else ""
        raise InputError(f"`gnss`: the GNSS clock is {relation.lag_s:+.2f} s from the IMU's{leap}: the IMU's turns and "
                         f"accelerations match the GNSS's {abs(relation.lag_s):.2f} s "
                         f"{'later' if relation.lag_s > 0 else 'earlier'} (correlation {relation.match:.2f}); put the "
                         f"fixes on the IMU's clock (`gnss_clock_offset_s` {relation.lag_s:.2f})")


def turn_ratio(imu: ImuLog, gnss: GnssLog, latency_s: float) -> float | None:
    """The gyros' turn about the vertical over the GNSS course's, fitted over the drive (the slope
    through zero); None where the course turns too little to tell (its range under 30 deg)."""
    lo, hi = max(imu.time_s[0], gnss.time_s[0] - latency_s), min(imu.time_s[-1], gnss.time_s[-1] - latency_s)
    grid = np.arange(lo, hi, 1.0 / GRID_HZ)
    if len(grid) < 20:
        return None
    rate, _, moving = gnss_signals(gnss, grid, latency_s)
    turned = np.cumsum(rate) / GRID_HZ
    if np.ptp(turned) < math.radians(30.0):
        return None
    turn, _ = imu_signals(imu, grid)
    x, y = rate[moving], turn[moving]
    return float(x @ y / (x @ x))


def check_turns(ratio: float | None) -> None:
    """The gyros' units and handedness from the turn ratio: InputError where it says they are wrong."""
    if ratio is None:
        return
    if abs(ratio / (1.0 / DEG) - 1.0) < 0.2:
        raise InputError(f"gyro units: the gyros turn {ratio:.3g}x as much as the GNSS track: deg/s under a rad/s "
                         "header? write gyro_x (deg/s)")
    if abs(ratio / DEG - 1.0) < 0.2:
        raise InputError(f"gyro units: the gyros turn {ratio:.3g}x as much as the GNSS track: rad/s under a deg/s "
                         "header? write gyro_x (rad/s)")
    if ratio < -0.5:
        raise InputError(f"axes: the gyros turn the other way round from the GNSS track (ratio {ratio:.2f}): a "
                         "left-handed axis set (one axis negated: `axes`), or a GNSS log mirrored north-south or "
                         "east-west (a latitude or longitude of the wrong sign)")


def check_axes(imu: ImuLog, warnings: list[LogWarning]) -> None:
    """The mean specific force's direction in the body: up along -z for FRD axes."""
    _, accel = imu.rates()
    f = np.mean(accel, axis=0)
    up = f / np.linalg.norm(f)            # the specific force points up: -z for a level FRD body
    tilt = math.degrees(math.acos(np.clip(-up[2], -1.0, 1.0)))
    if tilt > 90.0:
        warnings.append(LogWarning("axes", f"the accelerometers read gravity along +z ({tilt:.0f} deg from the FRD "
                                           "down axis): the IMU upside down, or axes flu or rfu read as frd (`axes`)"))


def check_gaps(imu: ImuLog, warnings: list[LogWarning]) -> None:
    """The IMU's gaps (imu.motion.timeline.Samples.gaps): bridged ones named, a longer one refused
    naming its time and the cut that aligns the part before it."""
    from .timeline import BRIDGE_MAX_S, Samples

    samples = Samples(imu.sensor_type)
    samples.add(imu.time_s, imu.gyro, imu.accel)
    gaps = samples.gaps()
    long = [g for g in gaps if not g.bridged]
    if long:
        g = long[0]
        raise InputError(f"IMU log {imu.source}: a gap of {g.length_s:.3g} s from {g.start_s:.6g} s (no samples; up to "
                         f"{BRIDGE_MAX_S:g} s is bridged): align the part before it (`end_s` {g.start_s:.6g}) or after "
                         f"it (`start_s` {g.end_s:.6g})")
    if gaps:
        warnings.append(LogWarning("IMU gaps", f"{len(gaps)} gap(s) in the IMU's stamps bridged (the longest "
                                               f"{max(g.length_s for g in gaps):.3g} s, from "
                                               f"{max(gaps, key=lambda g: g.length_s).start_s:.6g} s)"))


def note_uncovered(imu: ImuLog, gnss: GnssLog, latency_s: float, warnings: list[LogWarning]) -> None:
    """The IMU's time after the last fix (or before the first), beyond five fix intervals, named: the
    filter predicts there on the IMU alone."""
    tg = gnss.time_s - latency_s
    interval = float(np.median(np.diff(tg))) if gnss.fixes > 1 else 1.0
    after, before = float(imu.time_s[-1] - tg[-1]), float(tg[0] - imu.time_s[0])
    if after > 5.0 * interval:
        warnings.append(LogWarning("GNSS outages", f"the IMU's last {after:.3g} s (from {tg[-1]:.6g} s) have no GNSS "
                                                   "fix: the filter predicts there on the IMU alone, its sigma grows"))
    if before > 5.0 * interval and before > 10.0:
        warnings.append(LogWarning("GNSS outages", f"the IMU's first {before:.3g} s have no GNSS fix (they are not "
                                                   "used: the alignment starts with the fixes)"))


def note_outages(gnss: GnssLog, warnings: list[LogWarning]) -> None:
    """The GNSS log's outages (imu.gnss.outages), named: the filter predicts across them."""
    from ..gnss import outages

    spans = outages(gnss.time_s)
    if spans:
        longest = max(spans, key=lambda s: s[1] - s[0])
        warnings.append(LogWarning("GNSS outages", f"{len(spans)} outage(s) in the fixes, the longest "
                                                   f"{longest[1] - longest[0]:.3g} s from {longest[0]:.6g} s: the "
                                                   "filter predicts across them on the IMU alone"))


def check_frozen(imu: ImuLog) -> None:
    """A run of identical samples (all six readings) for FROZEN_S or longer: InputError naming it."""
    same = np.all(imu.gyro[1:] == imu.gyro[:-1], axis=1) & np.all(imu.accel[1:] == imu.accel[:-1], axis=1)
    if not same.any():
        return
    edges = np.flatnonzero(np.diff(np.concatenate([[0], same.astype(int), [0]])))
    starts, ends = edges[::2], edges[1::2]
    lengths = imu.time_s[ends] - imu.time_s[starts]
    k = int(np.argmax(lengths))
    if lengths[k] >= FROZEN_S:
        t0, t1 = imu.time_s[starts[k]], imu.time_s[ends[k]]
        raise InputError(f"IMU log {imu.source}: the same sample repeats from {t0:.6g} to {t1:.6g} s ({lengths[k]:.3g} s): "
                         f"a frozen IMU; align the part before it (`end_s` {t0:.6g})")


def check_gyro_bias(imu: ImuLog, gnss: GnssLog, grade: Grade, latency_s: float, warnings: list[LogWarning]) -> None:
    """The gyros' turn about the vertical beyond the GNSS course's, over the time the vehicle moves: a
    bias, against the grade's 1 sigma and its own; refused beyond BIAS_REFUSE_SIGMAS, named beyond
    BIAS_WARN_SIGMAS (a 57.3x one: deg/s read as rad/s)."""
    lo, hi = max(imu.time_s[0], gnss.time_s[0] - latency_s), min(imu.time_s[-1], gnss.time_s[-1] - latency_s)
    grid = np.arange(lo, hi, 1.0 / GRID_HZ)
    if len(grid) < 100:
        return
    rate, _, moving = gnss_signals(gnss, grid, latency_s)
    if moving.mean() < 0.5:
        return
    turn, _ = imu_signals(imu, grid)
    residual = turn[moving] - rate[moving]
    bias = float(np.mean(residual))
    # the mean's own 1 sigma: the residual's scatter (the course's noise, the two logs' timing in the
    # turns) over the moving time's independent seconds
    measured = float(np.std(residual)) / math.sqrt(max(1.0, len(residual) / GRID_HZ))
    sigmas = abs(bias) / math.hypot(grade.gyro_bias_rad_s, measured)
    text = (f"the gyros turn {bias / DEG:+.3g} +- {measured / DEG:.2g} deg/s about the vertical beyond the GNSS track "
            f"while it moves: a bias {sigmas:.1f}x the grade {grade.name}'s 1 sigma ({grade.gyro_bias_deg_h / 3600:.3g} "
            "deg/s) and the measurement's")
    if sigmas > BIAS_REFUSE_SIGMAS:
        raise InputError(f"gyro bias: {text}; an uncalibrated gyro (a phone's raw rate?), or deg/s read as rad/s: give "
                         "a grade whose gyro_bias_deg_h covers it, or the calibrated rates")
    if sigmas > BIAS_WARN_SIGMAS:
        warnings.append(LogWarning("gyro bias", text))


def raised_gnss_noise(gnss: GnssLog, warnings: list[LogWarning]) -> GnssLog:
    """The GNSS log with its velocity sigma raised to its fix-to-fix scatter where that is beyond
    NOISE_RAISE times the stated one (the module docstring)."""
    if gnss.fixes < 20 or float(np.median(np.diff(gnss.time_s))) > MAX_SCATTER_INTERVAL_S:
        return gnss      # fixes far apart: their second difference is the vehicle's own jerk, not noise
    v = gnss.vel_ned_m_s
    second = v[2:] - 2.0 * v[1:-1] + v[:-2]
    # the median absolute second difference (1.4826 of it a Gaussian's sigma): the track's own jerks
    # (a change of acceleration, the antenna's swing in a turn's entry) are the few, the noise every fix's
    scatter = 1.4826 * np.median(np.abs(second), axis=0) / math.sqrt(6.0)
    worst = float(scatter.max())
    stated = float(np.median(gnss.sigma_vel_m_s))
    if worst <= NOISE_RAISE * stated:
        return gnss
    axis = "north east down".split()[int(np.argmax(scatter))]
    warnings.append(LogWarning("GNSS noise", f"the GNSS velocity scatters {worst:.3g} m/s from fix to fix ({axis}), "
                                             f"{worst / stated:.1f}x its stated 1 sigma {stated:.3g} m/s: the filter "
                                             "takes it at its scatter"))
    return replace(gnss, sigma_vel_m_s=np.maximum(gnss.sigma_vel_m_s, worst))


def check_logs(imu: ImuLog, gnss: GnssLog, grade: Grade, latency_s: float, lever_arm_m) -> Checked:
    """Every check of the module docstring, in order: the overlap, the frozen samples, the axes, the
    turns (units, handedness), the GNSS noise, the clocks, the gyro bias."""
    warnings: list[LogWarning] = []
    overlap = check_overlap(imu, gnss, latency_s)
    check_gaps(imu, warnings)
    note_outages(gnss, warnings)
    note_uncovered(imu, gnss, latency_s, warnings)
    check_frozen(imu)
    check_axes(imu, warnings)
    ratio = turn_ratio(imu, gnss, latency_s)
    check_turns(ratio)
    gnss = raised_gnss_noise(gnss, warnings)      # before the clock's match, which its noise limits
    relation = clock_relation(imu, gnss, latency_s, overlap)
    v = gnss.vel_ned_m_s
    speed = np.hypot(v[:, 0], v[:, 1])
    check_clock(relation, gnss_moves=bool(np.ptp(speed) > 3.0), warnings=warnings)
    check_gyro_bias(imu, gnss, grade, latency_s, warnings)
    if lever_arm_m is not None and float(np.linalg.norm(lever_arm_m)) > 10.0:
        warnings.append(LogWarning("lever arm", f"the antenna is {float(np.linalg.norm(lever_arm_m)):.3g} m from the "
                                                "IMU: a large vehicle, or a lever arm in the wrong unit (it is "
                                                "taken as given, to its stated 1 sigma)?"))
    return Checked(gnss, relation, warnings, ratio)
