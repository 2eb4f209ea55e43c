"""The fine alignment (:func:`run_filter`): the ODF, the full Kalman filter, the ordinary decomposed
filter or the federated filter on the prepared measurements, feed-forward or closed loop, and
the attitude and biases from their estimates with the actual error covariance."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ..decomposition.overlapping import decompose
from ..errors import InputError
from ..filters.discrete import LinearGainFilter, federated_reset, fixed_gain_filter, kalman_filter, time_varying_odf
from ..filters.gains import design_filters
from ..model.alignment import SENSOR_STATES
from .coarse import euler_deg, euler_jacobian
from .options import ACCEL, ATTITUDE, DEG_H, FILTERS, GAINS, GYRO, LOOPS, UG, VELOCITY
from .prepare import Prepared
from .strapdown import Mechanization, Strapdown


def build_filter(prepared: Prepared, name: str, gain: str) -> LinearGainFilter:
    """The named filter on the prepared model (scaled), with its exact actual error covariance."""
    if name not in FILTERS:
        raise InputError(f"`filter`: {name!r} is not one of {list(FILTERS)}")
    if gain not in GAINS:
        raise InputError(f"`gain`: {gain!r} is not one of {list(GAINS)}")
    setup = prepared.setup
    sc = setup.scenario
    if name == "kalman" and gain == "time-varying":
        return kalman_filter(setup.model, setup.P0, setup.steps, name="kalman")
    if name == "federated":
        if gain == "fixed":
            raise InputError("`gain`: the federated filter has no fixed-gain form here; use `gain` time-varying")
        groups = [[j] for j in range(setup.system.n_measurements)]
        return federated_reset(setup.model, setup.P0, groups, setup.steps, name="federated")
    decomposition = {"odf": "odf", "ordinary": "ordinary"}.get(name)
    if gain == "time-varying":
        dec = decompose(setup.scaled, sc.decomposition_states(decomposition))
        return time_varying_odf(dec, setup.model, setup.P0, setup.steps, name=name)
    random_constants = [s for s in SENSOR_STATES if sc.sensors[s].kind == "random-constant"]
    if random_constants:
        raise InputError(f"`gain` fixed: the grade's biases {random_constants} are random constants, so the "
                         "steady-state ARE (eq. 3-12) has no stabilizing solution for them (the paper's claim 3); "
                         "give the grade gyro_bias_tau_s and accel_bias_tau_s, or use `gain` time-varying")
    states = {} if name == "kalman" else {name: sc.decomposition_states(decomposition)}
    designs = design_filters(setup.system, states)
    K = designs["full" if name == "kalman" else name].K
    return fixed_gain_filter(name, setup.model, setup.to_scaled_gain(K), setup.P0, setup.steps)


@dataclass
class FilterRun:
    """x (steps + 1, 10) estimates and P (steps + 1, 10, 10) their actual error covariance, natural units;
    nis (steps,) the normalized innovation squared of each step against that covariance (2 degrees of
    freedom: mean 2 for a consistent filter); mechanization and z: the run's own (closed loop), else None
    (the prepared feed-forward ones)."""

    name: str
    gain: str
    x: np.ndarray
    P: np.ndarray
    wall_s: float
    nis: np.ndarray
    loop: str = "feed-forward"
    mechanization: Mechanization | None = None


def run_filter(prepared: Prepared, name: str, gain: str, progress=None, loop: str | None = None) -> FilterRun:
    """Run the named filter over the prepared measurements (feed-forward), or (``loop`` "closed") with
    the estimated attitude and velocity errors reset into the mechanization every step.

    The reset moves the error and its estimate by the same amount, so the estimation error and its
    actual covariance are those of the feed-forward filter; what changes is that the mechanized
    attitude stays within the filter's 1 sigma of the truth, where the small-angle model holds."""
    loop = loop or prepared.options.loop
    if loop not in LOOPS:
        raise InputError(f"`loop`: {loop!r} is not one of {list(LOOPS)}")
    t0 = time.perf_counter()
    f = build_filter(prepared, name, gain)
    setup = prepared.setup
    S, N = setup.S, setup.N
    model = setup.model
    xs = np.empty((setup.steps + 1, 10))
    nis = np.empty(setup.steps)
    state = f.init_state(1)
    xs[0] = state[0]
    every = max(1, setup.steps // 100)
    closed = loop == "closed"
    if closed:
        phi, dv_b0 = prepared.increments
        nav = Strapdown(prepared.coarse.attitude, prepared.mechanization.period_s, prepared.place)
        turns = Rotation.from_rotvec(phi).as_matrix()
        attitudes = np.empty((setup.steps + 1, 3, 3))
        attitudes[0] = nav.attitude
    for k in range(setup.steps):
        z_k = (nav.velocity[[1, 0]] if closed else prepared.z[k]) / N
        nu = z_k - model.C @ state[0]                                    # innovation, scaled
        P_k = f.predicted_cov[k]
        nis[k] = nu @ np.linalg.solve(model.C @ P_k @ model.C.T + model.Rd, nu)
        state = f.step(k, state, z_k[None, :])
        if closed:
            nav.advance(turns[k], dv_b0[k])
            x = state[0] * S
            nav.correct(x[ATTITUDE], x[VELOCITY])
            # the bias states are the biases seen through the mechanized attitude: they turn with it
            turn = Rotation.from_rotvec(x[ATTITUDE]).as_matrix()
            x[GYRO] = turn @ x[GYRO]
            x[ACCEL] = (turn @ np.r_[x[ACCEL], 0.0])[:2]
            x[ATTITUDE + VELOCITY] = 0.0
            state = (x / S)[None, :]
            attitudes[k + 1] = nav.attitude
        xs[k + 1] = state[0]
        if progress is not None and (k % every == 0 or k + 1 == setup.steps):
            progress(k + 1, setup.steps)
    P = f.predicted_cov * np.outer(S, S)[None]
    mech = None
    if closed:
        mech = Mechanization(Rotation.from_matrix(attitudes), np.zeros((setup.steps + 1, 3)),
                             prepared.mechanization.period_s)
    return FilterRun(name, gain, xs * S, P, time.perf_counter() - t0, nis, loop, mech)


def nis_summary(run: FilterRun, period_s: float, window_s: float = 10.0) -> dict:
    """The innovations' consistency: mean NIS / 2 (1 when the filter's covariance is honest), the share of
    steps beyond the 95 % bound of chi-square(2) (5.99), and the mean NIS / 2 per ``window_s``."""
    n = max(1, int(round(window_s / period_s)))
    m = len(run.nis) // n
    windows = run.nis[: m * n].reshape(m, n).mean(axis=1) / 2 if m else np.array([])
    return {"mean_over_expected": float(run.nis.mean() / 2), "beyond_95_percent": float(np.mean(run.nis > 5.991)),
            "window_s": n * period_s, "windows": windows}


# ---------------------------------------------------------------- the answer
@dataclass
class Attitude:
    """roll, pitch, heading (deg, heading in [0, 360)) and their 1 sigma (deg)."""

    euler_deg: np.ndarray
    sigma_deg: np.ndarray
    rotation: Rotation | None = None      # C_nb, body FRD in NED
    phi_covariance: np.ndarray | None = None   # (3, 3) rad^2: the attitude error about the NED axes


@dataclass
class AlignmentResult:
    """The attitude with its actual 1 sigma, the biases, and their history, for one filter."""

    filter: str
    gain: str
    attitude: Attitude
    gyro_drift_ned_deg_h: np.ndarray          # (3,) and its 1 sigma
    gyro_drift_sigma_deg_h: np.ndarray
    accel_bias_ne_ug: np.ndarray              # (2,) and its 1 sigma
    accel_bias_sigma_ug: np.ndarray
    time_s: np.ndarray                        # (steps + 1,) log time of each filter step
    history_euler_deg: np.ndarray             # (steps + 1, 3)
    history_sigma_deg: np.ndarray             # (steps + 1, 3)
    history_gyro_deg_h: np.ndarray            # (steps + 1, 3)
    history_accel_ug: np.ndarray              # (steps + 1, 2)
    wall_s: float
    extra: dict = field(default_factory=dict)


def corrected_attitude(mechanized: Rotation, phi_hat: np.ndarray) -> Rotation:
    """C_true ~ (I + [phi x]) C_mechanized = exp([phi x]) C_mechanized."""
    return Rotation.from_rotvec(phi_hat) * mechanized


def attitude_from_estimate(prepared: Prepared, x: np.ndarray, P: np.ndarray, k: int,
                           mechanization: Mechanization | None = None) -> Attitude:
    """The attitude at step k from an estimate x (10,) and covariance P (10, 10), natural units, of the
    prepared mechanization (or a closed-loop run's own)."""
    return attitude_at((mechanization or prepared.mechanization).attitude[k], x, P)


def attitude_at(mechanized: Rotation, x: np.ndarray, P: np.ndarray) -> Attitude:
    """The attitude from the mechanized one C_nb and an estimate x (10,) with covariance P (10, 10),
    natural units: C = exp([phi x]) C_mechanized, its Euler angles and their 1 sigma."""
    rotation = corrected_attitude(mechanized, x[ATTITUDE])
    E = euler_jacobian(rotation)
    P_phi = P[np.ix_(ATTITUDE, ATTITUDE)]
    sigma = np.degrees(np.sqrt(np.clip(np.diag(E @ P_phi @ E.T), 0, None)))
    return Attitude(euler_deg(rotation), sigma, rotation, P_phi.copy())


def biases(x: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(gyro drift NED (3,) deg/h, its 1 sigma, accel bias NE (2,) ug, its 1 sigma) from an estimate
    x (10,) and covariance P (10, 10), natural units.

    The bias states are constant in the mechanized navigation frame (they are C_mechanized times the
    body biases, and the mechanized frame stays put against the true one but for the attitude
    error), so they are turned into NED by the estimated attitude error: b_NED = exp([phi x]) b_mech
    (first order in the error of phi, which is a second-order term here).  The vertical accelerometer
    bias is no state (taken as 0 in the turn).
    """
    phi = x[ATTITUDE]
    R = Rotation.from_rotvec(phi).as_matrix()
    gyro = R @ -x[GYRO]
    gyro_cov = R @ P[np.ix_(GYRO, GYRO)] @ R.T
    A = R[:2, :2]
    accel = A @ x[ACCEL]
    accel_cov = A @ P[np.ix_(ACCEL, ACCEL)] @ A.T
    return (gyro / DEG_H, np.sqrt(np.clip(np.diag(gyro_cov), 0, None)) / DEG_H,
            accel / UG, np.sqrt(np.clip(np.diag(accel_cov), 0, None)) / UG)


def summarize(prepared: Prepared, run: FilterRun, history_every: int = 1) -> AlignmentResult:
    """The final attitude and biases of a filter run, and their history every ``history_every`` steps."""
    n = prepared.steps
    keep = np.unique(np.r_[np.arange(0, n + 1, history_every), n])
    eulers, sigmas = np.empty((len(keep), 3)), np.empty((len(keep), 3))
    for i, k in enumerate(keep):
        a = attitude_from_estimate(prepared, run.x[k], run.P[k], k, run.mechanization)
        eulers[i], sigmas[i] = a.euler_deg, a.sigma_deg
    final = attitude_from_estimate(prepared, run.x[n], run.P[n], n, run.mechanization)
    gyro, gyro_sd, accel, accel_sd = biases(run.x[n], run.P[n])
    history = [biases(run.x[k], run.P[k]) for k in keep]
    period = prepared.mechanization.period_s
    return AlignmentResult(
        filter=run.name, gain=run.gain, attitude=final,
        gyro_drift_ned_deg_h=gyro, gyro_drift_sigma_deg_h=gyro_sd,
        accel_bias_ne_ug=accel, accel_bias_sigma_ug=accel_sd,
        time_s=prepared.start_s + keep * period, history_euler_deg=eulers, history_sigma_deg=sigmas,
        history_gyro_deg_h=np.array([h[0] for h in history]), history_accel_ug=np.array([h[2] for h in history]),
        wall_s=run.wall_s)


def static_limits_deg(prepared: Prepared) -> dict[str, float]:
    """What no stationary alignment can beat with this grade: level (accel bias / g) and
    heading (east gyro bias / (Omega cos L)), deg."""
    g = prepared.grade
    return {"level": float(np.degrees(g.level_limit_rad(prepared.gravity_m_s2))),
            "heading": float(np.degrees(g.heading_limit_rad(prepared.lat_deg)))}


def angle_error_deg(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Estimate minus truth, wrapped to [-180, 180) deg."""
    return (np.asarray(estimate) - np.asarray(truth) + 180.0) % 360.0 - 180.0


# ---------------------------------------------------------------- report fields (align and the coordinator)


def kalman_on(prepared: Prepared, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The full Kalman filter on measurements z (steps, 2) (vE, uN m/s): its final estimate (10,)
    and covariance (10, 10), natural units (a run's comparison on what it received)."""
    setup = prepared.setup
    f = kalman_filter(setup.model, setup.P0, len(z), name="kalman")
    state = f.init_state(1)
    z_scaled = z / setup.N
    for k in range(len(z)):
        state = f.step(k, state, z_scaled[k:k + 1])
    return state[0] * setup.S, f.predicted_cov[len(z)] * np.outer(setup.S, setup.S)


# ---------------------------------------------------------------- a sensor that can only level
