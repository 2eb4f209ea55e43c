"""A process's figures: its memory (peak and now, from /proc) and its CPU while it steps, and a
bounded uniform sample of per-step values (Reservoir), for the run's report."""

from __future__ import annotations

import random
import time


def _proc_status_mb(field: str) -> float | None:
    """A memory figure of /proc/self/status (kB there), MB; None off Linux."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return None


def max_rss_mb() -> float:
    """This process's peak resident memory, MB: VmHWM, which starts afresh with the program
    (getrusage's ru_maxrss is kept across exec, so a service started by a big launch process
    would report launch's peak), else getrusage where there is no /proc."""
    peak = _proc_status_mb("VmHWM")
    if peak is not None:
        return peak
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def rss_mb() -> float | None:
    """This process's resident memory now, MB (VmRSS; None off Linux)."""
    return _proc_status_mb("VmRSS")


class Reservoir:
    """A uniform sample of at most ``capacity`` of every value added (reservoir sampling, Vitter's
    algorithm R; every value while fewer have come): bounded memory for per-step figures however
    long the run.  ``samples`` is the sample, ``seen`` how many values were added."""

    def __init__(self, capacity: int, samples=(), seen: int = 0) -> None:
        self.capacity = capacity
        self.samples: list[float] = list(samples)
        self.seen = seen
        self._rng = random.Random(0)   # a draw a step: the standard library's costs a third of numpy's

    def add(self, value: float) -> None:
        self.seen += 1
        if len(self.samples) < self.capacity:
            self.samples.append(value)
        else:
            j = self._rng.randrange(self.seen)
            if j < self.capacity:
                self.samples[j] = value


class SteppingCpu:
    """This process's CPU time (every thread: its loop, Zenoh's, the callbacks'), s, while it steps:
    from :meth:`begin` (its first step) to the last :meth:`mark`, with the steps done in between, so
    that the report can put every process's CPU a step side by side (runreport.cpu_fields)."""

    def __init__(self) -> None:
        self.first_s: float | None = None
        self.last_s = 0.0
        self.from_step = 0   # the run's steps done when this process began (a restarted one's are more)
        self.steps = 0

    def begin(self, done: int) -> None:
        """The first step begins, ``done`` of the run's steps done before it (later calls: nothing)."""
        if self.first_s is None:
            self.first_s = self.last_s = time.process_time()
            self.from_step = done

    def mark(self, done: int) -> None:
        """``done`` of the run's steps are done now."""
        if self.first_s is not None:
            self.last_s, self.steps = time.process_time(), done - self.from_step

    def figures(self) -> dict:
        """{"stepping_cpu_s", "stepping_steps"} for a service's final status."""
        return {"stepping_cpu_s": self.last_s - self.first_s if self.first_s is not None else None,
                "stepping_steps": self.steps}
