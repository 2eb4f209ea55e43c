"""The message schemas: one frozen dataclass a message body (its fields and their types are the
schema), the checks of arrays, scalars and steps, the received :class:`Message`, the error every
layer raises (:class:`WireError`) and how a linear system travels in a configuration."""

from __future__ import annotations

import dataclasses
import enum
import math
import typing
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping

import numpy as np

from ....errors import InputError

SCHEMA_VERSION = 3   # 2: an array may travel sparse (SPARSE_KEYS); 3: a MotionEpoch's steps each with its length
ENVELOPE_KEYS = ("v", "type", "run", "step", "sender", "t_ns", "body")
ENVELOPE_SET = frozenset(ENVELOPE_KEYS)
ARRAY_KEYS = frozenset(("shape", "dtype", "data"))
SPARSE_KEYS = frozenset(("shape", "dtype", "index", "data"))   # data: the non-zeros at the flat indices
SPARSE_FROM = 4096            # arrays of this many elements or more travel sparse where under SPARSE_SHARE is non-zero
SPARSE_SHARE = 0.25
SPARSE_MAX_ELEMENTS = 1 << 26   # a sparse array's dense size at most (512 MB of floats): its shape cannot make a receiver allocate more
MAX_STEP = 2**53   # steps beyond this are absurd (and lose precision in JSON reports)
STEP_WINDOW = 256  # receivers reject messages for steps further ahead of their own (bounded buffers)


class WireError(InputError):
    """A received message was rejected; ``reason`` is a short code for counting."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class Command(str, enum.Enum):
    """What a control message tells every service."""

    START = "start"   # begin (or resume) at the message's step
    STOP = "stop"     # the run is over: report counters and exit
    ACK = "ack"       # step k is complete: the source sends z_(k+1)


class ServiceState(str, enum.Enum):
    READY = "ready"   # configured, waiting for start (repeated until the run starts)
    DONE = "done"     # stopped; ``detail`` holds the final counters


# ------------------------------------------------------------------ message bodies
@dataclass(frozen=True)
class Config:
    TYPE: ClassVar[str] = "config"
    system: dict          # encode_system() of the run's system, natural units
    P0: np.ndarray        # (n, n) initial covariance, scaled coordinates
    subsystems: list      # state names of each subsystem, 1-based subsystem i is subsystems[i - 1]
    mode: str             # "fixed" | "time-varying"
    rate_hz: float
    steps: int
    seed: int
    scenario: str
    imu: dict             # the IMU log the source replays (ImuSpec.to_dict()); empty: a simulated run
    check_every: int = 1  # the coordinator checks every N-th step (0: none); subsystems attach their gain there
    design: str = "paper"  # the ODF gain design (fixed mode): paper, structured, weighted


@dataclass(frozen=True)
class SubsystemConfig:
    """What subsystem i needs of the run, and nothing of the full system's matrices: its blocks
    (scaled), its own model, its prior covariance.  Built by the coordinator
    (runconfig.subsystem_config)."""

    TYPE: ClassVar[str] = "subsystem_config"
    index: int            # 1-based
    n_subsystems: int
    mode: str
    rate_hz: float
    check_every: int
    design: str
    n_states: int         # the full system's n
    state_names: list     # S_i's state names
    state_idx: list       # S_i in the full system
    meas_idx: list        # M_i
    measurement_scale: np.ndarray   # (m,) the full system's N: z_scaled = z / N
    model: dict           # encode_system() of its own scaled model (A~_ii, G~_i, Q~_i, C~_i, R~_i)
    C_local: np.ndarray   # (m_i, n_i) C[M_i, S_i]
    Phi_local: np.ndarray  # (n_i, n_i) Phi[S_i, S_i]
    B_local: np.ndarray   # (n_i, n_i) B[S_i, S_i]
    inv_multiplicity: np.ndarray   # (n_i,)
    complete: np.ndarray  # (n_i,) 1 where it holds every driver of the state (the weighted design)
    outbound: list        # [[to (0-based), comp_src (list), Phi_comp (array), B_corr (array)], ...]
    inbound_from: list    # 0-based subsystems that send to this one
    P0: np.ndarray        # (n_i, n_i) its block of the initial covariance, scaled
    Phi_own: np.ndarray   # (n_i, n_i) its own model discretized at the run's rate (time-varying; (0, 0) fixed)
    Qd_own: np.ndarray    # (n_i, n_i) ... and its process noise: the service then needs no matrix exponential


@dataclass(frozen=True)
class Status:
    TYPE: ClassVar[str] = "status"
    state: ServiceState
    pid: int
    detail: dict          # ready: states, gain_time_s, index, step; done: the service's counters


@dataclass(frozen=True)
class Control:
    TYPE: ClassVar[str] = "control"
    command: Command


@dataclass(frozen=True)
class Measurement:
    TYPE: ClassVar[str] = "measurement"
    z: np.ndarray         # (m,) in the system's units
    t_s: float            # the data time of z_k, s (the log's time for a recorded run)


@dataclass(frozen=True)
class Exchange:
    TYPE: ClassVar[str] = "exchange"
    to: int               # the receiving subsystem, 1-based
    # (n_to,) scaled: Phi[S_to, T] x^[T] + B[S_to, S_from] c_from, the compensation and the correction
    # the receiver adds to its next states (filters.distributed)
    contribution: np.ndarray


@dataclass(frozen=True)
class Estimate:
    """Published with the step's exchanges, before the neighbours' contributions arrive; the
    coordinator assembles x^[S_i]_(k+1) from every subsystem's (filters.distributed.NextStates)."""

    TYPE: ClassVar[str] = "estimate"
    index: int            # the sending subsystem, 1-based
    own: np.ndarray       # (n_i,) its own advance [Phi_local | B_local] [x; c] of step k, scaled
    sent: np.ndarray      # (sum n_j,) the contributions it sent its neighbours for step k, in its outbound order
    # (n_i, m_i) the gain K~_i,k used at a checked step of a time-varying run, else (0, 0)
    gain: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 0)))


