"""The fine alignment in motion: the closed-loop error-state filter (:mod:`.errormodel`) on the
strapdown solutions (:mod:`.navigation`), as one filter or a bank of heading hypotheses
(:mod:`.bank`), stepped by the driver (:mod:`.driver`) one step and one fix at a time.

Each step propagates every hypothesis' solution and its *actual* error covariance,

    P(k+1) = Phi P(k) Phi^T + Qd,

and each fix updates it with the gain used (the Kalman filter's, or for a single filter the
:class:`.gains.GainSource` given: the ODF's),

    x = K z,   P = (I - K H) P (I - K H)^T + K R K^T     (Joseph form: the actual covariance for any gain),

the estimate x fed back into the solution.  The innovation z and its covariance S = H P H^T + R
are kept for the consistency checks (:mod:`.consistency`): its normalized square z^T S^-1 z
(NIS), and the position's and the velocity's apart.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from ..grade import Grade
from . import bank
from .attitude import euler_deg, euler_sigma_deg
from .errormodel import discrete, error_model, fix_measurement, process_noise, second_order_noise
from .gains import GainSource
from .navigation import Navigators, StepMotion, skew
from .states import CONSIDER, POS, STATES, TH, VEL


_EYE = np.eye(STATES)


@dataclass(frozen=True)
class SensorPoint:
    """Sensor errors to take the model's rates and specific force at (body FRD): gyro_bias (3,)
    rad/s, gyro_scale (3,), accel_bias (3,) m/s^2, accel_scale (3,): a first pass's final estimates,
    so that the model is not linearized on the estimates' own early errors (:mod:`.driver`)."""

    gyro_bias: np.ndarray
    gyro_scale: np.ndarray
    accel_bias: np.ndarray
    accel_scale: np.ndarray

    def motion(self, motion: StepMotion) -> StepMotion:
        """The step's motion with its body rate and specific force from the readings less these."""
        n = len(motion.w_ib)
        w = np.broadcast_to((motion.raw_w - self.gyro_bias) / (1.0 + self.gyro_scale), (n, 3))
        f = np.broadcast_to((motion.raw_f - self.accel_bias) / (1.0 + self.accel_scale), (n, 3))
        return replace(motion, w_ib=np.array(w), f_b=np.array(f))


@dataclass
class FixRecord:
    """One fix as the filter took it: time_s (its epoch on the IMU's clock), the NIS of all six
    measurements, of the position and of the velocity (each against its chi-square degrees of
    freedom: 6, 3, 3), the innovation z (6,) and its 1 sigma sqrt(diag S) (6,), the hypotheses
    alive before it, and C [w_ib x] (3, 3) at it (the velocity innovation of a lever arm error dl is
    C [w_ib x] dl)."""

    time_s: float
    nis: float
    nis_position: float
    nis_velocity: float
    innovation: np.ndarray
    sigma: np.ndarray
    components: int
    turn: np.ndarray       # C [w_ib x] (3, 3): how a lever arm error shows in the velocity innovation


@dataclass
class History:
    """What the filter did: at every step its time (s), the answer's attitude and its covariance (the
    bank's moments where hypotheses are alive), the hypotheses alive; at every fix its FixRecord;
    the fixes the single filter's gain source served."""

    def angles(self) -> tuple[np.ndarray, np.ndarray]:
        """(euler_deg, sigma_deg) (M, 3): roll, pitch, heading and their 1 sigma at every step."""
        C = np.array(self.attitude).reshape(-1, 3, 3)
        return euler_deg(C), euler_sigma_deg(C, np.array(self.attitude_cov).reshape(-1, 3, 3))

    time_s: list[float] = field(default_factory=list)
    attitude: list[np.ndarray] = field(default_factory=list)      # C_nb (3, 3) of the answer
    attitude_cov: list[np.ndarray] = field(default_factory=list)  # its psi covariance (3, 3)
    components: list[int] = field(default_factory=list)
    fixes: list[FixRecord] = field(default_factory=list)
    single_fixes: int = 0


