"""What every odfdist service shares: its Zenoh session, an inbox, counters, logging.

Zenoh callbacks only decode and hand off: the subscriber callback unpacks and validates
the message (:func:`odfdist.runtime.wire.decode`) and puts it, or the reason it was
rejected, on a ``queue.Queue``; the service's main loop does everything else, Zenoh
calls included.
"""

from __future__ import annotations

import logging
import os
import queue
import signal
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any, Callable, Mapping

from . import wire
from .keys import Keys

log = logging.getLogger("odfdist")


def setup_logging(service: str, level: str = "INFO") -> logging.Logger:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(f"%(asctime)s {service}[{os.getpid()}] %(levelname)s %(message)s"))
    root = logging.getLogger("odfdist")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False
    return root


@dataclass(frozen=True)
class Rejected:
    """A message the callback rejected: counted and logged by the main loop."""

    key: str
    reason: str
    message: str


@dataclass(frozen=True)
class LivelinessChange:
    key: str
    alive: bool


class ServiceError(RuntimeError):
    """A service cannot go on; the message says why (exit status 1)."""


class FaultInjector:
    """Test-only network faults on a service's outgoing messages, from the environment.

    ODFDIST_FAULT_DROP, ODFDIST_FAULT_DUPLICATE, ODFDIST_FAULT_DELAY: ``type=probability`` lists
    (``exchange=0.05,estimate=0.02``); a delayed message is sent after the next one (reordering).
    ODFDIST_FAULT_SEED seeds the draws (with the service name).  Unset: no faults.
    """

    def __init__(self, service: str) -> None:
        import random

        def parse(var: str) -> dict[str, float]:
            out = {}
            for item in filter(None, (p.strip() for p in os.environ.get(var, "").split(","))):
                kind, _, prob = item.partition("=")
                out[kind] = float(prob)
            return out

        self.drop = parse("ODFDIST_FAULT_DROP")
        self.duplicate = parse("ODFDIST_FAULT_DUPLICATE")
        self.delay = parse("ODFDIST_FAULT_DELAY")
        self.active = bool(self.drop or self.duplicate or self.delay)
        self.rng = random.Random(f"{os.environ.get('ODFDIST_FAULT_SEED', '0')}/{service}")
        self.held: list[tuple] = []
        self.counts = Counter()

    def plan(self, msg_type: str) -> str:
        """'send', 'drop', 'duplicate' or 'delay' for one outgoing message."""
        for action, table in (("drop", self.drop), ("duplicate", self.duplicate), ("delay", self.delay)):
            if self.rng.random() < table.get(msg_type, 0.0):
                self.counts[action] += 1
                return action
        return "send"


