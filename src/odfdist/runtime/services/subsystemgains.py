"""A subsystem's gains: its own ARE solved (eq. 3-12 on its subsystem model, the run's gain
phase), the structured design's rows and the weighted design's weights applied, and the bench's
requests answered (``odfdist subsystem --gains-only``)."""

from __future__ import annotations

import threading
import time
from dataclasses import replace

import numpy as np

from ...errors import InputError, OdfdistError
from ...filters.gains import solve_or_explain
from ...filters.riccati import auto_needs_lapack, load_lapack
from ...model.system import LinearStochasticSystem
from ..transport import wire
from ..transport.service import Service


def solve_gain(model, what: str, job: int = 0) -> wire.GainReply:
    """Solve one filter ARE (eq. 3-12) of a scaled model: K with the wall and this thread's CPU time
    (with more processes than cores the wall time includes waiting for a core, the CPU time is what
    a core of its own would take); an error reply, never an exception, when it has no solution."""
    t0, c0 = time.perf_counter(), time.thread_time()
    K, residual, error, variances = np.zeros((0, 0)), 0.0, "", np.zeros(0)
    try:
        # doubling from DOUBLING_FROM_N states certifies the closed loop's stability; the coordinator's
        # own solve of the same ARE, which this gain must equal, computed its eigenvalues before the run
        sol = solve_or_explain(model, what, method="auto", check_stability=False)
        K, residual, variances = sol.K, sol.residual, np.diag(sol.P).copy()
    except (OdfdistError, np.linalg.LinAlgError) as exc:
        error = str(exc)
    return wire.GainReply(job, K, time.perf_counter() - t0, time.thread_time() - c0, residual, error, variances)


def prepare_own_gain(mode: str, n_states: int) -> None:
    """Load LAPACK before the gain phase where this subsystem's ARE needs it (fixed mode, fewer than
    DOUBLING_FROM_N states: the Schur method), so that the timed solve holds no import; a
    time-varying subsystem, or a fixed one solved by doubling, never loads scipy.linalg, 27 MB of a
    service's resident memory (docs/benchmarks.md)."""
    if mode == "fixed" and auto_needs_lapack(n_states):
        load_lapack()


def answer_gain_request(svc: Service, index: int, msg: wire.Message, sub) -> None:
    """Reply to a gain request: with empty arrays, solve this subsystem's own model (a run's gain
    phase, asked by the coordinator); with a model (the bench), solve that one.  sub : the
    service's subsystem.SubsystemService (None: the bench's, which has no subsystem of its own)."""
    b = msg.body
    n = b.A.shape[0] if b.A.ndim == 2 else -1
    m = b.C.shape[0] if b.C.ndim == 2 else -1
    if b.A.size == 0 and sub is not None and b.K.size:
        reply = sub.apply_gain(b)
    elif b.A.size == 0 and sub is not None and b.information.size:
        reply = sub.apply_weights(b)
    elif b.A.size == 0:
        if sub is None:
            reply = wire.GainReply(b.job, np.zeros((0, 0)), 0.0, 0.0, 0.0, "gain_request: no model, and this "
                                   "service serves the bench (it has no subsystem of its own)")
        else:
            reply = replace(sub.solve_own_gain(), job=b.job)
    elif n < 1 or b.A.shape != (n, n) or b.W.shape != (n, n) or b.C.shape != (m, n) or b.R.shape != (m, m):
        svc.rejected["shape"] += 1
        reply = wire.GainReply(b.job, np.zeros((0, 0)), 0.0, 0.0, 0.0, f"gain_request: inconsistent shapes A "
                               f"{b.A.shape}, W {b.W.shape}, C {b.C.shape}, R {b.R.shape}")
    else:
        try:
            model = LinearStochasticSystem(A=b.A, G=np.eye(n), Q=0.5 * (b.W + b.W.T), C=b.C, R=b.R,
                                           state_names=[f"x{i}" for i in range(n)],
                                           measurement_names=[f"z{i}" for i in range(m)],
                                           noise_names=[f"w{i}" for i in range(n)])
            reply = solve_gain(model, f"requested model (job {b.job})", b.job)
        except InputError as exc:
            reply = wire.GainReply(b.job, np.zeros((0, 0)), 0.0, 0.0, 0.0, f"gain_request: {exc}")
    svc.send(svc.keys.gain_reply(index), reply, msg.step)


def serve_gains(svc: Service, index: int, stop_event: threading.Event) -> int:
    """The bench's side of this service: solve every requested model until stopped."""
    token = svc.declare_alive()
    svc.serve_requests(lambda msg: answer_gain_request(svc, index, msg, None), {"index": index}, 0.5)
    svc.send_status(wire.ServiceState.DONE, svc.counters())
    token.undeclare()
    return 0
