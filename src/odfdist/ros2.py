"""ROS 2 on Zenoh without a ROS install: the sensor_msgs/msg/Imu message as CDR, the rmw_zenoh
key expressions, attachment and liveliness tokens, and the frames ROS expects.

Nothing here opens a Zenoh session (that is :mod:`odfdist.runtime.transport.rostopic`); this module is
the format, tested against rosbags' own CDR serializer.

Key schemes (``--ros-keys``):

``rmw_zenoh`` (Jazzy 0.2.4+, Kilted, Rolling 0.6+)
    data ``<domain>/<topic without leading slash>/sensor_msgs::msg::dds_::Imu_/<type hash>``
    (a subscriber takes ``*`` for the hash, so that Humble's ``TypeHashNotSupported`` matches
    too); payload CDR with its 4-byte encapsulation header; attachment of 33 bytes: int64
    sequence number, int64 source timestamp (ns), the LEB128 length 16 and the 16-byte publisher
    GID (zenoh-ext serialization, little endian); a publisher is seen by ``ros2 topic list``
    through its liveliness tokens ``@ros2_lv/<domain>/<zid>/<nid>/<eid>/MP/<enclave>/<namespace>/
    <node>/<topic>/<type>/<hash>/<qos>`` (names with ``/`` written ``%``) beside the node's ``NN``.
``bridge`` (zenoh-bridge-ros2dds)
    data ``[<prefix>/]<topic without leading slash>``, CDR with the same header, no attachment.

Frames: odfdist's body axes are forward-right-down and its navigation frame north-east-down;
ROS's (REP-103) are forward-left-up and east-north-up.  :func:`ros_orientation` turns an
attitude C_nb (body FRD in NED) into the orientation ROS expects (body FLU in ENU), written
once here.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import InputError

IMU_TYPE = "sensor_msgs/msg/Imu"
FIX_TYPE = "sensor_msgs/msg/NavSatFix"
TWIST_COV_TYPE = "geometry_msgs/msg/TwistWithCovarianceStamped"
TWIST_TYPE = "geometry_msgs/msg/TwistStamped"
VELOCITY_TYPES = (TWIST_COV_TYPE, TWIST_TYPE)
#: ROS type -> (its DDS name in rmw_zenoh's keys, its REP-2011 type hash: Jazzy, Kilted and Rolling,
#: whose types have not changed); the GNSS messages' CDR is odfdist.ros2gnss
MESSAGE_TYPES = {
    IMU_TYPE: ("sensor_msgs::msg::dds_::Imu_",
               "RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b"),
    FIX_TYPE: ("sensor_msgs::msg::dds_::NavSatFix_",
               "RIHS01_62223ab3fe210a15976021da7afddc9e200dc9ec75231c1b6a557fc598a65404"),
    TWIST_COV_TYPE: ("geometry_msgs::msg::dds_::TwistWithCovarianceStamped_",
                     "RIHS01_77b67434531e6529b7a0091357b186b6ebdb17fd9ffd3e0c7ce9d3fb11a44563"),
    TWIST_TYPE: ("geometry_msgs::msg::dds_::TwistStamped_",
                 "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"),
}
IMU_DDS_TYPE, IMU_TYPE_HASH = MESSAGE_TYPES[IMU_TYPE]
CDR_LE = b"\x00\x01"               # encapsulation: plain CDR, little endian; then two option bytes
CDR_BE = b"\x00\x00"
GID_BYTES = 16
ATTACHMENT_BYTES = 8 + 8 + 1 + GID_BYTES
KEY_SCHEMES = ("rmw_zenoh", "bridge")
MAX_FRAME_ID = 256                 # bytes: a frame_id is a short name
#: liveliness QoS field for rmw's default profile (reliable, volatile, keep last 10): every field default
DEFAULT_QOS = "::,:,:,:,,"
NOT_PROVIDED = np.array([-1.0] + [0.0] * 8)   # sensor_msgs/Imu: a covariance whose first element is -1
NED_FRAME_SUFFIX = "_ned"          # REP-145: a frame_id so ending is north-east-down / forward-right-down


def body_axes(frame_id: str, axes: str | None = None) -> str:
    """The body axes of an Imu message: ``axes`` where given (frd, flu, rfu), else frd for a frame_id
    ending in _ned (REP-145), else flu (REP-103)."""
    return axes or ("frd" if frame_id.endswith(NED_FRAME_SUFFIX) else "flu")


# ---------------------------------------------------------------- the message
@dataclass(frozen=True)
class ImuMessage:
    """sensor_msgs/msg/Imu: stamp (ns since the epoch), frame_id, orientation quaternion (x, y, z, w),
    angular_velocity (rad/s), linear_acceleration (m/s^2), each with its row-major 3 x 3 covariance
    (9,) in the message's frame."""

    stamp_ns: int
    frame_id: str
    orientation_xyzw: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))
    orientation_covariance: np.ndarray = field(default_factory=lambda: NOT_PROVIDED.copy())
    angular_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    angular_velocity_covariance: np.ndarray = field(default_factory=lambda: np.zeros(9))
    linear_acceleration: np.ndarray = field(default_factory=lambda: np.zeros(3))
    linear_acceleration_covariance: np.ndarray = field(default_factory=lambda: np.zeros(9))


