"""``odfdist subsystem --index I``: one overlapped subsystem filter.

At start-up it fetches the run configuration, builds its own subsystem model and solves
its own gain (fixed mode) or prepares its own covariance recursion (time-varying mode).
Every step k it waits for z_k, computes its innovation and correction, publishes to each
other subsystem the compensation and correction that one needs
(:mod:`odfdist.filters.distributed`), waits for theirs, advances its states and
publishes them to the coordinator.  Messages are buffered by step; a duplicate or a late
message is rejected and counted.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from dataclasses import dataclass

import numpy as np

from ..filters.distributed import build_subsystem, plan_parts
from ..model.checks import check_int
from . import wire
from .keys import sender_index, subsystem_name
from .runconfig import RunConfig
from .service import Received, Rejected, Service, ServiceError, open_service
from .spec import ServiceOptions

log = logging.getLogger("odfdist")
HISTORY = 8          # steps of sent messages kept for re-sending
RESEND_S = 0.1       # a step's messages are re-sent at most this often
READY_REPEAT_S = 1.0


class SubsystemService:
    def __init__(self, svc: Service, config: RunConfig, index: int) -> None:
        if not 1 <= index <= config.n_subsystems:
            raise ServiceError(f"--index: {index} is not a subsystem of run {svc.run!r} "
                               f"(it has {config.n_subsystems}: 1 .. {config.n_subsystems})")
        self.svc = svc
        self.config = config
        self.index = index
        scaled = config.system.scaled()
        self.N = config.system.measurement_scale
        t0 = time.perf_counter()
        parts = plan_parts(scaled, config.subsystems, config.mode, config.rate_hz, only=index - 1)
        self.filter = build_subsystem(parts, index - 1, config.P0)
        self.gain_time_s = time.perf_counter() - t0 if config.mode == "time-varying" \
            else parts["gain_time_s"][index - 1]
        self.step = 0
        self.measurements: dict[int, np.ndarray] = {}
        self.exchanges: dict[int, dict[int, tuple[np.ndarray, np.ndarray]]] = {}
        self.correction: np.ndarray | None = None
        self.inbound = {j + 1 for j in self.filter.inbound_from}
        self.sent: dict[int, list[tuple[str, wire.Body, int]]] = {}   # step -> (key, body, step) published
        self.resent: dict[int, float] = {}   # step -> monotonic time of its last re-send
        self.used: dict[int, np.ndarray] = {}  # the last HISTORY measurements used (scaled), to tell conflicts

    @property
    def state_names(self) -> list[str]:
        names = self.config.system.state_names
        return [names[i] for i in self.filter.state_idx]

    def restore(self, msg: wire.Message) -> None:
        """Start (or restart) from the coordinator's checkpoint: the states at its last completed step."""
        P = msg.body.P if self.config.mode == "time-varying" else None
        try:
            self.filter.restore(msg.body.x, P)
        except ValueError as exc:
            raise ServiceError(f"checkpoint from the coordinator does not fit subsystem {self.index}: {exc}") from None
        self.step = msg.step
        self.measurements = {k: v for k, v in self.measurements.items() if k >= self.step}
        if self.step:
            log.info("resuming from the coordinator's checkpoint at step %d", self.step)

    def accept(self, msg: wire.Message) -> None:
        """Buffer a measurement or exchange by step; reject (and count) duplicates and late ones.

        A repeated measurement for a step this filter has already used means some peer or the
        coordinator missed something (the coordinator repeats its last control message when a step
        makes no progress, and the source then repeats every unacknowledged measurement): the
        filter re-sends what it sent for that step, and the receivers drop what they already have.
        Only a repeated measurement triggers re-sending, so re-sent messages never trigger more.
        """
        body = msg.body
        k = msg.step
        if k > self.step + wire.STEP_WINDOW:
            self._reject("window", f"{body.TYPE} for step {k}, {wire.STEP_WINDOW}+ steps ahead of step {self.step}")
            return
        if isinstance(body, wire.Measurement):
            z = body.z / self.N
            consumed = k < self.step or (k == self.step and self.correction is not None)
            known = self.measurements.get(k, self.used.get(k))
            if known is not None and not np.array_equal(known, z):
                self._reject("conflict", f"two different measurements for step {k}")
                return
            if consumed or k in self.measurements:
                self._reject("duplicate" if not k < self.step else "late",
                             f"measurement for step {k}: {'already used' if consumed else 'duplicate'} "
                             f"(now at step {self.step})")
                if consumed:
                    self.resend(k)
                return
            self.measurements[k] = z
            return
        sender = sender_index(msg.sender)
        if sender not in self.inbound or body.to != self.index:
            self._reject("sender", f"exchange from {msg.sender!r} to {body.to!r}: not a peer of {self.svc.name}")
            return
        if k < self.step:
            self._reject("late", f"exchange for step {k} from {msg.sender}: late (now at step {self.step})")
            return
        slot = self.exchanges.setdefault(k, {})
        if sender in slot:
            old_comp, old_corr = slot[sender]
            differs = not (np.array_equal(old_comp, body.compensation) and np.array_equal(old_corr, body.correction))
            self._reject("conflict" if differs else "duplicate",
                         f"exchange for step {k} from {msg.sender}: {'different from the first' if differs else 'duplicate'}")
            return
        slot[sender] = (body.compensation, body.correction)

    def _reject(self, reason: str, text: str) -> None:
        """Count and log (rate-limited) a message not used; a conflict is reported to the coordinator
        in this service's counters and fails the run there."""
        self.svc.rejected[reason] += 1
        self.svc.log_rejection(Rejected(self.svc.name, reason, text))

    def resend(self, k: int) -> None:
        """Publish again what this filter sent for step k (kept for the last HISTORY steps), at most
        once per RESEND_S for a step, so that repeats cannot make this service amplify a flood."""
        now = time.monotonic()
        if now - self.resent.get(k, -1e9) < RESEND_S:
            return
        self.resent[k] = now
        for key, body, step in self.sent.get(k, []):
            self.svc.send(key, body, step)

    def publish(self, k: int, key: str, body: wire.Body, step: int) -> None:
        """Send, and keep what was sent for step k for re-sending."""
        self.svc.send(key, body, step)
        self.sent.setdefault(k, []).append((key, body, step))
        for old in [s for s in self.resent if s < k - HISTORY]:
            del self.resent[old]
        for old in [s for s in self.sent if s < k - HISTORY]:
            del self.sent[old]

    def progress(self) -> bool:
        """Do whatever the buffered messages allow; True if a step was completed."""
        f = self.filter
        if self.correction is None and self.step in self.measurements:
            z = self.measurements.pop(self.step)
            self.used[self.step] = z
            self.used.pop(self.step - HISTORY, None)
            self.correction = f.correction(f.innovation(z))
            for j, (comp, corr) in f.messages(self.correction).items():
                self.publish(self.step, self.svc.keys.exchange(j + 1, self.index), wire.Exchange(j + 1, comp, corr),
                             self.step)
            f.after_send()
        if self.correction is None:
            return False
        slot = self.exchanges.get(self.step, {})
        if set(slot) != self.inbound:
            return False
        received = [slot[j] for j in sorted(self.inbound)]
        x = f.advance(self.correction, received)
        self.exchanges.pop(self.step, None)
        self.correction = None
        self.publish(self.step, self.svc.keys.estimate(self.index), wire.Estimate(self.index, x), self.step + 1)
        self.step += 1
        return True


