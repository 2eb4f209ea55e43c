"""``odfdist source``: publishes the measurements z_k, step by step, with their time.

Where the measurements come from is a small protocol, :class:`MeasurementSource` (``get(k)``
gives (t_s, z_k), ``acknowledge(k)`` lets go of what is done), with three kinds:

* :class:`SimulatedMeasurements`: the truth simulation of the run's system, seeded by the
  run configuration;
* :class:`RecordedMeasurements`: a file (``--from-file FILE.npz`` holding ``z``, (steps, m), in
  the system's units);
* :class:`ImuMeasurements`: an IMU log (the configuration's ``imu``), coarse-aligned and
  mechanized here; z_k is the mechanized horizontal velocity (vE, uN) at filter step k and
  t_s its time in the log.

The source publishes z_0 on the coordinator's ``start`` and z_(k+1) when the coordinator
acknowledges step k, keeping every measurement until it is acknowledged.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..model.checks import check_int, check_number
from ..model.discretize import discretize
from ..simulation.truth import TruthSimulator
from . import wire
from .runconfig import RunConfig
from .service import Received, Service, ServiceError, max_rss_mb, open_service, rss_mb
from .spec import ImuSpec, ServiceOptions

log = logging.getLogger("odfdist")
READY_REPEAT_S = 1.0


@dataclass(frozen=True)
class SourceSpec:
    """recorded : (steps, m) measurements in the system's units, or None for the truth simulation;
    speed : publish z_k no earlier than k / (rate_hz * speed) s after start, once step k - 1 is
    acknowledged (0: unpaced); window : unpaced, how many measurements may run ahead of the
    last acknowledged step (1: lock-step, one step in flight)."""

    recorded: np.ndarray | None = None
    speed: float = 0.0
    window: int = 8

    def __post_init__(self) -> None:
        check_number(self.speed, "--speed", minimum=0)
        check_int(self.window, "--window", minimum=1, maximum=wire.STEP_WINDOW)  # receivers take no more


def read_recorded(path: str) -> np.ndarray:
    """``z`` (steps, m) of an .npz file, for ``--from-file``."""
    try:
        with np.load(path) as data:
            return np.array(data["z"], dtype=float)
    except (OSError, KeyError, ValueError) as exc:
        raise ServiceError(f"--from-file: cannot read z from {path!r}: {exc}") from None


class MeasurementSource(Protocol):
    """Measurements by step: ``get(k)`` -> (t_s, z_k in the system's units), for k >= every
    acknowledged step; ``acknowledge(k)``: steps <= k are done."""

    def get(self, k: int) -> tuple[float, np.ndarray]: ...

    def acknowledge(self, k: int) -> None: ...


class SimulatedMeasurements:
    """z_k from the seeded truth simulation of the run's system, generated on demand, dropped once
    acknowledged."""

    def __init__(self, config: RunConfig) -> None:
        scaled = config.system.scaled()
        model = discretize(scaled.A, scaled.W, scaled.C, scaled.R, 1.0 / config.rate_hz)
        self.truth = TruthSimulator(model, config.P0, 1, config.seed)
        self.N = config.system.measurement_scale
        self.rate_hz = config.rate_hz
        self.kept: dict[int, np.ndarray] = {}
        self.generated = 0

    def get(self, k: int) -> tuple[float, np.ndarray]:
        while self.generated <= k:
            self.kept[self.generated] = self.truth.measure()[0] * self.N
            self.truth.advance()
            self.generated += 1
        return k / self.rate_hz, self.kept[k]

    def acknowledge(self, k: int) -> None:
        for step in [s for s in self.kept if s <= k]:
            del self.kept[step]


class RecordedMeasurements:
    """z_k from a recorded (steps, m) array in the system's units."""

    def __init__(self, config: RunConfig, recorded: np.ndarray) -> None:
        m = config.system.n_measurements
        if recorded.ndim != 2 or recorded.shape[1] != m or recorded.shape[0] < config.steps:
            raise ServiceError(f"--from-file: z has shape {recorded.shape}, expected ({config.steps}+, {m})")
        if not np.all(np.isfinite(recorded)):
            raise ServiceError("--from-file: z contains NaN or Inf")
        self.z, self.rate_hz = recorded, config.rate_hz

    def get(self, k: int) -> tuple[float, np.ndarray]:
        return k / self.rate_hz, np.array(self.z[k], dtype=float)

    def acknowledge(self, k: int) -> None:
        pass   # the array is the recording itself: nothing to let go of


class ImuMeasurements:
    """z_k = the mechanized (vE, uN) of an IMU log at filter step k; t_s its time in the log."""

    def __init__(self, config: RunConfig) -> None:
        self.prepared = ImuSpec.from_dict(config.imu, "config.imu").prepare(config.rate_hz)
        if self.prepared.steps != config.steps:
            raise ServiceError(f"the IMU log {config.imu.get('path')!r} gives {self.prepared.steps} steps here, "
                               f"the coordinator's {config.steps}: not the same file")

    def get(self, k: int) -> tuple[float, np.ndarray]:
        return self.prepared.start_s + k * self.prepared.mechanization.period_s, self.prepared.z[k]

    def acknowledge(self, k: int) -> None:
        pass   # the log is in memory for the whole run


def measurement_source(config: RunConfig, recorded: np.ndarray | None) -> MeasurementSource:
    if config.imu:
        if recorded is not None:
            raise ServiceError("--from-file: this run replays an IMU log; it takes no recorded measurements")
        return ImuMeasurements(config)
    return RecordedMeasurements(config, recorded) if recorded is not None else SimulatedMeasurements(config)


def run_source(session, options: ServiceOptions, spec: SourceSpec, stop_event: threading.Event) -> int:
    """Publish the measurements as the coordinator acknowledges the steps.

    Unpaced, up to ``spec.window`` measurements run ahead of the last acknowledged step (the
    measurements do not depend on the estimates, so the subsystems and the coordinator work
    on step k + 1 while step k's messages are still on their way); paced (``speed`` > 0),
    z_k goes out at its time once step k - 1 is acknowledged.  Idempotent: a repeated start or
    ack (the coordinator repeats them when a step makes no progress) re-publishes every
    unacknowledged measurement already sent, so a lost one is sent again.
    """
    svc = Service("source", options.run_id, session, stop_event, options.key)
    svc.subscribe(svc.keys.control, wire.Control, max_bytes=1024)
    svc.subscribe(svc.keys.ack, wire.Control, max_bytes=1024)
    token = svc.declare_alive()
    config = RunConfig.from_message(svc.fetch_config(options.config_timeout_s))
    store = measurement_source(config, spec.recorded)
    svc.send_status(wire.ServiceState.READY, {"steps": config.steps})
    last_ready = time.monotonic()
    log.info("ready: %d steps at %g Hz", config.steps, config.rate_hz)
    acked = -1
    sent_upto = -1   # the highest step published
    t_start = None
    speed = spec.speed
    window = 1 if speed > 0 else spec.window
    while not stop_event.is_set():
        item = svc.next_message(0.5)
        if t_start is None and time.monotonic() - last_ready > READY_REPEAT_S:
            svc.send_status(wire.ServiceState.READY, {"steps": config.steps})  # until the coordinator starts
            last_ready = time.monotonic()
        if not isinstance(item, Received):
            continue
        msg = item.message
        command = msg.body.command
        if command is wire.Command.STOP:
            break
        # a start for step s (sent again when a paused run resumes) means steps < s are done
        done = msg.step - 1 if command is wire.Command.START else msg.step
        advanced = done > acked
        if advanced:
            store.acknowledge(done)
            acked = done
        if t_start is None:  # the first start, or (after a restart of this source) the first ack
            t_start = time.monotonic() - (acked + 1) / (config.rate_hz * speed) if speed > 0 else time.monotonic()
        first = max(sent_upto + 1, acked + 1) if advanced else acked + 1   # a repeat: all unacknowledged again
        for k in range(first, min(acked + 1 + window, config.steps)):
            if speed > 0:
                delay = t_start + k / (config.rate_hz * speed) - time.monotonic()
                if delay > 0:
                    stop_event.wait(delay)
            t_s, z = store.get(k)
            svc.send(svc.keys.measurement, wire.Measurement(z, t_s), k)
            sent_upto = max(sent_upto, k)
    svc.send_status(wire.ServiceState.DONE, {**svc.counters(), "max_rss_mb": max_rss_mb(), "rss_mb": rss_mb()})
    token.undeclare()
    return 0


def main(options: ServiceOptions, spec: SourceSpec) -> int:
    with open_service("source", options) as (session, stop):
        return run_source(session, options, spec, stop)
