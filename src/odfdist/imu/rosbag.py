"""ROS bags of ``sensor_msgs/msg/Imu`` read into an :class:`~.log.ImuLog`, and written from one.

Read with the ``rosbags`` package (pure Python: ROS 1 ``.bag``, rosbag2 folders, ``.mcap`` and
``.db3`` files; CDR and ROS 1 deserialization without a ROS install), an optional dependency:
``pip install 'odfdist[ros]'``.

What a message means here (REP-103, REP-145):

* ``angular_velocity`` (rad/s) and ``linear_acceleration`` (m/s^2, specific force: +g on z at
  rest in FLU) are *rates*, sampled at the header stamp; the strapdown integration treats them
  as a csv log's rates (each held over the interval before its stamp, :mod:`.strapdown`).
* Body axes forward-left-up (REP-103), turned into forward-right-down (x, -y, -z); a
  ``frame_id`` ending in ``_ned`` is already forward-right-down (REP-145); ``--axes`` overrides
  both.
* Time: the header stamps, in s from the first message's; the bag's receive time only where
  every stamp is zero (said in a note).
* ``angular_velocity_covariance`` / ``linear_acceleration_covariance``: row-major 3 x 3 in the
  message's axes, (rad/s)^2 and (m/s^2)^2 per sample; all zeros means unknown, -1 first means
  not provided (sensor_msgs/Imu's comment).  Anything else is kept (turned into FRD) as
  :class:`DeclaredNoise`, reported beside the noise measured from the log.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..ros2 import body_axes
from .samples import AXES, ImuLog, from_frd, to_frd

IMU_TYPE = "sensor_msgs/msg/Imu"   # rosbags names ROS 1's sensor_msgs/Imu so too
BAG_SUFFIXES = (".bag", ".mcap", ".db3")
RECEIVE_TIME_NOTE = "every header stamp is zero: the time is the bag's receive time"


@dataclass(frozen=True)
class DeclaredNoise:
    """The messages' own covariance, body FRD: gyro (3, 3) (rad/s)^2 and accel (3, 3) (m/s^2)^2 per
    sample (None: the field says unknown or not provided); dt_s: the sample interval, s."""

    gyro: np.ndarray | None
    accel: np.ndarray | None
    dt_s: float

    def white_sigma(self, sensor: str) -> float | None:
        """The white noise density the covariance implies, the mean over the axes: gyro rad/sqrt(s)
        (angle random walk), accel m/s/sqrt(s) (velocity random walk); sigma_sample * sqrt(dt)."""
        cov = self.gyro if sensor == "gyro" else self.accel
        if cov is None:
            return None
        return float(np.sqrt(np.mean(np.diag(cov)) * self.dt_s))


def is_bag(p: Path) -> bool:
    """A ROS 1 bag, an MCAP or sqlite3 rosbag2 file, or a rosbag2 folder (its metadata.yaml)."""
    return p.suffix.lower() in BAG_SUFFIXES or (p.is_dir() and (p / "metadata.yaml").is_file())


def _rosbags():
    try:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise InputError("reading a ROS bag needs the rosbags package: pip install 'odfdist[ros]'") from None
    return AnyReader, AnyReaderError, Stores, get_typestore


def imu_topics(reader) -> dict[str, int]:
    """{topic: message count} of the bag's sensor_msgs/msg/Imu topics."""
    counts: dict[str, int] = {}
    for conn in reader.connections:
        if conn.msgtype == IMU_TYPE:
            counts[conn.topic] = counts.get(conn.topic, 0) + conn.msgcount
    return counts


def _choose_topic(source: str, reader, topic: str | None) -> str:
    counts = imu_topics(reader)
    listing = ", ".join(f"{t} ({n} messages)" for t, n in sorted(counts.items())) or "none"
    if topic is None:
        if len(counts) == 1:
            topic = next(iter(counts))
        elif not counts:
            others = sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})
            raise InputError(f"{source}: no {IMU_TYPE} topic in this bag (its topics: {', '.join(others) or 'none'})")
        else:
            raise InputError(f"`topic`: this bag holds {len(counts)} {IMU_TYPE} topics, name one: {listing}")
    if topic not in counts:
        other = next((c.msgtype for c in reader.connections if c.topic == topic), None)
        what = f"is {other}, not {IMU_TYPE}" if other else "is not in this bag"
        raise InputError(f"`topic`: {topic!r} {what}; its {IMU_TYPE} topics: {listing}")
    if counts[topic] == 0:
        raise InputError(f"{source}: topic {topic!r} has no messages")
    return topic


