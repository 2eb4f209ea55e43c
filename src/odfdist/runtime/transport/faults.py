"""Test-only network faults on a service's outgoing messages (drop, duplicate, delay: the fault
injection tests and benchmarks/faults.py), and a stand-in for a Zenoh session that records every
put (a service run in process: benchmarks/step_compute.py, the tests)."""

from __future__ import annotations

import os
import random
from collections import Counter
from dataclasses import dataclass

from ...errors import InputError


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
