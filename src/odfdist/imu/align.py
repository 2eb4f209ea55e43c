"""Stationary alignment of a real IMU: the log inspected (its noise by the Allan deviation, its
disturbance, its physics against the options: :func:`inspect_log`), coarse alignment,
mechanization, and fine alignment by the ODF, the full Kalman filter, the ordinary decomposed
filter or the federated filter; a sensor that cannot find north is levelled instead
(:func:`level_alignment`).

Fine alignment is *feed-forward*: the strapdown mechanization (:mod:`.strapdown`) runs
uncorrected from the coarse attitude, and its horizontal velocity is the measurement (the
vehicle stands still, so the mechanized velocity is the velocity error).  The filter
estimates the errors of the paper's model (eq. 2-1 and 2-2), in SI and in NED:

    x = (vE, phiN, epsN, nablaE, uN, phiE, phiD, epsD, epsE, nablaN)

with phi the attitude error (C_mechanized = (I - [phi x]) C_true), nabla the accelerometer
bias and eps the gyro error as the paper's model writes them (phi_dot = -w_ie x phi + eps:
eps is minus the gyro drift in NED, which is how it is reported), and white noise added
that a real IMU has and the paper's model does not: the angle random walk on phi and the
velocity random walk on (uN, vE).  The final attitude is the mechanized one corrected by the
estimated phi.  Feed-forward keeps the measurement stream independent of the filter (so the
distributed runtime can replay it) and is exact as long as the attitude errors stay small
angles, which a coarse alignment of a few degrees or less gives; the closed loop
(:func:`run_filter` with ``loop="closed"``) resets the estimated errors into the mechanization
every step, with the same estimation error and actual covariance.

The filter's initial covariance is the coarse alignment's actual error covariance, jointly
with the biases (the coarse tilt error *is* the horizontal accelerometer bias over g, the
coarse heading error mostly the east gyro bias over Omega cos L): from the coarse
alignment's Jacobians and the grade (:mod:`.coarse`).  The 1 sigma reported is the actual
error covariance of the filter used (its gains applied to the true model,
:func:`odfdist.filters.discrete.actual_covariance`), never a decomposed filter's own.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from ..decomposition.overlapping import decompose
from ..errors import InputError
from ..filters.discrete import (
    LinearGainFilter,
    federated_reset,
    fixed_gain_filter,
    kalman_filter,
    time_varying_odf,
)
from ..filters.gains import design_filters
from ..model.alignment import SENSOR_STATES, STATE_NAMES
from ..model.checks import check_number
from ..model.discretize import discretize
from ..model.earth import EARTH_RATE_RAD_S, check_latitude, earth_rate_ned_vector, normal_gravity
from ..model.scenario import Scenario, load_scenario
from ..model.sensors import SensorModel
from ..model.setup import AlignmentSetup
from .allan import NoiseReport, measure_noise
from .coarse import CoarseAlignment, coarse_align, euler_deg, euler_jacobian, inertial_coarse_align
from .grade import Grade
from .log import ImuLog, crop_log
from .physics import (
    LEVEL_ONLY_HEADING_LIMIT_DEG,
    GyroReading,
    LogWarning,
    Motion,
    check_gravity,
    check_gyro_magnitude,
    check_latitude_given,
    check_roll,
    find_motion,
    grade_from_log,
    still_spans,
    latitude_from_gyros,
    zupt_noise,
)
from .strapdown import (
    Mechanization,
    Strapdown,
    combine,
    mechanize,
    sample_increments,
    samples_per_step,
)

FILTERS = ("odf", "kalman", "ordinary", "federated")
#: positions in STATE_NAMES of the attitude error, the horizontal velocity error, the gyro and the accelerometer states
ATTITUDE = [STATE_NAMES.index(s) for s in ("phiN", "phiE", "phiD")]
VELOCITY = [STATE_NAMES.index(s) for s in ("uN", "vE")]
GYRO = [STATE_NAMES.index(s) for s in ("epsN", "epsE", "epsD")]
ACCEL = [STATE_NAMES.index(s) for s in ("nablaN", "nablaE")]
GAINS = ("time-varying", "fixed")
DEG = np.pi / 180.0
DEG_H = DEG / 3600.0
UG = 9.80665e-6


NOISE_SOURCES = ("log", "grade", "message")
COARSE_METHODS = ("auto", "inertial", "analytic")
#: a coarse heading known worse than this (1 sigma) leaves the fine alignment's small-angle model
SMALL_ANGLE_LIMIT_DEG = 15.0
LOOPS = ("feed-forward", "closed")
#: where the model's figures (noise, latitude and gravity checks, zero-velocity sigma) are measured:
#: the whole log, or its coarse window only (as a live stream must: the model is fixed before the
#: fine alignment's samples arrive)
MODEL_WINDOWS = ("log", "coarse")
#: --lat-deg auto needs the gyros to measure the latitude this well (1 sigma, deg): the down gyro
#: drift goes into it, and an Earth rate off by Omega dL would pass for a north gyro drift
AUTO_LATITUDE_SIGMA_DEG = 0.5
NOISIER_FACTOR = 2.0     # a log whose white noise exceeds the grade's by this factor gets a warning


@dataclass(frozen=True)
class AlignmentOptions:
    """lat_deg, lon_deg, height_m : the known place (geodetic, WGS-84; lat_deg None: from the gyros,
    ``--lat-deg auto``); grade : the sensors' error figures (None: the preset the log shows,
    :func:`.physics.grade_from_log`); rate_hz : the filter's rate (the log's
    rate divided by a whole number); coarse_s : the coarse-alignment window, s (the fine alignment
    runs on the rest); zupt_sigma_m_s : 1 sigma of the zero-velocity measurement at each filter
    step, m/s (None: measured from the mechanized velocity, :func:`.physics.zupt_noise`); noise :
    the filter's ARW and VRW from the ``log`` (Allan deviation) or the ``grade``; coarse : the
    ``inertial`` (sway-proof) or the ``analytic`` coarse alignment, or ``auto``: inertial where the
    log sways (its gyro noise unresolved, or disturbed spans), else analytic (less noisy at rest); loop : ``feed-forward`` or
    ``closed`` (attitude and velocity reset into the mechanization every step); heading_deg,
    heading_sigma_deg : a heading from elsewhere (magnetometer, survey) for a sensor that can only
    level; model_window : the model's figures from the whole ``log`` or the ``coarse`` window only
    (:data:`MODEL_WINDOWS`; a live stream's run uses ``coarse``)."""

    lat_deg: float | None
    lon_deg: float
    height_m: float
    grade: Grade | None
    rate_hz: float = 10.0
    coarse_s: float = 60.0
    zupt_sigma_m_s: float | None = None
    noise: str = "log"
    coarse: str = "auto"
    loop: str = "feed-forward"
    heading_deg: float | None = None
    heading_sigma_deg: float = 5.0
    model_window: str = "log"

    def __post_init__(self) -> None:
        if self.lat_deg is not None:
            check_latitude(self.lat_deg, "--lat-deg")
        check_number(self.lon_deg, "--lon-deg", minimum=-180, maximum=360)
        check_number(self.height_m, "--height-m", minimum=-500, maximum=20_000)
        check_number(self.rate_hz, "--rate-hz", minimum=0, strict=True)
        check_number(self.coarse_s, "--coarse-s", minimum=0, strict=True)
        if self.zupt_sigma_m_s is not None:
            check_number(self.zupt_sigma_m_s, "--zupt-sigma-m-s", minimum=0, strict=True)
        for value, name, allowed in ((self.noise, "--noise", NOISE_SOURCES), (self.coarse, "--coarse", COARSE_METHODS),
                                     (self.loop, "--loop", LOOPS), (self.model_window, "--model-window", MODEL_WINDOWS)):
            if value not in allowed:
                raise InputError(f"{name}: {value!r} is not one of {list(allowed)}")
        if self.heading_deg is not None:
            check_number(self.heading_deg, "--heading-deg", minimum=-360, maximum=360)
        check_number(self.heading_sigma_deg, "--heading-sigma-deg", minimum=0, strict=True)


@dataclass(frozen=True)
class Inspection:
    """What the log says before any filter runs: its noise (Allan), its disturbance, the whole log's
    mean rate (rad/s) and specific force (m/s^2) over window_s (its length, s), what the gyros can
    do, the latitude used (deg; where it came from, and its 1 sigma from the gyros where they
    measure it), the grade the filter uses (figures: each one's value and source; grade_source: given,
    or the line saying which preset the log shows), the warnings."""

    noise: NoiseReport
    motion: Motion
    w_mean_rad_s: np.ndarray
    f_mean_m_s2: np.ndarray
    window_s: float
    gyro: GyroReading
    lat_deg: float
    lat_source: str
    lat_sigma_deg: float | None
    grade: Grade
    figures: dict
    warnings: tuple[LogWarning, ...]
    grade_source: str = "given"   # or why the log's own grade was taken (no --grade: physics.grade_from_log)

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
                raise InputError(f"--noise message: the log's messages give no {field} (all zeros or -1)")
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
                                                   "; --noise grade keeps the grade's: its 1 sigma is optimistic")))
        if source == "log":
            used[key] = measured
            figures[key] = {"value": measured, "source": f"{part} (Allan{beside})"}
        else:
            figures[key] = {"value": given, "source": f"grade {grade.name} (--noise grade; the log: {measured:.4g} {unit}"
                                                      f"{beside})"}
    if used:
        grade = replace(grade, **used)
    return grade, figures


