"""The in-motion filter's error model: the continuous dynamics of the error states (:mod:`.states`)
at the navigation solutions, their discretization, and a GNSS fix as a measurement of them.

Dynamics (Groves, *Principles of GNSS, Inertial, and Multisensor Integrated Navigation
Systems*, 2nd ed., 2013, section 14.2.4, in the local navigation frame, with the attitude error in
the body's axes, th = C^T psi: Sola, "Quaternion kinematics for the error-state Kalman filter",
2017, section 5.3; the sensor model of :mod:`.states`, w_ib and f_b the corrected body rate and
specific force, C = C_nb):

    dth/dt  = -w_ib x th + C^T dw_in + db_g + diag(w_ib) ds_g - n_g
    ddv/dt  = C (f_b x th - db_a - diag(f_b) ds_a) - (2 w_ie + w_en) x dv - (2 dw_ie + dw_en) x v + dg + C n_a
    ddp/dt  = dv

with dw_en from dv (the transport rate's derivative), dw_ie from the latitude error dp_N / (M + h),
dg_D = 2 g / R dp_D; the biases random walks from their turn-on value (the grade's in-run walk),
and first-order Gauss-Markov processes besides where the grade gives a correlation time (d b/dt
= -b / tau + w, E[w w] = 2 sigma^2 / tau); the scale factors, the lever arm and the latency
constants.

A GNSS fix tagged t_tag, placed at the step t_e = t_tag - tau_d (tau_d the latency declared) and
carried by c = tau_d - tau^ (the latency estimated less the declared one) with the antenna's own
velocity v_a = v + C (w_ib x l) and acceleration a_a = a + C (w_ib x (w_ib x l)), measures the
antenna (lever arm l, body FRD):

    z_p = p_ins + C l + v_a c + a_a c^2 / 2 - p_gnss = dp + C [l x] th - v_a dtau + C dl + noise
    z_v = v_ins + C (w_ib x l) + a_a c - v_gnss    = dv + C [(w_ib x l) x] th + C [l x] (db_g + diag(w_ib) ds_g)
                                                      - a_a dtau + C [w_ib x] dl + noise

(dtau = tau^ - tau: a latency overestimated reads the INS too early).  The lever arm's error dl
is a consider state (:mod:`.states`): constant, in every fix through H (C on the position, C [w x]
on the velocity), never estimated; R is the receiver's own noise.  Arrays carry the
solutions on their first axis.
"""

from __future__ import annotations

import numpy as np

from ...model.earth import EARTH_RATE_RAD_S
from ..grade import Grade
from .navigation import SKEW_BASIS, Navigators, StepMotion, cross, skew
from .states import BA, BG, DL, DP, DV, POS, SA, SG, STATES, TAU, TH, VEL


def _flat(rows: slice | int, cols: slice | int) -> np.ndarray:
    """The flat indices of a block of a (STATES, STATES) matrix, row by row."""
    r = np.arange(STATES)[rows].reshape(-1)
    c = np.arange(STATES)[cols].reshape(-1)
    return (r[:, None] * STATES + c[None, :]).reshape(-1)


#: where error_model's pieces go in F, in the order it stacks them
_F_INDEX = np.concatenate([_flat(TH, TH), _flat(TH, BG)[[0, 4, 8]], _flat(TH, SG)[[0, 4, 8]], _flat(DV, TH),
                           _flat(DV, DV), _flat(DV, BA), _flat(DV, SA), _flat(TH, DV), _flat(TH, DP)[[0, 3, 6]],
                           _flat(DV, DP)[[0, 3, 6]], _flat(DV, DP)[[8]], _flat(DP, DV)[[0, 4, 8]]])


_DIAG = np.arange(STATES)
_EYE = np.eye(STATES)


def process_noise(grade: Grade) -> tuple[np.ndarray, np.ndarray]:
    """(Qc (STATES, STATES), the bias blocks' F diagonal (STATES,)): the module docstring's white
    noises, and -1 / tau on the Gauss-Markov biases' diagonal (0 for random constants)."""
    Qc = np.zeros((STATES, STATES))
    decay = np.zeros(STATES)
    Qc[TH, TH] = grade.arw_rad_rt_s ** 2 * np.eye(3)
    Qc[DV, DV] = grade.vrw_m_s_rt_s ** 2 * np.eye(3)
    Qc[BG, BG] = grade.gyro_bias_walk_rad_s_rt_s ** 2 * np.eye(3)     # the biases' in-run random walk
    Qc[BA, BA] = grade.accel_bias_walk_m_s2_rt_s ** 2 * np.eye(3)
    for block, sigma, tau in ((BG, grade.gyro_bias_rad_s, grade.gyro_bias_tau_s),
                              (BA, grade.accel_bias_m_s2, grade.accel_bias_tau_s)):
        if tau is not None:
            decay[block] = -1.0 / tau
            Qc[block, block] += 2.0 * sigma ** 2 / tau * np.eye(3)
    return Qc, decay