@dataclass(frozen=True)
class SubsystemSpec:
    """index : the subsystem this service filters, 1 .. K of the run's decomposition."""

    index: int

    def __post_init__(self) -> None:
        check_int(self.index, "--index", minimum=1)


def run_subsystem(session, options: ServiceOptions, spec: SubsystemSpec, stop_event: threading.Event) -> int:
    index = spec.index
    svc = Service(subsystem_name(index), options.run_id, session, stop_event, options.key)
    svc.subscribe(svc.keys.control, wire.Control, max_bytes=1024)
    config = RunConfig.from_message(svc.fetch_config(options.config_timeout_s))
    sub = SubsystemService(svc, config, index)
    m = config.system.n_measurements
    n_of = {j + 1: len(config.subsystems[j]) for j in range(config.n_subsystems)}
    sub.restore(svc.query(svc.keys.checkpoint(index), wire.Checkpoint, options.config_timeout_s, "checkpoint"))
    svc.subscribe(svc.keys.measurement, wire.Measurement, shapes=lambda: {"z": (m,)})
    svc.subscribe(svc.keys.exchange(index), wire.Exchange,
                  shapes=lambda: {"compensation": (n_of[index],), "correction": (n_of[index],)})
    token = svc.declare_alive()
    ready = {"states": sub.state_names, "gain_time_s": sub.gain_time_s, "index": index, "step": sub.step}
    svc.send_status(wire.ServiceState.READY, ready)
    last_ready = time.monotonic()
    log.info("ready: %d states %s, gain in %.3g s", len(sub.state_names), sub.state_names, sub.gain_time_s)
    started = False
    hang = hang_step()
    while not stop_event.is_set():
        item = svc.next_message(0.5)
        if not started and time.monotonic() - last_ready > READY_REPEAT_S:
            svc.send_status(wire.ServiceState.READY, ready)  # until the coordinator starts the run
            last_ready = time.monotonic()
        if not isinstance(item, Received):
            continue
        msg = item.message
        if isinstance(msg.body, wire.Control):
            if msg.body.command is wire.Command.STOP:
                break
            started = True   # start, or an ack: the run is under way (a restarted subsystem joined it)
        else:
            sub.accept(msg)
        if started:
            while sub.progress():
                if hang is not None and sub.step >= hang:
                    hang_here(stop_event)
    svc.send_status(wire.ServiceState.DONE, {**svc.counters(), "step": sub.step})
    token.undeclare()
    return 0


HANG_ENV = "ODFDIST_FAULT_HANG"   # test only: "STEP:FILE": the first process to reach STEP hangs there


def hang_step() -> int | None:
    """The step to hang at (the liveness test's fault: alive, connected, making no progress), once:
    the process that hangs creates FILE, so its restarted successor does not hang again."""
    text = os.environ.get(HANG_ENV)
    if not text:
        return None
    step, _, marker = text.partition(":")
    if not step.isdigit() or not marker or os.path.exists(marker):
        return None
    return int(step)


def hang_here(stop_event: threading.Event) -> None:
    marker = os.environ[HANG_ENV].partition(":")[2]
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))   # the first to get here hangs
    except FileExistsError:
        return
    log.warning("fault injection: hanging (alive, no progress) until stopped")
    while not stop_event.wait(0.5):
        pass


def main(options: ServiceOptions, spec: SubsystemSpec) -> int:
    with open_service("subsystem", options, log_name=subsystem_name(spec.index)) as (session, stop):
        return run_subsystem(session, options, spec, stop)