def inspect_log(log: ImuLog, options: AlignmentOptions) -> Inspection:
    """Measure the log's noise and disturbance and check its physics against the options (module
    :mod:`.physics`); refuses a log whose answer would be meaningless.  With ``model_window``
    coarse, all of it on the coarse window (:func:`model_part`)."""
    coarse_samples(log, options)
    log = model_part(log, options)
    gyro, accel = log.rates()
    noise = measure_noise(gyro, accel, log.dt_s)
    if noise.stuck:   # a dead channel: every check and the filter would take its one value for a measurement
        axis = noise.stuck[0]
        unit = "rad/s" if axis.axis.startswith("gyro") else "m/s^2"
        raise InputError(f"IMU log: {axis.axis} reads {axis.stuck_at:.6g} {unit} in every one of its {log.samples} "
                         "samples: a stuck or disconnected sensor (a noise-free simulation: give its sensors noise)"
                         + (f"; stuck too: {', '.join(a.axis for a in noise.stuck[1:])}" if len(noise.stuck) > 1 else ""))
    motion = find_motion(log.time_s, gyro, accel)
    warnings: list[LogWarning] = [LogWarning("log", note) for note in log.notes]
    # the checks average the whole log (at rest, as find_motion made sure): noise and sway shrink with it
    window = log.duration_s
    w_mean, f_mean = gyro.mean(axis=0), accel.mean(axis=0)
    base, grade_source = options.grade, "given"
    if base is None:   # the grade the log shows (physics.grade_from_log), said in one line
        sway_sigma = float(motion.mean_rate_sigma(window).max())
        base, grade_source = grade_from_log(w_mean, float(np.hypot(noise.arw_rad_rt_s / np.sqrt(window), sway_sigma)),
                                            noise.arw_rad_rt_s if noise.resolved("gyro") else None, NOISIER_FACTOR)
    grade, figures = measured_grade(base, noise, options.noise, warnings, log.declared_noise,
                                    "coarse window" if options.model_window == "coarse" else "log")
    sigma_mean = float(np.hypot(grade.arw_rad_rt_s / np.sqrt(window), motion.mean_rate_sigma(window).max()))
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
                raise InputError(f"--lat-deg auto: the gyros put this log at the {'north' if lat > 0 else 'south'} pole "
                                 f"(the Earth rate all vertical, {abs(lat):.2f} deg): no heading exists there; give "
                                 "--lat-deg (the alignment's model needs a latitude strictly between -90 and 90)")
            check_latitude(lat, "--lat-deg auto")
            if lat_sigma > AUTO_LATITUDE_SIGMA_DEG:
                raise InputError(f"--lat-deg auto: the gyros put this log at {abs(lat):.1f} +- {lat_sigma:.2g} deg "
                                 f"{'N' if lat >= 0 else 'S'} only (its bias, noise and sway): give --lat-deg")
        else:
            check_latitude_given(options.lat_deg, measured, "--lat-deg", warnings)
            lat, lat_source = options.lat_deg, "given"
    elif options.lat_deg is None:
        raise InputError(f"--lat-deg auto: gyros reading {reading.ratio:.4g}x the Earth rate (a bias of at least "
                         f"{reading.least_bias_rad_s / DEG_H:.4g} deg/h) cannot measure the latitude; give --lat-deg")
    else:
        lat, lat_source = options.lat_deg, "given"
    if not reading.can_gyrocompass(lat) and grade.heading_limit_rad(lat) < np.radians(LEVEL_ONLY_HEADING_LIMIT_DEG):
        # the grade says the gyros find north, the log says they cannot: its figures (the accelerometer
        # bias that sets the level's 1 sigma too) do not describe this sensor
        raise InputError(f"--grade {base.name}: the gyros read {reading.ratio:.4g}x the Earth rate at rest (a "
                         f"bias of at least {reading.least_bias_rad_s / DEG_H:.4g} deg/h, the grade says "
                         f"{grade.gyro_bias_deg_h:.4g} deg/h): the grade does not describe this sensor; give --grade mems "
                         "or a TOML with its figures")
    check_gravity(f_mean, lat, options.height_m, grade, grade.vrw_m_s_rt_s, window, warnings)
    return Inspection(noise, motion, w_mean, f_mean, window, reading, float(lat), lat_source, lat_sigma, grade,
                      figures, tuple(warnings), grade_source)


