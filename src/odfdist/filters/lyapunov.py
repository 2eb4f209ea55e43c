"""Actual steady-state error covariance of a fixed-gain filter.

For d x^/dt = (A - K C) x^ + K z (eq. 3-15), the error e = x - x^ obeys
de/dt = (A - K C) e + G w - K v, so its steady-state covariance solves

    (A - K C) P + P (A - K C)^T + G Q G^T + K R K^T = 0.

Solved in the same scaled coordinates as the Riccati equation, residual checked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import NumericalError

RESIDUAL_TOL = 1e-8


class UnstableFilterError(NumericalError):
    """A - K C is not Hurwitz: the filter has no steady-state error covariance."""


@dataclass(frozen=True)
class ErrorCovariance:
    P: np.ndarray                 # (n, n) in the system's units
    closed_loop_max_real: float   # 1/s
    residual: float               # scaled, relative

    @property
    def rms(self) -> np.ndarray:
        """(n,) steady-state 1 sigma of each state's error."""
        return np.sqrt(np.clip(np.diag(self.P), 0.0, None))


def fixed_gain_error_covariance(A, K, C, W, R, scale=None) -> ErrorCovariance:
    """A (n, n), K (n, m), C (m, n), W = G Q G^T (n, n), R (m, m), scale (n,) the states' 1 sigma."""
    import scipy.linalg  # here: importing this module (a subsystem service does) loads no scipy

    A, K, C, W, R = (np.asarray(M, dtype=float) for M in (A, K, C, W, R))
    n = A.shape[0]
    S = np.ones(n) if scale is None else np.asarray(scale, dtype=float)
    F = A - K @ C
    Fs = F * S[None, :] / S[:, None]
    closed = np.linalg.eigvals(Fs)
    max_real = float(closed.real.max())
    if not max_real < 0:
        raise UnstableFilterError(f"A - K C is not stable: max real part of its eigenvalues is {max_real:.3g} 1/s")
    Ks = K / S[:, None]
    Ds = W / np.outer(S, S) + Ks @ R @ Ks.T
    Ps = scipy.linalg.solve_continuous_lyapunov(Fs, -Ds)
    Ps = 0.5 * (Ps + Ps.T)
    res = Fs @ Ps + Ps @ Fs.T + Ds
    denom = 2 * np.linalg.norm(Fs @ Ps) + np.linalg.norm(Ds)
    residual = float(np.linalg.norm(res) / denom) if denom > 0 else float(np.linalg.norm(res))
    if not residual < RESIDUAL_TOL:
        raise ArithmeticError(f"Lyapunov residual {residual:.3g} (scaled, relative) exceeds {RESIDUAL_TOL:g}")
    return ErrorCovariance(P=Ps * np.outer(S, S), closed_loop_max_real=max_real, residual=residual)
