"""A live moving-base run's streams (``launch --imu ros2:/imu/data --gnss ros2:/fix,/fix_velocity``):
the IMU and the GNSS recorded into spools and fed to the alignment in motion as they arrive.

:class:`LiveRecording` records the IMU stream (services.source.StreamRecorder: the spool
``stream.csv``, body FRD, time from the first stamp, every digit) and the receiver
(transport.gnssstream.GnssStream: the spool ``stream.gnss.csv``, the GNSS csv with its sigma
columns, on the IMU's clock), and feeds both to :class:`odfdist.imu.motion.driver.InMotion`, whose
gain comes from the subsystems as in a recorded run; the filter steps on the stream's own stamps
and its model is taken at its running estimates (one pass: a stream has no second).  A filter
step runs once the fixes through its time are in, or once the IMU is
GNSS_WAIT_S ahead of the last fix (an outage does not hold the IMU: the filter predicts across
it); a fix that then comes after its time has been passed is late, counted and left out of the
spool.  The run ends at --duration-s of the IMU's time, when the IMU is silent for
--stream-timeout-s, or at launch's Ctrl-C, with the answer at the last step; it returns
:class:`LiveOutcome`, and the coordinator's check aligns the two spools again in its own
process (so the spools are what a user re-aligns with ``align stream.csv --gnss stream.gnss.csv``).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from ....errors import InputError
from ....imu.motion.driver import InMotion
from ....imu.motion.options import AidedResult
from ....imu.gnss import COLUMNS, SIGMA_COLUMNS, GnssLog
from ...run.spec import MotionSpec
from ...transport.service import ServiceError

GNSS_WAIT_S = 2.0     # a filter step waits for its fixes at most while the IMU is this far ahead, s
POLL_S = 0.02         # how often the streams are looked at when nothing came


class GnssSpool:
    """The GNSS csv (imu.gnss.read_gnss_csv's, with the sigma columns) appended as fixes are used,
    every digit of each float, flushed per batch."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.file = open(path, "w", encoding="ascii")
        self.file.write(",".join(COLUMNS + SIGMA_COLUMNS) + "\n")
        self.file.flush()

    def append(self, gnss: GnssLog, rows: np.ndarray) -> None:
        table = gnss.table()[rows]
        if len(table):
            self.file.write("".join(",".join(repr(float(v)) for v in row) + "\n" for row in table))
            self.file.flush()

    def close(self) -> None:
        self.file.close()


@dataclass(frozen=True)
class LiveOutcome:
    """What a live run aligned: the answer at its last step, the IMU's time of the last sample fed
    (s; the spool's rows up to it are the run's), how it ended, and one line each on what the two
    streams brought (their counts and refusals), the late fixes."""

    result: AidedResult
    last_sample_s: float
    ended: str
    imu_arrived: str
    gnss_arrived: str
    late_fixes: int


class LiveRecording:
    """The two streams subscribed to and recorded from construction on (before the subsystems are
    ready, so that nothing published after launch started is missed); :meth:`align` is the
    module docstring's run."""

    def __init__(self, session, motion: MotionSpec, stop_event: threading.Event) -> None:
        from ...transport.gnssstream import GnssStream
        from ..source import LiveSpec, StreamRecorder

        self.streams, self.stop_event = motion.live, stop_event
        streams = self.streams
        _, fix_name, velocity_name = streams.names()
        self.recorder = StreamRecorder(session, LiveSpec(streams.imu, motion.imu.path, streams.ros_keys,
                                                         streams.ros_domain, streams.axes, streams.stream_timeout_s),
                                       stop_event)
        self.receiver = GnssStream(session, fix_name, velocity_name, motion.gnss.sigma_pos_m, motion.gnss.sigma_vel_m_s)
        self.spool = GnssSpool(motion.gnss.path)
        self.started = time.monotonic()

    def align(self, aided, gains, end_requested: threading.Event, first_wait_s: float,
              on_step=None) -> LiveOutcome:
        """``gains`` the gain-source factory (imu.motion's gains(P0)), first_wait_s how long the IMU's
        first sample is waited for (s, from the subscription), on_step InMotion's watcher (the
        dashboard's; None: none).  ServiceError: no stream, or no answer (heading never claimed:
        the vehicle did not move)."""
        streams, recorder, receiver, stop_event = self.streams, self.recorder, self.receiver, self.stop_event
        feed = _Feed(streams.duration_s, aided.latency_s)
        try:
            while feed.ended is None:
                if end_requested.is_set():
                    feed.ended = "interrupted (Ctrl-C)"
                    break
                if stop_event.is_set():
                    feed.ended = "stopped"
                    break
                count = recorder.count()
                if count == 0 and time.monotonic() - self.started > first_wait_s:
                    raise ServiceError(f"--imu {streams.imu}: no sensor_msgs/Imu arrived within --ready-timeout-s "
                                       f"{first_wait_s:g} s ({recorder.what_arrived()}; is it published through this "
                                       f"router? imu-sim --drive car --publish {streams.imu} --connect ENDPOINT "
                                       "publishes one)")
                if feed.aligner is None and count:
                    feed.aligner = InMotion(aided, "rate", gains, on_step=on_step)
                if feed.aligner is not None and count > feed.fed:
                    feed.samples(*recorder.samples_from(feed.fed))
                elif count and time.monotonic() - recorder.last_arrival >= streams.stream_timeout_s:
                    feed.ended = (f"the IMU stream stopped (nothing for --stream-timeout-s "
                                  f"{streams.stream_timeout_s:g} s)")
                if recorder.first_ns is not None:
                    feed.fixes(receiver.take(recorder.first_ns), self.spool)
                if feed.aligner is not None:
                    feed.advance()
                if count == recorder.count():
                    stop_event.wait(POLL_S)
            if feed.aligner is None:
                raise ServiceError(f"--imu {streams.imu}: no samples; {feed.ended}")
            if recorder.first_ns is not None:
                feed.fixes(receiver.take(recorder.first_ns), self.spool)
            feed.aligner.advance(math.inf)     # the fixes not in by now are not coming for this run
            try:
                result = feed.aligner.result()
            except InputError as exc:
                raise ServiceError(f"no answer ({feed.ended}): {exc}") from None
            return LiveOutcome(result, feed.last_s, feed.ended, recorder.what_arrived(), receiver.what_arrived(),
                               feed.late)
        finally:
            self.close()

    def close(self) -> None:
        self.recorder.close()
        self.receiver.close()
        self.spool.close()


class _Feed:
    """The aligner and what has been fed to it: samples (up to the run's length), fixes (held until
    the aligner exists), the GNSS's completeness for :meth:`InMotion.advance`."""

    def __init__(self, duration_s: float, latency_s: float) -> None:
        self.duration_s, self.latency_s = duration_s, latency_s
        self.aligner: InMotion | None = None
        self.fed = 0
        self.last_s = -math.inf
        self.held: list[GnssLog] = []
        self.gnss_end_s = -math.inf     # the last fix's time less the latency
        self.late = 0
        self.ended: str | None = None

    def samples(self, time_s: np.ndarray, gyro: np.ndarray, accel: np.ndarray) -> None:
        keep = time_s <= self.duration_s
        if not keep.all():
            self.ended = f"--duration-s {self.duration_s:g} s of the IMU stream aligned"
        if keep.any():
            self.aligner.add_samples(time_s[keep], gyro[keep], accel[keep])
            self.last_s = float(time_s[keep][-1])
        self.fed += len(time_s)

    def fixes(self, gnss: GnssLog, spool: GnssSpool) -> None:
        if gnss.fixes:
            self.held.append(gnss)
        if self.aligner is None:
            return
        for log in self.held:
            accepted = self.aligner.add_fixes(log)
            spool.append(log, accepted)
            self.late += int((~accepted).sum())
            if accepted.any():
                self.gnss_end_s = float(log.time_s[accepted][-1]) - self.latency_s
        self.held = []

    def advance(self) -> None:
        """The steps whose fixes are in, or whose fixes are GNSS_WAIT_S behind the IMU."""
        self.aligner.advance(max(self.gnss_end_s, self.last_s - GNSS_WAIT_S))