def error_model(nav: Navigators, motion: StepMotion, noise: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """F (N, STATES, STATES): the module docstring's continuous dynamics over a step at the navigation
    solutions (their attitude at the step's middle, ``motion``: the step's specific force and
    rates); noise: :func:`process_noise`'s."""
    fr = nav.frame
    n = nav.count
    C3 = nav.attitude if motion.mid_attitude is None else motion.mid_attitude   # over the step: its middle's
    C = C3.reshape(n, 9)
    Ct = np.swapaxes(C3, -1, -2)
    v = nav.velocity
    inv_n, inv_m = 1.0 / fr.n_h, 1.0 / fr.m_h
    d_en_dv = np.zeros((n, 3, 3))             # d w_en / d dv: three entries
    d_en_dv[:, 0, 1], d_en_dv[:, 1, 0], d_en_dv[:, 2, 1] = inv_n, -inv_m, -fr.tan_lat * inv_n
    omega = EARTH_RATE_RAD_S * inv_m
    ie = np.stack([-omega * np.sin(nav.lat_rad), -omega * fr.cos_lat], axis=1)   # d w_ie / d p_N: north, down
    V = skew(v)
    coriolis = V[:, :, 0] * ie[:, :1] + V[:, :, 2] * ie[:, 1:]
    dvdv = -skew(2.0 * fr.w_ie + fr.w_en) + V @ d_en_dv
    th_dp = Ct[:, :, 0] * ie[:, :1] + Ct[:, :, 2] * ie[:, 1:]          # C^T d w_ie / d p_N, (n, 3)
    pieces = [-(motion.w_ib @ SKEW_BASIS), np.ones((n, 3)), motion.w_ib, (C3 @ skew(motion.f_b)).reshape(n, 9),
              dvdv.reshape(n, 9), -C, -(C3 * motion.f_b[:, None, :]).reshape(n, 9), (Ct @ d_en_dv).reshape(n, 9),
              th_dp, 2.0 * coriolis, (2.0 * fr.g / np.sqrt(fr.m_h * fr.n_h))[:, None], np.ones((n, 3))]
    F = np.zeros((n, STATES * STATES))
    F[:, _F_INDEX] = np.concatenate(pieces, axis=1)
    F = F.reshape(n, STATES, STATES)
    decay = noise[1]
    if decay.any():
        F[:, _DIAG, _DIAG] += decay
    return F


#: [e_i x] for the three axes: (3, 3, 3)
_CROSS = np.array([np.cross(np.eye(3)[i], np.eye(3)) * -1.0 for i in range(3)])
#: sum_ij S_ij [e_i x] P [e_j x]^T as one product: (9, 81) on the outer product of P and S
_BILINEAR = np.einsum("iab,jdc->adbcij", _CROSS, _CROSS).reshape(9, 81)


def second_order_noise(nav: Navigators, motion: StepMotion, P: np.ndarray) -> np.ndarray:
    """(N, STATES, STATES): the second-order terms the linear model leaves out, as white noise
    (the truncated second-order filter's covariance of a bilinear term; Gelb, *Applied Optimal
    Estimation*, 1974, section 6.1).  The rates and the specific force the model is taken at are
    the estimates, off the truth by the sensor errors' own estimation errors e_g = db_g + diag(w)
    ds_g and e_a = db_a + diag(f) ds_a, so that the attitude error really moves as

        dth/dt = ... - e_g x th,     ddv/dt = ... - C (e_a x th),

    whose covariance rates E[(e x th)(e x th)^T] = sum_ij S_ij [e_i x] P_th [e_j x]^T (S the
    covariance of e, P_th the attitude error's) are added to the attitude's and the velocity's
    noise.  Without them a consumer IMU's gyro bias error (a degree a second) turns the attitude
    error's covariance in the filter and moves the roll that no straight drive shows into the pitch
    that it does: information the drive never gave."""
    n = len(P)
    P_th = P[:, TH, TH].reshape(n, 9, 1)
    w, f = motion.w_ib, motion.f_b
    S_g = P[:, BG, BG] + w[:, :, None] * P[:, SG, SG] * w[:, None, :]
    S_a = P[:, BA, BA] + f[:, :, None] * P[:, SA, SA] * f[:, None, :]
    Q_g = ((P_th * S_g.reshape(n, 1, 9)).reshape(n, 81) @ _BILINEAR.T).reshape(n, 3, 3)
    Q_a = ((P_th * S_a.reshape(n, 1, 9)).reshape(n, 81) @ _BILINEAR.T).reshape(n, 3, 3)
    C = nav.attitude
    out = np.zeros(P.shape)
    out[:, TH, TH] = Q_g
    out[:, DV, DV] = C @ Q_a @ np.swapaxes(C, -1, -2)
    return out


def discrete(F: np.ndarray, Qc: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Qd) of a continuous model over T seconds: Phi = I + F T + (F T)^2 / 2 + (F T)^3 / 6 (the
    third order: a gyro bias reaches the position through three integrations, g T^3 / 6 a step),
    Qd = Qc T + (F Qc + Qc F^T) T^2 / 2; F (..., n, n), Qc (n, n) or (..., n, n)."""
    FT = F * T
    FT2 = FT @ FT
    FQ = F @ Qc
    eye = _EYE if F.shape[-1] == STATES else np.eye(F.shape[-1])
    return eye + FT + 0.5 * FT2 + FT2 @ FT / 6.0, Qc * T + 0.5 * (FQ + np.swapaxes(FQ, -1, -2)) * T * T


def position_difference_m(nav: Navigators, lat_deg: float, lon_deg: float, height_m: float) -> np.ndarray:
    """(N, 3): each solution's position less the given one, north, east, down, m (at the solution's
    radii; the longitude difference wrapped across the 180 deg meridian)."""
    fr = nav.frame
    dlon = (nav.lon_rad - np.radians(lon_deg) + np.pi) % (2.0 * np.pi) - np.pi
    return np.column_stack([(nav.lat_rad - np.radians(lat_deg)) * fr.m_h, dlon * fr.n_h * fr.cos_lat,
                            -(nav.height_m - height_m)])


def fix_measurement(nav: Navigators, motion: StepMotion, fix: np.ndarray, declared_latency_s: float,
                    lever_prior_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(z (N, 6), H (N, 6, STATES), R (N, 6, 6)) of one GNSS fix (a row of imu.gnss.GnssLog.table:
    time, lat, lon, height, v_n, v_e, v_d, sigma_pos, sigma_vel) at the step just taken (the
    module docstring's measurement), the lever arm lever_prior_m (3,) given (its error dl a consider
    state, :mod:`.states`)."""
    n = nav.count
    C = nav.attitude
    lever = nav.lever_arm_m
    w = motion.w_ib
    Ww = (w @ SKEW_BASIS).reshape(n, 3, 3)                 # [w x]
    v = nav.velocity
    c = (declared_latency_s - nav.latency_s)[:, None]
    z = np.empty((n, 6))
    H = np.zeros((n, 6, STATES))
    H[:, _POS_DP, _POS_DP_COL] = 1.0
    H[:, _VEL_DV, _VEL_DV_COL] = 1.0
    arm_n = arm_v = arm_a = 0.0
    if lever.any():
        wl = (Ww @ lever[..., None])[..., 0]
        arm = C @ np.stack([lever, wl, (Ww @ wl[..., None])[..., 0]], axis=-1)   # C l, C (w x l), C (w x (w x l))
        arm_n, arm_v, arm_a = arm[..., 0], arm[..., 1], arm[..., 2]
    v_ant, a_ant = v + arm_v, motion.accel_n + arm_a      # the antenna's velocity and acceleration
    z[:, POS] = position_difference_m(nav, fix[1], fix[2], fix[3]) + arm_n + v_ant * c + 0.5 * a_ant * c * c
    z[:, VEL] = v_ant + a_ant * c - fix[4:7]
    H[:, POS, TAU] = -v_ant
    H[:, VEL, TAU] = -a_ant
    prior = np.asarray(lever_prior_m, dtype=float)
    if prior.any():
        CL = C @ skew(prior)
        H[:, POS, TH] = CL
        H[:, VEL, TH] = C @ skew(cross(w, prior))
        H[:, VEL, BG] = CL
        H[:, VEL, SG] = CL * w[:, None, :]
    H[:, POS, DL] = C
    H[:, VEL, DL] = C @ Ww
    R = np.zeros((n, 6, 6))
    R[:, _POS_DP, _POS_DP] = fix[7] ** 2
    R[:, _VEL_DV, _VEL_DV] = fix[8] ** 2
    return z, H, R


_POS_DP, _POS_DP_COL = np.arange(3), np.arange(DP.start, DP.stop)
_VEL_DV, _VEL_DV_COL = np.arange(3, 6), np.arange(DV.start, DV.stop)
