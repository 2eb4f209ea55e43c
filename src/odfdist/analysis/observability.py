"""Observability and controllability of named systems: exact ranks and a numeric PBH test.

The exact rank (eq. 4-2) is computed over the rationals (see :mod:`.exact`), so the
answer does not depend on a tolerance.  The numeric Popov-Belevitch-Hautus test is
reported beside it, in coordinates scaled by the states' 1 sigma and the measurements'
noise, with its smallest relative singular value so a user can see how close to
unobservable a mode is numerically.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction
from typing import Sequence

import numpy as np

from ..errors import InputError
from ..model.system import LinearStochasticSystem
from .exact import krylov_rank, submatrix, transpose


@dataclass(frozen=True)
class RankResult:
    """Exact rank of an observability (or controllability) matrix.

    directions: basis of the unobservable (or uncontrollable) subspace, each a
        {state name: coefficient} map scaled so the largest |coefficient| is 1.
    """

    n: int
    rank: int
    directions: tuple[dict[str, float], ...] = field(default=())

    @property
    def complete(self) -> bool:
        return self.rank == self.n


def _named_directions(vectors: Sequence[Sequence[Fraction]], names: Sequence[str]) -> tuple[dict[str, float], ...]:
    out = []
    for vec in vectors:
        biggest = max(abs(v) for v in vec)
        out.append({name: float(v / biggest) for name, v in zip(names, vec) if v != 0})
    return tuple(out)


def observability_rank_exact(A, C, state_names: Sequence[str], directions: bool = True) -> RankResult:
    """Exact rank of O = [C; CA; ...; CA^(n-1)] for rational A (n, n), C (m, n)."""
    basis = krylov_rank(A, C)
    dirs = _named_directions(basis.nullspace(), state_names) if directions and len(basis) < len(A) else ()
    return RankResult(n=len(A), rank=len(basis), directions=dirs)


def observability(system: LinearStochasticSystem, states: Sequence[str] | None = None,
                  measurements: Sequence[str] | None = None) -> RankResult:
    """Exact observability of ``system``, or of the block (A[S, S], C[M, S]) for state
    names S and measurement names M (a subsystem of eq. 3-11)."""
    ex = system.exact_matrices()
    s_idx = list(range(system.n_states)) if states is None else system.state_index(list(states))
    if measurements is None:
        m_idx = list(range(system.n_measurements))
    else:
        lookup = {m: i for i, m in enumerate(system.measurement_names)}
        unknown = [m for m in measurements if m not in lookup]
        if unknown:
            raise InputError(f"unknown measurement(s) {unknown}; known: {list(system.measurement_names)}")
        m_idx = [lookup[m] for m in measurements]
    names = [system.state_names[i] for i in s_idx]
    return observability_rank_exact(submatrix(ex.A, s_idx, s_idx), submatrix(ex.C, m_idx, s_idx), names)


def controllability(system: LinearStochasticSystem) -> RankResult:
    """Exact controllability of (A, G Q^(1/2)).

    The column space of G Q^(1/2) is that of G Q G^T, which is rational, so the rank is
    that of [W, A W, ..., A^(n-1) W] with W = G Q G^T, computed as the observability
    rank of (A^T, W^T).  ``directions`` lists the left null vectors: state
    combinations that no noise input reaches.
    """
    ex = system.exact_matrices()
    G, Q = ex.G, ex.Q
    n, p = len(G), len(Q)
    GQ = [[sum(G[i][k] * Q[k][j] for k in range(p)) for j in range(p)] for i in range(n)]
    W = [[sum(GQ[i][k] * G[j][k] for k in range(p)) for j in range(n)] for i in range(n)]
    return observability_rank_exact(transpose(ex.A), transpose(W), system.state_names)


@dataclass(frozen=True)
class PBHResult:
    """Numeric PBH test: for each eigenvalue lambda of A, rank [lambda I - A; C] in scaled coordinates."""

    rank_deficient: tuple[complex, ...]
    min_relative_singular_value: float
    tol: float

    @property
    def observable(self) -> bool:
        return not self.rank_deficient


def pbh_observability(system: LinearStochasticSystem, tol: float = 1e-9) -> PBHResult:
    """PBH with A_s = S^-1 A S, C_s = N^-1 C S (S = diag(state_scale), N = diag(sqrt(R_ii)))."""
    S = system.state_scale
    As = system.A * S[None, :] / S[:, None]
    N = np.sqrt(np.diag(system.R))
    Cs = system.C * S[None, :] / N[:, None]
    n = system.n_states
    worst = np.inf
    deficient = []
    for lam in np.linalg.eigvals(As):
        M = np.vstack([lam * np.eye(n) - As, Cs])
        sv = np.linalg.svd(M, compute_uv=False)
        rel = sv[-1] / max(sv[0], 1.0)
        worst = min(worst, rel)
        if rel < tol:
            deficient.append(complex(lam))
    return PBHResult(rank_deficient=tuple(deficient), min_relative_singular_value=float(worst), tol=tol)
