"""ROS 2's GNSS messages as CDR, without a ROS install: ``sensor_msgs/msg/NavSatFix`` and the
velocity, ``geometry_msgs/msg/TwistWithCovarianceStamped`` or ``TwistStamped`` (what
nmea_navsat_driver, ublox_gps and septentrio_gnss_driver publish on ``/fix`` and
``/fix_velocity``), tested against rosbags' serializer; their rmw_zenoh type names and REP-2011
hashes are :data:`odfdist.ros2.MESSAGE_TYPES`.

Layouts after the 4-byte encapsulation header (little-endian CDR, offsets from its end; a string
is a uint32 length with its NUL, then the bytes):

NavSatFix
    stamp (int32 sec, uint32 nanosec), frame_id, status.status (int8), status.service (uint16,
    2-aligned), then 8-aligned latitude, longitude (deg), altitude (m, WGS-84 ellipsoid),
    position_covariance (9, ENU, m^2), position_covariance_type (uint8).
TwistStamped
    stamp, frame_id, then 8-aligned twist.linear (3, m/s, the world frame: ENU), twist.angular (3).
TwistWithCovarianceStamped
    the same, then covariance (36, row-major, linear part first).

What the values mean here (the fix's 1 sigma, the velocity turned to NED) is written once, in
:mod:`odfdist.imu.gnssbag`, for bags and streams alike.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .ros2 import TWIST_COV_TYPE, TWIST_TYPE, pad, read_header, write_header

STATUS_NO_FIX = -1
STATUS_FIX = 0
SERVICE_GPS = 1
COVARIANCE_TYPE_DIAGONAL_KNOWN = 2
MAX_PAYLOAD = 1024            # bytes: either message with a frame_id of MAX_FRAME_ID bytes is < 700


@dataclass(frozen=True)
class FixMessage:
    """sensor_msgs/msg/NavSatFix: stamp (ns since the epoch), frame_id, status (-1 no fix, 0 fix, 1 SBAS,
    2 GBAS), service (bit mask), latitude and longitude (deg), altitude (m), position_covariance (9,)
    ENU m^2 row-major and its type (0 unknown, 1 approximated, 2 diagonal known, 3 known)."""

    stamp_ns: int
    frame_id: str
    status: int
    service: int
    latitude_deg: float
    longitude_deg: float
    altitude_m: float
    position_covariance: np.ndarray
    covariance_type: int


@dataclass(frozen=True)
class VelocityMessage:
    """TwistWithCovarianceStamped (``covariance`` (36,), row-major, linear first) or TwistStamped
    (``covariance`` None): stamp (ns), frame_id, linear (3,) m/s in the world frame (ENU), angular (3,) rad/s."""

    stamp_ns: int
    frame_id: str
    linear: np.ndarray
    angular: np.ndarray
    covariance: np.ndarray | None = None

    @property
    def msg_type(self) -> str:
        return TWIST_TYPE if self.covariance is None else TWIST_COV_TYPE


def _doubles(values, count: int, what: str) -> bytes:
    v = np.asarray(values, dtype="<f8").reshape(-1)
    if v.shape != (count,):
        raise InputError(f"{what}: {v.shape[0]} numbers, the message holds {count}")
    return v.tobytes()


def encode_fix(msg: FixMessage) -> bytes:
    """The CDR payload (little endian, its encapsulation header first) of a NavSatFix."""
    out = write_header(msg.frame_id, msg.stamp_ns)
    out.extend(struct.pack("<b", msg.status))
    pad(out, 2)
    out.extend(struct.pack("<H", msg.service))
    pad(out, 8)
    out.extend(_doubles([msg.latitude_deg, msg.longitude_deg, msg.altitude_m], 3, "NavSatFix position"))
    out.extend(_doubles(msg.position_covariance, 9, "position_covariance"))
    out.extend(struct.pack("<B", msg.covariance_type))
    return bytes(out)


def encode_velocity(msg: VelocityMessage) -> bytes:
    """The CDR payload of a TwistWithCovarianceStamped (covariance given) or TwistStamped."""
    out = write_header(msg.frame_id, msg.stamp_ns)
    pad(out, 8)
    out.extend(_doubles(msg.linear, 3, "twist.linear") + _doubles(msg.angular, 3, "twist.angular"))
    if msg.covariance is not None:
        out.extend(_doubles(msg.covariance, 36, "twist covariance"))
    return bytes(out)


def _read_header(payload: bytes | memoryview, what: str, name: str) -> tuple[bytes, int, str, int]:
    """odfdist.ros2.read_header's answer, for a payload no larger than either message can be."""
    if len(payload) > MAX_PAYLOAD:
        raise InputError(f"{what}: {len(payload)} bytes, more than a {name} ({MAX_PAYLOAD})")
    return read_header(payload, what, name)


def _fits(body: bytes, end: int, what: str, name: str) -> None:
    """A payload holds exactly the message (CDR may pad its end to 8 bytes)."""
    if not end <= len(body) < end + 8:
        raise InputError(f"{what}: {len(body) + 4} bytes, a {name} with this frame_id has {end + 4}")


def decode_fix(payload: bytes | memoryview, what: str = "payload") -> FixMessage:
    """A CDR NavSatFix, checked before any value is used; ``what`` names it in the error."""
    body, stamp, frame_id, at = _read_header(payload, what, "sensor_msgs/NavSatFix")
    service_at = (at + 1 + 1) // 2 * 2
    start = (service_at + 2 + 7) // 8 * 8
    _fits(body, start + 12 * 8 + 1, what, "sensor_msgs/NavSatFix")
    (status,) = struct.unpack_from("<b", body, at)
    (service,) = struct.unpack_from("<H", body, service_at)
    v = np.frombuffer(body, dtype="<f8", count=12, offset=start).astype(float)
    return FixMessage(stamp, frame_id, status, service, float(v[0]), float(v[1]), float(v[2]), v[3:12],
                      body[start + 96])


def decode_velocity(payload: bytes | memoryview, what: str = "payload") -> VelocityMessage:
    """A CDR TwistWithCovarianceStamped or TwistStamped, told apart by length (a plain or bridge key
    carries no type), checked before any value is used."""
    body, stamp, frame_id, at = _read_header(payload, what, "velocity message")
    start = (at + 7) // 8 * 8
    with_cov, plain = start + 42 * 8, start + 6 * 8
    if with_cov <= len(body) < with_cov + 8:
        count = 42
    elif plain <= len(body) < plain + 8:
        count = 6
    else:
        raise InputError(f"{what}: {len(body) + 4} bytes, neither a geometry_msgs/TwistWithCovarianceStamped "
                         f"({with_cov + 4}) nor a TwistStamped ({plain + 4}) with this frame_id")
    v = np.frombuffer(body, dtype="<f8", count=count, offset=start).astype(float)
    return VelocityMessage(stamp, frame_id, v[0:3], v[3:6], v[6:42] if count == 42 else None)
