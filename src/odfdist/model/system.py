"""Named linear stochastic systems.

    dx/dt = A x + G w,   z = C x + v,   E[w w^T] = Q delta(t),   E[v v^T] = R delta(t)

Every state, measurement and noise input carries a name, so that results can be
reported by name rather than by index.  Arguments are validated the way
python-control validates state-space data: a bad argument raises ``ValueError``
naming the field, the value seen and what was expected.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction
from typing import Sequence

import numpy as np

from ..errors import InputError

ExactMatrix = tuple[tuple[Fraction, ...], ...]


def exact_matrix(values) -> ExactMatrix:
    """Convert a 2-D array-like of numbers to a tuple-of-tuples of ``Fraction``.

    Floats are converted exactly (``Fraction(0.1)`` is the binary value of 0.1), so
    that an exact rank of the result is the exact rank of the matrix the float code
    uses.  Fractions and ints pass through unchanged.
    """
    rows = []
    for row in values:
        rows.append(tuple(v if isinstance(v, Fraction) else Fraction(v) for v in row))
    return tuple(rows)


@dataclass(frozen=True)
class ExactMatrices:
    """Rational versions of A (n, n), G (n, p), Q (p, p) and C (m, n)."""

    A: ExactMatrix
    G: ExactMatrix
    Q: ExactMatrix
    C: ExactMatrix


def _names(field_name: str, names: Sequence[str], expected: int | None = None) -> tuple[str, ...]:
    names = tuple(names)
    for name in names:
        if not isinstance(name, str) or not name:
            raise InputError(f"{field_name}: every name must be a non-empty string, got {name!r}")
    seen = set()
    for name in names:
        if name in seen:
            raise InputError(f"{field_name}: name {name!r} appears more than once in {list(names)}")
        seen.add(name)
    if expected is not None and len(names) != expected:
        raise InputError(f"{field_name}: {len(names)} names given, expected {expected}")
    return names


def _matrix(field_name: str, value, shape: tuple[int, int]) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{field_name}: not a numeric matrix ({exc})") from None
    if arr.ndim == 1 and 0 in shape:
        arr = arr.reshape(shape)
    if arr.ndim != 2 or arr.shape != shape:
        raise InputError(f"{field_name}: shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise InputError(f"{field_name}: entry {bad} is {arr[bad]!r}; entries must be finite")
    arr.setflags(write=False)
    return arr


def _check_covariance(field_name: str, M: np.ndarray, definite: bool) -> None:
    if M.size == 0:
        return
    asym = np.max(np.abs(M - M.T))
    if asym > 1e-12 * max(1.0, np.max(np.abs(M))):
        raise InputError(f"{field_name}: not symmetric (largest |M - M^T| = {asym:.3g})")
    eig = np.linalg.eigvalsh(M)
    floor = -1e-12 * max(1.0, float(np.max(np.abs(eig))))
    if definite and eig.min() <= 0:
        raise InputError(f"{field_name}: must be positive definite, smallest eigenvalue {eig.min():.6g}")
    if eig.min() < floor:
        raise InputError(f"{field_name}: must be positive semidefinite, smallest eigenvalue {eig.min():.6g}")


@dataclass(frozen=True)
class LinearStochasticSystem:
    """A continuous-time linear stochastic system with named states.

    Attributes
    ----------
    A : (n, n) state matrix, 1/s.
    G : (n, p) noise input matrix.
    Q : (p, p) process-noise intensity (power spectral density).
    C : (m, n) measurement matrix.
    R : (m, m) measurement-noise intensity, positive definite.
    state_names, measurement_names, noise_names : names, in matrix order.
    state_scale : (n,) a typical 1-sigma magnitude of each state, in its units.  The
        Riccati and Lyapunov solvers work in coordinates x_s = x / state_scale, because
        the INS states span twelve orders of magnitude.
    exact : optional rational A, G, Q, C for exact rank computations; when absent the
        float matrices are converted exactly.
    """

    A: np.ndarray
    G: np.ndarray
    Q: np.ndarray
    C: np.ndarray
    R: np.ndarray
    state_names: tuple[str, ...]
    measurement_names: tuple[str, ...]
    noise_names: tuple[str, ...]
    state_scale: np.ndarray | None = None
    exact: ExactMatrices | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        states = _names("state_names", self.state_names)
        n = len(states)
        if n == 0:
            raise InputError("state_names: a system needs at least one state")
        meas = _names("measurement_names", self.measurement_names)
        noises = _names("noise_names", self.noise_names)
        m, p = len(meas), len(noises)
        object.__setattr__(self, "state_names", states)
        object.__setattr__(self, "measurement_names", meas)
        object.__setattr__(self, "noise_names", noises)
        object.__setattr__(self, "A", _matrix("A", self.A, (n, n)))
        object.__setattr__(self, "G", _matrix("G", self.G, (n, p)))
        object.__setattr__(self, "Q", _matrix("Q", self.Q, (p, p)))
        object.__setattr__(self, "C", _matrix("C", self.C, (m, n)))
        object.__setattr__(self, "R", _matrix("R", self.R, (m, m)))
        _check_covariance("Q", self.Q, definite=False)
        _check_covariance("R", self.R, definite=True)
        if self.state_scale is None:
            scale = np.ones(n)
        else:
            scale = np.array(self.state_scale, dtype=float).reshape(-1)
            if scale.shape != (n,):
                raise InputError(f"state_scale: shape {scale.shape}, expected ({n},)")
            bad = np.flatnonzero(~(np.isfinite(scale) & (scale > 0)))
            if bad.size:
                i = int(bad[0])
                raise InputError(f"state_scale[{states[i]}] = {scale[i]!r}; must be a positive finite number")
        scale.setflags(write=False)
        object.__setattr__(self, "state_scale", scale)
        if self.exact is not None:
            for name, rows, cols in (("A", n, n), ("G", n, p), ("Q", p, p), ("C", m, n)):
                mat = getattr(self.exact, name)
                if len(mat) != rows or any(len(r) != cols for r in mat):
                    raise InputError(f"exact.{name}: shape does not match {name} {(rows, cols)}")

    @property
    def n_states(self) -> int:
        return len(self.state_names)

    @property
    def n_measurements(self) -> int:
        return len(self.measurement_names)

    @property
    def n_noises(self) -> int:
        return len(self.noise_names)

    @property
    def W(self) -> np.ndarray:
        """(n, n) process noise intensity in state space, G Q G^T."""
        return self.G @ self.Q @ self.G.T

    def exact_matrices(self) -> ExactMatrices:
        """Rational A, G, Q, C: the stored exact ones, or the floats converted exactly."""
        if self.exact is not None:
            return self.exact
        return ExactMatrices(exact_matrix(self.A), exact_matrix(self.G), exact_matrix(self.Q), exact_matrix(self.C))

    @property
    def measurement_scale(self) -> np.ndarray:
        """(m,) the measurements' noise 1 sigma per unit time, sqrt(R_ii)."""
        return np.sqrt(np.diag(self.R))

    def scaled(self) -> "LinearStochasticSystem":
        """The same system in x_s = S^-1 x, z_s = N^-1 z (S = diag(state_scale), N = diag(sqrt(R_ii))).

        A_s = S^-1 A S, G_s = S^-1 G, C_s = N^-1 C S, R_s = N^-1 R N^-1; Q unchanged;
        state_scale of the result is 1.  Ranks, stability and gains transform
        covariantly (K_s = S^-1 K N), so numerics can run here and be mapped back.
        """
        S, N = self.state_scale, self.measurement_scale
        if np.all(S == 1.0) and np.all(N == 1.0):
            return self   # already in these coordinates (the same numbers): no copy of a large system
        return LinearStochasticSystem(
            A=self.A * S[None, :] / S[:, None],
            G=self.G / S[:, None],
            Q=self.Q,
            C=self.C * S[None, :] / N[:, None],
            R=self.R / np.outer(N, N),
            state_names=self.state_names,
            measurement_names=self.measurement_names,
            noise_names=self.noise_names,
        )

    def state_index(self, names: str | Sequence[str]) -> int | list[int]:
        """Index of one state name, or the list of indices of several."""
        lookup = {s: i for i, s in enumerate(self.state_names)}
        if isinstance(names, str):
            names_list = [names]
        else:
            names_list = list(names)
        out = []
        for name in names_list:
            if name not in lookup:
                raise InputError(f"unknown state {name!r}; the system's states are {list(self.state_names)}")
            out.append(lookup[name])
        return out[0] if isinstance(names, str) else out

    def named(self, vector: Sequence[float]) -> dict[str, float]:
        """Map an (n,) vector to {state name: value}."""
        vector = np.asarray(vector, dtype=float).reshape(-1)
        if vector.shape != (self.n_states,):
            raise InputError(f"vector: shape {vector.shape}, expected ({self.n_states},)")
        return {s: float(v) for s, v in zip(self.state_names, vector)}