@dataclass
class Prepared:
    """A log reduced to what the filters need: coarse alignment, mechanization from its end,
    the measurements z (steps, 2) = mechanized (vE, uN) m/s, and the model (``setup``: natural
    and scaled systems, discrete model, scaled P0) of the SI alignment scenario; ``increments``:
    the fine part's step increments (phi, dv_b0) for a closed-loop mechanization; ``inspection``
    what the log said; ``zupt_sigma_m_s`` the zero-velocity measurement's 1 sigma used and its
    ``zupt_source``."""

    log: ImuLog
    options: AlignmentOptions
    coarse: CoarseAlignment
    coarse_sigma_deg: np.ndarray          # (3,) expected 1 sigma of the coarse roll, pitch, heading
    mechanization: Mechanization
    setup: AlignmentSetup
    z: np.ndarray
    gravity_m_s2: float
    increments: tuple[np.ndarray, np.ndarray]
    inspection: Inspection
    zupt_sigma_m_s: float
    zupt_source: str
    warnings: tuple[LogWarning, ...]
    still: "StillChoice | None" = None    # where the log moves: the still span it was cut to (still_part)

    @property
    def steps(self) -> int:
        return len(self.z)

    @property
    def start_s(self) -> float:
        """Log time of filter step 0 (the end of the coarse window)."""
        return float(self.log.time_s[0] + self.coarse.window_s)

    @property
    def lat_deg(self) -> float:
        return self.inspection.lat_deg

    @property
    def grade(self) -> Grade:
        """The figures the filter uses (the log's ARW and VRW unless --noise grade)."""
        return self.inspection.grade


def alignment_scenario(grade: Grade, lat_deg: float, gravity_m_s2: float, rate_hz: float,
                       zupt_sigma_m_s: float, nav_sigma: dict[str, float]) -> Scenario:
    """The paper's model in SI for this grade: biases as random constants or Gauss-Markov
    processes, ARW and VRW as white noise on the navigation states, the paper's decompositions."""
    def bias(sigma: float, tau: float | None) -> SensorModel:
        return SensorModel.random_constant(sigma) if tau is None else SensorModel.gauss_markov(sigma, tau)

    sensors = {s: bias(grade.accel_bias_m_s2, grade.accel_bias_tau_s) for s in ("nablaN", "nablaE")}
    sensors.update({s: bias(grade.gyro_bias_rad_s, grade.gyro_bias_tau_s) for s in ("epsN", "epsE", "epsD")})
    paper = load_scenario("paper")
    return Scenario(
        name=f"imu-{grade.name}", units="si", lat_deg=lat_deg, gravity=gravity_m_s2, sensors=sensors,
        measurement_noise_psd={"vE": zupt_sigma_m_s ** 2 / rate_hz, "uN": zupt_sigma_m_s ** 2 / rate_hz},
        initial_sigma=nav_sigma, decompositions=paper.decompositions,
        nav_noise_psd={"uN": grade.vrw_m_s_rt_s ** 2, "vE": grade.vrw_m_s_rt_s ** 2,
                       "phiN": grade.arw_rad_rt_s ** 2, "phiE": grade.arw_rad_rt_s ** 2,
                       "phiD": grade.arw_rad_rt_s ** 2},
        earth_rate_rad_s=EARTH_RATE_RAD_S)


def initial_covariance(coarse: CoarseAlignment, grade: Grade, velocity_sigma_m_s: float) -> np.ndarray:
    """(10, 10) covariance of the fine filter's initial error, natural units, STATE_NAMES order.

    x0 = M u with u = (accel bias b (3), gyro bias b (3), mean accel noise (3), mean gyro noise (3)):
    phi0 = J_f (b_a + n_a) + J_w (b_g + n_g), nabla = (C b_a)_NE, eps = -(C b_g).  Where the coarse
    alignment measured its own noise covariance (the inertial method), that replaces the mean-noise
    terms.  The velocity error starts at 0 but for the disturbance (mechanization starts from rest);
    it is given the zero-velocity measurement's variance, so that P0 is regular (the federated
    filter inverts it).
    """
    T = coarse.window_s
    C = coarse.attitude.as_matrix()
    idx = {s: i for i, s in enumerate(STATE_NAMES)}
    M = np.zeros((10, 12))
    for row, state in enumerate(("phiN", "phiE", "phiD")):
        M[idx[state], 0:3] = coarse.J_f[row]
        M[idx[state], 3:6] = coarse.J_w[row]
        M[idx[state], 6:9] = coarse.J_f[row]
        M[idx[state], 9:12] = coarse.J_w[row]
    M[idx["nablaN"], 0:3], M[idx["nablaE"], 0:3] = C[0], C[1]
    for row, state in enumerate(("epsN", "epsE", "epsD")):
        M[idx[state], 3:6] = -C[row]
    mean_noise = (np.zeros(6) if coarse.noise_cov is not None else
                  np.concatenate([np.full(3, grade.vrw_m_s_rt_s ** 2 / T), np.full(3, grade.arw_rad_rt_s ** 2 / T)]))
    variances = np.concatenate([np.full(3, grade.accel_bias_m_s2 ** 2), np.full(3, grade.gyro_bias_rad_s ** 2),
                                mean_noise])
    P0 = M @ np.diag(variances) @ M.T
    if coarse.noise_cov is not None:
        P0[np.ix_(ATTITUDE, ATTITUDE)] += coarse.noise_cov
    for state in ("uN", "vE"):
        P0[idx[state], idx[state]] = velocity_sigma_m_s ** 2
    return P0


