"""The IMU's samples at their own stamps, and the increments over any span of time.

Each sample interval (t_(j-1), t_j] is integrated with the linear-rate model of python-ins'
``compute_increments_from_imu`` (rates: the rate moves linearly from one sample to the next;
increments: each sample is its interval's integral, spread evenly over it), with the coning and
sculling corrections of the two samples:

    theta(s0, s1) = w_(j-1) (s1 - s0) + (w_j - w_(j-1)) (s1^2 - s0^2) / (2 dt_j)      (rates; s from t_(j-1))
    coning_j  = w_(j-1) x (w_j - w_(j-1)) dt_j^2 / 12,  sculling_j = (w_(j-1) x (f_j - f_(j-1)) + f_(j-1) x (w_j - w_(j-1))) dt_j^2 / 12

(spread over the interval in proportion to the part taken), and the parts of a span combined
into one increment to second order (Savage, *Strapdown Analytics*, 2000, ch. 7 and 19):

    phi   = sum theta_k + 1/2 sum alpha_(k-1) x theta_k,      alpha_k = sum_(i<=k) theta_i
    dv_b0 = sum (dv_k + alpha_(k-1) x dv_k),                  dv_k = dv_k' + sculling_k + theta_k x dv_k' / 2

So a filter step may start and end anywhere, a GNSS fix's epoch included, and the IMU's own
stamps (their jitter, their drift against a nominal rate) are what is integrated.  For spans
that are whole sample intervals these are python-ins' increments and
:func:`odfdist.imu.strapdown.combine`'s combination.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .navigation import cross

GAP_FACTOR = 5.0           # an interval this many times the median one is a gap
BRIDGE_MAX_S = 0.2         # ... bridged by the linear-rate model up to this long, s; a longer one ends the log there


@dataclass(frozen=True)
class Gap:
    """A gap in the IMU's stamps: from start_s to end_s (s), bridged or where the log was cut."""

    start_s: float
    end_s: float
    bridged: bool

    @property
    def length_s(self) -> float:
        return self.end_s - self.start_s


class Samples:
    """The IMU's samples as they arrive (body FRD; ``rate``: rad/s and m/s^2, ``increment``: rad
    and m/s over the interval before each sample), with :meth:`increments` over any span inside
    them.  Appending gives the numbers a whole log gives: each interval's terms depend on its two
    samples only."""

    def __init__(self, sensor_type: str) -> None:
        self.sensor_type = sensor_type
        self._t: list[np.ndarray] = []
        self._g: list[np.ndarray] = []
        self._a: list[np.ndarray] = []
        self.time_s = np.empty(0)
        self.gyro = np.empty((0, 3))
        self.accel = np.empty((0, 3))
        self._coning = np.empty((0, 3))      # per interval j (index j - 1): the two samples' terms
        self._sculling = np.empty((0, 3))

    @property
    def count(self) -> int:
        return len(self.time_s)

    @property
    def end_s(self) -> float:
        return float(self.time_s[-1]) if len(self.time_s) else -np.inf

    def add(self, time_s: np.ndarray, gyro: np.ndarray, accel: np.ndarray) -> None:
        """Samples after those held, in time order."""
        t = np.asarray(time_s, dtype=float).reshape(-1)
        if not len(t):
            return
        g = np.asarray(gyro, dtype=float).reshape(-1, 3)
        a = np.asarray(accel, dtype=float).reshape(-1, 3)
        first = len(self.time_s)
        self.time_s = np.concatenate([self.time_s, t])
        self.gyro = np.concatenate([self.gyro, g])
        self.accel = np.concatenate([self.accel, a])
        j = np.arange(max(first, 1), len(self.time_s))   # the new intervals (t_(j-1), t_j]
        if not len(j):
            return
        g0, g1, a0, a1 = self.gyro[j - 1], self.gyro[j], self.accel[j - 1], self.accel[j]
        if self.sensor_type == "increment":
            coning = cross(g0, g1) / 12.0
            sculling = (cross(g0, a1) + cross(a0, g1)) / 12.0
        else:
            dt2 = (self.time_s[j] - self.time_s[j - 1])[:, None] ** 2
            coning = cross(g0, g1 - g0) * dt2 / 12.0
            sculling = (cross(g0, a1 - a0) + cross(a0, g1 - g0)) * dt2 / 12.0
        self._coning = np.concatenate([self._coning, coning])
        self._sculling = np.concatenate([self._sculling, sculling])

    def increments(self, start_s: float, end_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(phi (3,) rad, dv_b0 (3,) m/s): the span [start_s, end_s], inside the samples' span,
        as one increment (the module docstring), body at start_s."""
        phi, dv = self.spans(np.array([start_s, end_s]))
        return phi[0], dv[0]

    def spans(self, bounds_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(phi (K, 3) rad, dv_b0 (K, 3) m/s): the K spans between consecutive times of bounds_s
        (K + 1,), increasing and inside the samples' span, each as one increment (the module
        docstring), body at its start.  Each span's numbers depend on its own samples only."""
        t = self.time_s
        bounds = np.asarray(bounds_s, dtype=float)
        first = np.clip(np.searchsorted(t, bounds[:-1], side="right"), 1, len(t) - 1)   # interval of each start
        last = np.clip(np.searchsorted(t, bounds[1:], side="left"), 1, len(t) - 1)      # ... and of each end
        width = int((last - first).max()) + 1
        j = first[:, None] + np.arange(width)[None, :]            # (K, L) the intervals of each span, padded
        inside = j <= last[:, None]
        j = np.minimum(j, last[:, None])
        lo = np.maximum(t[j - 1], bounds[:-1, None])
        hi = np.minimum(t[j], bounds[1:, None])
        dt = t[j] - t[j - 1]
        s0 = (lo - t[j - 1])[..., None]
        s1 = np.where(inside, hi - t[j - 1], lo - t[j - 1])[..., None]     # a pad: an empty part
        part = (s1 - s0) / dt[..., None]
        g0, g1, a0, a1 = self.gyro[j - 1], self.gyro[j], self.accel[j - 1], self.accel[j]
        if self.sensor_type == "increment":
            d_theta, d_v = g1 * part, a1 * part
        else:
            quad = (s1 * s1 - s0 * s0) / (2.0 * dt[..., None])
            d_theta = g0 * (s1 - s0) + (g1 - g0) * quad
            d_v = a0 * (s1 - s0) + (a1 - a0) * quad
        theta = d_theta + self._coning[j - 1] * part
        dv = d_v + self._sculling[j - 1] * part + 0.5 * cross(d_theta, d_v)
        alpha = np.cumsum(theta, axis=1)
        before = alpha - theta
        before[:, 0] = 0.0
        phi = alpha[:, -1] + 0.5 * cross(before, theta).sum(axis=1)
        dv_b0 = (dv + cross(before, dv)).sum(axis=1)
        return phi, dv_b0

    def gaps(self, factor: float = GAP_FACTOR) -> list[Gap]:
        """The intervals longer than ``factor`` times the median one (and than 20 ms), each bridged
        where at most BRIDGE_MAX_S."""
        dt = np.diff(self.time_s)
        if not len(dt):
            return []
        limit = max(factor * float(np.median(dt)), 0.02)
        return [Gap(float(self.time_s[i]), float(self.time_s[i + 1]), bool(dt[i] <= BRIDGE_MAX_S))
                for i in np.flatnonzero(dt > limit)]
