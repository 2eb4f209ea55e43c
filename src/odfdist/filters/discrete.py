"""Filters in discrete time, vectorized across Monte Carlo runs.

All work on a :class:`~odfdist.model.discretize.DiscreteModel` of the scaled system
(x_s = S^-1 x), where the initial covariance of the paper scenario is the identity.
Estimates are *prior* estimates: x^_k uses z_0 .. z_(k-1).

Every filter here except the no-reset federated one is a linear-gain estimator

    x^_(k+1) = Phi x^_k + B_k nu_k,     nu_k = z_k - C x^_k,

and its actual error covariance (whatever the gain) follows exactly

    P_(k+1) = (Phi - B_k C) P_k (Phi - B_k C)^T + Qd + B_k Rd B_k^T.

* fixed gain, eq. (3-15) exactly discretized with the innovation held over the sample
  interval: B = M K (M the zero-order-hold integral, K a continuous gain: full,
  ordinary or ODF);
* time-varying Kalman filter: B_k = Phi K_k with K_k from the covariance recursion;
* time-varying ODF: every subsystem runs its own covariance recursion on its own model
  (A~_ii discretized), and the gains are contracted every step,
  K_k = V blockdiag(K~_i,k) U, B_k = Phi K_k;
* Carlson federated filter: local filters on the full state, each with its own
  measurements, process noise and initial covariance divided by its information-sharing
  factor beta_i, fused in information form.  With reset after every fusion it equals the
  Kalman filter; without reset the locals run on their own and only the output is fused.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..decomposition.overlapping import OverlappingDecomposition
from ..errors import InputError
from ..model.discretize import DiscreteModel, discretize


def joseph_update(P: np.ndarray, K: np.ndarray, C: np.ndarray, Rd: np.ndarray) -> np.ndarray:
    IKC = np.eye(P.shape[0]) - K @ C
    Pp = IKC @ P @ IKC.T + K @ Rd @ K.T
    return 0.5 * (Pp + Pp.T)


def kalman_gain(P: np.ndarray, C: np.ndarray, Rd: np.ndarray) -> np.ndarray:
    """K = P C^T (C P C^T + Rd)^-1, (n, m)."""
    S = C @ P @ C.T + Rd
    return np.linalg.solve(S, C @ P).T


@dataclass
class SubsystemKalman:
    """One subsystem's own covariance recursion (time-varying ODF), in its scaled model.

    ``gain()`` gives K~_i,k (n_i, m_i) for the current prior covariance; ``advance()``
    moves the covariance to the next step.  Used in-process here and by the
    distributed subsystem service.
    """

    model: DiscreteModel
    P: np.ndarray

    def gain(self) -> np.ndarray:
        return kalman_gain(self.P, self.model.C, self.model.Rd)

    def advance(self, K: np.ndarray) -> None:
        """P <- Phi [(I - K C) P (I - K C)^T + K Rd K^T] Phi^T + Qd (Joseph update, then the
        prediction), as P <- F P F^T + L Rd L^T + Qd with L = Phi K, F = Phi - L C: the same
        product in fewer matrix operations (what a step of numpy costs at small n)."""
        m = self.model
        L = m.Phi @ K
        F = m.Phi - L @ m.C
        P = F @ self.P @ F.T + L @ m.Rd @ L.T + m.Qd
        self.P = 0.5 * (P + P.T)


def subsystem_kalmans(dec: OverlappingDecomposition, dt_s: float, P0: np.ndarray) -> list[SubsystemKalman]:
    out = []
    for i, sub in enumerate(dec.subsystems):
        model = dec.subsystem_model(i)
        dm = discretize(model.A, model.W, model.C, model.R, dt_s)
        idx = list(sub.state_idx)
        out.append(SubsystemKalman(dm, P0[np.ix_(idx, idx)].copy()))
    return out


@dataclass
class LinearGainFilter:
    """x^_(k+1) = Phi x^_k + B_k (z_k - C x^_k), with precomputed B_k and covariances.

    B : (steps, n, m) gain inputs; predicted_cov : (steps + 1, n, n) actual error
    covariance of x^_k; filter_cov : the covariance the filter itself carries (for
    NEES), or None.
    """

    name: str
    model: DiscreteModel
    B: np.ndarray
    predicted_cov: np.ndarray
    filter_cov: np.ndarray | None = None
    gains: np.ndarray | None = None   # (steps, n, m) K_k of the update form, where defined

    def init_state(self, runs: int) -> np.ndarray:
        return np.zeros((runs, self.model.Phi.shape[0]))

    def estimate(self, state: np.ndarray, k: int) -> np.ndarray:
        return state

    def step(self, k: int, state: np.ndarray, z: np.ndarray) -> np.ndarray:
        nu = z - state @ self.model.C.T
        return state @ self.model.Phi.T + nu @ self.B[k].T


def actual_covariance(model: DiscreteModel, B: np.ndarray, P0: np.ndarray) -> np.ndarray:
    """Exact error covariance sequence (steps + 1, n, n) of a linear-gain estimator."""
    steps = B.shape[0]
    n = P0.shape[0]
    out = np.empty((steps + 1, n, n))
    P = P0.copy()
    out[0] = P
    for k in range(steps):
        F = model.Phi - B[k] @ model.C
        P = F @ P @ F.T + model.Qd + B[k] @ model.Rd @ B[k].T
        P = 0.5 * (P + P.T)
        out[k + 1] = P
    return out


def fixed_gain_filter(name: str, model: DiscreteModel, K: np.ndarray, P0: np.ndarray, steps: int) -> LinearGainFilter:
    """Eq. (3-15) with a constant continuous gain K (n, m), exactly discretized: B = M K."""
    B = np.broadcast_to(model.M @ K, (steps, *K.shape))
    return LinearGainFilter(name, model, B, actual_covariance(model, B, P0))


def _covariance_filter(model: DiscreteModel, P0: np.ndarray, steps: int, name: str, update) -> LinearGainFilter:
    """A filter that carries its own covariance: ``update(P_prior) -> (K, P_posterior)`` each step,
    then B_k = Phi K and P <- Phi P_posterior Phi^T + Qd."""
    n, m = model.Phi.shape[0], model.C.shape[0]
    B = np.empty((steps, n, m))
    gains = np.empty((steps, n, m))
    own = np.empty((steps + 1, n, n))
    P = P0.copy()
    own[0] = P
    for k in range(steps):
        K, P_post = update(P)
        gains[k] = K
        B[k] = model.Phi @ K
        P = model.Phi @ P_post @ model.Phi.T + model.Qd
        P = 0.5 * (P + P.T)
        own[k + 1] = P
    return LinearGainFilter(name, model, B, actual_covariance(model, B, P0), filter_cov=own, gains=gains)


def kalman_filter(model: DiscreteModel, P0: np.ndarray, steps: int, name: str = "full_kf") -> LinearGainFilter:
    """The time-varying discrete Kalman filter of the full system."""

    def update(P):
        K = kalman_gain(P, model.C, model.Rd)
        return K, joseph_update(P, K, model.C, model.Rd)

    return _covariance_filter(model, P0, steps, name, update)


def time_varying_odf(dec: OverlappingDecomposition, model: DiscreteModel, P0: np.ndarray, steps: int,
                     name: str = "odf_tv", row_weights=None) -> LinearGainFilter:
    """Time-varying ODF: subsystem covariance recursions, gains contracted every step.

    ``dec`` must decompose the same (scaled) system that ``model`` discretizes.  row_weights :
    None (the mean of eq. 3-14), or a function of the subsystems' SubsystemKalman recursions
    giving each one's (n_i,) shares of its rows at the current step.
    """
    subs = subsystem_kalmans(dec, model.dt_s, P0)
    n, m = model.Phi.shape[0], model.C.shape[0]
    B = np.empty((steps, n, m))
    gains = np.empty((steps, n, m))
    for k in range(steps):
        sub_gains = [s.gain() for s in subs]
        K = dec.contract_gain(sub_gains, None if row_weights is None else row_weights(subs))
        gains[k] = K
        B[k] = model.Phi @ K
        for s, Ki in zip(subs, sub_gains):
            s.advance(Ki)
    return LinearGainFilter(name, model, B, actual_covariance(model, B, P0), gains=gains)


def _information_fusion(covs: Sequence[np.ndarray], states: Sequence[np.ndarray] | None = None):
    infos = [np.linalg.inv(P) for P in covs]
    Pf = np.linalg.inv(sum(infos))
    Pf = 0.5 * (Pf + Pf.T)
    weights = [Pf @ I for I in infos]
    if states is None:
        return Pf, weights
    return Pf, weights, sum(s @ W.T for s, W in zip(states, weights))


def sharing_factors(groups: Sequence[Sequence[int]], betas: Sequence[float] | None) -> list[float]:
    """Carlson's information-sharing factors: equal by default; positive and summing to 1."""
    betas = [1.0 / len(groups)] * len(groups) if betas is None else list(betas)
    if len(betas) != len(groups) or abs(sum(betas) - 1) > 1e-12 or min(betas) <= 0:
        raise InputError(f"betas: {betas} must be {len(groups)} positive factors summing to 1")
    return betas


