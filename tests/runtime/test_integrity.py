"""A run nobody can forge or outlive: authenticated messages, senders that may send what they
send, a launch that fails loudly when its own check fails, and no process left when launch dies."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from odfdist.runtime.run import launch as launch_module
from odfdist.runtime.transport import wire
from odfdist.runtime.transport.keys import sender_fits
from odfdist.runtime.run.processes import child_processes
from odfdist.runtime.run.spec import LaunchSpec, RunSpec

KEY = bytes(range(32))


def message(body, sender, step=1, key=KEY):
    return wire.decode(wire.encode(body, run="r", step=step, sender=sender, key=key), run="r", key=KEY)


def test_a_message_whose_tag_does_not_verify_is_rejected_before_it_is_read():
    good = wire.encode(wire.Measurement(np.array([1.0, 2.0]), 0.1), run="r", step=1, sender="source", key=KEY)
    assert wire.decode(good, run="r", key=KEY).body.t_s == 0.1
    forged = [wire.encode(wire.Measurement(np.array([1.0, 2.0]), 0.1), run="r", step=1, sender="source"),
              wire.encode(wire.Measurement(np.array([1.0, 2.0]), 0.1), run="r", step=1, sender="source",
                          key=bytes(32)),
              good[:-1] + bytes([good[-1] ^ 1]), good[:10], b""]
    for payload in forged:
        with pytest.raises(wire.WireError) as info:
            wire.decode(payload, run="r", key=KEY)
        assert info.value.reason == "mac"


@pytest.mark.parametrize("body, sender, key, fits", [
    (wire.Measurement(np.zeros(2), 0.0), "source", "odf/r/measurement", True),
    (wire.Measurement(np.zeros(2), 0.0), "subsystem-1", "odf/r/measurement", False),
    (wire.Control(wire.Command.STOP), "coordinator", "odf/r/control", True),
    (wire.Control(wire.Command.STOP), "source", "odf/r/control", False),
    (wire.Control(wire.Command.ACK), "subsystem-2", "odf/r/control", False),
    (wire.Exchange(1, np.zeros(2)), "subsystem-2", "odf/r/exchange/1/2", True),
    (wire.Exchange(1, np.zeros(2)), "subsystem-3", "odf/r/exchange/1/2", False),
    (wire.Exchange(2, np.zeros(2)), "subsystem-2", "odf/r/exchange/1/2", False),
    (wire.Estimate(2, np.zeros(2), np.zeros(2)), "subsystem-2", "odf/r/estimate/2", True),
    (wire.Estimate(2, np.zeros(2), np.zeros(2)), "subsystem-1", "odf/r/estimate/2", False),
    (wire.Status(wire.ServiceState.DONE, 1, {}), "source", "odf/r/status/source", True),
    (wire.Status(wire.ServiceState.DONE, 1, {}), "source", "odf/r/status/subsystem-1", False),
])
def test_only_the_service_that_may_send_a_message_can_send_it(body, sender, key, fits):
    assert sender_fits(message(body, sender), key) is fits


def test_launch_fails_loudly_when_its_own_exactness_check_fails(monkeypatch, tmp_path):
    # the contracted estimate is exact to about 1e-14; a tolerance below zero makes any run "inexact"
    monkeypatch.setattr(launch_module, "EXACT_TOL", -1.0)
    with pytest.raises(launch_module.LaunchError, match="differs from the centralized one"):
        launch_module.launch(LaunchSpec(run=RunSpec(duration_s=2.0), log_dir=str(tmp_path / "logs")))


def processes_with(text):
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit() and int(entry) != os.getpid():
            try:
                cmd = open(f"/proc/{entry}/cmdline", "rb").read().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if text in cmd and "pytest" not in cmd:
                out.append(int(entry))
    return out


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGHUP, "twice SIGINT"])
def test_when_launch_dies_every_service_it_started_ends_within_seconds(tmp_path, how):
    run_id = f"orphan{int(how) if how != 'twice SIGINT' else 0}"
    # SIGHUP's default action (a suite run under nohup would hand launch an ignored SIGHUP)
    proc = subprocess.Popen([sys.executable, "-m", "odfdist", "launch", "--duration-s", "600", "--speed", "1",
                             "--run-id", run_id, "--log-dir", str(tmp_path)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_DFL))
    deadline = time.monotonic() + 60
    while len(child_processes(proc.pid)) < 5 and time.monotonic() < deadline:
        time.sleep(0.2)
    children = child_processes(proc.pid)
    assert len(children) == 5 and any("router --listen" in c and run_id in c for c in children.values())
    time.sleep(2.0)
    if how == "twice SIGINT":   # a second Ctrl-C: no more waiting for the services to end by themselves
        os.kill(proc.pid, signal.SIGINT)
        time.sleep(0.3)
        os.kill(proc.pid, signal.SIGINT)
    else:
        os.kill(proc.pid, how)
    proc.wait(timeout=30)
    deadline = time.monotonic() + 15
    while processes_with(run_id) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert processes_with(run_id) == []


def test_a_stopped_subsystem_is_killed_and_restarted_under_restart(tmp_path):
    run_id = "stopped"
    proc = subprocess.Popen([sys.executable, "-m", "odfdist", "launch", "--duration-s", "60", "--speed", "4",
                             "--run-id", run_id, "--log-dir", str(tmp_path), "--restart", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    victim = None
    while victim is None and time.monotonic() < deadline:
        victim = next((pid for pid, cmd in child_processes(proc.pid).items() if "--index 1" in cmd), None)
        time.sleep(0.2)
    time.sleep(3.0)
    os.kill(victim, signal.SIGSTOP)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    import json

    report = json.loads(out)
    assert report["restarts"] == {"subsystem-1": 1} and report["max_rel_diff"] < 1e-9
    assert report["steps"] == 600 and report["integrity_errors"] == []


def test_a_subsystem_alive_but_making_no_progress_is_restarted_under_restart(tmp_path):
    """Hung, not crashed and not stopped: it keeps its Zenoh session and liveliness but sends nothing;
    launch sees the step stuck for half the step time-out and restarts what it waits on."""
    marker = tmp_path / "hung-once"
    proc = subprocess.Popen([sys.executable, "-m", "odfdist", "launch", "--duration-s", "40", "--speed", "4",
                             "--run-id", "hung", "--log-dir", str(tmp_path / "logs"), "--restart", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "ODFDIST_FAULT_HANG": f"60:{marker}"})
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    import json

    report = json.loads(out)
    assert marker.exists()                       # one subsystem did hang
    # the step waits on both subsystems (the healthy one waits for the hung one's exchange): they
    # are restarted one at a time, the hung one first or second
    assert 1 <= sum(report["restarts"].values()) <= 2
    assert report["max_rel_diff"] < 1e-9 and report["steps"] == 400


def test_a_query_refusal_is_acted_on_only_when_it_verifies():
    """The coordinator's refusal of a query (a subsystem index the run lacks) is tagged under the run's
    key; a refusal anyone else sends is not taken as the coordinator's."""
    from odfdist.runtime.transport.service import Service, refusal_payload

    svc = Service("subsystem-5", "r", session=None, key=KEY)
    text = "--index: 5 is not a subsystem of run 'r' (it has 2: 1 .. 2)"
    asked = "odf/r/config/5"
    assert svc._refusal(refusal_payload(text, KEY, asked), asked) == (text, True)
    assert svc._refusal(refusal_payload(text, b"x" * 32, asked), asked)[1] is False    # another key
    assert svc._refusal(refusal_payload(text, KEY, "odf/r/config/9"), asked)[1] is False  # another query's
    assert svc._refusal(text.encode(), asked)[1] is False                                # untagged
    assert Service("subsystem-5", "r", session=None)._refusal(text.encode(), asked) == (text, True)  # no key
