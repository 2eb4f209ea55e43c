"""Strapdown navigation in the local navigation frame (NED) over WGS-84, for a vehicle that moves:
N solutions stepped together (the hypotheses of :mod:`.bank`; one for a single filter).

One step of T seconds at a time, from the step's combined increments (:mod:`.timeline`: the
body's turn phi against inertial space and its velocity increment dv_b0, body at the step's
start), with the transport rate of the vehicle's own motion (Groves, *Principles of GNSS,
Inertial, and Multisensor Integrated Navigation Systems*, 2nd ed., 2013, section 5.4;
Titterton and Weston, *Strapdown Inertial Navigation Technology*, 2nd ed., 2004, section 3.5):

    phi_c = (phi - b_g T) / (1 + s_g),   dv_c = (dv_b0 - (phi - phi_c) x dv_b0 / 2 - b_a T) / (1 + s_a)   (per axis)
    w_in = w_ie + w_en,   w_ie = Omega (cos L, 0, -sin L),   w_en = (v_E / (N + h), -v_N / (M + h), -v_E tan L / (N + h))
    C_nb(k+1) = exp(-[w_in x] T) C_nb(k) exp([phi_c x])
    v(k+1)    = v(k) + (I - 1/2 [w_in x] T) C_nb(k) dv_c + (g_n - (2 w_ie + w_en) x v(k)) T
    L, lambda, h  from the step's mean velocity: dL = v_N T / (M + h), dlambda = v_E T / ((N + h) cos L), dh = -v_D T

with M, N the meridian and prime-vertical radii at the step's middle and g_n = (0, 0, normal
gravity at L, h).  The term (phi - phi_c) x dv_b0 / 2 takes off the velocity increment's share of
the turn the corrections remove (dv_b0 carries the body's turn inside the step as read, to
first order phi x dv / 2): without it a gyro bias error moves the velocity by (n - 1) / n of what
it does over n steps, the error model's continuous dynamics' n / n.  b and s are the bias and scale factor estimates (:mod:`.states`' sensor
model); ``correct`` applies the error-state filter's estimate (closed loop).  Units: rad, m,
m/s, s.  Arrays carry the solutions on their first axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...model.earth import (EARTH_RATE_RAD_S, WGS84_A_M, WGS84_E2, WGS84_F, WGS84_GAMMA_E, WGS84_K, WGS84_M,
                            normal_gravity_along, principal_radii_m)
from .states import BA, BG, DP, DV, SA, SG, STATES, TAU, TH


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of vectors (..., 3), broadcast (numpy's cross moves axes about: ten times slower on
    the small arrays a step has)."""
    shape = np.broadcast_shapes(a.shape, b.shape)
    if a.size == 3 and b.size == 3:       # one vector each: plain floats are faster than ufuncs
        a1, a2, a3 = a.ravel().tolist()
        b1, b2, b3 = b.ravel().tolist()
        return np.array([a2 * b3 - a3 * b2, a3 * b1 - a1 * b3, a1 * b2 - a2 * b1]).reshape(shape)
    a1, a2, a3 = a[..., 0], a[..., 1], a[..., 2]
    b1, b2, b3 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(shape)
    out[..., 0] = a2 * b3 - a3 * b2
    out[..., 1] = a3 * b1 - a1 * b3
    out[..., 2] = a1 * b2 - a2 * b1
    return out


#: [v x] = (v @ SKEW_BASIS) as a (3, 3): the cross product's matrix, one matrix product
SKEW_BASIS = np.array([[0, 0, 0, 0, 0, -1, 0, 1, 0], [0, 0, 1, 0, 0, 0, -1, 0, 0], [0, -1, 0, 1, 0, 0, 0, 0, 0]],
                      dtype=float)


