"""Crashes, lost and bad messages: the run survives and the estimate stays exact."""

import json
import os
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from odfdist.runtime.transport import wire
from odfdist.runtime.transport.keys import Keys
from odfdist.runtime.transport.zconfig import session_config

from .test_launch import processes_with

LAUNCHED: list[subprocess.Popen] = []


@pytest.fixture(autouse=True)
def stop_leftover_launches():
    """A failed test must not leave a run behind: SIGTERM makes launch stop its services."""
    yield
    while LAUNCHED:
        proc = LAUNCHED.pop()
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()


def start_launch(run_id, tmp_path, *extra, env=None):
    LAUNCHED.append(_popen(run_id, tmp_path, *extra, env=env))
    return LAUNCHED[-1]


def _popen(run_id, tmp_path, *extra, env=None):
    return subprocess.Popen([sys.executable, "-m", "odfdist", "launch", "--run-id", run_id, "--log-dir",
                             str(tmp_path / "logs"), "--json", *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, **(env or {})})


def finish(proc, timeout=120):
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err
    return json.loads(out)


def pid_of(run_id, needle, timeout=30):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for pid in processes_with(run_id):
            try:
                cmd = open(f"/proc/{pid}/cmdline", "rb").read().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if needle in cmd and " launch " not in cmd:
                return pid
        time.sleep(0.1)
    raise AssertionError(f"no process {needle!r} for run {run_id}")


@pytest.mark.parametrize("service, needle, mode", [
    ("subsystem-2", "subsystem --run-id", "fixed"),
    ("subsystem-2", "subsystem --run-id", "time-varying"),
    ("source", "source --run-id", "fixed"),
    ("coordinator", "coordinator --run-id", "time-varying"),
])
def test_kill_9_at_a_random_step_resumes_from_the_checkpoint(tmp_path, service, needle, mode):
    run_id = f"crash{service[:3]}{mode[:3]}"
    proc = start_launch(run_id, tmp_path, "--duration-s", "40", "--speed", "5", "--mode", mode, "--restart")
    target = needle + f" {run_id}" + (" --connect" if service == "source" else "")
    pid = pid_of(run_id, "--index 2" if service.startswith("subsystem") else target)
    time.sleep(1.5 + random.Random(run_id).random() * 2.5)  # a random step, some 80 to 200 steps in
    killed_at = time.time()
    os.kill(pid, signal.SIGKILL)
    report = finish(proc)
    assert report["steps"] == 400 and report["error"] is None
    assert report["max_rel_diff"] < 1e-9
    assert report["restarts"] == {service: 1}
    if service == "coordinator":
        # the restarted coordinator resumed from its state dir: the comparison covers every step
        log = (tmp_path / "logs" / "coordinator.log").read_text()
        assert "resuming run" in log and report["coordinator_pid"] != pid
        assert processes_with(run_id) == []
        return
    (recovery,) = report["recoveries"]
    assert recovery["service"] == service
    assert recovery["wall"] - killed_at < 2.0          # noticed through liveliness within 2 s
    assert 0 < recovery["step"] < 400
    assert set(report["rejected"]) <= {"duplicate", "late"}
    assert processes_with(run_id) == []


@pytest.mark.parametrize("options", [("--design", "structured"), ("--design", "weighted"),
                                     ("--mode", "time-varying", "--check", "5")])
def test_a_restarted_subsystem_rejoins_with_its_designs_gain_or_its_replayed_covariance(tmp_path, options):
    """A subsystem killed mid-run under a gain design gets that design's gain again from the
    coordinator before it rejoins; under --check N (no centralized trajectory in the coordinator) a
    time-varying one replays its own covariance recursion.  Either way the run stays exact."""
    run_id = "re" + "".join(o[2:5] for o in options if o.startswith("--")) + options[1][:3]
    proc = start_launch(run_id, tmp_path, "--duration-s", "40", "--speed", "5", "--restart", *options)
    pid = pid_of(run_id, "--index 2")
    time.sleep(2.0)
    os.kill(pid, signal.SIGKILL)
    report = finish(proc)
    assert report["steps"] == 400 and report["error"] is None and report["restarts"] == {"subsystem-2": 1}
    assert report["max_rel_diff"] < 1e-9 and report["check"]["steps_checked"] > 0
    assert processes_with(run_id) == []


def test_lost_duplicated_and_reordered_messages_leave_the_estimate_exact(tmp_path):
    faults = {"ODFDIST_FAULT_DROP": "exchange=0.02,estimate=0.02,measurement=0.02,control=0.02",
              "ODFDIST_FAULT_DUPLICATE": "exchange=0.03,measurement=0.03,estimate=0.03",
              "ODFDIST_FAULT_DELAY": "exchange=0.03", "ODFDIST_FAULT_SEED": "7"}
    report = finish(start_launch("faults", tmp_path, "--duration-s", "20", "--mode", "time-varying", env=faults))
    assert report["steps"] == 200 and report["max_rel_diff"] < 1e-9
    injected = report["faults_injected"]
    assert injected["drop"] > 0 and injected["duplicate"] > 0 and injected["delay"] > 0
    assert report["nudges"] > 0                        # lost messages were recovered by repetition
    assert report["rejected"].get("duplicate", 0) + report["rejected"].get("late", 0) > 0


KEY = bytes(range(32))   # the run's master secret, handed to the launch below, so that the malformed
#                          messages get past authentication (sealed with the links' keys launch derives
#                          from it) and each rejection reason is exercised
VALID = wire.encode(wire.Exchange(1, np.zeros(7)), run="bad1", step=3, sender="subsystem-2")


