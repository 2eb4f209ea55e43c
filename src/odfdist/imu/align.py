"""Stationary alignment of a real IMU: coarse alignment, mechanization, and fine alignment by
the ODF, the full Kalman filter, the ordinary decomposed filter or the federated filter.

Fine alignment is *feed-forward*: the strapdown mechanization (:mod:`.strapdown`) runs
uncorrected from the coarse attitude, and its horizontal velocity is the measurement (the
vehicle stands still, so the mechanized velocity is the velocity error).  The filter
estimates the errors of the paper's model (eq. 2-1 and 2-2), in SI and in NED:

    x = (vE, phiN, epsN, nablaE, uN, phiE, phiD, epsD, epsE, nablaN)

with phi the attitude error (C_mechanized = (I - [phi x]) C_true), nabla the accelerometer
bias and eps the gyro error as the paper's model writes them (phi_dot = -w_ie x phi + eps:
eps is minus the gyro drift in NED, which is how it is reported), and white noise added
that a real IMU has and the paper's model does not: the angle random walk on phi and the
velocity random walk on (uN, vE).  The final attitude is the mechanized one corrected by the
estimated phi.  Feed-forward keeps the measurement stream independent of the filter (so the
distributed runtime can replay it) and is exact as long as the attitude errors stay small
angles, which a coarse alignment of a few degrees or less gives.

The filter's initial covariance is the coarse alignment's actual error covariance, jointly
with the biases (the coarse tilt error *is* the horizontal accelerometer bias over g, the
coarse heading error mostly the east gyro bias over Omega cos L): from the coarse
alignment's Jacobians and the grade (:mod:`.coarse`).  The 1 sigma reported is the actual
error covariance of the filter used (its gains applied to the true model,
:func:`odfdist.filters.discrete.actual_covariance`), never a decomposed filter's own.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ..decomposition.overlapping import decompose
from ..errors import InputError
from ..filters.discrete import (
    LinearGainFilter,
    federated_reset,
    fixed_gain_filter,
    kalman_filter,
    time_varying_odf,
)
from ..filters.gains import design_filters
from ..model.alignment import SENSOR_STATES, STATE_NAMES
from ..model.checks import check_number
from ..model.discretize import discretize
from ..model.earth import EARTH_RATE_RAD_S, check_latitude, normal_gravity
from ..model.scenario import Scenario, load_scenario
from ..model.sensors import SensorModel
from ..model.setup import AlignmentSetup
from .coarse import CoarseAlignment, coarse_align, euler_deg, euler_jacobian
from .grade import Grade
from .log import ImuLog
from .strapdown import (
    Mechanization,
    combine,
    mechanize,
    sample_increments,
    samples_per_step,
)

FILTERS = ("odf", "kalman", "ordinary", "federated")
GAINS = ("time-varying", "fixed")
DEG = np.pi / 180.0
DEG_H = DEG / 3600.0
UG = 9.80665e-6


@dataclass(frozen=True)
class AlignmentOptions:
    """lat_deg, lon_deg, height_m : the known place (geodetic, WGS-84); grade : the sensors'
    error figures; rate_hz : the filter's rate (the log's rate divided by a whole number);
    coarse_s : the coarse-alignment window, s (the fine alignment runs on the rest);
    zupt_sigma_m_s : 1 sigma of the zero-velocity measurement at each filter step (sway,
    vibration), m/s."""

    lat_deg: float
    lon_deg: float
    height_m: float
    grade: Grade
    rate_hz: float = 10.0
    coarse_s: float = 60.0
    zupt_sigma_m_s: float = 1e-3

    def __post_init__(self) -> None:
        check_latitude(self.lat_deg, "--lat-deg")
        check_number(self.lon_deg, "--lon-deg", minimum=-180, maximum=360)
        check_number(self.height_m, "--height-m", minimum=-500, maximum=20_000)
        check_number(self.rate_hz, "--rate-hz", minimum=0, strict=True)
        check_number(self.coarse_s, "--coarse-s", minimum=0, strict=True)
        check_number(self.zupt_sigma_m_s, "--zupt-sigma-m-s", minimum=0, strict=True)


@dataclass
class Prepared:
    """A log reduced to what the filters need: coarse alignment, mechanization from its end,
    the measurements z (steps, 2) = mechanized (vE, uN) m/s, and the model (``setup``: natural
    and scaled systems, discrete model, scaled P0) of the SI alignment scenario."""

    log: ImuLog
    options: AlignmentOptions
    coarse: CoarseAlignment
    coarse_sigma_deg: np.ndarray          # (3,) expected 1 sigma of the coarse roll, pitch, heading
    mechanization: Mechanization
    setup: AlignmentSetup
    z: np.ndarray
    gravity_m_s2: float

    @property
    def steps(self) -> int:
        return len(self.z)

    @property
    def start_s(self) -> float:
        """Log time of filter step 0 (the end of the coarse window)."""
        return float(self.log.time_s[0] + self.coarse.window_s)


def alignment_scenario(grade: Grade, lat_deg: float, gravity_m_s2: float, rate_hz: float,
                       zupt_sigma_m_s: float, nav_sigma: dict[str, float]) -> Scenario:
    """The paper's model in SI for this grade: biases as random constants or Gauss-Markov
    processes, ARW and VRW as white noise on the navigation states, the paper's decompositions."""
    def bias(sigma: float, tau: float | None) -> SensorModel:
        return SensorModel.random_constant(sigma) if tau is None else SensorModel.gauss_markov(sigma, tau)

    sensors = {s: bias(grade.accel_bias_m_s2, grade.accel_bias_tau_s) for s in ("nablaN", "nablaE")}
    sensors.update({s: bias(grade.gyro_bias_rad_s, grade.gyro_bias_tau_s) for s in ("epsN", "epsE", "epsD")})
    paper = load_scenario("paper")
    return Scenario(
        name=f"imu-{grade.name}", units="si", lat_deg=lat_deg, gravity=gravity_m_s2, sensors=sensors,
        measurement_noise_psd={"vE": zupt_sigma_m_s ** 2 / rate_hz, "uN": zupt_sigma_m_s ** 2 / rate_hz},
        initial_sigma=nav_sigma, decompositions=paper.decompositions,
        nav_noise_psd={"uN": grade.vrw_m_s_rt_s ** 2, "vE": grade.vrw_m_s_rt_s ** 2,
                       "phiN": grade.arw_rad_rt_s ** 2, "phiE": grade.arw_rad_rt_s ** 2,
                       "phiD": grade.arw_rad_rt_s ** 2},
        earth_rate_rad_s=EARTH_RATE_RAD_S)


