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


#: from this many states the exponential and the noise and input integrals are taken by scaling and
#: doubling (n x n products, numpy alone), not from scipy's exponentials: at n = 800 the 2n x 2n Van
#: Loan block's exponential holds about ten 20 MB temporaries at once, the doubling a handful of 5 MB
#: ones, and a process that never loads scipy.linalg (a coordinator) keeps its BLAS out of memory
DOUBLING_FROM_N = 128
TAYLOR_TERMS = 14    # of the series over the first, short interval h (2 h |A|_1 <= 1/2)


def _doubling_interval(A: np.ndarray, dt_s: float) -> tuple[float, int]:
    """(h, j): the first interval h = dt / 2^j, s, with 2 h |A|_1 <= 1/2, and the doublings j."""
    if not dt_s > 0:
        raise InputError(f"dt_s: {dt_s!r} must be > 0")
    norm = float(np.abs(A).sum(axis=0).max()) * dt_s
    doublings = max(0, int(np.ceil(np.log2(max(4.0 * norm, 1e-300)))))
    return dt_s / 2.0 ** doublings, doublings


def by_doubling(A: np.ndarray, W: np.ndarray | None, dt_s: float, integral: bool = True
                ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """(Phi, Qd, M), each (n, n): Phi = e^(A dt), Qd = int_0^dt e^(A s) W e^(A^T s) ds (None for W
    None) and M = int_0^dt e^(A s) ds (None without ``integral``), by scaling and doubling, no
    exponential (the same matrices as scipy's expm and Van Loan's, to rounding that grows with the
    doublings):

    * on h = dt / 2^j with 2 h |A|_1 <= 1/2, their Taylor series, TAYLOR_TERMS terms each (the
      first neglected term below 1e-19 of the first):
      Phi(h) = sum_k (A h)^k / k!, Qd(h) = sum_k h^(k+1) / (k+1)! L^k(W) with L(X) = A X + X A^T
      (symmetric, so one product a term), M(h) = sum_k h^(k+1) / (k+1)! A^k;
    * j doublings, exact identities of the integrals: Qd(2h) = Qd(h) + Phi(h) Qd(h) Phi(h)^T,
      M(2h) = M(h) + Phi(h) M(h), Phi(2h) = Phi(h)^2.
    """
    A = np.asarray(A, dtype=float)
    h, doublings = _doubling_interval(A, dt_s)
    n = A.shape[0]
    Phi = np.eye(n)
    term = np.eye(n)              # (A h)^k / k!
    M = h * np.eye(n) if integral else None
    term_q = Qd = None
    if W is not None:
        W = np.asarray(W, dtype=float)
        term_q = 0.5 * (W + W.T)
        Qd = h * term_q
    for k in range(1, TAYLOR_TERMS):
        term = A @ term
        term *= h / k
        Phi += term
        if M is not None:
            M += term * (h / (k + 1))   # h^(k+1) A^k / (k+1)! = h (A h)^k / k! / (k + 1)
        if Qd is not None:
            AX = A @ term_q
            term_q = AX + AX.T
            term_q *= h / (k + 1)
            Qd += h * term_q
    del term, term_q
    for _ in range(doublings):
        if Qd is not None:
            Qd += (Phi @ Qd) @ Phi.T
        if M is not None:
            M += Phi @ M
        Phi = Phi @ Phi
    if Qd is not None:
        Qd += Qd.T
        Qd *= 0.5
    return Phi, Qd, M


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
    matrices by doubling (:func:`by_doubling`, n x n products only)."""
    A = np.asarray(A, dtype=float)
    if A.shape[0] < DOUBLING_FROM_N:
        Phi, Qd = van_loan(A, W, dt_s)
        M = zoh_integral(A, dt_s)
    else:
        Phi, Qd, M = by_doubling(A, W, dt_s)
    return DiscreteModel(Phi=Phi, Qd=Qd, M=M, C=np.asarray(C, dtype=float),
                         Rd=np.asarray(R, dtype=float) / dt_s, dt_s=float(dt_s))


def truth_model(A, W, C, R, dt_s: float) -> DiscreteModel:
    """Phi and Qd alone (M left empty, (0, 0)): what a truth simulation draws from, in n x n
    products only at any size (:func:`by_doubling` without the input integral); below
    DOUBLING_FROM_N states the same as :func:`discretize`."""
    A = np.asarray(A, dtype=float)
    if A.shape[0] < DOUBLING_FROM_N:
        Phi, Qd = van_loan(A, W, dt_s)
    else:
        Phi, Qd, _ = by_doubling(A, W, dt_s, integral=False)
    return DiscreteModel(Phi=Phi, Qd=Qd, M=np.zeros((0, 0)), C=np.asarray(C, dtype=float),
                         Rd=np.asarray(R, dtype=float) / dt_s, dt_s=float(dt_s))


def discretize_transition(A, C, R, dt_s: float, integral: bool) -> DiscreteModel:
    """Phi (and, with ``integral``, M) alone: what a subsystem filter needs of the full system.
    Qd is left empty (0, 0) and so is M without ``integral``: the noise discretization (a
    2n x 2n exponential) is the dear part of :func:`discretize` at large n."""
    A = np.asarray(A, dtype=float)
    if A.shape[0] >= DOUBLING_FROM_N:   # as discretize gives them at this size, numpy alone
        Phi, _, M = by_doubling(A, None, dt_s, integral)
    else:
        Phi, M = expm(A * dt_s), zoh_integral(A, dt_s) if integral else None
    return DiscreteModel(Phi=Phi, Qd=np.zeros((0, 0)), M=np.zeros((0, 0)) if M is None else M,
                         C=np.asarray(C, dtype=float), Rd=np.asarray(R, dtype=float) / dt_s, dt_s=float(dt_s))
