"""Frames (docs/design.md, "The wire protocol: frames"): the four messages of every step as a fixed
40-byte header and raw little-endian float64, decoded without a copy."""

from __future__ import annotations

import functools
import struct
import time
from typing import Mapping

import numpy as np

from .schema import (
    Body,
    Command,
    Control,
    Estimate,
    Exchange,
    Measurement,
    Message,
    WireError,
    _check_step,
    _scalar,
    _short,
)
from .seal import sealed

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
