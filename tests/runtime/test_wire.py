"""The wire schema: round trips, every rejection reason, and no crash on arbitrary bytes, for
both encodings (frames for the step's messages, msgpack envelopes for the rest)."""

import struct

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from odfdist.runtime.transport import wire


def exchange(**override):
    body = {"to": 2, "contribution": np.arange(6.0)}
    body.update(override)
    return wire.encode(wire.Exchange(**body), run="run1", step=7, sender="subsystem-1")


def status(**override):
    """A valid msgpack message (a status), as a forger would alter it."""
    return wire.encode(wire.Status(wire.ServiceState.READY, 12, {"step": 3}), run="run1", step=7, sender="source")


def test_round_trip_keeps_arrays_and_envelope():
    msg = wire.decode(exchange(), run="run1", expect=wire.Exchange, shapes={"contribution": (6,)})
    assert (msg.type, msg.run, msg.step, msg.sender) == ("exchange", "run1", 7, "subsystem-1")
    assert isinstance(msg.body, wire.Exchange) and msg.body.to == 2
    np.testing.assert_array_equal(msg.body.contribution, np.arange(6.0))
    assert msg.nbytes == len(exchange())


def test_a_frame_is_its_documented_layout():
    """The header fields at the offsets the module docstring gives, the run id and sender after
    it, the floats little endian from the next multiple of 8: read here with struct, not wire."""
    data = wire.encode(wire.Estimate(3, np.array([1.5, -2.0]), np.array([0.25, 0.5, 0.75]), np.array([[1.0], [2.0]])),
                       run="r1", step=9, sender="subsystem-3")
    magic, version, code, command, target, run_len, sender_len, step, t_ns, dim_a, dim_b, dim_c, pad = \
        struct.unpack_from("<BBBBHBBQqIIII", data)
    assert (magic, version, code, command, target) == (0xC1, wire.FRAME_VERSION, 3, 0, 3)
    assert (run_len, sender_len, step, dim_a, dim_b, dim_c, pad) == (2, 11, 9, 2, 3, 1, 0) and t_ns > 0
    assert data[40:53] == b"r1subsystem-3"
    start = 40 + 13 + 3
    assert len(data) == start + 8 * 7
    assert struct.unpack_from("<7d", data, start) == (1.5, -2.0, 0.25, 0.5, 0.75, 1.0, 2.0)
    # msgpack never writes 0xC1, so the two encodings cannot be taken for each other
    assert status()[0] != 0xC1 and data[0] == 0xC1


@pytest.mark.parametrize("body", [
    wire.Control(wire.Command.ACK), wire.Status(wire.ServiceState.READY, 12, {"step": 3}),
    wire.Measurement(np.array([1.5, -2.0]), 0.25), wire.Estimate(1, np.zeros(3), np.zeros(0)),
    wire.Estimate(2, np.arange(3.0), np.arange(4.0), np.ones((3, 2))), wire.Exchange(5, np.array([0.5, 1e300])),
    wire.Control(wire.Command.START), wire.Control(wire.Command.STOP),
    wire.Checkpoint(2, np.ones(2), np.zeros((0, 0))),
    wire.GainReply(4, np.eye(2), 0.1, 0.05, 1e-12, ""),
])
def test_every_body_type_round_trips_to_an_equal_typed_body(body):
    msg = wire.decode(wire.encode(body, run="r", step=5, sender="s"), run="r", expect=type(body))
    assert type(msg.body) is type(body) and msg.type == body.TYPE
    for name in wire.SCHEMAS[body.TYPE]:
        got, want = getattr(msg.body, name), getattr(body, name)
        if isinstance(want, np.ndarray):
            np.testing.assert_array_equal(got, want)
        else:
            assert got == want and type(got) is type(want)


def test_a_body_that_does_not_fit_its_schema_fails_at_the_sender():
    with pytest.raises(TypeError):  # a misspelt field
        wire.Exchange(too=2, contribution=np.zeros(2))
    with pytest.raises(wire.WireError, match="exchange.to"):
        wire.encode(wire.Exchange("2", np.zeros(2)), run="r", step=0, sender="s")
    with pytest.raises(wire.WireError, match="NaN"):
        wire.encode(wire.Measurement(np.array([np.nan]), 0.0), run="r", step=0, sender="s")
    with pytest.raises(wire.WireError, match="control.command"):  # not a command
        wire.encode(wire.Control("pause"), run="r", step=0, sender="s")
    with pytest.raises(wire.WireError, match="estimate.gain"):
        wire.encode(wire.Estimate(1, np.zeros(3), np.zeros(2), np.zeros((2, 2))), run="r", step=0, sender="s")
    with pytest.raises(wire.WireError, match="measurement.z"):
        wire.encode(wire.Measurement(np.zeros((2, 2)), 0.0), run="r", step=0, sender="s")


