"""What the coordinator keeps of the steps: each pending step's messages, the bounded records of
the completed ones, and a service lost while the run goes."""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from ...errors import InputError
from ..run.runconfig import RunConfig
from ..transport.processstats import Reservoir


@dataclass
class StepRecord:
    estimates: dict = field(default_factory=dict)   # index -> wire.Estimate (its own advance and sent contributions)
    gains: dict = field(default_factory=dict)       # index -> K~_i,k at a checked time-varying step
    z: np.ndarray | None = None
    t_measurement_ns: int | None = None
    t_estimate_sent_ns: int | None = None   # the estimate that arrived last: when its subsystem encoded it
    t_estimate_in_ns: int | None = None     # ... and when it reached the coordinator's main loop


@dataclass
class Lost:
    """A service whose liveliness went away while the run was under way."""

    service: str
    at: float        # monotonic s
    step: int
    wall: float      # time.time() s


def check_record_size(config: RunConfig) -> None:
    """An IMU run keeps every received measurement (for the Kalman filter beside the ODF at the
    end; the log itself is in memory anyway): refuse one whose measurements would not fit in half
    the machine's memory.  Other runs keep bounded records (:class:`StepRecords`), whatever their
    length."""
    if not config.imu:
        return
    need = 8 * config.steps * config.system.n_measurements
    try:
        have = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError):
        return
    if need > have / 2:
        raise InputError(f"--imu: {config.steps} steps need {need / 2**30:.1f} GiB of measurements, more than half "
                         f"of this machine's {have / 2**30:.1f} GiB")


class StepRecords:
    """The coordinator's records of the steps, bounded whatever the run's length.

    The last ``capacity`` steps of the contracted and the centralized estimate (scaled) and of
    the measurements (what the dashboard, conflict checks and a restart need), indexed by step
    in a ring; running maxima of the contracted-minus-centralized difference; and the per-step
    latencies in a reservoir of at most LATENCY_KEEP (every one while the run is shorter), each
    split in LATENCY_PARTS (reservoirs of PARTS_KEEP, not kept across a coordinator's restart):
    from the measurement's publishing to the sending of the estimate that arrived last (the
    measurement's trip and that subsystem's work before its estimate), that estimate's trip to
    the coordinator's main loop (put, delivery, tag check, decoding, hand-off), and the
    coordinator's own work until the step is complete.  Every time is the hosts' wall clock
    (time.time_ns), one clock on one host.
    """

    LATENCY_KEEP = 200_000
    LATENCY_PARTS = ("to_last_estimate", "estimate_trip", "coordinator")
    PARTS_KEEP = 20_000

    def __init__(self, n: int, m: int, capacity: int) -> None:
        self.capacity = capacity
        self.contracted = np.zeros((capacity, n))
        self.centralized = np.zeros((capacity, n))
        self.measured = np.zeros((capacity, m))
        self.max_abs_diff = 0.0
        self.max_rel_diff = 0.0
        self.latencies = Reservoir(self.LATENCY_KEEP)
        self.latency_parts = [Reservoir(self.PARTS_KEEP) for _ in self.LATENCY_PARTS]
        self.window: list[float] = []     # the latencies since the last window_summary
        self.keep_window = False          # whether they are kept (someone calls window_summary)

    def row(self, k: int) -> int:
        return k % self.capacity

    def compare(self, k: int) -> None:
        """Fold step k's contracted-minus-centralized difference into the running maxima."""
        self.fold(self.contracted[self.row(k)], self.centralized[self.row(k)])

    def fold(self, x: np.ndarray, c: np.ndarray) -> None:
        """Fold one step's contracted x^ against the centralized x^_c into the running maxima:
        max |x^ - x^_c| and that over max |x^_c|."""
        diff = float(np.abs(x - c).max())
        self.max_abs_diff = max(self.max_abs_diff, diff)
        self.max_rel_diff = max(self.max_rel_diff, diff / max(float(np.abs(c).max()), 1e-300))

    def latency(self, ms: float, parts_ms: tuple[float, float, float] | None = None) -> None:
        """One step's latency, ms, and its LATENCY_PARTS (they sum to it) where known."""
        self.latencies.add(ms)
        if parts_ms is not None and ms > 0:
            for reservoir, part in zip(self.latency_parts, parts_ms):
                reservoir.add(part)
        if self.keep_window:
            self.window.append(ms)

    def latency_parts_summary(self) -> dict:
        """{part: median ms} of LATENCY_PARTS (None before any), each part's median by itself: they
        need not sum to the latency's median."""
        return {name: float(np.median(r.samples)) if r.samples else None
                for name, r in zip(self.LATENCY_PARTS, self.latency_parts)}

    def window_summary(self) -> dict:
        """{median, p99, max} of the latencies since the last call (ms), and forget them."""
        lat = np.asarray(self.window, dtype=float)
        self.window = []
        if not lat.size:
            return {"median": None, "p99": None, "max": None}
        i = min(lat.size - 1, int(0.99 * lat.size))
        return {"median": float(np.median(lat)), "p99": float(np.partition(lat, i)[i]), "max": float(lat.max())}

    def latency_summary(self) -> dict:
        """{median, p99} of the sampled latencies, ms (None before any)."""
        lat = np.asarray(self.latencies.samples, dtype=float)
        lat = lat[lat > 0]
        if not lat.size:
            return {"median": None, "p99": None}
        i = min(lat.size - 1, int(0.99 * lat.size))
        return {"median": float(np.median(lat)), "p99": float(np.partition(lat, i)[i])}

    def arrays(self) -> dict[str, np.ndarray]:
        return {"rec_contracted": self.contracted, "rec_centralized": self.centralized,
                "rec_measured": self.measured, "rec_latencies": np.array(self.latencies.samples, dtype=float)}

    def restore(self, arrays: dict, meta: dict) -> None:
        self.contracted, self.centralized = arrays["rec_contracted"].copy(), arrays["rec_centralized"].copy()
        self.measured = arrays["rec_measured"].copy()
        self.latencies = Reservoir(self.LATENCY_KEEP, arrays["rec_latencies"], meta["latency_seen"])
        self.max_abs_diff, self.max_rel_diff = meta["max_abs_diff"], meta["max_rel_diff"]