def federated_reset(model: DiscreteModel, P0: np.ndarray, groups: Sequence[Sequence[int]], steps: int,
                    betas: Sequence[float] | None = None, name: str = "federated_reset") -> LinearGainFilter:
    """Carlson federated filter with fusion and reset every step (a linear-gain filter).

    groups : the measurement indices of each local filter (disjoint, covering all).
    betas : information-sharing factors, summing to 1 (default equal).
    """
    betas = sharing_factors(groups, betas)
    n, m = model.Phi.shape[0], model.C.shape[0]

    def update(P):
        locals_post = []
        local_K = []
        for g, beta in zip(groups, betas):
            g = list(g)
            Pi = P / beta
            Ki = kalman_gain(Pi, model.C[g], model.Rd[np.ix_(g, g)])
            locals_post.append(joseph_update(Pi, Ki, model.C[g], model.Rd[np.ix_(g, g)]))
            local_K.append((g, Ki))
        Pf, weights = _information_fusion(locals_post)
        # x_f^+ = sum_i W_i (x^- + K_i nu_i) = x^- + sum_i W_i K_i nu_i  (sum_i W_i = I)
        K = np.zeros((n, m))
        for (g, Ki), W in zip(local_K, weights):
            K[:, g] += W @ Ki
        return K, Pf

    return _covariance_filter(model, P0, steps, name, update)


