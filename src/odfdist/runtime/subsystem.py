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
import threading
import time

import numpy as np

from ..filters.distributed import build_subsystem, plan_parts
from . import wire
from .keys import subsystem_name
from .runconfig import RunConfig
from .service import Service, ServiceError, install_stop_signals, setup_logging

log = logging.getLogger("odfdist")
HISTORY = 8          # steps of sent messages kept for re-sending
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
        self.sent: dict[int, list] = {}   # step -> what was published for it, for re-sending

    @property
    def state_names(self) -> list[str]:
        names = self.config.system.state_names
        return [names[i] for i in self.filter.state_idx]

    def restore(self, msg: wire.Message) -> None:
        """Start (or restart) from the coordinator's checkpoint: the states at its last completed step."""
        P = msg.body["P"] if self.config.mode == "time-varying" else None
        try:
            self.filter.restore(msg.body["x"], P)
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
        makes no progress, and the source then repeats the first unacknowledged measurement): the
        filter re-sends what it sent for that step, and the receivers drop what they already have.
        Only a repeated measurement triggers re-sending, so re-sent messages never trigger more.
        """
        if msg.type == "measurement":
            k = msg.step
            consumed = k < self.step or (k == self.step and self.correction is not None)
            if consumed or k in self.measurements:
                self.svc.rejected["duplicate" if not k < self.step else "late"] += 1
                log.warning("rejected measurement for step %d: %s (now at step %d)", k,
                            "already used" if consumed else "duplicate", self.step)
                if consumed:
                    self.resend(k)
                return
            self.measurements[k] = msg.body["z"] / self.N
            return
        sender = _sender_index(msg.sender)
        if sender not in self.inbound or msg.body["to"] != self.index:
            self.svc.rejected["sender"] += 1
            log.warning("rejected exchange from %r to %r: not a peer of %s", msg.sender, msg.body["to"], self.svc.name)
            return
        if msg.step < self.step:
            self.svc.rejected["late"] += 1
            log.warning("rejected exchange for step %d from %s: late (now at step %d)", msg.step, msg.sender, self.step)
            return
        slot = self.exchanges.setdefault(msg.step, {})
        if sender in slot:
            self.svc.rejected["duplicate"] += 1
            log.warning("rejected exchange for step %d from %s: duplicate", msg.step, msg.sender)
            return
        slot[sender] = (msg.body["compensation"], msg.body["correction"])

    def resend(self, k: int) -> None:
        """Publish again what this filter sent for step k (kept for the last HISTORY steps)."""
        for key, msg_type, step, body in self.sent.get(k, []):
            self.svc.send(key, msg_type, step, body)

    def remember(self, k: int, key: str, msg_type: str, step: int, body: dict) -> None:
        self.sent.setdefault(k, []).append((key, msg_type, step, body))
        for old in [s for s in self.sent if s < k - HISTORY]:
            del self.sent[old]

    def progress(self) -> bool:
        """Do whatever the buffered messages allow; True if a step was completed."""
        f = self.filter
        if self.correction is None and self.step in self.measurements:
            z = self.measurements.pop(self.step)
            self.correction = f.correction(f.innovation(z))
            for j, (comp, corr) in f.messages(self.correction).items():
                key = self.svc.keys.exchange(j + 1, self.index)
                body = {"to": j + 1, "compensation": comp, "correction": corr}
                self.svc.send(key, "exchange", self.step, body)
                self.remember(self.step, key, "exchange", self.step, body)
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
        key, body = self.svc.keys.estimate(self.index), {"index": self.index, "x": x}
        self.svc.send(key, "estimate", self.step + 1, body)
        self.remember(self.step, key, "estimate", self.step + 1, body)
        self.step += 1
        return True


def _sender_index(sender: str) -> int:
    try:
        return int(sender.rsplit("-", 1)[1]) if sender.startswith("subsystem-") else -1
    except ValueError:
        return -1


def run_subsystem(session, run: str, index: int, config_timeout_s: float, stop_event: threading.Event) -> int:
    svc = Service(subsystem_name(index), run, session, stop_event)
    svc.subscribe(svc.keys.control, "control")
    config = RunConfig.from_message(svc.fetch_config(config_timeout_s))
    sub = SubsystemService(svc, config, index)
    m = config.system.n_measurements
    n_of = {j + 1: len(config.subsystems[j]) for j in range(config.n_subsystems)}
    sub.restore(svc.query(svc.keys.checkpoint(index), "checkpoint", config_timeout_s, "checkpoint"))
    svc.subscribe(svc.keys.measurement, "measurement", shapes=lambda: {"z": (m,)})
    svc.subscribe(svc.keys.exchange(index), "exchange",
                  shapes=lambda: {"compensation": (n_of[index],), "correction": (n_of[index],)})
    token = svc.declare_alive()
    ready = {"states": sub.state_names, "gain_time_s": sub.gain_time_s, "index": index, "step": sub.step}
    svc.send_status("ready", ready)
    last_ready = time.monotonic()
    log.info("ready: %d states %s, gain in %.3g s", len(sub.state_names), sub.state_names, sub.gain_time_s)
    started = False
    while not stop_event.is_set():
        item = svc.next_message(0.5)
        if not started and time.monotonic() - last_ready > READY_REPEAT_S:
            svc.send_status("ready", ready)  # until the coordinator starts the run
            last_ready = time.monotonic()
        if item is None or not isinstance(item, tuple):
            continue
        _, msg = item
        if msg.type == "control":
            if msg.body["command"] in ("start", "ack"):  # an ack: the run is under way (a restart joined it)
                started = True
            elif msg.body["command"] == "stop":
                break
        else:
            sub.accept(msg)
        if started:
            while sub.progress():
                pass
    svc.send_status("done", {**svc.counters(), "step": sub.step})
    token.undeclare()
    return 0


def main(args) -> int:
    import zenoh

    from .zconfig import session_config, split_endpoints

    setup_logging(subsystem_name(args.index), args.log_level)
    if args.index < 1:
        raise ServiceError(f"--index: {args.index} must be >= 1")
    stop = threading.Event()
    install_stop_signals(stop)
    conf = session_config("subsystem", connect=split_endpoints(args.connect) or None, path=args.zenoh_config,
                          mode=args.zenoh_mode)
    with zenoh.open(conf) as session:
        return run_subsystem(session, args.run_id, args.index, args.config_timeout_s, stop)
