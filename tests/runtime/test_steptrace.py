"""The benchmark-only step timeline (runtime/transport/steptrace.py, benchmarks/timeline.py): nothing recorded
unless asked, bounded when asked, and on a live lock-step run (real processes, real Zenoh) a
timeline whose every message is encoded, delivered, checked and taken in that order and whose
step completes after the estimates it contracts."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from odfdist.errors import InputError
from odfdist.runtime.transport import steptrace
from odfdist.runtime.transport.steptrace import TRACE_ENV, StepTrace

ROOT = Path(__file__).resolve().parents[2]


def test_unset_records_nothing(monkeypatch):
    monkeypatch.delenv(TRACE_ENV, raising=False)
    trace = StepTrace("subsystem-1")
    trace.add("put", "odf/r/estimate/1", 1, 2)
    trace.mark("step finished", 3)
    assert trace.events is None and trace.path is None
    trace.write()   # nothing to write, nowhere


def test_a_folder_that_is_not_there_is_refused_naming_the_variable(monkeypatch, tmp_path):
    monkeypatch.setenv(TRACE_ENV, str(tmp_path / "missing"))
    with pytest.raises(InputError, match=f"{TRACE_ENV}: .*missing.* is not a folder"):
        StepTrace("coordinator")


def test_set_records_each_event_up_to_the_bound_and_writes_them(monkeypatch, tmp_path):
    monkeypatch.setenv(TRACE_ENV, str(tmp_path))
    monkeypatch.setattr(steptrace, "MAX_EVENTS", 3)
    trace = StepTrace("subsystem-1")
    trace.add("put", "odf/r/estimate/1", 1, 2)
    trace.mark("exchanges sent", 7)
    trace.mark("step finished", 7)
    trace.mark("step finished", 8)   # past the bound: dropped
    trace.write()
    written = json.loads((tmp_path / f"subsystem-1-{os.getpid()}.json").read_text())
    assert [e[:3] for e in written] == [["put", "odf/r/estimate/1", 1], ["mark", "exchanges sent", 7],
                                        ["mark", "step finished", 7]]
    assert isinstance(written[1][3], int) and written[1][3] <= written[2][3]


def test_a_lock_step_timeline_follows_every_message_in_order():
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "timeline.py"), "--duration-s", "5", "--json"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    report = json.loads(out.stdout)
    at = {r["event"]: r["median_ms"] for r in report["events"]}
    # every event in every step from the 5th to the 44th of 50 (a repeat after a nudge adds one)
    assert min(r["samples"] for r in report["events"]) >= 40
    assert at["source: put on measurement begins"] <= at["source: put on measurement returns"]
    for receiver in ("subsystem-1", "subsystem-2", "coordinator"):
        stages = [at[f"{receiver}: measurement from source {what}"] for what in
                  ("delivered (Zenoh's callback begins)", "checked and decoded", "taken by the main loop")]
        assert 0 < stages[0] <= stages[1] <= stages[2]
    for sender, peer in (("subsystem-1", "subsystem-2"), ("subsystem-2", "subsystem-1")):
        # a subsystem's step: the measurement taken, its estimate encoded and put, then the exchanges
        own = [at[f"{sender}: {what}"] for what in (
            "measurement from source taken by the main loop", "estimate for coordinator encoded", "put on estimate begins",
            "put on estimate returns", "exchanges sent", "step finished")]
        assert own == sorted(own)
        for msg, receiver in (("estimate", "coordinator"), ("exchange", peer)):
            stages = [at[f"{sender}: {msg} for {receiver} encoded"]] + [
                at[f"{receiver}: {msg} from {sender} {what}"] for what in
                ("delivered (Zenoh's callback begins)", "checked and decoded", "taken by the main loop")]
            assert stages == sorted(stages)
        assert at[f"coordinator: estimate from {sender} taken by the main loop"] <= at["coordinator: step completed"]
    assert at["coordinator: step completed"] <= at["coordinator: put on control begins"] \
        <= at["source: control from coordinator taken by the main loop"]
    parts = report["latency_parts_ms"]
    assert all(0 <= v <= report["latency_ms"]["median"] for v in parts.values())