def initial_covariance(coarse: CoarseAlignment, grade: Grade, velocity_sigma_m_s: float) -> np.ndarray:
    """(10, 10) covariance of the fine filter's initial error, natural units, STATE_NAMES order.

    x0 = M u with u = (accel bias b (3), gyro bias b (3), mean accel noise (3), mean gyro noise (3)):
    phi0 = J_f (b_a + n_a) + J_w (b_g + n_g), nabla = (C b_a)_NE, eps = -(C b_g).  The velocity
    error starts at 0 (mechanization starts from rest); it is given the zero-velocity
    measurement's variance, so that P0 is regular (the federated filter inverts it).
    """
    T = coarse.window_s
    C = coarse.attitude.as_matrix()
    idx = {s: i for i, s in enumerate(STATE_NAMES)}
    M = np.zeros((10, 12))
    for row, state in enumerate(("phiN", "phiE", "phiD")):
        M[idx[state], 0:3] = coarse.J_f[row]
        M[idx[state], 3:6] = coarse.J_w[row]
        M[idx[state], 6:9] = coarse.J_f[row]
        M[idx[state], 9:12] = coarse.J_w[row]
    M[idx["nablaN"], 0:3], M[idx["nablaE"], 0:3] = C[0], C[1]
    for row, state in enumerate(("epsN", "epsE", "epsD")):
        M[idx[state], 3:6] = -C[row]
    variances = np.concatenate([np.full(3, grade.accel_bias_m_s2 ** 2), np.full(3, grade.gyro_bias_rad_s ** 2),
                                np.full(3, grade.vrw_m_s_rt_s ** 2 / T), np.full(3, grade.arw_rad_rt_s ** 2 / T)])
    P0 = M @ np.diag(variances) @ M.T
    for state in ("uN", "vE"):
        P0[idx[state], idx[state]] = velocity_sigma_m_s ** 2
    return P0


