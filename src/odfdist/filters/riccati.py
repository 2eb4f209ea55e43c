"""The filter algebraic Riccati equation (eq. 3-12), solved in scaled coordinates.

    A P + P A^T + W - P C^T R^-1 C P = 0,    K = P C^T R^-1,    W = G Q G^T

The states of the INS model span twelve orders of magnitude, so the equation is solved
for P_s = S^-1 P S^-1 with A_s = S^-1 A S, W_s = S^-1 W S^-1, C_s = N^-1 C S (S the
states' 1 sigma, N the measurements' noise 1 sigma), and the residual is checked there.

The solver is lean: one ordered real Schur decomposition of the 2n x 2n Hamiltonian,
with none of the general-purpose wrapper's balancing and argument handling (which
dominates at n = 10).  ``method="scipy"`` uses scipy.linalg.solve_continuous_are instead,
as an independent reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

RESIDUAL_TOL = 1e-8


class RiccatiError(ArithmeticError):
    """The ARE has no stabilizing solution, or the one found fails its residual check."""


@dataclass(frozen=True)
class RiccatiSolution:
    """P (n, n) steady-state error covariance, K (n, m) gain, in the system's units.

    residual : ||ARE(P_s)||_F / (||A_s P_s||_F + ||W_s||_F + ||P_s C_s^T C_s P_s||_F) in scaled coordinates.
    closed_loop_max_real : max real part of eig(A - K C), 1/s.
    """

    P: np.ndarray
    K: np.ndarray
    residual: float
    closed_loop_max_real: float


def scaled_problem(A, W, C, R, scale):
    S = np.asarray(scale, dtype=float)
    N = np.sqrt(np.diag(R))
    As = A * S[None, :] / S[:, None]
    Ws = W / np.outer(S, S)
    Cs = C * S[None, :] / N[:, None]
    Rs = R / np.outer(N, N)
    return S, N, As, Ws, Cs, Rs


def _hamiltonian_solve(As, Ws, Cs, Rs):
    n = As.shape[0]
    CRC = Cs.T @ np.linalg.solve(Rs, Cs)
    H = np.block([[As.T, -CRC], [-Ws, -As]])
    try:
        T, Z, sdim = scipy.linalg.schur(H, output="real", sort="lhp")
    except ValueError as exc:
        # LAPACK reorders and then re-checks signs; eigenvalues on (or within rounding of)
        # the imaginary axis make that check fail: there is no stabilizing solution.
        raise RiccatiError(f"no stabilizing solution: Hamiltonian eigenvalues on the imaginary axis ({exc})") from None
    if sdim != n:
        eig = np.linalg.eigvals(H)
        near_axis = eig[np.argsort(np.abs(eig.real))[:2]]
        raise RiccatiError(
            f"no stabilizing solution: the Hamiltonian has {sdim} stable eigenvalues, expected {n} "
            f"(eigenvalues nearest the imaginary axis: {near_axis}); some mode is undetectable "
            "or has no noise input on the imaginary axis"
        )
    U11, U21 = Z[:n, :n], Z[n:, :n]
    cond = np.linalg.cond(U11)
    if not np.isfinite(cond) or cond > 1e14:
        raise RiccatiError(f"no stabilizing solution: the stable subspace basis is singular (cond {cond:.3g})")
    Ps = np.linalg.solve(U11.T, U21.T).T
    return 0.5 * (Ps + Ps.T)


def solve_filter_are(A, W, C, R, scale=None, method: str = "hamiltonian") -> RiccatiSolution:
    """Solve eq. (3-12) for P and K = P C^T R^-1.

    A (n, n), W = G Q G^T (n, n), C (m, n), R (m, m), scale (n,) the states' 1 sigma.
    Raises RiccatiError if no stabilizing solution exists or the residual check fails.
    """
    A, W, C, R = (np.asarray(M, dtype=float) for M in (A, W, C, R))
    n = A.shape[0]
    scale = np.ones(n) if scale is None else scale
    S, N, As, Ws, Cs, Rs = scaled_problem(A, W, C, R, scale)
    if method == "hamiltonian":
        Ps = _hamiltonian_solve(As, Ws, Cs, Rs)
    elif method == "scipy":
        try:
            Ps = scipy.linalg.solve_continuous_are(As.T, Cs.T, Ws, Rs)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise RiccatiError(f"no stabilizing solution: {exc}") from None
    else:
        raise ValueError(f"method: {method!r} is not 'hamiltonian' or 'scipy'")
    Rinv_Cs = np.linalg.solve(Rs, Cs)
    PCRC = Ps @ Cs.T @ Rinv_Cs @ Ps
    res = As @ Ps + Ps @ As.T + Ws - PCRC
    denom = 2 * np.linalg.norm(As @ Ps) + np.linalg.norm(Ws) + np.linalg.norm(PCRC)
    residual = float(np.linalg.norm(res) / denom) if denom > 0 else float(np.linalg.norm(res))
    if not residual < RESIDUAL_TOL:
        raise RiccatiError(f"ARE residual {residual:.3g} (scaled, relative) exceeds {RESIDUAL_TOL:g}")
    Ks = Ps @ Rinv_Cs.T
    closed = np.linalg.eigvals(As - Ks @ Cs)
    max_real = float(closed.real.max())
    if not max_real < 0:
        raise RiccatiError(f"ARE solution is not stabilizing: max real part of eig(A - K C) is {max_real:.3g}")
    P = Ps * np.outer(S, S)
    K = Ks * S[:, None] / N[None, :]
    return RiccatiSolution(P=P, K=K, residual=residual, closed_loop_max_real=max_real)
