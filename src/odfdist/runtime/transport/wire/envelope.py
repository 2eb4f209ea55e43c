"""The envelope (docs/design.md, "The wire protocol: the envelope"): :func:`encode` seals and encodes
any message (a frame for the four of every step, else the msgpack envelope), :func:`decode`
opens the seal meant for this receiver first and checks everything else."""

from __future__ import annotations

import time
from typing import Mapping

import msgpack
import numpy as np

from .frame import FRAME_CODES, FRAME_MAGIC, decode_frame, encode_frame
from .schema import (
    BODY_TYPES,
    ENVELOPE_KEYS,
    ENVELOPE_SET,
    SCHEMA_VERSION,
    SCHEMAS,
    _KIND_CHECK,
    Body,
    Message,
    WireError,
    _check_step,
    _scalar,
    _short,
    decode_array,
    encode_array,
)
from .seal import opened, sealed, service_id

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