def refuse_level_only(inspection: Inspection, source: str) -> None:
    if inspection.level_only:
        raise InputError(f"IMU log {source}: its gyros cannot find north (heading limit "
                         f"{inspection.gyro.heading_limit_deg(inspection.lat_deg):.3g} deg, gyro bias at least "
                         f"{inspection.gyro.bias_rad_s / DEG_H:.4g} deg/h):"
                         " odfdist align levels it (roll, pitch; heading from --heading-deg); the fine alignment "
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


def still_part(log: ImuLog, options: AlignmentOptions) -> tuple[ImuLog, StillChoice | None]:
    """A log that moves (a robot that stops and goes): the still span to align over, or the log as it
    is where it never moves (None).  The spans come from the motion test itself
    (:func:`.physics.still_spans`, no thresholds of its own); one is long enough where it holds the
    coarse window and 10 filter steps.  A sensor that gyrocompasses (its grade, given or the one the
    longest span shows) aligns over the longest span, where the Earth rate is averaged longest; one
    that only levels, over the last, whose roll, pitch and gyro bias are the vehicle's as it ends.
    Returns the span's log and what was found (:class:`StillChoice`), or refuses naming the longest
    quiet stretch."""
    from dataclasses import replace

    gyro, accel = log.rates()
    found = still_spans(log.time_s, gyro, accel)
    if not found.moved:
        return log, None
    needed_s = options.coarse_s + 10.0 / options.rate_hz + log.dt_s
    usable = [s for s in found.spans if s[1] - s[0] >= needed_s]
    if not usable:
        longest = found.longest()
        where = f"{longest[1] - longest[0]:.1f} s ({longest[0]:.1f} to {longest[1]:.1f} s)" if longest else "none"
        raise InputError(f"IMU log: the vehicle moves through the log: its longest still stretch is {where}, the "
                         f"alignment needs {needed_s:.1f} s (--coarse-s {options.coarse_s:g} and 10 filter steps): a "
                         "longer stop, a shorter --coarse-s, or --start-s and --end-s around a stop")
    longest = max(usable, key=lambda s: s[1] - s[0])
    grade = options.grade
    if grade is None:
        part = crop_log(log, *longest)
        g, a = part.rates()
        grade = grade_from_log(g.mean(axis=0), 0.0, None, NOISIER_FACTOR)[0]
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


def coarse_samples(log: ImuLog, options: AlignmentOptions) -> tuple[int, int]:
    """(samples per filter step, samples of the coarse window), or why the log cannot be split so."""
    per = samples_per_step(log, options.rate_hz)
    n_coarse = int(round(options.coarse_s / log.dt_s))
    if n_coarse < 2 or n_coarse > log.samples - 1 - 10 * per:
        raise InputError(f"--coarse-s: {options.coarse_s:g} s leaves {max(0.0, log.duration_s - options.coarse_s):.3g} s "
                         f"of a {log.duration_s:.3g} s log for the fine alignment; it needs at least "
                         f"{10 * per * log.dt_s:g} s (10 filter steps) after the coarse window")
    return per, n_coarse


def model_part(log: ImuLog, options: AlignmentOptions) -> ImuLog:
    """The samples the model's figures are measured on: the whole log, or (``model_window`` coarse)
    the coarse window's samples 0 .. n_coarse, which no later sample changes."""
    if options.model_window == "log":
        return log
    n_coarse = int(round(options.coarse_s / log.dt_s))
    return replace(log, time_s=log.time_s[:n_coarse + 1], gyro=log.gyro[:n_coarse + 1],
                   accel=log.accel[:n_coarse + 1])


def prepare_alignment(log: ImuLog, options: AlignmentOptions, inspection: Inspection | None = None,
                      planned_steps: int | None = None) -> Prepared:
    """Inspection, coarse alignment over the first ``coarse_s``, mechanization over the rest, and the model.

    planned_steps : the fine alignment's length in filter steps when the log is still arriving (a live
    stream: the model says so; the mechanization covers what has arrived, at most this many steps);
    None: as many as the log holds."""
    per, n_coarse = coarse_samples(log, options)
    period = per * log.dt_s
    theta, dv, dt = sample_increments(log)
    inspection = inspection or inspect_log(log, options)
    refuse_level_only(inspection, log.source)
    grade, lat = inspection.grade, inspection.lat_deg
    warnings = list(inspection.warnings)
    if inspection.coarse_method(options.coarse) == "inertial":
        n_coarse -= n_coarse % per
        phi_c, dv_c = combine(theta[:n_coarse], dv[:n_coarse], per)
        coarse = inertial_coarse_align(phi_c, dv_c, period, lat, options.height_m,
                                       grade.arw_rad_rt_s * np.sqrt(period), grade.vrw_m_s_rt_s * np.sqrt(period),
                                       inspection.motion.rms_velocity_m_s)
    else:
        window = float(dt[:n_coarse].sum())
        f_mean = dv[:n_coarse].sum(axis=0) / window
        w_mean = theta[:n_coarse].sum(axis=0) / window
        coarse = coarse_align(f_mean, w_mean, window, n_coarse, lat, options.height_m)
    check_roll(float(coarse.euler_deg[0]), warnings, log.axes)
    phi, dv_b0 = combine(theta[n_coarse:], dv[n_coarse:], per)
    if planned_steps is not None:
        phi, dv_b0 = phi[:planned_steps], dv_b0[:planned_steps]
    mech = mechanize(coarse.attitude, phi, dv_b0, period, lat, options.height_m)
    gravity = normal_gravity(lat, options.height_m)
    steps = len(phi) if planned_steps is None else planned_steps
    # measurement k: the mechanized velocity at step k, in the model's measurement order (vE, uN)
    z = mech.velocity[:len(phi)][:, [1, 0]]
    if options.zupt_sigma_m_s is None and options.model_window == "coarse":
        # the velocity's disturbance measured on the coarse window, mechanized from the coarse attitude
        phi_w, dv_w = combine(theta[:n_coarse], dv[:n_coarse], per)
        z_w = mechanize(coarse.attitude, phi_w, dv_w, period, lat, options.height_m).velocity[:len(phi_w)][:, [1, 0]]
        zupt = zupt_noise(z_w, period, grade.vrw_m_s_rt_s * np.sqrt(period))
        zupt_source = "coarse window (mechanized velocity)"
    elif options.zupt_sigma_m_s is None:
        zupt, zupt_source = zupt_noise(z, period, grade.vrw_m_s_rt_s * np.sqrt(period)), "log (mechanized velocity)"
    else:
        zupt, zupt_source = options.zupt_sigma_m_s, "given"
    P0 = initial_covariance(coarse, grade, zupt)
    E = euler_jacobian(coarse.attitude)
    coarse_sigma_deg = np.degrees(np.sqrt(np.diag(E @ P0[np.ix_(ATTITUDE, ATTITUDE)] @ E.T)))
    if coarse_sigma_deg[2] > SMALL_ANGLE_LIMIT_DEG:
        raise InputError(f"IMU log {log.source}: the coarse heading is known to {coarse_sigma_deg[2]:.3g} deg only, "
                         "outside the fine alignment's small-angle model: a longer --coarse-s, or odfdist align "
                         "levels it with --heading-deg")
    sigma0 = np.sqrt(np.diag(P0))
    nav_sigma = {s: float(max(sigma0[STATE_NAMES.index(s)], zupt)) for s in ("uN", "vE", "phiN", "phiE", "phiD")}
    scenario = alignment_scenario(grade, lat, gravity, 1.0 / period, zupt, nav_sigma)
    system = scenario.system()
    scaled = system.scaled()
    S = system.state_scale
    model = discretize(scaled.A, scaled.W, scaled.C, scaled.R, period)
    setup = AlignmentSetup(scenario, system, scaled, model, P0 / np.outer(S, S), 1.0 / period, steps)
    return Prepared(log, options, coarse, coarse_sigma_deg, mech, setup, z, gravity, (phi, dv_b0), inspection, zupt,
                    zupt_source, tuple(warnings))


def build_filter(prepared: Prepared, name: str, gain: str) -> LinearGainFilter:
    """The named filter on the prepared model (scaled), with its exact actual error covariance."""
    if name not in FILTERS:
        raise InputError(f"--filter: {name!r} is not one of {list(FILTERS)}")
    if gain not in GAINS:
        raise InputError(f"--gain: {gain!r} is not one of {list(GAINS)}")
    setup = prepared.setup
    sc = setup.scenario
    if name == "kalman" and gain == "time-varying":
        return kalman_filter(setup.model, setup.P0, setup.steps, name="kalman")
    if name == "federated":
        if gain == "fixed":
            raise InputError("--gain: the federated filter has no fixed-gain form here; use --gain time-varying")
        groups = [[j] for j in range(setup.system.n_measurements)]
        return federated_reset(setup.model, setup.P0, groups, setup.steps, name="federated")
    decomposition = {"odf": "odf", "ordinary": "ordinary"}.get(name)
    if gain == "time-varying":
        dec = decompose(setup.scaled, sc.decomposition_states(decomposition))
        return time_varying_odf(dec, setup.model, setup.P0, setup.steps, name=name)
    random_constants = [s for s in SENSOR_STATES if sc.sensors[s].kind == "random-constant"]
    if random_constants:
        raise InputError(f"--gain fixed: the grade's biases {random_constants} are random constants, so the "
                         "steady-state ARE (eq. 3-12) has no stabilizing solution for them (the paper's claim 3); "
                         "give the grade gyro_bias_tau_s and accel_bias_tau_s, or use --gain time-varying")
    states = {} if name == "kalman" else {name: sc.decomposition_states(decomposition)}
    designs = design_filters(setup.system, states)
    K = designs["full" if name == "kalman" else name].K
    return fixed_gain_filter(name, setup.model, setup.to_scaled_gain(K), setup.P0, setup.steps)


@dataclass
class FilterRun:
    """x (steps + 1, 10) estimates and P (steps + 1, 10, 10) their actual error covariance, natural units;
    nis (steps,) the normalized innovation squared of each step against that covariance (2 degrees of
    freedom: mean 2 for a consistent filter); mechanization and z: the run's own (closed loop), else None
    (the prepared feed-forward ones)."""

    name: str
    gain: str
    x: np.ndarray
    P: np.ndarray
    wall_s: float
    nis: np.ndarray
    loop: str = "feed-forward"
    mechanization: Mechanization | None = None


def run_filter(prepared: Prepared, name: str, gain: str, progress=None, loop: str | None = None) -> FilterRun:
    """Run the named filter over the prepared measurements (feed-forward), or (``loop`` "closed") with
    the estimated attitude and velocity errors reset into the mechanization every step.

    The reset moves the error and its estimate by the same amount, so the estimation error and its
    actual covariance are those of the feed-forward filter; what changes is that the mechanized
    attitude stays within the filter's 1 sigma of the truth, where the small-angle model holds."""
    loop = loop or prepared.options.loop
    if loop not in LOOPS:
        raise InputError(f"--loop: {loop!r} is not one of {list(LOOPS)}")
    t0 = time.perf_counter()
    f = build_filter(prepared, name, gain)
    setup = prepared.setup
    S, N = setup.S, setup.N
    model = setup.model
    xs = np.empty((setup.steps + 1, 10))
    nis = np.empty(setup.steps)
    state = f.init_state(1)
    xs[0] = state[0]
    every = max(1, setup.steps // 100)
    closed = loop == "closed"
    if closed:
        phi, dv_b0 = prepared.increments
        nav = Strapdown(prepared.coarse.attitude, prepared.mechanization.period_s, prepared.lat_deg,
                        prepared.options.height_m)
        turns = Rotation.from_rotvec(phi).as_matrix()
        attitudes = np.empty((setup.steps + 1, 3, 3))
        attitudes[0] = nav.attitude
    for k in range(setup.steps):
        z_k = (nav.velocity[[1, 0]] if closed else prepared.z[k]) / N
        nu = z_k - model.C @ state[0]                                    # innovation, scaled
        P_k = f.predicted_cov[k]
        nis[k] = nu @ np.linalg.solve(model.C @ P_k @ model.C.T + model.Rd, nu)
        state = f.step(k, state, z_k[None, :])
        if closed:
            nav.advance(turns[k], dv_b0[k])
            x = state[0] * S
            nav.correct(x[ATTITUDE], x[VELOCITY])
            # the bias states are the biases seen through the mechanized attitude: they turn with it
            turn = Rotation.from_rotvec(x[ATTITUDE]).as_matrix()
            x[GYRO] = turn @ x[GYRO]
            x[ACCEL] = (turn @ np.r_[x[ACCEL], 0.0])[:2]
            x[ATTITUDE + VELOCITY] = 0.0
            state = (x / S)[None, :]
            attitudes[k + 1] = nav.attitude
        xs[k + 1] = state[0]
        if progress is not None and (k % every == 0 or k + 1 == setup.steps):
            progress(k + 1, setup.steps)
    P = f.predicted_cov * np.outer(S, S)[None]
    mech = None
    if closed:
        mech = Mechanization(Rotation.from_matrix(attitudes), np.zeros((setup.steps + 1, 3)),
                             prepared.mechanization.period_s)
    return FilterRun(name, gain, xs * S, P, time.perf_counter() - t0, nis, loop, mech)


def nis_summary(run: FilterRun, period_s: float, window_s: float = 10.0) -> dict:
    """The innovations' consistency: mean NIS / 2 (1 when the filter's covariance is honest), the share of
    steps beyond the 95 % bound of chi-square(2) (5.99), and the mean NIS / 2 per ``window_s``."""
    n = max(1, int(round(window_s / period_s)))
    m = len(run.nis) // n
    windows = run.nis[: m * n].reshape(m, n).mean(axis=1) / 2 if m else np.array([])
    return {"mean_over_expected": float(run.nis.mean() / 2), "beyond_95_percent": float(np.mean(run.nis > 5.991)),
            "window_s": n * period_s, "windows": windows}


# ---------------------------------------------------------------- the answer
@dataclass
class Attitude:
    """roll, pitch, heading (deg, heading in [0, 360)) and their 1 sigma (deg)."""

    euler_deg: np.ndarray
    sigma_deg: np.ndarray
    rotation: Rotation | None = None      # C_nb, body FRD in NED
    phi_covariance: np.ndarray | None = None   # (3, 3) rad^2: the attitude error about the NED axes


@dataclass
class AlignmentResult:
    """The attitude with its actual 1 sigma, the biases, and their history, for one filter."""

    filter: str
    gain: str
    attitude: Attitude
    gyro_drift_ned_deg_h: np.ndarray          # (3,) and its 1 sigma
    gyro_drift_sigma_deg_h: np.ndarray
    accel_bias_ne_ug: np.ndarray              # (2,) and its 1 sigma
    accel_bias_sigma_ug: np.ndarray
    time_s: np.ndarray                        # (steps + 1,) log time of each filter step
    history_euler_deg: np.ndarray             # (steps + 1, 3)
    history_sigma_deg: np.ndarray             # (steps + 1, 3)
    history_gyro_deg_h: np.ndarray            # (steps + 1, 3)
    history_accel_ug: np.ndarray              # (steps + 1, 2)
    wall_s: float
    extra: dict = field(default_factory=dict)


def corrected_attitude(mechanized: Rotation, phi_hat: np.ndarray) -> Rotation:
    """C_true ~ (I + [phi x]) C_mechanized = exp([phi x]) C_mechanized."""
    return Rotation.from_rotvec(phi_hat) * mechanized


def attitude_from_estimate(prepared: Prepared, x: np.ndarray, P: np.ndarray, k: int,
                           mechanization: Mechanization | None = None) -> Attitude:
    """The attitude at step k from an estimate x (10,) and covariance P (10, 10), natural units, of the
    prepared mechanization (or a closed-loop run's own)."""
    return attitude_at((mechanization or prepared.mechanization).attitude[k], x, P)


def attitude_at(mechanized: Rotation, x: np.ndarray, P: np.ndarray) -> Attitude:
    """The attitude from the mechanized one C_nb and an estimate x (10,) with covariance P (10, 10),
    natural units: C = exp([phi x]) C_mechanized, its Euler angles and their 1 sigma."""
    rotation = corrected_attitude(mechanized, x[ATTITUDE])
    E = euler_jacobian(rotation)
    P_phi = P[np.ix_(ATTITUDE, ATTITUDE)]
    sigma = np.degrees(np.sqrt(np.clip(np.diag(E @ P_phi @ E.T), 0, None)))
    return Attitude(euler_deg(rotation), sigma, rotation, P_phi.copy())


def biases(x: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(gyro drift NED (3,) deg/h, its 1 sigma, accel bias NE (2,) ug, its 1 sigma) from an estimate
    x (10,) and covariance P (10, 10), natural units.

    The bias states are constant in the mechanized navigation frame (they are C_mechanized times the
    body biases, and the mechanized frame stays put against the true one but for the attitude
    error), so they are turned into NED by the estimated attitude error: b_NED = exp([phi x]) b_mech
    (first order in the error of phi, which is a second-order term here).  The vertical accelerometer
    bias is no state (taken as 0 in the turn).
    """
    phi = x[ATTITUDE]
    R = Rotation.from_rotvec(phi).as_matrix()
    gyro = R @ -x[GYRO]
    gyro_cov = R @ P[np.ix_(GYRO, GYRO)] @ R.T
    A = R[:2, :2]
    accel = A @ x[ACCEL]
    accel_cov = A @ P[np.ix_(ACCEL, ACCEL)] @ A.T
    return (gyro / DEG_H, np.sqrt(np.clip(np.diag(gyro_cov), 0, None)) / DEG_H,
            accel / UG, np.sqrt(np.clip(np.diag(accel_cov), 0, None)) / UG)


def summarize(prepared: Prepared, run: FilterRun, history_every: int = 1) -> AlignmentResult:
    """The final attitude and biases of a filter run, and their history every ``history_every`` steps."""
    n = prepared.steps
    keep = np.unique(np.r_[np.arange(0, n + 1, history_every), n])
    eulers, sigmas = np.empty((len(keep), 3)), np.empty((len(keep), 3))
    for i, k in enumerate(keep):
        a = attitude_from_estimate(prepared, run.x[k], run.P[k], k, run.mechanization)
        eulers[i], sigmas[i] = a.euler_deg, a.sigma_deg
    final = attitude_from_estimate(prepared, run.x[n], run.P[n], n, run.mechanization)
    gyro, gyro_sd, accel, accel_sd = biases(run.x[n], run.P[n])
    history = [biases(run.x[k], run.P[k]) for k in keep]
    period = prepared.mechanization.period_s
    return AlignmentResult(
        filter=run.name, gain=run.gain, attitude=final,
        gyro_drift_ned_deg_h=gyro, gyro_drift_sigma_deg_h=gyro_sd,
        accel_bias_ne_ug=accel, accel_bias_sigma_ug=accel_sd,
        time_s=prepared.start_s + keep * period, history_euler_deg=eulers, history_sigma_deg=sigmas,
        history_gyro_deg_h=np.array([h[0] for h in history]), history_accel_ug=np.array([h[2] for h in history]),
        wall_s=run.wall_s)


def static_limits_deg(prepared: Prepared) -> dict[str, float]:
    """What no stationary alignment can beat with this grade: level (accel bias / g) and
    heading (east gyro bias / (Omega cos L)), deg."""
    g = prepared.grade
    return {"level": float(np.degrees(g.level_limit_rad(prepared.gravity_m_s2))),
            "heading": float(np.degrees(g.heading_limit_rad(prepared.lat_deg)))}


def angle_error_deg(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Estimate minus truth, wrapped to [-180, 180) deg."""
    return (np.asarray(estimate) - np.asarray(truth) + 180.0) % 360.0 - 180.0



# ---------------------------------------------------------------- report fields (align and the coordinator)
def estimate_fields(prepared: Prepared, x: np.ndarray, P: np.ndarray, k: int,
                    mechanization: Mechanization | None = None) -> dict:
    """The answer at step k from an estimate x (10,) and its actual covariance P (10, 10), natural
    units: roll/pitch/heading (deg) with 1 sigma, gyro drift NED (deg/h) and accel bias NE (ug)."""
    a = attitude_from_estimate(prepared, x, P, k, mechanization)
    gyro, gyro_sd, accel, accel_sd = biases(x, P)
    return {"roll_deg": float(a.euler_deg[0]), "pitch_deg": float(a.euler_deg[1]),
            "heading_deg": float(a.euler_deg[2]),
            "sigma_deg": dict(zip(("roll", "pitch", "heading"), map(float, a.sigma_deg))),
            "gyro_drift_ned_deg_h": gyro.tolist(), "gyro_drift_sigma_deg_h": gyro_sd.tolist(),
            "accel_bias_ne_ug": accel.tolist(), "accel_bias_sigma_ug": accel_sd.tolist()}


def context_fields(prepared: Prepared) -> dict:
    """What the alignment was run on: the log, the place, the grade, the coarse alignment, the limits."""
    log, o, c = prepared.log, prepared.options, prepared.coarse.euler_deg
    return {"coarse": {"roll_deg": float(c[0]), "pitch_deg": float(c[1]), "heading_deg": float(c[2]),
                       "sigma_deg": dict(zip(("roll", "pitch", "heading"), map(float, prepared.coarse_sigma_deg))),
                       "window_s": prepared.coarse.window_s},
            "limits_deg": static_limits_deg(prepared), "gyrocompass": prepared.grade.can_gyrocompass(prepared.lat_deg),
            **log_fields(log),
            "place": {"lat_deg": prepared.lat_deg, "lon_deg": o.lon_deg, "height_m": o.height_m,
                      "lat_source": prepared.inspection.lat_source},
            "grade": prepared.grade.name, "grade_source": prepared.inspection.grade_source,
            "still": prepared.still.to_dict() if prepared.still is not None else None,
            "filter_steps": prepared.steps,
            "filter_rate_hz": 1 / prepared.mechanization.period_s, "alignment": o.loop, "alignment_mode": "gyrocompass",
            "coarse_method": prepared.coarse.method,
            **inspection_fields(prepared.inspection),
            "zupt_sigma_m_s": {"value": prepared.zupt_sigma_m_s, "source": prepared.zupt_source},
            "warnings": [w.to_dict() for w in prepared.warnings]}


def log_fields(log: ImuLog) -> dict:
    """What was read: samples, length (s), rate (Hz), format, sensor type, where from."""
    fields = {"samples": log.samples, "duration_s": log.duration_s, "log_rate_hz": 1 / log.dt_s, "format": log.format,
              "sensor_type": log.sensor_type, "source": log.source}
    if log.frame is not None:
        fields["frame"] = log.frame
    declared = log.declared_noise
    if declared is not None:
        fields["declared_noise"] = {
            "gyro_arw_deg_rt_h": None if declared.gyro is None else declared.white_sigma("gyro") * NOISE_UNITS["white"][1][1],
            "accel_vrw_ug_rt_hz": None if declared.accel is None else declared.white_sigma("accel") * NOISE_UNITS["white"][0][1],
            "gyro_covariance_rad2_s2": None if declared.gyro is None else declared.gyro.tolist(),
            "accel_covariance_m2_s4": None if declared.accel is None else declared.accel.tolist()}
    return fields


def noise_fields(noise: NoiseReport) -> dict:
    """Per axis: every fitted term (SI and the field's units) and the tau range it came from."""
    out = {}
    for axis in noise.axes:
        gyro = axis.axis.startswith("gyro")
        terms = {}
        for name, term in axis.terms.items():
            terms[name] = {"value_si": term.value, "value": term.value * NOISE_UNITS[name][gyro][1],
                           "unit": NOISE_UNITS[name][gyro][0],
                           "tau_range_s": None if term.tau_range_s is None else list(term.tau_range_s)}
        out[axis.axis] = terms
    return out


#: term -> (accel (unit, factor from SI), gyro (unit, factor from SI))
NOISE_UNITS = {
    "quantization": (("m/s", 1.0), ("deg", 1 / DEG)),
    "white": (("ug/rt-Hz", 1 / UG), ("deg/rt-h", 60 / DEG)),
    "bias_instability": (("ug", 1 / UG), ("deg/h", 1 / DEG_H)),
    "rate_random_walk": (("ug/rt-s", 1 / UG), ("deg/h/rt-h", 60 / DEG_H)),
    "rate_ramp": (("ug/s", 1 / UG), ("deg/h/h", 3600 / DEG_H)),
}


def inspection_fields(inspection: Inspection) -> dict:
    m = inspection.motion
    return {"noise": noise_fields(inspection.noise), "figures": inspection.figures,
            "disturbance": {"rms_rate_deg_s": m.rms_rate_deg_s, "rms_velocity_m_s": m.rms_velocity_m_s,
                            "spans": [s.to_dict() for s in m.spans],
                            "motion_limits": [limit.to_dict() for limit in m.limits]},
            "gyro_ratio_to_earth_rate": inspection.gyro.ratio}


def truth_error_fields(prepared: Prepared, fields: dict) -> dict | None:
    """{roll, pitch, heading} error against the log's truth, deg, or None without truth."""
    t = prepared.log.truth
    if not t.has_attitude:
        return None
    err = angle_error_deg([fields["roll_deg"], fields["pitch_deg"], fields["heading_deg"]],
                          [t.roll_deg, t.pitch_deg, t.heading_deg])
    return dict(zip(("roll", "pitch", "heading"), map(float, err)))


def kalman_on(prepared: Prepared, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The full Kalman filter on measurements z (steps, 2) (vE, uN m/s): its final estimate (10,)
    and covariance (10, 10), natural units (a run's comparison on what it received)."""
    setup = prepared.setup
    f = kalman_filter(setup.model, setup.P0, len(z), name="kalman")
    state = f.init_state(1)
    z_scaled = z / setup.N
    for k in range(len(z)):
        state = f.step(k, state, z_scaled[k:k + 1])
    return state[0] * setup.S, f.predicted_cov[len(z)] * np.outer(setup.S, setup.S)


# ---------------------------------------------------------------- a sensor that can only level
@dataclass(frozen=True)
class LevelAlignment:
    """What a sensor that cannot find north gives at rest: roll, pitch (deg) from the mean specific
    force over the whole log, with 1 sigma from the accelerometer bias and the measured noise; the
    heading (deg) only where supplied (``heading_source``; else None and ``heading_reason``); the
    gyro bias (body FRD, deg/h) as the mean rate less the Earth rate's known part, with its 1 sigma
    (the Earth rate's horizontal part in an unknown direction where no heading is supplied)."""

    euler_deg: np.ndarray              # (3,), heading NaN where none
    sigma_deg: np.ndarray              # (3,)
    heading_source: str | None
    heading_reason: str | None
    gyro_bias_body_deg_h: np.ndarray
    gyro_bias_sigma_deg_h: np.ndarray
    window_s: float


def level_angles_deg(f_b: np.ndarray) -> np.ndarray:
    """(roll, pitch) deg from a specific force f_b (3,) at rest: f_b = (g sin pitch, -g cos pitch sin roll,
    -g cos pitch cos roll) for ZYX angles."""
    return np.degrees([np.arctan2(-f_b[1], -f_b[2]), np.arctan2(f_b[0], np.hypot(f_b[1], f_b[2]))])


def level_alignment(log: ImuLog, options: AlignmentOptions, inspection: Inspection,
                    other_spans: tuple[ImuLog, ...] = ()) -> LevelAlignment:
    """Roll and pitch over ``log``; the gyro bias over it and, without a heading, over
    ``other_spans`` too (the log's other still spans, :class:`StillChoice`: the same sensor since
    power-on at other attitudes), each span's mean rate less the Earth rate's vertical part along its
    own up, weighted by its length; its 1 sigma the white noise over all of them and the horizontal
    Earth rate's share not reduced (the spans' headings are unknown: it may be the same in each)."""
    gyro, accel = log.rates()
    T = log.duration_s
    f_b, w_b = accel.mean(axis=0), gyro.mean(axis=0)
    grade = inspection.grade
    roll_pitch = level_angles_deg(f_b)
    J = np.empty((2, 3))
    for i in range(3):
        d = np.zeros(3)
        d[i] = 1e-4
        J[:, i] = angle_error_deg(level_angles_deg(f_b + d), level_angles_deg(f_b - d)) / 2e-4
    f_var = grade.accel_bias_m_s2 ** 2 + grade.vrw_m_s_rt_s ** 2 / T
    level_sigma = np.sqrt(np.diag(J @ J.T) * f_var)
    noise_cov = np.eye(3) * grade.arw_rad_rt_s ** 2 / T
    lat = inspection.lat_deg
    w_n = earth_rate_ned_vector(lat)
    if options.heading_deg is None:
        biases, horizontal_sd, lengths = [], [], []
        for span in (log, *other_spans):
            g_s, a_s = span.rates()
            up = a_s.mean(axis=0) / np.linalg.norm(a_s.mean(axis=0))
            biases.append(g_s.mean(axis=0) - EARTH_RATE_RAD_S * np.sin(np.radians(lat)) * up)
            horizontal_sd.append(np.sqrt(np.clip(np.diag(
                (EARTH_RATE_RAD_S * np.cos(np.radians(lat))) ** 2 / 2 * (np.eye(3) - np.outer(up, up))), 0, None)))
            lengths.append(span.duration_s)
        weights = np.array(lengths) / sum(lengths)
        bias = weights @ np.array(biases)
        bias_cov = np.eye(3) * grade.arw_rad_rt_s ** 2 / sum(lengths) + np.diag((weights @ np.array(horizontal_sd)) ** 2)
        heading, heading_sigma, source = np.nan, np.nan, None
        reason = (f"the gyros cannot find north: heading limit {inspection.gyro.heading_limit_deg(lat):.3g} deg (gyro "
                  f"bias {inspection.gyro.bias_rad_s / DEG_H:.4g} deg/h against the Earth "
                  f"rate's {EARTH_RATE_RAD_S * np.cos(np.radians(lat)) / DEG_H:.4g} deg/h horizontal part); give "
                  "--heading-deg from a magnetometer or a survey")
    else:
        heading, heading_sigma = options.heading_deg % 360.0, options.heading_sigma_deg
        source, reason = "given (--heading-deg)", None

        def earth_in_body(h_deg: float) -> np.ndarray:
            return Rotation.from_euler("ZYX", [h_deg, roll_pitch[1], roll_pitch[0]], degrees=True).inv().apply(w_n)

        bias = w_b - earth_in_body(heading)
        dh = (earth_in_body(heading + 1e-3) - earth_in_body(heading - 1e-3)) / 2e-3
        bias_cov = noise_cov + np.outer(dh, dh) * heading_sigma ** 2
    return LevelAlignment(np.array([roll_pitch[0], roll_pitch[1], heading]),
                          np.array([level_sigma[0], level_sigma[1], heading_sigma]), source, reason,
                          bias / DEG_H, np.sqrt(np.diag(bias_cov)) / DEG_H, T)
