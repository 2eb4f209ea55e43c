"""Inertial sensor grades: the error figures that define the alignment filter's model.

A grade gives, 1 sigma per axis: the gyro turn-on bias (deg/h), angle random walk
(deg/rt-h), accelerometer turn-on bias (ug) and velocity random walk (ug/rt-Hz), and
optionally a Gauss-Markov correlation time for each bias (s; absent: a random constant), the
scale factor errors of the gyros and the accelerometers (ppm) and the random walk of each bias
after turn-on (its in-run wander: gyro deg/h/rt-h, the Allan rate random walk K; accelerometer
ug/rt-s), each absent: the preset's whose gyro bias is nearest on a log scale (SCALE_PPM,
BIAS_WALK).  The scale factors and the walks enter the alignment in motion only: at rest the
readings hardly change (a scale factor error is a bias), and a static alignment's minutes move a
bias by K rt(T), small beside its turn-on value; a drive lasts longer and its heading rests on
the gyro bias staying where the filter found it.

Presets (per axis, 1 sigma), figures typical of each grade as the textbooks of the field
tabulate them (P. D. Groves, *Principles of GNSS, Inertial, and Multisensor Integrated
Navigation Systems*, 2nd ed., 2013, chapter 4; D. H. Titterton and J. L. Weston,
*Strapdown Inertial Navigation Technology*, 2nd ed., 2004, chapter 4):

``navigation``  0.0035 deg/h, 0.002 deg/rt-h, 25 ug, 5 ug/rt-Hz; scale factors 5 and 50 ppm; bias
                walks 0.0005 deg/h/rt-h and 0.05 ug/rt-s: a ring-laser-gyro INS (navigation-grade
                gyro bias below 0.01 deg/h, accelerometer bias tens of ug)
``tactical``    1 deg/h, 0.125 deg/rt-h, 1000 ug (1 mg), 50 ug/rt-Hz; 150 and 300 ppm; 0.2 deg/h/rt-h
                and 1 ug/rt-s: a tactical-grade IMU (gyro bias 1 to 10 deg/h, accelerometer bias
                about 1 mg)
``mems``        360 deg/h (0.1 deg/s), 0.3 deg/rt-h, 3000 ug (3 mg), 100 ug/rt-Hz; 1000 and 1000
                ppm; 20 deg/h/rt-h and 5 ug/rt-s (a bias stability of about 10 deg/h and 0.1 mg over
                minutes): an industrial MEMS IMU (turn-on gyro bias of hundreds of deg/h: it cannot
                find north, only level)
``consumer``    3600 deg/h (1 deg/s), 3 deg/rt-h (0.05 deg/s/rt-Hz), 30000 ug (30 mg), 300 ug/rt-Hz;
                10000 and 10000 ppm (1 %); 200 deg/h/rt-h and 30 ug/rt-s (a bias that wanders 0.02
                deg/s and 1 mg in ten minutes): a consumer MEMS IMU (a phone's, a hobby drone's, a
                robot kit's), figures of the kind their datasheets state as zero-rate offset, noise
                density, sensitivity error and bias stability

A TOML file gives the same keys: ``gyro_bias_deg_h``, ``gyro_arw_deg_rt_h``,
``accel_bias_ug``, ``accel_vrw_ug_rt_hz``, and optionally ``gyro_bias_tau_s``,
``accel_bias_tau_s``, ``gyro_scale_ppm``, ``accel_scale_ppm``, ``gyro_bias_rw_deg_h_rt_h``,
``accel_bias_rw_ug_rt_s`` and ``name``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError
from ..model.checks import check_number
from ..model.earth import EARTH_RATE_RAD_S
from ..model.units import DEG, UG

KEYS = ("gyro_bias_deg_h", "gyro_arw_deg_rt_h", "accel_bias_ug", "accel_vrw_ug_rt_hz")
OPTIONAL = ("gyro_bias_tau_s", "accel_bias_tau_s", "gyro_scale_ppm", "accel_scale_ppm", "gyro_bias_rw_deg_h_rt_h",
            "accel_bias_rw_ug_rt_s", "name")
#: the presets' scale factor errors, ppm (gyro, accelerometer), by their gyro bias, deg/h
SCALE_PPM = {0.0035: (5.0, 50.0), 1.0: (150.0, 300.0), 360.0: (1000.0, 1000.0), 3600.0: (10000.0, 10000.0)}
#: the presets' bias random walks (gyro deg/h/rt-h, accelerometer ug/rt-s), by their gyro bias, deg/h
BIAS_WALK = {0.0035: (0.0005, 0.05), 1.0: (0.2, 1.0), 360.0: (20.0, 5.0), 3600.0: (200.0, 30.0)}


@dataclass(frozen=True)
class Grade:
    """Sensor error figures, 1 sigma per axis (units in the names)."""

    name: str
    gyro_bias_deg_h: float
    gyro_arw_deg_rt_h: float
    accel_bias_ug: float
    accel_vrw_ug_rt_hz: float
    gyro_bias_tau_s: float | None = None
    accel_bias_tau_s: float | None = None
    gyro_scale_ppm: float | None = None
    accel_scale_ppm: float | None = None
    gyro_bias_rw_deg_h_rt_h: float | None = None
    accel_bias_rw_ug_rt_s: float | None = None

    # ---------------------------------------------------------------- SI
    @property
    def gyro_bias_rad_s(self) -> float:
        return self.gyro_bias_deg_h * DEG / 3600.0

    @property
    def arw_rad_rt_s(self) -> float:
        """Angle random walk as the white-noise density of the rate, rad/s/rt-Hz = rad/rt-s."""
        return self.gyro_arw_deg_rt_h * DEG / 60.0

    @property
    def accel_bias_m_s2(self) -> float:
        return self.accel_bias_ug * UG

    @property
    def vrw_m_s_rt_s(self) -> float:
        """Velocity random walk as the white-noise density of specific force, m/s^2/rt-Hz = m/s/rt-s."""
        return self.accel_vrw_ug_rt_hz * UG

    def _or_nearest(self, table: dict, gyro: float | None, accel: float | None) -> tuple[float, float]:
        """(gyro, accel): the grade's own figures, else the preset's nearest in gyro bias in ``table``."""
        nearest = min(table, key=lambda b: abs(math.log(max(self.gyro_bias_deg_h, 1e-9) / b)))
        return (table[nearest][0] if gyro is None else gyro, table[nearest][1] if accel is None else accel)

    def _scale_ppm(self) -> tuple[float, float]:
        """(gyro, accel) scale factor 1 sigma, ppm."""
        return self._or_nearest(SCALE_PPM, self.gyro_scale_ppm, self.accel_scale_ppm)

    @property
    def gyro_bias_walk_rad_s_rt_s(self) -> float:
        """The gyro bias's random walk, rad/s/rt-s (= rad/s^2/rt-Hz, Kalibr's gyroscope_random_walk)."""
        return self._or_nearest(BIAS_WALK, self.gyro_bias_rw_deg_h_rt_h, self.accel_bias_rw_ug_rt_s)[0] * DEG / 3600.0 / 60.0

    @property
    def accel_bias_walk_m_s2_rt_s(self) -> float:
        """The accelerometer bias's random walk, m/s^2/rt-s (= m/s^3/rt-Hz, Kalibr's accelerometer_random_walk)."""
        return self._or_nearest(BIAS_WALK, self.gyro_bias_rw_deg_h_rt_h, self.accel_bias_rw_ug_rt_s)[1] * UG

    @property
    def gyro_scale(self) -> float:
        """The gyro scale factor error's 1 sigma, dimensionless."""
        return self._scale_ppm()[0] * 1e-6

    @property
    def accel_scale(self) -> float:
        """The accelerometer scale factor error's 1 sigma, dimensionless."""
        return self._scale_ppm()[1] * 1e-6

    # ---------------------------------------------------------------- the static limits
    def level_limit_rad(self, gravity_m_s2: float) -> float:
        """Tilt 1 sigma no stationary alignment can beat: accelerometer bias / g."""
        return self.accel_bias_m_s2 / gravity_m_s2

    def heading_limit_rad(self, lat_deg: float, earth_rate_rad_s: float = EARTH_RATE_RAD_S) -> float:
        """Heading 1 sigma no stationary alignment can beat: east gyro bias / (Omega cos L)."""
        return self.gyro_bias_rad_s / (earth_rate_rad_s * math.cos(math.radians(lat_deg)))

    def can_gyrocompass(self, lat_deg: float) -> bool:
        """Whether the gyros can find north: a heading limit below 1 deg."""
        return self.heading_limit_rad(lat_deg) < DEG


