"""The wire schema: every message odfdist services exchange, in one place.

The protocol (the seal and its key per link, the frame byte by byte, the msgpack envelope,
bundles, the step and what each side does on a lost, repeated or late message) is written down
in docs/design.md, "The wire protocol"; this module implements it: each message body is one
frozen dataclass below, whose fields and their types are the schema (a misspelt field fails
where the message is built, at the sender); :func:`encode` seals and encodes it (a frame for the
four messages of every step, else the envelope), :func:`decode` verifies the tag meant for this
receiver before it unpacks anything and checks everything else, raising :class:`WireError` with a
short ``reason`` code (counted by the services) and a message naming the field and the value.

Message types (``TYPE`` of each body class)
-------------------------------------------
``config``       :class:`Config`       coordinator -> source (reply to a query): system, decomposition, mode, rate, steps, seed
``subsystem_config`` :class:`SubsystemConfig` coordinator -> subsystem i (reply to a query): its own blocks,
                                       model and prior covariance, never the full system's matrices
``status``       :class:`Status`       any -> coordinator: ready / done, with pid and details (gain time, counters)
``control``      :class:`Control`      coordinator -> all: start, stop, ack (step k completed)
``measurement``  :class:`Measurement`  source -> subsystems, coordinator: z_k in the system's units, its time
``exchange``     :class:`Exchange`     subsystem i -> subsystem j: what j adds to its next states for step k
                                       (compensation + correction, scaled)
``estimate``     :class:`Estimate`     subsystem -> coordinator, with its exchanges: its own advance and the
                                       contributions it sent (scaled), from which the coordinator has
                                       x^[S_i] at step k + 1; the gain of step k at a step it checks
                                       (--check N, time-varying)
``checkpoint``   :class:`Checkpoint`   coordinator -> a (re)starting subsystem (reply to a query): its states
                                       x^[S_i] at the last completed step, and its prior covariance in
                                       time-varying mode (else an empty array)
``gain_request`` :class:`GainRequest`  coordinator -> subsystem i in a run's gain phase: solve your own
                                       gain (empty arrays), apply these rows (``K``, the structured design)
                                       or weigh your overlap (``information``, the weighted design);
                                       bench -> subsystem i (--gains-only): a model to solve (scaled A,
                                       W = G Q G^T, C, R)
``gain_reply``   :class:`GainReply`    subsystem i -> coordinator or bench: its gain K~_i, the solve time,
                                       the ARE residual (or an error), its own variances or weights
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import hmac
import math
import struct
import time
import typing
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping

import msgpack
import numpy as np

from ..errors import InputError

SCHEMA_VERSION = 1
ENVELOPE_KEYS = ("v", "type", "run", "step", "sender", "t_ns", "body")
ENVELOPE_SET = frozenset(ENVELOPE_KEYS)
ARRAY_KEYS = frozenset(("shape", "dtype", "data"))
MAX_STEP = 2**53   # steps beyond this are absurd (and lose precision in JSON reports)
MAC_BYTES = 16     # a 128-bit tag
STEP_WINDOW = 256  # receivers reject messages for steps further ahead of their own (bounded buffers)


def mac(key: bytes, data, context: bytes = b"") -> bytes:
    """The tag of ``context + data`` (bytes-like) under ``key`` (at most 64 bytes): keyed BLAKE2b
    with a MAC_BYTES digest (RFC 7693 sec. 2.9, BLAKE2's own MAC mode; one call, half
    HMAC-SHA256's cost).  ``context`` binds the tag to what is not sent (a query's key)."""
    h = hashlib.blake2b(context, key=key, digest_size=MAC_BYTES)
    h.update(data)
    return h.digest()


ANY_RECEIVER = 255     # a seal's receiver id for a tag under the run's one shared key
OTHER_SENDER = 254     # the id of a sender that is none of a run's services
_SEAL_ENTRY = 1 + MAC_BYTES


@functools.lru_cache(maxsize=1024)   # a run has a few names; every seal and open asks for them
def service_id(name: str) -> int:
    """A service's id in a seal: coordinator 0, source 1, subsystem-i 1 + i (i = 1 .. 250),
    bench 252; any other name OTHER_SENDER."""
    if name == "coordinator":
        return 0
    if name == "source":
        return 1
    if name == "bench":
        return 252
    head, _, tail = name.rpartition("-")
    if head == "subsystem" and tail.isascii() and tail.isdigit() and 1 <= int(tail) <= 250:
        return 1 + int(tail)
    return OTHER_SENDER


def seal(data, sender: str, tags) -> bytes:
    """``data`` behind its seal: ``tags`` is [(receiver id, tag)] (1 to 255 of them)."""
    if not 1 <= len(tags) <= 255:
        raise WireError("mac", f"seal: {len(tags)} tags (1 to 255)")
    return b"".join((bytes((service_id(sender), len(tags))), *(bytes((r,)) + t for r, t in tags), data))


def unseal(payload) -> tuple[int, dict[int, bytes], memoryview]:
    """(sender id, {receiver id: tag}, data) of a sealed payload; WireError "mac" if it has no seal."""
    view = memoryview(payload)
    if len(view) < 2 or view[1] == 0 or len(view) <= 2 + view[1] * _SEAL_ENTRY:
        raise WireError("mac", "payload: no seal (sender, tags) before the data: not authenticated")
    count, end = view[1], 2 + view[1] * _SEAL_ENTRY
    tags = {view[2 + i * _SEAL_ENTRY]: bytes(view[3 + i * _SEAL_ENTRY:2 + (i + 1) * _SEAL_ENTRY]) for i in range(count)}
    return view[0], tags, view[end:]


def tag_context(sender_id: int, context: bytes = b"") -> bytes:
    """What a seal's tags cover besides the data: the sender's id (so that it is authenticated too)
    and the caller's context."""
    return bytes((sender_id,)) + context