class Service:
    """Base of the services: session, inbox, publishers, counters, stop signal."""

    def __init__(self, name: str, run: str, session, stop_event: threading.Event | None = None) -> None:
        self.name = name
        self.keys = Keys(run)
        self.run = run
        self.session = session
        self.inbox: queue.Queue = queue.Queue()
        self.sent_messages = 0
        self.sent_bytes = 0
        self.received = Counter()
        self.rejected = Counter()
        self.stop_event = stop_event or threading.Event()
        self._publishers: dict[str, Any] = {}
        self._subscribers: list[Any] = []
        self.faults = FaultInjector(name)
        self._log_windows: dict[str, list] = {}

    # ------------------------------------------------------------ receiving
    def subscribe(self, key: str, expect: str | tuple[str, ...], shapes: Callable[[], Mapping] | None = None) -> None:
        run = self.run

        def on_sample(sample) -> None:
            key_text = str(sample.key_expr)
            try:
                msg = wire.decode(sample.payload.to_bytes(), run=run, expect=expect,
                                  shapes=shapes() if shapes else None)
            except wire.WireError as exc:
                self.rejected[exc.reason] += 1  # counted here, logged by the main loop
                self.inbox.put(Rejected(key_text, exc.reason, str(exc)))
                return
            except Exception as exc:  # never let a bad sample kill the callback thread
                self.rejected["malformed"] += 1
                self.inbox.put(Rejected(key_text, "malformed", f"{type(exc).__name__}: {exc}"))
                return
            self.inbox.put((key_text, msg))

        self._subscribers.append(self.session.declare_subscriber(key, on_sample))

    def watch_liveliness(self) -> None:
        def on_token(sample) -> None:
            import zenoh

            self.inbox.put(LivelinessChange(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

        self._subscribers.append(
            self.session.liveliness().declare_subscriber(self.keys.alive_all, on_token, history=True))

    def declare_alive(self):
        return self.session.liveliness().declare_token(self.keys.alive(self.name))

    def next_message(self, timeout: float):
        """The next inbox item (a (key, Message), Rejected or LivelinessChange), or None on timeout.

        Rejections are counted and logged here, then the next item is returned.
        """
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            try:
                item = self.inbox.get(timeout=min(remaining, 0.2))
            except queue.Empty:
                if self.stop_event.is_set():
                    return None
                continue
            if isinstance(item, Rejected):
                self.log_rejection(item)
                continue
            if isinstance(item, tuple):
                self.received[item[1].type] += 1
            return item

    LOG_BURST = 20          # log lines per reason per LOG_WINDOW_S; the rest are summed up
    LOG_WINDOW_S = 10.0

    def log_rejection(self, item: Rejected) -> None:
        now = time.monotonic()
        window = self._log_windows.get(item.reason)
        if window is None or now - window[0] > self.LOG_WINDOW_S:
            if window is not None and window[2]:
                log.warning("... and %d more messages rejected as %r in the last %g s", window[2], item.reason,
                            self.LOG_WINDOW_S)
            window = self._log_windows[item.reason] = [now, 0, 0]
        if window[1] < self.LOG_BURST:
            window[1] += 1
            log.warning("rejected message on %s: %s (%s)", item.key, item.message, item.reason)
        else:
            window[2] += 1

    # ------------------------------------------------------------ sending
    def publisher(self, key: str):
        if key not in self._publishers:
            import zenoh

            self._publishers[key] = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        return self._publishers[key]

    def send(self, key: str, msg_type: str, step: int, body: Mapping[str, Any]) -> None:
        payload = wire.encode(msg_type, self.run, step, self.name, body)
        if self.faults.active:
            action = self.faults.plan(msg_type)
            if action == "drop":
                return
            if action == "delay":
                self.faults.held.append((key, payload))
                return
            held, self.faults.held = self.faults.held, []
            self._put(key, payload)
            if action == "duplicate":
                self._put(key, payload)
            for k, p in held:  # the delayed ones now arrive after a later message
                self._put(k, p)
            return
        self._put(key, payload)

    def _put(self, key: str, payload: bytes) -> None:
        self.publisher(key).put(payload)
        self.sent_messages += 1
        self.sent_bytes += len(payload)

    def send_status(self, state: str, detail: Mapping[str, Any] | None = None, step: int = 0) -> None:
        self.send(self.keys.status(self.name), "status", step, {"state": state, "pid": os.getpid(),
                                                                "detail": dict(detail or {})})

    def counters(self) -> dict:
        return {"sent_messages": self.sent_messages, "sent_bytes": self.sent_bytes,
                "received": dict(self.received), "rejected": dict(self.rejected),
                "faults_injected": dict(self.faults.counts)}

    def query(self, key: str, expect: str, timeout_s: float, what: str) -> wire.Message:
        """Query the coordinator (``config``, ``checkpoint``), retrying until ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        last_error = "no reply"
        while time.monotonic() < deadline and not self.stop_event.is_set():
            for reply in self.session.get(key, timeout=2.0):
                if reply.ok is None:
                    last_error = str(reply.err.payload.to_string()) if reply.err else "error reply"
                    continue
                try:
                    return wire.decode(reply.ok.payload.to_bytes(), run=self.run, expect=expect)
                except wire.WireError as exc:
                    last_error = str(exc)
                    self.rejected[exc.reason] += 1
            time.sleep(0.2)
        raise ServiceError(f"no {what} for run {self.run!r} from the coordinator within {timeout_s:g} s "
                           f"(last: {last_error})")

    def fetch_config(self, timeout_s: float) -> wire.Message:
        return self.query(self.keys.config, "config", timeout_s, "configuration")


def install_stop_signals(stop_event: threading.Event) -> None:
    def handler(signum, frame):
        stop_event.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