def _covariance(rows: np.ndarray, axes: str) -> np.ndarray | None:
    """The median of (N, 9) covariance fields as a 3 x 3 in FRD; None where unknown or not provided."""
    if not np.all(np.isfinite(rows)) or np.all(rows == 0.0) or np.any(rows[:, 0] < 0):
        return None
    cov = np.median(rows, axis=0).reshape(3, 3)
    turn = to_frd(np.eye(3), axes)   # rows: the FRD components of each source axis
    return turn.T @ cov @ turn


def read_rosbag(path: Path, topic: str | None = None, axes: str | None = None) -> ImuLog:
    """One ``sensor_msgs/msg/Imu`` topic of a bag as rates in body FRD (module docstring); ``topic``
    None: the bag's only Imu topic; ``axes``: the messages' body axes (None: from the frame_id)."""
    AnyReader, AnyReaderError, Stores, get_typestore = _rosbags()
    source = str(path)
    try:
        with AnyReader([path], default_typestore=get_typestore(Stores.LATEST)) as reader:
            name = _choose_topic(source, reader, topic)
            conns = [c for c in reader.connections if c.topic == name and c.msgtype == IMU_TYPE]
            n = sum(c.msgcount for c in conns)
            stamp_ns = np.empty(n, dtype=np.int64)
            receive_ns = np.empty(n, dtype=np.int64)
            gyro, accel = np.empty((n, 3)), np.empty((n, 3))
            gyro_cov, accel_cov = np.empty((n, 9)), np.empty((n, 9))
            frames: set[str] = set()
            i = 0
            for conn, t_ns, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                stamp_ns[i] = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
                receive_ns[i] = t_ns
                w, f = msg.angular_velocity, msg.linear_acceleration
                gyro[i] = (w.x, w.y, w.z)
                accel[i] = (f.x, f.y, f.z)
                gyro_cov[i] = msg.angular_velocity_covariance
                accel_cov[i] = msg.linear_acceleration_covariance
                frames.add(msg.header.frame_id)
                i += 1
    except InputError:
        raise   # the topic's own error (InputError is a ValueError): already one line naming it
    except (AnyReaderError, OSError, KeyError, ValueError) as exc:
        raise InputError(f"{source}: cannot read it as a ROS bag: {exc}") from None
    if i != n:
        raise InputError(f"{source}: topic {name!r}: the index counts {n} messages, {i} could be read")
    if len(frames) > 1:
        raise InputError(f"{source}: topic {name!r}: messages in {len(frames)} frames {sorted(frames)}; one sensor is one frame")
    frame_id = next(iter(frames))
    if axes is not None and axes not in AXES:
        raise InputError(f"`axes`: {axes!r} is not one of {list(AXES)}")
    axes = body_axes(frame_id, axes)
    notes = []
    if np.all(stamp_ns == 0):
        stamp_ns, clock = receive_ns, "receive time"
        notes.append(RECEIVE_TIME_NOTE)
    else:
        clock = "header stamp"
    back = np.flatnonzero(np.diff(stamp_ns) <= 0)
    if len(back):
        k = int(back[0]) + 1
        raise InputError(f"{source}: topic {name!r}: message {k}'s {clock} {(stamp_ns[k] - stamp_ns[0]) * 1e-9:.9g} s "
                         f"is not after message {k - 1}'s {(stamp_ns[k - 1] - stamp_ns[0]) * 1e-9:.9g} s")
    for label, values in (("angular_velocity", gyro), ("linear_acceleration", accel)):
        bad = np.argwhere(~np.isfinite(values))
        if len(bad):
            raise InputError(f"{source}: topic {name!r}: message {int(bad[0][0])}: {label}.{'xyz'[bad[0][1]]} is "
                             f"{float(values[tuple(bad[0])])} (every value must be finite)")
    time_s = (stamp_ns - stamp_ns[0]) * 1e-9
    dt_s = float(np.median(np.diff(time_s))) if n > 1 else 0.0
    declared = DeclaredNoise(_covariance(gyro_cov, axes), _covariance(accel_cov, axes), dt_s)
    log = ImuLog(time_s, to_frd(gyro, axes), to_frd(accel, axes), "rate", f"{source} {name}", "rosbag",
                 notes=tuple(notes), frame=f"{frame_id or '(empty frame_id)'} as {axes.upper()}",
                 declared_noise=None if declared.gyro is None and declared.accel is None else declared, topic=name,
                 axes=axes, epoch_ns=int(stamp_ns[0]))
    return log