def seal_shared(key: bytes, sender: str, data, context: bytes = b"") -> bytes:
    """Sealed under the run's one shared key: a single tag, for any receiver."""
    return seal(data, sender, [(ANY_RECEIVER, mac(key, data, tag_context(service_id(sender), context)))])


def open_shared(key: bytes, payload, context: bytes = b"") -> tuple[int, memoryview]:
    """(sender id, data) of a payload sealed under the shared key; WireError "mac" if its tag fails."""
    sender, tags, data = unseal(payload)
    tag = tags.get(ANY_RECEIVER)
    if tag is None or not hmac.compare_digest(tag, mac(key, data, tag_context(sender, context))):
        raise WireError("mac", "payload: its tag does not verify under the run's key (forged, or another run's)")
    return sender, data


def sealed(data, sender: str, key, receivers=None, context: bytes = b"") -> bytes:
    """``data`` sealed by ``key``: None (sent as it is), the shared run key (bytes), or a key ring
    (linkkeys.KeyRing: a tag for each of its peers that ``receivers`` (a predicate on service
    names) says hears it)."""
    if key is None:
        return bytes(data)
    if isinstance(key, (bytes, bytearray)):
        return seal_shared(key, sender, data, context)
    return key.seal(data, receivers, context)


def opened(payload, key, context: bytes = b"") -> tuple[int | None, memoryview]:
    """(sender id, data) of a payload under ``key`` (None: not sealed; bytes: the shared run key; a
    key ring: this receiver's tag under the claimed sender's link key)."""
    if key is None:
        return None, memoryview(payload)
    if isinstance(key, (bytes, bytearray)):
        return open_shared(key, payload, context)
    return key.open(payload, context)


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


Body = typing.Union[Config, SubsystemConfig, Status, Control, Measurement, Exchange, Estimate, Checkpoint,
                    GainRequest, GainReply]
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
    arr = np.ascontiguousarray(np.asarray(a, dtype="<f8"))
    return {"shape": list(arr.shape), "dtype": "<f8", "data": arr.tobytes()}


def decode_array(field: str, value: Any, shape: tuple | None = None) -> np.ndarray:
    if type(value) is not dict or len(value) != 3 or not ARRAY_KEYS.issuperset(value):
        raise WireError("field", f"{field}: not an array object (shape, dtype, data), got {_short(value)}")
    dims, dtype, data = value["shape"], value["dtype"], value["data"]
    if type(dims) is not list or not all(type(d) is int and d >= 0 for d in dims):
        raise WireError("shape", f"{field}.shape: {_short(dims)} is not a list of non-negative ints")
    if dtype != "<f8":
        raise WireError("dtype", f"{field}.dtype: {_short(dtype)}, expected '<f8'")
    if not isinstance(data, bytes):
        raise WireError("field", f"{field}.data: not bytes")
    count = math.prod(dims)
    if len(data) != 8 * count:
        raise WireError("shape", f"{field}: {len(data)} data bytes for shape {dims} (expected {8 * count})")
    if shape is not None and tuple(dims) != tuple(shape):
        raise WireError("shape", f"{field}: shape {tuple(dims)}, expected {tuple(shape)}")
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


