"""Strapdown navigation in the local navigation frame (NED) over WGS-84, for a vehicle that moves.

One filter interval T at a time, from the interval's combined increments (:func:`.strapdown.combine`:
the body's turn phi against inertial space and its velocity increment dv_b0, body at the interval's
start), with the transport rate of the vehicle's own motion (Groves, *Principles of GNSS, Inertial,
and Multisensor Integrated Navigation Systems*, 2nd ed., 2013, section 5.4; Titterton and Weston,
*Strapdown Inertial Navigation Technology*, 2nd ed., 2004, section 3.5):

    w_in = w_ie + w_en,   w_ie = Omega (cos L, 0, -sin L),   w_en = (v_E / (N + h), -v_N / (M + h), -v_E tan L / (N + h))
    C_nb(k+1) = exp(-[w_in x] T) C_nb(k) exp([phi x])
    v(k+1)    = v(k) + (I - 1/2 [w_in x] T) C_nb(k) dv_b0 + (g_n - (2 w_ie + w_en) x v(k)) T
    L, lambda, h  from the interval's mean velocity: dL = v_N T / (M + h), dlambda = v_E T / ((N + h) cos L), dh = -v_D T

with M, N the meridian and prime-vertical radii and g_n = (0, 0, normal gravity at L, h).  The
gyro and accelerometer bias estimates are taken off the increments (b T).  ``correct`` applies
the error-state filter's estimate (closed loop).  Units: rad, m, m/s, s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..model.earth import EARTH_RATE_RAD_S, normal_gravity_along, principal_radii_m
from .coarse import euler_deg


def skew(v: np.ndarray) -> np.ndarray:
    """[v x], (3, 3)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rotation_matrix(rotvec: np.ndarray) -> np.ndarray:
    """exp([r x]), (3, 3), by Rodrigues' formula (a loop's cheap scipy Rotation)."""
    angle = float(np.sqrt(rotvec @ rotvec))
    K = skew(rotvec)
    if angle < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + np.sin(angle) / angle * K + (1.0 - np.cos(angle)) / angle ** 2 * K @ K


@dataclass(frozen=True)
class Frame:
    """The navigation frame's rates at a position and velocity: w_ie, w_en (3,) rad/s NED; g_n (3,)
    m/s^2; M + h, N + h, m; the latitude's tangent."""

    w_ie: np.ndarray
    w_en: np.ndarray
    g_n: np.ndarray
    m_h: float
    n_h: float
    tan_lat: float

    @classmethod
    def at(cls, lat_rad: float, height_m: float, vel_ned: np.ndarray) -> "Frame":
        m_h, n_h = principal_radii_m(np.degrees(lat_rad), height_m)
        w_ie = EARTH_RATE_RAD_S * np.array([np.cos(lat_rad), 0.0, -np.sin(lat_rad)])
        w_en = np.array([vel_ned[1] / n_h, -vel_ned[0] / m_h, -vel_ned[1] * np.tan(lat_rad) / n_h])
        g_n = np.array([0.0, 0.0, float(normal_gravity_along(lat_rad, height_m))])
        return cls(w_ie, w_en, g_n, float(m_h), float(n_h), float(np.tan(lat_rad)))


class Navigator:
    """The module docstring's equations.  attitude: C_nb (3, 3), body to NED; velocity (3,) m/s NED;
    lat_rad, lon_rad, height_m; gyro_bias (3,) rad/s and accel_bias (3,) m/s^2: the estimates taken off."""

    def __init__(self, attitude: np.ndarray, velocity: np.ndarray, lat_rad: float, lon_rad: float,
                 height_m: float, period_s: float) -> None:
        self.attitude = np.array(attitude, dtype=float)
        self.velocity = np.array(velocity, dtype=float)
        self.lat_rad, self.lon_rad, self.height_m = float(lat_rad), float(lon_rad), float(height_m)
        self.period_s = float(period_s)
        self.gyro_bias = np.zeros(3)
        self.accel_bias = np.zeros(3)
        self.frame = Frame.at(self.lat_rad, self.height_m, self.velocity)

    def advance(self, phi: np.ndarray, dv_b0: np.ndarray) -> None:
        """One interval: the body's turn phi (3,) rad and velocity increment dv_b0 (3,) m/s, raw."""
        T = self.period_s
        fr = self.frame
        w_in = fr.w_ie + fr.w_en
        dv_n = self.attitude @ (dv_b0 - self.accel_bias * T)
        dv_n = dv_n - 0.5 * T * np.cross(w_in, dv_n)
        v0 = self.velocity
        v1 = v0 + dv_n + (fr.g_n - np.cross(2.0 * fr.w_ie + fr.w_en, v0)) * T
        self.attitude = rotation_matrix(-w_in * T) @ self.attitude @ rotation_matrix(phi - self.gyro_bias * T)
        v_mid = 0.5 * (v0 + v1)
        h_mid = self.height_m - 0.5 * v_mid[2] * T
        lat_mid = self.lat_rad + 0.5 * v_mid[0] * T / fr.m_h
        m_h, n_h = principal_radii_m(np.degrees(lat_mid), h_mid)   # at the interval's middle
        self.height_m -= v_mid[2] * T
        self.lat_rad += v_mid[0] * T / m_h
        self.lon_rad += v_mid[1] * T / (n_h * np.cos(lat_mid))
        self.velocity = v1
        self.frame = Frame.at(self.lat_rad, self.height_m, self.velocity)

    def correct(self, x: np.ndarray) -> None:
        """Apply an error-state estimate x (15,) (:mod:`.aided`'s order: attitude error psi, velocity,
        position N E D (m), gyro bias, accel bias errors, each estimate minus truth; C_true = exp([psi
        x]) C_nb) and so make it zero."""
        fr = self.frame
        self.attitude = rotation_matrix(x[0:3]) @ self.attitude
        self.velocity = self.velocity - x[3:6]
        self.lat_rad -= x[6] / fr.m_h
        self.lon_rad -= x[7] / (fr.n_h * np.cos(self.lat_rad))
        self.height_m += x[8]
        self.gyro_bias = self.gyro_bias - x[9:12]
        self.accel_bias = self.accel_bias - x[12:15]
        self.frame = Frame.at(self.lat_rad, self.height_m, self.velocity)

    def euler_deg(self) -> np.ndarray:
        """(3,) roll, pitch, heading in [0, 360), deg (:func:`.coarse.euler_deg`)."""
        return euler_deg(Rotation.from_matrix(self.attitude))