def prepare_alignment(log: ImuLog, options: AlignmentOptions) -> Prepared:
    """Coarse alignment over the first ``coarse_s``, mechanization over the rest, and the model."""
    per = samples_per_step(log, options.rate_hz)
    period = per * log.dt_s
    theta, dv, dt = sample_increments(log)
    n_coarse = int(round(options.coarse_s / log.dt_s))
    if n_coarse < 2 or n_coarse > len(dt) - 10 * per:
        raise InputError(f"--coarse-s: {options.coarse_s:g} s leaves {max(0.0, log.duration_s - options.coarse_s):.3g} s "
                         f"of a {log.duration_s:.3g} s log for the fine alignment; it needs at least {10 * period:g} s "
                         "(10 filter steps) after the coarse window")
    window = float(dt[:n_coarse].sum())
    f_mean = dv[:n_coarse].sum(axis=0) / window
    w_mean = theta[:n_coarse].sum(axis=0) / window
    coarse = coarse_align(f_mean, w_mean, window, n_coarse, options.lat_deg, options.height_m)
    grade = options.grade
    phi, dv_b0 = combine(theta[n_coarse:], dv[n_coarse:], per)
    mech = mechanize(coarse.attitude, phi, dv_b0, period, options.lat_deg, options.height_m)
    gravity = normal_gravity(options.lat_deg, options.height_m)
    P0 = initial_covariance(coarse, grade, options.zupt_sigma_m_s)
    coarse_cov = P0[np.ix_([STATE_NAMES.index(s) for s in ("phiN", "phiE", "phiD")],
                           [STATE_NAMES.index(s) for s in ("phiN", "phiE", "phiD")])]
    E = euler_jacobian(coarse.attitude)
    coarse_sigma_deg = np.degrees(np.sqrt(np.diag(E @ coarse_cov @ E.T)))
    sigma0 = np.sqrt(np.diag(P0))
    nav_sigma = {s: float(max(sigma0[STATE_NAMES.index(s)], options.zupt_sigma_m_s))
                 for s in ("uN", "vE", "phiN", "phiE", "phiD")}
    scenario = alignment_scenario(grade, options.lat_deg, gravity, 1.0 / period, options.zupt_sigma_m_s, nav_sigma)
    system = scenario.system()
    scaled = system.scaled()
    S = system.state_scale
    model = discretize(scaled.A, scaled.W, scaled.C, scaled.R, period)
    steps = len(phi)
    setup = AlignmentSetup(scenario, system, scaled, model, P0 / np.outer(S, S), 1.0 / period, steps)
    # measurement k: the mechanized velocity at step k, in the model's measurement order (vE, uN)
    z = mech.velocity[:steps][:, [1, 0]]
    return Prepared(log, options, coarse, coarse_sigma_deg, mech, setup, z, gravity)


