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
from dataclasses import dataclass

import numpy as np

from ..errors import OdfdistError
from ..filters.riccati import solve_filter_are
from ..runtime import wire
from ..runtime.service import Received, Service, open_service
from ..runtime.spec import ServiceOptions
from .tuning import batch_scheduling, heap_for_large_arrays, pin_to_cpu

log = logging.getLogger("odfdist")


@dataclass(frozen=True)
class WorkerSpec:
    """index : the subsystem this worker solves (1-based); tuned : large temporaries on the C
    heap and SCHED_BATCH for the solving thread (tuning.py); cpu : run on this CPU only."""

    index: int
    tuned: bool = True
    cpu: int | None = None


def run_worker(session, options: ServiceOptions, spec: WorkerSpec, stop_event: threading.Event) -> int:
    index = spec.index
    svc = Service(f"gain-worker-{index}", options.run_id, session, stop_event, options.key)
    svc.subscribe(svc.keys.gain_request(index), wire.GainRequest)
    svc.subscribe(svc.keys.control, wire.Control)
    token = svc.declare_alive()
    last_ready = 0.0
    started = False
    while not stop_event.is_set():
        if not started and time.monotonic() - last_ready > 0.5:
            svc.send_status(wire.ServiceState.READY, {"index": index})  # until the first request or start
            last_ready = time.monotonic()
        item = svc.next_message(0.2)
        if not isinstance(item, Received):
            continue
        msg = item.message
        if isinstance(msg.body, wire.Control):
            if msg.body.command is wire.Command.STOP:
                break
            started = started or msg.body.command is wire.Command.START
            continue
        started = True
        b = msg.body
        n = b.A.shape[0] if b.A.ndim == 2 else -1
        m = b.C.shape[0] if b.C.ndim == 2 else -1
        error, K, residual, solve_s, cpu_s = "", np.zeros((0, 0)), 0.0, 0.0, 0.0
        if n < 1 or b.A.shape != (n, n) or b.W.shape != (n, n) or b.C.shape != (m, n) or b.R.shape != (m, m):
            error = f"gain_request: inconsistent shapes A {b.A.shape}, W {b.W.shape}, C {b.C.shape}, R {b.R.shape}"
            svc.rejected["shape"] += 1
        else:
            t0, c0 = time.perf_counter(), time.thread_time()
            try:
                sol = solve_filter_are(b.A, b.W, b.C, b.R, check_stability=False)
                K, residual = sol.K, sol.residual
            except (OdfdistError, np.linalg.LinAlgError) as exc:
                error = str(exc)
            # wall time, and this thread's CPU time: with more workers than cores the wall time
            # includes waiting for a core, the CPU time is what a core of its own would take
            solve_s, cpu_s = time.perf_counter() - t0, time.thread_time() - c0
        svc.send(svc.keys.gain_reply(index), wire.GainReply(b.job, K, solve_s, cpu_s, residual, error), msg.step)
    svc.send_status(wire.ServiceState.DONE, svc.counters())
    token.undeclare()
    return 0


def main(options: ServiceOptions, spec: WorkerSpec) -> int:
    if spec.tuned:
        heap_for_large_arrays()
    if spec.cpu is not None:
        pin_to_cpu(spec.cpu)  # before the session, so that its threads stay on this CPU too
    with open_service("gain-worker", options, log_name=f"gain-worker-{spec.index}") as (session, stop):
        if spec.tuned:
            batch_scheduling()  # this (solving) thread only; the session's threads exist already
        return run_worker(session, options, spec, stop)