# ------------------------------------------------------------------ encoding
def encode(body: Body, *, run: str, step: int, sender: str, key=None, receivers=None) -> bytes:
    """Pack one message (sealed by ``key`` when given: the shared run key, or a key ring with the
    ``receivers`` the message's key reaches, :func:`sealed`); every field of ``body`` is checked
    against its type first.

    Raises WireError naming the field when a body does not fit its schema, so a bug shows
    at the sender rather than as a receiver's timeout.
    """
    if type(body) in FRAME_CODES:
        return encode_frame(body, run=run, step=step, sender=sender, key=key, receivers=receivers)
    schema = SCHEMAS.get(getattr(body, "TYPE", None))
    if schema is None or type(body) is not BODY_TYPES[body.TYPE]:
        raise WireError("type", f"body: {type(body).__name__} is not a message body type")
    packed = {}
    for name, kind in schema.items():
        value = getattr(body, name)
        if kind == "array":
            arr = np.asarray(value, dtype=float)
            if not np.isfinite(arr).all():
                raise WireError("nonfinite", f"{body.TYPE}.{name}: contains NaN or Inf")
            packed[name] = encode_array(arr)
        elif isinstance(kind, type):
            try:
                packed[name] = kind(value).value
            except ValueError:
                raise WireError("field", f"{body.TYPE}.{name}: {_short(value)} not in "
                                         f"{[e.value for e in kind]}") from None
        else:
            packed[name] = _scalar(f"{body.TYPE}.{name}", kind, value)
    data = msgpack.packb({"v": SCHEMA_VERSION, "type": body.TYPE, "run": run, "step": _check_step(int(step)),
                          "sender": sender, "t_ns": time.time_ns(), "body": packed}, use_bin_type=True)
    return sealed(data, sender, key, receivers)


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


# ------------------------------------------------------------------ decoding
def decode(payload: bytes, *, run: str | None = None, expect: type | tuple[type, ...] | None = None,
           shapes: Mapping[str, tuple] | None = None, max_bytes: int = 64 * 1024 * 1024,
           key=None) -> Message:
    """Unpack and validate one message.

    key : the shared run key (bytes) or this receiver's key ring: the message's seal must verify
    (reason "mac"), checked first, and name the sender its envelope names (reason "sender").
    run : reject a message of another run (reason "run").
    expect : the body class(es) this receiver accepts (reason "type").
    shapes : expected shapes of array fields, by field name (reason "shape").
    """
    if not isinstance(payload, (bytes, bytearray)):
        raise WireError("malformed", f"payload: {type(payload).__name__}, expected bytes")
    if len(payload) > max_bytes:
        raise WireError("size", f"payload: {len(payload)} bytes exceeds {max_bytes}")
    size = len(payload)
    sender_id, payload = opened(payload, key)
    msg = _decode_data(payload, size, run, expect, shapes, max_bytes)
    if sender_id is not None and service_id(msg.sender) != sender_id:
        raise WireError("sender", f"envelope: sender {msg.sender!r}, the seal's is service {sender_id}")
    return msg