#: the header stamp of a written log's time 0 (2026-01-01T00:00:00Z): a bag's stamps are wall-clock times
WRITE_EPOCH_NS = 1_767_225_600 * 1_000_000_000


def write_rosbag(log: ImuLog, path: str | Path, topic: str = "/imu/data", frame_id: str = "imu_link",
                 storage: str | None = None, epoch_ns: int = WRITE_EPOCH_NS, extra=None) -> Path:
    """``log`` as a bag of sensor_msgs/msg/Imu (rates; body FLU unless ``frame_id`` ends in _ned),
    written by rosbags: ``.bag`` ROS 1, ``.mcap`` or ``.db3`` a rosbag2 file (``storage`` mcap or
    sqlite3 names a rosbag2 folder instead); the header stamps (and receive times) are the log's
    time after ``epoch_ns``.  extra: ``extra(writer, typestore, ros1)`` adds other topics (a
    drive's GNSS, :func:`.gnssbag.write_gnss_messages`)."""
    _rosbags()
    from rosbags.typesys import Stores, get_typestore

    out = Path(path)
    gyro, accel = log.rates()
    axes = body_axes(frame_id)
    gyro, accel = from_frd(gyro, axes), from_frd(accel, axes)
    ros1 = out.suffix.lower() == ".bag"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_JAZZY)
    Imu = store.types[IMU_TYPE]
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    Quaternion, Vector3 = store.types["geometry_msgs/msg/Quaternion"], store.types["geometry_msgs/msg/Vector3"]
    unknown = np.zeros(9)
    not_provided = np.array([-1.0] + [0.0] * 8)
    stamps = epoch_ns + np.round(np.asarray(log.time_s) * 1e9).astype(np.int64)

    def messages():
        for k in range(len(stamps)):
            sec, nsec = divmod(int(stamps[k]), 1_000_000_000)
            header = (Header(seq=k, stamp=Time(sec=sec, nanosec=nsec), frame_id=frame_id) if ros1 else
                      Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame_id))
            msg = Imu(header=header, orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=not_provided,
                      angular_velocity=Vector3(x=gyro[k, 0], y=gyro[k, 1], z=gyro[k, 2]), angular_velocity_covariance=unknown,
                      linear_acceleration=Vector3(x=accel[k, 0], y=accel[k, 1], z=accel[k, 2]),
                      linear_acceleration_covariance=unknown)
            yield int(stamps[k]), (store.serialize_ros1(msg, IMU_TYPE) if ros1 else store.serialize_cdr(msg, IMU_TYPE))

    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        with Writer1(out) as writer:
            conn = writer.add_connection(topic, IMU_TYPE, typestore=store)
            for t_ns, data in messages():
                writer.write(conn, t_ns, data)
            if extra is not None:
                extra(writer, store, True)
        return out
    from rosbags.rosbag2 import StoragePlugin, Writer as Writer2

    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[
        storage or ("sqlite3" if out.suffix.lower() == ".db3" else "mcap")]
    folder = out if storage else out.with_suffix("")
    with Writer2(folder, version=9, storage_plugin=plugin) as writer:
        conn = writer.add_connection(topic, IMU_TYPE, typestore=store)
        for t_ns, data in messages():
            writer.write(conn, t_ns, data)
        if extra is not None:
            extra(writer, store, False)
    if storage:
        return folder
    written = next(p for p in folder.iterdir() if p.suffix in (".mcap", ".db3"))
    written.replace(out)
    for p in folder.iterdir():
        p.unlink()
    folder.rmdir()
    return out
