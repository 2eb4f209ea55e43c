"""``odfdist gain-worker --index I``: solves subsystem gains on request (the parallel ODF gain synthesis).

It waits on ``odf/<run>/gain/request/<I>`` for a subsystem model (scaled A~_ii, its noise
G~_i Q G~_i^T, C~_i, R~_i), solves that subsystem's ARE (eq. 3-12) and publishes K~_i with
the solve time on ``odf/<run>/gain/reply/<I>``.  The bench keeps the workers running across
systems and repeats, so interpreter start-up is measured once, on its own.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from ..filters.riccati import RiccatiError, solve_filter_are
from .service import Service, install_stop_signals, setup_logging
from .tuning import batch_scheduling, heap_for_large_arrays, pin_to_cpu

log = logging.getLogger("odfdist")


def run_worker(session, run: str, index: int, stop_event: threading.Event) -> int:
    name = f"gain-worker-{index}"
    svc = Service(name, run, session, stop_event)
    svc.subscribe(svc.keys.gain_request(index), "gain_request")
    svc.subscribe(svc.keys.control, "control")
    token = svc.declare_alive()
    last_ready = 0.0
    started = False
    while not stop_event.is_set():
        if not started and time.monotonic() - last_ready > 0.5:
            svc.send_status("ready", {"index": index})  # until the first request or start
            last_ready = time.monotonic()
        item = svc.next_message(0.2)
        if not isinstance(item, tuple):
            continue
        msg = item[1]
        if msg.type == "control":
            if msg.body["command"] == "stop":
                break
            started = started or msg.body["command"] == "start"
            continue
        started = True
        b = msg.body
        n = b["A"].shape[0] if b["A"].ndim == 2 else -1
        m = b["C"].shape[0] if b["C"].ndim == 2 else -1
        error, K, residual, solve_s, cpu_s = "", np.zeros((0, 0)), 0.0, 0.0, 0.0
        if n < 1 or b["A"].shape != (n, n) or b["W"].shape != (n, n) or b["C"].shape != (m, n) or b["R"].shape != (m, m):
            error = f"gain_request: inconsistent shapes A {b['A'].shape}, W {b['W'].shape}, C {b['C'].shape}, R {b['R'].shape}"
            svc.rejected["shape"] += 1
        else:
            t0, c0 = time.perf_counter(), time.thread_time()
            try:
                sol = solve_filter_are(b["A"], b["W"], b["C"], b["R"], check_stability=False)
                K, residual = sol.K, sol.residual
            except (RiccatiError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
                error = str(exc)
            # wall time, and this thread's CPU time: with more workers than cores the wall time
            # includes waiting for a core, the CPU time is what a core of its own would take
            solve_s, cpu_s = time.perf_counter() - t0, time.thread_time() - c0
        svc.send(svc.keys.gain_reply(index), "gain_reply", msg.step,
                 {"job": b["job"], "K": K, "solve_time_s": solve_s, "solve_cpu_s": cpu_s, "residual": residual,
                  "error": error})
    svc.send_status("done", svc.counters())
    token.undeclare()
    return 0


def main(args) -> int:
    import zenoh

    from .zconfig import session_config, split_endpoints

    setup_logging(f"gain-worker-{args.index}", args.log_level)
    if args.tuning == "on":
        heap_for_large_arrays()
    if args.cpu is not None:
        pin_to_cpu(args.cpu)  # before the session, so that its threads stay on this CPU too
    stop = threading.Event()
    install_stop_signals(stop)
    conf = session_config("subsystem", connect=split_endpoints(args.connect) or None, path=args.zenoh_config,
                          mode=args.zenoh_mode)
    with zenoh.open(conf) as session:
        if args.tuning == "on":
            batch_scheduling()  # this (solving) thread only; the session's threads exist already
        return run_worker(session, args.run_id, args.index, stop)
