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
    Phi, Qd = van_loan(A, W, dt_s)
    return DiscreteModel(Phi=Phi, Qd=Qd, M=zoh_integral(A, dt_s), C=np.asarray(C, dtype=float),
                         Rd=np.asarray(R, dtype=float) / dt_s, dt_s=float(dt_s))


def discretize_transition(A, C, R, dt_s: float, integral: bool) -> DiscreteModel:
    """Phi (and, with ``integral``, M) alone: what a subsystem filter needs of the full system.
    Qd is left empty (0, 0) and so is M without ``integral``: the noise discretization (a
    2n x 2n exponential) is the dear part of :func:`discretize` at large n."""
    A = np.asarray(A, dtype=float)
    M = zoh_integral(A, dt_s) if integral else np.zeros((0, 0))
    return DiscreteModel(Phi=expm(A * dt_s), Qd=np.zeros((0, 0)), M=M, C=np.asarray(C, dtype=float),
                         Rd=np.asarray(R, dtype=float) / dt_s, dt_s=float(dt_s))
