"""Decomposed gains beyond the paper's, with the distributed run's message pattern kept.

The distributed estimator exchanges the compensation terms of the whole Phi every step, so
what makes a decomposed filter worse than the optimal one is its gain alone.  The ODF's
contracted gain K_E = V blockdiag(K~_i) U (eq. 3-13) has an *information pattern*: row s
may use measurement j only if some subsystem holds both state s and measurement j.  Two
designs with that pattern:

* **structured**: the steady-state gain with that pattern that minimizes the actual error
  covariance, J(K) = tr(P(K)) in scaled coordinates, where
  (A - K C) P + P (A - K C)^T + W + K R K^T = 0.  With the adjoint
  (A - K C)^T L + L (A - K C) + I = 0 the gradient is dJ/dK = 2 L (K R - P C^T) (two
  coupled Lyapunov equations per evaluation); it is minimized over the pattern's free entries
  by L-BFGS-B from the paper's ODF gain.  Computed once, centrally; subsystem i applies its
  rows (:func:`subsystem_rows`).
* **weighted**: the paper's subsystem gains, but a state held by several subsystems takes
  their corrections weighted by information, w_i(s) = P_i(s, s)^-1 / sum_h P_h(s, s)^-1
  (P_i: subsystem i's own steady-state covariance from its ARE), among the holders whose own
  model holds the state's whole dynamics (the others' own variances are optimistic), instead
  of the mean (eq. 3-14's 1/2).  Each subsystem needs only its peers' variances of the shared
  states.

Pure numerics, scaled coordinates throughout.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..decomposition.overlapping import OverlappingDecomposition, decompose
from ..errors import NumericalError
from ..model.system import LinearStochasticSystem
from .gains import FilterDesign

DESIGNS = ("paper", "structured", "weighted")


def information_pattern(dec: OverlappingDecomposition) -> np.ndarray:
    """(n, m) bool: K[s, j] may be nonzero, i.e. some subsystem holds state s and measurement j."""
    return holder_counts(dec) > 0


def holder_counts(dec: OverlappingDecomposition) -> np.ndarray:
    """(n, m) int: how many subsystems hold both state s and measurement j."""
    counts = np.zeros((dec.system.n_states, dec.system.n_measurements), dtype=int)
    for sub in dec.subsystems:
        counts[np.ix_(np.asarray(sub.state_idx), np.asarray(sub.measurement_idx))] += 1
    return counts


def subsystem_rows(dec: OverlappingDecomposition, K: np.ndarray) -> list[np.ndarray]:
    """Subsystem gains K~_i (n_i, m_i) with V blockdiag(K~_i) U = K for a K of the pattern:
    K~_i[s, j] = K[s, j] mult(s) / count(s, j), so that the 1/mult(s) contraction restores K."""
    counts = holder_counts(dec)
    outside = ~(counts > 0) & (K != 0)
    if outside.any():
        s, j = np.argwhere(outside)[0]
        raise NumericalError(f"gain: K[{dec.system.state_names[s]}, {dec.system.measurement_names[j]}] = "
                             f"{K[s, j]:.3g} is outside the decomposition's information pattern")
    out = []
    for sub in dec.subsystems:
        rows, cols = np.asarray(sub.state_idx), np.asarray(sub.measurement_idx)
        mult = dec.multiplicity[rows][:, None]
        out.append(K[np.ix_(rows, cols)] * mult / counts[np.ix_(rows, cols)])
    return out


def complete_holders(dec: OverlappingDecomposition) -> list[np.ndarray]:
    """(n_i,) bool per subsystem: it holds every state that drives the state (A[s, t] != 0, t != s),
    so its own model has the state's whole dynamics and its own variance of it can be trusted.
    (A subsystem that lacks a driver treats that state as having fewer causes than it has, and
    its own covariance of it is optimistic: on the paper scenario subsystem 1 puts phiD's 1 sigma
    at 3e-6 of its initial one, the optimal filter at 0.066.)"""
    A = dec.system.A
    out = []
    for sub in dec.subsystems:
        held = set(sub.state_idx)
        out.append(np.array([set(np.flatnonzero(A[t])) - {t} <= held for t in sub.state_idx]))
    return out


def information_totals(dec: OverlappingDecomposition, variances: Sequence[np.ndarray],
                       complete: Sequence[np.ndarray] | None = None) -> np.ndarray:
    """(n,) for each state the summed information sum_h P_h(s, s)^-1 over its complete holders h
    (0 where it has none).  variances : each subsystem's own (n_i,) variances (the diagonal of its
    ARE solution, or of its current prior in time-varying mode); complete : complete_holders(dec),
    if already at hand."""
    total = np.zeros(dec.system.n_states)
    for sub, d, full in zip(dec.subsystems, variances, complete if complete is not None else complete_holders(dec)):
        total[np.asarray(sub.state_idx)] += np.where(full, information(d), 0.0)
    return total


VARIANCE_FLOOR = 1e-300   # a variance of 0 (a noiseless constant known exactly in the limit): all the information


def information(variances) -> np.ndarray:
    """1 / variance, a zero (or rounding-negative) variance counted as the floor's huge information."""
    return 1.0 / np.maximum(np.asarray(variances, dtype=float), VARIANCE_FLOOR)


