"""Earth constants and the Earth-rate components in the local NED frame."""

from __future__ import annotations

import math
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
        raise InputError(f"{name}: {lat_deg!r} must lie strictly between -90 and 90 degrees")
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
