"""The centralized filter the speedup is measured against, in a process of its own.

The coordinator starts it beside the run (multiprocessing, spawn) and asks it two things at
moments when the distributed services are idle, so that neither side's timing includes
the other's load and nothing of it sits on the run's critical path:

* before the gain phase (fixed mode), ``are``: the non-decomposed filter ARE (eq. 3-12 on
  the full scaled system) solved and timed: wall and CPU seconds;
* after the run (fixed mode), ``suboptimality``: the run's contracted gain judged on the full
  system, trace of its actual steady-state error covariance (a Lyapunov equation) over the
  optimal filter's (the ARE solution), scaled coordinates;
* after the run, ``steps``: the centralized filter's step on the run's own measurements
  (the first :data:`TIMED_STEPS`), timed step by step: in time-varying mode the full Kalman
  filter (gain, Joseph update, prediction of the n x n covariance, and the state), in fixed
  mode the full steady-state estimator x <- Phi x + M K nu with the optimal gain.

It uses every core's BLAS threads (its best case); ``cores`` in its answers says how many.
"""

from __future__ import annotations

import multiprocessing
import os
import statistics
import time
from dataclasses import dataclass

import numpy as np

from ...errors import OdfdistError
from ..transport import wire

TIMED_STEPS = 200        # centralized steps timed after the run (fewer if the run was shorter)
TIMED_BUDGET_S = 20.0    # ... and no longer than this
ANSWER_TIMEOUT_S = 600.0


class CentralizedError(OdfdistError):
    """The centralized reference process did not answer."""


@dataclass(frozen=True)
class AreTiming:
    wall_s: float
    cpu_s: float
    K: np.ndarray | None     # (n, m) scaled, None when the ARE has no stabilizing solution
    error: str


@dataclass(frozen=True)
class StepTiming:
    median_ms: float
    steps: int
    what: str


def _serve(conn, system, P0, mode: str, rate_hz: float) -> None:
    """The reference process's loop: one answer per request until ``stop``."""
    from ...filters.discrete import SubsystemKalman
    from ...filters.riccati import solve_filter_are
    from ...model.discretize import discretize

    scaled = system.scaled()
    model = None
    K = P_opt = None
    while True:
        request = conn.recv()
        if request[0] == "stop":
            return
        if request[0] == "are":
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                # timed as the subsystems' solves are: without the closed loop's eigenvalues
                solution = solve_filter_are(scaled.A, scaled.W, scaled.C, scaled.R, check_stability=False)
                K, P_opt, error = solution.K, solution.P, ""
            except Exception as exc:   # reported, never fatal: the distributed run goes on
                K, error = None, f"{type(exc).__name__}: {exc}"
            conn.send(AreTiming(time.perf_counter() - t0, time.process_time() - c0, K, error))
        elif request[0] == "suboptimality":
            from ...filters.lyapunov import (
                fixed_gain_error_covariance,
            )

            try:
                if P_opt is None:
                    P_opt = solve_filter_are(scaled.A, scaled.W, scaled.C, scaled.R).P
                P = fixed_gain_error_covariance(scaled.A, request[1], scaled.C, scaled.W, scaled.R).P
                ratio = np.sqrt(np.clip(np.diag(P), 0, None) / np.clip(np.diag(P_opt), 1e-300, None))
                conn.send({"trace_ratio": float(np.trace(P) / np.trace(P_opt)), "worst_state_ratio": float(ratio.max()),
                           "worst_state": system.state_names[int(np.argmax(ratio))]})
            except Exception as exc:   # an unstable gain or a failed solve: reported, never fatal
                conn.send({"error": f"{type(exc).__name__}: {exc}"})
        elif request[0] == "steps":
            z = request[1]   # (steps, m) scaled measurements
            if model is None:
                model = discretize(scaled.A, scaled.W, scaled.C, scaled.R, 1.0 / rate_hz)
            x = np.zeros(system.n_states)
            times = []
            budget_end = time.perf_counter() + TIMED_BUDGET_S
            if mode == "time-varying":
                kalman = SubsystemKalman(model, P0.copy())
                what = f"full Kalman filter step, n = {system.n_states} (gain, Joseph update, prediction)"
                for zk in z:
                    t0 = time.perf_counter()
                    gain = kalman.gain()
                    x = model.Phi @ (x + gain @ (zk - model.C @ x))
                    kalman.advance(gain)
                    times.append(time.perf_counter() - t0)
                    if t0 > budget_end:
                        break
            else:
                if K is None:
                    K = solve_filter_are(scaled.A, scaled.W, scaled.C, scaled.R).K
                MK = model.M @ K
                what = f"full steady-state estimator step, n = {system.n_states} (x <- Phi x + M K nu)"
                for zk in z:
                    t0 = time.perf_counter()
                    x = model.Phi @ x + MK @ (zk - model.C @ x)
                    times.append(time.perf_counter() - t0)
            conn.send(StepTiming(1e3 * statistics.median(times) if times else float("nan"), len(times), what))


def _main(conn, system, P0, mode, rate_hz, cores) -> None:
    """system, P0: as wire.encode_system and wire.encode_array write them (a large sparse system's
    matrices pickled dense would be the coordinator's peak memory)."""
    from .tuning import blas_threads

    try:
        system, P0 = wire.decode_system(system), np.array(wire.decode_array("P0", P0))
        with blas_threads(cores):   # every core, whatever the services' environment says
            _serve(conn, system, P0, mode, rate_hz)
    except (EOFError, KeyboardInterrupt, BrokenPipeError):
        pass   # the coordinator is gone: nothing to answer


class CentralizedProcess:
    """The reference process and its pipe (``are()``, ``steps(z)``, ``close()``)."""

    def __init__(self, config) -> None:
        ctx = multiprocessing.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        self.process = ctx.Process(target=_main, name="odfdist-centralized", daemon=True,
                                   args=(child, wire.encode_system(config.system), wire.encode_array(config.P0),
                                         config.mode, config.rate_hz, self.cores))
        self.process.start()
        child.close()

    def _ask(self, request) -> object:
        self.conn.send(request)
        if not self.conn.poll(ANSWER_TIMEOUT_S):
            raise CentralizedError(f"the centralized reference did not answer {request[0]!r} "
                                  f"within {ANSWER_TIMEOUT_S:g} s")
        return self.conn.recv()

    def are(self) -> AreTiming:
        return self._ask(("are",))

    def suboptimality(self, K_scaled: np.ndarray) -> dict:
        return self._ask(("suboptimality", np.asarray(K_scaled, dtype=float)))

    def steps(self, z_scaled: np.ndarray) -> StepTiming:
        return self._ask(("steps", np.asarray(z_scaled, dtype=float)))

    def close(self) -> None:
        try:
            self.conn.send(("stop",))
        except (OSError, BrokenPipeError):
            pass
        self.process.join(5.0)
        if self.process.is_alive():
            self.process.kill()
