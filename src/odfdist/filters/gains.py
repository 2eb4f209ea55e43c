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
from .riccati import RiccatiError, RiccatiSolution, solve_filter_are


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


def _dominant_states(vector: np.ndarray, names: Sequence[str], share: float = 0.1) -> str:
    """The states that carry a mode: those with |v_i| >= share * max |v|, largest first (4 at most)."""
    mag = np.abs(vector)
    order = [i for i in np.argsort(-mag) if mag[i] >= share * mag.max()]
    return ", ".join(names[i] for i in order[:4])


PBH_TOL = 1e-8   # relative singular value below which a mode counts as unobservable / not driven


def why_no_stabilizing_solution(system: LinearStochasticSystem) -> str:
    """Which modes make the filter ARE unsolvable, by state name (PBH tests in scaled coordinates).

    A stabilizing solution needs every mode with Re(lambda) >= 0 seen by the measurements
    (rank [A - lambda I; C] = n) and every mode on the imaginary axis driven by noise
    (rank [A - lambda I, W^1/2] = n).  Reports the modes that fail, or else the one closest to
    failing, with its relative singular value.
    """
    scaled = system.scaled()
    A, C, W = scaled.A, scaled.C, scaled.W
    n = A.shape[0]
    names = system.state_names
    size = max(float(np.linalg.norm(A, 2)), 1e-300)
    w_vals, w_vecs = np.linalg.eigh((W + W.T) / 2)
    W_half = w_vecs * np.sqrt(np.clip(w_vals, 0, None))
    eigenvalues = []
    for lam in np.linalg.eigvals(A):   # one test per distinct eigenvalue
        if not any(abs(lam - e) <= 1e-9 * size for e in eigenvalues):
            eigenvalues.append(lam)
    findings, closest = [], None
    for lam in eigenvalues:
        shifted = A - lam * np.eye(n)
        tests = []
        if lam.real >= -1e-9 * size:
            tests.append(("is not seen by the measurements", np.vstack([shifted, C]), True))
        if abs(lam.real) <= 1e-9 * size:
            tests.append(("is driven by no noise", np.hstack([shifted, W_half]), False))
        for what, M, right in tests:
            u, s, vh = np.linalg.svd(M)
            relative = s[-1] / max(s[0], 1e-300)
            direction = vh[-1].conj() if right else u[:, -1]
            text = f"the mode at {lam.real:.3g}{lam.imag:+.3g}j 1/s in {_dominant_states(direction, names)} {what}"
            if relative <= PBH_TOL:
                findings.append(text)
            elif closest is None or relative < closest[0]:
                closest = (relative, text)
    if findings:
        return "; ".join(dict.fromkeys(findings))
    if closest is not None:
        return f"nearly so: {closest[1]} (relative singular value {closest[0]:.2g})"
    return "no mode found to blame"


def solve_or_explain(system: LinearStochasticSystem, what: str, method: str = "hamiltonian",
                     check_stability: bool = True) -> RiccatiSolution:
    """solve_filter_are, or a RiccatiError that names ``what`` (the system) and the modes to blame."""
    try:
        return solve_filter_are(system.A, system.W, system.C, system.R, system.state_scale, method=method,
                                check_stability=check_stability)
    except RiccatiError as exc:
        raise RiccatiError(f"{what}: no stabilizing solution of its ARE (eq. 3-12): "
                           f"{why_no_stabilizing_solution(system)} [{str(exc).split(':', 1)[-1].split('(')[0].strip()}]"
                           ) from None


def full_filter(system: LinearStochasticSystem, method: str = "hamiltonian") -> FilterDesign:
    """The non-decomposed (optimal) steady-state Kalman filter."""
    sol = solve_or_explain(system, "full system", method)
    max_real, error = evaluate_gain(system, sol.K)
    return FilterDesign("full", system, sol.K, max_real, error)


def subsystem_gains(decomposition: OverlappingDecomposition, method: str = "hamiltonian",
                    label: str = "") -> list[SubsystemGain]:
    """Each subsystem's steady-state gain K~_i (n_i, m_i), solved independently.

    A subsystem without a stabilizing solution raises RiccatiError naming it (``label`` first:
    the decomposition's name), its states and measurements, and the modes to blame.
    """
    gains = []
    for i, sub in enumerate(decomposition.subsystems):
        model = decomposition.subsystem_model(i)
        t0 = time.perf_counter()
        what = (f"{label}subsystem {i + 1} of {len(decomposition.subsystems)} (states {', '.join(sub.state_names)}; "
                f"measurements {', '.join(sub.measurement_names) or 'none'})")
        sol = solve_or_explain(model, what, method)
        gains.append(SubsystemGain(sub.state_names, sub.measurement_names, sol, time.perf_counter() - t0))
    return gains


def decomposed_filter(system: LinearStochasticSystem, subsystem_states: Sequence[Sequence[str]], name: str,
                      method: str = "hamiltonian") -> FilterDesign:
    """The decomposed filter with contracted gain K_E = V blockdiag(K~_i) U (eq. 3-13)."""
    dec = decompose(system, subsystem_states)
    subs = subsystem_gains(dec, method=method, label=f"decomposition {name!r}, ")
    K = dec.contract_gain([s.solution.K for s in subs])
    max_real, error = evaluate_gain(system, K)
    return FilterDesign(name, system, K, max_real, error, tuple(subs), dec)


def design_filters(system: LinearStochasticSystem, decompositions: Mapping[str, Sequence[Sequence[str]]],
                   left_out: dict[str, str] | None = None) -> dict[str, FilterDesign]:
    """{'full': optimal, name: decomposed filter for each named decomposition}.

    left_out : where given, a decomposition one of whose subsystem AREs has no stabilizing solution
    is recorded there (name: the RiccatiError's text) instead of raising; the full filter's raises."""
    designs = {"full": full_filter(system)}
    for name, states in decompositions.items():
        try:
            designs[name] = decomposed_filter(system, states, name)
        except RiccatiError as exc:
            if left_out is None:
                raise
            left_out[name] = str(exc)
    return designs


def rms_ratios(design: FilterDesign, optimal: FilterDesign) -> dict[str, float]:
    """{state: actual steady-state rms / optimal rms}."""
    return {s: float(a / b) for s, a, b in zip(design.system.state_names, design.rms, optimal.rms)}