def _decode_data(payload, size: int, run, expect, shapes, max_bytes: int) -> Message:
    if len(payload) and payload[0] == FRAME_MAGIC:
        return decode_frame(payload, size, run, (expect,) if isinstance(expect, type) else expect, shapes)
    try:
        raw = msgpack.unpackb(payload, raw=False, strict_map_key=True, max_bin_len=max_bytes)
    except Exception as exc:  # msgpack raises several unrelated types for bad input
        raise WireError("malformed", f"payload: not msgpack ({type(exc).__name__}: {exc})") from None
    if not isinstance(raw, dict):
        raise WireError("malformed", f"payload: top level is {type(raw).__name__}, expected a map")
    if "v" in raw and (type(raw["v"]) is not int or raw["v"] != SCHEMA_VERSION):
        raise WireError("version", f"v: schema version {_short(raw.get('v'))}, expected {SCHEMA_VERSION}")
    if len(raw) != len(ENVELOPE_KEYS) or not ENVELOPE_SET.issuperset(raw):
        missing = [k for k in ENVELOPE_KEYS if k not in raw]
        if missing:
            raise WireError("field", f"envelope: missing {missing}")
        raise WireError("field", f"envelope: unknown keys {_short(sorted(set(raw) - ENVELOPE_SET, key=str))}")
    msg_type = raw["type"]
    if type(msg_type) is not str or msg_type not in BODY_TYPES:
        raise WireError("type", f"type: unknown message type {_short(msg_type)}")
    cls = BODY_TYPES[msg_type]
    if expect is not None and cls not in ((expect,) if isinstance(expect, type) else expect):
        names = [c.TYPE for c in ((expect,) if isinstance(expect, type) else expect)]
        raise WireError("type", f"type: {msg_type!r} not accepted here (expected {names})")
    if not isinstance(raw["run"], str):
        raise WireError("field", f"run: {_short(raw['run'])} is not a string")
    if run is not None and raw["run"] != run:
        raise WireError("run", f"run: unknown run id {_short(raw['run'])} (this run is {run!r})")
    step = _check_step(raw["step"])
    if not isinstance(raw["sender"], str) or not _KIND_CHECK["int"](raw["t_ns"]):
        raise WireError("field", f"sender/t_ns: {_short(raw['sender'])}/{_short(raw['t_ns'])} malformed")
    body = raw["body"]
    if not isinstance(body, dict):
        raise WireError("field", f"body: {_short(body)} is not a map")
    schema = SCHEMAS[msg_type]
    if len(body) != len(schema) or not all(k in body for k in schema):
        missing = [k for k in schema if k not in body]
        if missing:
            raise WireError("field", f"{msg_type}.body: missing {missing}")
        raise WireError("field", f"{msg_type}.body: unknown fields {_short(sorted(set(body) - set(schema), key=str))}")
    out = {}
    shapes = shapes or {}
    for name, kind in schema.items():
        value = body[name]
        if kind == "array":
            out[name] = decode_array(f"{msg_type}.{name}", value, shapes.get(name))
        elif isinstance(kind, type):
            try:
                out[name] = kind(value)
            except (ValueError, TypeError):
                raise WireError("field", f"{msg_type}.{name}: {_short(value)} not in "
                                         f"{[e.value for e in kind]}") from None
        elif not _KIND_CHECK[kind](value):
            raise WireError("field", f"{msg_type}.{name}: {_short(value)} is not of kind {kind}")
        else:
            out[name] = value
    return Message(raw["run"], step, raw["sender"], raw["t_ns"], cls(**out), size)


# ------------------------------------------------------------------ frames (the step's messages)
FRAME_MAGIC = 0xC1
FRAME_VERSION = 2
_HEADER = struct.Struct("<BBBBHBBQqIII4x")
FRAME_HEADER_BYTES = _HEADER.size   # 40
FRAME_CODES: dict[type, int] = {Measurement: 1, Exchange: 2, Estimate: 3, Control: 4}
_FRAME_CLASSES = {code: cls for cls, code in FRAME_CODES.items()}
COMMAND_CODES: dict[Command, int] = {Command.START: 1, Command.STOP: 2, Command.ACK: 3}
_COMMANDS = {code: command for command, code in COMMAND_CODES.items()}
_F8 = np.dtype("<f8")
_NO_FLOATS = np.zeros(0, dtype=_F8)


def _floats(field: str, value, ndim: int) -> np.ndarray:
    arr = np.ascontiguousarray(value, dtype=_F8)
    if arr.ndim != ndim:
        raise WireError("field", f"{field}: {arr.ndim}-dimensional, expected {ndim}")
    return arr


def _small_int(field: str, value, limit: int) -> int:
    value = _scalar(field, "int", value)
    if not 0 <= value < limit:
        raise WireError("field", f"{field}: {_short(value)} is not in 0 .. {limit - 1}")
    return value


