"""Exact discretization of a continuous linear stochastic system (Van Loan).

For dx/dt = A x + G w with E[w w^T] = Q delta and a sample interval dt:

    x_{k+1} = Phi x_k + w_k,   Phi = e^(A dt),   Qd = cov(w_k) = int_0^dt e^(A s) W e^(A^T s) ds

with W = G Q G^T, both from one matrix exponential (C. F. Van Loan, "Computing integrals
involving the matrix exponential", IEEE TAC 1978).  The zero-order-hold input integral
M = int_0^dt e^(A s) ds discretizes a piecewise-constant input.  Continuous measurement
noise of intensity R, averaged over a sample interval, has covariance R / dt.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError


def expm(M: np.ndarray) -> np.ndarray:
    """scipy.linalg.expm, imported here at the first call: a subsystem service, which receives its
    discretized model, then never loads scipy.linalg."""
    import scipy.linalg

    return scipy.linalg.expm(M)


def van_loan(A: np.ndarray, W: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Qd), both (n, n), for A (n, n), W = G Q G^T (n, n) and dt_s > 0."""
    A = np.asarray(A, dtype=float)
    W = np.asarray(W, dtype=float)
    n = A.shape[0]
    if not dt_s > 0:
        raise InputError(f"dt_s: {dt_s!r} must be > 0")
    block = np.zeros((2 * n, 2 * n))
    block[:n, :n] = -A
    block[:n, n:] = W
    block[n:, n:] = A.T
    E = expm(block * dt_s)
    # e^(A dt) on its own is more accurate than the transposed corner of the big exponential
    Phi = expm(A * dt_s)
    Qd = Phi @ E[:n, n:]
    return Phi, 0.5 * (Qd + Qd.T)


#: from this many states the noise and input integrals are taken by doubling (n x n products), not
#: from an exponential of the 2n x 2n Van Loan block: at n = 800 that block's exponential holds about
#: ten 20 MB temporaries at once, the doubling a handful of 5 MB ones
DOUBLING_FROM_N = 128
TAYLOR_TERMS = 14    # of the integrals over the first, short interval h (2 h |A|_1 <= 1/2)


def integrals_by_doubling(A: np.ndarray, W: np.ndarray | None, dt_s: float) -> tuple[np.ndarray | None, np.ndarray]:
    """(Qd, M), both (n, n): Qd = int_0^dt e^(A s) W e^(A^T s) ds (None for W None: M alone) and
    M = int_0^dt e^(A s) ds, by scaling and doubling (the same integrals as Van Loan's
    exponentials, to rounding):

    * on h = dt / 2^j with 2 h |A|_1 <= 1/2, their Taylor series, TAYLOR_TERMS terms each:
      Qd(h) = sum_k h^(k+1) / (k+1)! L^k(W) with L(X) = A X + X A^T (symmetric, so one product a
      term), M(h) = sum_k h^(k+1) / (k+1)! A^k (the first neglected term is below 1e-17 of the first);
    * j doublings, exact identities of the integrals: Qd(2h) = Qd(h) + Phi(h) Qd(h) Phi(h)^T,
      M(2h) = M(h) + Phi(h) M(h), Phi(2h) = Phi(h)^2, with Phi(h) = e^(A h).
    """
    A = np.asarray(A, dtype=float)
    h, doublings = _doubling_interval(A, dt_s)
    n = A.shape[0]
    Phi = expm(A * h)   # first, so that its temporaries are gone before the series' arrays exist
    term_m = np.eye(n)
    M = h * term_m
    term_q = Qd = None
    if W is not None:
        W = np.asarray(W, dtype=float)
        term_q = 0.5 * (W + W.T)
        Qd = h * term_q
    for k in range(1, TAYLOR_TERMS):
        term_m = (A @ term_m) * (h / (k + 1))
        M += h * term_m
        if Qd is not None:
            AX = A @ term_q
            term_q = (AX + AX.T) * (h / (k + 1))
            Qd += h * term_q
    del term_q, term_m
    for _ in range(doublings):
        if Qd is not None:
            Qd = Qd + Phi @ Qd @ Phi.T
        M = M + Phi @ M
        Phi = Phi @ Phi
    return (None if Qd is None else 0.5 * (Qd + Qd.T)), M


def _doubling_interval(A: np.ndarray, dt_s: float) -> tuple[float, int]:
    """(h, j): the first interval h = dt / 2^j, s, with 2 h |A|_1 <= 1/2, and the doublings j."""
    if not dt_s > 0:
        raise InputError(f"dt_s: {dt_s!r} must be > 0")
    norm = float(np.abs(A).sum(axis=0).max()) * dt_s
    doublings = max(0, int(np.ceil(np.log2(max(4.0 * norm, 1e-300)))))
    return dt_s / 2.0 ** doublings, doublings


