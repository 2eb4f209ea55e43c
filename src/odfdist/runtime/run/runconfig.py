"""The run configuration the coordinator hands out, and its checks on receipt."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ...errors import InputError
from ...filters.distributed import check_mode
from ...model.partition import partition_states
from ...model.system import LinearStochasticSystem
from ..transport import wire

if TYPE_CHECKING:
    from ...filters.distributed import SubsystemFilter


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
        from ...filters.structured import DESIGNS

        if self.design not in DESIGNS:
            raise InputError(f"design: {self.design!r} is not one of {list(DESIGNS)}")
        if not isinstance(self.check_every, int) or self.check_every < 0:
            raise InputError(f"check_every: {self.check_every!r} must be an integer >= 0")
        # the decomposition's checks without its expansion (n~ x n~ matrices no receiver uses):
        # raises DecompositionError naming the problem
        partition_states(self.system, self.subsystems)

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


def state_space_noise(model: LinearStochasticSystem) -> LinearStochasticSystem:
    """The same model with its noise in state space, G = I and Q = W = G Q G^T (n x n): all a filter
    of it uses (its ARE and its discretization take W), and n x n instead of the full system's
    (p, p) noise intensity and (n, p) input."""
    n = model.n_states
    return LinearStochasticSystem(A=model.A, G=np.eye(n), Q=model.W, C=model.C, R=model.R,
                                  state_names=list(model.state_names), measurement_names=list(model.measurement_names),
                                  noise_names=[f"w_{name}" for name in model.state_names],
                                  state_scale=model.state_scale)


def subsystem_configs(parts: dict, config: RunConfig, filters: list | None = None) -> list[wire.SubsystemConfig]:
    """Every subsystem's own configuration (subsystem i at [i - 1]) from the coordinator's plan
    parts (filters.distributed.plan_parts): its blocks, its own model and its prior covariance; no
    gain (it solves its own in the gain phase, or receives its design's).  ``filters``: the
    subsystem filters already built from these parts (filters.distributed.build_subsystem)."""
    from ...filters.distributed import build_subsystem
    from ...filters.structured import complete_holders

    dec = parts["decomposition"]
    names = config.system.state_names
    complete = complete_holders(dec)
    out = []
    for i in range(config.n_subsystems):
        f = filters[i] if filters is not None else build_subsystem(parts, i, config.P0)
        S_i = f.state_idx
        out.append(wire.SubsystemConfig(
            index=i + 1, n_subsystems=config.n_subsystems, mode=config.mode, rate_hz=float(config.rate_hz),
            check_every=int(config.check_every), design=config.design, n_states=config.system.n_states,
            state_names=[names[t] for t in S_i], state_idx=[int(t) for t in S_i],
            meas_idx=[int(r) for r in f.meas_idx], measurement_scale=config.system.measurement_scale,
            model=wire.encode_system(state_space_noise(dec.subsystem_model(i))),
            C_local=f.C_local, Phi_local=f.Phi_local, B_local=f.B_local, inv_multiplicity=f.inv_multiplicity,
            complete=complete[i].astype(float),
            outbound=[[o.to, [int(a) for a in o.comp_src], wire.encode_array(o.Phi_comp),
                       wire.encode_array(o.B_corr)] for o in f.outbound],
            inbound_from=list(map(int, f.inbound_from)), P0=config.P0[np.ix_(S_i, S_i)],
            Phi_own=f.kalman.model.Phi if f.kalman is not None else np.zeros((0, 0)),
            Qd_own=f.kalman.model.Qd if f.kalman is not None else np.zeros((0, 0))))
    return out


@dataclass(frozen=True)
class SubsystemSetup:
    """A subsystem's configuration as received, checked: its filter (no gain yet), its own scaled
    model, and the run's settings it needs."""

    index: int
    n_subsystems: int
    mode: str
    rate_hz: float
    check_every: int
    design: str
    n_states: int
    state_names: tuple[str, ...]
    measurement_scale: np.ndarray
    model: LinearStochasticSystem
    complete: np.ndarray
    P0: np.ndarray
    filter: "SubsystemFilter"

    @property
    def n_measurements(self) -> int:
        return self.measurement_scale.shape[0]

    @classmethod
    def from_message(cls, msg: wire.Message) -> "SubsystemSetup":
        from ...filters.discrete import SubsystemKalman
        from ...filters.distributed import Outbound, SubsystemFilter
        from ...model.discretize import DiscreteModel

        b = msg.body

        def ints(field: str, value, limit: int) -> np.ndarray:
            if not isinstance(value, list) or not all(type(v) is int and 0 <= v < limit for v in value):
                raise wire.WireError("field", f"subsystem_config.{field}: not a list of ints in 0 .. {limit - 1}")
            return np.array(value, dtype=int)

        def shaped(field: str, arr: np.ndarray, shape: tuple) -> np.ndarray:
            if arr.shape != shape:
                raise wire.WireError("shape", f"subsystem_config.{field}: shape {arr.shape}, expected {shape}")
            return np.array(arr)

        try:
            check_mode(b.mode)
        except InputError as exc:
            raise wire.WireError("field", f"subsystem_config: {exc}") from None
        S_i = ints("state_idx", b.state_idx, b.n_states)
        m = b.measurement_scale.shape[0]
        M_i = ints("meas_idx", b.meas_idx, m)
        n_i = S_i.size
        model = wire.decode_system(b.model)
        if model.n_states != n_i or len(b.state_names) != n_i or not all(isinstance(x, str) for x in b.state_names):
            raise wire.WireError("shape", f"subsystem_config: a model of {model.n_states} states and "
                                          f"{len(b.state_names)} names for {n_i} states")
        outbound = []
        if not isinstance(b.outbound, list):
            raise wire.WireError("field", "subsystem_config.outbound: not a list")
        for entry in b.outbound:
            if not (isinstance(entry, list) and len(entry) == 4 and type(entry[0]) is int
                    and 0 <= entry[0] < b.n_subsystems):
                raise wire.WireError("field", f"subsystem_config.outbound: {str(entry)[:60]} is not "
                                              "[to, comp_src, Phi_comp, B_corr]")
            src = ints("outbound comp_src", entry[1], n_i)
            B_corr = wire.decode_array("subsystem_config.outbound B_corr", entry[3])
            n_j = B_corr.shape[0] if B_corr.ndim == 2 else -1
            Phi_comp = shaped("outbound Phi_comp", wire.decode_array("subsystem_config.outbound Phi_comp", entry[2]),
                              (n_j, src.size))
            outbound.append(Outbound(entry[0], src, Phi_comp, shaped("outbound B_corr", B_corr, (n_j, n_i))))
        inbound = ints("inbound_from", b.inbound_from, b.n_subsystems)
        P0 = shaped("P0", b.P0, (n_i, n_i))
        dt_s = 1.0 / b.rate_hz
        kalman = None
        if b.mode == "time-varying":   # its own discretized model, as filters.distributed.own_kalman builds it
            own = DiscreteModel(Phi=shaped("Phi_own", b.Phi_own, (n_i, n_i)), Qd=shaped("Qd_own", b.Qd_own, (n_i, n_i)),
                                M=np.zeros((0, 0)), C=model.C, Rd=model.R / dt_s, dt_s=dt_s)
            kalman = SubsystemKalman(own, P0)
        f = SubsystemFilter(
            index=b.index - 1, mode=b.mode, state_idx=S_i, meas_idx=M_i,
            C_local=shaped("C_local", b.C_local, (M_i.size, n_i)), Phi_local=shaped("Phi_local", b.Phi_local, (n_i, n_i)),
            B_local=shaped("B_local", b.B_local, (n_i, n_i)),
            inv_multiplicity=shaped("inv_multiplicity", b.inv_multiplicity, (n_i,)), outbound=outbound,
            inbound_from=inbound.tolist(), K_fixed=None,
            kalman=kalman, x=np.zeros(n_i))
        return cls(b.index, b.n_subsystems, b.mode, float(b.rate_hz), b.check_every, b.design, b.n_states,
                   tuple(b.state_names), np.array(b.measurement_scale), model,
                   shaped("complete", b.complete, (n_i,)) > 0.5, P0, f)
