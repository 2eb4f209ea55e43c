"""An IMU run's attitude published while aligning and at the end: JSON on ``odf/<run>/attitude``
(for odfdist's own tools), and, where the run names a stream (``--publish-attitude``), as
ROS 2 sensor_msgs/Imu (:func:`odfdist.ros2.attitude_message`: orientation of body FLU in ENU,
orientation_covariance the attitude error's about the ENU axes) in the rmw_zenoh form, so that
``ros2 topic echo`` on the same router sees it.

JSON fields: ``step`` (filter step k), ``t_s`` (the log's or the stream's time, s),
``stamp_ns`` (ns since the epoch), ``roll_deg``, ``pitch_deg``, ``heading_deg`` (ZYX Euler of body
FRD in NED, heading clockwise from north), ``sigma_deg`` ({roll, pitch, heading}: the actual
error covariance's 1 sigma), ``quaternion_ned_frd_xyzw``, ``final`` (the report's answer).
"""

from __future__ import annotations

import json
import logging

import numpy as np

from ...ros2 import StreamName, attitude_message
from .rostopic import RosPublisher

log = logging.getLogger("odfdist")


class AttitudeOut:
    """Puts each attitude it is given on the run's attitude key, and on ``stream`` where given."""

    def __init__(self, session, key: str, stream: StreamName | None, frame_id: str = "imu_link") -> None:
        self.key = key
        self.frame_id = frame_id
        self.json_publisher = session.declare_publisher(key)
        self.ros = RosPublisher(session, stream, node="odfdist_alignment") if stream is not None else None
        self.published = 0

    def put(self, step: int, t_s: float, stamp_ns: int, attitude, final: bool = False) -> None:
        """``attitude``: an imu.align.Attitude with its rotation and attitude-error covariance."""
        roll, pitch, heading = (float(v) for v in attitude.euler_deg)
        record = {"step": step, "t_s": t_s, "stamp_ns": int(stamp_ns), "roll_deg": roll, "pitch_deg": pitch,
                  "heading_deg": heading,
                  "sigma_deg": dict(zip(("roll", "pitch", "heading"), map(float, attitude.sigma_deg))),
                  "quaternion_ned_frd_xyzw": attitude.rotation.as_quat().tolist(), "final": final}
        self.json_publisher.put(json.dumps(record).encode())
        if self.ros is not None and np.all(np.isfinite(attitude.phi_covariance)):
            self.ros.put(attitude_message(attitude.rotation, attitude.phi_covariance, stamp_ns, self.frame_id))
        self.published += 1

    def close(self) -> None:
        if self.ros is not None:
            self.ros.close()
        self.json_publisher.undeclare()