@dataclass
class FederatedNoReset:
    """Carlson federated filter without reset: L local filters on the full state, fused at the output.

    State per run: the L local prior estimates stacked, (runs, L n).  The fused estimate
    of step k is sum_i W_i,k x^_i,k with W_i,k = P_f,k P_i,k^-1 (prior covariances).
    """

    name: str
    model: DiscreteModel
    groups: list[list[int]]
    local_B: np.ndarray          # (steps, L, n, m_i max) padded: Phi K_i
    weights: np.ndarray          # (steps + 1, L, n, n)
    predicted_cov: np.ndarray    # (steps + 1, n, n) actual covariance of the fused estimate
    filter_cov: np.ndarray | None = None
    gains: np.ndarray | None = field(default=None)

    def init_state(self, runs: int) -> np.ndarray:
        return np.zeros((runs, len(self.groups), self.model.Phi.shape[0]))

    def estimate(self, state: np.ndarray, k: int) -> np.ndarray:
        return np.einsum("lij,rlj->ri", self.weights[k], state)

    def step(self, k: int, state: np.ndarray, z: np.ndarray) -> np.ndarray:
        out = np.empty_like(state)
        C, Phi = self.model.C, self.model.Phi
        for i, g in enumerate(self.groups):
            nu = z[:, g] - state[:, i] @ C[g].T
            out[:, i] = state[:, i] @ Phi.T + nu @ self.local_B[k, i, :, : len(g)].T
        return out


def federated_no_reset(model: DiscreteModel, P0: np.ndarray, groups: Sequence[Sequence[int]], steps: int,
                       betas: Sequence[float] | None = None, name: str = "federated") -> FederatedNoReset:
    betas = sharing_factors(groups, betas)
    L = len(groups)
    n = model.Phi.shape[0]
    mmax = max(len(g) for g in groups)
    local_B = np.zeros((steps, L, n, mmax))
    weights = np.empty((steps + 1, L, n, n))
    fused = np.empty((steps + 1, n, n))
    Ps = [P0 / b for b in betas]
    # joint actual error covariance of the stacked local errors
    J = np.kron(np.ones((L, L)), P0)
    Qjoint = np.kron(np.ones((L, L)), model.Qd)
    for k in range(steps + 1):
        Pf, W = _information_fusion(Ps)
        weights[k] = np.stack(W)
        Wcat = np.concatenate(W, axis=1)  # (n, L n)
        fused[k] = Wcat @ J @ Wcat.T
        if k == steps:
            break
        F = np.zeros((L * n, L * n))
        Nz = np.zeros((L * n, L * n))
        for i, (g, beta) in enumerate(zip(groups, betas)):
            g = list(g)
            Ci, Ri = model.C[g], model.Rd[np.ix_(g, g)]
            Ki = kalman_gain(Ps[i], Ci, Ri)
            local_B[k, i, :, : len(g)] = model.Phi @ Ki
            sl = slice(i * n, (i + 1) * n)
            F[sl, sl] = model.Phi @ (np.eye(n) - Ki @ Ci)
            Bi = model.Phi @ Ki
            Nz[sl, sl] = Bi @ Ri @ Bi.T
            P = model.Phi @ joseph_update(Ps[i], Ki, Ci, Ri) @ model.Phi.T + model.Qd / beta
            Ps[i] = 0.5 * (P + P.T)
        J = F @ J @ F.T + Qjoint + Nz
        J = 0.5 * (J + J.T)
    return FederatedNoReset(name, model, [list(g) for g in groups], local_B, weights, fused)