class FineFilter:
    """The filter of the module docstring.  nav (N solutions) with P (N, STATES, STATES) and log
    weights; ``make_gains(P0)`` the single filter's gain source (made when the filter first is a
    single one, restarted each time it is one again)."""

    def __init__(self, nav: Navigators, P0: np.ndarray, grade: Grade, declared_latency_s: float,
                 make_gains: Callable[[np.ndarray], GainSource],
                 linearize_at: "SensorPoint | None" = None) -> None:
        self.grade, self.declared_latency_s, self.make_gains = grade, declared_latency_s, make_gains
        self.linearize_at = linearize_at
        self.noise = process_noise(grade)
        self.gains: GainSource | None = None
        self.motion: StepMotion | None = None
        self.history = History()
        self.lever_prior_m = nav.lever_arm_m[0].copy()
        self.nav, self.P, self.log_w = nav, P0[None].copy(), np.zeros(1)
        self._manage()

    @property
    def count(self) -> int:
        return self.nav.count

    def _manage(self) -> None:
        """Prune, merge, collapse to one, or split (the bank module's rules); a single filter's gain
        source (re)started where the bank came down to one."""
        was = self.count
        if was > 1:
            self.nav, self.P, self.log_w = bank.prune(self.nav, self.P, self.log_w)
            self.nav, self.P, self.log_w = bank.merge_neighbours(self.nav, self.P, self.log_w)
        if self.count == 1 and bank.heading_sigma_deg(self.nav, self.P)[0] > bank.SPLIT_DEG:
            self.nav, self.P, self.log_w = bank.split(self.nav, self.P[0])
        elif self.count > 1 and np.any(bank.heading_sigma_deg(self.nav, self.P) > bank.SPLIT_DEG):
            mean, cov, _ = bank.moments(self.nav, self.P, self.log_w)   # drifted apart: split the sum afresh
            self.nav, self.P, self.log_w = bank.split(mean, cov)
        if self.count == 1 and (was > 1 or self.gains is None):
            if self.gains is None:
                self.gains = self.make_gains(self.P[0])
            else:
                self.gains.restart(self.P[0])

    def propagate(self, phi: np.ndarray, dv_b0: np.ndarray, T: float) -> None:
        """One step of T s with the step's increments phi, dv_b0 (3,) (rad, m/s, body at its start)."""
        self.motion = self.nav.advance(phi, dv_b0, T)
        if self.linearize_at is not None:
            self.motion = self.linearize_at.motion(self.motion)
        F = error_model(self.nav, self.motion, self.noise)
        Qc = self.noise[0] + second_order_noise(self.nav, self.motion, self.P)
        Phi, Qd = discrete(F, Qc, T)
        self.P = Phi @ self.P @ np.swapaxes(Phi, -1, -2) + Qd     # the actual covariance, whichever gain
        if self.count == 1:
            self.gains.predict(F[0], Qc[0], T)

    def update(self, fix: np.ndarray) -> None:
        """One GNSS fix (a row of GnssLog.table) at the step just taken."""
        z, H, R = fix_measurement(self.nav, self.motion, fix, self.declared_latency_s, self.lever_prior_m)
        HP = H @ self.P
        S = HP @ np.swapaxes(H, -1, -2) + R
        S_inv = np.linalg.inv(S)
        nis = np.einsum("ni,nij,nj->n", z, S_inv, z)
        top = int(np.argmax(self.log_w))
        self._record(fix[0], z[top], S[top], float(nis[top]), self.nav.attitude[top] @ skew(self.motion.w_ib[top]))
        if self.count == 1:
            K = self.gains.gain(self.P[0], H[0], R[0])[None]
            self.history.single_fixes += 1
        else:
            K = np.swapaxes(S_inv @ HP, -1, -2)                  # P H^T S^-1
            K[:, CONSIDER, :] = 0.0                              # the consider states' rows (states.py)
            _, logdet = np.linalg.slogdet(S)
            self.log_w = bank.normalized(self.log_w - 0.5 * (nis + logdet))
        x = np.einsum("nij,nj->ni", K, z)
        I_KH = _EYE - K @ H
        P = I_KH @ self.P @ np.swapaxes(I_KH, -1, -2) + K @ R @ np.swapaxes(K, -1, -2)
        self.P = 0.5 * (P + np.swapaxes(P, -1, -2))
        self.nav.correct(x)
        self._manage()

    def _record(self, time_s: float, z: np.ndarray, S: np.ndarray, nis: float, turn: np.ndarray) -> None:
        parts = z.reshape(2, 3)
        marginal = np.linalg.solve(np.stack([S[POS, POS], S[VEL, VEL]]), parts[..., None])[..., 0]
        nis_p, nis_v = np.einsum("ki,ki->k", parts, marginal).tolist()
        self.history.fixes.append(FixRecord(float(time_s), nis, nis_p, nis_v, z.copy(), np.sqrt(np.diag(S)),
                                            self.count, turn))

    def estimate(self) -> bank.Estimate:
        """The answer now: the single filter's, or the hypotheses' moments."""
        if self.count == 1:
            return bank.Estimate(self.nav, self.P[0], 1, 1.0)
        mean, cov, _ = bank.moments(self.nav, self.P, self.log_w)
        return bank.Estimate(mean, cov, self.count, float(np.exp(self.log_w.max())))

    def record_step(self, time_s: float) -> None:
        """The answer's attitude and 1 sigma at this step, in the history."""
        est = self.estimate()
        h = self.history
        h.time_s.append(float(time_s))
        h.attitude.append(est.nav.attitude[0].copy())
        C = est.nav.attitude[0]
        h.attitude_cov.append(C @ est.P[TH, TH] @ C.T)      # as psi, in NED (imu.motion.attitude's)
        h.components.append(self.count)
