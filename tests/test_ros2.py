"""The ROS 2 format against an independent implementation: our sensor_msgs/Imu CDR against rosbags'
serializer, the rmw_zenoh key, hash and attachment layout, and the REP-103 frame conversion on
known rotations (closed forms)."""

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from odfdist.errors import InputError
from odfdist.ros2 import (
    ATTACHMENT_BYTES,
    IMU_TYPE,
    IMU_TYPE_HASH,
    Attachment,
    ImuMessage,
    RosTopic,
    attitude_message,
    decode_imu,
    encode_imu,
    ned_orientation,
    parse_stream,
    ros_covariance,
    ros_orientation,
)

rosbags = pytest.importorskip("rosbags")
from rosbags.typesys import Stores, get_typestore  # noqa: E402

STORE = get_typestore(Stores.ROS2_JAZZY)


def rosbags_imu(msg: ImuMessage):
    T = STORE.types
    sec, nsec = divmod(msg.stamp_ns, 1_000_000_000)
    return T[IMU_TYPE](
        T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), msg.frame_id),
        T["geometry_msgs/msg/Quaternion"](*msg.orientation_xyzw), np.array(msg.orientation_covariance),
        T["geometry_msgs/msg/Vector3"](*msg.angular_velocity), np.array(msg.angular_velocity_covariance),
        T["geometry_msgs/msg/Vector3"](*msg.linear_acceleration), np.array(msg.linear_acceleration_covariance))


def sample_message(frame_id="imu_link", seed=0) -> ImuMessage:
    rng = np.random.default_rng(seed)
    return ImuMessage(1_767_225_600_123_456_789, frame_id, rng.normal(size=4), rng.normal(size=9), rng.normal(size=3),
                      rng.normal(size=9), rng.normal(size=3), rng.normal(size=9))


def test_our_cdr_is_rosbags_cdr_byte_for_byte():
    msg = sample_message()
    ours = encode_imu(msg)
    theirs = bytes(STORE.serialize_cdr(rosbags_imu(msg), IMU_TYPE))
    assert ours == theirs
    assert len(ours) == 324                         # frame_id "imu_link"
    assert ours[:4] == b"\x00\x01\x00\x00"          # CDR little endian
    # the documented offsets: stamp at 4, frame_id length at 12, orientation at 28 (8-aligned after the
    # 4-byte header), angular_velocity 13 doubles later, linear_acceleration 12 after that
    assert struct.unpack_from("<iI", ours, 4) == (1_767_225_600, 123_456_789)
    assert struct.unpack_from("<I", ours, 12) == (9,) and ours[16:25] == b"imu_link\x00"
    assert struct.unpack_from("<4d", ours, 28) == tuple(msg.orientation_xyzw)
    assert struct.unpack_from("<3d", ours, 28 + 13 * 8) == tuple(msg.angular_velocity)
    assert struct.unpack_from("<3d", ours, 28 + 25 * 8) == tuple(msg.linear_acceleration)


@settings(max_examples=60, deadline=None)
@given(st.text(alphabet=st.characters(min_codepoint=33, max_codepoint=0x2FF), max_size=40), st.integers(0, 2**40))
def test_any_frame_id_round_trips_through_rosbags(frame_id, nanos):
    msg = ImuMessage(nanos, frame_id, np.array([0.1, 0.2, 0.3, 0.9]))
    theirs = bytes(STORE.serialize_cdr(rosbags_imu(msg), IMU_TYPE))
    assert encode_imu(msg) == theirs
    back = decode_imu(theirs)
    assert back.frame_id == frame_id and back.stamp_ns == nanos
    np.testing.assert_array_equal(back.orientation_xyzw, msg.orientation_xyzw)
    decoded = STORE.deserialize_cdr(encode_imu(msg), IMU_TYPE)
    assert decoded.header.frame_id == frame_id


def test_malformed_payloads_are_refused_with_what_is_wrong():
    good = encode_imu(sample_message())
    for payload, needle in ((good[:10], "too short"), (good[:20], "does not fit a 20-byte"), (b"\x00\x00" + good[2:], "big-endian"),
                            (b"\x07\x01" + good[2:], "not CDR"), (good[:-8], "324"),
                            (good[:12] + struct.pack("<I", 5000) + good[16:], "frame_id length 5000")):
        with pytest.raises(InputError, match=needle):
            decode_imu(payload, "0/imu/data")