@dataclass(frozen=True)
class Checkpoint:
    TYPE: ClassVar[str] = "checkpoint"
    index: int
    x: np.ndarray         # (n_i,) states at the message's step, scaled
    P: np.ndarray         # (n_i, n_i) prior covariance in time-varying mode, else (0, 0)


def _empty(*shape: int):
    return dataclasses.field(default_factory=lambda: np.zeros(shape))


@dataclass(frozen=True)
class GainRequest:
    TYPE: ClassVar[str] = "gain_request"
    job: int
    A: np.ndarray         # a model to solve (the bench), or (0, 0): solve your own subsystem
    W: np.ndarray
    C: np.ndarray
    R: np.ndarray
    K: np.ndarray = _empty(0, 0)          # the structured design: apply these rows (n_i, m_i)
    information: np.ndarray = _empty(0)   # the weighted design: (n,) the complete holders' summed information


@dataclass(frozen=True)
class GainReply:
    TYPE: ClassVar[str] = "gain_reply"
    job: int
    K: np.ndarray
    solve_time_s: float
    solve_cpu_s: float
    residual: float
    error: str            # empty when the solve succeeded
    variances: np.ndarray = _empty(0)   # (n_i,) own steady-state variances, or the overlap weights applied


@dataclass(frozen=True)
class MotionEpoch:
    """A moving-base run's GNSS epoch for subsystem i (docs/design.md, "Moving-base runs"): its blocks
    of the error model of each filter step since the last fix and of the fix's measurement."""

    TYPE: ClassVar[str] = "motion_epoch"
    epoch: int            # 1, 2, ...: the fixes in order
    T: np.ndarray         # (s,) each step's length, s (the steps fall on the IMU's stamps and the fixes' epochs)
    F: np.ndarray         # (s, n_i, n_i) F_ii of each of the s steps since the last fix (s >= 0)
    Qc: np.ndarray        # (s, n_i, n_i) Qc_ii of each step
    H: np.ndarray         # (m_i, n_i) H_i of the fix
    R: np.ndarray         # (m_i, m_i) R_i of the fix
    P: np.ndarray = _empty(0, 0)   # (n_i, n_i): start from this P~_i (the first epoch, a restart), else (0, 0)