def build_filter(prepared: Prepared, name: str, gain: str) -> LinearGainFilter:
    """The named filter on the prepared model (scaled), with its exact actual error covariance."""
    if name not in FILTERS:
        raise InputError(f"--filter: {name!r} is not one of {list(FILTERS)}")
    if gain not in GAINS:
        raise InputError(f"--gain: {gain!r} is not one of {list(GAINS)}")
    setup = prepared.setup
    sc = setup.scenario
    if name == "kalman" and gain == "time-varying":
        return kalman_filter(setup.model, setup.P0, setup.steps, name="kalman")
    if name == "federated":
        if gain == "fixed":
            raise InputError("--gain: the federated filter has no fixed-gain form here; use --gain time-varying")
        groups = [[j] for j in range(setup.system.n_measurements)]
        return federated_reset(setup.model, setup.P0, groups, setup.steps, name="federated")
    decomposition = {"odf": "odf", "ordinary": "ordinary"}.get(name)
    if gain == "time-varying":
        dec = decompose(setup.scaled, sc.decomposition_states(decomposition))
        return time_varying_odf(dec, setup.model, setup.P0, setup.steps, name=name)
    random_constants = [s for s in SENSOR_STATES if sc.sensors[s].kind == "random-constant"]
    if random_constants:
        raise InputError(f"--gain fixed: the grade's biases {random_constants} are random constants, so the "
                         "steady-state ARE (eq. 3-12) has no stabilizing solution for them (the paper's claim 3); "
                         "give the grade gyro_bias_tau_s and accel_bias_tau_s, or use --gain time-varying")
    states = {} if name == "kalman" else {name: sc.decomposition_states(decomposition)}
    designs = design_filters(setup.system, states)
    K = designs["full" if name == "kalman" else name].K
    return fixed_gain_filter(name, setup.model, setup.to_scaled_gain(K), setup.P0, setup.steps)


@dataclass
class FilterRun:
    """x (steps + 1, 10) estimates and P (steps + 1, 10, 10) their actual error covariance, natural units."""

    name: str
    gain: str
    x: np.ndarray
    P: np.ndarray
    wall_s: float


