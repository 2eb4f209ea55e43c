"""The gains of the in-motion filter: the Kalman filter's, or the ODF's over an overlapping
decomposition of the moving-base error model (paper, section 3: eqs. 3-10 to 3-14).

Both are a :class:`GainSource`: ``predict(F, Qc, T)`` once a step, ``gain(P, H, R)`` at a
measurement, returning the gain K (STATES, m) that the filter applies, and ``restart(P0)``
where a single filter starts again (after the heading hypotheses of :mod:`.bank` came down to
one); the filter itself propagates and updates the *actual* error covariance P of the estimate
with that gain (Joseph form), so the 1 sigma it reports is the gain's actual one whichever
source gave it.

**The decomposition** (:data:`SUBSYSTEMS`).  A subsystem filter can only estimate a bias through
the couplings it holds: the gyro biases and scale factors show in the attitude, and the
attitude in the velocity (through the specific force); the accelerometer biases and scale
factors show in the velocity.  So the *attitude and sensor* subsystem holds the attitude error,
the velocity error, every sensor error (gyro and accelerometer biases and scale factors) and the
latency: the whole chain by which a velocity fix reveals each of them.  The *navigation*
subsystem holds the attitude and velocity errors, the position error, the biases and the
latency: the states a position fix reveals, with the velocity, through which the position's
information on the attitude passes, and the biases, without which the attitude it holds would
drift in its own model with nothing to explain it.  They overlap in the attitude, the velocity,
the biases and the latency; a velocity fix goes to both, a position fix to the navigation
subsystem (the assignment by each fix's primary dependence: velocity on dv and, through the
lever arm, th; position on dp and th).  A subsystem drops the couplings outside its states (the
scale factors' in the dynamics for the navigation subsystem, the position's weak terms in the
dynamics for the first): that is the decomposition's approximation, and it costs optimality
only, since the covariance reported is the actual one.

Which states couple is the error model's structure, not its numbers: the pattern is fixed, so
one decomposition (the expansion T, the contraction V, the measurement assignment U) holds for
the whole run, and each subsystem's model at step k is the diagonal block of the step's model on
its own states (eq. 3-10: F_ii, Qc_ii, H_i, R_i), discretized as the full model is.  Each
subsystem runs its own Kalman recursion on its block; the contracted gain K_E = V blockdiag(K~_i)
U (eq. 3-13) is what the filter applies.  With the closed loop every update is fed back and the
estimate reset to zero, so the subsystems exchange no estimates: the ODF is its gain.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ...decomposition.overlapping import decompose
from ...model.system import LinearStochasticSystem
from .errormodel import discrete
from .states import CONSIDER, MEASUREMENT_NAMES, STATE_NAMES, block_names, consider_mask

SUBSYSTEMS = (block_names("th", "dv", "bg", "ba", "sg", "sa", "tau", "dl"),
              block_names("th", "dv", "dp", "bg", "ba", "tau", "dl"))


class GainSource(Protocol):
    """Where the in-motion filter's gain comes from."""

    name: str

    def predict(self, F: np.ndarray, Qc: np.ndarray, T: float) -> None: ...

    def gain(self, P: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray: ...

    def restart(self, P0: np.ndarray) -> None: ...


class KalmanGains:
    """The Kalman filter's gain: K = P H^T (H P H^T + R)^-1 from the actual covariance itself."""

    name = "kalman"

    def predict(self, F: np.ndarray, Qc: np.ndarray, T: float) -> None:
        pass

    def gain(self, P: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
        K = np.linalg.solve(H @ P @ H.T + R, H @ P).T
        K[CONSIDER, :] = 0.0        # Schmidt's: the consider states' rows zero, the others the Kalman gain's
        return K

    def restart(self, P0: np.ndarray) -> None:
        pass


class SubsystemRecursion:
    """One subsystem's own Kalman recursion on its block of the model (eq. 3-10): its covariance
    P~_i (n_i, n_i), predicted on its F_ii, Qc_ii and updated with its own gain on its H_i, R_i.
    The in-process ODF holds one per subsystem; a subsystem process of a distributed run
    (runtime.services.motionsubsystem) holds its own, the same code on the same floats."""

    def __init__(self, P: np.ndarray, consider: np.ndarray | None = None) -> None:
        self.P = np.array(P, dtype=float)
        self.consider = np.zeros(len(self.P), dtype=bool) if consider is None else np.asarray(consider, dtype=bool)

    def predict(self, F_i: np.ndarray, Qc_i: np.ndarray, T: float) -> None:
        """P~_i over one step of T, s: Phi_i P~_i Phi_i^T + Qd_i of the block's own discretization."""
        Phi_i, Qd_i = discrete(F_i, Qc_i, T)
        self.P = Phi_i @ self.P @ Phi_i.T + Qd_i

    def update(self, H_i: np.ndarray, R_i: np.ndarray) -> np.ndarray:
        """The subsystem's own gain K~_i (n_i, m_i) = P~_i H_i^T (H_i P~_i H_i^T + R_i)^-1, its consider
        states' rows zero (Schmidt's), and P~_i updated with it (Joseph form)."""
        P = self.P
        K_i = np.linalg.solve(H_i @ P @ H_i.T + R_i, H_i @ P).T
        K_i[self.consider] = 0.0
        I_KH = np.eye(len(P)) - K_i @ H_i
        self.P = I_KH @ P @ I_KH.T + K_i @ R_i @ K_i.T
        return K_i


def structure_system() -> LinearStochasticSystem:
    """The moving-base model's structure: which error states drive which (F's pattern) and what
    each GNSS fix depends on primarily (the module docstring)."""
    n, m = len(STATE_NAMES), len(MEASUREMENT_NAMES)
    index = {name: i for i, name in enumerate(STATE_NAMES)}
    cols = lambda *blocks: [index[s] for s in block_names(*blocks)]   # noqa: E731
    pattern = np.zeros((n, n))
    for row, drivers in (("th", ("th", "dv", "dp", "bg", "sg")), ("dv", ("th", "dv", "dp", "ba", "sa")),
                         ("dp", ("dv",)), ("bg", ("bg",)), ("ba", ("ba",))):
        pattern[np.ix_(cols(row), cols(*drivers))] = 1.0
    H = np.zeros((m, n))
    H[np.ix_(range(3), cols("th", "dp", "tau", "dl"))] = 1.0
    H[np.ix_(range(3, 6), cols("th", "dv", "bg", "tau", "dl"))] = 1.0   # not sg: its lever-arm term is second order (w l ds_g)
    return LinearStochasticSystem(pattern, np.eye(n), np.eye(n), H, np.eye(m), STATE_NAMES, MEASUREMENT_NAMES,
                                  STATE_NAMES)


class OdfStructure:
    """The decomposition of the moving-base model (the module docstring's): ``dec`` the
    decomposition of its structure over ``subsystems``, ``states`` and ``measurements`` each
    subsystem's indices into the error states and the 6 GNSS measurements."""

    def __init__(self, subsystems=SUBSYSTEMS) -> None:
        self.dec = decompose(structure_system(), subsystems)
        self.states = [np.array(s.state_idx) for s in self.dec.subsystems]
        self.measurements = [np.array(s.measurement_idx) for s in self.dec.subsystems]
        self.consider = [consider_mask(s.state_names) for s in self.dec.subsystems]
        self._blocks = [np.ix_(s, s) for s in self.states]
        self._meas = [(np.ix_(m, s), np.ix_(m, m)) for m, s in zip(self.measurements, self.states)]

    def model_block(self, i: int, M: np.ndarray) -> np.ndarray:
        """Subsystem i's (0-based) diagonal block of a (STATES, STATES) matrix (F_ii, Qc_ii, P_ii)."""
        return M[self._blocks[i]]

    def measurement_block(self, i: int, H: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Subsystem i's H_i (m_i, n_i) and R_i (m_i, m_i) of the fix's H (6, STATES) and R (6, 6)."""
        rows, square = self._meas[i]
        return H[rows], R[square]

    def contract(self, gains: list[np.ndarray]) -> np.ndarray:
        """K_E (STATES, 6) = V blockdiag(K~_i) U (eq. 3-13)."""
        return self.dec.contract_gain(gains)


class OdfGains:
    """The ODF's contracted gain over ``subsystems`` (state names; :data:`SUBSYSTEMS`, the module
    docstring's); P0 (STATES, STATES) the initial covariance, whose diagonal blocks start each
    subsystem's own."""

    name = "odf"

    def __init__(self, P0: np.ndarray, subsystems=SUBSYSTEMS) -> None:
        self.structure = OdfStructure(subsystems)
        self.restart(P0)

    def restart(self, P0: np.ndarray) -> None:
        """Each subsystem's own covariance from P0's diagonal block again."""
        s = self.structure
        self.own = [SubsystemRecursion(s.model_block(i, P0), s.consider[i]) for i in range(len(s.states))]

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


class ExpandedGains:
    """The ODF's contracted gain computed another way, as the paper writes it: one Kalman recursion of
    the expanded system x~ = T x (eq. 3-10), its covariance P~ (n~, n~) block diagonal, predicted on
    the block-diagonal part of the expanded model and updated in the standard form P~ = (I - K~ C~)
    P~, and K_E = V K~ U (eq. 3-13).  Equal to :class:`OdfGains` in exact arithmetic; a distributed
    run's check compares its subsystems' gains with this one (the same equations, not the same
    code on the same floats)."""

    name = "odf"

    def __init__(self, P0: np.ndarray, subsystems=SUBSYSTEMS) -> None:
        self.structure = OdfStructure(subsystems)
        dec = self.structure.dec
        self.idx = np.concatenate(self.structure.states)
        self.meas = np.concatenate(self.structure.measurements)
        self.mask = np.zeros((len(self.idx), len(self.idx)))
        self.meas_mask = np.zeros((len(self.meas), len(self.idx)))
        r = m = 0
        for states, measurements in zip(self.structure.states, self.structure.measurements):
            self.mask[r:r + len(states), r:r + len(states)] = 1.0
            self.meas_mask[m:m + len(measurements), r:r + len(states)] = 1.0
            r, m = r + len(states), m + len(measurements)
        self.V, self.U = dec.V, dec.U
        self.restart(P0)

    def restart(self, P0: np.ndarray) -> None:
        self.P = P0[np.ix_(self.idx, self.idx)] * self.mask
        self.estimated = ~np.concatenate(self.structure.consider)

    def predict(self, F: np.ndarray, Qc: np.ndarray, T: float) -> None:
        Phi, Qd = discrete(F[np.ix_(self.idx, self.idx)] * self.mask, Qc[np.ix_(self.idx, self.idx)] * self.mask, T)
        self.P = Phi @ self.P @ Phi.T + Qd

    def gain(self, P: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
        C = H[np.ix_(self.meas, self.idx)] * self.meas_mask
        R_t = R[np.ix_(self.meas, self.meas)] * (self.meas_mask @ self.meas_mask.T > 0)
        K = np.linalg.solve(C @ self.P @ C.T + R_t, C @ self.P).T
        # Schmidt's update in the standard form's terms: K_s = D K (D: 1 on the estimated states, 0 on
        # the consider ones), P - K_s C P - (K_s C P)^T + D K C P D (K S K^T = K C P for the optimal K)
        D = self.estimated.astype(float)
        KCP = K @ C @ self.P
        DKCP = D[:, None] * KCP
        P = self.P - DKCP - DKCP.T + DKCP * D[None, :]
        self.P = 0.5 * (P + P.T)
        return self.V @ (D[:, None] * K) @ self.U


def gain_source(name: str, P0: np.ndarray) -> GainSource:
    return OdfGains(P0) if name == "odf" else KalmanGains()
