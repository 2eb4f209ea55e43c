"""The wire schema: round trips, every rejection reason, and no crash on arbitrary bytes."""

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from odfdist.runtime import wire


def exchange(**override):
    body = {"to": 2, "compensation": np.arange(6.0), "correction": np.ones(6)}
    body.update(override)
    return wire.encode(wire.Exchange(**body), run="run1", step=7, sender="subsystem-1")


def test_round_trip_keeps_arrays_and_envelope():
    msg = wire.decode(exchange(), run="run1", expect=wire.Exchange, shapes={"compensation": (6,)})
    assert (msg.type, msg.run, msg.step, msg.sender) == ("exchange", "run1", 7, "subsystem-1")
    assert isinstance(msg.body, wire.Exchange) and msg.body.to == 2
    np.testing.assert_array_equal(msg.body.compensation, np.arange(6.0))
    assert msg.nbytes == len(exchange())


@pytest.mark.parametrize("body", [
    wire.Control(wire.Command.ACK), wire.Status(wire.ServiceState.READY, 12, {"step": 3}),
    wire.Measurement(np.array([1.5, -2.0]), 0.25), wire.Estimate(1, np.zeros(3)),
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
        wire.Exchange(too=2, compensation=np.zeros(2), correction=np.zeros(2))
    with pytest.raises(wire.WireError, match="exchange.to"):
        wire.encode(wire.Exchange("2", np.zeros(2), np.zeros(2)), run="r", step=0, sender="s")
    with pytest.raises(wire.WireError, match="NaN"):
        wire.encode(wire.Measurement(np.array([np.nan]), 0.0), run="r", step=0, sender="s")
    with pytest.raises(ValueError):  # not a command
        wire.encode(wire.Control("pause"), run="r", step=0, sender="s")


def test_the_vocabulary_holds_only_what_is_sent():
    assert {c.value for c in wire.Command} == {"start", "stop", "ack"}
    assert {s.value for s in wire.ServiceState} == {"ready", "done"}


def raw_body(**override):
    """A valid exchange with body fields replaced by raw (undecoded) values, as a forger sends them."""
    env = msgpack.unpackb(exchange(), raw=False)
    env["body"].update({k: (wire.encode_array(v) if isinstance(v, np.ndarray) else v) for k, v in override.items()})
    return msgpack.packb(env, use_bin_type=True)


def raw_envelope(**override):
    env = msgpack.unpackb(exchange(), raw=False)
    env.update(override)
    return msgpack.packb(env, use_bin_type=True)


@pytest.mark.parametrize("payload, kwargs, reason", [
    (b"\xc1\xc1\xc1", {}, "malformed"),
    (msgpack.packb([1, 2, 3]), {}, "malformed"),
    (raw_envelope(v=2), {}, "version"),
    (raw_envelope(type="gossip"), {}, "type"),
    (exchange(), {"expect": wire.Measurement}, "type"),
    (raw_envelope(v=True), {}, "version"),
    (raw_envelope(v=1.0), {}, "version"),
    (raw_envelope(step=2**64 - 1), {}, "field"),
    (exchange(), {"run": "other-run"}, "run"),
    (raw_envelope(step=-1), {}, "field"),
    (raw_envelope(step="7"), {}, "field"),
    (raw_envelope(extra=1), {}, "field"),
    (exchange(compensation=np.arange(5.0)), {"shapes": {"compensation": (6,)}}, "shape"),
    (raw_body(correction=np.array([1.0, np.nan, 0, 0, 0, 0])), {}, "nonfinite"),
    (raw_body(correction=np.array([np.inf] * 6)), {}, "nonfinite"),
    (raw_body(to="two"), {}, "field"),
])
def test_each_malformation_is_rejected_with_its_reason(payload, kwargs, reason):
    with pytest.raises(wire.WireError) as info:
        wire.decode(payload, **kwargs)
    assert info.value.reason == reason
    assert str(info.value)


def test_wrong_dtype_and_truncated_data():
    env = msgpack.unpackb(exchange(), raw=False)
    env["body"]["correction"]["dtype"] = "<f4"
    with pytest.raises(wire.WireError, match="dtype"):
        wire.decode(msgpack.packb(env, use_bin_type=True))
    env = msgpack.unpackb(exchange(), raw=False)
    env["body"]["correction"]["data"] = env["body"]["correction"]["data"][:-8]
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


json_like = st.recursive(
    st.none() | st.booleans() | st.integers(-2**40, 2**40) | st.floats(allow_nan=True) | st.text(max_size=8)
    | st.binary(max_size=16),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4),
    max_leaves=12)


@given(st.sampled_from(["to", "compensation", "correction"]), json_like)
@settings(max_examples=1000, deadline=None)
def test_mutated_body_fields_only_ever_raise_wire_error(field, value):
    env = msgpack.unpackb(exchange(), raw=False)
    env["body"][field] = value
    try:
        wire.decode(msgpack.packb(env, use_bin_type=True), run="run1", expect=wire.Exchange,
                    shapes={"compensation": (6,), "correction": (6,)})
    except wire.WireError:
        pass
