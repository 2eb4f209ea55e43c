"""The run configuration the coordinator hands out, and its checks on receipt."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..decomposition.overlapping import decompose
from ..errors import InputError
from ..filters.distributed import check_mode
from ..model.system import LinearStochasticSystem
from . import wire


@dataclass(frozen=True)
class RunConfig:
    """system: natural units; P0: (n, n) initial covariance in scaled coordinates;
    subsystems: state names of each subsystem (1-based subsystem i is subsystems[i - 1])."""

    system: LinearStochasticSystem
    P0: np.ndarray
    subsystems: tuple[tuple[str, ...], ...]
    mode: str
    rate_hz: float
    steps: int
    seed: int
    scenario: str
    imu: dict = field(default_factory=dict)   # ImuSpec.to_dict() of an IMU run; empty: simulated
    check_every: int = 1   # the coordinator checks every N-th step against the centralized update; 0: none
    design: str = "paper"  # the ODF gain design in fixed mode (filters.structured.DESIGNS)

    def __post_init__(self) -> None:
        check_mode(self.mode)
        n = self.system.n_states
        if self.P0.shape != (n, n):
            raise InputError(f"P0: shape {self.P0.shape}, expected {(n, n)}")
        if not self.rate_hz > 0:
            raise InputError(f"rate_hz: {self.rate_hz!r} must be > 0")
        if self.steps < 1:
            raise InputError(f"steps: {self.steps!r} must be >= 1")
        from ..filters.structured import DESIGNS

        if self.design not in DESIGNS:
            raise InputError(f"design: {self.design!r} is not one of {list(DESIGNS)}")
        if not isinstance(self.check_every, int) or self.check_every < 0:
            raise InputError(f"check_every: {self.check_every!r} must be an integer >= 0")
        decompose(self.system, self.subsystems)  # raises DecompositionError naming the problem

    @property
    def n_subsystems(self) -> int:
        return len(self.subsystems)

    def message(self) -> wire.Config:
        return wire.Config(wire.encode_system(self.system), self.P0, [list(s) for s in self.subsystems], self.mode,
                           float(self.rate_hz), int(self.steps), int(self.seed), self.scenario, dict(self.imu),
                           int(self.check_every), self.design)

    @classmethod
    def from_message(cls, msg: wire.Message) -> "RunConfig":
        b = msg.body
        system = wire.decode_system(b.system)
        n = system.n_states
        if b.P0.shape != (n, n):
            raise wire.WireError("shape", f"config.P0: shape {b.P0.shape}, expected {(n, n)}")
        subs = b.subsystems
        if not all(isinstance(s, list) and all(isinstance(x, str) for x in s) for s in subs):
            raise wire.WireError("field", f"config.subsystems: {subs!r} is not a list of state-name lists")
        try:
            return cls(system, np.array(b.P0), tuple(tuple(s) for s in subs), b.mode, float(b.rate_hz),
                       b.steps, b.seed, b.scenario, b.imu, b.check_every, b.design)
        except InputError as exc:
            raise wire.WireError("field", f"config: {exc}") from None