@dataclass(frozen=True)
class MotionGain:
    """A subsystem's answer to a MotionEpoch: its own gain and its covariance after the update."""

    TYPE: ClassVar[str] = "motion_gain"
    epoch: int
    K: np.ndarray         # (n_i, m_i) K~_i
    P: np.ndarray         # (n_i, n_i) P~_i after the update (the coordinator keeps it: a restart's start)
    cpu_s: float          # this subsystem's CPU time on the epoch (its thread), s
    error: str            # empty when answered; NO_COVARIANCE: send the epoch again with P


NO_COVARIANCE = "no covariance"   # a MotionGain's error from a subsystem that holds no P~_i (restarted)


Body = typing.Union[Config, SubsystemConfig, Status, Control, Measurement, Exchange, Estimate, Checkpoint,
                    GainRequest, GainReply, MotionEpoch, MotionGain]
BODY_TYPES: dict[str, type] = {cls.TYPE: cls for cls in typing.get_args(Body)}

_KIND_OF_TYPE = {np.ndarray: "array", int: "int", float: "float", str: "str", bool: "bool", list: "list", dict: "map"}


def _fields(cls: type) -> dict[str, Any]:
    """{field name: kind string or Enum class} of a body class."""
    hints = typing.get_type_hints(cls)
    return {f.name: (hints[f.name] if isinstance(hints[f.name], type) and issubclass(hints[f.name], enum.Enum)
                     else _KIND_OF_TYPE[hints[f.name]]) for f in dataclasses.fields(cls)}


SCHEMAS: dict[str, dict[str, Any]] = {name: _fields(cls) for name, cls in BODY_TYPES.items()}


# ------------------------------------------------------------------ arrays
def encode_array(a) -> dict:
    """An array as a wire object: dense (shape, dtype, data: the floats in C order), or sparse (shape,
    dtype, index: the non-zeros' flat indices as little-endian int64, increasing; data: their
    values) where it has SPARSE_FROM elements or more and under SPARSE_SHARE of them non-zero (a
    large system's matrices: a chain's are under 1 % non-zero)."""
    arr = np.ascontiguousarray(np.asarray(a, dtype="<f8"))
    if arr.size >= SPARSE_FROM and arr.size <= SPARSE_MAX_ELEMENTS:
        flat = arr.reshape(-1)
        index = np.flatnonzero(flat)
        if len(index) < SPARSE_SHARE * arr.size:
            return {"shape": list(arr.shape), "dtype": "<f8", "index": index.astype("<i8").tobytes(),
                    "data": flat[index].tobytes()}
    return {"shape": list(arr.shape), "dtype": "<f8", "data": arr.tobytes()}


def _decode_sparse(field: str, dims: list, index: Any, data: bytes) -> np.ndarray:
    """The dense array of a sparse wire object, every index checked before any array is made."""
    count = math.prod(dims)
    if count > SPARSE_MAX_ELEMENTS:
        raise WireError("shape", f"{field}: sparse shape {dims} holds {count} elements, more than {SPARSE_MAX_ELEMENTS}")
    if not isinstance(index, bytes) or len(index) != len(data) or len(data) % 8:
        size = len(index) if isinstance(index, bytes) else _short(index)
        raise WireError("shape", f"{field}: index of {size} bytes for {len(data)} data bytes "
                                 "(expected one int64 per float)")
    flat_index = np.frombuffer(index, dtype="<i8")
    if len(flat_index) and (flat_index[0] < 0 or flat_index[-1] >= count or np.any(np.diff(flat_index) <= 0)):
        raise WireError("shape", f"{field}: sparse indices not increasing within 0 .. {count - 1}")
    arr = np.zeros(count)
    arr[flat_index] = np.frombuffer(data, dtype="<f8")
    return arr.reshape(dims)


