"""General Ikeda-Siljak overlapping decomposition (expansion and contraction).

Given a named system S = (A, G, Q, C, R) and K subsystems, each a list of state names
(they may overlap; a disjoint cover is the ordinary decomposition), the expanded system
S~ stacks every subsystem's own copy of its states, x~ = [x_S1; x_S2; ...; x_SK]
(eq. 3-10 for K = 2).  With

* T (n~, n): the expansion, x~ = T x (each copy takes its state's value),
* V (n, n~): the contraction, x = V x~ (a state held by k subsystems is the mean of
  its k copies; eq. 3-14),
* U (m~, m): the measurement expansion, z~ = U z (a measurement goes to every
  subsystem that holds all the states it depends on),

the expanded matrices are

* A~: in subsystem i's row of state s, the coefficient A[s, t] goes to i's own copy of t
  when i holds t, and to the contraction row V[t, :] otherwise (for K = 2 this is the
  unique copy of t in the other subsystem, as in eq. 3-10);
* G~ = T G,  C~ = blockdiag(C~_i) with C~_i = C[meas_i, S_i],  R~_i = R[meas_i, meas_i].

They satisfy the inclusion conditions V T = I, A~ T = T A, G~ = T G, C~ T = U C, so the
trajectories of S are those of S~ started on the range of T.  Subsystem i's model for
eq. (3-11) and (3-12) is (A~_ii, G~_i, Q, C~_i, R~_i): the diagonal block of A~ (that is
A[S_i, S_i]), its rows of G~ (all noise inputs), and its measurements.  The contracted
gain is K_E = V blockdiag(K~_i) U (eq. 3-13).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..model.partition import DecompositionError, assign_measurements, partition_states
from ..model.system import LinearStochasticSystem

__all__ = ["DecompositionError", "OverlappingDecomposition", "Subsystem", "assign_measurements", "decompose"]


@dataclass(frozen=True)
class Subsystem:
    """One subsystem of a decomposition.

    state_idx : (n_i,) indices of its states in the full system, in its own order.
    measurement_idx : (m_i,) indices of its measurements in the full system.
    expanded_slice, expanded_measurement_slice : its rows in x~ and z~.
    """

    index: int
    state_names: tuple[str, ...]
    measurement_names: tuple[str, ...]
    state_idx: tuple[int, ...]
    measurement_idx: tuple[int, ...]
    expanded_slice: slice
    expanded_measurement_slice: slice

    @property
    def n_states(self) -> int:
        return len(self.state_idx)


@dataclass(frozen=True, eq=False)
class OverlappingDecomposition:
    system: LinearStochasticSystem
    subsystems: tuple[Subsystem, ...]
    T: np.ndarray          # (n~, n) expansion
    V: np.ndarray          # (n, n~) contraction
    U: np.ndarray          # (m~, m) measurement expansion
    A_tilde: np.ndarray    # (n~, n~)
    G_tilde: np.ndarray    # (n~, p)
    C_tilde: np.ndarray    # (m~, n~), block diagonal
    R_tilde: np.ndarray    # (m~, m~), block diagonal
    multiplicity: np.ndarray  # (n,) how many subsystems hold each state

    @property
    def is_disjoint(self) -> bool:
        return bool(np.all(self.multiplicity == 1))

    @property
    def overlap_states(self) -> tuple[str, ...]:
        return tuple(s for s, k in zip(self.system.state_names, self.multiplicity) if k > 1)

    def subsystem_model(self, i: int) -> LinearStochasticSystem:
        """(A~_ii, G~_i, Q, C~_i, R~_i) of eq. (3-11) as a named system."""
        sub = self.subsystems[i]
        sl, ml = sub.expanded_slice, sub.expanded_measurement_slice
        sys = self.system
        return LinearStochasticSystem(
            A=self.A_tilde[sl, sl],
            G=self.G_tilde[sl, :],
            Q=sys.Q,
            C=self.C_tilde[ml, sl],
            R=self.R_tilde[ml, ml],
            state_names=sub.state_names,
            measurement_names=sub.measurement_names,
            noise_names=sys.noise_names,
            state_scale=sys.state_scale[list(sub.state_idx)],
        )

    def inclusion_residuals(self) -> dict[str, float]:
        """Max-abs residuals of V T = I, A~ T = T A, G~ = T G, C~ T = U C (all zero when exact)."""
        sys = self.system
        n = sys.n_states
        scale = lambda M: max(1.0, float(np.max(np.abs(M)))) if M.size else 1.0
        return {
            "VT_minus_I": float(np.max(np.abs(self.V @ self.T - np.eye(n)))),
            "AtT_minus_TA": float(np.max(np.abs(self.A_tilde @ self.T - self.T @ sys.A))) / scale(sys.A),
            "Gt_minus_TG": float(np.max(np.abs(self.G_tilde - self.T @ sys.G), initial=0.0)) / scale(sys.G),
            "CtT_minus_UC": float(np.max(np.abs(self.C_tilde @ self.T - self.U @ sys.C), initial=0.0)) / scale(sys.C),
        }

    def contract_gain(self, subsystem_gains: Sequence[np.ndarray],
                      row_weights: Sequence[np.ndarray] | None = None) -> np.ndarray:
        """K_E = V blockdiag(K~_1, ..., K~_K) U, (n, m) (eq. 3-13).

        row_weights : (n_i,) per subsystem, the share of each of its rows in the contraction
        (None: 1 / multiplicity, the mean of eq. 3-14); a state's weights over its holders sum to 1."""
        if len(subsystem_gains) != len(self.subsystems):
            raise DecompositionError(
                f"subsystem_gains: {len(subsystem_gains)} gains for {len(self.subsystems)} subsystems"
            )
        # the same product without forming the dense matrices: each block is added, divided by
        # the multiplicity of its rows, into its states' rows and its measurements' columns
        K_E = np.zeros((self.system.n_states, self.system.n_measurements))
        for sub, K, (block, expected, mean_share) in zip(self.subsystems, subsystem_gains, self._gain_blocks):
            K = np.asarray(K, dtype=float)
            if K.shape != expected:
                raise DecompositionError(f"subsystem_gains[{sub.index}]: shape {K.shape}, expected {expected}")
            share = mean_share if row_weights is None else np.asarray(row_weights[sub.index])[:, None]
            K_E[block] += K * share
        return K_E

    @functools.cached_property
    def _gain_blocks(self) -> list[tuple[tuple[np.ndarray, np.ndarray], tuple[int, int], np.ndarray]]:
        """Per subsystem, fixed for the decomposition: its block of K_E (np.ix_ of its states and
        measurements), the shape of its gain, and its rows' shares 1 / multiplicity as a column."""
        out = []
        for sub in self.subsystems:
            rows = np.asarray(sub.state_idx)
            out.append((np.ix_(rows, np.asarray(sub.measurement_idx)), (sub.n_states, len(sub.measurement_idx)),
                        (1.0 / self.multiplicity[rows])[:, None]))
        return out

    def expand(self, x: np.ndarray) -> np.ndarray:
        return self.T @ np.asarray(x, dtype=float)

    def contract(self, x_tilde: np.ndarray) -> np.ndarray:
        return self.V @ np.asarray(x_tilde, dtype=float)