_STAMP = struct.Struct("<iI")
_FLOATS = 4 + 9 + 3 + 9 + 3 + 9      # the 37 float64 after the header


def _frame_layout(frame_len: int) -> tuple[int, int]:
    """(offset of the first float64 after the encapsulation header, payload length) for a frame_id of
    ``frame_len`` bytes: stamp 8, string length 4, the string and its NUL, padding to 8."""
    end = 8 + 4 + frame_len + 1
    start = (end + 7) // 8 * 8
    return start, start + 8 * _FLOATS


def write_header(frame_id: str, stamp_ns: int) -> bytearray:
    """A stamped message's CDR start, checked: the encapsulation header (little endian), the stamp and
    the frame_id with its NUL, unpadded (the inverse of :func:`read_header`)."""
    frame = frame_id.encode("utf-8")
    if len(frame) > MAX_FRAME_ID or b"\x00" in frame:
        raise InputError(f"frame_id: {frame_id!r} is not a frame name (at most {MAX_FRAME_ID} bytes, no NUL)")
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    if not -2**31 <= sec < 2**31:
        raise InputError(f"stamp: {stamp_ns} ns does not fit builtin_interfaces/Time")
    return bytearray(CDR_LE + b"\x00\x00" + _STAMP.pack(sec, nanosec) + struct.pack("<I", len(frame) + 1)
                     + frame + b"\x00")


def pad(out: bytearray, align: int) -> None:
    """Pad ``out`` to ``align`` bytes from the end of the encapsulation header (CDR aligns from there)."""
    out.extend(b"\x00" * (-(len(out) - 4) % align))


def encode_imu(msg: ImuMessage) -> bytes:
    """The CDR payload (little endian, with its encapsulation header) of ``msg``."""
    out = write_header(msg.frame_id, msg.stamp_ns)
    pad(out, 8)
    floats = np.concatenate([msg.orientation_xyzw, msg.orientation_covariance, msg.angular_velocity,
                             msg.angular_velocity_covariance, msg.linear_acceleration,
                             msg.linear_acceleration_covariance]).astype("<f8")
    if floats.shape != (_FLOATS,):
        raise InputError(f"sensor_msgs/Imu: {floats.shape[0]} numbers, the message holds {_FLOATS}")
    out.extend(floats.tobytes())
    return bytes(out)


def read_header(payload: bytes | memoryview, what: str, name: str) -> tuple[bytes, int, str, int]:
    """A stamped message's CDR start, checked: (the bytes after the 4-byte encapsulation header,
    the stamp in ns, the frame_id, the offset after it in those bytes); ``name`` is the message
    type and ``what`` the payload (the key it came on) in the error."""
    data = bytes(payload)
    if len(data) < 4 + 12:
        raise InputError(f"{what}: {len(data)} bytes, too short for a CDR {name}")
    if data[0:2] == CDR_BE:
        raise InputError(f"{what}: big-endian CDR; only little-endian CDR (ROS 2's) is read")
    if data[0:2] != CDR_LE:
        raise InputError(f"{what}: encapsulation {data[0:4].hex()}, not CDR (00 01 00 00)")
    body = data[4:]
    sec, nanosec = _STAMP.unpack_from(body, 0)
    (length,) = struct.unpack_from("<I", body, 8)
    if not 1 <= length <= MAX_FRAME_ID + 1 or 12 + length > len(body) or body[12 + length - 1] != 0:
        raise InputError(f"{what}: frame_id length {length} does not fit a {len(data)}-byte {name}")
    if nanosec >= 1_000_000_000:
        raise InputError(f"{what}: nanosec {nanosec} >= 1e9")
    try:
        frame_id = body[12:12 + length - 1].decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{what}: frame_id is not UTF-8") from None
    return body, sec * 1_000_000_000 + nanosec, frame_id, 12 + length


