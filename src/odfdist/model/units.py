"""Length units of a scenario.

The paper works in feet; SI users work in metres.  Only lengths change between the
two: angles are in rad, gyro drifts in rad/s, times in s in both.
"""

from __future__ import annotations

import math

from ..errors import InputError

FT_TO_M = 0.3048
#: rad per degree; rad/s per deg/h; m/s^2 per micro-g (standard gravity's millionth)
DEG = math.pi / 180.0
DEG_H = DEG / 3600.0
UG = 9.80665e-6

#: unit system name -> metres per length unit
LENGTH_UNIT_M = {"ft": FT_TO_M, "si": 1.0}
LENGTH_UNIT_LABEL = {"ft": "ft", "si": "m"}


def check_units(units: str) -> str:
    if units not in LENGTH_UNIT_M:
        raise InputError(f"units: {units!r} is not one of {sorted(LENGTH_UNIT_M)}")
    return units


def length_factor(from_units: str, to_units: str) -> float:
    """Multiply a length (or velocity, acceleration) in ``from_units`` by this to get ``to_units``."""
    return LENGTH_UNIT_M[check_units(from_units)] / LENGTH_UNIT_M[check_units(to_units)]