def block_diagonal(blocks: Sequence[np.ndarray]) -> np.ndarray:
    """scipy.linalg.block_diag of 2-D blocks in numpy alone (a coordinator that never loads scipy's
    linear algebra, and its own BLAS, keeps 29 MB less resident)."""
    rows = sum(b.shape[0] for b in blocks)
    cols = sum(b.shape[1] for b in blocks)
    out = np.zeros((rows, cols))
    r = c = 0
    for b in blocks:
        out[r:r + b.shape[0], c:c + b.shape[1]] = b
        r += b.shape[0]
        c += b.shape[1]
    return out


def decompose(system: LinearStochasticSystem, subsystem_states: Sequence[Sequence[str]]) -> OverlappingDecomposition:
    """Build the expansion/contraction of ``system`` for the given subsystems.

    Raises DecompositionError if a subsystem is empty, names an unknown state or a
    state twice, the subsystems leave a state uncovered, a subsystem gets no
    measurement, or a measurement fits no subsystem.
    """
    partition = partition_states(system, subsystem_states)
    idx_lists, meas_lists, multiplicity = partition.state_idx, partition.measurement_idx, partition.multiplicity
    names, n = system.state_names, system.n_states

    n_tilde = sum(len(idx) for idx in idx_lists)
    m_tilde = sum(len(ml) for ml in meas_lists)
    T = np.zeros((n_tilde, n))
    U = np.zeros((m_tilde, system.n_measurements))
    subsystems = []
    row = mrow = 0
    for i, (idx, ml) in enumerate(zip(idx_lists, meas_lists)):
        for k, j in enumerate(idx):
            T[row + k, j] = 1.0
        for k, j in enumerate(ml):
            U[mrow + k, j] = 1.0
        subsystems.append(Subsystem(
            index=i,
            state_names=tuple(names[j] for j in idx),
            measurement_names=tuple(system.measurement_names[j] for j in ml),
            state_idx=tuple(idx),
            measurement_idx=tuple(ml),
            expanded_slice=slice(row, row + len(idx)),
            expanded_measurement_slice=slice(mrow, mrow + len(ml)),
        ))
        row += len(idx)
        mrow += len(ml)
    V = T.T / multiplicity[:, None]

    A = system.A
    A_tilde = np.zeros((n_tilde, n_tilde))
    for sub in subsystems:
        own = {j: sub.expanded_slice.start + k for k, j in enumerate(sub.state_idx)}
        for k, s in enumerate(sub.state_idx):
            r = sub.expanded_slice.start + k
            for t in np.flatnonzero(A[s]):
                if t in own:
                    A_tilde[r, own[t]] += A[s, t]
                else:
                    A_tilde[r, :] += A[s, t] * V[t, :]
    C_blocks = [system.C[np.ix_(list(sub.measurement_idx), list(sub.state_idx))] for sub in subsystems]
    R_blocks = [system.R[np.ix_(list(sub.measurement_idx), list(sub.measurement_idx))] for sub in subsystems]
    for M in (T, V, U, A_tilde):
        M.setflags(write=False)
    return OverlappingDecomposition(
        system=system,
        subsystems=tuple(subsystems),
        T=T, V=V, U=U,
        A_tilde=A_tilde,
        G_tilde=T @ system.G,
        C_tilde=block_diagonal(C_blocks),
        R_tilde=block_diagonal(R_blocks),
        multiplicity=multiplicity,
    )