def encode_frame(body: Body, *, run: str, step: int, sender: str, key=None, receivers=None) -> bytes:
    """One step message as a frame (module docstring), sealed by ``key`` when given; its fields
    are checked (kinds, dimensions, finite) so that a bug shows at the sender."""
    command = target = dim_b = dim_c = 0
    if type(body) is Exchange:
        target = _small_int("exchange.to", body.to, 1 << 16)
        floats = _floats("exchange.contribution", body.contribution, 1)
        dim_a = floats.size
    elif type(body) is Measurement:
        z = _floats("measurement.z", body.z, 1)
        floats, dim_a = np.concatenate(((_scalar("measurement.t_s", "float", body.t_s),), z)), z.size
    elif type(body) is Estimate:
        target = _small_int("estimate.index", body.index, 1 << 16)
        own, sent = _floats("estimate.own", body.own, 1), _floats("estimate.sent", body.sent, 1)
        gain = _floats("estimate.gain", body.gain, 2)
        if gain.size and gain.shape[0] != own.size:
            raise WireError("field", f"estimate.gain: shape {gain.shape} for {own.size} states")
        floats = np.concatenate((own, sent, gain.ravel()) if gain.size else (own, sent))
        dim_a, dim_b, dim_c = own.size, sent.size, gain.shape[1] if gain.size else 0
    elif type(body) is Control:
        try:
            command = COMMAND_CODES[Command(body.command)]
        except ValueError:
            raise WireError("field", f"control.command: {_short(body.command)} not in "
                                     f"{[c.value for c in Command]}") from None
        floats, dim_a = _NO_FLOATS, 0
    else:
        raise WireError("type", f"body: {type(body).__name__} does not travel as a frame")
    if floats.size and not np.isfinite(floats).all():   # one check over the frame's floats
        raise WireError("nonfinite", f"{body.TYPE}: contains NaN or Inf")
    names = _names(run, sender)
    head = _HEADER.pack(FRAME_MAGIC, FRAME_VERSION, FRAME_CODES[type(body)], command, target, names[1],
                        names[2], _check_step(int(step)), time.time_ns(), dim_a, dim_b, dim_c)
    return sealed(b"".join((head, names[0], floats.tobytes())), sender, key, receivers)


@functools.lru_cache(maxsize=256)
def _names(run: str, sender: str) -> tuple[bytes, int, int]:
    """A frame's names (run id, sender, zero bytes to a multiple of 8) and their two lengths."""
    run_b, sender_b = run.encode("ascii"), sender.encode("ascii")
    names = run_b + sender_b
    return names + bytes(-len(names) % 8), len(run_b), len(sender_b)


@functools.lru_cache(maxsize=256)   # a run's frames carry a few names (a bounded cache whatever arrives)
def _read_names(names: bytes, run_len: int) -> tuple[str, str]:
    """(run id, sender) of a frame's names; WireError "malformed" unless ASCII."""
    try:
        return names[:run_len].decode("ascii"), names[run_len:].decode("ascii")
    except UnicodeDecodeError:
        raise WireError("malformed", "run/sender: not ASCII") from None


def _frame_floats(cls: type, dim_a: int, dim_b: int, dim_c: int) -> int:
    if cls is Measurement:
        return 1 + dim_a
    if cls is Estimate:
        return dim_a + dim_b + dim_a * dim_c
    return dim_a if cls is Exchange else 0


def decode_frame(data, size: int, run: str | None, expect: tuple[type, ...] | None,
                 shapes: Mapping[str, tuple] | None) -> Message:
    """A frame (bytes-like, its tag already checked) into a Message; ``size``: the payload's
    length as received.  The arrays are read-only views of ``data``."""
    if len(data) < FRAME_HEADER_BYTES:
        raise WireError("malformed", f"payload: a frame of {len(data)} bytes, shorter than its "
                                     f"{FRAME_HEADER_BYTES}-byte header")
    _, version, code, command, target, run_len, sender_len, step, t_ns, dim_a, dim_b, dim_c = _HEADER.unpack_from(data)
    if version != FRAME_VERSION:
        raise WireError("version", f"frame version {version}, expected {FRAME_VERSION}")
    cls = _FRAME_CLASSES.get(code)
    if cls is None:
        raise WireError("type", f"type: unknown frame type {code}")
    if expect is not None and cls not in expect:
        raise WireError("type", f"type: {cls.TYPE!r} not accepted here (expected {[c.TYPE for c in expect]})")
    start = FRAME_HEADER_BYTES + run_len + sender_len
    start += -start % 8
    count = _frame_floats(cls, dim_a, dim_b, dim_c)
    if len(data) != start + 8 * count:
        raise WireError("shape", f"{cls.TYPE}: {len(data)} bytes for dimensions {dim_a}, {dim_b}, {dim_c} "
                                 f"(expected {start + 8 * count})")
    run_text, sender = _read_names(bytes(data[FRAME_HEADER_BYTES:FRAME_HEADER_BYTES + run_len + sender_len]), run_len)
    if run is not None and run_text != run:
        raise WireError("run", f"run: unknown run id {_short(run_text)} (this run is {run!r})")
    _check_step(step)
    values = np.frombuffer(data, _F8, count, start)
    if count and not np.isfinite(values).all():
        raise WireError("nonfinite", f"{cls.TYPE}: contains NaN or Inf")
    if cls is Exchange:
        body, arrays = Exchange(target, values), {"contribution": values}
    elif cls is Measurement:
        z = values[1:]
        body, arrays = Measurement(z, float(values[0])), {"z": z}
    elif cls is Estimate:
        own, sent = values[:dim_a], values[dim_a:dim_a + dim_b]
        gain = values[dim_a + dim_b:].reshape(dim_a, dim_c) if dim_c else np.zeros((0, 0))
        body, arrays = Estimate(target, own, sent, gain), {"own": own, "sent": sent}
    else:
        if dim_a or dim_b or dim_c or command not in _COMMANDS:
            raise WireError("field", f"control: command {command}, dimensions {dim_a}, {dim_b}, {dim_c}")
        body, arrays = Control(_COMMANDS[command]), {}
    if shapes:
        for name, want in shapes.items():
            got = arrays.get(name)
            if got is not None and got.shape != tuple(want):
                raise WireError("shape", f"{cls.TYPE}.{name}: shape {got.shape}, expected {tuple(want)}")
    return Message(run_text, step, sender, t_ns, body, size)