def test_the_vocabulary_holds_only_what_is_sent():
    assert {c.value for c in wire.Command} == {"start", "stop", "ack"}
    assert {s.value for s in wire.ServiceState} == {"ready", "done"}


def checkpoint():
    return wire.encode(wire.Checkpoint(2, np.arange(6.0), np.zeros((0, 0))), run="run1", step=7,
                       sender="coordinator")


def raw_body(**override):
    """A valid checkpoint with body fields replaced by raw (undecoded) values, as a forger sends them."""
    env = msgpack.unpackb(checkpoint(), raw=False)
    env["body"].update({k: (wire.encode_array(v) if isinstance(v, np.ndarray) else v) for k, v in override.items()})
    return msgpack.packb(env, use_bin_type=True)


def raw_envelope(**override):
    env = msgpack.unpackb(checkpoint(), raw=False)
    env.update(override)
    return msgpack.packb(env, use_bin_type=True)


def raw_frame(offset, fmt, value, data=None):
    """A valid exchange frame with one header field (or float) overwritten, as a forger writes it."""
    data = bytearray(exchange() if data is None else data)
    struct.pack_into(fmt, data, offset, value)
    return bytes(data)


@pytest.mark.parametrize("payload, kwargs, reason", [
    (b"\xc1\xc1\xc1", {}, "malformed"),
    (msgpack.packb([1, 2, 3]), {}, "malformed"),
    (raw_envelope(v=wire.SCHEMA_VERSION + 1), {}, "version"),
    (raw_envelope(type="gossip"), {}, "type"),
    (exchange(), {"expect": wire.Measurement}, "type"),
    (checkpoint(), {"expect": wire.Measurement}, "type"),
    (raw_envelope(v=True), {}, "version"),
    (raw_envelope(v=float(wire.SCHEMA_VERSION)), {}, "version"),
    (raw_envelope(step=2**64 - 1), {}, "field"),
    (exchange(), {"run": "other-run"}, "run"),
    (checkpoint(), {"run": "other-run"}, "run"),
    (raw_envelope(step=-1), {}, "field"),
    (raw_envelope(step="7"), {}, "field"),
    (raw_envelope(extra=1), {}, "field"),
    (exchange(contribution=np.arange(5.0)), {"shapes": {"contribution": (6,)}}, "shape"),
    (raw_body(x=np.array([1.0, np.nan, 0, 0, 0, 0])), {}, "nonfinite"),
    (raw_body(x=np.array([np.inf] * 6)), {}, "nonfinite"),
    (raw_body(index="two"), {}, "field"),
    # frames: every header field and the floats
    (raw_frame(1, "<B", 1), {}, "version"),
    (raw_frame(2, "<B", 9), {}, "type"),
    (raw_frame(8, "<Q", 2**64 - 1), {}, "field"),
    (raw_frame(24, "<I", 7), {}, "shape"),
    (raw_frame(24, "<I", 2**32 - 1), {}, "shape"),
    (exchange()[:-8], {}, "shape"),
    (exchange() + bytes(8), {}, "shape"),
    (raw_frame(6, "<B", 200), {}, "shape"),
    (raw_frame(56, "<d", np.nan), {}, "nonfinite"),
    (raw_frame(96, "<d", -np.inf), {}, "nonfinite"),
    (raw_frame(40, "<B", 0xFF), {}, "malformed"),
    (raw_frame(3, "<B", 7, wire.encode(wire.Control(wire.Command.ACK), run="run1", step=1, sender="c")), {},
     "field"),
    (raw_frame(32, "<I", 1, wire.encode(wire.Control(wire.Command.ACK), run="run1", step=1, sender="c")), {},
     "field"),
    (raw_frame(32, "<I", 1, wire.encode(wire.Estimate(1, np.zeros(2), np.zeros(1)), run="run1", step=1,
                                        sender="subsystem-1")), {}, "shape"),
    (exchange()[:20], {}, "malformed"),
])
def test_each_malformation_is_rejected_with_its_reason(payload, kwargs, reason):
    with pytest.raises(wire.WireError) as info:
        wire.decode(payload, **kwargs)
    assert info.value.reason == reason
    assert str(info.value)


def test_wrong_dtype_and_truncated_data():
    env = msgpack.unpackb(checkpoint(), raw=False)
    env["body"]["x"]["dtype"] = "<f4"
    with pytest.raises(wire.WireError, match="dtype"):
        wire.decode(msgpack.packb(env, use_bin_type=True))
    env = msgpack.unpackb(checkpoint(), raw=False)
    env["body"]["x"]["data"] = env["body"]["x"]["data"][:-8]
    with pytest.raises(wire.WireError) as info:
        wire.decode(msgpack.packb(env, use_bin_type=True))
    assert info.value.reason == "shape"


