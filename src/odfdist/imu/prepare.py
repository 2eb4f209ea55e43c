"""Preparing a log for the filters (:func:`prepare_alignment`): the coarse alignment over the first
``coarse_s``, the mechanization over the rest, the measurements and the model of the paper's
scenario in SI for this grade, with the coarse alignment's actual covariance as the prior."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.alignment import STATE_NAMES
from ..model.discretize import discretize
from ..model.earth import EARTH_RATE_RAD_S, Place
from ..model.scenario import Scenario, load_scenario
from ..model.sensors import SensorModel
from ..model.setup import AlignmentSetup
from .coarse import CoarseAlignment, coarse_align, euler_jacobian, inertial_coarse_align
from .grade import Grade
from .inspect import Inspection, StillChoice, inspect_log, refuse_level_only
from .log import ImuLog
from .options import ATTITUDE, SMALL_ANGLE_LIMIT_DEG, AlignmentOptions, coarse_samples
from .physics import LogWarning, check_roll, zupt_noise
from .strapdown import Mechanization, combine, mechanize, sample_increments


@dataclass
class Prepared:
    """A log reduced to what the filters need: coarse alignment, mechanization from its end,
    the measurements z (steps, 2) = mechanized (vE, uN) m/s, and the model (``setup``: natural
    and scaled systems, discrete model, scaled P0) of the SI alignment scenario; ``increments``:
    the fine part's step increments (phi, dv_b0) for a closed-loop mechanization; ``inspection``
    what the log said; ``zupt_sigma_m_s`` the zero-velocity measurement's 1 sigma used and its
    ``zupt_source``."""

    log: ImuLog
    options: AlignmentOptions
    coarse: CoarseAlignment
    coarse_sigma_deg: np.ndarray          # (3,) expected 1 sigma of the coarse roll, pitch, heading
    mechanization: Mechanization
    setup: AlignmentSetup
    z: np.ndarray
    increments: tuple[np.ndarray, np.ndarray]
    inspection: Inspection
    zupt_sigma_m_s: float
    zupt_source: str
    warnings: tuple[LogWarning, ...]
    still: "StillChoice | None" = None    # where the log moves: the still span it was cut to (still_part)

    @property
    def steps(self) -> int:
        return len(self.z)

    @property
    def start_s(self) -> float:
        """Log time of filter step 0 (the end of the coarse window)."""
        return float(self.log.time_s[0] + self.coarse.window_s)

    @property
    def place(self) -> Place:
        """Where the IMU stands (its gravity and Earth rate), as the inspection found it."""
        return self.inspection.place

    @property
    def lat_deg(self) -> float:
        return self.inspection.lat_deg

    @property
    def gravity_m_s2(self) -> float:
        return self.place.gravity_m_s2

    @property
    def grade(self) -> Grade:
        """The figures the filter uses (the log's ARW and VRW unless --noise grade)."""
        return self.inspection.grade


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
    phi0 = J_f (b_a + n_a) + J_w (b_g + n_g), nabla = (C b_a)_NE, eps = -(C b_g).  Where the coarse
    alignment measured its own noise covariance (the inertial method), that replaces the mean-noise
    terms.  The velocity error starts at 0 but for the disturbance (mechanization starts from rest);
    it is given the zero-velocity measurement's variance, so that P0 is regular (the federated
    filter inverts it).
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
    mean_noise = (np.zeros(6) if coarse.noise_cov is not None else
                  np.concatenate([np.full(3, grade.vrw_m_s_rt_s ** 2 / T), np.full(3, grade.arw_rad_rt_s ** 2 / T)]))
    variances = np.concatenate([np.full(3, grade.accel_bias_m_s2 ** 2), np.full(3, grade.gyro_bias_rad_s ** 2),
                                mean_noise])
    P0 = M @ np.diag(variances) @ M.T
    if coarse.noise_cov is not None:
        P0[np.ix_(ATTITUDE, ATTITUDE)] += coarse.noise_cov
    for state in ("uN", "vE"):
        P0[idx[state], idx[state]] = velocity_sigma_m_s ** 2
    return P0


