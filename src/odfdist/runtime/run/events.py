"""The coordinator's event stream: what it tells the processes around it while it runs.

One JSON object a line on the coordinator's stdout (its log, where launch starts it), every one
``{"odfdist_event": KIND, "v": EVENTS_VERSION, ...fields}``; a line that is not one (a log line,
a line still being written, another version) is no event.  Readers: launch (the progress bar,
the stall watchdog, the dashboard's address), benchmarks/soak.py (the latency windows).  The
schema, one dataclass a kind (docs/design.md lists them):

* ``progress`` (:class:`ProgressEvent`), at most every 0.5 s while the run goes: ``step``
  (steps complete), ``steps`` (planned), ``phase`` (machine.Phase's value), ``waiting`` (the
  services the current step still lacks);
* ``dashboard`` (:class:`DashboardEvent`), once: ``url`` where the dashboard serves;
* ``latency`` (:class:`LatencyEvent`), every ``--latency-window`` steps: ``first``, ``last``
  (the steps it covers), ``median_ms``, ``p99_ms``, ``max_ms`` (None where none was measured).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields

EVENTS_VERSION = 1


@dataclass(frozen=True)
class ProgressEvent:
    KIND = "progress"
    step: int
    steps: int
    phase: str
    waiting: tuple[str, ...] = ()


@dataclass(frozen=True)
class DashboardEvent:
    KIND = "dashboard"
    url: str


@dataclass(frozen=True)
class LatencyEvent:
    KIND = "latency"
    first: int
    last: int
    median_ms: float | None
    p99_ms: float | None
    max_ms: float | None


Event = ProgressEvent | DashboardEvent | LatencyEvent
KINDS = {cls.KIND: cls for cls in (ProgressEvent, DashboardEvent, LatencyEvent)}


def event_line(event: Event) -> str:
    """The event as its one line (no newline)."""
    return json.dumps({"odfdist_event": event.KIND, "v": EVENTS_VERSION, **asdict(event)})   # tuples as lists


def emit(event: Event) -> None:
    """Write the event on stdout, flushed (its readers follow the log as it grows)."""
    print(event_line(event), flush=True)


def parse_event(line: str) -> Event | None:
    """The event a line holds, or None (not an event, another version, or fields that do not fit)."""
    if not line.startswith('{"odfdist_event"'):
        return None
    try:
        data = json.loads(line)
    except ValueError:
        return None
    cls = KINDS.get(data.get("odfdist_event")) if isinstance(data, dict) else None
    if cls is None or data.get("v") != EVENTS_VERSION:
        return None
    names = [f.name for f in fields(cls)]
    try:
        values = {name: data[name] for name in names if name in data}
        if cls is ProgressEvent:
            values["waiting"] = tuple(str(s) for s in values.get("waiting", ()))
            if not all(type(values.get(k)) is int for k in ("step", "steps")):
                return None
        if cls is LatencyEvent and not all(type(values.get(k)) is int for k in ("first", "last")):
            return None
        return cls(**values)
    except (TypeError, KeyError):
        return None
