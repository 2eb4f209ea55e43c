"""The command line's flags for the library's parameters.

The numerics and ``imu/`` name a parameter in their errors and warnings as a library caller
wrote it, in backquotes (```lat_deg```: 95 ...); the command line prints the flag that set it
instead (``--lat-deg: 95 ...``), through :func:`as_flags`, the one place that knows both names.
"""

from __future__ import annotations

import re
from typing import Any

#: parameter (as the library names it) -> the flag that sets it
FLAGS = {
    "axes": "--axes", "coarse": "--coarse", "coarse_s": "--coarse-s", "duration_s": "--duration-s",
    "end_s": "--end-s", "filter": "--filter", "fmt": "--format", "gain": "--gain", "grade": "--grade",
    "heading_deg": "--heading-deg", "heading_sigma_deg": "--heading-sigma-deg", "height_m": "--height-m",
    "lat_deg": "--lat-deg", "lever_arm_m": "--lever-arm-m", "lon_deg": "--lon-deg", "loop": "--loop",
    "model_window": "--model-window", "noise": "--noise", "out": "--out", "pitch_deg": "--pitch-deg",
    "rate_hz": "--rate-hz", "roll_deg": "--roll-deg", "seed": "--seed", "sensor_type": "--sensor-type",
    "start_s": "--start-s", "sway_deg": "--sway-deg", "sway_period_s": "--sway-period-s", "system": "--system",
    "topic": "--topic", "vibration_band_hz": "--vibration-band-hz", "vibration_m_s2": "--vibration-m-s2",
    "zupt_sigma_m_s": "--zupt-sigma-m-s", "gnss": "--gnss", "sigma_pos_m": "--gnss-sigma",
    "sigma_vel_m_s": "--gnss-sigma", "gnss_rate_hz": "--gnss-rate-hz", "latency_s": "--gnss-latency-s",
    "profile": "--drive", "segments": "--drive", "gnss_topics": "--gnss-topics",
    "gnss_clock_offset_s": "--gnss-clock-offset-s", "lever_arm_sigma_m": "--lever-arm-sigma-m",
    "latency_sigma_s": "--gnss-latency-sigma-s", "position_tau_s": "--gnss-noise-tau-s", "outages": "--gnss-outage",
}
_QUOTED = re.compile(r"`([a-z][a-z0-9_]*)`")


def as_flags(text: str) -> str:
    """``text`` with every backquoted parameter of :data:`FLAGS` written as its flag (others as
    they are)."""
    return _QUOTED.sub(lambda m: FLAGS.get(m.group(1), m.group(0)), text)


def report_as_flags(value: Any) -> Any:
    """A JSON report (dicts, lists, strings) with :func:`as_flags` applied to every string in it."""
    if isinstance(value, str):
        return as_flags(value)
    if isinstance(value, dict):
        return {k: report_as_flags(v) for k, v in value.items()}
    if isinstance(value, list):
        return [report_as_flags(v) for v in value]
    return value