@given(st.binary(max_size=400))
@settings(max_examples=2000, deadline=None)
def test_arbitrary_bytes_only_ever_raise_wire_error(data):
    try:
        wire.decode(data, run="run1")
    except wire.WireError:
        pass


@given(st.integers(0, 103), st.integers(0, 255), st.integers(0, 3))
@settings(max_examples=2000, deadline=None)
def test_a_frame_with_any_byte_changed_decodes_to_its_layout_or_is_rejected(position, value, cut):
    """Any one byte of an exchange frame changed (and 0 to 3 bytes cut): a WireError, or a message
    whose fields are the frame's bytes read by its layout, never anything else."""
    data = bytearray(exchange())
    assert len(data) == 104   # 40 header, 15 names, 1 pad, 6 floats
    data[position] = value
    data = bytes(data[:len(data) - cut])
    try:
        msg = wire.decode(data, run="run1", expect=wire.Exchange, shapes={"contribution": (6,)})
    except wire.WireError:
        return
    assert cut == 0 and msg.body.to == struct.unpack_from("<H", data, 4)[0]
    np.testing.assert_array_equal(msg.body.contribution, np.frombuffer(data, "<f8", 6, 56))


@given(st.binary(min_size=1, max_size=200), st.integers(0, 200))
@settings(max_examples=500, deadline=None)
def test_a_tagged_frame_changed_anywhere_fails_its_tag(junk, position):
    key = b"k" * 32
    good = wire.encode(wire.Exchange(1, np.ones(3)), run="run1", step=2, sender="subsystem-2", key=key)
    position %= len(good)
    bad = good[:position] + junk + good[position + len(junk):]
    if bad == good:
        return
    with pytest.raises(wire.WireError) as info:
        wire.decode(bad, run="run1", key=key)
    assert info.value.reason in ("mac", "size")


json_like = st.recursive(
    st.none() | st.booleans() | st.integers(-2**40, 2**40) | st.floats(allow_nan=True) | st.text(max_size=8)
    | st.binary(max_size=16),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4),
    max_leaves=12)


@given(st.sampled_from(["index", "x", "P"]), json_like)
@settings(max_examples=1000, deadline=None)
def test_mutated_body_fields_only_ever_raise_wire_error(field, value):
    env = msgpack.unpackb(checkpoint(), raw=False)
    env["body"][field] = value
    try:
        wire.decode(msgpack.packb(env, use_bin_type=True), run="run1", expect=wire.Checkpoint,
                    shapes={"x": (6,)})
    except wire.WireError:
        pass


# ------------------------------------------------------------------ bundles
def measurements(count, key=None):
    return [wire.encode(wire.Measurement(np.array([k, -k], dtype=float), 0.1 * k), run="run1", step=k,
                        sender="source", key=key) for k in range(count)]


def test_a_bundle_is_its_documented_layout_and_gives_back_each_message():
    """mark, count, then each message behind its u32 length (read here with struct, not wire);
    unbundled, each is the message as it was encoded, and decodes to it."""
    parts = measurements(3, key=b"k" * 32)
    data = wire.bundle(parts)
    assert data[0] == wire.BUNDLE_MARK and data[1] == 3
    at, read = 2, []
    for _ in range(3):
        (length,) = struct.unpack_from("<I", data, at)
        read.append(data[at + 4:at + 4 + length])
        at += 4 + length
    assert at == len(data) and read == parts
    assert wire.unbundle(data, max(map(len, parts))) == parts
    steps = [wire.decode(p, run="run1", key=b"k" * 32).step for p in wire.unbundle(data, 4096)]
    assert steps == [0, 1, 2]


@pytest.mark.parametrize("body", [
    wire.Control(wire.Command.ACK), wire.Status(wire.ServiceState.READY, 12, {"step": 3}),
    wire.Measurement(np.array([1.5, -2.0]), 0.25), wire.Exchange(5, np.array([0.5, 1e300])),
    wire.Checkpoint(2, np.ones(2), np.zeros((0, 0))),
])
@pytest.mark.parametrize("key", [None, b"k" * 32, "ring"])
def test_no_message_is_taken_for_a_bundle(body, key):
    """Whatever the seal (none, the shared key, a key ring), a message's first byte is never the
    bundle's mark: the receiver cannot mistake one for the other."""
    from odfdist.runtime.transport.linkkeys import key_rings, run_links

    if key == "ring":
        key = key_rings(bytes(range(32)), "run1", run_links(2, {1: {2}, 2: {1}}))["source"]
    payload = wire.encode(body, run="run1", step=1, sender="source", key=key, receivers=lambda name: True)
    assert not wire.is_bundle(payload)
    assert wire.BUNDLE_MARK not in {wire.service_id(n) for n in ("coordinator", "source", "bench", "subsystem-250")}


