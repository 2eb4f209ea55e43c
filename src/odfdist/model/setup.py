"""A scenario prepared for a run in time: natural and scaled systems, discrete model, P0."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .checks import check_int, run_steps
from .discretize import DiscreteModel, discretize
from .scenario import Scenario
from .system import LinearStochasticSystem


@dataclass
class AlignmentSetup:
    """The scenario prepared for simulation: natural and scaled systems, discrete model, P0."""

    scenario: Scenario
    system: LinearStochasticSystem       # natural units
    scaled: LinearStochasticSystem       # x_s = S^-1 x, z_s = N^-1 z
    model: DiscreteModel                 # of the scaled system, dt = 1 / rate_hz
    P0: np.ndarray                       # (n, n) scaled initial covariance
    rate_hz: float
    steps: int

    @property
    def S(self) -> np.ndarray:
        return self.system.state_scale

    @property
    def N(self) -> np.ndarray:
        return self.system.measurement_scale

    def to_scaled_gain(self, K: np.ndarray) -> np.ndarray:
        """A continuous gain K (n, m) in natural units -> S^-1 K N."""
        return K * self.N[None, :] / self.S[:, None]


def check_run_arguments(duration_s: float, rate_hz: float, runs: int = 1, *, names: dict[str, str] | None = None) -> int:
    """Validate a run's length and return its number of steps.

    names : the names the caller's user knows for ``duration_s``, ``rate_hz`` and ``runs``
    (the command line passes ``--duration-s`` ...); errors use them.
    """
    names = {"duration_s": "duration_s", "rate_hz": "rate_hz", "runs": "runs", **(names or {})}
    check_int(runs, names["runs"], minimum=1)
    return run_steps(duration_s, rate_hz, duration_name=names["duration_s"], rate_name=names["rate_hz"])


def prepare(scenario: Scenario, duration_s: float, rate_hz: float, runs: int = 1) -> AlignmentSetup:
    """Discretize the scenario's scaled system at 1 / rate_hz; P0 from its initial 1 sigma."""
    steps = check_run_arguments(duration_s, rate_hz, runs)
    system = scenario.system()
    scaled = system.scaled()
    model = discretize(scaled.A, scaled.W, scaled.C, scaled.R, 1.0 / rate_hz)
    return AlignmentSetup(scenario, system, scaled, model, initial_covariance(scenario, system), float(rate_hz), steps)


def initial_covariance(scenario: Scenario, system: LinearStochasticSystem) -> np.ndarray:
    """P0 (n, n) in the scaled coordinates: diag(initial 1 sigma / state scale)^2."""
    return np.diag((np.array(scenario.initial_sigma_vector()) / system.state_scale) ** 2)
