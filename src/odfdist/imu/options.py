"""The alignment's options and the shared constants of its stages: the filters, gains, noise
sources, coarse methods, loops and model windows a run may name, the noise units, and how a log
splits into the coarse window and the filter steps."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace


from ..errors import InputError
from ..model.alignment import STATE_NAMES
from ..model.checks import check_number
from ..model.earth import check_latitude
from ..model.units import DEG, DEG_H, UG
from .grade import Grade, grade_from_mapping
from .log import ImuLog
from .strapdown import samples_per_step


FILTERS = ("odf", "kalman", "ordinary", "federated")
#: positions in STATE_NAMES of the attitude error, the horizontal velocity error, the gyro and the accelerometer states
ATTITUDE = [STATE_NAMES.index(s) for s in ("phiN", "phiE", "phiD")]
VELOCITY = [STATE_NAMES.index(s) for s in ("uN", "vE")]
GYRO = [STATE_NAMES.index(s) for s in ("epsN", "epsE", "epsD")]
ACCEL = [STATE_NAMES.index(s) for s in ("nablaN", "nablaE")]
GAINS = ("time-varying", "fixed")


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
            check_latitude(self.lat_deg, "`lat_deg`")
        check_number(self.lon_deg, "`lon_deg`", minimum=-180, maximum=360)
        check_number(self.height_m, "`height_m`", minimum=-500, maximum=20_000)
        check_number(self.rate_hz, "`rate_hz`", minimum=0, strict=True)
        check_number(self.coarse_s, "`coarse_s`", minimum=0, strict=True)
        if self.zupt_sigma_m_s is not None:
            check_number(self.zupt_sigma_m_s, "`zupt_sigma_m_s`", minimum=0, strict=True)
        for value, name, allowed in ((self.noise, "`noise`", NOISE_SOURCES), (self.coarse, "`coarse`", COARSE_METHODS),
                                     (self.loop, "`loop`", LOOPS), (self.model_window, "`model_window`", MODEL_WINDOWS)):
            if value not in allowed:
                raise InputError(f"{name}: {value!r} is not one of {list(allowed)}")
        if self.heading_deg is not None:
            check_number(self.heading_deg, "`heading_deg`", minimum=-360, maximum=360)
        check_number(self.heading_sigma_deg, "`heading_sigma_deg`", minimum=0, strict=True)

    def to_dict(self) -> dict:
        """The options as plain values (the grade's figures as a table), for a run's specification."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict, source: str = "options") -> "AlignmentOptions":
        """The options :meth:`to_dict` wrote; a table that is not theirs refused naming its fields."""
        known = {f.name for f in fields(cls)}
        if not isinstance(data, dict) or set(data) - known or not {"lat_deg", "lon_deg", "height_m"} <= set(data):
            raise InputError(f"{source}: {data!r} is not a table of alignment options (fields {sorted(known)})")
        grade = data.get("grade")
        if grade is not None:   # checked as a grade's TOML table is
            if not isinstance(grade, dict):
                raise InputError(f"{source}: grade {grade!r} is not a table of a grade's figures")
            grade = grade_from_mapping({k: v for k, v in grade.items() if v is not None}, f"{source}: grade")
        return cls(**{**data, "grade": grade})

NOISE_UNITS = {
    "quantization": (("m/s", 1.0), ("deg", 1 / DEG)),
    "white": (("ug/rt-Hz", 1 / UG), ("deg/rt-h", 60 / DEG)),
    "bias_instability": (("ug", 1 / UG), ("deg/h", 1 / DEG_H)),
    "rate_random_walk": (("ug/rt-s", 1 / UG), ("deg/h/rt-h", 60 / DEG_H)),
    "rate_ramp": (("ug/s", 1 / UG), ("deg/h/h", 3600 / DEG_H)),
}


def coarse_samples(log: ImuLog, options: AlignmentOptions) -> tuple[int, int]:
    """(samples per filter step, samples of the coarse window), or why the log cannot be split so."""
    per = samples_per_step(log, options.rate_hz)
    n_coarse = int(round(options.coarse_s / log.dt_s))
    if n_coarse < 2 or n_coarse > log.samples - 1 - 10 * per:
        raise InputError(f"`coarse_s`: {options.coarse_s:g} s leaves {max(0.0, log.duration_s - options.coarse_s):.3g} s "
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
