"""Test-only faults: a service's outgoing messages dropped, duplicated or delayed (the fault
injection tests and benchmarks/faults.py), and a stand-in for a Zenoh session that records every
put (a service run in process: benchmarks/step_compute.py, the tests); a subsystem that hangs at a
step or epoch, alive and connected (ODFDIST_FAULT_HANG: the liveness tests)."""

from __future__ import annotations

import logging
import os
import random
import threading
from collections import Counter
from dataclasses import dataclass

from ...errors import InputError

log = logging.getLogger("odfdist")


class FaultInjector:
    """Test-only network faults on a service's outgoing messages, from the environment.

    ODFDIST_FAULT_DROP, ODFDIST_FAULT_DUPLICATE, ODFDIST_FAULT_DELAY: ``type=probability`` lists
    (``exchange=0.05,estimate=0.02``); a delayed message is sent after the next one (reordering).
    ODFDIST_FAULT_SEED seeds the draws (with the service name).  Unset: no faults.
    """

    def __init__(self, service: str) -> None:
        def parse(var: str) -> dict[str, float]:
            out = {}
            for item in filter(None, (p.strip() for p in os.environ.get(var, "").split(","))):
                kind, _, prob = item.partition("=")
                try:
                    out[kind] = float(prob)
                except ValueError:
                    raise InputError(f"{var}: {item!r} is not TYPE=PROBABILITY") from None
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


class RecordedPuts:
    """Stands for a Zenoh session where a service runs in process (benchmarks/step_compute.py, the
    tests): its publishers keep every put, ``puts`` [(key, payload)], and nothing is sent."""

    def __init__(self) -> None:
        self.puts: list[tuple[str, bytes]] = []

    def declare_publisher(self, key: str, **_) -> "_RecordingPublisher":
        return _RecordingPublisher(key, self.puts)


@dataclass(frozen=True)
class _RecordingPublisher:
    key: str
    puts: list

    def put(self, payload) -> None:
        self.puts.append((self.key, bytes(payload)))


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