def subsystem_weights(dec: OverlappingDecomposition, i: int, variances: np.ndarray, totals: np.ndarray,
                      complete: Sequence[np.ndarray] | None = None) -> np.ndarray:
    """(n_i,) subsystem i's rows' shares: its information over the state's total where it is a
    complete holder, 0 where another is, the mean 1 / multiplicity where the state has none.
    What a subsystem computes itself from its own variances and the totals."""
    sub = dec.subsystems[i]
    rows = np.asarray(sub.state_idx)
    full = (complete if complete is not None else complete_holders(dec))[i]
    return own_weights(rows, full, 1.0 / dec.multiplicity[rows], variances, totals)


def own_weights(rows: np.ndarray, complete: np.ndarray, inv_multiplicity: np.ndarray, variances: np.ndarray,
                totals: np.ndarray) -> np.ndarray:
    """:func:`subsystem_weights` from what the subsystem itself holds: its rows S_i in the full
    system, (n_i,) whether it is a complete holder of each, (n_i,) 1 / multiplicity, its own
    variances (n_i,) and the totals (n,)."""
    own = np.where(complete, information(variances), 0.0)
    has = totals[rows] > 0
    return np.where(has, own / np.where(has, totals[rows], 1.0), inv_multiplicity)


def information_weights(dec: OverlappingDecomposition, covariances: Sequence[np.ndarray]) -> list[np.ndarray]:
    """(n_i,) per subsystem, its rows' shares in the contraction (they sum to 1 over a state's holders).

    A state held by several subsystems is weighted by information among its *complete* holders
    (:func:`complete_holders`): w_i(s) = P_i(s, s)^-1 / sum_h P_h(s, s)^-1 over the complete
    holders h, 0 for the others; a state with no complete holder keeps the mean of eq. (3-14).
    covariances : each subsystem's own (n_i, n_i) covariance (its ARE solution, or its current
    prior in time-varying mode).  Each subsystem computes its own share
    (:func:`subsystem_weights`) from its variances and the totals (:func:`information_totals`)."""
    variances = [np.diag(P) for P in covariances]
    complete = complete_holders(dec)   # the structure, once
    totals = information_totals(dec, variances, complete)
    return [subsystem_weights(dec, i, v, totals, complete) for i, v in enumerate(variances)]


