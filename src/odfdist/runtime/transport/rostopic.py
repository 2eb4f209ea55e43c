"""ROS 2 topics over a Zenoh session: a live sensor_msgs/Imu stream in (:class:`ImuStream`) and
sensor_msgs/Imu messages out (:class:`RosPublisher`), in the forms of :mod:`odfdist.ros2`.

The subscriber's callback only decodes and queues (it never blocks, never calls Zenoh); a
payload that is not a sensor_msgs/Imu is counted and its first reason kept, never acted on; a
gap in rmw_zenoh's sequence numbers is recorded (never interpolated).
"""

from __future__ import annotations

import hashlib
import queue
import threading
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

from ...errors import InputError
from ...imu.log import from_frd, to_frd
from ...ros2 import Attachment, ImuMessage, StreamName, body_axes, decode_imu, encode_imu

MAX_PAYLOAD = 4096            # bytes: a sensor_msgs/Imu with a long frame_id is < 600
QUEUE_SAMPLES = 100_000       # held before the reader takes them (1000 s at 100 Hz)


@dataclass(frozen=True)
class ImuSample:
    """One received message, body FRD: stamp (ns since the epoch), gyro (3,) rad/s, accel (3,) m/s^2,
    the publisher's sequence number (rmw_zenoh; None on a bridge key), the frame_id."""

    stamp_ns: int
    gyro: np.ndarray
    accel: np.ndarray
    sequence: int | None
    frame_id: str


class ImuStream:
    """A subscription to a live IMU stream.  ``get(timeout_s)`` -> the next :class:`ImuSample` or None;
    ``refused`` counts what was not an Imu (first reason in ``first_refusal``); ``gaps`` lists
    (after sequence, next sequence received) where messages went missing."""

    def __init__(self, session, stream: StreamName, axes: str | None = None) -> None:
        self.axes = axes
        self.key = stream.subscribe_key
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.refused: Counter = Counter()
        self.first_refusal: str | None = None
        self.gaps: list[tuple[int, int]] = []
        self.received = 0
        self.last_sequence: dict[bytes, int] = {}
        self.lock = threading.Lock()
        self.subscriber = session.declare_subscriber(self.key, self._on_sample)

    def _refuse(self, reason: str) -> None:
        with self.lock:
            self.refused[reason.split(":")[0]] += 1
            if self.first_refusal is None:
                self.first_refusal = reason

    def _on_sample(self, sample) -> None:
        try:
            key = str(sample.key_expr)
            if self.inbox.qsize() >= QUEUE_SAMPLES:
                raise InputError(f"overflow: {QUEUE_SAMPLES} samples on {key} not yet taken by the reader")
            payload = sample.payload.to_bytes()
            if len(payload) > MAX_PAYLOAD:
                raise InputError(f"{key}: {len(payload)} bytes, more than a sensor_msgs/Imu ({MAX_PAYLOAD})")
            msg = decode_imu(payload, key)
            sequence = None
            if sample.attachment is not None:
                att = Attachment.decode(sample.attachment.to_bytes(), f"{key} attachment")
                sequence = att.sequence
                with self.lock:
                    last = self.last_sequence.get(att.gid)
                    if last is not None and att.sequence != last + 1:
                        self.gaps.append((last, att.sequence))
                    self.last_sequence[att.gid] = att.sequence
            axes = body_axes(msg.frame_id, self.axes)
            w, f = np.asarray(msg.angular_velocity), np.asarray(msg.linear_acceleration)
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(f))):
                raise InputError(f"{key}: angular_velocity {w.tolist()}, linear_acceleration {f.tolist()}: not finite")
            self.received += 1
            frd = to_frd(np.vstack([w, f]), axes)
            self.inbox.put(ImuSample(msg.stamp_ns, frd[0], frd[1], sequence, msg.frame_id))
        except InputError as exc:
            self._refuse(str(exc))
        except Exception as exc:  # noqa: BLE001 - a callback never raises into Zenoh
            self._refuse(f"{type(exc).__name__}: {exc}")

    def get(self, timeout_s: float) -> ImuSample | None:
        try:
            return self.inbox.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def what_arrived(self) -> str:
        """One line: what this subscription has received so far."""
        with self.lock:
            refused = sum(self.refused.values())
            first = self.first_refusal
        text = f"{self.received} sensor_msgs/Imu messages on {self.key}"
        if refused:
            text += f", {refused} refused (first: {first})"
        if self.gaps:
            lost = sum(b - a - 1 for a, b in self.gaps if b > a)
            text += f", {len(self.gaps)} gaps in the sequence ({lost} messages lost)"
        return text

    def close(self) -> None:
        self.subscriber.undeclare()