def run_filter(prepared: Prepared, name: str, gain: str, progress=None) -> FilterRun:
    t0 = time.perf_counter()
    f = build_filter(prepared, name, gain)
    setup = prepared.setup
    S = setup.S
    z_scaled = prepared.z / setup.N
    xs = np.empty((setup.steps + 1, 10))
    state = f.init_state(1)
    xs[0] = state[0]
    every = max(1, setup.steps // 100)
    for k in range(setup.steps):
        state = f.step(k, state, z_scaled[k:k + 1])
        xs[k + 1] = state[0]
        if progress is not None and (k % every == 0 or k + 1 == setup.steps):
            progress(k + 1, setup.steps)
    P = f.predicted_cov * np.outer(S, S)[None]
    return FilterRun(name, gain, xs * S, P, time.perf_counter() - t0)


# ---------------------------------------------------------------- the answer
@dataclass
class Attitude:
    """roll, pitch, heading (deg, heading in [0, 360)) and their 1 sigma (deg)."""

    euler_deg: np.ndarray
    sigma_deg: np.ndarray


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


def attitude_from_estimate(prepared: Prepared, x: np.ndarray, P: np.ndarray, k: int) -> Attitude:
    """The attitude at step k from an estimate x (10,) and covariance P (10, 10), natural units."""
    idx = [STATE_NAMES.index(s) for s in ("phiN", "phiE", "phiD")]
    rotation = corrected_attitude(prepared.mechanization.attitude[k], x[idx])
    E = euler_jacobian(rotation)
    sigma = np.degrees(np.sqrt(np.clip(np.diag(E @ P[np.ix_(idx, idx)] @ E.T), 0, None)))
    return Attitude(euler_deg(rotation), sigma)


def biases(x: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(gyro drift NED (3,) deg/h, its 1 sigma, accel bias NE (2,) ug, its 1 sigma) from an estimate
    x (10,) and covariance P (10, 10), natural units.

    The bias states are constant in the mechanized navigation frame (they are C_mechanized times the
    body biases, and the mechanized frame stays put against the true one but for the attitude
    error), so they are turned into NED by the estimated attitude error: b_NED = exp([phi x]) b_mech
    (first order in the error of phi, which is a second-order term here).  The vertical accelerometer
    bias is no state (taken as 0 in the turn).
    """
    phi = x[[STATE_NAMES.index(s) for s in ("phiN", "phiE", "phiD")]]
    R = Rotation.from_rotvec(phi).as_matrix()
    eps = [STATE_NAMES.index(s) for s in ("epsN", "epsE", "epsD")]
    nab = [STATE_NAMES.index(s) for s in ("nablaN", "nablaE")]
    gyro = R @ -x[eps]
    gyro_cov = R @ P[np.ix_(eps, eps)] @ R.T
    A = R[:2, :2]
    accel = A @ x[nab]
    accel_cov = A @ P[np.ix_(nab, nab)] @ A.T
    return (gyro / DEG_H, np.sqrt(np.clip(np.diag(gyro_cov), 0, None)) / DEG_H,
            accel / UG, np.sqrt(np.clip(np.diag(accel_cov), 0, None)) / UG)


def summarize(prepared: Prepared, run: FilterRun, history_every: int = 1) -> AlignmentResult:
    """The final attitude and biases of a filter run, and their history every ``history_every`` steps."""
    n = prepared.steps
    keep = np.unique(np.r_[np.arange(0, n + 1, history_every), n])
    eulers, sigmas = np.empty((len(keep), 3)), np.empty((len(keep), 3))
    for i, k in enumerate(keep):
        a = attitude_from_estimate(prepared, run.x[k], run.P[k], k)
        eulers[i], sigmas[i] = a.euler_deg, a.sigma_deg
    final = attitude_from_estimate(prepared, run.x[n], run.P[n], n)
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
    g = prepared.options.grade
    return {"level": float(np.degrees(g.level_limit_rad(prepared.gravity_m_s2))),
            "heading": float(np.degrees(g.heading_limit_rad(prepared.options.lat_deg)))}


def angle_error_deg(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Estimate minus truth, wrapped to [-180, 180) deg."""
    return (np.asarray(estimate) - np.asarray(truth) + 180.0) % 360.0 - 180.0



# ---------------------------------------------------------------- report fields (align and the coordinator)
def estimate_fields(prepared: Prepared, x: np.ndarray, P: np.ndarray, k: int) -> dict:
    """The answer at step k from an estimate x (10,) and its actual covariance P (10, 10), natural
    units: roll/pitch/heading (deg) with 1 sigma, gyro drift NED (deg/h) and accel bias NE (ug)."""
    a = attitude_from_estimate(prepared, x, P, k)
    gyro, gyro_sd, accel, accel_sd = biases(x, P)
    return {"roll_deg": float(a.euler_deg[0]), "pitch_deg": float(a.euler_deg[1]),
            "heading_deg": float(a.euler_deg[2]),
            "sigma_deg": dict(zip(("roll", "pitch", "heading"), map(float, a.sigma_deg))),
            "gyro_drift_ned_deg_h": gyro.tolist(), "gyro_drift_sigma_deg_h": gyro_sd.tolist(),
            "accel_bias_ne_ug": accel.tolist(), "accel_bias_sigma_ug": accel_sd.tolist()}


def context_fields(prepared: Prepared) -> dict:
    """What the alignment was run on: the log, the place, the grade, the coarse alignment, the limits."""
    log, o, c = prepared.log, prepared.options, prepared.coarse.euler_deg
    return {"coarse": {"roll_deg": float(c[0]), "pitch_deg": float(c[1]), "heading_deg": float(c[2]),
                       "sigma_deg": dict(zip(("roll", "pitch", "heading"), map(float, prepared.coarse_sigma_deg))),
                       "window_s": prepared.coarse.window_s},
            "limits_deg": static_limits_deg(prepared), "gyrocompass": o.grade.can_gyrocompass(o.lat_deg),
            "samples": log.samples, "duration_s": log.duration_s, "log_rate_hz": 1 / log.dt_s, "format": log.format,
            "sensor_type": log.sensor_type, "source": log.source,
            "place": {"lat_deg": o.lat_deg, "lon_deg": o.lon_deg, "height_m": o.height_m},
            "grade": o.grade.name, "filter_steps": prepared.steps,
            "filter_rate_hz": 1 / prepared.mechanization.period_s, "alignment": "feed-forward"}


def truth_error_fields(prepared: Prepared, fields: dict) -> dict | None:
    """{roll, pitch, heading} error against the log's truth, deg, or None without truth."""
    t = prepared.log.truth
    if not t.has_attitude:
        return None
    err = angle_error_deg([fields["roll_deg"], fields["pitch_deg"], fields["heading_deg"]],
                          [t.roll_deg, t.pitch_deg, t.heading_deg])
    return dict(zip(("roll", "pitch", "heading"), map(float, err)))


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
