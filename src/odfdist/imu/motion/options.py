"""What an alignment in motion is asked (:class:`AidedOptions`) and what it answers
(:class:`AidedResult`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ...errors import InputError
from ...model.checks import check_number
from ..grade import Grade
from .coarse import Coarse, Priors

FILTERS = ("kalman", "odf")
LEVER_SIGMA_UNKNOWN_M = 1.0   # the antenna's lever arm not given: taken within this of the IMU (1 sigma per axis), m
LEVER_SIGMA_GIVEN_M = 0.05    # ... given: measured to this, m
LATENCY_SIGMA_S = 0.3         # the GNSS tags' latency: the one declared, to this (1 sigma), s
MAX_LATENCY_S = 2.0           # a latency or clock offset beyond this is named, not estimated, s
MAX_LEVER_ARM_M = 200.0       # an antenna farther than this from the IMU is a unit error, m (a ship's mast is tens)


@dataclass(frozen=True)
class AidedOptions:
    """grade: the IMU's error figures; rate_hz: the filter's step rate at most, Hz (the steps fall on
    the IMU's own stamps and on every fix's epoch); lever_arm_m (3,) the GNSS antenna from the IMU,
    body FRD, m (None: not known, taken as zero with LEVER_SIGMA_UNKNOWN_M); lever_arm_sigma_m its
    1 sigma per axis, m (None: LEVER_SIGMA_GIVEN_M or LEVER_SIGMA_UNKNOWN_M); latency_s how late
    the GNSS time tags are, s (may be negative: early tags), latency_sigma_s its 1 sigma, s; filter:
    whose gain, the Kalman filter's or the ODF's (:mod:`.gains`)."""

    grade: Grade
    rate_hz: float = 5.0
    lever_arm_m: tuple[float, float, float] | None = None
    latency_s: float = 0.0
    filter: str = "kalman"
    lever_arm_sigma_m: float | None = None
    latency_sigma_s: float = LATENCY_SIGMA_S

    def __post_init__(self) -> None:
        if self.filter not in FILTERS:
            raise InputError(f"`filter`: {self.filter!r}: in motion the filter is one of {', '.join(FILTERS)}")
        check_number(self.rate_hz, "`rate_hz`", minimum=0, strict=True)
        check_number(self.latency_s, "`latency_s`", minimum=-MAX_LATENCY_S, maximum=MAX_LATENCY_S)
        check_number(self.latency_sigma_s, "`latency_sigma_s`", minimum=0, strict=True)
        if self.lever_arm_sigma_m is not None:
            check_number(self.lever_arm_sigma_m, "`lever_arm_sigma_m`", minimum=0, strict=True)
        if self.lever_arm_m is not None:
            values = tuple(self.lever_arm_m)
            if len(values) != 3 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
                raise InputError(f"`lever_arm_m`: {', '.join(map(str, values))} must be three finite numbers (m)")
            if math.hypot(*values) > MAX_LEVER_ARM_M:
                raise InputError(f"`lever_arm_m`: {math.hypot(*values):.3g} m from the IMU is no antenna on a vehicle "
                                 f"(at most {MAX_LEVER_ARM_M:g} m): a lever arm in mm or cm?")

    @property
    def lever(self) -> tuple[float, float, float]:
        return (0.0, 0.0, 0.0) if self.lever_arm_m is None else tuple(float(v) for v in self.lever_arm_m)

    @property
    def lever_sigma_m(self) -> float:
        if self.lever_arm_sigma_m is not None:
            return self.lever_arm_sigma_m
        return LEVER_SIGMA_UNKNOWN_M if self.lever_arm_m is None else LEVER_SIGMA_GIVEN_M

    @property
    def step_s(self) -> float:
        """The filter's step at most, s."""
        return 1.0 / self.rate_hz

    def priors(self) -> Priors:
        return Priors(self.grade, self.latency_s, self.latency_sigma_s, self.lever, self.lever_sigma_m)


@dataclass(frozen=True)
class Estimated:
    """An estimate at the end with its 1 sigma (the actual covariance), in the units its name says."""

    value: np.ndarray
    sigma: np.ndarray


@dataclass(frozen=True)
class AidedResult:
    """time_s (M,) the filter steps from the coarse window's end; euler_deg, sigma_deg (M, 3) roll,
    pitch, heading and their 1 sigma; components (M,) the heading hypotheses alive; at the end:
    position (lat_deg, lon_deg, height_m), velocity (3,) m/s NED and the sensor and GNSS estimates
    (``estimates``: name -> Estimated: gyro_bias_rad_s, accel_bias_m_s2, gyro_scale, accel_scale,
    latency_s, position_m (its sigma only: the position is ``position``), velocity_m_s); the coarse solution; the fixes used, and
    each as the filter took it (imu.motion.fine.FixRecord); the consistency verdict and the claims
    (imu.motion.consistency.Verdict); the checks' notes (imu.physics.LogWarning); the filter whose
    gain it is and the fixes its gain served (the rest: the hypotheses' Kalman gains)."""

    time_s: np.ndarray
    euler_deg: np.ndarray
    sigma_deg: np.ndarray
    components: np.ndarray
    position: tuple[float, float, float]
    velocity_m_s: np.ndarray
    estimates: dict
    coarse: Coarse
    fixes_used: int
    fix_records: list
    verdict: object
    warnings: list = field(default_factory=list)
    filter_name: str = "kalman"
    single_fixes: int = 0