def prepare_alignment(log: ImuLog, options: AlignmentOptions, inspection: Inspection | None = None,
                      planned_steps: int | None = None, still: StillChoice | None = None) -> Prepared:
    """Inspection, coarse alignment over the first ``coarse_s``, mechanization over the rest, and the model.

    planned_steps : the fine alignment's length in filter steps when the log is still arriving (a live
    stream: the model says so; the mechanization covers what has arrived, at most this many steps);
    None: as many as the log holds.  still : where the log was cut to a still span (inspect_still),
    what was cut."""
    per, n_coarse = coarse_samples(log, options)
    period = per * log.dt_s
    theta, dv, dt = sample_increments(log)
    inspection = inspection or inspect_log(log, options)
    refuse_level_only(inspection, log.source)
    grade, place = inspection.grade, inspection.place
    warnings = list(inspection.warnings)
    if inspection.coarse_method(options.coarse) == "inertial":
        n_coarse -= n_coarse % per
        phi_c, dv_c = combine(theta[:n_coarse], dv[:n_coarse], per)
        coarse = inertial_coarse_align(phi_c, dv_c, period, place, grade.arw_rad_rt_s * np.sqrt(period),
                                       grade.vrw_m_s_rt_s * np.sqrt(period), inspection.motion.rms_velocity_m_s)
    else:
        window = float(dt[:n_coarse].sum())
        f_mean = dv[:n_coarse].sum(axis=0) / window
        w_mean = theta[:n_coarse].sum(axis=0) / window
        coarse = coarse_align(f_mean, w_mean, window, n_coarse, place)
    check_roll(float(coarse.euler_deg[0]), warnings, log.axes)
    phi, dv_b0 = combine(theta[n_coarse:], dv[n_coarse:], per)
    if planned_steps is not None:
        phi, dv_b0 = phi[:planned_steps], dv_b0[:planned_steps]
    mech = mechanize(coarse.attitude, phi, dv_b0, period, place)
    steps = len(phi) if planned_steps is None else planned_steps
    # measurement k: the mechanized velocity at step k, in the model's measurement order (vE, uN)
    z = mech.velocity[:len(phi)][:, [1, 0]]
    if options.zupt_sigma_m_s is None and options.model_window == "coarse":
        # the velocity's disturbance measured on the coarse window, mechanized from the coarse attitude
        phi_w, dv_w = combine(theta[:n_coarse], dv[:n_coarse], per)
        z_w = mechanize(coarse.attitude, phi_w, dv_w, period, place).velocity[:len(phi_w)][:, [1, 0]]
        zupt = zupt_noise(z_w, period, grade.vrw_m_s_rt_s * np.sqrt(period))
        zupt_source = "coarse window (mechanized velocity)"
    elif options.zupt_sigma_m_s is None:
        zupt, zupt_source = zupt_noise(z, period, grade.vrw_m_s_rt_s * np.sqrt(period)), "log (mechanized velocity)"
    else:
        zupt, zupt_source = options.zupt_sigma_m_s, "given"
    P0 = initial_covariance(coarse, grade, zupt)
    E = euler_jacobian(coarse.attitude)
    coarse_sigma_deg = np.degrees(np.sqrt(np.diag(E @ P0[np.ix_(ATTITUDE, ATTITUDE)] @ E.T)))
    if coarse_sigma_deg[2] > SMALL_ANGLE_LIMIT_DEG:
        raise InputError(f"IMU log {log.source}: the coarse heading is known to {coarse_sigma_deg[2]:.3g} deg only, "
                         "outside the fine alignment's small-angle model: a longer `coarse_s`, or odfdist align "
                         "levels it with `heading_deg`")
    sigma0 = np.sqrt(np.diag(P0))
    nav_sigma = {s: float(max(sigma0[STATE_NAMES.index(s)], zupt)) for s in ("uN", "vE", "phiN", "phiE", "phiD")}
    scenario = alignment_scenario(grade, place.lat_deg, place.gravity_m_s2, 1.0 / period, zupt, nav_sigma)
    system = scenario.system()
    scaled = system.scaled()
    S = system.state_scale
    model = discretize(scaled.A, scaled.W, scaled.C, scaled.R, period)
    setup = AlignmentSetup(scenario, system, scaled, model, P0 / np.outer(S, S), 1.0 / period, steps)
    return Prepared(log, options, coarse, coarse_sigma_deg, mech, setup, z, (phi, dv_b0), inspection, zupt,
                    zupt_source, tuple(warnings), still)