def decode_array(field: str, value: Any, shape: tuple | None = None) -> np.ndarray:
    keys = ARRAY_KEYS if type(value) is dict and "index" not in value else SPARSE_KEYS
    if type(value) is not dict or len(value) != len(keys) or not keys.issuperset(value):
        raise WireError("field", f"{field}: not an array object (shape, dtype, [index,] data), got {_short(value)}")
    dims, dtype, data = value["shape"], value["dtype"], value["data"]
    if type(dims) is not list or not all(type(d) is int and d >= 0 for d in dims):
        raise WireError("shape", f"{field}.shape: {_short(dims)} is not a list of non-negative ints")
    if dtype != "<f8":
        raise WireError("dtype", f"{field}.dtype: {_short(dtype)}, expected '<f8'")
    if not isinstance(data, bytes):
        raise WireError("field", f"{field}.data: not bytes")
    if shape is not None and tuple(dims) != tuple(shape):
        raise WireError("shape", f"{field}: shape {tuple(dims)}, expected {tuple(shape)}")
    if keys is SPARSE_KEYS:
        arr = _decode_sparse(field, dims, value["index"], data)
    else:
        count = math.prod(dims)
        if len(data) != 8 * count:
            raise WireError("shape", f"{field}: {len(data)} data bytes for shape {dims} (expected {8 * count})")
        arr = np.frombuffer(data, dtype="<f8").reshape(dims)
    if not np.isfinite(arr).all():
        raise WireError("nonfinite", f"{field}: contains NaN or Inf")
    return arr


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


_KIND_CHECK = {
    "int": lambda v: type(v) is int,
    "float": lambda v: (type(v) is float or type(v) is int) and math.isfinite(v),
    "str": lambda v: type(v) is str,
    "bool": lambda v: type(v) is bool,
    "list": lambda v: type(v) is list,
    "map": lambda v: type(v) is dict,
}


def _scalar(field: str, kind: str, value: Any):
    """``value`` as the plain Python value of ``kind`` (a numpy scalar converted), or WireError naming the field."""
    if kind in ("int", "float") and isinstance(value, (np.integer, np.floating)):
        value = value.item()
    if not _KIND_CHECK[kind](value):
        raise WireError("field", f"{field}: {_short(value)} is not of kind {kind}")
    return value


def _check_step(step: Any) -> int:
    if type(step) is not int or not 0 <= step <= MAX_STEP:
        raise WireError("field", f"step: {_short(step)} is not an int in 0 .. 2^53")
    return step


@dataclass(frozen=True)
class Message:
    """One received message: the envelope's fields and the typed body."""

    run: str
    step: int
    sender: str
    t_ns: int
    body: Body
    nbytes: int

    @property
    def type(self) -> str:
        return self.body.TYPE


# ------------------------------------------------------------------ system transport
def encode_system(system) -> dict:
    """A LinearStochasticSystem as a config field."""
    return {
        "A": encode_array(system.A), "G": encode_array(system.G), "Q": encode_array(system.Q),
        "C": encode_array(system.C), "R": encode_array(system.R),
        "state_scale": encode_array(system.state_scale),
        "state_names": list(system.state_names), "measurement_names": list(system.measurement_names),
        "noise_names": list(system.noise_names),
    }


def decode_system(value: Mapping[str, Any]):
    """Rebuild the LinearStochasticSystem of a config; errors become WireError('field')."""
    from ....model.system import LinearStochasticSystem

    try:
        names = {k: list(value[k]) for k in ("state_names", "measurement_names", "noise_names")}
        arrays = {k: decode_array(f"config.system.{k}", value[k]) for k in ("A", "G", "Q", "C", "R", "state_scale")}
        return LinearStochasticSystem(**arrays, **names)
    except WireError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise WireError("field", f"config.system: {exc}") from None
