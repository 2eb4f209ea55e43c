"""A live GNSS receiver over Zenoh/ROS 2: ``sensor_msgs/NavSatFix`` on one topic and its velocity
(``TwistWithCovarianceStamped`` or ``TwistStamped``) on another, in (:class:`GnssStream`) and
out (:class:`GnssPublisher`), in the forms of :mod:`odfdist.ros2gnss`.

The fixes become a :class:`~odfdist.imu.gnss.GnssLog` the way a bag's do (:mod:`odfdist.imu.gnssbag`
says what the values mean: the fix's 1 sigma from its covariance, the velocity from ENU to NED,
taken at each fix's stamp by linear interpolation between the velocity messages around it), as
each fix is bracketed by velocities: a fix waits for the first velocity stamped at or after it.
The callbacks only decode and queue (never block, never call Zenoh); what is not the message,
a fix without one (status -1) and stamps out of order are counted, the first reason kept, never
used.
"""

from __future__ import annotations

import queue
import threading
from collections import Counter

import numpy as np

from ...errors import InputError
from ...imu.gnss import GnssLog, given_sigmas
from ...imu.gnssbag import (fix_covariance, fix_sigma_m, velocity_covariance, velocity_enu, velocity_ned,
                            velocity_sigma_m_s)
from ...ros2 import FIX_TYPE, TWIST_COV_TYPE, RosTopic, StreamName
from ...ros2gnss import (COVARIANCE_TYPE_DIAGONAL_KNOWN, SERVICE_GPS, STATUS_FIX, STATUS_NO_FIX, FixMessage,
                         VelocityMessage, decode_fix, decode_velocity, encode_fix, encode_velocity)
from .rostopic import RosPublisher

QUEUE_MESSAGES = 50_000       # held before the reader takes them (over an hour at 10 Hz)
VELOCITY_HISTORY = 200        # velocities kept for the fixes still to come on their own topic (20 s at 10 Hz)
DEFAULT_TOPICS = ("/fix", "/fix_velocity")


def gnss_streams(fix: StreamName, velocity: StreamName, for_publishing: bool = False) -> tuple[StreamName, StreamName]:
    """The two streams with their message types in the keys (rmw_zenoh): the fix's NavSatFix, the
    velocity's TwistWithCovarianceStamped to publish, any velocity type to subscribe to."""
    def typed(name: StreamName, msg_type: str | None) -> StreamName:
        if name.ros is None:
            return name
        r = name.ros
        return StreamName(ros=RosTopic(r.topic, r.scheme, r.domain, r.prefix, msg_type))

    return typed(fix, FIX_TYPE), typed(velocity, TWIST_COV_TYPE if for_publishing else None)