class RosPublisher:
    """Publishes messages (sensor_msgs/Imu unless told) on a stream: with rmw_zenoh keys, with the attachment
    (sequence from 1, source timestamp, GID) and the node's and publisher's liveliness tokens, so
    that ROS 2 tools on the same router see the topic; on a bridge or plain key, the CDR only."""

    def __init__(self, session, stream: StreamName, node: str = "odfdist", encode=encode_imu,
                 entity_id: int = 1) -> None:
        """encode: the message's CDR (odfdist.ros2.encode_imu, or ros2gnss's for the GNSS topics);
        entity_id: the publisher's number within its node (one node publishing several topics)."""
        self.publisher = session.declare_publisher(stream.data_key)
        self.encode = encode
        self.tokens = []
        self.sequence = 0
        self.with_attachment = stream.ros is not None and stream.ros.scheme == "rmw_zenoh"
        if self.with_attachment:
            node_token, pub_token = stream.ros.tokens(str(session.info.zid()), node, entity_id=entity_id)
            self.gid = hashlib.blake2b(pub_token.encode(), digest_size=16).digest()   # unique per publisher
            self.tokens = [session.liveliness().declare_token(k) for k in (node_token, pub_token)]

    def put(self, msg) -> None:
        payload = self.encode(msg)
        if self.with_attachment:
            self.sequence += 1
            attachment = Attachment(self.sequence, time.time_ns(), self.gid).encode()
            self.publisher.put(payload, attachment=attachment)
        else:
            self.publisher.put(payload)

    def close(self) -> None:
        for token in self.tokens:
            token.undeclare()
        self.publisher.undeclare()


def publish_log(session, stream: StreamName, time_s: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
                speed: float, stop_event: threading.Event, frame_id: str = "imu_link", gnss=None) -> int:
    """Publish an IMU log (body FRD rates: gyro rad/s, accel m/s^2, time s) as sensor_msgs/Imu messages,
    body FLU (REP-103; FRD where ``frame_id`` ends in _ned), stamped with the wall clock at the
    start plus the log's time, at ``speed`` times real time (0: as fast as Zenoh takes them); gnss:
    (imu.gnss.GnssLog on the IMU log's clock, gnssstream.GnssPublisher), each fix published once the
    IMU's time reaches it, on the same clock.  Returns the IMU messages published."""
    axes = body_axes(frame_id)
    gyro_out, accel_out = from_frd(np.asarray(gyro, dtype=float), axes), from_frd(np.asarray(accel, dtype=float), axes)
    publisher = RosPublisher(session, stream, node="odfdist_imu_sim")
    start_ns = time.time_ns()
    t0, start = float(time_s[0]), time.monotonic()
    sent = next_fix = 0
    log, fixes = gnss if gnss is not None else (None, None)
    try:
        for k in range(len(time_s)):
            if stop_event.is_set():
                break
            offset_s = float(time_s[k]) - t0
            if speed > 0:
                delay = start + offset_s / speed - time.monotonic()
                if delay > 0:
                    stop_event.wait(delay)
            while log is not None and next_fix < log.fixes and log.time_s[next_fix] <= time_s[k]:
                fixes.put(log, next_fix, start_ns + int(round((float(log.time_s[next_fix]) - t0) * 1e9)))
                next_fix += 1
            publisher.put(ImuMessage(start_ns + int(round(offset_s * 1e9)), frame_id,
                                     angular_velocity=gyro_out[k], linear_acceleration=accel_out[k]))
            sent += 1
    finally:
        publisher.close()
    return sent