def mutations():
    """One message per rejection reason (a frame, the step's encoding, altered as a forger would)."""
    import struct

    def frame(offset, fmt, value, data=VALID):
        out = bytearray(data)
        struct.pack_into(fmt, out, offset, value)
        return bytes(out)

    return {
        "malformed": b"\x93\x01\x02",
        "version": frame(1, "<B", 99),
        "run": wire.encode(wire.Exchange(1, np.zeros(7)), run="someone-else", step=3, sender="subsystem-2"),
        "nonfinite": frame(len(VALID) - 8, "<d", float("nan")),
        "shape": wire.encode(wire.Exchange(1, np.zeros(5)), run="bad1", step=3, sender="subsystem-2"),
        "type": frame(2, "<B", 77),
        "field": frame(8, "<Q", 2**64 - 1),
    }


@settings(max_examples=10_000, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(data=st.one_of(st.binary(max_size=200),
                      st.builds(lambda cut: VALID[:cut], st.integers(0, len(VALID) - 1)),
                      st.builds(lambda i, b: VALID[:i] + bytes([b]) + VALID[i + 1:],
                                st.integers(0, len(VALID) - 1), st.integers(0, 255))))
def collect(sink, data):
    sink.append(data)


def test_ten_thousand_malformed_messages_do_not_crash_or_corrupt_a_live_run(router, tmp_path):
    import zenoh

    endpoint, _ = router
    drawn: list[bytes] = []
    collect(drawn)  # hypothesis draws the payloads first; they are then sent at full rate

    def well_formed(p):
        for expect, shapes in ((wire.Exchange, {"contribution": (7,)}),
                               (wire.Measurement, {"z": (2,)})):
            try:
                msg = wire.decode(p, run="bad1", expect=expect, shapes=shapes)
                if msg.sender in ("source", "subsystem-2"):
                    return True   # would pass the sender check too
            except wire.WireError:
                pass
        return False

    # a flipped data byte can leave a message well formed: that is a forgery under a peer's name,
    # which only authentication and access control stop (docs/reliability.md); it is not sent here
    payloads = [p for p in drawn if not well_formed(p)]
    assert len(payloads) >= 5_000 and len(drawn) >= 10_000
    payloads = (payloads * 2)[:10_000]
    proc = start_launch("bad1", tmp_path, "--router", endpoint, "--duration-s", "60", "--speed", "4",
                        env={"ODFDIST_RUN_KEY": KEY.hex()})
    pid_of("bad1", "--index 1")
    keys = Keys("bad1")
    with zenoh.open(session_config("subsystem", connect=[endpoint], mode="client")) as session:
        time.sleep(2.0)
        class Counted:  # a BLOCK publisher (nothing dropped on the way) that counts what it sent
            def __init__(self, key):
                self.pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
                self.sent = 0

            def put(self, payload):
                self.pub.put(payload)

        targets = [Counted(k) for k in (keys.exchange(1, 2), keys.measurement, keys.exchange(2, 1))]
        deadline = time.monotonic() + 20
        while not all(t.pub.matching_status.matching for t in targets):  # the subscribers are known
            assert time.monotonic() < deadline, "the run's subscribers never matched the injecting publishers"
            time.sleep(0.05)
        from odfdist.runtime.transport.linkkeys import key_rings, run_links

        rings = key_rings(KEY, "bad1", run_links(2, {1: {2}, 2: {1}}))
        senders = {keys.exchange(1, 2): "subsystem-2", keys.measurement: "source", keys.exchange(2, 1): "subsystem-1"}

        def sealed(target, payload):   # authenticated as the key's own sender, for its receivers
            key = target.pub.key_expr
            return rings[senders[str(key)]].seal(payload, keys.receivers(str(key)))

        for payload in mutations().values():
            for p in targets:
                p.put(sealed(p, payload))                  # authenticated, malformed
                p.put(payload)                             # not authenticated: "mac"
        for target in targets[:2]:  # subsystem 1's exchange key, then everyone's measurement key
            for payload in payloads:
                target.put(sealed(target, payload))
                target.sent += 1
        time.sleep(3.0)  # puts are queued: let them leave before the session closes
    report = finish(proc, timeout=180)
    assert report["steps"] == 600 and report["error"] is None
    assert report["max_rel_diff"] < 1e-9              # nothing rejected reached the estimate
    assert report.get("restarts", {}) == {}            # and no service died
    rejected = report["rejected"]
    for reason in ("mac", "malformed", "version", "run", "nonfinite", "shape", "type", "field"):
        assert rejected.get(reason, 0) > 0, (reason, rejected)
    # every malformed message was counted where it arrived: subsystem 1 for its exchange key; both
    # subsystems and the coordinator for the measurement key
    assert sum(rejected.values()) >= 10_000 + 3 * 10_000


def test_router_crash_pauses_the_run_and_it_resumes_exactly(tmp_path):
    # services as clients: all traffic through the router, so its crash cuts everyone off
    proc = start_launch("rcrash", tmp_path, "--duration-s", "40", "--speed", "5", "--restart",
                        "--zenoh-mode", "client")
    pid_of("rcrash", "subsystem --run-id rcrash")  # the run is up
    from odfdist.runtime.run.processes import child_processes
    router_pid = next((p for p, cmd in child_processes(proc.pid).items() if " router --listen " in cmd), None)
    assert router_pid is not None
    time.sleep(2.0)
    killed_at = time.time()
    os.kill(router_pid, signal.SIGKILL)
    report = finish(proc)
    assert report["steps"] == 400 and report["max_rel_diff"] < 1e-9
    assert report["restarts"] == {"router": 1}
    assert {r["service"] for r in report["recoveries"]} == {"source", "subsystem-1", "subsystem-2"}
    assert all(r["wall"] - killed_at < 2.0 for r in report["recoveries"])