PRESETS = {
    "navigation": Grade("navigation", 0.0035, 0.002, 25.0, 5.0, gyro_scale_ppm=5.0, accel_scale_ppm=50.0,
                        gyro_bias_rw_deg_h_rt_h=0.0005, accel_bias_rw_ug_rt_s=0.05),
    "tactical": Grade("tactical", 1.0, 0.125, 1000.0, 50.0, gyro_scale_ppm=150.0, accel_scale_ppm=300.0,
                      gyro_bias_rw_deg_h_rt_h=0.2, accel_bias_rw_ug_rt_s=1.0),
    "mems": Grade("mems", 360.0, 0.3, 3000.0, 100.0, gyro_scale_ppm=1000.0, accel_scale_ppm=1000.0,
                  gyro_bias_rw_deg_h_rt_h=20.0, accel_bias_rw_ug_rt_s=5.0),
    "consumer": Grade("consumer", 3600.0, 3.0, 30000.0, 300.0, gyro_scale_ppm=10000.0, accel_scale_ppm=10000.0,
                      gyro_bias_rw_deg_h_rt_h=200.0, accel_bias_rw_ug_rt_s=30.0),
}


def grade_toml(grade: Grade, comments: dict[str, str] | None = None) -> str:
    """The grade as the TOML file :func:`load_grade` reads; ``comments``: a note per key."""
    comments = comments or {}
    lines = [f'name = "{grade.name}"']
    for key in KEYS + OPTIONAL[:6]:
        value = getattr(grade, key)
        if value is not None:
            note = f"    # {comments[key]}" if key in comments else ""
            lines.append(f"{key} = {value:.6g}{note}")
    return "\n".join(lines) + "\n"


def grade_from_mapping(data: dict, source: str) -> Grade:
    unknown = sorted(set(data) - set(KEYS) - set(OPTIONAL))
    if unknown:
        raise InputError(f"{source}: unknown key(s) {unknown}; known: {list(KEYS + OPTIONAL)}")
    missing = [k for k in KEYS if k not in data]
    if missing:
        raise InputError(f"{source}: missing {missing}")
    values = {k: check_number(data[k], f"{source}: {k}", minimum=0, strict=True) for k in KEYS}
    for k in OPTIONAL[:6]:
        if k in data:
            values[k] = check_number(data[k], f"{source}: {k}", minimum=0, strict=k.endswith("_tau_s"))
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise InputError(f"{source}: name = {name!r} must be a string")
    return Grade(name=name, **values)
