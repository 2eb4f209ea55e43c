"""The samples of an IMU log as every reader returns them (:class:`ImuLog`, body FRD) with their
truth where a simulator wrote one, and the body axes a log may be written in (FRD, FLU, RFU).
The readers (:mod:`.log`, :mod:`.rosbag`) sit above this module and never import each other's
internals through it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

AXES = ("frd", "flu", "rfu")
#: the body axes a log may be written in, as the FRD vector's components: v_frd = v[:, index] * sign
TO_FRD = {"frd": ((0, 1, 2), (1, 1, 1)), "flu": ((0, 1, 2), (1, -1, -1)), "rfu": ((1, 0, 2), (1, 1, -1))}


def to_frd(v: np.ndarray, axes: str) -> np.ndarray:
    """(N, 3) vectors in body axes ``axes`` (frd, flu: ROS REP-103, rfu: PSINS) -> forward-right-down."""
    index, sign = TO_FRD[axes]
    return v[:, list(index)] * np.array(sign, dtype=float)


def from_frd(v: np.ndarray, axes: str) -> np.ndarray:
    """The inverse of :func:`to_frd` (each map is its own inverse up to the index swap)."""
    index, sign = TO_FRD[axes]
    out = np.empty_like(v)
    out[:, list(index)] = v * np.array(sign, dtype=float)
    return out


@dataclass(frozen=True)
class Truth:
    """What a simulated log knows: attitude (deg; heading clockwise from north) and place."""

    roll_deg: float | None = None
    pitch_deg: float | None = None
    heading_deg: float | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    height_m: float | None = None

    @property
    def has_attitude(self) -> bool:
        return None not in (self.roll_deg, self.pitch_deg, self.heading_deg)


@dataclass(frozen=True)
class ImuLog:
    """time_s (N,) increasing; gyro, accel (N, 3) body FRD, rates (rad/s, m/s^2) or increments
    over the preceding interval (rad, m/s) per ``sensor_type``; source: where it came from; notes:
    what the reader had to assume (shown as warnings); frame: the axes it was read in, where the
    format carries them; declared_noise: the log's own noise figures (a ROS bag's covariance
    fields, :class:`.rosbag.DeclaredNoise`), None where it has none; topic: a bag's Imu topic the
    samples came from; axes: the body axes they were read in (frd, flu, rfu)."""

    time_s: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    sensor_type: str
    source: str
    format: str
    truth: Truth = Truth()
    notes: tuple[str, ...] = ()
    frame: str | None = None
    declared_noise: Any = None
    topic: str | None = None
    axes: str = "frd"     # the body axes the samples were read in, before they were turned into FRD
    epoch_ns: int | None = None   # a bag's: the stamp (ns) of time 0, the clock other topics are read on

    @property
    def dt_s(self) -> float:
        return float(np.median(np.diff(self.time_s)))

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def samples(self) -> int:
        return len(self.time_s)

    def rates(self) -> tuple[np.ndarray, np.ndarray]:
        """(gyro rad/s, accel m/s^2): increments divided by their interval."""
        if self.sensor_type == "rate":
            return self.gyro, self.accel
        return self.gyro / self.dt_s, self.accel / self.dt_s
