"""The filter algebraic Riccati equation (eq. 3-12), solved in scaled coordinates.

    A P + P A^T + W - P C^T R^-1 C P = 0,    K = P C^T R^-1,    W = G Q G^T

The states of the INS model span twelve orders of magnitude, so the equation is solved
for P_s = S^-1 P S^-1 with A_s = S^-1 A S, W_s = S^-1 W S^-1, C_s = N^-1 C S (S the
states' 1 sigma, N the measurements' noise 1 sigma), and the residual is checked there.

The solver is lean: one real Schur decomposition of the 2n x 2n Hamiltonian by LAPACK
directly (dgees, then dtrsen to put the stable eigenvalues first), the solution from one
LU solve, and the closed-loop eigenvalues read off the Schur form; none of the
general-purpose wrapper's balancing, extended pencil and argument handling, which
dominate at n = 10.  From DOUBLING_FROM_N states on, ``method="auto"`` uses the
structure-preserving doubling algorithm (numpy alone, n x n products and solves), then,
should it fail, the matrix sign function (Newton's iteration: on the symmetric J H below a
Hamiltonian of SYMMETRIC_SIGN_BELOW, by LU and triangular solves from there), then the
Schur method.  ``method="scipy"`` uses scipy.linalg.solve_continuous_are, as an
independent reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError, NumericalError

RESIDUAL_TOL = 1e-8


def load_lapack() -> None:
    """Import scipy.linalg.lapack and bind it as this module's ``lapack``.  A service that will solve
    an ARE (a fixed-mode subsystem, the bench's gain workers) calls it at set-up, so that its timed
    solve holds no import (0.3 to 0.6 s here); otherwise the first LAPACK call does."""
    global lapack
    from scipy.linalg import lapack


class _LapackOnFirstUse:
    """Stands for scipy.linalg.lapack until the first LAPACK call loads it (:func:`load_lapack`):
    a subsystem service that solves no ARE (time-varying mode) never loads scipy.linalg, 27 MB
    resident of a subsystem's 80 (docs/benchmarks.md)."""

    def __getattr__(self, name: str):
        load_lapack()
        return getattr(lapack, name)


lapack = _LapackOnFirstUse()


class RiccatiError(NumericalError):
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
    try:
        np.linalg.cholesky(Rs)
    except np.linalg.LinAlgError:
        raise InputError("R: not positive definite (its Cholesky factorization fails)") from None
    return np.linalg.solve(Rs, Cs)


def _frobenius(M: np.ndarray) -> float:
    v = M.ravel()
    return math.sqrt(float(np.dot(v, v)))


_LWORK: dict[int, int] = {}        # dgees workspace by Hamiltonian dimension
_SYTRF_LWORK: dict[int, int] = {}  # dsytrf workspace by Hamiltonian dimension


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


#: Hamiltonian dimension 2n below which the sign iteration runs on the symmetric J H.
#: Measured per step (ms; one BLAS thread): at 208, dsytrf + dsytri 1.1 against dgetrf +
#: dgetri 1.85 (dgetri alone 0.85 in a quieter minute); at 1,600, 309 against dgetrf +
#: dgetrs 298 (two threads 198 against 183): the symmetric inverse (dsytri, unblocked) falls
#: behind as the size grows, as dgetri does against dgetrs (0.85 / 1.21 ms at 208, 6.1 / 7.3
#: at 416, 70 / 37 at 832, 219 / 91 at 1,200).
SYMMETRIC_SIGN_BELOW = 400


def _log_abs_det_ldl(ldl: np.ndarray, ipiv: np.ndarray) -> float:
    """log |det W| from dsytrf's factors (upper storage): D has 1 x 1 and 2 x 2 blocks."""
    d = np.diag(ldl)
    in_block = np.zeros(d.shape[0], dtype=bool)
    total = 0.0
    neg = np.flatnonzero(ipiv < 0)  # 2 x 2 blocks: two consecutive equal negative entries
    for k in neg[::2]:
        a, b, c = ldl[k, k], ldl[k, k + 1], ldl[k + 1, k + 1]
        total += math.log(abs(a * c - b * b))
        in_block[k] = in_block[k + 1] = True
    return total + float(np.log(np.abs(d[~in_block])).sum())


_SINGULAR_HAMILTONIAN = "no stabilizing solution: the Hamiltonian is singular (an eigenvalue at 0)"
_SINGULAR_STEP = "no stabilizing solution: sign iteration hit a singular matrix"
_SINGULAR_DOUBLING = "doubling hit a singular matrix (gamma an eigenvalue, or no stabilizing solution)"


def _newton_until_converged(newton_step, tol: float, max_iterations: int) -> None:
    """Call ``newton_step(scaling)`` (it returns the relative change) until the change is below
    ``tol``; determinant scaling until the change is below 1e-2, where plain Newton converges
    quadratically."""
    scaling = True
    for _ in range(max_iterations):
        change = newton_step(scaling)
        if change < 1e-2:
            scaling = False
        if change < tol:
            return
    raise RiccatiError(f"sign iteration did not converge in {max_iterations} steps "
                       "(eigenvalues of the Hamiltonian near the imaginary axis)")


def _sign_iterate_symmetric(H: np.ndarray, tol: float, max_iterations: int) -> np.ndarray:
    """sign(H) for a Hamiltonian H (2n, 2n), iterating on the symmetric W = J H (R. Byers, 1987).

    With J = [[0, I], [-I, 0]], J Z^-1 = J W^-1 J, so Newton's step becomes
    W <- (W / c + c J W^-1 J) / 2 and each step is one symmetric indefinite factorization and
    inverse (dsytrf, dsytri: about half the flops of LU and inverse).  sign(H) = J^T W.
    """
    N = H.shape[0]
    n = N // 2
    W = np.empty((N, N), order="F")
    W[:n], W[n:] = H[n:], -H[:n]  # J H
    W = 0.5 * (W + W.T)
    lwork = _SYTRF_LWORK.get(N)
    if lwork is None:
        lwork = _SYTRF_LWORK[N] = max(int(lapack.dsytrf_lwork(N)[0]), N)
    # W and the step W_next - W are updated in place (small working set); V's lower triangle
    # is filled from its upper one through precomputed indices
    step = np.empty_like(W)
    w_flat, step_flat = W.ravel(order="K"), step.ravel(order="K")
    lower = np.tril_indices(N, -1)

    def newton_step(scaling: bool) -> float:
        nonlocal W, step  # both updated in place (+=): w_flat, step_flat stay views of them
        ldl, ipiv, info = lapack.dsytrf(W, lwork=lwork)
        if info != 0:
            raise RiccatiError(_SINGULAR_HAMILTONIAN)
        c = math.exp(_log_abs_det_ldl(ldl, ipiv) / N) if scaling else 1.0
        V, info = lapack.dsytri(ldl, ipiv, overwrite_a=1)  # W^-1, upper triangle
        if info != 0:
            raise RiccatiError(_SINGULAR_STEP)
        V[lower] = V.T[lower]
        # step = (c/2) J V J + (1/(2c) - 1) W, with J V J = [[-V22, V21], [V12, -V11]]
        half_c = 0.5 * c
        np.multiply(V[n:, n:], -half_c, out=step[:n, :n])
        np.multiply(V[n:, :n], half_c, out=step[:n, n:])
        np.multiply(V[:n, n:], half_c, out=step[n:, :n])
        np.multiply(V[:n, :n], -half_c, out=step[n:, n:])
        step += W * (0.5 / c - 1.0)
        W += step
        return math.sqrt(float(np.dot(step_flat, step_flat)) / float(np.dot(w_flat, w_flat)))

    _newton_until_converged(newton_step, tol, max_iterations)
    Z = np.empty_like(W)
    Z[:n], Z[n:] = -W[n:], W[:n]  # J^T W
    return Z


def _sign_iterate_lu(H: np.ndarray, tol: float, max_iterations: int) -> np.ndarray:
    """sign(H) by Newton's iteration Z <- (Z / c + c Z^-1) / 2 with LU (dgetrf) and Z^-1 by two
    triangular solves on the identity (dgetrs, BLAS-3 trsm)."""
    N = H.shape[0]
    Z = H
    identity = np.asfortranarray(np.eye(N))

    def newton_step(scaling: bool) -> float:
        nonlocal Z
        lu, piv, info = lapack.dgetrf(Z)
        if info != 0:
            raise RiccatiError(_SINGULAR_HAMILTONIAN)
        c = float(np.exp(np.log(np.abs(np.diag(lu))).sum() / N)) if scaling else 1.0
        inv, info = lapack.dgetrs(lu, piv, identity)
        if info != 0:
            raise RiccatiError(_SINGULAR_STEP)
        Z_next = 0.5 * (Z / c + c * inv)
        change = np.abs(Z_next - Z).sum(axis=0).max() / np.abs(Z_next).sum(axis=0).max()
        Z = Z_next
        return change

    _newton_until_converged(newton_step, tol, max_iterations)
    return Z



def _sign_solve(As, Ws, CRC, tol: float = 1e-12, max_iterations: int = 60) -> np.ndarray:
    """P from the matrix sign function of the Hamiltonian (Newton iteration, determinant scaling).

    Z <- (Z / c + c Z^-1) / 2 converges to sign(H); the stable invariant subspace [I; P] is the
    null space of sign(H) + I (J. D. Roberts, 1971/1980).  BLAS-3 throughout, which beats the
    Schur method from a few tens of states.  Below a Hamiltonian of SYMMETRIC_SIGN_BELOW the
    iteration runs on the symmetric J H (dsytrf + dsytri), from there by LU and triangular
    solves (dgetrf + dgetrs), the faster at each size (module constants).
    """
    n = As.shape[0]
    H = _hamiltonian(As, Ws, CRC)
    if 2 * n < SYMMETRIC_SIGN_BELOW:
        Z = _sign_iterate_symmetric(H, tol, max_iterations)
    else:
        Z = _sign_iterate_lu(H, tol, max_iterations)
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
    import scipy.linalg

    P = scipy.linalg.lstsq(M, rhs, lapack_driver="gelsy", check_finite=False)[0]
    return 0.5 * (P + P.T)


def _doubling_solve(As, Ws, CRC, tol: float = 1e-13, max_iterations: int = 40) -> np.ndarray:
    """P by the structure-preserving doubling algorithm, SDA (E. K.-W. Chu, H.-Y. Fan, W.-W. Lin,
    Linear Algebra Appl. 396, 2005, algorithm SDA-1), numpy alone.

    Eq. (3-12) in scaled coordinates is the CARE F^T P + P F - P G P + H = 0 with F = A_s^T,
    G = C_s^T R_s^-1 C_s, H = W_s.  The Cayley transform with gamma > 0 maps the closed-loop
    eigenvalues inside the unit circle; with F_g = F - gamma I and V = F_g^T + H F_g^-1 G,

        E_0 = I + 2 gamma (F_g + G F_g^-T H)^-1,  G_0 = 2 gamma F_g^-1 G V^-1,  H_0 = 2 gamma V^-1 H F_g^-1
        ((F_g + G F_g^-T H)^-1 = F_g^-1 - F_g^-1 G V^-1 H F_g^-1 by Woodbury: two n x n solves in all),

    then each doubling step (all n x n: one LU solve with 2n right-hand sides, six products)

        E <- E (I + G H)^-1 E,   G <- G + E (I + G H)^-1 G E^T,   H <- H + E^T H (I + G H)^-1 E

    squares the transformed closed-loop spectrum, so H -> P and E -> 0 quadratically.  Raises
    RiccatiError where a solve is singular, the iteration does not converge, or E does not
    vanish (an eigenvalue on the imaginary axis: no stabilizing solution).
    """
    n = As.shape[0]
    F, G, H = As.T, CRC, Ws
    I = np.eye(n)
    # gamma of the order of the closed-loop eigenvalues (the fewest steps there): the model's
    # own rates (||F||_F / sqrt(n), their root mean square for a normal F), or sqrt(w g), a
    # scalar integrator's closed loop, where the model has none; 1.1 x, so that gamma is not
    # itself an eigenvalue of F where F is a positive scalar or diagonal (F_g singular)
    gamma = 1.1 * max(_frobenius(F) / math.sqrt(n), float(np.abs(np.diag(F)).max()),
                      math.sqrt(_frobenius(H) * _frobenius(G)) / n, 1e-300)
    F_g = F - gamma * I
    try:
        inv_Fg_G = np.linalg.solve(F_g, np.hstack([I, G]))
        inv_Fg, Fg_G = inv_Fg_G[:, :n], inv_Fg_G[:, n:]                    # F_g^-1, F_g^-1 G
        H_inv_Fg = H @ inv_Fg
        V_solved = np.linalg.solve(F_g.T + H @ Fg_G, np.hstack([H_inv_Fg, I]))
    except np.linalg.LinAlgError:
        raise RiccatiError(_SINGULAR_DOUBLING) from None
    V_H, inv_V = V_solved[:, :n], V_solved[:, n:]                          # V^-1 H F_g^-1, V^-1
    E = I + 2.0 * gamma * (inv_Fg - Fg_G @ V_H)
    G = 2.0 * gamma * (Fg_G @ inv_V)
    H = 2.0 * gamma * V_H
    G, H = 0.5 * (G + G.T), 0.5 * (H + H.T)
    EG = np.empty((n, 2 * n))
    for _ in range(max_iterations):
        EG[:, :n], EG[:, n:] = E, G
        try:
            Z = np.linalg.solve(I + G @ H, EG)                              # (I + G H)^-1 [E, G]
        except np.linalg.LinAlgError:
            raise RiccatiError(_SINGULAR_DOUBLING) from None
        step = E.T @ (H @ Z[:, :n])
        G = G + E @ Z[:, n:] @ E.T
        E = E @ Z[:, :n]
        H = H + 0.5 * (step + step.T)
        G = 0.5 * (G + G.T)
        change, size = _frobenius(step), _frobenius(H)
        if not math.isfinite(change + size):
            raise RiccatiError("doubling diverged (eigenvalues of the Hamiltonian near the imaginary axis)")
        if change <= tol * size:
            if _frobenius(E) > 1e-6 * math.sqrt(n):
                raise RiccatiError("no stabilizing solution: doubling converged with E not vanishing "
                                   "(an eigenvalue on the imaginary axis)")
            return H
    raise RiccatiError(f"doubling did not converge in {max_iterations} steps "
                       "(eigenvalues of the Hamiltonian near the imaginary axis)")


def _residual(As, Ws, CRC, Ps) -> float:
    """||ARE(P_s)||_F relative to its terms (RiccatiSolution.residual)."""
    AP = As @ Ps
    PCRC = Ps @ CRC @ Ps
    res = AP + AP.T + Ws - PCRC  # Ps is symmetric, so P A^T = (A P)^T
    denom = 2 * _frobenius(AP) + _frobenius(Ws) + _frobenius(PCRC)
    return _frobenius(res) / denom if denom > 0 else _frobenius(res)


#: from this many states on, ``method="auto"`` uses the doubling algorithm, then the sign function
#: (both faster than the Schur method there, see docs/benchmarks.md); below, the Schur method
DOUBLING_FROM_N = 48
METHODS = ("auto", "hamiltonian", "doubling", "sign", "scipy")


def auto_needs_lapack(n_states: int) -> bool:
    """Whether ``method="auto"`` on n_states states starts with LAPACK (the Schur method): a service
    that will solve such an ARE loads it at set-up (:func:`load_lapack`); from DOUBLING_FROM_N
    states on it needs numpy alone unless the doubling algorithm fails."""
    return n_states < DOUBLING_FROM_N


def solve_filter_are(A, W, C, R, scale=None, method: str = "auto", check_stability: bool = True) -> RiccatiSolution:
    """Solve eq. (3-12) for P and K = P C^T R^-1.

    A (n, n), W = G Q G^T (n, n), C (m, n), R (m, m), scale (n,) the states' 1 sigma.
    method: "hamiltonian" (ordered Schur), "doubling" (SDA), "sign" (matrix sign function), "scipy"
    (scipy.linalg.solve_continuous_are), or "auto": Schur below DOUBLING_FROM_N states, from
    there doubling, then the sign function, then Schur, each tried where the one before fails
    (no convergence, or a residual above RESIDUAL_TOL).
    check_stability: the Schur method reads the closed-loop eigenvalues off the Schur form; the
    others compute eig(A - K C) unless this is False (then closed_loop_max_real is NaN).  The
    doubling and sign iterations converge to the stabilizing solution only (doubling checks that
    E vanishes, which it does as the Cayley-transformed closed loop's powers), so False skips an
    O(n^3) eigenvalue computation (a quarter of a 104-state solve), not the stability itself.
    Raises RiccatiError if no stabilizing solution exists or the residual check fails.
    """
    if method not in METHODS:
        raise InputError(f"method: {method!r} is not one of {list(METHODS)}")
    A, W, C, R = (np.asarray(M, dtype=float) for M in (A, W, C, R))
    n = A.shape[0]
    S, N, As, Ws, Cs, Rs = scaled_problem(A, W, C, R, scale)
    Rinv_Cs = _solve_rs(Rs, Cs)
    CRC = Cs.T @ Rinv_Cs
    max_real = residual = None
    Ps = None
    if method == "auto" and n >= DOUBLING_FROM_N:
        for iterative in (_doubling_solve, _sign_solve):
            try:
                Ps = iterative(As, Ws, CRC)
            except RiccatiError:
                continue  # e.g. eigenvalues too near the imaginary axis: the next method decides
            residual = _residual(As, Ws, CRC, Ps)
            if residual < RESIDUAL_TOL:
                break
            Ps = residual = None
    elif method == "doubling":
        Ps = _doubling_solve(As, Ws, CRC)
    elif method == "sign":
        Ps = _sign_solve(As, Ws, CRC)
    elif method == "scipy":
        import scipy.linalg

        try:
            Ps = scipy.linalg.solve_continuous_are(As.T, Cs.T, Ws, Rs)
            Ps = 0.5 * (Ps + Ps.T)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise RiccatiError(f"no stabilizing solution: {exc}") from None
    if Ps is None:  # "hamiltonian", or "auto" below DOUBLING_FROM_N states or after both iterations gave up
        # the closed-loop eigenvalues are the stable eigenvalues of the Hamiltonian
        Ps, max_real = _hamiltonian_solve(As, Ws, CRC)
    if residual is None:
        residual = _residual(As, Ws, CRC, Ps)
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
