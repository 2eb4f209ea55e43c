"""Earth constants and the Earth-rate components in the local NED frame."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction

from ..errors import InputError

#: WGS-84 Earth rotation rate, rad/s (the paper scenario's value).
EARTH_RATE_RAD_S = 7.2921151467e-5
#: Standard gravity, ft/s^2 (the paper scenario's value).
GRAVITY_FT_S2 = 32.174
#: Standard gravity, m/s^2.
GRAVITY_M_S2 = 9.80665


def check_latitude(lat_deg: float, name: str = "lat_deg") -> float:
    """Return ``lat_deg`` as float, or raise naming the field (``name``) and the value."""
    try:
        lat = float(lat_deg)
    except (TypeError, ValueError):
        raise InputError(f"{name}: {lat_deg!r} is not a number") from None
    if not math.isfinite(lat) or not -90.0 < lat < 90.0:
        raise InputError(f"{name}: {lat!r} must lie strictly between -90 and 90 degrees")
    return lat


def earth_rate_ned(lat_deg: float, earth_rate_rad_s: float = EARTH_RATE_RAD_S) -> tuple[float, float]:
    """(Omega_N, Omega_D) in rad/s: Omega cos L and -Omega sin L (paper, after eq. 2-1)."""
    lat = math.radians(check_latitude(lat_deg))
    return earth_rate_rad_s * math.cos(lat), -earth_rate_rad_s * math.sin(lat)


def earth_rate_ned_exact(lat_deg: float, earth_rate_rad_s: float = EARTH_RATE_RAD_S) -> tuple[Fraction, Fraction]:
    """The float values of :func:`earth_rate_ned`, as exact rationals.

    cos L is irrational; the exact analysis works on the model whose entries are the
    double-precision numbers the float code uses, converted without rounding.
    """
    omega_n, omega_d = earth_rate_ned(lat_deg, earth_rate_rad_s)
    return Fraction(omega_n), Fraction(omega_d)


#: WGS-84 ellipsoid and normal gravity (NIMA TR8350.2, eqs. 3-1, 4-1, 4-3)
WGS84_A_M = 6378137.0
WGS84_F = 1 / 298.257223563
WGS84_E2 = 6.69437999014e-3
WGS84_GAMMA_E = 9.7803253359          # normal gravity at the equator, m/s^2
WGS84_K = 1.931852652458e-3           # Somigliana's constant
WGS84_M = 0.00344978650684            # omega^2 a^2 b / GM


def normal_gravity(lat_deg: float, height_m: float = 0.0) -> float:
    """WGS-84 normal gravity magnitude, m/s^2, at geodetic latitude ``lat_deg`` and height
    ``height_m`` above the ellipsoid: Somigliana's formula with the second-order height
    correction (TR8350.2 eq. 4-3).  Includes the centrifugal part: it is what an
    accelerometer at rest measures (up)."""
    return float(normal_gravity_along(math.radians(check_latitude(lat_deg)), float(height_m)))


def normal_gravity_along(lat_rad, height_m):
    """:func:`normal_gravity` of arrays (or floats) of latitudes, rad, and heights, m, unchecked: a
    trajectory's gravity, m/s^2."""
    import numpy as np

    s2 = np.sin(lat_rad) ** 2
    gamma = WGS84_GAMMA_E * (1 + WGS84_K * s2) / np.sqrt(1 - WGS84_E2 * s2)
    h = height_m
    return gamma * (1 - 2 / WGS84_A_M * (1 + WGS84_F + WGS84_M - 2 * WGS84_F * s2) * h + 3 * h * h / WGS84_A_M ** 2)


def earth_rate_ned_vector(lat_deg: float, earth_rate_rad_s: float = EARTH_RATE_RAD_S):
    """(3,) Earth rate in NED, rad/s: (Omega cos L, 0, -Omega sin L)."""
    import numpy as np

    omega_n, omega_d = earth_rate_ned(lat_deg, earth_rate_rad_s)
    return np.array([omega_n, 0.0, omega_d])


@dataclass(frozen=True)
class Place:
    """Where an IMU stands: geodetic latitude ``lat_deg`` (strictly between -90 and 90), longitude
    ``lon_deg`` and height ``height_m`` above the WGS-84 ellipsoid, with what a sensor at rest there
    measures, computed once: ``gravity_m_s2`` (normal gravity, :func:`normal_gravity`), and as
    fresh (3,) arrays ``gravity_ned_m_s2`` = (0, 0, g) and ``earth_rate_ned_rad_s`` =
    (Omega cos L, 0, -Omega sin L) (paper, after eq. 2-1)."""

    lat_deg: float
    lon_deg: float = 0.0
    height_m: float = 0.0
    gravity_m_s2: float = field(init=False, repr=False)
    _earth_rate: tuple[float, float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "lat_deg", check_latitude(self.lat_deg, "`lat_deg`"))
        object.__setattr__(self, "gravity_m_s2", normal_gravity(self.lat_deg, self.height_m))
        object.__setattr__(self, "_earth_rate", earth_rate_ned(self.lat_deg))

    @property
    def gravity_ned_m_s2(self):
        import numpy as np

        return np.array([0.0, 0.0, self.gravity_m_s2])

    @property
    def earth_rate_ned_rad_s(self):
        import numpy as np

        return np.array([self._earth_rate[0], 0.0, self._earth_rate[1]])


def principal_radii_m(lat_deg, height_m):
    """(M + h, N + h), m, arrays or floats: the meridian and prime-vertical radii of curvature of WGS-84 at the
    latitudes (deg), plus the heights (m) (Groves, Principles of GNSS, Inertial and Multisensor
    Integrated Navigation Systems, eqs. 2.105, 2.106)."""
    import numpy as np

    s2 = np.sin(np.radians(lat_deg)) ** 2
    root = np.sqrt(1.0 - WGS84_E2 * s2)
    return WGS84_A_M * (1.0 - WGS84_E2) / root ** 3 + height_m, WGS84_A_M / root + height_m
