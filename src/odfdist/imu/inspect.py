"""Inspecting a log before any filter runs (:func:`inspect_log`): its noise by the Allan deviation,
its disturbance, its physics against the options, the grade it shows; and the still span a log
that moves is aligned over (:func:`still_part`)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import InputError
from ..model.earth import Place, check_latitude
from .allan import NoiseReport, measure_noise
from .grade import Grade
from .log import ImuLog, crop_log
from .options import (
    AUTO_LATITUDE_SIGMA_DEG,
    DEG_H,
    NOISE_UNITS,
    NOISIER_FACTOR,
    AlignmentOptions,
    coarse_samples,
    model_part,
)
from .physics import (
    LEVEL_ONLY_HEADING_LIMIT_DEG,
    GyroReading,
    LogWarning,
    Motion,
    MotionTest,
    check_gravity,
    check_gyro_magnitude,
    check_latitude_given,
    find_motion,
    grade_from_log,
    latitude_from_gyros,
    motion_test,
    still_spans,
)


@dataclass(frozen=True)
class Inspection:
    """What the log says before any filter runs: its noise (Allan), its disturbance, the whole log's
    mean rate (rad/s) and specific force (m/s^2) over window_s (its length, s), what the gyros can
    do, the place (its latitude given or measured by the gyros: where it came from, and its 1 sigma
    from the gyros where they measure it, deg), the grade the filter uses (figures: each one's value and source; grade_source: given,
    or the line saying which preset the log shows), the warnings."""

    noise: NoiseReport
    motion: Motion
    w_mean_rad_s: np.ndarray
    f_mean_m_s2: np.ndarray
    window_s: float
    gyro: GyroReading
    place: Place
    lat_source: str
    lat_sigma_deg: float | None
    grade: Grade
    figures: dict
    warnings: tuple[LogWarning, ...]
    grade_source: str = "given"   # or why the log's own grade was taken (no --grade: physics.grade_from_log)

    @property
    def lat_deg(self) -> float:
        return self.place.lat_deg

    @property
    def level_only(self) -> bool:
        return not self.gyro.can_gyrocompass(self.lat_deg)

    @property
    def disturbed(self) -> bool:
        """Whether the base moved: the gyros' deviation is not their noise, or some spans stand out."""
        return not self.noise.resolved("gyro") or bool(self.motion.spans)

    def coarse_method(self, requested: str) -> str:
        return requested if requested != "auto" else ("inertial" if self.disturbed else "analytic")


def measured_grade(grade: Grade, noise: NoiseReport, source: str, warnings: list[LogWarning],
                   declared=None, part: str = "log") -> tuple[Grade, dict]:
    """The grade the filter uses: ARW and VRW from the log (``source`` "log") where the log resolves them
    (:mod:`.allan`), from the messages' own covariance (``source`` "message": a ROS bag's
    :class:`.rosbag.DeclaredNoise`, ``declared``), else the grade's; the turn-on biases always from the
    grade (no single log shows them); ``part``: what the noise was measured on (the log, its coarse
    window).  figures: {key: {value, source}}."""
    figures = {"gyro_bias_deg_h": {"value": grade.gyro_bias_deg_h, "source": f"grade {grade.name}"},
               "accel_bias_ug": {"value": grade.accel_bias_ug, "source": f"grade {grade.name}"}}
    used = {}
    for key, sensor, label in (("gyro_arw_deg_rt_h", "gyro", "angle random walk"),
                               ("accel_vrw_ug_rt_hz", "accel", "velocity random walk")):
        unit, factor = NOISE_UNITS["white"][sensor == "gyro"]
        given = getattr(grade, key)
        measured = noise.white(sensor) * factor
        stated = None if declared is None or declared.white_sigma(sensor) is None else declared.white_sigma(sensor) * factor
        beside = "" if stated is None else f"; the messages' covariance: {stated:.4g} {unit}"
        if source == "message":
            if stated is None:
                field = "angular_velocity_covariance" if sensor == "gyro" else "linear_acceleration_covariance"
                raise InputError(f"`noise` message: the log's messages give no {field} (all zeros or -1)")
            used[key] = stated
            figures[key] = {"value": stated, "source": f"the messages' covariance (the log: {measured:.4g} {unit}"
                                                       f"{'' if noise.resolved(sensor) else ' at most'})"}
            continue
        if not noise.resolved(sensor):
            figures[key] = {"value": given, "source": f"grade {grade.name} (the log's motion masks its noise: at most "
                                                      f"{measured:.4g} {unit}{beside})"}
            continue
        if measured > NOISIER_FACTOR * given:
            warnings.append(LogWarning("noise", f"the log's {label} is {measured:.4g} {unit}, {measured / given:.3g}x "
                                                f"the grade {grade.name}'s {given:.4g} {unit}"
                                                + ("; the filter uses the log's" if source == "log" else
                                                   "; `noise` grade keeps the grade's: its 1 sigma is optimistic")))
        if source == "log":
            used[key] = measured
            figures[key] = {"value": measured, "source": f"{part} (Allan{beside})"}
        else:
            figures[key] = {"value": given, "source": f"grade {grade.name} (`noise` grade; the log: {measured:.4g} {unit}"
                                                      f"{beside})"}
    if used:
        grade = replace(grade, **used)
    return grade, figures