def decode_imu(payload: bytes | memoryview, what: str = "payload") -> ImuMessage:
    """A CDR sensor_msgs/msg/Imu (encapsulation header first), checked before any value is used;
    ``what`` names the payload in the error (the key it came on)."""
    body, stamp_ns, frame_id, _ = read_header(payload, what, "sensor_msgs/Imu")
    start, total = _frame_layout(len(frame_id.encode("utf-8")))
    if not total <= len(body) < total + 8:
        raise InputError(f"{what}: {len(body) + 4} bytes, a sensor_msgs/Imu with this frame_id has {4 + total}")
    v = np.frombuffer(body, dtype="<f8", count=_FLOATS, offset=start).astype(float)
    return ImuMessage(stamp_ns, frame_id, v[0:4], v[4:13], v[13:16], v[16:25], v[25:28], v[28:37])


# ---------------------------------------------------------------- rmw_zenoh's attachment
@dataclass(frozen=True)
class Attachment:
    """rmw_zenoh's per-sample attachment: sequence number (per publisher, from 1), source timestamp
    (ns since the epoch), publisher GID (16 bytes)."""

    sequence: int
    source_timestamp_ns: int
    gid: bytes

    def encode(self) -> bytes:
        if len(self.gid) != GID_BYTES:
            raise InputError(f"gid: {len(self.gid)} bytes, a ROS GID has {GID_BYTES}")
        return struct.pack("<qqB", self.sequence, self.source_timestamp_ns, GID_BYTES) + bytes(self.gid)

    @classmethod
    def decode(cls, data: bytes | memoryview, what: str = "attachment") -> "Attachment":
        raw = bytes(data)
        if len(raw) != ATTACHMENT_BYTES or raw[16] != GID_BYTES:
            raise InputError(f"{what}: {len(raw)} bytes, not rmw_zenoh's attachment (sequence, timestamp, 16-byte GID; "
                             f"{ATTACHMENT_BYTES} bytes)")
        sequence, stamp = struct.unpack_from("<qq", raw, 0)
        return cls(sequence, stamp, raw[17:])


# ---------------------------------------------------------------- where a topic lives
def mangle(name: str) -> str:
    """A ROS name inside a liveliness token: '/' written '%' (an empty name is '%')."""
    return name.replace("/", "%") if name else "%"


def check_topic(topic: str, option: str = "--topic") -> str:
    """A ROS 2 topic name (absolute; letters, digits, _ and / only)."""
    body = topic[1:] if topic.startswith("/") else topic
    if not topic.startswith("/") or not body or "//" in topic or topic.endswith("/") or \
            not all(c.isalnum() or c in "_/" for c in body) or body[0].isdigit():
        raise InputError(f"{option}: {topic!r} is not an absolute ROS 2 topic name such as /imu/data")
    return topic


@dataclass(frozen=True)
class RosTopic:
    """A ROS 2 topic on Zenoh: ``topic`` ('/imu/data'), the key scheme (rmw_zenoh or bridge), the
    ROS domain (rmw_zenoh) or the bridge's key prefix."""

    topic: str
    scheme: str = "rmw_zenoh"
    domain: int = 0
    prefix: str = ""
    msg_type: str | None = IMU_TYPE    # a key of MESSAGE_TYPES; None: a subscriber taking any type

    def __post_init__(self) -> None:
        check_topic(self.topic)
        if self.msg_type is not None and self.msg_type not in MESSAGE_TYPES:
            raise InputError(f"message type: {self.msg_type!r} is not one of {list(MESSAGE_TYPES)}")
        if self.scheme not in KEY_SCHEMES:
            raise InputError(f"--ros-keys: {self.scheme!r} is not one of {list(KEY_SCHEMES)}")
        if not isinstance(self.domain, int) or not 0 <= self.domain <= 232:
            raise InputError(f"--ros-domain: {self.domain!r} is not a ROS domain id (0 to 232)")

    def data_key(self, type_hash: str | None = "") -> str:
        """The key a sample is put on: its type's hash (""), or a subscriber's None: any hash."""
        name = self.topic.strip("/")
        if self.scheme == "bridge":
            return f"{self.prefix.strip('/')}/{name}" if self.prefix else name
        if self.msg_type is None:
            return f"{self.domain}/{name}/*/*"
        dds, own_hash = MESSAGE_TYPES[self.msg_type]
        return f"{self.domain}/{name}/{dds}/{(own_hash if type_hash == '' else type_hash) or '*'}"

    def tokens(self, zid: str, node: str, node_id: int = 0, entity_id: int = 1) -> tuple[str, str]:
        """rmw_zenoh's liveliness tokens (node, publisher) that make this publisher visible to ROS."""
        node_token = f"@ros2_lv/{self.domain}/{zid}/{node_id}/{node_id}/NN/%/%/{mangle(node)}"
        dds, type_hash = MESSAGE_TYPES[self.msg_type or IMU_TYPE]
        pub_token = (f"@ros2_lv/{self.domain}/{zid}/{node_id}/{entity_id}/MP/%/%/{mangle(node)}/{mangle(self.topic)}/"
                     f"{dds}/{type_hash}/{DEFAULT_QOS}")
        return node_token, pub_token


