"""The gains of the in-motion filter: the Kalman filter's, or the ODF's over an overlapping
decomposition of the moving-base error model (paper, section 3: eqs. 3-10 to 3-14).

Both are a :class:`GainSource`: ``predict(F, Qc, T)`` once a step, ``gain(P, H, R)`` at a
measurement, returning the gain K (15, m) that the filter applies; the filter itself propagates
and updates the *actual* error covariance P of the estimate with that gain (Joseph form), so the
1 sigma it reports is the gain's actual one whichever source gave it.

**The decomposition** (:data:`SUBSYSTEMS`). The attitude subsystem holds the attitude error, the
gyro biases and the velocity error; the navigation subsystem the attitude error, the velocity
and position errors and the accelerometer biases: they overlap in the attitude and the velocity
errors, the states that couple everything else (the gyro biases drive the attitude, the attitude
drives the velocity through the specific force, the velocity drives the position and, through
the transport rate, the attitude).  A GNSS velocity measures the velocity error and, through the
lever arm, the attitude error: both subsystems use it; a position measures the position error
and, through the lever arm, the attitude error: the navigation subsystem uses it.  Which states
couple is the error model's structure, not its numbers: f_n, the rates and C_nb change every step
as the vehicle moves, the pattern does not, so one decomposition (the expansion T, the
contraction V, the measurement assignment U, all fixed by the partition) holds for the whole run,
and each subsystem's model at step k is the diagonal block of the step's model on its own
states (eq. 3-10: F_ii, Qc_ii, H_i, R_i), discretized as the full model is.  Each subsystem runs
its own Kalman recursion on its block; the contracted gain K_E = V blockdiag(K~_i) U (eq. 3-13)
is what the filter applies.  With the closed loop every update is fed back and the estimate
reset to zero, so the subsystems exchange no estimates: the ODF is its gain.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ..decomposition.overlapping import decompose
from ..model.system import LinearStochasticSystem

STATE_NAMES = tuple(f"{block}_{axis}" for block, axes in (("psi", "ned"), ("dv", "ned"), ("dp", "ned"),
                                                           ("bg", "xyz"), ("ba", "xyz")) for axis in axes)
MEASUREMENT_NAMES = ("p_n", "p_e", "p_d", "v_n", "v_e", "v_d")


def _names(*blocks: str) -> tuple[str, ...]:
    return tuple(n for n in STATE_NAMES if n.split("_")[0] in blocks)


SUBSYSTEMS = (_names("psi", "bg", "dv"), _names("psi", "dv", "dp", "ba"))


class GainSource(Protocol):
    """Where the in-motion filter's gain comes from."""

    name: str

    def predict(self, F: np.ndarray, Qc: np.ndarray, T: float) -> None: ...

    def gain(self, P: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray: ...


def discrete(F: np.ndarray, Qc: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Qd) of a continuous model over T, s, to second order: Phi = I + F T + (F T)^2 / 2,
    Qd = Qc T + (F Qc + Qc F^T) T^2 / 2 (the filter's own discretization, the same for every block)."""
    FT = F * T
    return np.eye(len(F)) + FT + 0.5 * FT @ FT, Qc * T + 0.5 * (F @ Qc + Qc @ F.T) * T * T


class KalmanGains:
    """The Kalman filter's gain: K = P H^T (H P H^T + R)^-1 from the actual covariance itself."""

    name = "kalman"

    def predict(self, F: np.ndarray, Qc: np.ndarray, T: float) -> None:
        pass

    def gain(self, P: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
        return np.linalg.solve(H @ P @ H.T + R, H @ P).T


class SubsystemRecursion:
    """One subsystem's own Kalman recursion on its block of the model (eq. 3-10): its covariance
    P~_i (n_i, n_i), predicted on its F_ii, Qc_ii and updated with its own gain on its H_i, R_i.
    The in-process ODF holds one per subsystem; a subsystem process of a distributed run
    (runtime.services.motionsubsystem) holds its own, the same code on the same floats."""

    def __init__(self, P: np.ndarray) -> None:
        self.P = np.array(P, dtype=float)

    def predict(self, F_i: np.ndarray, Qc_i: np.ndarray, T: float) -> None:
        """P~_i over one step of T, s: Phi_i P~_i Phi_i^T + Qd_i of the block's own discretization."""
        Phi_i, Qd_i = discrete(F_i, Qc_i, T)
        self.P = Phi_i @ self.P @ Phi_i.T + Qd_i

    def update(self, H_i: np.ndarray, R_i: np.ndarray) -> np.ndarray:
        """The subsystem's own gain K~_i (n_i, m_i) = P~_i H_i^T (H_i P~_i H_i^T + R_i)^-1, and P~_i
        updated with it (Joseph form)."""
        P = self.P
        K_i = np.linalg.solve(H_i @ P @ H_i.T + R_i, H_i @ P).T
        I_KH = np.eye(len(P)) - K_i @ H_i
        self.P = I_KH @ P @ I_KH.T + K_i @ R_i @ K_i.T
        return K_i


class OdfStructure:
    """The decomposition of the moving-base model (the module docstring's): ``dec`` the
    decomposition of its structure over ``subsystems``, ``states`` and ``measurements`` each
    subsystem's indices into the 15 states and the 6 GNSS measurements."""

    def __init__(self, subsystems=SUBSYSTEMS) -> None:
        n, m = len(STATE_NAMES), len(MEASUREMENT_NAMES)
        # the structure: every coupling the error model can have (F's pattern, any lever arm)
        pattern = np.zeros((n, n))
        blocks = {b: slice(3 * i, 3 * i + 3) for i, b in enumerate(("psi", "dv", "dp", "bg", "ba"))}
        for row, cols in (("psi", ("psi", "dv", "dp", "bg")), ("dv", ("psi", "dv", "dp", "ba")), ("dp", ("dv",)),
                          ("bg", ("bg",)), ("ba", ("ba",))):
            for col in cols:
                pattern[blocks[row], blocks[col]] = 1.0
        H = np.zeros((m, n))
        H[0:3, blocks["psi"]] = H[3:6, blocks["psi"]] = 1.0
        H[0:3, blocks["dp"]] = H[3:6, blocks["dv"]] = np.eye(3)
        structure = LinearStochasticSystem(pattern, np.eye(n), np.eye(n), H, np.eye(m), STATE_NAMES,
                                           MEASUREMENT_NAMES, STATE_NAMES)
        self.dec = decompose(structure, subsystems)
        self.states = [np.array(s.state_idx) for s in self.dec.subsystems]
        self.measurements = [np.array(s.measurement_idx) for s in self.dec.subsystems]

    def model_block(self, i: int, M: np.ndarray) -> np.ndarray:
        """Subsystem i's (0-based) diagonal block of a (15, 15) matrix (F_ii, Qc_ii, P_ii)."""
        return M[np.ix_(self.states[i], self.states[i])]

    def measurement_block(self, i: int, H: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Subsystem i's H_i (m_i, n_i) and R_i (m_i, m_i) of the fix's H (6, 15) and R (6, 6)."""
        meas = self.measurements[i]
        return H[np.ix_(meas, self.states[i])], R[np.ix_(meas, meas)]

    def contract(self, gains: list[np.ndarray]) -> np.ndarray:
        """K_E (15, 6) = V blockdiag(K~_i) U (eq. 3-13)."""
        return self.dec.contract_gain(gains)


class OdfGains:
    """The ODF's contracted gain over ``subsystems`` (state names; :data:`SUBSYSTEMS`, the module
    docstring's); P0 (15, 15) the initial covariance, whose diagonal blocks start each subsystem's own."""

    name = "odf"

    def __init__(self, P0: np.ndarray, subsystems=SUBSYSTEMS) -> None:
        self.structure = OdfStructure(subsystems)
        self.own = [SubsystemRecursion(self.structure.model_block(i, P0)) for i in range(len(self.structure.states))]

    def predict(self, F: np.ndarray, Qc: np.ndarray, T: float) -> None:
        """Each subsystem's own covariance over the step, on its block of the model (eq. 3-10)."""
        s = self.structure
        for i, own in enumerate(self.own):
            own.predict(s.model_block(i, F), s.model_block(i, Qc), T)

    def gain(self, P: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
        """K_E = V blockdiag(K~_i) U (eq. 3-13) of the subsystems' own gains on their blocks of H and R,
        each subsystem's covariance updated with its own (Joseph form); P, the actual one, unused."""
        s = self.structure
        return s.contract([own.update(*s.measurement_block(i, H, R)) for i, own in enumerate(self.own)])


def gain_source(name: str, P0: np.ndarray) -> GainSource:
    return OdfGains(P0) if name == "odf" else KalmanGains()