def inspect_log(log: ImuLog, options: AlignmentOptions, test: MotionTest | None = None) -> Inspection:
    """Measure the log's noise and disturbance and check its physics against the options (module
    :mod:`.physics`); refuses a log whose answer would be meaningless.  With ``model_window``
    coarse, all of it on the coarse window (:func:`model_part`).  ``test``: the whole log's motion
    test where already made (:func:`inspect_still`), used where the model's part is the whole log."""
    coarse_samples(log, options)
    part = model_part(log, options)
    test = test if part is log else None
    log = part
    gyro, accel = log.rates()
    noise = measure_noise(gyro, accel, log.dt_s)
    if noise.stuck:   # a dead channel: every check and the filter would take its one value for a measurement
        axis = noise.stuck[0]
        unit = "rad/s" if axis.axis.startswith("gyro") else "m/s^2"
        raise InputError(f"IMU log: {axis.axis} reads {axis.stuck_at:.6g} {unit} in every one of its {log.samples} "
                         "samples: a stuck or disconnected sensor (a noise-free simulation: give its sensors noise)"
                         + (f"; stuck too: {', '.join(a.axis for a in noise.stuck[1:])}" if len(noise.stuck) > 1 else ""))
    motion = find_motion(log.time_s, gyro, accel, test)
    warnings: list[LogWarning] = [LogWarning("log", note) for note in log.notes]
    # the checks average the whole log (at rest, as find_motion made sure): noise and sway shrink with it
    window = log.duration_s
    w_mean, f_mean = gyro.mean(axis=0), accel.mean(axis=0)
    sway_sigma = float(motion.mean_rate_sigma(window).max())
    base, grade_source = options.grade, "given"
    if base is None:   # the grade the log shows (physics.grade_from_log), said in one line
        base, grade_source = grade_from_log(w_mean, float(np.hypot(noise.arw_rad_rt_s / np.sqrt(window), sway_sigma)),
                                            noise.arw_rad_rt_s if noise.resolved("gyro") else None, NOISIER_FACTOR)
    grade, figures = measured_grade(base, noise, options.noise, warnings, log.declared_noise,
                                    "coarse window" if options.model_window == "coarse" else "log")
    sigma_mean = float(np.hypot(grade.arw_rad_rt_s / np.sqrt(window), sway_sigma))
    reading = check_gyro_magnitude(w_mean, grade, sigma_mean, warnings)
    sigma_w = float(np.hypot(grade.gyro_bias_rad_s, sigma_mean))
    lat_sigma = None
    # whether the gyros can measure the latitude: at the latitude given, or (auto) at the equator's,
    # where the Earth rate's horizontal part is widest
    if reading.can_gyrocompass(options.lat_deg or 0.0):
        measured = latitude_from_gyros(w_mean, f_mean, sigma_w)
        lat_sigma = measured[1]
        if options.lat_deg is None:
            lat, lat_source = measured[0], "from the gyros"
            if not -90.0 < lat < 90.0:   # the Earth rate all vertical: north is undefined there
                raise InputError(f"`lat_deg` auto: the gyros put this log at the {'north' if lat > 0 else 'south'} pole "
                                 f"(the Earth rate all vertical, {abs(lat):.2f} deg): no heading exists there; give "
                                 "`lat_deg` (the alignment's model needs a latitude strictly between -90 and 90)")
            check_latitude(lat, "`lat_deg` auto")
            if lat_sigma > AUTO_LATITUDE_SIGMA_DEG:
                raise InputError(f"`lat_deg` auto: the gyros put this log at {abs(lat):.1f} +- {lat_sigma:.2g} deg "
                                 f"{'N' if lat >= 0 else 'S'} only (its bias, noise and sway): give `lat_deg`")
        else:
            check_latitude_given(options.lat_deg, measured, "`lat_deg`", warnings)
            lat, lat_source = options.lat_deg, "given"
    elif options.lat_deg is None:
        raise InputError(f"`lat_deg` auto: gyros reading {reading.ratio:.4g}x the Earth rate (a bias of at least "
                         f"{reading.least_bias_rad_s / DEG_H:.4g} deg/h) cannot measure the latitude; give `lat_deg`")
    else:
        lat, lat_source = options.lat_deg, "given"
    if not reading.can_gyrocompass(lat) and grade.heading_limit_rad(lat) < np.radians(LEVEL_ONLY_HEADING_LIMIT_DEG):
        # the grade says the gyros find north, the log says they cannot: its figures (the accelerometer
        # bias that sets the level's 1 sigma too) do not describe this sensor
        raise InputError(f"`grade` {base.name}: the gyros read {reading.ratio:.4g}x the Earth rate at rest (a "
                         f"bias of at least {reading.least_bias_rad_s / DEG_H:.4g} deg/h, the grade says "
                         f"{grade.gyro_bias_deg_h:.4g} deg/h): the grade does not describe this sensor; give `grade` mems "
                         "or a TOML with its figures")
    place = Place(float(lat), options.lon_deg, options.height_m)
    check_gravity(f_mean, place, grade, grade.vrw_m_s_rt_s, window, warnings)
    return Inspection(noise, motion, w_mean, f_mean, window, reading, place, lat_source, lat_sigma, grade,
                      figures, tuple(warnings), grade_source)


