"""Strapdown mechanization at a known fixed position, at the filter's rate.

Samples become attitude and velocity increments with coning and sculling corrections (the
linear-rate model of python-ins' ``compute_increments_from_imu`` for rates; the
two-sample corrections for increments), and the increments of each filter interval
(``samples_per_step`` samples) are combined into one, to second order (the multi-sample
algorithm of Savage, *Strapdown Analytics*, 2000, ch. 7 and 19):

    phi   = sum theta_k + 1/2 sum alpha_(k-1) x theta_k,      alpha_k = sum_(j<=k) theta_j
    dv_b0 = sum (dv_k + alpha_(k-1) x dv_k)

Then, with the position fixed (the vehicle stands still, so the navigation frame turns
with the Earth only, omega_in = omega_ie):

    C_nb(k+1) = exp(-[omega_ie x] T) C_nb(k) exp([phi_k x])
    v(k+1)    = v(k) + (I - 1/2 [omega_ie x] T) C_nb(k) dv_b0,k + (g_n - 2 omega_ie x v(k)) T,  v_D = 0

with g_n = (0, 0, normal gravity) in NED.  Rotations are scipy ``Rotation`` objects (body
to NED).  Units: rad, m/s, s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError
from ..model.earth import Place
from .log import ImuLog


def sample_increments(log: ImuLog) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(theta (N-1, 3) rad, dv (N-1, 3) m/s, dt (N-1,) s): the corrected increments of each
    sample interval (t_(k-1), t_k], dv in the body frame at the interval's start."""
    gyro, accel = log.gyro, log.accel
    dt = np.diff(log.time_s)
    if log.sensor_type == "increment":
        d_theta, d_v = gyro[1:], accel[1:]
        coning = np.cross(gyro[:-1], gyro[1:]) / 12
        sculling = (np.cross(gyro[:-1], accel[1:]) + np.cross(accel[:-1], gyro[1:])) / 12
    else:
        a_g, b_g = gyro[:-1], gyro[1:] - gyro[:-1]
        a_a, b_a = accel[:-1], accel[1:] - accel[:-1]
        d_theta = (a_g + 0.5 * b_g) * dt[:, None]
        d_v = (a_a + 0.5 * b_a) * dt[:, None]
        coning = np.cross(a_g, b_g) * dt[:, None] ** 2 / 12
        sculling = (np.cross(a_g, b_a) + np.cross(a_a, b_g)) * dt[:, None] ** 2 / 12
    theta = d_theta + coning
    dv = d_v + sculling + 0.5 * np.cross(d_theta, d_v)
    return theta, dv, dt


def combine(theta: np.ndarray, dv: np.ndarray, per: int) -> tuple[np.ndarray, np.ndarray]:
    """Increments of consecutive groups of ``per`` samples as one each: (phi (M, 3), dv_b0 (M, 3))."""
    m = len(theta) // per
    th = theta[: m * per].reshape(m, per, 3)
    v = dv[: m * per].reshape(m, per, 3)
    alpha = np.cumsum(th, axis=1)
    before = np.concatenate([np.zeros((m, 1, 3)), alpha[:, :-1]], axis=1)   # alpha_(k-1)
    phi = alpha[:, -1] + 0.5 * np.cross(before, th).sum(axis=1)
    dv_b0 = (v + np.cross(before, v)).sum(axis=1)
    return phi, dv_b0


def chained_turns(turns: np.ndarray) -> np.ndarray:
    """(M + 1, 3, 3): the frame after each of M turns (M, 3, 3) applied in order from the identity,
    F_(k+1) = F_k turn_k (products of 3x3 matrices, which numpy chains ten times faster than
    Rotation objects)."""
    frames = np.empty((len(turns) + 1, 3, 3))
    frames[0] = np.eye(3)
    for k in range(len(turns)):
        frames[k + 1] = frames[k] @ turns[k]
    return frames


def detrended(series: np.ndarray) -> np.ndarray:
    """(..., n, d) series less each one's best straight line in its sample index (least squares)."""
    n = series.shape[-2]
    basis, _ = np.linalg.qr(np.column_stack([np.ones(n), np.arange(n, dtype=float)]))
    return series - basis @ (basis.T @ series)


def samples_per_step(log: ImuLog, rate_hz: float) -> int:
    """Samples per filter step; the filter period must be a whole number of sample intervals."""
    ratio = 1.0 / (rate_hz * log.dt_s)
    per = int(round(ratio))
    if per < 1 or abs(ratio - per) > 1e-6 * max(ratio, 1.0):
        raise InputError(f"`rate_hz`: {rate_hz:g} Hz is not the log's {1 / log.dt_s:g} Hz divided by a whole number")
    return per


@dataclass(frozen=True)
class Mechanization:
    """attitude[k] body -> NED and velocity[k] (M + 1, 3) m/s NED at the filter's steps k = 0 .. M,
    period_s apart, starting from the given attitude and v = 0."""

    attitude: Rotation
    velocity: np.ndarray
    period_s: float


class Strapdown:
    """The strapdown equations of the module docstring, one filter interval at a time.

    attitude : C_nb as a (3, 3) matrix; velocity : (3,) m/s NED.  The vertical velocity is held at 0:
    the height is known (the vehicle stands still), and an undamped vertical channel would feed the
    vertical accelerometer bias into the horizontal velocity through the Coriolis term, which the
    error model has no state for.  ``correct`` applies a closed-loop reset.
    """

    def __init__(self, start: Rotation, period_s: float, place: Place) -> None:
        self.attitude = start.as_matrix()
        self.velocity = np.zeros(3)
        self.period_s = period_s
        self.w_ie = place.earth_rate_ned_rad_s
        self.g_n = place.gravity_ned_m_s2
        self.earth_turn = Rotation.from_rotvec(-self.w_ie * period_s).as_matrix()

    def advance(self, body_turn: np.ndarray, dv_b0: np.ndarray) -> None:
        """One interval: the body's turn exp([phi x]) (3, 3) and the velocity increment dv_b0 (3,) m/s
        (body at the interval's start)."""
        T = self.period_s
        dv_n = self.attitude @ dv_b0
        dv_n = dv_n - 0.5 * T * np.cross(self.w_ie, dv_n)
        v = self.velocity + dv_n + (self.g_n - 2 * np.cross(self.w_ie, self.velocity)) * T
        v[2] = 0.0
        self.velocity = v
        self.attitude = self.earth_turn @ self.attitude @ body_turn

    def correct(self, phi_hat: np.ndarray, velocity_error_ne: np.ndarray) -> None:
        """Reset by an estimated attitude error phi (3,) rad (C_true = exp([phi x]) C) and north, east
        velocity error (2,) m/s."""
        self.attitude = Rotation.from_rotvec(phi_hat).as_matrix() @ self.attitude
        self.velocity = self.velocity - np.r_[velocity_error_ne, 0.0]


def mechanize(start: Rotation, phi: np.ndarray, dv_b0: np.ndarray, period_s: float, place: Place) -> Mechanization:
    """The strapdown equations of the module docstring over M intervals (feed-forward: no correction)."""
    m = len(phi)
    nav = Strapdown(start, period_s, place)
    turns = Rotation.from_rotvec(phi).as_matrix()
    attitudes = np.empty((m + 1, 3, 3))
    velocity = np.zeros((m + 1, 3))
    attitudes[0] = nav.attitude
    for k in range(m):
        nav.advance(turns[k], dv_b0[k])
        attitudes[k + 1] = nav.attitude
        velocity[k + 1] = nav.velocity
    return Mechanization(Rotation.from_matrix(attitudes), velocity, period_s)
