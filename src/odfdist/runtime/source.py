"""``odfdist source``: publishes the measurements z_k, step by step.

From the truth simulation of the run's system (seeded by the run configuration) or from a
recorded file (``--from-file FILE.npz`` holding ``z``, (steps, m), in the system's units).
The source publishes z_0 on the coordinator's ``start`` and z_(k+1) when the coordinator
acknowledges step k, keeping every measurement until it is acknowledged.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import numpy as np

from ..model.checks import check_number
from ..model.discretize import discretize
from ..simulation.truth import TruthSimulator
from . import wire
from .runconfig import RunConfig
from .service import Received, Service, ServiceError, open_service
from .spec import ServiceOptions

log = logging.getLogger("odfdist")
READY_REPEAT_S = 1.0


@dataclass(frozen=True)
class SourceSpec:
    """recorded : (steps, m) measurements in the system's units, or None for the truth simulation;
    speed : publish z_k no earlier than k / (rate_hz * speed) s after start (0: as soon as step
    k - 1 is acknowledged)."""

    recorded: np.ndarray | None = None
    speed: float = 0.0

    def __post_init__(self) -> None:
        check_number(self.speed, "--speed", minimum=0)


def read_recorded(path: str) -> np.ndarray:
    """``z`` (steps, m) of an .npz file, for ``--from-file``."""
    try:
        with np.load(path) as data:
            return np.array(data["z"], dtype=float)
    except (OSError, KeyError, ValueError) as exc:
        raise ServiceError(f"--from-file: cannot read z from {path!r}: {exc}") from None


class MeasurementStore:
    """z_k by step, generated on demand, dropped once acknowledged."""

    def __init__(self, config: RunConfig, recorded: np.ndarray | None) -> None:
        self.config = config
        m = config.system.n_measurements
        if recorded is not None:
            if recorded.ndim != 2 or recorded.shape[1] != m or recorded.shape[0] < config.steps:
                raise ServiceError(f"--from-file: z has shape {recorded.shape}, expected ({config.steps}+, {m})")
            if not np.all(np.isfinite(recorded)):
                raise ServiceError("--from-file: z contains NaN or Inf")
        self.recorded = recorded
        scaled = config.system.scaled()
        model = discretize(scaled.A, scaled.W, scaled.C, scaled.R, 1.0 / config.rate_hz)
        self.truth = TruthSimulator(model, config.P0, 1, config.seed)
        self.N = config.system.measurement_scale
        self.kept: dict[int, np.ndarray] = {}
        self.generated = 0

    def get(self, k: int) -> np.ndarray:
        while self.generated <= k:
            z_scaled = self.truth.measure()[0]
            self.truth.advance()
            z = self.recorded[self.generated] if self.recorded is not None else z_scaled * self.N
            self.kept[self.generated] = np.array(z, dtype=float)
            self.generated += 1
        return self.kept[k]

    def acknowledge(self, k: int) -> None:
        for step in [s for s in self.kept if s <= k]:
            del self.kept[step]


def run_source(session, options: ServiceOptions, spec: SourceSpec, stop_event: threading.Event) -> int:
    """Publish z_(acked + 1) on ``start`` and on every ``ack``.

    Idempotent: a repeated start or ack (the coordinator repeats them when a step makes no
    progress) re-publishes the first unacknowledged measurement, so a lost one is sent again.
    """
    svc = Service("source", options.run_id, session, stop_event)
    svc.subscribe(svc.keys.control, wire.Control)
    token = svc.declare_alive()
    config = RunConfig.from_message(svc.fetch_config(options.config_timeout_s))
    store = MeasurementStore(config, spec.recorded)
    svc.send_status(wire.ServiceState.READY, {"steps": config.steps})
    last_ready = time.monotonic()
    log.info("ready: %d steps at %g Hz", config.steps, config.rate_hz)
    acked = -1
    t_start = None
    speed = spec.speed
    while not stop_event.is_set():
        item = svc.next_message(0.5)
        if t_start is None and time.monotonic() - last_ready > READY_REPEAT_S:
            svc.send_status(wire.ServiceState.READY, {"steps": config.steps})  # until the coordinator starts
            last_ready = time.monotonic()
        if not isinstance(item, Received):
            continue
        msg = item.message
        command = msg.body.command
        if command is wire.Command.START:
            # a start for step s (sent again when a paused run resumes) means steps < s are done
            if msg.step - 1 > acked:
                store.acknowledge(msg.step - 1)
                acked = msg.step - 1
        elif command is wire.Command.ACK:
            if msg.step > acked:
                store.acknowledge(msg.step)
                acked = msg.step
        else:  # STOP
            break
        if t_start is None:  # the first start, or (after a restart of this source) the first ack
            t_start = time.monotonic() - (acked + 1) / (config.rate_hz * speed) if speed > 0 else time.monotonic()
        k = acked + 1
        if k < config.steps:
            if speed > 0:
                delay = t_start + k / (config.rate_hz * speed) - time.monotonic()
                if delay > 0:
                    stop_event.wait(delay)
            svc.send(svc.keys.measurement, wire.Measurement(store.get(k)), k)
    svc.send_status(wire.ServiceState.DONE, svc.counters())
    token.undeclare()
    return 0


def main(options: ServiceOptions, spec: SourceSpec) -> int:
    with open_service("source", options) as (session, stop):
        return run_source(session, options, spec, stop)
