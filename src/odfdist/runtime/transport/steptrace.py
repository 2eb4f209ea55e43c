"""Benchmark only: a timeline of what each service does in a step, from the environment.

``ODFDIST_TRACE_DIR=DIR`` makes every service record, on the host's wall clock
(``time.time_ns``, one clock for every process of a host), each message it receives (when
its sender encoded it, when Zenoh's callback began, when the message was checked and
decoded, when the main loop took it), each Zenoh put (when it began and returned) and its
own milestones (a subsystem's exchanges sent, its covariance step, its step finished; the
coordinator's step completed), at most MAX_EVENTS of them, and write them to
``DIR/<service>-<pid>.json`` when the process exits.  Unset: nothing is recorded (one test
of an attribute per event).  ``benchmarks/timeline.py`` runs a lock-step run with it and
prints where a step's latency goes, event by event.

Each event is a list: ``["delivered", type, step, sender, sent_ns, callback_ns, decoded_ns]``,
``["taken", type, step, sender, ns]``, ``["put", key, begin_ns, end_ns]``, ``["mark", what,
step, ns]``.
"""

from __future__ import annotations

import atexit
import json
import os
import time
from pathlib import Path

from ...errors import InputError

TRACE_ENV = "ODFDIST_TRACE_DIR"
MAX_EVENTS = 1_000_000      # about 100 MB of JSON at most: a trace is for a benchmark's minute, not a soak


class StepTrace:
    """One service's events (``events`` is None unless ODFDIST_TRACE_DIR is set)."""

    def __init__(self, service: str) -> None:
        folder = os.environ.get(TRACE_ENV)
        if folder and not Path(folder).is_dir():
            raise InputError(f"{TRACE_ENV}: {folder!r} is not a folder")
        self.events: list | None = [] if folder else None
        self.path = Path(folder) / f"{service}-{os.getpid()}.json" if folder else None
        if folder:
            atexit.register(self.write)

    def add(self, *event) -> None:
        if self.events is not None and len(self.events) < MAX_EVENTS:
            self.events.append(event)

    def mark(self, what: str, step: int) -> None:
        """A milestone of this service's own work at ``step``, now."""
        if self.events is not None:
            self.add("mark", what, step, time.time_ns())

    def write(self) -> None:
        if self.events is not None and self.path is not None:
            self.path.write_text(json.dumps(self.events))
