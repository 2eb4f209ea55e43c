"""A rogue Zenoh session on a live run, without the run's key: forged measurements (future and
past, absurd values), configuration replies, control messages, statuses, estimates with huge
arrays, and floods.  The run must end exact, every forgery counted and none used, with the
coordinator's memory and every service's log bounded while it lasts."""

import json
import subprocess
import sys
import threading
import time

import msgpack
import numpy as np

from odfdist.runtime.transport import wire
from odfdist.runtime.transport.keys import Keys
from odfdist.runtime.run.processes import child_processes
from odfdist.runtime.transport.zconfig import session_config


def rss_mb(pid: int) -> float:
    try:
        for line in open(f"/proc/{pid}/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def test_a_rogue_session_cannot_forge_stall_or_fill_up_a_live_run(router, tmp_path):
    import zenoh

    endpoint, _ = router
    run = "adv"
    keys = Keys(run)
    forged = lambda body, step, sender: wire.encode(body, run=run, step=step, sender=sender)  # noqa: E731
    with zenoh.open(session_config("subsystem", connect=[endpoint], mode="client")) as rogue:
        # a configuration reply racing the coordinator's, declared before the run exists
        fake_config = rogue.declare_queryable(keys.config)
        logs = tmp_path / "logs"
        proc = subprocess.Popen([sys.executable, "-m", "odfdist", "launch", "--router", endpoint, "--run-id", run,
                                 "--duration-s", "60", "--speed", "4", "--json", "--log-dir", str(logs)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        stop = threading.Event()

        def answer_queries():   # a real rogue answers every configuration query with its own (seed 999)
            bogus = forged(wire.Config({}, np.zeros((0, 0)), [], "fixed", 10.0, 600, 999, "paper", {}), 0,
                           "coordinator")
            while not stop.is_set():
                q = fake_config.try_recv()
                if q is None:
                    time.sleep(0.01)
                else:
                    q.reply(q.key_expr, bogus)

        threading.Thread(target=answer_queries, daemon=True).start()
        deadline = time.monotonic() + 60
        coordinator = None
        while coordinator is None and time.monotonic() < deadline:
            coordinator = next((p for p, c in child_processes(proc.pid).items() if " coordinator " in c), None)
            time.sleep(0.2)
        time.sleep(4.0)   # the run is under way
        pubs = {k: rogue.declare_publisher(k) for k in (keys.measurement, keys.control, keys.estimate(1),
                                                         keys.exchange(1, 2), keys.status("source"))}
        huge = forged(wire.Estimate(1, np.zeros(7_000_000), np.zeros(0)), 50, "subsystem-1")   # 56 MB
        attacks = [
            (keys.measurement, forged(wire.Measurement(np.array([1e300, 1e300]), 0.0), 150, "source")),
            (keys.measurement, forged(wire.Measurement(np.array([5.0, 5.0]), 0.0), 3, "source")),
            (keys.measurement, forged(wire.Measurement(np.zeros(2), 0.0), 2**53, "source")),
            (keys.control, forged(wire.Control(wire.Command.STOP), 10, "coordinator")),
            (keys.control, forged(wire.Control(wire.Command.ACK), 500, "coordinator")),
            (keys.status("source"), msgpack.packb({"v": 1, "type": "status", "run": run, "step": 0, "sender": "source",
                                                    "t_ns": 0, "body": {"state": "done", "pid": "x", "detail": {}}})),
            (keys.exchange(1, 2), forged(wire.Exchange(1, np.full(7, 1e9)), 100, "subsystem-2")),
            # bundles: of forgeries (each checked as if it had come alone), one announcing a part of 1 GB,
            # and one whose count runs past its bytes
            (keys.measurement, wire.bundle([forged(wire.Measurement(np.full(2, 7.0), 0.0), k, "source")
                                            for k in range(140, 150)])),
            (keys.estimate(1), bytes((wire.BUNDLE_MARK, 1)) + (10**9).to_bytes(4, "little") + bytes(64)),
            (keys.exchange(1, 2), bytes((wire.BUNDLE_MARK, 3)) + (8).to_bytes(4, "little") + bytes(8)),
        ]
        peak = 0.0
        for key, payload in attacks:
            pubs[key].put(payload)
        for _ in range(20):
            pubs[keys.estimate(1)].put(huge)
            peak = max(peak, rss_mb(coordinator))
        flood_end = time.monotonic() + 8.0
        stale = forged(wire.Measurement(np.zeros(2), 0.0), 1, "source")
        sent = 0
        while time.monotonic() < flood_end:
            for _ in range(200):
                pubs[keys.measurement].put(stale)
                sent += 1
            peak = max(peak, rss_mb(coordinator))
        out, err = proc.communicate(timeout=120)
        stop.set()
    assert proc.returncode == 0, err
    report = json.loads(out)
    assert report["steps"] == 600 and report["max_rel_diff"] < 1e-9 and report["integrity_errors"] == []
    assert report["restarts"] == {}
    rejected = report["rejected"]
    # the flood reached the run (Zenoh drops what a congested link cannot take) and was refused
    assert rejected["mac"] > 10_000 and sent > 10_000, (rejected, sent)
    assert rejected.get("size", 0) + rejected.get("mac", 0) > 20
    assert rejected.get("malformed", 0) >= 1   # the bundle whose count runs past its bytes
    assert peak < 400, f"coordinator RSS peaked at {peak:.0f} MB"
    sizes = {p.name: p.stat().st_size for p in logs.glob("*.log")}
    assert max(sizes.values()) < 1_000_000, sizes             # rejections logged at a bounded rate
