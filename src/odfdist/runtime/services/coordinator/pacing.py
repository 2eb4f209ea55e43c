"""When a running step makes no progress: a nudge (the last control message repeated, every
NUDGE_S at most) and, past ``--step-timeout-s``, the end of the run.  It decides when; the state
machine sends the nudge or fails the run."""

from __future__ import annotations

NUDGE_S = 0.25   # no step completed for this long: repeat the last control message


class Pacing:
    """step_timeout_s : no progress for this long ends the run; ``nudges`` : how many were due."""

    def __init__(self, step_timeout_s: float) -> None:
        self.step_timeout_s = step_timeout_s
        self.nudges = 0
        self.last_progress = self.last_nudge = 0.0

    def progressed(self, now: float) -> None:
        """A step completed, a phase began (monotonic s)."""
        self.last_progress = now

    def began(self, now: float) -> None:
        """The run starts (or resumes) stepping: neither a nudge nor a time-out is due yet."""
        self.last_progress = self.last_nudge = now

    def nudge_due(self, now: float) -> bool:
        """Whether to repeat the last control message now (counted)."""
        if now - self.last_progress > NUDGE_S and now - self.last_nudge > NUDGE_S:
            self.nudges += 1
            self.last_nudge = now
            return True
        return False

    def stalled(self, now: float) -> bool:
        """No progress for longer than the step time-out."""
        return now - self.last_progress > self.step_timeout_s
