"""The coarse attitude in motion, and its error covariance by Monte Carlo over its actual window.

**The method** (the inertial-frame method with the GNSS velocity; Wu and Pan, "Velocity/position
integration formula", IEEE TAES 49(2), 2013).  With n0 and b0 the navigation and body frames at
the window's start frozen in inertial space, C_nb(t) = C_n0^n(t) C_b0^n0 C_b^b0(t), and the
velocity equation integrated from the window's start gives, for every step end t_k in the window,

    beta(t_k) = C_n^n0(t_k) v(t_k) - v(t_0) + int C_n^n0 (w_ie x v - g_n) ds  =  C_b0^n0 alpha(t_k),
    alpha(t_k) = sum C_b^b0 dv_b0,

C_b^b0 from the gyros, C_n^n0 from w_in along the GNSS track, v the GNSS velocity (less the lever
arm's C (w_ib x l)).  C_b0^n0 is the rotation that best maps the alphas onto the betas (Wahba's
problem, solved by the SVD of sum beta alpha^T; Markley, J. Astronaut. Sci. 36(3), 1988).  At
rest every beta is gravity's, so only roll and pitch are found; heading needs the velocity to
change: the window is the first WINDOW_S span over which the horizontal GNSS velocity changed
by DV_M_S.  Before it, heading is not claimed.

**Its error** is what the same computation gives on the window's data with the errors the model
allows put in, DRAWS times (a fixed seed: the same numbers every run): a turn-on bias and a scale
factor error per gyro and accelerometer axis from the grade, the angle and velocity random
walks on every step, white noise of each fix's sigma on the GNSS velocities, a latency error
and a lever arm error of their priors.  Each draw's attitude, as the rotation th from the
nominal one (C_draw = C exp([th x])), beside the error states it drew (:mod:`.states`' sign
convention: a draw is the correction that would make the data clean, so th is the nominal
answer's error if the draw were the truth), gives the second moments E[th th^T] and E[th x^T]: the attitude's
covariance and its correlation with the biases, scale factors, latency and initial velocity
error, which the fine filter starts from.  Nothing is linearized: a gyro bias turning gravity
inside the window, the trade between a short window's noise and a long one's drift, and a
heading error of tens of degrees all come out as they are.  FLOOR_DEG (the approximations of the
window's integrals) is added to the attitude's variance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...errors import InputError
from ..gnss import GnssLog
from ..grade import Grade
from .attitude import euler_sigma_deg
from .navigation import Frames, cross, rotation_matrix, rotation_vector
from .states import BA, BG, DL, DP, DV, SA, SG, STATES, TAU, TH

WINDOW_S = 10.0          # the coarse window's length, s
DV_M_S = 3.0             # ... over which the horizontal GNSS velocity must change this much, m/s
FLOOR_DEG = (0.2, 0.2, 0.5)   # roll, pitch, heading 1 sigma added for the method's own approximations, deg
DRAWS = 256              # Monte Carlo draws of the window's errors
SEED = 20130413          # their fixed seed


@dataclass(frozen=True)
class Priors:
    """The fine filter's prior on what the coarse window cannot see: the grade (bias, scale factor
    and noise figures), the latency declared and its 1 sigma (s), the lever arm given (body FRD,
    m) and its 1 sigma per axis (m)."""

    grade: Grade
    latency_s: float
    latency_sigma_s: float
    lever_arm_m: tuple[float, float, float]
    lever_arm_sigma_m: float


@dataclass(frozen=True)
class Grid:
    """Filter steps on the IMU's clock: time_s (K + 1,) their ends (time_s[0] the start); phi, dv
    (K, 3) each step's combined increments, rad and m/s, body at the step's start."""

    time_s: np.ndarray
    phi: np.ndarray
    dv: np.ndarray

    @property
    def steps(self) -> int:
        return len(self.phi)


@dataclass(frozen=True)
class Coarse:
    """The coarse solution at the window's end end_s (a step of the grid, index ``step``):
    attitude C_nb (3, 3); velocity (3,) m/s NED and position (lat_rad, lon_rad, height_m) of the
    IMU; covariance (STATES, STATES) the fine filter's initial one; sigma_deg (3,) roll, pitch,
    heading 1 sigma; start_s the window's start; dv_m_s its horizontal velocity change."""

    step: int
    attitude: np.ndarray
    velocity: np.ndarray
    position: tuple[float, float, float]
    covariance: np.ndarray
    sigma_deg: np.ndarray
    start_s: float
    end_s: float
    dv_m_s: float