@dataclass(frozen=True)
class StreamName:
    """What ``--imu`` / ``--publish`` names on Zenoh: a ROS 2 topic (``ros2:/imu/data``) or a plain key
    expression (``zenoh:KEY``, CDR sensor_msgs/Imu payloads, no attachment needed)."""

    ros: RosTopic | None = None
    key: str | None = None

    @property
    def data_key(self) -> str:
        return self.key if self.ros is None else self.ros.data_key()

    @property
    def subscribe_key(self) -> str:
        return self.key if self.ros is None else self.ros.data_key(None)

    def __str__(self) -> str:
        return f"zenoh:{self.key}" if self.ros is None else f"ros2:{self.ros.topic}"


def is_stream(text: str | None) -> bool:
    return bool(text) and text.split(":", 1)[0] in ("ros2", "zenoh") and ":" in text


def parse_stream(text: str, option: str, scheme: str = "rmw_zenoh", domain: int = 0, prefix: str = "") -> StreamName:
    """``ros2:/TOPIC`` or ``zenoh:KEY`` -> StreamName (the scheme, domain and prefix for ros2)."""
    kind, _, rest = text.partition(":")
    if kind == "ros2":
        return StreamName(ros=RosTopic(check_topic(rest, option), scheme, domain, prefix))
    if kind == "zenoh":
        if not rest or any(c in rest for c in "*$?#") or rest.startswith("/") or rest.endswith("/") or "//" in rest:
            raise InputError(f"{option}: {text!r}: zenoh:KEY takes one concrete key such as imu/data")
        return StreamName(key=rest)
    raise InputError(f"{option}: {text!r} is neither ros2:/TOPIC nor zenoh:KEY")


# ---------------------------------------------------------------- frames (REP-103)
#: NED -> ENU and FRD -> FLU are the same swap of axes: rotations of 180 deg
ENU_FROM_NED = Rotation.from_matrix([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
FRD_FROM_FLU = Rotation.from_matrix([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


def ros_orientation(ned_frd: Rotation) -> Rotation:
    """The orientation of body FLU in ENU (REP-103) from C_nb, body FRD in NED: C_enu,flu =
    C_enu,ned C_ned,frd C_frd,flu."""
    return ENU_FROM_NED * ned_frd * FRD_FROM_FLU


def ned_orientation(enu_flu: Rotation) -> Rotation:
    """The inverse of :func:`ros_orientation`: C_nb (body FRD in NED) from a ROS orientation."""
    return ENU_FROM_NED.inv() * enu_flu * FRD_FROM_FLU.inv()


def ros_covariance(cov_ned: np.ndarray) -> np.ndarray:
    """A 3 x 3 small-rotation covariance about the NED axes (rad^2) about the ENU axes instead."""
    M = ENU_FROM_NED.as_matrix()
    return M @ np.asarray(cov_ned, dtype=float) @ M.T


def attitude_message(ned_frd: Rotation, phi_cov_ned: np.ndarray, stamp_ns: int, frame_id: str) -> ImuMessage:
    """An attitude as sensor_msgs/Imu: orientation of body FLU in ENU, orientation_covariance the
    attitude error's covariance about the ENU axes (x east, y north, z up; rad^2), rates and
    accelerations not provided (-1 first, as the message's comment says)."""
    cov = ros_covariance(phi_cov_ned)
    if not np.all(np.isfinite(cov)):
        raise InputError("attitude covariance: not finite")
    return ImuMessage(int(stamp_ns), frame_id, ros_orientation(ned_frd).as_quat(), cov.reshape(9),
                      np.zeros(3), NOT_PROVIDED.copy(), np.zeros(3), NOT_PROVIDED.copy())


def stamp_ns(seconds: float) -> int:
    """s since the epoch -> ns (int)."""
    return int(math.floor(seconds * 1e9 + 0.5))