def test_the_rmw_zenoh_key_hash_and_attachment():
    topic = RosTopic("/imu/data")
    assert topic.data_key() == f"0/imu/data/sensor_msgs::msg::dds_::Imu_/{IMU_TYPE_HASH}"
    assert topic.data_key(None) == "0/imu/data/sensor_msgs::msg::dds_::Imu_/*"
    assert RosTopic("/imu/data", "bridge").data_key() == "imu/data"
    assert RosTopic("/imu/data", "bridge", prefix="robot1").data_key() == "robot1/imu/data"
    # the hash rosbags computes from the type's definition (REP-2011), for each distribution that has one
    for store in (Stores.ROS2_JAZZY, Stores.ROS2_KILTED):
        assert get_typestore(store).hash_rihs01(IMU_TYPE) == IMU_TYPE_HASH
    raw = Attachment(7, 1_767_225_600_000_000_001, bytes(range(16))).encode()
    assert len(raw) == ATTACHMENT_BYTES == 33
    assert raw[:16] == struct.pack("<qq", 7, 1_767_225_600_000_000_001) and raw[16] == 16 and raw[17:] == bytes(range(16))
    assert Attachment.decode(raw) == Attachment(7, 1_767_225_600_000_000_001, bytes(range(16)))
    with pytest.raises(InputError, match="33 bytes"):
        Attachment.decode(raw[:-1])
    node, pub = topic.tokens("a1b2", "odfdist")
    assert node == "@ros2_lv/0/a1b2/0/0/NN/%/%/odfdist"
    assert pub.startswith("@ros2_lv/0/a1b2/0/1/MP/%/%/odfdist/%imu%data/sensor_msgs::msg::dds_::Imu_/RIHS01_")


def test_stream_names_and_their_errors():
    assert str(parse_stream("ros2:/imu/data", "--imu")) == "ros2:/imu/data"
    assert parse_stream("zenoh:robot/imu", "--imu").data_key == "robot/imu"
    for text, needle in (("ros2:imu", "absolute ROS 2 topic"), ("zenoh:a/*", "concrete key"), ("http:x", "neither")):
        with pytest.raises(InputError, match=needle):
            parse_stream(text, "--imu")
    with pytest.raises(InputError, match="--ros-domain"):
        RosTopic("/imu", domain=300)


@pytest.mark.parametrize("roll, pitch, heading", [(0, 0, 0), (0, 0, 90), (10, 0, 0), (0, 20, 0), (3, -4, 135),
                                                  (-30, 45, 300)])
def test_ros_orientation_on_known_rotations(roll, pitch, heading):
    """REP-103's angles of the same attitude: yaw from east counter-clockwise = 90 - heading, pitch
    positive nose down = -pitch, roll about the same forward axis = roll."""
    ned = Rotation.from_euler("ZYX", [heading, pitch, roll], degrees=True)
    enu = ros_orientation(ned)
    yaw, ros_pitch, ros_roll = enu.as_euler("ZYX", degrees=True)
    assert (yaw - (90 - heading) + 180) % 360 - 180 == pytest.approx(0, abs=1e-9)
    assert ros_pitch == pytest.approx(-pitch, abs=1e-9) and ros_roll == pytest.approx(roll, abs=1e-9)
    # body forward in the world: north (NED x) is ENU y
    forward_ned = ned.apply([1, 0, 0])
    np.testing.assert_allclose(enu.apply([1, 0, 0]), [forward_ned[1], forward_ned[0], -forward_ned[2]], atol=1e-12)
    assert (ned_orientation(enu) * ned.inv()).magnitude() == pytest.approx(0, abs=1e-12)


def test_attitude_message_covariance_is_about_the_enu_axes():
    cov_ned = np.diag([1e-8, 4e-8, 9e-6])       # north, east, down
    msg = attitude_message(Rotation.identity(), cov_ned, 5, "base_link")
    np.testing.assert_allclose(msg.orientation_covariance.reshape(3, 3), np.diag([4e-8, 1e-8, 9e-6]))
    np.testing.assert_allclose(ros_covariance(cov_ned), np.diag([4e-8, 1e-8, 9e-6]))
    assert msg.angular_velocity_covariance[0] == -1 and msg.linear_acceleration_covariance[0] == -1
    decoded = STORE.deserialize_cdr(encode_imu(msg), IMU_TYPE)
    np.testing.assert_allclose([decoded.orientation.x, decoded.orientation.y, decoded.orientation.z,
                                decoded.orientation.w], msg.orientation_xyzw)
