"""GNSS in ROS bags: ``sensor_msgs/msg/NavSatFix`` and a velocity topic
(``geometry_msgs/msg/TwistWithCovarianceStamped`` or ``TwistStamped``) read into a
:class:`~.gnss.GnssLog`, and written from one beside a drive's IMU messages.

What the messages mean here (REP-103, sensor_msgs/NavSatFix's own comments):

* NavSatFix: latitude, longitude (deg), altitude (m above the WGS-84 ellipsoid); a
  ``status.status`` below 0 (STATUS_NO_FIX) is a fix missing, refused in one line as a csv row
  without one; ``position_covariance`` (ENU, m^2, row-major) used where its type is not
  COVARIANCE_TYPE_UNKNOWN: the fix's 1 sigma is the root of its diagonal's mean.
* The velocity: ``twist.linear`` in the world frame of REP-103, east-north-up (what
  nmea_navsat_driver publishes), turned to NED; TwistWithCovarianceStamped's covariance (6 x 6,
  linear part first) used where non-zero. Taken at each fix's stamp by linear interpolation
  between the velocity messages around it (fixes outside the velocity's span are left out).
* Time: the header stamps, on the IMU log's clock: seconds from its time 0 (``epoch_ns``, the
  stamp of the bag's first Imu message), so both topics must come from one clock.
"""

from __future__ import annotations

import math

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..ros2 import FIX_TYPE, VELOCITY_TYPES
from ..ros2gnss import COVARIANCE_TYPE_DIAGONAL_KNOWN, SERVICE_GPS, STATUS_FIX
from .gnss import GnssLog, check_consistency, check_fix_times, given_sigmas, read_gnss_csv
from .rosbag import _rosbags, is_bag


def _topic(source: str, reader, types: tuple[str, ...], topic: str | None, what: str) -> tuple[str, str]:
    """(topic, its type): the one named, or the bag's only one of ``types``."""
    found = {c.topic: c.msgtype for c in reader.connections if c.msgtype in types}
    listing = ", ".join(f"{t} ({m})" for t, m in sorted(found.items())) or "none"
    if topic is None:
        if len(found) == 1:
            return next(iter(found.items()))
        raise InputError(f"`gnss_topics`: {source} holds {len(found)} {what} topics ({listing}): name one")
    if topic not in found:
        raise InputError(f"`gnss_topics`: {topic!r} is not a {what} topic of {source}; its {what} topics: {listing}")
    return topic, found[topic]


def fix_sigma_m(covariance, covariance_type: int) -> float:
    """A NavSatFix's 1 sigma per axis (m): the root of its covariance diagonal's mean, NaN where
    its type is COVARIANCE_TYPE_UNKNOWN (0)."""
    cov = np.asarray(covariance, dtype=float)
    return float(np.sqrt(np.mean(cov[[0, 4, 8]]))) if covariance_type > 0 else float("nan")


def velocity_ned(linear_enu) -> tuple[float, float, float]:
    """A twist's linear velocity, REP-103's east-north-up, as north, east, down (m/s)."""
    east, north, up = (float(v) for v in linear_enu)
    return north, east, -up


def velocity_sigma_m_s(covariance) -> float:
    """A TwistWithCovariance's 1 sigma per axis (m/s): the root of its linear diagonal's mean; NaN
    for none (TwistStamped: None) or an all-zero one (not provided)."""
    if covariance is None:
        return float("nan")
    diag = np.asarray(covariance, dtype=float)[[0, 7, 14]]
    return float(np.sqrt(np.mean(diag))) if np.any(diag > 0) else float("nan")


def fix_covariance(sigma_pos_m: float) -> np.ndarray:
    """The NavSatFix position_covariance (9,) ENU m^2 of a 1 sigma per axis (m): diagonal, written
    with COVARIANCE_TYPE_DIAGONAL_KNOWN (the inverse of :func:`fix_sigma_m`)."""
    return np.diag(np.full(3, float(sigma_pos_m) ** 2)).reshape(-1)


def velocity_enu(vel_ned_m_s) -> np.ndarray:
    """North, east, down (m/s) as a twist's REP-103 east-north-up (the inverse of :func:`velocity_ned`)."""
    north, east, down = (float(v) for v in vel_ned_m_s)
    return np.array([east, north, -down])


