"""Argument checks shared by every layer; each error names the option or field and the value.

``name`` is what the user typed or wrote (``--duration-s``, ``grade.gyro_bias_deg_h``), so a
caller passes the name its user knows and no message is rewritten afterwards.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from ..errors import InputError


def check_number(value: Any, name: str, *, minimum: float | None = None, strict: bool = False,
                 maximum: float | None = None) -> float:
    """A finite real number, ``>= minimum`` (``> minimum`` when ``strict``) and ``<= maximum``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{name}: {value!r} is not a number")
    value = float(value)
    if not math.isfinite(value):
        raise InputError(f"{name}: {value!r} must be finite")
    if minimum is not None and (value < minimum or (strict and value == minimum)):
        raise InputError(f"{name}: {value:g} must be {'>' if strict else '>='} {minimum:g}")
    if maximum is not None and value > maximum:
        raise InputError(f"{name}: {value:g} must be <= {maximum:g}")
    return value


def check_int(value: Any, name: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """An integer in [minimum, maximum]."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"{name}: {value!r} is not an integer")
    if minimum is not None and value < minimum:
        raise InputError(f"{name}: {value} must be >= {minimum}")
    if maximum is not None and value > maximum:
        raise InputError(f"{name}: {value} must be <= {maximum}")
    return value


def run_steps(duration_s: float, rate_hz: float, *, duration_name: str = "duration_s",
              rate_name: str = "rate_hz") -> int:
    """The number of steps duration_s * rate_hz, which must be a whole number >= 1."""
    check_number(duration_s, duration_name, minimum=0, strict=True)
    check_number(rate_hz, rate_name, minimum=0, strict=True)
    steps = duration_s * rate_hz
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps) or round(steps) < 1:
        raise InputError(f"{duration_name} * {rate_name} = {duration_s:g} * {rate_hz:g} = {steps:g} "
                         "must be a whole number of steps >= 1")
    return int(round(steps))


def output_folder(path: str | os.PathLike, name: str) -> Path:
    """A folder to write into: created if needed; an existing file or an unwritable place is refused."""
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{name}: {str(path)!r} exists and is not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{name}: cannot create {str(path)!r}: {exc.strerror}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"{name}: {str(path)!r} is not writable")
    return folder