class GnssStream:
    """Subscriptions to a live receiver's fix and velocity topics.  ``take(epoch_ns)`` -> the fixes
    completed since the last call, a GnssLog on the IMU's clock (s from ``epoch_ns``); the receiver's
    1 sigma where a message carries none is ``sigma_pos_m`` / ``sigma_vel_m_s`` (None: the defaults)."""

    def __init__(self, session, fix: StreamName, velocity: StreamName, sigma_pos_m: float | None = None,
                 sigma_vel_m_s: float | None = None) -> None:
        self.fix_stream, self.velocity_stream = gnss_streams(fix, velocity)
        self.sigma_given = given_sigmas(sigma_pos_m, sigma_vel_m_s)
        self.sigma_named = sigma_pos_m is not None or sigma_vel_m_s is not None
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.refused: Counter = Counter()
        self.first_refusal: str | None = None
        self.received = Counter()
        self.lock = threading.Lock()
        self.pending: list[FixMessage] = []                 # fixes waiting for a velocity after them
        self.velocities: list[VelocityMessage] = []         # the last VELOCITY_HISTORY velocities
        self.last_fix_ns: int | None = None
        self.completed = 0
        self.subscribers = [session.declare_subscriber(self.fix_stream.subscribe_key, self._on_fix),
                            session.declare_subscriber(self.velocity_stream.subscribe_key, self._on_velocity)]

    def _refuse(self, reason: str) -> None:
        with self.lock:
            self.refused[reason.split(":")[0]] += 1
            if self.first_refusal is None:
                self.first_refusal = reason

    def _on(self, sample, decode, kind: str) -> None:
        try:
            key = str(sample.key_expr)
            if self.inbox.qsize() >= QUEUE_MESSAGES:
                raise InputError(f"overflow: {QUEUE_MESSAGES} GNSS messages on {key} not yet taken by the reader")
            msg = decode(sample.payload.to_bytes(), key)
            with self.lock:
                self.received[kind] += 1
            self.inbox.put(msg)
        except InputError as exc:
            self._refuse(str(exc))
        except Exception as exc:  # noqa: BLE001 - a callback never raises into Zenoh
            self._refuse(f"{type(exc).__name__}: {exc}")

    def _on_fix(self, sample) -> None:
        self._on(sample, decode_fix, "fix")

    def _on_velocity(self, sample) -> None:
        self._on(sample, decode_velocity, "velocity")

    def _sort(self) -> None:
        """The queued messages into fixes pending and velocities, refusing a fix without one and stamps
        out of order."""
        while True:
            try:
                msg = self.inbox.get_nowait()
            except queue.Empty:
                return
            if isinstance(msg, FixMessage):
                if msg.status <= STATUS_NO_FIX:
                    self._refuse(f"no fix: a NavSatFix with status {msg.status} (stamp {msg.stamp_ns} ns)")
                    continue
                last = self.pending[-1].stamp_ns if self.pending else self.last_fix_ns
                if last is not None and msg.stamp_ns <= last:
                    self._refuse(f"out of order: a NavSatFix stamped {msg.stamp_ns} ns after one stamped {last} ns")
                    continue
                if not all(np.isfinite([msg.latitude_deg, msg.longitude_deg, msg.altitude_m])):
                    self._refuse(f"not a number: a NavSatFix at {msg.latitude_deg}, {msg.longitude_deg}, {msg.altitude_m}")
                    continue
                self.pending.append(msg)
            else:
                if self.velocities and msg.stamp_ns <= self.velocities[-1].stamp_ns:
                    self._refuse(f"out of order: a velocity stamped {msg.stamp_ns} ns after one stamped "
                                 f"{self.velocities[-1].stamp_ns} ns")
                    continue
                if not np.all(np.isfinite(msg.linear)):
                    self._refuse(f"not a number: a velocity {msg.linear.tolist()}")
                    continue
                self.velocities = [*self.velocities[-(VELOCITY_HISTORY - 1):], msg]

    def take(self, epoch_ns: int) -> GnssLog:
        """The fixes bracketed by velocities since the last call (a fix before the first velocity is
        left out, as a bag's outside its velocity's span), time in s from epoch_ns."""
        self._sort()
        rows = []
        while self.pending and self.velocities and self.velocities[-1].stamp_ns >= self.pending[0].stamp_ns:
            fix = self.pending.pop(0)
            self.last_fix_ns = fix.stamp_ns
            before = [v for v in self.velocities if v.stamp_ns <= fix.stamp_ns]
            after = [v for v in self.velocities if v.stamp_ns >= fix.stamp_ns]
            if not before:
                self._refuse(f"no velocity before: a NavSatFix stamped {fix.stamp_ns} ns, before the velocities kept")
                continue
            pair = [before[-1], after[0]]
            t_vel = np.array([v.stamp_ns for v in pair], dtype=np.int64)
            v_ned = np.array([velocity_ned(v.linear) for v in pair])
            sig_v = np.array([velocity_sigma_m_s(v.covariance) for v in pair])
            # the bag reader's np.interp over all velocities, on the two around the fix (the same numbers)
            t = (fix.stamp_ns - epoch_ns) * 1e-9
            tv = (t_vel - epoch_ns) * 1e-9
            vel = [float(np.interp(t, tv, v_ned[:, i])) for i in range(3)]
            s_v = float(np.interp(t, tv, sig_v))
            s_p = fix_sigma_m(fix.position_covariance, fix.covariance_type)
            rows.append((t, fix.latitude_deg, fix.longitude_deg, fix.altitude_m, *vel,
                         s_p if np.isfinite(s_p) else self.sigma_given[0], s_v if np.isfinite(s_v) else self.sigma_given[1]))
        self.completed += len(rows)
        return GnssLog.from_table(f"{self.fix_stream} {self.velocity_stream}", np.array(rows, dtype=float),
                                  "the messages' covariances where given, else "
                                  + ("the figures given" if self.sigma_named else "the defaults"))

    def what_arrived(self) -> str:
        """One line: what the two subscriptions have received so far."""
        with self.lock:
            refused = sum(self.refused.values())
            first = self.first_refusal
            fixes, velocities = self.received["fix"], self.received["velocity"]
        text = (f"{fixes} NavSatFix on {self.fix_stream.subscribe_key}, {velocities} velocities on "
                f"{self.velocity_stream.subscribe_key}, {self.completed} fixes completed")
        if refused:
            text += f", {refused} refused (first: {first})"
        return text

    def close(self) -> None:
        for subscriber in self.subscribers:
            subscriber.undeclare()


class GnssPublisher:
    """Publishes a GNSS log's fixes as NavSatFix (its 1 sigma as a diagonal covariance) and
    TwistWithCovarianceStamped (ENU), with rmw_zenoh's attachment and tokens where the keys are
    rmw_zenoh's (entities 2 and 3 of the node: the IMU's is 1)."""

    def __init__(self, session, fix: StreamName, velocity: StreamName, node: str, frame_id: str = "gnss") -> None:
        fix, velocity = gnss_streams(fix, velocity, for_publishing=True)
        self.frame_id = frame_id
        self.fix = RosPublisher(session, fix, node, encode_fix, entity_id=2)
        self.velocity = RosPublisher(session, velocity, node, encode_velocity, entity_id=3)

    def put(self, gnss: GnssLog, i: int, stamp_ns: int) -> None:
        """Fix i of ``gnss``, stamped stamp_ns."""
        self.fix.put(FixMessage(stamp_ns, self.frame_id, STATUS_FIX, SERVICE_GPS, float(gnss.lat_deg[i]),
                                float(gnss.lon_deg[i]), float(gnss.height_m[i]), fix_covariance(gnss.sigma_pos_m[i]),
                                COVARIANCE_TYPE_DIAGONAL_KNOWN))
        self.velocity.put(VelocityMessage(stamp_ns, self.frame_id, velocity_enu(gnss.vel_ned_m_s[i]), np.zeros(3),
                                          velocity_covariance(gnss.sigma_vel_m_s[i])))

    def close(self) -> None:
        self.fix.close()
        self.velocity.close()
