"""The wire schema: every message odfdist services exchange, in one place.

A message is a msgpack map, the *envelope*::

    {"v": SCHEMA_VERSION, "type": <message type>, "run": <run id>, "step": <int >= 0>,
     "sender": <service name>, "t_ns": <sender's time.time_ns() at send>, "body": {...}}

Arrays travel as ``{"shape": [..], "dtype": "<f8", "data": <bytes>}`` (C order, little
endian float64).  Each message type names its body fields and their kinds below
(:data:`SCHEMAS`); :func:`decode` checks all of it and raises :class:`WireError` with a
short ``reason`` code (counted by the services) and a message naming the field and the
value.  Arrays must be finite.  Shapes are checked against what the receiver expects.

Message types
-------------
``config``       coordinator -> all (reply to a query): the run's system, decomposition, mode, rate, steps, seed
``status``       any -> coordinator: ready / done / error, with pid, gain time, counters
``control``      coordinator -> all: start, stop, ack (step k completed)
``measurement``  source -> subsystems, coordinator: z_k in the system's units
``exchange``     subsystem i -> subsystem j: compensation and correction for step k (scaled)
``estimate``     subsystem -> coordinator: x^[S_i] at step k (scaled)
``checkpoint``   coordinator -> a (re)starting subsystem (reply to a query): its states x^[S_i] at the last
                 completed step, and its prior covariance in time-varying mode (else an empty array)
``gain_request`` bench -> gain worker: one subsystem model (scaled A, W = G Q G^T, C, R) to solve
``gain_reply``   gain worker -> bench: its gain K~_i, the solve time and the ARE residual (or an error)
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Mapping

import msgpack
import numpy as np

SCHEMA_VERSION = 1
ENVELOPE_KEYS = ("v", "type", "run", "step", "sender", "t_ns", "body")
ENVELOPE_SET = frozenset(ENVELOPE_KEYS)
ARRAY_KEYS = frozenset(("shape", "dtype", "data"))

# field kinds: "array", "int", "float", "str", "bool", "list", "map", "any"
SCHEMAS: dict[str, dict[str, str]] = {
    "config": {"system": "map", "P0": "array", "subsystems": "list", "mode": "str", "rate_hz": "float",
               "steps": "int", "seed": "int", "scenario": "str"},
    "status": {"state": "str", "pid": "int", "detail": "map"},
    "control": {"command": "str"},
    "measurement": {"z": "array"},
    "exchange": {"to": "int", "compensation": "array", "correction": "array"},
    "estimate": {"index": "int", "x": "array"},
    "checkpoint": {"index": "int", "x": "array", "P": "array"},
    "gain_request": {"job": "int", "A": "array", "W": "array", "C": "array", "R": "array"},
    "gain_reply": {"job": "int", "K": "array", "solve_time_s": "float", "solve_cpu_s": "float", "residual": "float",
                   "error": "str"},
}
STATUS_STATES = ("ready", "done", "error")
CONTROL_COMMANDS = ("start", "stop", "ack", "pause", "resume")


class WireError(ValueError):
    """A received message was rejected; ``reason`` is a short code for counting."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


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
        raise WireError("dtype", f"{field}.dtype: {dtype!r}, expected '<f8'")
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


def encode(msg_type: str, run: str, step: int, sender: str, body: Mapping[str, Any]) -> bytes:
    """Build and pack a message; arrays in ``body`` (numpy) are encoded as array objects."""
    if msg_type not in SCHEMAS:
        raise ValueError(f"msg_type: unknown message type {msg_type!r}")
    packed_body = {k: (encode_array(v) if isinstance(v, np.ndarray) else v) for k, v in body.items()}
    return msgpack.packb({"v": SCHEMA_VERSION, "type": msg_type, "run": run, "step": int(step),
                          "sender": sender, "t_ns": time.time_ns(), "body": packed_body}, use_bin_type=True)


@dataclass(frozen=True)
class Message:
    type: str
    run: str
    step: int
    sender: str
    t_ns: int
    body: dict
    nbytes: int


_KIND_CHECK = {
    "int": lambda v: type(v) is int,
    "float": lambda v: (type(v) is float or type(v) is int) and math.isfinite(v),
    "str": lambda v: type(v) is str,
    "bool": lambda v: type(v) is bool,
    "list": lambda v: type(v) is list,
    "map": lambda v: type(v) is dict,
    "any": lambda v: True,
}


def decode(payload: bytes, *, run: str | None = None, expect: str | tuple[str, ...] | None = None,
           shapes: Mapping[str, tuple] | None = None, max_bytes: int = 64 * 1024 * 1024) -> Message:
    """Unpack and validate one message.

    run : reject a message of another run (reason "run").
    expect : the message type(s) this receiver accepts (reason "type").
    shapes : expected shapes of array fields, by field name (reason "shape").
    """
    if not isinstance(payload, (bytes, bytearray)):
        raise WireError("malformed", f"payload: {type(payload).__name__}, expected bytes")
    if len(payload) > max_bytes:
        raise WireError("malformed", f"payload: {len(payload)} bytes exceeds {max_bytes}")
    try:
        raw = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True, max_bin_len=max_bytes)
    except Exception as exc:  # msgpack raises several unrelated types for bad input
        raise WireError("malformed", f"payload: not msgpack ({type(exc).__name__}: {exc})") from None
    if not isinstance(raw, dict):
        raise WireError("malformed", f"payload: top level is {type(raw).__name__}, expected a map")
    if "v" in raw and raw.get("v") != SCHEMA_VERSION:
        raise WireError("version", f"v: schema version {_short(raw.get('v'))}, expected {SCHEMA_VERSION}")
    if len(raw) != len(ENVELOPE_KEYS) or not ENVELOPE_SET.issuperset(raw):
        missing = [k for k in ENVELOPE_KEYS if k not in raw]
        if missing:
            raise WireError("field", f"envelope: missing {missing}")
        raise WireError("field", f"envelope: unknown keys {_short(sorted(set(raw) - ENVELOPE_SET, key=str))}")
    msg_type = raw["type"]
    if msg_type not in SCHEMAS:
        raise WireError("type", f"type: unknown message type {_short(msg_type)}")
    if expect is not None and msg_type not in ((expect,) if isinstance(expect, str) else expect):
        raise WireError("type", f"type: {msg_type!r} not accepted here (expected {expect})")
    if not isinstance(raw["run"], str):
        raise WireError("field", f"run: {_short(raw['run'])} is not a string")
    if run is not None and raw["run"] != run:
        raise WireError("run", f"run: unknown run id {_short(raw['run'])} (this run is {run!r})")
    step = raw["step"]
    if not _KIND_CHECK["int"](step) or step < 0:
        raise WireError("field", f"step: {_short(step)} is not a non-negative int")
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
        elif not _KIND_CHECK[kind](value):
            raise WireError("field", f"{msg_type}.{name}: {_short(value)} is not of kind {kind}")
        else:
            out[name] = value
    if msg_type == "status" and out["state"] not in STATUS_STATES:
        raise WireError("field", f"status.state: {out['state']!r} not in {STATUS_STATES}")
    if msg_type == "control" and out["command"] not in CONTROL_COMMANDS:
        raise WireError("field", f"control.command: {out['command']!r} not in {CONTROL_COMMANDS}")
    return Message(msg_type, raw["run"], step, raw["sender"], raw["t_ns"], out, len(payload))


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