# ------------------------------------------------------------------ bundles (several messages, one put)
BUNDLE_MARK = 253     # a bundle's first byte: no service's seal id (service_id), no frame's, no msgpack map's
BUNDLE_MAX = 64       # messages in one bundle at most
_BUNDLE_HEAD = struct.Struct("<BB")
_PART_LENGTH = struct.Struct("<I")


def bundle(payloads) -> bytes:
    """Several messages put on one key as one Zenoh put: ``BUNDLE_MARK | count (u8) | count x
    (length (u32 LE) | payload)``, each payload a whole message, sealed by itself (:func:`encode`).
    The bundle adds no trust: every message in it is checked as if it had come alone."""
    if not 1 <= len(payloads) <= BUNDLE_MAX:
        raise WireError("field", f"bundle: {len(payloads)} messages (1 to {BUNDLE_MAX})")
    parts = [_BUNDLE_HEAD.pack(BUNDLE_MARK, len(payloads))]
    for payload in payloads:
        parts += (_PART_LENGTH.pack(len(payload)), payload)
    return b"".join(parts)


def is_bundle(payload) -> bool:
    return len(payload) > 0 and payload[0] == BUNDLE_MARK


def unbundle(payload: bytes, max_part_bytes: int) -> list[bytes]:
    """The messages of a bundle, each at most ``max_part_bytes`` (checked, like the whole bundle's
    size, before anything is sliced); WireError "size" or "malformed" otherwise."""
    if len(payload) > _BUNDLE_HEAD.size + BUNDLE_MAX * (_PART_LENGTH.size + max_part_bytes):
        raise WireError("size", f"bundle: {len(payload)} bytes exceeds {BUNDLE_MAX} messages of {max_part_bytes}")
    if len(payload) < _BUNDLE_HEAD.size:
        raise WireError("malformed", "bundle: no count")
    count, at, parts = payload[1], _BUNDLE_HEAD.size, []
    if not 1 <= count <= BUNDLE_MAX:
        raise WireError("malformed", f"bundle: {count} messages (1 to {BUNDLE_MAX})")
    for _ in range(count):
        if at + _PART_LENGTH.size > len(payload):
            raise WireError("malformed", f"bundle: {count} messages announced, {len(parts)} present")
        (length,), at = _PART_LENGTH.unpack_from(payload, at), at + _PART_LENGTH.size
        if length > max_part_bytes:
            raise WireError("size", f"bundle: a message of {length} bytes exceeds {max_part_bytes}")
        if at + length > len(payload):
            raise WireError("malformed", f"bundle: a message of {length} bytes, {len(payload) - at} left")
        parts.append(payload[at:at + length])
        at += length
    if at != len(payload):
        raise WireError("malformed", f"bundle: {len(payload) - at} bytes after its {count} messages")
    return parts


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
    from ..model.system import LinearStochasticSystem

    try:
        names = {k: list(value[k]) for k in ("state_names", "measurement_names", "noise_names")}
        arrays = {k: decode_array(f"config.system.{k}", value[k]) for k in ("A", "G", "Q", "C", "R", "state_scale")}
        return LinearStochasticSystem(**arrays, **names)
    except WireError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise WireError("field", f"config.system: {exc}") from None