def lyapunov_cost(system: LinearStochasticSystem, K: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(J = tr P, P, L) of the fixed gain K on the (scaled) system; NumericalError if A - K C is unstable."""
    import scipy.linalg  # here: importing this module (a subsystem service does) loads no scipy

    F = system.A - K @ system.C
    if np.linalg.eigvals(F).real.max() >= 0:
        raise NumericalError("gain: A - K C is not stable")
    P = scipy.linalg.solve_continuous_lyapunov(F, -(system.W + K @ system.R @ K.T))
    L = scipy.linalg.solve_continuous_lyapunov(F.T, -np.eye(system.n_states))
    return float(np.trace(P)), 0.5 * (P + P.T), 0.5 * (L + L.T)


def cost_gradient(system: LinearStochasticSystem, K: np.ndarray) -> tuple[float, np.ndarray]:
    """(J, dJ/dK = 2 L (K R - P C^T)), (n, m)."""
    J, P, L = lyapunov_cost(system, K)
    return J, 2.0 * L @ (K @ system.R - P @ system.C.T)


@dataclass
class StructuredGain:
    """The structured optimal gain and how the gradient method got there."""

    K: np.ndarray                 # (n, m) scaled, zero outside the pattern
    cost: float                   # tr P at K
    start_cost: float             # tr P at the paper's ODF gain
    iterations: int
    evaluations: int              # cost-and-gradient evaluations (two Lyapunov solves each)
    gradient_norm: float          # of the projected gradient at the end (relative to the start)
    converged: bool
    message: str
    time_s: float
    history: list[float] = field(default_factory=list)   # tr P per iteration


def preconditioned_direction(system: LinearStochasticSystem, K: np.ndarray, P: np.ndarray, L: np.ndarray,
                             mask: np.ndarray) -> np.ndarray:
    """The step to the pattern's stationarity condition for P and L held fixed.

    The projected gradient vanishes where [L (K R - P C^T)]_(s, j) = 0 on the pattern; with a
    diagonal R this splits by measurement j: L[F, F] K[F, j] R_jj = (L P C^T)[F, j] on the free
    rows F of column j.  The step is that K minus the current one: the gradient preconditioned
    by L^-1 (.) R^-1 on the pattern, a descent direction (L, R positive definite)."""
    import scipy.linalg  # here: importing this module (a subsystem service does) loads no scipy

    R = system.R
    target = L @ P @ system.C.T
    K_new = np.zeros_like(K)
    if np.count_nonzero(R - np.diag(np.diag(R))) == 0:
        for j in range(K.shape[1]):
            free = np.flatnonzero(mask[:, j])
            if free.size:
                K_new[free, j] = scipy.linalg.solve(L[np.ix_(free, free)], target[free, j], assume_a="pos") / R[j, j]
    else:   # a full R couples the columns: one system in the free entries, sum_t,i L[s,t] K[t,i] R[i,j]
        free = np.argwhere(mask)
        M = L[np.ix_(free[:, 0], free[:, 0])] * R[np.ix_(free[:, 1], free[:, 1])].T
        K_new[mask] = np.linalg.solve(M, target[mask])
    return K_new - K


def structured_optimal_gain(system: LinearStochasticSystem, dec: OverlappingDecomposition, K0: np.ndarray,
                            max_iterations: int = 500, rtol: float = 1e-12) -> StructuredGain:
    """Minimize tr P(K) over the gains of ``dec``'s information pattern, from K0 (the paper's ODF gain).

    system : the scaled system ``dec`` decomposes.  A gradient method on the coupled Lyapunov
    equations: each iteration solves the two Lyapunov equations of the full size n (the cost
    and its adjoint), takes the gradient preconditioned by L^-1 (.) R^-1 on the pattern
    (:func:`preconditioned_direction`) and a backtracking (Armijo) line search that keeps
    A - K C stable; it stops when an iteration lowers tr P by less than ``rtol`` relative.
    """
    mask = information_pattern(dec)
    K = np.where(mask, K0, 0.0)
    t0 = time.perf_counter()
    J, P, L = lyapunov_cost(system, K)
    start = J
    G0 = np.abs(2.0 * L @ (K @ system.R - P @ system.C.T))[mask].max()
    history, evaluations, converged, message = [J], 1, False, "iteration limit"
    it = 0
    for it in range(1, max_iterations + 1):
        G = 2.0 * L @ (K @ system.R - P @ system.C.T) * mask
        D = preconditioned_direction(system, K, P, L, mask)
        slope = float(np.sum(G * D))
        if slope >= 0:   # no descent left: at the optimum to rounding
            converged, message = True, "stationary (no descent direction)"
            break
        alpha = 1.0
        while alpha > 1e-10:
            trial = K + alpha * D
            evaluations += 1
            try:
                J_t, P_t, L_t = lyapunov_cost(system, trial)
            except NumericalError:
                alpha /= 2
                continue
            if J_t <= J + 1e-4 * alpha * slope:
                break
            alpha /= 2
        else:
            converged, message = True, "line search cannot lower tr P further"
            break
        decrease = J - J_t
        K, J, P, L = trial, J_t, P_t, L_t
        history.append(J)
        if decrease <= rtol * J:
            converged, message = True, f"tr P lowered by less than {rtol:g} relative"
            break
    G = np.abs(2.0 * L @ (K @ system.R - P @ system.C.T))[mask].max()
    return StructuredGain(K, J, start, it, evaluations, float(G / max(G0, 1e-300)), converged, message,
                          time.perf_counter() - t0, history)


@dataclass
class Design:
    """One ODF gain design, judged on the full system, with what its synthesis costs."""

    name: str
    filter: FilterDesign              # K in natural units, its actual error covariance
    subsystem_gains: list[np.ndarray]   # (n_i, m_i) natural units: what subsystem i applies
    row_weights: list[np.ndarray] | None   # (n_i,) its rows' shares in the contraction (None: 1/mult)
    synthesis: dict                     # what is solved, how big, where, and how long it took
    structured: StructuredGain | None = None


def odf_designs(system: LinearStochasticSystem, subsystem_states: Sequence[Sequence[str]], names=DESIGNS,
                paper: "FilterDesign | None" = None) -> dict[str, Design]:
    """The paper's ODF gain and the structured and weighted designs, {name: Design}.

    system : natural units (the designs are computed in its scaled coordinates and mapped back).
    paper : the paper's decomposed design if already computed (gains.decomposed_filter)."""
    from .gains import decomposed_filter, evaluate_gain

    for name in names:
        if name not in DESIGNS:
            raise NumericalError(f"design: {name!r} is not one of {list(DESIGNS)}")
    paper = paper or decomposed_filter(system, subsystem_states, "odf")
    dec = paper.decomposition
    S, N = system.state_scale, system.measurement_scale
    sizes = [len(s.states) for s in paper.subsystems]
    solve_s = [s.solve_time_s for s in paper.subsystems]
    paper_gains = [s.solution.K for s in paper.subsystems]
    out: dict[str, Design] = {}

    def judged(name: str, K: np.ndarray):
        max_real, error = evaluate_gain(system, K)
        return FilterDesign(name, system, K, max_real, error, paper.subsystems, dec)

    if "paper" in names:
        out["paper"] = Design("paper", paper, paper_gains, None, {
            "solved": f"{len(sizes)} subsystem AREs (eq. 3-12) of {min(sizes)} to {max(sizes)} states",
            "where": "in the subsystems, in parallel", "time_s": max(solve_s), "sequential_s": sum(solve_s)})
    if "weighted" in names:
        t0 = time.perf_counter()
        weights = information_weights(dec, [s.solution.P for s in paper.subsystems])
        K = dec.contract_gain(paper_gains, weights)
        extra = time.perf_counter() - t0
        out["weighted"] = Design("weighted", judged("weighted", K), paper_gains, weights, {
            "solved": f"the paper's {len(sizes)} subsystem AREs, then each subsystem's overlap weights from its "
                      "peers' variances of the shared states (one exchange)",
            "where": "in the subsystems, in parallel", "time_s": max(solve_s) + extra,
            "sequential_s": sum(solve_s) + extra})
    if "structured" in names:
        scaled = system.scaled()
        dec_s = decompose(scaled, subsystem_states)
        t0 = time.perf_counter()
        result = structured_optimal_gain(scaled, dec_s, paper.K * N[None, :] / S[:, None])
        K = result.K * S[:, None] / N[None, :]
        elapsed = time.perf_counter() - t0
        out["structured"] = Design("structured", judged("structured", K), subsystem_rows(dec, K), None, {
            "solved": f"{result.iterations} gradient iterations, each two Lyapunov equations of the full "
                      f"{system.n_states} states ({result.evaluations} evaluations), from the paper's gain",
            "where": "centrally, once (each subsystem then applies its rows)", "time_s": elapsed,
            "sequential_s": elapsed + sum(solve_s)}, result)
    return out


def time_varying_weighted_odf(dec: OverlappingDecomposition, model, P0: np.ndarray, steps: int,
                              name: str = "odf_tv_weighted"):
    """The time-varying ODF with information-weighted overlap: at every step each subsystem's
    shared rows are weighted by the inverse of its own current prior variance (its peers' sent
    to it once a step, n_i numbers), instead of the mean."""
    from .discrete import time_varying_odf

    return time_varying_odf(dec, model, P0, steps, name,
                            row_weights=lambda subs: information_weights(dec, [s.P for s in subs]))
