"""The centralized side of the speedup, timed in its own process (runtime.services.reference) at moments
when the distributed services idle, so that neither side's timing holds the other's load: the
full filter ARE before the gain phase (fixed mode), the full filter's step on the run's first
measurements after the run, and the run's fixed gain judged on the full system.  Each figure is
None where it was not measured (no centralized process: the unit tests)."""

from __future__ import annotations

import numpy as np


class CentralizedTimings:
    """process : runtime.services.reference.CentralizedProcess, or None."""

    def __init__(self, process) -> None:
        self.process = process
        self.are = None             # reference.AreTiming
        self.step = None            # reference.StepTiming
        self.suboptimality: dict | None = None   # the run's gain against the optimal filter (fixed mode)

    @property
    def cores(self) -> int | None:
        return self.process.cores if self.process is not None else None

    def time_are(self) -> bool:
        """The full ARE, once; whether it was timed now."""
        if self.process is None or self.are is not None:
            return False
        self.are = self.process.are()
        return True

    def after_run(self, timed_z: list[np.ndarray], K_fixed: np.ndarray | None) -> None:
        """The full filter's step on ``timed_z`` (scaled measurements), and a fixed gain's suboptimality."""
        if self.process is None:
            return
        if timed_z and self.step is None:
            self.step = self.process.steps(np.array(timed_z))
        if K_fixed is not None and self.suboptimality is None:
            self.suboptimality = self.process.suboptimality(K_fixed)
