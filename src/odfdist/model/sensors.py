"""Sensor error models of eq. (2-2): d s/dt = alpha s + w, w ~ N(0, q).

* random constant: alpha = 0, q = 0
* random walk:     alpha = 0, q > 0
* first-order Gauss-Markov: alpha = -1/tau, q = 2 sigma^2 / tau (stationary 1 sigma = sigma)

alpha is kept as an exact rational (``Fraction``) so that the exact observability
analysis sees equal time constants as exactly equal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

from ..errors import InputError

KINDS = ("random-constant", "random-walk", "gauss-markov")


def to_fraction(value, field: str) -> Fraction:
    """Parse an int, float, Fraction or string ('-1/20', '0.05') exactly.

    Floats go through their shortest decimal repr, so 0.05 means 1/20, as written.
    """
    if isinstance(value, bool):
        raise InputError(f"{field}: {value!r} is not a number")
    if isinstance(value, Fraction):
        return value
    if isinstance(value, int):
        return Fraction(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise InputError(f"{field}: {value!r} is not finite")
        return Fraction(repr(value))
    if isinstance(value, str):
        try:
            return Fraction(value.strip())
        except (ValueError, ZeroDivisionError):
            raise InputError(f"{field}: {value!r} is not a number or a fraction like -1/20") from None
    raise InputError(f"{field}: {value!r} is not a number")


@dataclass(frozen=True)
class SensorModel:
    """One sensor error state.

    alpha_per_s : exact rational pole, 1/s (alpha_I or beta_J of eq. 2-2).
    q : white-noise intensity driving the state, (state unit)^2 / s.
    sigma : 1-sigma magnitude, in the state's unit (ft/s^2 or m/s^2 for accelerometer
        biases, rad/s for gyro drifts): the initial 1 sigma and the scaling for numerics.
    """

    alpha_per_s: Fraction
    q: float
    sigma: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "alpha_per_s", to_fraction(self.alpha_per_s, "alpha_per_s"))
        for name in ("q", "sigma"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InputError(f"{name}: {value!r} is not a finite number")
        if self.q < 0:
            raise InputError(f"q: {self.q!r} must be >= 0")
        if self.sigma <= 0:
            raise InputError(f"sigma: {self.sigma!r} must be > 0")
        object.__setattr__(self, "q", float(self.q))
        object.__setattr__(self, "sigma", float(self.sigma))

    @classmethod
    def random_constant(cls, sigma: float) -> "SensorModel":
        return cls(Fraction(0), 0.0, sigma)

    @classmethod
    def random_walk(cls, sigma: float, q: float) -> "SensorModel":
        if q <= 0:
            raise InputError(f"q: {q!r} must be > 0 for a random walk (q = 0 is a random constant)")
        return cls(Fraction(0), q, sigma)

    @classmethod
    def gauss_markov(cls, sigma: float, tau_s, q: float | None = None) -> "SensorModel":
        tau = to_fraction(tau_s, "tau_s")
        if tau <= 0:
            raise InputError(f"tau_s: {tau_s!r} must be > 0 s")
        if q is None:
            q = 2.0 * float(sigma) ** 2 / float(tau)
        return cls(-1 / tau, q, sigma)

    @property
    def alpha(self) -> float:
        return float(self.alpha_per_s)

    @property
    def kind(self) -> str:
        if self.alpha_per_s < 0:
            return "gauss-markov"
        if self.alpha_per_s > 0:
            return "unstable-first-order"
        return "random-walk" if self.q > 0 else "random-constant"

    @property
    def tau_s(self) -> float | None:
        return float(-1 / self.alpha_per_s) if self.alpha_per_s < 0 else None

    def with_alpha(self, alpha_per_s) -> "SensorModel":
        """The same sensor with another pole; q and sigma kept."""
        return SensorModel(to_fraction(alpha_per_s, "alpha_per_s"), self.q, self.sigma)

    def with_q(self, q: float) -> "SensorModel":
        return SensorModel(self.alpha_per_s, q, self.sigma)

    def scaled(self, factor: float) -> "SensorModel":
        """The same sensor with its unit multiplied by ``factor`` (sigma by factor, q by factor^2)."""
        return SensorModel(self.alpha_per_s, self.q * factor**2, self.sigma * factor)
