"""What every odfdist service shares: its Zenoh session, an inbox, counters, logging.

Zenoh callbacks only decode and hand off: the subscriber callback unpacks and validates
the message (:func:`odfdist.runtime.transport.wire.decode`) and puts it, or the reason it was
rejected, on a ``queue.Queue``; the service's main loop does everything else, Zenoh
calls included.  :func:`open_service` opens a service's session the same way for every
service (logging, stop signals, the router reachable or a one-line error).
"""

from __future__ import annotations

import logging
import math
import os
import queue
import signal
import sys
import threading
import time
from collections import Counter
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Mapping

from ...errors import OdfdistError
from . import wire
from .keys import Keys, sender_fits
from .options import ServiceOptions
from .faults import FaultInjector
from .steptrace import StepTrace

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
class Received:
    """A message that passed :func:`wire.decode`, with the key it arrived on."""

    key: str
    message: wire.Message


@dataclass(frozen=True)
class LivelinessChange:
    """A service's liveliness token appeared (alive) or went away."""

    key: str
    alive: bool

    @property
    def service(self) -> str:
        return self.key.rsplit("/", 1)[1]


InboxItem = Received | LivelinessChange


class ServiceError(OdfdistError):
    """A service cannot go on; the message says why (exit status 1)."""


class Service:
    """Base of the services: session, inbox, publishers, counters, stop signal."""

    INBOX_MAX = 4096      # messages waiting for the main loop; beyond, new ones are dropped and counted

    def __init__(self, name: str, run: str, session, stop_event: threading.Event | None = None,
                 key=None) -> None:
        """key : this service's key ring (linkkeys.KeyRing: its own links' keys) or the run's one
        shared key (bytes); with it every message sent is sealed (a tag per receiver) and every
        message received must verify (wire's reason "mac"), and its sender must be one that may
        send it ("sender")."""
        self.name = name
        self.key = key
        self.keys = Keys(run)
        self.run = run
        self.session = session
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.sent_messages = 0   # messages sent (a bundle's each counted)
        self.sent_puts = 0       # Zenoh puts (a bundle is one)
        self.sent_bytes = 0
        self.put_cpu_s = 0.0     # this service's thread CPU time in Zenoh puts, s (the transport's share)
        self.received = Counter()
        self.rejected = Counter()
        self.stop_event = stop_event or threading.Event()
        self._publishers: dict[str, Any] = {}
        self._deferred: dict[str, list[bytes]] = {}   # key -> payloads held by send(defer=True)
        self._subscribers: list[Any] = []
        self.faults = FaultInjector(name)
        self.trace = StepTrace(name)   # benchmark only (ODFDIST_TRACE_DIR): each message's and put's times
        self._log_windows: dict[str, list] = {}

    # ------------------------------------------------------------ receiving
    def subscribe(self, key: str, expect: type | tuple[type, ...], shapes: Callable[[], Mapping] | None = None,
                  max_bytes: int | None = None) -> None:
        """Receive ``expect`` messages on ``key``.  shapes : the expected array shapes (checked),
        asked once, at the first message; max_bytes : the largest payload taken (default: what the
        shapes allow, else 64 MiB), checked before anything is unpacked.

        Zenoh's thread runs the callback: it checks the tag and the sender, decodes, and hands the
        typed message to the service's thread through a C-level queue (one wake-up of that thread
        per put; nothing else is done there).  A bundle (:func:`wire.bundle`) is split first, each
        of its messages at most ``max_bytes`` and checked as if it had come alone."""
        run, run_key, inbox, rejected, trace = self.run, self.key, self.inbox, self.rejected, self.trace
        expected: list = []     # [shapes, limit] once known
        kinds = (expect,) if isinstance(expect, type) else tuple(expect)

        def on_sample(sample) -> None:
            t_callback_ns = time.time_ns() if trace.events is not None else 0
            key_text = str(sample.key_expr)
            if inbox.qsize() > self.INBOX_MAX:
                rejected["overflow"] += 1   # recovered like a lost message (nudges, re-sends)
                return
            if not expected:
                want = shapes() if shapes else None
                expected.extend((want, max_bytes if max_bytes is not None else (
                    64 * 1024 * 1024 if want is None else 4096 + 8 * sum(math.prod(s) for s in want.values()))))
            data = sample.payload.to_bytes()
            if wire.is_bundle(data):
                try:
                    parts = wire.unbundle(data, expected[1])
                except wire.WireError as exc:
                    rejected[exc.reason] += 1
                    inbox.put(Rejected(key_text, exc.reason, str(exc)))
                    return
            else:
                parts = (data,)
            for part in parts:   # each message of a bundle checked as if it had come alone
                try:
                    msg = wire.decode(part, run=run, expect=kinds, shapes=expected[0], max_bytes=expected[1],
                                      key=run_key)
                    if run_key is not None and not sender_fits(msg, key_text):
                        raise wire.WireError("sender", f"{msg.sender!r} may not send {msg.type} on {key_text}")
                except wire.WireError as exc:
                    rejected[exc.reason] += 1  # counted here, logged by the main loop
                    inbox.put(Rejected(key_text, exc.reason, str(exc)))
                    continue
                except Exception as exc:  # never let a bad sample kill the callback thread
                    rejected["malformed"] += 1
                    inbox.put(Rejected(key_text, "malformed", f"{type(exc).__name__}: {exc}"))
                    continue
                if trace.events is not None:
                    trace.add("delivered", msg.type, msg.step, msg.sender, msg.t_ns, t_callback_ns, time.time_ns())
                inbox.put(Received(key_text, msg))

        self._subscribers.append(self.session.declare_subscriber(key, on_sample))

    def watch_liveliness(self) -> None:
        def on_token(sample) -> None:
            import zenoh

            self.inbox.put(LivelinessChange(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

        self._subscribers.append(
            self.session.liveliness().declare_subscriber(self.keys.alive_all, on_token, history=True))

    def declare_alive(self):
        return self.session.liveliness().declare_token(self.keys.alive(self.name))

    def next_message(self, timeout: float) -> InboxItem | None:
        """The next inbox item (Received or LivelinessChange), or None on timeout.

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
            if isinstance(item, Received):
                self.received[item.message.type] += 1
                if self.trace.events is not None:
                    msg = item.message
                    self.trace.add("taken", msg.type, msg.step, msg.sender, time.time_ns())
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

    def send(self, key: str, body: wire.Body, step: int, defer: bool = False) -> None:
        """Publish one message (body checked against its schema by :func:`wire.encode`).

        defer : hold it until :meth:`flush`, which puts everything held for a key as one bundle
        (:func:`wire.bundle`: one put, one delivery and one wake-up of each receiver for them all)."""
        payload = wire.encode(body, run=self.run, step=step, sender=self.name, key=self.key,
                              receivers=self.keys.receivers(key))
        put = self._hold if defer else self._put
        if self.faults.active:
            action = self.faults.plan(body.TYPE)
            if action == "drop":
                return
            if action == "delay":
                self.faults.held.append((key, payload))
                return
            held, self.faults.held = self.faults.held, []
            put(key, payload)
            if action == "duplicate":
                put(key, payload)
            for k, p in held:  # the delayed ones now arrive after a later message
                put(k, p)
            return
        put(key, payload)

    @property
    def deferred(self) -> int:
        """How many messages :meth:`send` holds for the next :meth:`flush`."""
        return sum(map(len, self._deferred.values()))

    def _hold(self, key: str, payload: bytes) -> None:
        held = self._deferred.setdefault(key, [])
        held.append(payload)
        if len(held) == wire.BUNDLE_MAX:
            self._put(key, wire.bundle(self._deferred.pop(key)), wire.BUNDLE_MAX)

    def flush(self) -> None:
        """Put what :meth:`send` held: one message as it is, several on one key as one bundle."""
        deferred, self._deferred = self._deferred, {}
        for key, payloads in deferred.items():
            self._put(key, payloads[0] if len(payloads) == 1 else wire.bundle(payloads), len(payloads))

    def _put(self, key: str, payload: bytes, messages: int = 1) -> None:
        t0 = time.thread_time()
        begin_ns = time.time_ns() if self.trace.events is not None else 0
        self.publisher(key).put(payload)
        self.put_cpu_s += time.thread_time() - t0
        if self.trace.events is not None:
            self.trace.add("put", key, begin_ns, time.time_ns())
        self.sent_messages += messages
        self.sent_puts += 1
        self.sent_bytes += len(payload)

    def serve_requests(self, answer: Callable[[wire.Message], None], ready: Mapping[str, Any],
                       ready_every_s: float) -> None:
        """Answer every message but a control with ``answer`` until a stop (or this service's stop
        event); the READY status with ``ready`` repeated every ``ready_every_s`` until the first
        request or start.  Rejected messages are counted by the inbox and go no further."""
        last_ready, started = 0.0, False
        while not self.stop_event.is_set():
            if not started and time.monotonic() - last_ready > ready_every_s:
                self.send_status(wire.ServiceState.READY, ready)
                last_ready = time.monotonic()
            item = self.next_message(0.2)
            if not isinstance(item, Received):
                continue
            msg = item.message
            if isinstance(msg.body, wire.Control):
                if msg.body.command is wire.Command.STOP:
                    return
                started = started or msg.body.command is wire.Command.START
                continue
            started = True
            answer(msg)

    def send_status(self, state: wire.ServiceState, detail: Mapping[str, Any] | None = None, step: int = 0) -> None:
        self.send(self.keys.status(self.name), wire.Status(state, os.getpid(), dict(detail or {})), step)

    def counters(self) -> dict:
        return {"sent_messages": self.sent_messages, "sent_puts": self.sent_puts, "sent_bytes": self.sent_bytes,
                "received": dict(self.received), "rejected": dict(self.rejected),
                "faults_injected": dict(self.faults.counts)}

    def query(self, key: str, expect: type, timeout_s: float, what: str, refusal_is_final: bool = False) -> wire.Message:
        """Query the coordinator (``config``, ``checkpoint``), retrying until ``timeout_s``.

        After a few seconds without a reply it logs once that the coordinator is not seen,
        so a wrong run id or router shows long before the time-out.  refusal_is_final : an error
        reply (the coordinator refused, saying why) ends the query at once with a ServiceError.
        """
        deadline = time.monotonic() + timeout_s
        warn_at = time.monotonic() + min(5.0, timeout_s / 2)
        last_error = "no reply"
        while time.monotonic() < deadline and not self.stop_event.is_set():
            if warn_at is not None and time.monotonic() > warn_at:
                log.warning("no %s from the coordinator of run %r yet (%s): is it running, with this --run-id, "
                            "on the same router?", what, self.run, last_error)
                warn_at = None
            for reply in self.session.get(key, timeout=2.0):
                if reply.ok is None:
                    text, genuine = self._refusal(reply.err.payload.to_bytes() if reply.err else b"error reply", key)
                    last_error = text if genuine else f"an error reply that does not verify ({text[:60]!r}; ignored)"
                    if refusal_is_final and genuine:
                        raise ServiceError(text)
                    continue
                try:
                    msg = wire.decode(reply.ok.payload.to_bytes(), run=self.run, expect=expect, key=self.key)
                    if self.key is not None and msg.sender != "coordinator":
                        raise wire.WireError("sender", f"a {msg.type} reply from {msg.sender!r}, not the coordinator")
                    return msg
                except wire.WireError as exc:
                    last_error = str(exc)
                    self.rejected[exc.reason] += 1
            self.stop_event.wait(0.2)
        raise ServiceError(f"no {what} for run {self.run!r} from the coordinator within {timeout_s:g} s "
                           f"(last: {last_error})")

    def _refusal(self, data: bytes, query_key: str) -> tuple[str, bool]:
        """An error reply's text, and whether it is genuine: sealed by the coordinator for this query's
        key (:func:`refusal_payload`), or any text in a run without a key."""
        if self.key is None:
            return data.decode(errors="replace"), True
        try:
            sender, body = wire.opened(data, self.key, query_key.encode() + b"\0")
        except wire.WireError:
            return data.decode(errors="replace"), False
        return bytes(body).decode(errors="replace"), sender == wire.service_id("coordinator")

    def fetch_config(self, timeout_s: float) -> wire.Message:
        return self.query(self.keys.config, wire.Config, timeout_s, "configuration")


def refusal_payload(text: str, key, query_key: str) -> bytes:
    """The coordinator's error reply to the query on ``query_key``, sealed by its key (ring or shared)
    and bound to that key expression, so that the querier acts on it only if it is genuine and its
    own (:meth:`Service._refusal`)."""
    from .keys import receivers_of

    return wire.sealed(text.encode(), "coordinator", key, receivers_of(query_key), query_key.encode() + b"\0")


def install_stop_signals(stop_event: threading.Event) -> None:
    def handler(signum, frame):
        stop_event.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


ROUTER_WAIT_S = 5.0   # a peer whose router is not connected within this long stops with an error
PARENT_ENV = "ODFDIST_PARENT_PID"   # launch's pid: a service whose launch is gone stops by itself


def watch_parent(stop: threading.Event) -> None:
    """When launch set PARENT_ENV, stop once this process's parent is no longer launch (launch was
    killed: SIGKILL, SIGHUP, a second Ctrl-C), so that no service outlives its run."""
    parent = os.environ.get(PARENT_ENV)
    if not parent or not parent.isdigit():
        return

    def watch() -> None:
        while not stop.wait(0.5):
            if os.getppid() != int(parent):
                log.warning("launch (pid %s) is gone; stopping", parent)
                stop.set()

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


@contextmanager
def open_service(service: str, options: ServiceOptions, *, log_name: str | None = None,
                 listen: list[str] | None = None) -> Iterator[tuple[Any, threading.Event]]:
    """Logging, stop signals and the Zenoh session of one service: yields (session, stop event).

    ``service`` picks the shipped Zenoh configuration (``router`` or a peer service); a
    service that connects to a router waits up to ROUTER_WAIT_S for it and otherwise stops
    with a ServiceError naming the endpoints (a peer session opens without one).
    """
    import zenoh

    from .zconfig import check_acl_run, session_config

    setup_logging(log_name or service, options.log_level)
    stop = threading.Event()
    install_stop_signals(stop)
    watch_parent(stop)
    connect = list(options.connect) if service != "router" else []
    conf = session_config(service, connect=connect or None, listen=listen, path=options.zenoh_config,
                          mode=options.zenoh_mode)
    if options.run_id:
        check_acl_run(options.zenoh_config, options.run_id)
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        raise ServiceError(f"cannot open a Zenoh session (--connect {','.join(connect) or 'from the configuration'}):"
                           f" {str(exc).split(' at /')[0]}") from None
    with session:
        if service != "router" and (connect or options.zenoh_config is None):
            deadline = time.monotonic() + ROUTER_WAIT_S
            while not list(session.info.routers_zid()):
                if time.monotonic() > deadline or stop.is_set():
                    raise ServiceError(f"no router reachable at --connect {','.join(connect) or '(configured)'} "
                                       f"within {ROUTER_WAIT_S:g} s: is the router running there?")
                time.sleep(0.05)
        yield session, stop
