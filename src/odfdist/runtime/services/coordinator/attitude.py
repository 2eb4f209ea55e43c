"""An IMU run's attitude as the coordinator follows it: the mechanized attitude of each step (a
log's, or a live stream's continued from its spool), combined with the contracted error-state
estimate and its actual covariance into roll, pitch and heading, published while aligning (at
most every ATTITUDE_EVERY_S) and at the end.  A simulated system's run has none of this: the
coordinator then holds no tracker at all.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

ATTITUDE_EVERY_S = 0.1   # the attitude goes out at most this often while aligning (and at the end)
LIVE_SETTLE_S = 15.0     # a live run waits this long for the stream's samples of its last step


class AttitudeTracker:
    """prepared : the log as the source prepares it (imu.align.Prepared; a live stream's first
    samples); steps : the coordinator's StepAssembler (contracted estimates, recent covariances);
    out : runtime.transport.attitudeout.AttitudeOut, or None (nothing published: the dashboard only)."""

    def __init__(self, prepared, spec, steps, state_scale: np.ndarray, out=None) -> None:
        self.prepared = prepared
        self.spec = spec
        self.steps = steps
        self.S = state_scale
        self.out = out
        self.next_publish_s = 0.0
        self.due: tuple[int, np.ndarray] | None = None   # (k, x^_(k+1)) not yet published
        self.live = self.spool = None
        self.stream_first_ns: int | None = None   # a live stream's first header stamp: its clock for ROS stamps
        if spec.imu is not None and spec.imu.live:
            from ....imu.live import LiveMechanization, SpoolReader
            from ..source import read_stream_info

            self.live = LiveMechanization(prepared)
            self.spool = SpoolReader(spec.imu.path, skip_rows=len(prepared.log.time_s))
            self.stream_first_ns = read_stream_info(spec.imu.path).get("first_stamp_ns")

    def completed(self, k: int, x: np.ndarray) -> None:
        """Step k is complete with x^_(k+1): published once its samples and covariance are at hand."""
        if self.out is not None:
            self.due = (k, x)

    def mechanized_at(self, k: int):
        """The mechanized C_nb at step k (a Rotation), or None while a live stream's samples of
        step k are still to come."""
        if self.live is None:
            attitudes = self.prepared.mechanization.attitude
            return attitudes[k] if k < len(attitudes) else None
        rows = self.spool.read_new()
        if len(rows):
            self.live.extend(rows[:, 0], rows[:, 1:4], rows[:, 4:7])
        return self.live.attitude(k)

    def attitude(self, k: int, x_scaled: np.ndarray, P_scaled: np.ndarray | None):
        """imu.align.Attitude at step k from x^_k and its covariance (scaled; None: no sigma), or
        None while the mechanization has not reached k."""
        from ....imu.align import attitude_at

        mechanized = self.mechanized_at(k)
        if mechanized is None:
            return None
        P = P_scaled * np.outer(self.S, self.S) if P_scaled is not None else np.zeros((len(self.S),) * 2)
        return attitude_at(mechanized, x_scaled * self.S, P)

    def stamp_ns(self, t_s: float) -> int:
        """A ROS stamp for the log time t_s: a live stream's own clock (its first stamp + t_s), else now."""
        first = self.stream_first_ns
        return first + int(round(t_s * 1e9)) if first is not None else time.time_ns()

    def _time_s(self, k: int) -> float:
        return self.prepared.start_s + k * self.prepared.mechanization.period_s

    def publish_due(self) -> None:
        """The attitude of the last completed step k + 1 (its contracted estimate and the actual
        covariance of that step), at most every ATTITUDE_EVERY_S: once a live stream's samples of
        the step are in (they arrive after its measurement), tried again at every completion and
        tick until then."""
        if self.out is None or self.due is None or time.monotonic() < self.next_publish_s:
            return
        k, x = self.due
        P = self.steps.recent_P.get(k + 1)
        attitude = self.attitude(k + 1, x, P) if P is not None else None
        if attitude is None:
            return
        t_s = self._time_s(k + 1)
        self.out.put(k + 1, t_s, self.stamp_ns(t_s), attitude)
        self.due = None
        self.next_publish_s = time.monotonic() + ATTITUDE_EVERY_S

    def settle_live(self, step: int, received_z: list, timeout_s: float = LIVE_SETTLE_S) -> str | None:
        """A live run's end: wait for the stream's samples of the last step, then prepare the whole
        spool as align does (the same numbers as the run's own mechanization: tested), for the
        report.  Returns why it cannot (None: done)."""
        if self.live is None:
            return None
        deadline = time.monotonic() + timeout_s
        while self.mechanized_at(step) is None:
            if time.monotonic() > deadline:
                return f"the stream's samples of the last step {step} did not arrive within {timeout_s:g} s of the run's end"
            time.sleep(0.05)
        self.prepared = replace(self.spec.imu, steps=step).prepare()
        if not np.array_equal(self.prepared.z, np.array(received_z[:step])):
            return "the stream's spool does not give the measurements the source sent"
        return None

    def publish_final(self, step: int, final_P: np.ndarray | None) -> None:
        """The report's attitude (the last step's, with the actual covariance) as the final one."""
        if self.out is None or final_P is None:
            return
        from ....imu.align import attitude_at

        S2 = np.outer(self.S, self.S)
        attitude = attitude_at(self.prepared.mechanization.attitude[step], self.steps.contracted_at(step) * self.S,
                               final_P * S2)
        t_s = self._time_s(step)
        self.out.put(step, t_s, self.stamp_ns(t_s), attitude, final=True)

    def alignment(self, step: int, final_P: np.ndarray | None, n_measurements: int):
        """The run's answer for the report (runreport.AlignmentInputs) at its last completed step, in
        natural units, or None where there is no final covariance."""
        from ..runreport import AlignmentInputs

        if final_P is None:
            return None
        return AlignmentInputs(self.prepared, self.steps.contracted_at(step) * self.S, final_P * np.outer(self.S, self.S),
                               np.array(self.steps.received_z).reshape(-1, n_measurements))

    def can_end_early(self, step: int) -> bool:
        """Whether a live run may end at ``step`` (launch's Ctrl-C) with a report: at least 10 steps,
        and that step's covariance at hand."""
        return self.live is not None and step >= 10 and step in self.steps.recent_P