def interpolation_weights(fix_time_s: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(index (K, 2), weight (K, 2)): each time in t as a linear interpolation of two fixes
    (clamped at the log's ends)."""
    hi = np.clip(np.searchsorted(fix_time_s, t, side="right"), 1, len(fix_time_s) - 1)
    lo = hi - 1
    span = fix_time_s[hi] - fix_time_s[lo]
    w_hi = np.clip((t - fix_time_s[lo]) / span, 0.0, 1.0)
    return np.column_stack([lo, hi]), np.column_stack([1.0 - w_hi, w_hi])


def gnss_at(gnss: GnssLog, t: np.ndarray, latency_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lat_rad, lon_rad, height_m) (K, 3) and velocity (K, 3) NED interpolated at times t (the tags
    less the latency), and the velocity's rate of change (K, 3), m/s^2, between the fixes."""
    fix_t = gnss.time_s - latency_s
    idx, w = interpolation_weights(fix_t, t)
    place = np.column_stack([np.radians(gnss.lat_deg), np.radians(gnss.lon_deg), gnss.height_m])
    at = lambda values: np.einsum("kj,kj...->k...", w, values[idx])   # noqa: E731
    v = at(gnss.vel_ned_m_s)
    dv = gnss.vel_ned_m_s[idx[:, 1]] - gnss.vel_ned_m_s[idx[:, 0]]
    accel = dv / (fix_t[idx[:, 1]] - fix_t[idx[:, 0]])[:, None]
    return at(place), v, accel


def find_window(grid: Grid, v: np.ndarray, fix_time_s: np.ndarray) -> tuple[int, int, float]:
    """(s, c, dv): the first window of WINDOW_S without a GNSS outage (imu.gnss.outages) whose
    horizontal velocity changes by DV_M_S, as grid steps s to c; InputError naming the largest
    change where there is none."""
    from ..gnss import outages

    t = grid.time_s
    end = np.searchsorted(t, t + WINDOW_S * (1.0 - 1e-9))
    ok = end < len(t)
    for start, stop in outages(fix_time_s):   # the velocity across an outage is the interpolation's, not the receiver's
        ok &= ~((t < stop) & (t[np.minimum(end, len(t) - 1)] > start))
    valid = np.flatnonzero(ok)
    if not len(valid):
        raise InputError(f"`gnss`: the logs overlap {t[-1] - t[0]:.1f} s, shorter than the coarse window "
                         f"({WINDOW_S:g} s)")
    change = np.linalg.norm(v[end[valid], :2] - v[valid, :2], axis=1)
    moved = np.flatnonzero(change >= DV_M_S)
    if not len(moved):
        raise InputError(f"`gnss`: the vehicle's horizontal velocity never changed by {DV_M_S:g} m/s within "
                         f"{WINDOW_S:g} s (at most {change.max():.2f} m/s): heading needs motion; standing still, "
                         "align without `gnss`")
    s = int(valid[moved[0]])
    return s, int(end[s]), float(change[moved[0]])


def _attitudes(phi: np.ndarray, dv: np.ndarray, v: np.ndarray, T: np.ndarray, frames: Frames
               ) -> tuple[np.ndarray, np.ndarray]:
    """(C_nb (D, 3, 3) at the window's end, C_nb (D, M + 1, 3, 3) at every step end) for D sets of the
    window's data: phi, dv (D, M, 3) the steps' increments, v (D, M + 1, 3) the IMU's velocity at
    the step ends, T (M,) the steps, s; frames at the M + 1 step ends (the track, shared)."""
    D, M = phi.shape[:2]
    w_in = frames.w_in
    C_n = np.empty((M + 1, 3, 3))       # C_n^n0 at each step end
    C_n[0] = np.eye(3)
    turns = rotation_matrix(w_in[:-1] * T[:, None])
    for k in range(M):
        C_n[k + 1] = C_n[k] @ turns[k]
    # int C_n^n0 (w_ie x v - g) by the trapezoid over each step
    inner = cross(frames.w_ie[None, :, :], v) - frames.g_n[None]
    integrand = np.einsum("kij,dkj->dki", C_n, inner)
    beta_int = np.cumsum(0.5 * T[None, :, None] * (integrand[:, :-1] + integrand[:, 1:]), axis=1)
    betas = np.einsum("kij,dkj->dki", C_n[1:], v[:, 1:]) - v[:, :1] + beta_int
    alphas = np.empty((D, M, 3))
    C_b = np.empty((D, M + 1, 3, 3))    # C_b^b0 at each step end
    C_b[:, 0] = np.eye(3)
    alpha = np.zeros((D, 3))
    body_turns = rotation_matrix(phi)
    for k in range(M):
        alpha = alpha + np.einsum("dij,dj->di", C_b[:, k], dv[:, k])
        alphas[:, k] = alpha
        C_b[:, k + 1] = C_b[:, k] @ body_turns[:, k]
    B = np.einsum("dki,dkj->dij", betas, alphas)
    U, _, Vt = np.linalg.svd(B)
    fix = np.ones((D, 3))
    fix[:, 2] = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    R = (U * fix[:, None, :]) @ Vt                       # C_b0^n0, mapping the alphas onto the betas
    history = np.swapaxes(C_n, -1, -2)[None] @ R[:, None] @ C_b
    return history[:, -1], history


def _orthonormal(draws: np.ndarray) -> np.ndarray:
    """Gaussian draws (D, k) made exactly uncorrelated with unit second moments (u^T u / D = I: the
    QR factor's columns): the independent priors the draws stand for then reach the covariance as
    they are, their diagonal exact and no sample correlation between them taken as information."""
    q, _ = np.linalg.qr(draws)
    return q * math.sqrt(draws.shape[0])


def coarse_in_motion(grid: Grid, gnss: GnssLog, priors: Priors) -> Coarse:
    """The module docstring's coarse alignment and its covariance over the first window in which the
    horizontal velocity changes by DV_M_S; InputError where there is none."""
    place, v_gnss, accel = gnss_at(gnss, grid.time_s, priors.latency_s)
    s, c, change = find_window(grid, v_gnss, gnss.time_s - priors.latency_s)
    M = c - s
    T = np.diff(grid.time_s[s:c + 1])
    frames = Frames.at(place[s:c + 1, 0], place[s:c + 1, 2], v_gnss[s:c + 1])
    phi, dv, v = grid.phi[s:c], grid.dv[s:c], v_gnss[s:c + 1]
    lever = np.asarray(priors.lever_arm_m, dtype=float)
    w_ib = phi / T[:, None]
    w_ends = np.vstack([w_ib[:1], 0.5 * (w_ib[1:] + w_ib[:-1]), w_ib[-1:]])   # the body rate at the step ends
    arm = lambda C, l: np.einsum("dkij,dkj->dki", C, cross(w_ends[None], l[:, None]))   # noqa: E731
    # the nominal answer: the lever arm's velocity needs the attitude it solves for, so twice
    _, history = _attitudes(phi[None], dv[None], v[None], T, frames)
    nominal, history = _attitudes(phi[None], dv[None], v[None] - arm(history, lever[None]), T, frames)
    nominal, history = nominal[0], history[0]
    grade = priors.grade
    rng = np.random.default_rng(SEED)
    D = DRAWS
    # the draws, each as the error state it stands for (the module docstring)
    u = _orthonormal(rng.standard_normal((D, 16)))
    bg, ba = u[:, 0:3] * grade.gyro_bias_rad_s, u[:, 3:6] * grade.accel_bias_m_s2
    sg, sa = u[:, 6:9] * grade.gyro_scale, u[:, 9:12] * grade.accel_scale
    tau, dl = u[:, 12] * priors.latency_sigma_s, u[:, 13:16] * priors.lever_arm_sigma_m
    arw = rng.standard_normal((D, M, 3)) * grade.arw_rad_rt_s * np.sqrt(T)[None, :, None]
    vrw = rng.standard_normal((D, M, 3)) * grade.vrw_m_s_rt_s * np.sqrt(T)[None, :, None]
    fix_t = gnss.time_s - priors.latency_s
    idx, w = interpolation_weights(fix_t, grid.time_s[s:c + 1])
    first, last = int(idx.min()), int(idx.max())
    e = rng.standard_normal((D, last - first + 1, 3)) * gnss.sigma_vel_m_s[first:last + 1, None]
    e_steps = np.einsum("kj,dkjx->dkx", w, e[:, idx - first])           # (D, M + 1, 3)
    sigma_pos = float(gnss.sigma_pos_m[min(last, gnss.fixes - 1)])
    e_pos = rng.standard_normal((D, 3)) * sigma_pos
    # the data made clean by each draw: the readings less the errors drawn, the GNSS velocity less its
    # noise, its latency's shift and the antenna's turn about the IMU (at the nominal attitudes)
    phi_d = phi[None] + bg[:, None] * T[None, :, None] + sg[:, None] * phi[None] - arw
    dv_d = dv[None] + ba[:, None] * T[None, :, None] + sa[:, None] * dv[None] - vrw
    C_hist = np.broadcast_to(history, (D,) + history.shape)
    v_d = v[None] - e_steps - accel[None, s:c + 1] * tau[:, None, None] - arm(C_hist, lever[None] - dl)
    drawn, _ = _attitudes(phi_d, dv_d, v_d, T, frames)
    C_end = nominal
    v_end = v[-1] - C_end @ cross(w_ends[-1], lever)
    x = np.zeros((D, STATES))
    x[:, TH] = rotation_vector(C_end.T @ drawn)
    x[:, BG], x[:, BA], x[:, SG], x[:, SA], x[:, TAU], x[:, DL] = bg, ba, sg, sa, tau, dl
    # the initial velocity's and position's errors: the GNSS noise at the window's end, the latency, the lever arm
    x[:, DV] = e_steps[:, -1] + accel[c] * tau[:, None] - cross(w_ends[-1], dl) @ C_end.T
    x[:, DP] = e_pos + np.outer(tau, v_end) - dl @ C_end.T
    P = x.T @ x / D
    P[TH, TH] += C_end.T @ np.diag(np.radians(FLOOR_DEG) ** 2) @ C_end     # roll, pitch, heading as N, E, D
    lat, lon, h = place[c]
    arm_n = C_end @ lever
    fr = Frames.at(np.array([lat]), np.array([h]), v_end[None])
    position = (float(lat - arm_n[0] / fr.m_h[0]), float(lon - arm_n[1] / (fr.n_h[0] * math.cos(lat))),
                float(h + arm_n[2]))
    sigma = euler_sigma_deg(C_end, C_end @ P[TH, TH] @ C_end.T)
    return Coarse(c, C_end, v_end, position, 0.5 * (P + P.T), sigma, float(grid.time_s[s]), float(grid.time_s[c]),
                  change)
