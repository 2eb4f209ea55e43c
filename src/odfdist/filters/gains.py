"""Steady-state gains of the non-decomposed, ordinary and overlapping decomposed filters.

* full (optimal): K from the ARE of the whole system (eq. 3-12 with one subsystem);
* decomposed: each subsystem's ARE on (A~_ii, G~_i Q G~_i^T, C~_i, R~_i), contracted by
  K_E = V blockdiag(K~_i) U (eq. 3-13).  A disjoint decomposition is the ordinary
  decomposed filter, an overlapping one the ODF.

Every gain is then judged on the full system by its actual steady-state error
covariance (a Lyapunov equation), compared state by state with the optimal filter's.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from ..decomposition.overlapping import OverlappingDecomposition, decompose
from ..model.system import LinearStochasticSystem
from .lyapunov import ErrorCovariance, UnstableFilterError, fixed_gain_error_covariance
from .riccati import RiccatiSolution, solve_filter_are


@dataclass(frozen=True)
class SubsystemGain:
    states: tuple[str, ...]
    measurements: tuple[str, ...]
    solution: RiccatiSolution
    solve_time_s: float


@dataclass(frozen=True)
class FilterDesign:
    """A fixed-gain filter on the full system.

    K : (n, m) gain, rows in the system's state order, columns in its measurement order.
    error : actual steady-state error covariance, or None if A - K C is unstable.
    """

    name: str
    system: LinearStochasticSystem
    K: np.ndarray
    closed_loop_max_real: float
    error: ErrorCovariance | None
    subsystems: tuple[SubsystemGain, ...] = field(default=())
    decomposition: OverlappingDecomposition | None = None

    @property
    def stable(self) -> bool:
        return self.error is not None

    @property
    def rms(self) -> np.ndarray:
        if self.error is None:
            return np.full(self.system.n_states, np.inf)
        return self.error.rms


def evaluate_gain(system: LinearStochasticSystem, K: np.ndarray) -> tuple[float, ErrorCovariance | None]:
    """(max real part of eig(A - K C), actual steady-state error covariance or None)."""
    max_real = float(np.linalg.eigvals(system.A - K @ system.C).real.max())
    try:
        error = fixed_gain_error_covariance(system.A, K, system.C, system.W, system.R, system.state_scale)
    except UnstableFilterError:
        error = None
    return max_real, error


def full_filter(system: LinearStochasticSystem, method: str = "hamiltonian") -> FilterDesign:
    """The non-decomposed (optimal) steady-state Kalman filter."""
    sol = solve_filter_are(system.A, system.W, system.C, system.R, system.state_scale, method=method)
    max_real, error = evaluate_gain(system, sol.K)
    return FilterDesign("full", system, sol.K, max_real, error)


def subsystem_gains(decomposition: OverlappingDecomposition, method: str = "hamiltonian") -> list[SubsystemGain]:
    """Each subsystem's steady-state gain K~_i (n_i, m_i), solved independently."""
    gains = []
    for i, sub in enumerate(decomposition.subsystems):
        model = decomposition.subsystem_model(i)
        t0 = time.perf_counter()
        sol = solve_filter_are(model.A, model.W, model.C, model.R, model.state_scale, method=method)
        gains.append(SubsystemGain(sub.state_names, sub.measurement_names, sol, time.perf_counter() - t0))
    return gains


def decomposed_filter(system: LinearStochasticSystem, subsystem_states: Sequence[Sequence[str]], name: str,
                      method: str = "hamiltonian") -> FilterDesign:
    """The decomposed filter with contracted gain K_E = V blockdiag(K~_i) U (eq. 3-13)."""
    dec = decompose(system, subsystem_states)
    subs = subsystem_gains(dec, method=method)
    K = dec.contract_gain([s.solution.K for s in subs])
    max_real, error = evaluate_gain(system, K)
    return FilterDesign(name, system, K, max_real, error, tuple(subs), dec)


def design_filters(system: LinearStochasticSystem, decompositions: Mapping[str, Sequence[Sequence[str]]]) -> dict[str, FilterDesign]:
    """{'full': optimal, name: decomposed filter for each named decomposition}."""
    designs = {"full": full_filter(system)}
    for name, states in decompositions.items():
        designs[name] = decomposed_filter(system, states, name)
    return designs


def rms_ratios(design: FilterDesign, optimal: FilterDesign) -> dict[str, float]:
    """{state: actual steady-state rms / optimal rms}."""
    return {s: float(a / b) for s, a, b in zip(design.system.state_names, design.rms, optimal.rms)}