def refuse_level_only(inspection: Inspection, source: str) -> None:
    if inspection.level_only:
        raise InputError(f"IMU log {source}: its gyros cannot find north (heading limit "
                         f"{inspection.gyro.heading_limit_deg(inspection.lat_deg):.3g} deg, gyro bias at least "
                         f"{inspection.gyro.bias_rad_s / DEG_H:.4g} deg/h):"
                         " odfdist align levels it (roll, pitch; heading from `heading_deg`); the fine alignment "
                         "needs a sensor that gyrocompasses")


MIN_BIAS_SPAN_S = 10.0   # a still span this long adds its mean rate to a levelling sensor's gyro bias


@dataclass(frozen=True)
class StillChoice:
    """What :func:`still_part` found in a log that moves: its still spans (start_s, end_s), the one
    used and why, how much of the log moved (s), and the other spans of MIN_BIAS_SPAN_S or more
    (their logs), over which a levelling sensor's gyro bias is estimated as well."""

    spans: tuple[tuple[float, float], ...]
    used: tuple[float, float]
    why: str
    moving_s: float
    others: tuple[ImuLog, ...] = ()

    def to_dict(self) -> dict:
        return {"spans_s": [list(s) for s in self.spans], "used_s": list(self.used), "why": self.why,
                "moving_s": self.moving_s, "bias_spans": 1 + len(self.others)}


def still_part(log: ImuLog, options: AlignmentOptions,
               test: MotionTest | None = None) -> tuple[ImuLog, StillChoice | None]:
    """A log that moves (a robot that stops and goes): the still span to align over, or the log as it
    is where it never moves (None).  The spans come from the motion test itself
    (:func:`.physics.still_spans`, no thresholds of its own); one is long enough where it holds the
    coarse window and 10 filter steps.  A sensor that gyrocompasses (its grade, given or the one the
    longest span shows) aligns over the longest span, where the Earth rate is averaged longest; one
    that only levels, over the last, whose roll, pitch and gyro bias are the vehicle's as it ends.
    Returns the span's log and what was found (:class:`StillChoice`), or refuses naming the longest
    quiet stretch.  ``test``: the log's motion test, where already made."""
    gyro, accel = log.rates()
    found = still_spans(log.time_s, gyro, accel, test)
    if not found.moved:
        return log, None
    needed_s = options.coarse_s + 10.0 / options.rate_hz + log.dt_s
    usable = [s for s in found.spans if s[1] - s[0] >= needed_s]
    if not usable:
        longest = found.longest()
        where = f"{longest[1] - longest[0]:.1f} s ({longest[0]:.1f} to {longest[1]:.1f} s)" if longest else "none"
        raise InputError(f"IMU log: the vehicle moves through the log: its longest still stretch is {where}, the "
                         f"alignment needs {needed_s:.1f} s (`coarse_s` {options.coarse_s:g} and 10 filter steps): a "
                         "longer stop, a shorter `coarse_s`, or `start_s` and `end_s` around a stop")
    longest = max(usable, key=lambda s: s[1] - s[0])
    grade = options.grade
    if grade is None:
        grade = grade_from_log(crop_log(log, *longest).rates()[0].mean(axis=0), 0.0, None, NOISIER_FACTOR)[0]
    gyrocompass = grade.can_gyrocompass(options.lat_deg if options.lat_deg is not None else 45.0)
    used = longest if gyrocompass else usable[-1]
    why = "the longest, for gyrocompassing" if gyrocompass else "the last, the vehicle's attitude as it ends (levelling)"
    listing = ", ".join(f"{a:.1f}-{b:.1f}" for a, b in found.spans)
    note = (f"the vehicle moves in this log ({found.moving_s:.1f} s of windows beyond the motion test); aligned over the "
            f"still span {used[0]:.1f}-{used[1]:.1f} s, {why}, of its still spans {listing} s")
    part = crop_log(log, *used)
    part = replace(part, notes=part.notes + (note,))
    others = tuple(crop_log(log, *span) for span in found.spans
                   if span != used and span[1] - span[0] >= MIN_BIAS_SPAN_S)
    return part, StillChoice(found.spans, used, why, found.moving_s, others)


def inspect_still(log: ImuLog, options: AlignmentOptions,
                  find_still: bool = True) -> tuple[ImuLog, StillChoice | None, Inspection]:
    """The log to align, what was cut from it and what it says: where ``find_still`` (no cut of the
    user's, not a live stream) a log that moves is cut to its still span (:func:`still_part`); the
    motion test is made once for a log that stays whole (the span of a cut log is a log of its
    own, judged by its own noise)."""
    still = test = None
    if find_still:
        test = motion_test(log.time_s, *log.rates())
        log, still = still_part(log, options, test)
        if still is not None:
            test = None
    return log, still, inspect_log(log, options, test)
