"""Truth simulation of a discretized system, vectorized across runs and seeded.

x_0 ~ N(0, P0), x_(k+1) = Phi x_k + w_k, z_k = C x_k + v_k, with w_k ~ N(0, Qd) and
v_k ~ N(0, Rd) (see :mod:`odfdist.model.discretize`).  One seed gives one sequence of
draws, so a run is reproducible and the distributed source can replay it step by step.
"""

from __future__ import annotations

from typing import Iterator

import numpy as np

from ..errors import InputError
from ..model.discretize import DiscreteModel


def psd_sqrt(M: np.ndarray) -> np.ndarray:
    """A factor L with L L^T = M for a symmetric positive semidefinite M (eigenvalues clipped at 0)."""
    S = M + M.T
    S *= 0.5
    w, V = np.linalg.eigh(S)
    del S
    V *= np.sqrt(np.clip(w, 0.0, None))[None, :]   # in place: one n x n array fewer at large n
    return V


class TruthSimulator:
    """Steps the truth of ``runs`` independent runs; ``x`` is (runs, n)."""

    def __init__(self, model: DiscreteModel, P0: np.ndarray, runs: int, seed: int) -> None:
        if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 1:
            raise InputError(f"runs: {runs!r} must be a positive integer")
        self.model = model
        self.rng = np.random.default_rng(seed)
        self._Lq = psd_sqrt(model.Qd)
        self._Lr = psd_sqrt(model.Rd)
        n = model.Phi.shape[0]
        self.x = self.rng.standard_normal((runs, n)) @ psd_sqrt(P0).T
        self.k = 0

    def measure(self) -> np.ndarray:
        """z_k (runs, m) for the current step."""
        v = self.rng.standard_normal((self.x.shape[0], self.model.C.shape[0]))
        return self.x @ self.model.C.T + v @ self._Lr.T

    def advance(self) -> None:
        w = self.rng.standard_normal(self.x.shape)
        self.x = self.x @ self.model.Phi.T + w @ self._Lq.T
        self.k += 1

    def measurements(self, steps: int) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """Yield (k, x_k, z_k) for k = 0 .. steps - 1, advancing after each."""
        for _ in range(steps):
            x = self.x
            z = self.measure()
            yield self.k, x, z
            self.advance()

    def block(self, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """The next ``steps`` steps at once: (x (steps, runs, n), z (steps, runs, m)) for k = this
        step .. + steps - 1, advancing past them.  The same draws, in the same order, as
        :meth:`measure` then :meth:`advance` step by step (v_k then w_k, one generator); the noise
        products are taken for the whole block at once, so the numbers equal the step-by-step ones
        to rounding (matrix products summed in another order), and only x_(k+1) = Phi x_k + w_k
        is a loop."""
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
            raise InputError(f"steps: {steps!r} must be a positive integer")
        runs, n = self.x.shape
        m = self.model.C.shape[0]
        draws = self.rng.standard_normal((steps, runs * (m + n)))
        v = draws[:, :runs * m].reshape(steps * runs, m) @ self._Lr.T
        w = (draws[:, runs * m:].reshape(steps * runs, n) @ self._Lq.T).reshape(steps, runs, n)
        x = np.empty((steps, runs, n))
        Phi_T = self.model.Phi.T
        state = self.x
        for k in range(steps):
            x[k] = state
            state = state @ Phi_T + w[k]
        self.x = state
        self.k += steps
        z = (x.reshape(steps * runs, n) @ self.model.C.T + v).reshape(steps, runs, m)
        return x, z