def noise_by_doubling(A: np.ndarray, W: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Qd), both (n, n), by the scaling and doubling of :func:`integrals_by_doubling` with no
    exponential at all: Phi(h) = sum_k (A h)^k / k! over the same first interval (TAYLOR_TERMS terms,
    the first neglected one below 1e-19 of the first), Phi(2h) = Phi(h)^2.  Equal to expm(A dt) and
    Van Loan's Qd to rounding; what a truth simulation needs, in a handful of n x n arrays (scipy's
    expm of an 800-state A holds about nine of them at once, 44 MB)."""
    A = np.asarray(A, dtype=float)
    h, doublings = _doubling_interval(A, dt_s)
    n = A.shape[0]
    Phi = np.eye(n)
    term_p = np.eye(n)
    term_q = 0.5 * (np.asarray(W, dtype=float) + np.asarray(W, dtype=float).T)
    Qd = h * term_q
    for k in range(1, TAYLOR_TERMS):
        term_p = A @ term_p
        term_p *= h / k
        Phi += term_p
        AX = A @ term_q
        term_q = AX + AX.T
        term_q *= h / (k + 1)
        Qd += h * term_q
    del term_p, term_q, AX
    for _ in range(doublings):
        Qd += (Phi @ Qd) @ Phi.T     # Qd(2h) = Qd(h) + Phi(h) Qd(h) Phi(h)^T
        Phi = Phi @ Phi
    Qd += Qd.T
    Qd *= 0.5
    return Phi, Qd


def zoh_integral(A: np.ndarray, dt_s: float) -> np.ndarray:
    """M = int_0^dt e^(A s) ds, (n, n)."""
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    block = np.zeros((2 * n, 2 * n))
    block[:n, :n] = A
    block[:n, n:] = np.eye(n)
    return expm(block * dt_s)[:n, n:]


@dataclass(frozen=True)
class DiscreteModel:
    """x_{k+1} = Phi x_k + w_k, z_k = C x_k + v_k; cov(w_k) = Qd, cov(v_k) = Rd = R / dt.

    M is the zero-order-hold integral, used to discretize eq. (3-15)'s gain input.
    """

    Phi: np.ndarray
    Qd: np.ndarray
    M: np.ndarray
    C: np.ndarray
    Rd: np.ndarray
    dt_s: float


def discretize(A, W, C, R, dt_s: float) -> DiscreteModel:
    """The exact discrete model: Van Loan's exponentials, or from DOUBLING_FROM_N states the same
    integrals by doubling (:func:`integrals_by_doubling`, n x n products only)."""
    A = np.asarray(A, dtype=float)
    if A.shape[0] < DOUBLING_FROM_N:
        Phi, Qd = van_loan(A, W, dt_s)
        M = zoh_integral(A, dt_s)
    else:
        Qd, M = integrals_by_doubling(A, W, dt_s)
        Phi = expm(A * dt_s)
    return DiscreteModel(Phi=Phi, Qd=Qd, M=M, C=np.asarray(C, dtype=float),
                         Rd=np.asarray(R, dtype=float) / dt_s, dt_s=float(dt_s))


def truth_model(A, W, C, R, dt_s: float) -> DiscreteModel:
    """Phi and Qd alone (M left empty, (0, 0)): what a truth simulation draws from, in n x n
    products only at any size (:func:`noise_by_doubling`); below DOUBLING_FROM_N states the same as
    :func:`discretize`."""
    A = np.asarray(A, dtype=float)
    if A.shape[0] < DOUBLING_FROM_N:
        Phi, Qd = van_loan(A, W, dt_s)
    else:
        Phi, Qd = noise_by_doubling(A, W, dt_s)
    return DiscreteModel(Phi=Phi, Qd=Qd, M=np.zeros((0, 0)), C=np.asarray(C, dtype=float),
                         Rd=np.asarray(R, dtype=float) / dt_s, dt_s=float(dt_s))


def discretize_transition(A, C, R, dt_s: float, integral: bool) -> DiscreteModel:
    """Phi (and, with ``integral``, M) alone: what a subsystem filter needs of the full system.
    Qd is left empty (0, 0) and so is M without ``integral``: the noise discretization (a
    2n x 2n exponential) is the dear part of :func:`discretize` at large n."""
    A = np.asarray(A, dtype=float)
    if not integral:
        M = np.zeros((0, 0))
    elif A.shape[0] < DOUBLING_FROM_N:
        M = zoh_integral(A, dt_s)
    else:   # the doubling's M, as discretize gives it at this size
        M = integrals_by_doubling(A, None, dt_s)[1]
    return DiscreteModel(Phi=expm(A * dt_s), Qd=np.zeros((0, 0)), M=M, C=np.asarray(C, dtype=float),
                         Rd=np.asarray(R, dtype=float) / dt_s, dt_s=float(dt_s))