def velocity_covariance(sigma_vel_m_s: float) -> np.ndarray:
    """A TwistWithCovariance's covariance (36,) row-major of a linear 1 sigma per axis (m/s), the
    angular part zero (the inverse of :func:`velocity_sigma_m_s`)."""
    cov = np.zeros((6, 6))
    cov[:3, :3] = np.eye(3) * float(sigma_vel_m_s) ** 2
    return cov.reshape(-1)


def _stamp(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def read_gnss_rosbag(path: str | Path, epoch_ns: int | None, fix_topic: str | None = None,
                     velocity_topic: str | None = None, sigma_pos_m: float | None = None,
                     sigma_vel_m_s: float | None = None) -> GnssLog:
    """The bag's fixes and velocities as a GNSS log on the IMU's clock (module docstring); epoch_ns:
    the IMU log's time 0 (an :class:`~.samples.ImuLog` read from a bag has it; None: refused)."""
    if epoch_ns is None:
        raise InputError(f"`gnss`: {path}: a bag's GNSS stamps need the IMU log from a bag on the same clock")
    AnyReader, AnyReaderError, Stores, get_typestore = _rosbags()
    source = str(path)
    fixes, velocities = [], []
    try:
        with AnyReader([Path(path)], default_typestore=get_typestore(Stores.LATEST)) as reader:
            fix_name, _ = _topic(source, reader, (FIX_TYPE,), fix_topic, "NavSatFix")
            vel_name, vel_type = _topic(source, reader, VELOCITY_TYPES, velocity_topic, "velocity")
            conns = [c for c in reader.connections if c.topic in (fix_name, vel_name)]
            for conn, _, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                if conn.topic == fix_name:
                    fixes.append((_stamp(msg), int(msg.status.status), msg.latitude, msg.longitude, msg.altitude,
                                  fix_sigma_m(msg.position_covariance, msg.position_covariance_type)))
                else:
                    twist = msg.twist.twist if vel_type == VELOCITY_TYPES[0] else msg.twist
                    cov = msg.twist.covariance if vel_type == VELOCITY_TYPES[0] else None
                    lin = twist.linear
                    velocities.append((_stamp(msg), *velocity_ned([lin.x, lin.y, lin.z]), velocity_sigma_m_s(cov)))
    except InputError:
        raise
    except (AnyReaderError, OSError, KeyError, ValueError, AttributeError) as exc:
        raise InputError(f"`gnss`: {source}: cannot read it as a ROS bag: {exc}") from None
    for k, fix in enumerate(fixes):
        if fix[1] < 0:
            raise InputError(f"`gnss`: {source} {fix_name}: message {k} (t = {(fix[0] - epoch_ns) * 1e-9:g} s): no fix "
                             f"(status {fix[1]})")
    if len(fixes) < 2 or len(velocities) < 2:
        raise InputError(f"`gnss`: {source}: {len(fixes)} fixes on {fix_name} and {len(velocities)} velocities on "
                         f"{vel_name}; at least 2 of each needed")
    f = np.array(fixes, dtype=float)
    v = np.array(velocities, dtype=float)
    t_fix = (np.array([x[0] for x in fixes], dtype=np.int64) - epoch_ns) * 1e-9
    t_vel = (np.array([x[0] for x in velocities], dtype=np.int64) - epoch_ns) * 1e-9
    where = lambda r: f"{fix_name} message {r}"   # noqa: E731
    check_fix_times(f"`gnss`: {source}", t_fix, f[:, 2], where)
    check_fix_times(f"`gnss`: {source}", t_vel, None, lambda r: f"{vel_name} message {r}")
    inside = (t_fix >= t_vel[0]) & (t_fix <= t_vel[-1])
    vel = np.column_stack([np.interp(t_fix[inside], t_vel, v[:, i]) for i in (1, 2, 3)])
    pos_given, vel_given = given_sigmas(sigma_pos_m, sigma_vel_m_s)
    declared_pos, declared_vel = f[inside, 5], np.interp(t_fix[inside], t_vel, v[:, 4])
    sig_pos = np.where(np.isfinite(declared_pos), declared_pos, pos_given)
    sig_vel = np.where(np.isfinite(declared_vel), declared_vel, vel_given)
    declared = [name for name, d in (("position_covariance", declared_pos), ("twist covariance", declared_vel))
                if np.isfinite(d).any()]
    log = GnssLog(f"{source} {fix_name} {vel_name}", t_fix[inside], f[inside, 2], f[inside, 3], f[inside, 4], vel,
                  sig_pos, sig_vel, ("the messages' " + " and ".join(declared)) if declared else
                  ("given" if sigma_pos_m is not None or sigma_vel_m_s is not None else "defaults"))
    check_consistency(log)
    return log


def write_gnss_messages(writer, store, log: GnssLog, epoch_ns: int, ros1: bool,
                        fix_topic: str = "/fix", velocity_topic: str = "/fix_velocity") -> None:
    """Add ``log`` to an open rosbags writer as NavSatFix (diagonal covariance known) and
    TwistWithCovarianceStamped (ENU) messages, stamped ``epoch_ns`` + its times."""
    Fix, Status = store.types[FIX_TYPE], store.types["sensor_msgs/msg/NavSatStatus"]
    Twist, TwistCov = store.types["geometry_msgs/msg/Twist"], store.types["geometry_msgs/msg/TwistWithCovariance"]
    Stamped, Vector3 = store.types[VELOCITY_TYPES[0]], store.types["geometry_msgs/msg/Vector3"]
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    fix_conn = writer.add_connection(fix_topic, FIX_TYPE, typestore=store)
    vel_conn = writer.add_connection(velocity_topic, VELOCITY_TYPES[0], typestore=store)
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    for k in range(log.fixes):
        t_ns = epoch_ns + int(round(log.time_s[k] * 1e9))
        sec, nsec = divmod(t_ns, 1_000_000_000)
        header = (Header(seq=k, stamp=Time(sec=sec, nanosec=nsec), frame_id="gnss") if ros1 else
                  Header(stamp=Time(sec=sec, nanosec=nsec), frame_id="gnss"))
        fix = Fix(header=header, status=Status(status=STATUS_FIX, service=SERVICE_GPS), latitude=float(log.lat_deg[k]),
                  longitude=float(log.lon_deg[k]), altitude=float(log.height_m[k]),
                  position_covariance=fix_covariance(log.sigma_pos_m[k]),
                  position_covariance_type=COVARIANCE_TYPE_DIAGONAL_KNOWN)
        east, north, up = velocity_enu(log.vel_ned_m_s[k])
        twist = Stamped(header=header, twist=TwistCov(
            twist=Twist(linear=Vector3(x=east, y=north, z=up), angular=Vector3(x=0.0, y=0.0, z=0.0)),
            covariance=velocity_covariance(log.sigma_vel_m_s[k])))
        writer.write(fix_conn, t_ns, serialize(fix, FIX_TYPE))
        writer.write(vel_conn, t_ns, serialize(twist, VELOCITY_TYPES[0]))


@dataclass(frozen=True)
class GnssSource:
    """Where a GNSS log comes from and how it is read (the analog of :class:`~.log.LogSource`):
    ``path`` a csv (:func:`~.gnss.read_gnss_csv`) or a ROS bag (this module), a bag's
    ``fix_topic`` and ``velocity_topic`` (None: its only ones), the receiver's 1 sigma where the
    log carries none (``sigma_pos_m``, m; ``sigma_vel_m_s``, m/s; None: the stated defaults), and
    ``clock_offset_s``: how far the GNSS clock is ahead of the IMU's, s, taken off every fix's time
    (a receiver's GPS time against an IMU's UTC: the leap seconds)."""

    path: str
    fix_topic: str | None = None
    velocity_topic: str | None = None
    sigma_pos_m: float | None = None
    sigma_vel_m_s: float | None = None
    clock_offset_s: float = 0.0

    def read(self, epoch_ns: int | None) -> GnssLog:
        """The log read and checked, on the IMU's clock; epoch_ns: the IMU log's time 0 (a bag's stamps
        need it)."""
        from dataclasses import replace

        if is_bag(Path(self.path)):
            log = read_gnss_rosbag(self.path, epoch_ns, self.fix_topic, self.velocity_topic, self.sigma_pos_m,
                                   self.sigma_vel_m_s)
        else:
            log = read_gnss_csv(self.path, self.sigma_pos_m, self.sigma_vel_m_s)
        if not math.isfinite(self.clock_offset_s):
            raise InputError(f"`gnss_clock_offset_s`: {self.clock_offset_s!r} must be a finite number of seconds")
        return replace(log, time_s=log.time_s - self.clock_offset_s) if self.clock_offset_s else log
