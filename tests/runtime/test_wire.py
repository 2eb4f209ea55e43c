"""The wire schema: round trips, every rejection reason, and no crash on arbitrary bytes."""

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from odfdist.runtime import wire


def exchange(**override):
    body = {"to": 2, "compensation": np.arange(6.0), "correction": np.ones(6)}
    body.update(override)
    return wire.encode("exchange", "run1", 7, "subsystem-1", body)


def test_round_trip_keeps_arrays_and_envelope():
    msg = wire.decode(exchange(), run="run1", expect="exchange", shapes={"compensation": (6,)})
    assert (msg.type, msg.run, msg.step, msg.sender) == ("exchange", "run1", 7, "subsystem-1")
    np.testing.assert_array_equal(msg.body["compensation"], np.arange(6.0))
    assert msg.nbytes == len(exchange())


def raw_envelope(**override):
    env = msgpack.unpackb(exchange(), raw=False)
    env.update(override)
    return msgpack.packb(env, use_bin_type=True)


@pytest.mark.parametrize("payload, kwargs, reason", [
    (b"\xc1\xc1\xc1", {}, "malformed"),
    (msgpack.packb([1, 2, 3]), {}, "malformed"),
    (raw_envelope(v=2), {}, "version"),
    (raw_envelope(type="gossip"), {}, "type"),
    (exchange(), {"expect": "measurement"}, "type"),
    (exchange(), {"run": "other-run"}, "run"),
    (raw_envelope(step=-1), {}, "field"),
    (raw_envelope(step="7"), {}, "field"),
    (raw_envelope(extra=1), {}, "field"),
    (exchange(compensation=np.arange(5.0)), {"shapes": {"compensation": (6,)}}, "shape"),
    (exchange(correction=np.array([1.0, np.nan, 0, 0, 0, 0])), {}, "nonfinite"),
    (exchange(correction=np.array([np.inf] * 6)), {}, "nonfinite"),
    (exchange(to="two"), {}, "field"),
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
        wire.decode(msgpack.packb(env, use_bin_type=True), run="run1", expect="exchange",
                    shapes={"compensation": (6,), "correction": (6,)})
    except wire.WireError:
        pass