def skew(v: np.ndarray) -> np.ndarray:
    """[v x] of vectors v (..., 3): (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    return (v @ SKEW_BASIS).reshape(v.shape[:-1] + (3, 3))


def rotation_matrix(rotvec: np.ndarray) -> np.ndarray:
    """exp([r x]) of rotation vectors r (..., 3), rad, by Rodrigues' formula: (..., 3, 3)."""
    r = np.asarray(rotvec, dtype=float)
    if r.size == 3:
        return _rotation_matrix_one(*r.ravel().tolist()).reshape(r.shape[:-1] + (3, 3))
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    angle2 = x * x + y * y + z * z
    small = angle2 < 1e-12
    safe = np.where(small, 1.0, np.sqrt(angle2))
    a = np.where(small, 1.0 - angle2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - angle2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    # I + a [r x] + b [r x]^2, [r x]^2 = r r^T - |r|^2 I
    out = np.empty(r.shape[:-1] + (3, 3))
    bxy, bxz, byz = b * x * y, b * x * z, b * y * z
    out[..., 0, 0] = 1.0 + b * (x * x - angle2)
    out[..., 1, 1] = 1.0 + b * (y * y - angle2)
    out[..., 2, 2] = 1.0 + b * (z * z - angle2)
    out[..., 0, 1], out[..., 1, 0] = bxy - a * z, bxy + a * z
    out[..., 0, 2], out[..., 2, 0] = bxz + a * y, bxz - a * y
    out[..., 1, 2], out[..., 2, 1] = byz - a * x, byz + a * x
    return out


def _rotation_matrix_one(x: float, y: float, z: float) -> np.ndarray:
    """rotation_matrix of one rotation vector, in plain floats."""
    angle2 = x * x + y * y + z * z
    if angle2 < 1e-12:
        a, b = 1.0 - angle2 / 6.0, 0.5 - angle2 / 24.0
    else:
        angle = math.sqrt(angle2)
        a, b = math.sin(angle) / angle, (1.0 - math.cos(angle)) / angle2
    bxy, bxz, byz = b * x * y, b * x * z, b * y * z
    return np.array([[1.0 + b * (x * x - angle2), bxy - a * z, bxz + a * y],
                     [bxy + a * z, 1.0 + b * (y * y - angle2), byz - a * x],
                     [bxz - a * y, byz + a * x, 1.0 + b * (z * z - angle2)]])


def rotation_vector(C: np.ndarray) -> np.ndarray:
    """The rotation vector r (..., 3), rad, of rotation matrices C (..., 3, 3): C = exp([r x])."""
    cos = np.clip((np.trace(C, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    w = np.stack([C[..., 2, 1] - C[..., 1, 2], C[..., 0, 2] - C[..., 2, 0], C[..., 1, 0] - C[..., 0, 1]], axis=-1)
    sin = np.sin(angle)
    scale = np.where(sin > 1e-6, angle / (2.0 * np.where(sin > 1e-6, sin, 1.0)), 0.5 + angle ** 2 / 12.0)
    r = w * scale[..., None]
    # near 180 deg: the axis from the symmetric part (w vanishes there)
    near_pi = angle > np.pi - 1e-3
    if np.any(near_pi):
        S = 0.5 * (C[near_pi] + np.swapaxes(C[near_pi], -1, -2)) - np.eye(3) * cos[near_pi][..., None, None]
        axis = S[np.arange(len(S)), np.argmax(np.diagonal(S, axis1=-2, axis2=-1), axis=-1)]
        axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
        sign = np.sign(np.sum(axis * w[near_pi], axis=-1))
        axis = axis * np.where(sign == 0, 1.0, sign)[..., None]
        r[near_pi] = axis * angle[near_pi][..., None]
    return r


def radii_m(lat_rad: np.ndarray, height_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M + h, N + h) (N,), m: model.earth.principal_radii_m at latitudes in rad (one: in plain floats)."""
    if lat_rad.size == 1:
        s2 = math.sin(float(lat_rad[0])) ** 2
        w = math.sqrt(1.0 - WGS84_E2 * s2)
        h = float(height_m[0])
        return np.array([WGS84_A_M * (1.0 - WGS84_E2) / (w * w * w) + h]), np.array([WGS84_A_M / w + h])
    return principal_radii_m(np.degrees(lat_rad), height_m)


@dataclass(frozen=True)
class Frames:
    """The navigation frame's rates at positions and velocities (first axis: the solutions or the
    times): w_ie, w_en (.., 3) rad/s NED; g (..,) m/s^2 (down); m_h, n_h (..,) M + h, N + h, m;
    tan_lat, cos_lat (..,)."""

    w_ie: np.ndarray
    w_en: np.ndarray
    g: np.ndarray
    m_h: np.ndarray
    n_h: np.ndarray
    tan_lat: np.ndarray
    cos_lat: np.ndarray

    @classmethod
    def at(cls, lat_rad, height_m, vel_ned) -> "Frames":
        lat = np.asarray(lat_rad, dtype=float)
        h = np.asarray(height_m, dtype=float)
        v = np.asarray(vel_ned, dtype=float)
        if lat.size == 1 and lat.ndim == 1:
            return cls._one(float(lat[0]), float(h[0]), v.reshape(3).tolist())
        m_h, n_h = principal_radii_m(np.degrees(lat), h)
        cos, sin = np.cos(lat), np.sin(lat)
        w_ie = EARTH_RATE_RAD_S * np.stack([cos, np.zeros_like(lat), -sin], axis=-1)
        w_en = np.stack([v[..., 1] / n_h, -v[..., 0] / m_h, -v[..., 1] * np.tan(lat) / n_h], axis=-1)
        return cls(w_ie, w_en, normal_gravity_along(lat, h), np.asarray(m_h, dtype=float),
                   np.asarray(n_h, dtype=float), np.tan(lat), cos)

    @classmethod
    def _one(cls, lat: float, h: float, v: list[float]) -> "Frames":
        """Frames.at of one solution, in plain floats (model.earth's formulas: the radii of
        principal_radii_m, the gravity of normal_gravity_along)."""
        sin, cos = math.sin(lat), math.cos(lat)
        s2 = sin * sin
        w = math.sqrt(1.0 - WGS84_E2 * s2)
        n_h = WGS84_A_M / w + h
        m_h = WGS84_A_M * (1.0 - WGS84_E2) / (w * w * w) + h
        gamma = WGS84_GAMMA_E * (1.0 + WGS84_K * s2) / w
        g = gamma * (1.0 - 2.0 / WGS84_A_M * (1.0 + WGS84_F + WGS84_M - 2.0 * WGS84_F * s2) * h
                     + 3.0 * h * h / WGS84_A_M ** 2)
        tan = sin / cos
        return cls(np.array([[EARTH_RATE_RAD_S * cos, 0.0, -EARTH_RATE_RAD_S * sin]]),
                   np.array([[v[1] / n_h, -v[0] / m_h, -v[1] * tan / n_h]]), np.array([g]), np.array([m_h]),
                   np.array([n_h]), np.array([tan]), np.array([cos]))

    @property
    def w_in(self) -> np.ndarray:
        return self.w_ie + self.w_en

    @property
    def g_n(self) -> np.ndarray:
        """(.., 3) gravity in NED, m/s^2."""
        g = np.asarray(self.g)
        return np.stack([np.zeros_like(g), np.zeros_like(g), g], axis=-1)


@dataclass(frozen=True)
class StepMotion:
    """What one step left for the error model: f_n (N, 3) the specific force in NED, m/s^2 (at the
    step's start attitude, the estimates taken off); f_b (N, 3) and w_ib (N, 3) the corrected
    specific force, m/s^2, and body rate, rad/s, in body axes; accel_n (N, 3) the step's mean
    acceleration in NED, m/s^2; T the step, s."""

    f_n: np.ndarray
    f_b: np.ndarray
    w_ib: np.ndarray
    accel_n: np.ndarray
    T: float
    raw_w: np.ndarray | None = None      # (3,) the step's mean rate and specific force as read, rad/s, m/s^2
    raw_f: np.ndarray | None = None
    mid_attitude: np.ndarray | None = None   # (N, 3, 3) C_nb at the step's middle: the model's over the step


class Navigators:
    """N navigation solutions (the module docstring's equations).  attitude: C_nb (N, 3, 3), body
    to NED; velocity (N, 3) m/s NED; lat_rad, lon_rad, height_m (N,); the sensor estimates taken
    off the readings, body FRD: gyro_bias (N, 3) rad/s, accel_bias (N, 3) m/s^2, gyro_scale and
    accel_scale (N, 3) dimensionless; lever_arm_m (N, 3) the GNSS antenna from the IMU, body
    FRD, m (given, not estimated); latency_s (N,) how late the GNSS tags are, s."""

    FIELDS = ("attitude", "velocity", "lat_rad", "lon_rad", "height_m", "gyro_bias", "accel_bias", "gyro_scale",
              "accel_scale", "lever_arm_m", "latency_s")

    def __init__(self, attitude, velocity, lat_rad, lon_rad, height_m, lever_arm_m, latency_s) -> None:
        self.attitude = np.array(attitude, dtype=float).reshape(-1, 3, 3)
        n = len(self.attitude)
        self.velocity = np.broadcast_to(np.asarray(velocity, dtype=float), (n, 3)).copy()
        self.lat_rad = np.broadcast_to(np.asarray(lat_rad, dtype=float), (n,)).copy()
        self.lon_rad = np.broadcast_to(np.asarray(lon_rad, dtype=float), (n,)).copy()
        self.height_m = np.broadcast_to(np.asarray(height_m, dtype=float), (n,)).copy()
        self.gyro_bias = np.zeros((n, 3))
        self.accel_bias = np.zeros((n, 3))
        self.gyro_scale = np.zeros((n, 3))
        self.accel_scale = np.zeros((n, 3))
        self.lever_arm_m = np.broadcast_to(np.asarray(lever_arm_m, dtype=float), (n, 3)).copy()
        self.latency_s = np.broadcast_to(np.asarray(latency_s, dtype=float), (n,)).copy()
        self.frame = Frames.at(self.lat_rad, self.height_m, self.velocity)

    @property
    def count(self) -> int:
        return len(self.attitude)

    def select(self, index) -> "Navigators":
        """The solutions ``index`` (an index array or a boolean mask), copied."""
        out = object.__new__(Navigators)
        for name in self.FIELDS:
            setattr(out, name, getattr(self, name)[index].copy())
        out.frame = Frames.at(out.lat_rad, out.height_m, out.velocity)
        return out

    @classmethod
    def stack(cls, parts: list["Navigators"]) -> "Navigators":
        out = object.__new__(Navigators)
        for name in cls.FIELDS:
            setattr(out, name, np.concatenate([getattr(p, name) for p in parts]))
        out.frame = Frames.at(out.lat_rad, out.height_m, out.velocity)
        return out

    def advance(self, phi: np.ndarray, dv_b0: np.ndarray, T: float) -> StepMotion:
        """One step of T seconds: the body's turn phi (3,) rad and velocity increment dv_b0 (3,) m/s,
        raw (the readings'); returns what the error model needs of it."""
        fr = self.frame
        phi_c = (phi[None, :] - self.gyro_bias * T) / (1.0 + self.gyro_scale)
        # the body's turn inside the step, which dv_b0 folds in from the readings, less the turn the
        # corrections take off (the rotation term's share, 1/2 dphi x dv, of the combined increment)
        turn_off = phi[None, :] - phi_c
        dv_c = (dv_b0[None, :] - 0.5 * cross(turn_off, dv_b0[None, :]) - self.accel_bias * T) / (1.0 + self.accel_scale)
        w_in = fr.w_in
        C0 = self.attitude
        dv_n = np.einsum("nij,nj->ni", C0, dv_c)
        f_n = dv_n / T
        dv_n = dv_n - 0.5 * T * cross(w_in, dv_n)
        v0 = self.velocity
        v1 = v0 + dv_n + (fr.g_n - cross(2.0 * fr.w_ie + fr.w_en, v0)) * T
        half = rotation_matrix(0.5 * phi_c)
        mid = rotation_matrix(-0.5 * w_in * T) @ C0 @ half
        self.attitude = rotation_matrix(-0.5 * w_in * T) @ mid @ half
        v_mid = 0.5 * (v0 + v1)
        h_mid = self.height_m - 0.5 * v_mid[:, 2] * T
        lat_mid = self.lat_rad + 0.5 * v_mid[:, 0] * T / fr.m_h
        m_h, n_h = radii_m(lat_mid, h_mid)   # at the step's middle
        self.height_m = self.height_m - v_mid[:, 2] * T
        self.lat_rad = self.lat_rad + v_mid[:, 0] * T / m_h
        self.lon_rad = self.lon_rad + v_mid[:, 1] * T / (n_h * np.cos(lat_mid))
        self.velocity = v1
        self.frame = Frames.at(self.lat_rad, self.height_m, self.velocity)
        return StepMotion(f_n, dv_c / T, phi_c / T, (v1 - v0) / T, T, phi / T, dv_b0 / T, mid)

    def correct(self, x: np.ndarray) -> None:
        """Apply error-state estimates x (N, STATES) (:mod:`.states`: each the estimate's error,
        C_true = C_nb exp([th x])) and so make them zero."""
        fr = self.frame
        self.attitude = self.attitude @ rotation_matrix(x[:, TH])
        self.velocity = self.velocity - x[:, DV]
        self.lat_rad = self.lat_rad - x[:, DP][:, 0] / fr.m_h
        self.lon_rad = self.lon_rad - x[:, DP][:, 1] / (fr.n_h * fr.cos_lat)
        self.height_m = self.height_m + x[:, DP][:, 2]
        self.gyro_bias = self.gyro_bias - x[:, BG]
        self.accel_bias = self.accel_bias - x[:, BA]
        self.gyro_scale = self.gyro_scale - x[:, SG]
        self.accel_scale = self.accel_scale - x[:, SA]
        self.latency_s = self.latency_s - x[:, TAU]
        self.frame = Frames.at(self.lat_rad, self.height_m, self.velocity)

    def difference(self, reference: int) -> np.ndarray:
        """(N, STATES): for each solution i, the error of solution ``reference`` were solution i the
        truth (:mod:`.states`' estimate-minus-truth convention): ``correct`` of row i turns the
        reference into solution i.  The attitude: C_i = C_ref exp([th x]); the position in metres at
        the reference's radii."""
        r = reference
        fr = self.frame
        out = np.zeros((self.count, STATES))
        out[:, TH] = rotation_vector(np.swapaxes(self.attitude[r], -1, -2)[None] @ self.attitude)
        out[:, DV] = self.velocity[r] - self.velocity
        dlon = (self.lon_rad[r] - self.lon_rad + np.pi) % (2.0 * np.pi) - np.pi
        out[:, DP] = np.column_stack([(self.lat_rad[r] - self.lat_rad) * fr.m_h[r],
                                      dlon * fr.n_h[r] * fr.cos_lat[r], self.height_m - self.height_m[r]])
        out[:, BG] = self.gyro_bias[r] - self.gyro_bias
        out[:, BA] = self.accel_bias[r] - self.accel_bias
        out[:, SG] = self.gyro_scale[r] - self.gyro_scale
        out[:, SA] = self.accel_scale[r] - self.accel_scale
        out[:, TAU] = self.latency_s[r] - self.latency_s
        return out
