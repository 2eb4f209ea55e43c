"""The filter algebraic Riccati equation (eq. 3-12), solved in scaled coordinates.

    A P + P A^T + W - P C^T R^-1 C P = 0,    K = P C^T R^-1,    W = G Q G^T

The states of the INS model span twelve orders of magnitude, so the equation is solved
for P_s = S^-1 P S^-1 with A_s = S^-1 A S, W_s = S^-1 W S^-1, C_s = N^-1 C S (S the
states' 1 sigma, N the measurements' noise 1 sigma), and the residual is checked there.

The solver is lean: one real Schur decomposition of the 2n x 2n Hamiltonian by LAPACK
directly (dgees, then dtrsen to put the stable eigenvalues first), the solution from one
LU solve, and the closed-loop eigenvalues read off the Schur form; none of the
general-purpose wrapper's balancing, extended pencil and argument handling, which
dominate at n = 10.  ``method="scipy"`` uses scipy.linalg.solve_continuous_are instead,
as an independent reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.linalg import lapack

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
    """(S, N, A_s, W_s, C_s, R_s) of the module docstring; ``scale`` None means S = 1."""
    N = np.sqrt(np.diag(R))
    Rs = R / N[:, None] / N[None, :]
    if scale is None:
        return np.ones(A.shape[0]), N, A, W, C / N[:, None], Rs
    S = np.asarray(scale, dtype=float)
    inv_S = 1.0 / S
    return S, N, A * S[None, :] * inv_S[:, None], W * inv_S[:, None] * inv_S[None, :], C * S[None, :] / N[:, None], Rs


def _solve_rs(Rs: np.ndarray, Cs: np.ndarray) -> np.ndarray:
    """R_s^-1 C_s (m, n): R_s has a unit diagonal, so a diagonal R needs no solve at all."""
    if np.count_nonzero(Rs) == Rs.shape[0]:
        return Cs
    c, x, info = lapack.dposv(Rs, Cs)
    if info != 0:
        raise ValueError(f"R: not positive definite (Cholesky failed at column {info})")
    return x


def _frobenius(M: np.ndarray) -> float:
    v = M.ravel()
    return math.sqrt(float(np.dot(v, v)))


_LWORK: dict[int, int] = {}


def _no_select(wr, wi):  # dgees needs a callback even when it does not sort
    return False


def ordered_stable_schur(H: np.ndarray):
    """Real Schur form of H with its stable eigenvalues first: (Z, wr of the leading block).

    One dgees without sorting (no Python callback per eigenvalue) and, if needed, one dtrsen
    to move the stable eigenvalues to the front; workspace sizes are cached per dimension.
    """
    n2 = H.shape[0]
    n = n2 // 2
    lwork = _LWORK.get(n2)
    if lwork is None:
        work = lapack.dgees(_no_select, H, compute_v=1, sort_t=0, lwork=-1)[5]
        lwork = _LWORK[n2] = max(int(work[0]), 3 * n2)
    T, _, wr, wi, Z, _, info = lapack.dgees(_no_select, np.array(H, order="F"), compute_v=1, sort_t=0,
                                            lwork=lwork, overwrite_a=1)
    if info != 0:
        raise RiccatiError(f"Schur decomposition of the Hamiltonian failed (LAPACK dgees info {info})")
    abs_wr = np.abs(wr)
    scale = max(float(abs_wr.max()), float(np.abs(wi).max()), 1e-300)
    if abs_wr.min() <= 1e-13 * scale:
        on_axis = abs_wr <= 1e-13 * scale
        raise RiccatiError(
            "no stabilizing solution: the Hamiltonian has eigenvalues on the imaginary axis "
            f"({[complex(a, b) for a, b in zip(wr[on_axis][:4], wi[on_axis][:4])]}); some mode is "
            "undetectable or has no noise input")
    stable_mask = wr < 0
    stable = np.count_nonzero(stable_mask)
    if stable != n:
        raise RiccatiError(f"no stabilizing solution: the Hamiltonian has {stable} stable eigenvalues, expected {n}")
    if np.count_nonzero(stable_mask[:n]) != n:
        T, Z, wr, wi, m, _, _, info = lapack.dtrsen(stable_mask.astype(np.int32), T, Z, job="N", overwrite_t=1,
                                                    overwrite_q=1)
        if info != 0 or m != n:
            raise RiccatiError(f"reordering the Schur form failed (LAPACK dtrsen info {info})")
    return Z, wr[:n]


def _hamiltonian_solve(As, Ws, CRC):
    n = As.shape[0]
    Z, stable_wr = ordered_stable_schur(_hamiltonian(As, Ws, CRC))
    # P = U21 U11^-1, i.e. U11^T P = U21^T
    lu, piv, Pt, info = lapack.dgesv(Z[:n, :n].T, Z[n:, :n].T)
    if info != 0:
        raise RiccatiError("no stabilizing solution: the stable subspace basis is singular")
    return 0.5 * (Pt.T + Pt), float(stable_wr.max())


def _hamiltonian(As, Ws, CRC) -> np.ndarray:
    """The (2n, 2n) Hamiltonian [[A^T, -C^T R^-1 C], [-W, -A]] (Fortran order, for LAPACK)."""
    n = As.shape[0]
    H = np.empty((2 * n, 2 * n), order="F")
    H[:n, :n] = As.T
    np.negative(CRC, out=H[:n, n:])
    np.negative(Ws, out=H[n:, :n])
    np.negative(As, out=H[n:, n:])
    return H


#: Hamiltonian dimension 2n from which the sign iteration inverts by dgetrs on the identity
#: instead of dgetri.  Measured (dgetri against dgetrs, ms), one BLAS thread: 0.85 / 1.21 at
#: 208, 6.1 / 7.3 at 416, 19.6 / 16.5 at 600, 70 / 37 at 832, 219 / 91 at 1,200; two threads:
#: 0.75 / 0.68 at 208, 5.5 / 3.9 at 416, 122 / 47 at 1,200.  From 400 on, so that a
#: multithreaded solve of 200 states and more (the bench's non-decomposed reference) gets the
#: faster one, at a cost of up to 20% in the inversion for one thread between 400 and 600.
INVERSE_BY_SOLVE_FROM = 400


def _sign_solve(As, Ws, CRC, tol: float = 1e-12, max_iterations: int = 60) -> np.ndarray:
    """P from the matrix sign function of the Hamiltonian (Newton iteration, determinant scaling).

    Z <- (Z / c + c Z^-1) / 2 converges to sign(H); the stable invariant subspace [I; P] is the
    null space of sign(H) + I (J. D. Roberts, 1971/1980).  Each step is one LU factorization
    and one inverse, BLAS-3 throughout, which beats the Schur method from a few tens of states.
    """
    n = As.shape[0]
    Z = _hamiltonian(As, Ws, CRC)
    N = 2 * n
    # Z^-1 from the LU factors: dgetri below INVERSE_BY_SOLVE_FROM, two triangular solves on
    # the identity (dgetrs, BLAS-3 trsm) from there, where dgetri falls far behind
    identity = np.asfortranarray(np.eye(N)) if N >= INVERSE_BY_SOLVE_FROM else None
    # below it, Z is updated in place through one step buffer: a 104-state solve 12.4 -> 10.5 ms
    step = np.empty_like(Z) if identity is None else None
    z_flat, step_flat = Z.ravel(order="K"), (step.ravel(order="K") if step is not None else None)
    scaling = True
    for _ in range(max_iterations):
        lu, piv, info = lapack.dgetrf(Z)
        if info != 0:
            raise RiccatiError("no stabilizing solution: the Hamiltonian is singular (an eigenvalue at 0)")
        c = float(np.exp(np.log(np.abs(np.diag(lu))).sum() / N)) if scaling else 1.0
        if identity is not None:
            inv, info = lapack.dgetrs(lu, piv, identity)
        else:
            inv, info = lapack.dgetri(lu, piv, overwrite_lu=1)
        if info != 0:
            raise RiccatiError("no stabilizing solution: sign iteration hit a singular matrix")
        if identity is None:
            # Z_next - Z = (c/2) Z^-1 + (1/(2c) - 1) Z, in place; relative change in the
            # Frobenius norm (one BLAS dot each, no temporaries)
            np.multiply(Z, 0.5 / c - 1.0, out=step)
            step += inv.__imul__(0.5 * c)
            Z += step
            change = math.sqrt(float(np.dot(step_flat, step_flat)) / float(np.dot(z_flat, z_flat)))
        else:
            # with new arrays each step: measured 1.9 s against 2.3 s in place at 2n = 1,600 (two
            # threads; the LU and the solves themselves run slower on the updated arrays, for a
            # reason not pinned down)
            Z_next = 0.5 * (Z / c + c * inv)
            change = np.abs(Z_next - Z).sum(axis=0).max() / np.abs(Z_next).sum(axis=0).max()
            Z = Z_next
        if change < 1e-2:
            scaling = False  # near convergence, plain Newton converges quadratically
        if change < tol:
            break
    else:
        raise RiccatiError(f"sign iteration did not converge in {max_iterations} steps "
                           "(eigenvalues of the Hamiltonian near the imaginary axis)")
    # (sign(H) + I) [I; P] = 0.  Its first block row, S12 P = -(S11 + I), determines P when S12
    # is well conditioned (the usual case); otherwise use both block rows in least squares.
    I = np.eye(n)
    lu, piv, info = lapack.dgetrf(Z[:n, n:])
    if info == 0:
        P, info = lapack.dgetrs(lu, piv, -(Z[:n, :n] + I))
        P = 0.5 * (P + P.T)
        if info == 0 and np.all(np.isfinite(P)) and \
                np.abs(Z[n:, :n] + (Z[n:, n:] + I) @ P).max() <= 1e-8 * max(1.0, np.abs(Z).max()):
            return P
    M = np.vstack([Z[:n, n:], Z[n:, n:] + I])
    rhs = -np.vstack([Z[:n, :n] + I, Z[n:, :n]])
    P = scipy.linalg.lstsq(M, rhs, lapack_driver="gelsy", check_finite=False)[0]
    return 0.5 * (P + P.T)


#: from this many states on, ``method="auto"`` uses the sign function (faster there, see docs/benchmarks.md)
SIGN_FROM_N = 48
METHODS = ("auto", "hamiltonian", "sign", "scipy")


def solve_filter_are(A, W, C, R, scale=None, method: str = "auto", check_stability: bool = True) -> RiccatiSolution:
    """Solve eq. (3-12) for P and K = P C^T R^-1.

    A (n, n), W = G Q G^T (n, n), C (m, n), R (m, m), scale (n,) the states' 1 sigma.
    method: "hamiltonian" (ordered Schur), "sign" (matrix sign function), "scipy"
    (scipy.linalg.solve_continuous_are), or "auto": Schur below SIGN_FROM_N states, the sign
    function from there (falling back to Schur if it does not converge).
    check_stability: the Schur method reads the closed-loop eigenvalues off the Schur form; the
    others compute eig(A - K C) unless this is False (then closed_loop_max_real is NaN).
    Raises RiccatiError if no stabilizing solution exists or the residual check fails.
    """
    if method not in METHODS:
        raise ValueError(f"method: {method!r} is not one of {list(METHODS)}")
    A, W, C, R = (np.asarray(M, dtype=float) for M in (A, W, C, R))
    n = A.shape[0]
    S, N, As, Ws, Cs, Rs = scaled_problem(A, W, C, R, scale)
    Rinv_Cs = _solve_rs(Rs, Cs)
    CRC = Cs.T @ Rinv_Cs
    max_real = None
    Ps = None
    if method == "auto" and n >= SIGN_FROM_N:
        try:
            Ps = _sign_solve(As, Ws, CRC)
        except RiccatiError:
            pass  # e.g. eigenvalues too near the imaginary axis: the Schur method decides
    elif method == "sign":
        Ps = _sign_solve(As, Ws, CRC)
    elif method == "scipy":
        try:
            Ps = scipy.linalg.solve_continuous_are(As.T, Cs.T, Ws, Rs)
            Ps = 0.5 * (Ps + Ps.T)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise RiccatiError(f"no stabilizing solution: {exc}") from None
    if Ps is None:  # "hamiltonian", or "auto" below SIGN_FROM_N states or after the sign method gave up
        # the closed-loop eigenvalues are the stable eigenvalues of the Hamiltonian
        Ps, max_real = _hamiltonian_solve(As, Ws, CRC)
    AP = As @ Ps
    PCRC = Ps @ CRC @ Ps
    res = AP + AP.T + Ws - PCRC  # Ps is symmetric, so P A^T = (A P)^T
    denom = 2 * _frobenius(AP) + _frobenius(Ws) + _frobenius(PCRC)
    residual = _frobenius(res) / denom if denom > 0 else _frobenius(res)
    if not residual < RESIDUAL_TOL:
        raise RiccatiError(f"ARE residual {residual:.3g} (scaled, relative) exceeds {RESIDUAL_TOL:g}")
    Ks = Ps @ Rinv_Cs.T
    if max_real is None:
        max_real = float(np.linalg.eigvals(As - Ks @ Cs).real.max()) if check_stability else float("nan")
    if max_real >= 0:
        raise RiccatiError(f"ARE solution is not stabilizing: max real part of eig(A - K C) is {max_real:.3g}")
    P = Ps * S[:, None] * S[None, :]
    K = Ks * S[:, None] / N[None, :]
    return RiccatiSolution(P=P, K=K, residual=residual, closed_loop_max_real=max_real)
