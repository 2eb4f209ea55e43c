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


# ---------------------------------------------------------------- the GNSS messages
def rosbags_header(stamp_ns: int, frame_id: str):
    T = STORE.types
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    return T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id)


@settings(max_examples=40, deadline=None)
@given(frame_id=st.text(st.characters(min_codepoint=33, max_codepoint=0x2FF), min_size=0, max_size=12),
       status=st.sampled_from([-1, 0, 1, 2]), cov_type=st.integers(0, 3), seed=st.integers(0, 2**16))
def test_navsatfix_cdr_is_rosbags_cdr_and_reads_back(frame_id, status, cov_type, seed):
    """Our NavSatFix bytes equal rosbags' serializer's for any frame_id (its alignment padding moves
    with the string's length), and decode to the message written."""
    from odfdist.ros2 import FIX_TYPE
    from odfdist.ros2gnss import FixMessage, decode_fix, encode_fix

    rng = np.random.default_rng(seed)
    msg = FixMessage(1_767_225_600_000_000_000 + seed, frame_id, status, 1 + seed % 15, *rng.normal(size=3) * 50,
                     rng.normal(size=9), cov_type)
    T = STORE.types
    theirs = STORE.serialize_cdr(T[FIX_TYPE](
        rosbags_header(msg.stamp_ns, frame_id), T["sensor_msgs/msg/NavSatStatus"](status=status, service=msg.service),
        msg.latitude_deg, msg.longitude_deg, msg.altitude_m, np.array(msg.position_covariance), cov_type), FIX_TYPE)
    assert encode_fix(msg) == bytes(theirs)
    back = decode_fix(bytes(theirs))
    assert (back.stamp_ns, back.frame_id, back.status, back.service, back.covariance_type) == \
        (msg.stamp_ns, frame_id, status, msg.service, cov_type)
    assert [back.latitude_deg, back.longitude_deg, back.altitude_m] == [msg.latitude_deg, msg.longitude_deg, msg.altitude_m]
    np.testing.assert_array_equal(back.position_covariance, msg.position_covariance)


@pytest.mark.parametrize("with_covariance", [True, False])
@pytest.mark.parametrize("frame_id", ["", "gnss", "septentrio_gnss_antenna"])
def test_twist_cdr_is_rosbags_cdr_and_the_two_types_are_told_apart(with_covariance, frame_id):
    from odfdist.ros2 import TWIST_COV_TYPE, TWIST_TYPE
    from odfdist.ros2gnss import VelocityMessage, decode_velocity, encode_velocity

    rng = np.random.default_rng(len(frame_id))
    msg = VelocityMessage(1_767_225_600_500_000_000, frame_id, rng.normal(size=3), rng.normal(size=3),
                          rng.normal(size=36) if with_covariance else None)
    T = STORE.types
    twist = T["geometry_msgs/msg/Twist"](T["geometry_msgs/msg/Vector3"](*msg.linear),
                                         T["geometry_msgs/msg/Vector3"](*msg.angular))
    if with_covariance:
        theirs = STORE.serialize_cdr(T[TWIST_COV_TYPE](rosbags_header(msg.stamp_ns, frame_id), T[
            "geometry_msgs/msg/TwistWithCovariance"](twist, np.array(msg.covariance))), TWIST_COV_TYPE)
    else:
        theirs = STORE.serialize_cdr(T[TWIST_TYPE](rosbags_header(msg.stamp_ns, frame_id), twist), TWIST_TYPE)
    assert encode_velocity(msg) == bytes(theirs)
    back = decode_velocity(bytes(theirs))
    assert back.msg_type == msg.msg_type and back.frame_id == frame_id and back.stamp_ns == msg.stamp_ns
    np.testing.assert_array_equal(back.linear, msg.linear)
    if with_covariance:
        np.testing.assert_array_equal(back.covariance, msg.covariance)


def test_gnss_payloads_that_are_not_the_message_are_refused_naming_it():
    from odfdist.ros2gnss import FixMessage, decode_fix, decode_velocity, encode_fix

    good = encode_fix(FixMessage(0, "gnss", 0, 1, 45.0, 10.0, 100.0, np.zeros(9), 0))
    with pytest.raises(InputError, match="on /fix: 40 bytes, a sensor_msgs/NavSatFix with this frame_id has 125"):
        decode_fix(good[:40], "on /fix")
    with pytest.raises(InputError, match="big-endian"):
        decode_fix(b"\x00\x00" + good[2:])
    with pytest.raises(InputError, match="neither a geometry_msgs/TwistWithCovarianceStamped"):
        decode_velocity(good, "on /fix_velocity")     # a fix on the velocity's key
    with pytest.raises(InputError, match="more than"):
        decode_velocity(b"\x00\x01\x00\x00" + b"\x00" * 5000)


def test_the_gnss_types_hashes_are_rosbags_rihs01():
    """The REP-2011 hashes in rmw_zenoh's keys, against rosbags' own computation of them."""
    from odfdist.ros2 import MESSAGE_TYPES

    for msg_type, (dds, type_hash) in MESSAGE_TYPES.items():
        assert type_hash == STORE.hash_rihs01(msg_type)
        package, _, name = msg_type.split("/")
        assert dds == f"{package}::msg::dds_::{name}_"
    fix = RosTopic("/fix", msg_type="sensor_msgs/msg/NavSatFix")
    assert fix.data_key() == "0/fix/sensor_msgs::msg::dds_::NavSatFix_/" + MESSAGE_TYPES["sensor_msgs/msg/NavSatFix"][1]
    assert fix.data_key(None) == "0/fix/sensor_msgs::msg::dds_::NavSatFix_/*"
    assert RosTopic("/fix_velocity", msg_type=None).data_key(None) == "0/fix_velocity/*/*"