def test_each_malformed_bundle_is_rejected_with_its_reason():
    parts = measurements(2)
    good = wire.bundle(parts)
    length = struct.pack("<I", len(parts[0]))
    cases = [
        (bytes((wire.BUNDLE_MARK,)), "malformed"),                                   # no count
        (bytes((wire.BUNDLE_MARK, 0)), "malformed"),                                 # no messages
        (bytes((wire.BUNDLE_MARK, wire.BUNDLE_MAX + 1)) + length + parts[0], "malformed"),
        (good[:-1], "malformed"),                                                    # the last message cut
        (good[:2 + 4 + len(parts[0]) + 2], "malformed"),                             # a length cut
        (good + b"\0", "malformed"),                                                 # bytes after them
        (bytes((wire.BUNDLE_MARK, 1)) + struct.pack("<I", 10**9) + parts[0], "size"),   # a huge length
        (bytes((wire.BUNDLE_MARK, 1)) + struct.pack("<I", 5000) + bytes(5000), "size"),  # over the bound
        (bytes((wire.BUNDLE_MARK, 1)) + bytes(wire.BUNDLE_MAX * (4 + 4096) + 1), "size"),   # the whole over it
    ]
    for data, reason in cases:
        with pytest.raises(wire.WireError) as info:
            wire.unbundle(data, 4096)
        assert info.value.reason == reason, data[:12]
    with pytest.raises(wire.WireError):
        wire.bundle([])
    with pytest.raises(wire.WireError):
        wire.bundle([b"x"] * (wire.BUNDLE_MAX + 1))


@given(st.binary(max_size=600))
@settings(max_examples=2000, deadline=None)
def test_arbitrary_bytes_behind_the_mark_only_ever_raise_wire_error(data):
    try:
        parts = wire.unbundle(bytes((wire.BUNDLE_MARK,)) + data, 256)
    except wire.WireError:
        return
    assert 1 <= len(parts) <= wire.BUNDLE_MAX and all(len(p) <= 256 for p in parts)


def test_a_large_sparse_array_travels_as_its_non_zeros_and_comes_back_equal():
    """A system's matrix of SPARSE_FROM elements or more, under SPARSE_SHARE non-zero, travels as its
    flat indices and values (a 400 x 400 banded matrix: 3.6 % of its dense bytes); decoded, equal to
    the original bit for bit; a dense one and a small one travel dense as before."""
    from odfdist.runtime.transport.wire.schema import decode_array, encode_array

    band = np.diag(np.arange(1.0, 401.0)) + np.diag(np.full(399, -0.5), 1)
    sparse = encode_array(band)
    assert set(sparse) == {"shape", "dtype", "index", "data"}
    assert len(sparse["data"]) + len(sparse["index"]) < 0.04 * band.nbytes
    assert np.array_equal(decode_array("A", sparse), band)
    dense = np.random.default_rng(1).normal(size=(100, 100))
    assert "index" not in encode_array(dense) and "index" not in encode_array(np.eye(10))
    assert np.array_equal(decode_array("B", encode_array(dense)), dense)


@pytest.mark.parametrize("change, text", [
    (lambda e: {**e, "index": e["index"][::-1][:8] + e["index"][8:]}, "increasing"),
    (lambda e: {**e, "index": np.array([0, 10**7], "<i8").tobytes(), "data": e["data"][:16]}, "increasing"),
    (lambda e: {**e, "shape": [1 << 14, 1 << 14]}, "more than"),
    (lambda e: {**e, "index": e["index"][:-8]}, "one int64 per float"),
    (lambda e: {**e, "index": "0,1"}, "one int64 per float"),
    (lambda e: {**e, "extra": 1}, "not an array object"),
])
def test_a_malformed_sparse_array_is_rejected_before_any_array_is_made(change, text):
    """Indices out of order or range, a dense size past SPARSE_MAX_ELEMENTS (a forged shape cannot
    make a receiver allocate), an index that does not match the values, an extra key: WireError."""
    from odfdist.runtime.transport.wire.schema import decode_array, encode_array

    good = encode_array(np.diag(np.arange(1.0, 101.0)))
    assert "index" in good
    with pytest.raises(wire.WireError, match=text):
        decode_array("A", change(good))
