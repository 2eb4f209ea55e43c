"""``odfdist bench``: gain-synthesis speed of the non-decomposed filter against the ODF, side by side.

For the paper's INS model and for the oscillator-chain family (:mod:`odfdist.model.chain`)
at each size n, in one run:

* ``full``: the non-decomposed filter's ARE (scaled; ``solve_filter_are`` with its automatic
  choice of Schur or sign-function method), timed both in this process with every core's BLAS
  thread and in one worker with one thread; the faster of the two is the reference;
* ``odf_sequential``: every subsystem ARE of the overlapping decomposition solved one after the
  other, plus the contraction: the faster of in one worker process and in this process (one
  BLAS thread each);
* ``odf_parallel``: one subsystem service per subsystem (``odfdist subsystem --gains-only``: the
  process and the solve a run's gain phase uses), already running (interpreter
  start-up is measured once and reported on its own), each with one BLAS thread.  *Critical
  path* = the slowest subsystem's solve, in CPU time (with more workers than cores the wall
  time of a solve includes waiting for a core); *end to end* = from publishing the subsystem
  models to holding the contracted gain here, messages and contraction included;
* the same for the ordinary (disjoint) decomposition;
* the ODF's suboptimality: trace of its actual steady-state error covariance (Lyapunov)
  over the optimal filter's, in scaled coordinates;
* time-varying mode: one covariance step (gain, Joseph update, prediction) of the full filter
  against one step of each subsystem's own recursion (in process).

Each timing is the minimum, median and maximum over ``repeats``, every timed run after
``WARMUPS`` untimed ones of the same path, the sequential and parallel ODF in alternating
rounds; ratios use medians and sit beside the cubic-cost model (n^3 against max n_i^3 for
the critical path, against sum n_i^3 for the sequential ODF).  The process settings of
:mod:`odfdist.runtime.services.tuning` apply unless ``tuned=False`` (``--untuned``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import secrets
import shutil
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..decomposition.overlapping import OverlappingDecomposition, decompose
from ..errors import InputError, OdfdistError
from ..filters.discrete import SubsystemKalman, joseph_update, kalman_gain
from ..filters.lyapunov import UnstableFilterError, fixed_gain_error_covariance
from ..filters.riccati import solve_filter_are
from ..model.chain import chain_decompositions, oscillator_chain
from ..model.discretize import discretize
from ..model.scenario import load_scenario
from ..model.system import LinearStochasticSystem
from ..runtime.transport import wire
from ..runtime.transport.service import Received
from ..runtime.transport.options import RUN_KEY_ENV
from ..runtime.services.tuning import blas_threads, heap_for_large_arrays

log = logging.getLogger("odfdist")


class BenchError(OdfdistError):
    """The bench cannot complete: a gain worker failed or did not answer."""


def stats(values: list[float]) -> dict:
    return {"min": min(values), "median": statistics.median(values), "max": max(values)}


#: untimed runs before the timed ones, for every timed path
WARMUPS = 2


def warmed(fn: Callable[[], object], warmups: int = WARMUPS) -> object:
    """``fn()`` after ``warmups`` untimed calls of it."""
    for _ in range(warmups):
        fn()
    return fn()


def timed(fn: Callable[[], object], repeats: int, warmups: int = 0,
          measured: bool = False) -> tuple[list[float], object]:
    """(seconds of each of ``repeats`` calls after ``warmups`` untimed ones, the last result).

    measured: ``fn`` returns (seconds, result) itself, e.g. a solve time reported by a worker.
    """
    times, result = [], None
    for i in range(warmups + repeats):
        t0 = time.perf_counter()
        result = fn()
        elapsed = time.perf_counter() - t0
        if measured:
            elapsed = result[0]
        if i >= warmups:
            times.append(elapsed)
    return times, result


@dataclass(frozen=True)
class SubsystemRequest:
    """The arrays of one gain request: A (n, n), W = G Q G^T (n, n), C (m, n), R (m, m)."""

    A: np.ndarray
    W: np.ndarray
    C: np.ndarray
    R: np.ndarray

    @classmethod
    def of(cls, system: LinearStochasticSystem) -> "SubsystemRequest":
        return cls(system.A, system.W, system.C, system.R)


@dataclass
class Case:
    label: str
    system: LinearStochasticSystem        # scaled
    decompositions: dict[str, OverlappingDecomposition]


def ins_case() -> Case:
    sc = load_scenario("paper")
    system = sc.system().scaled()
    return Case("ins", system, {name: decompose(system, sc.decomposition_states(name)) for name in ("odf", "ordinary")})


def chain_case(n: int, k: int) -> Case:
    system = oscillator_chain(n, kappa=1.0, r=1.0)
    decs = chain_decompositions(system, k)
    return Case(f"chain-{n}", system, {name: decompose(system, states) for name, states in decs.items()})


def problem_case(problem) -> Case:
    """A --system problem (model.general): its odf decomposition (and ordinary, if it names one)."""
    system = problem.system().scaled()
    names = [d for d in ("odf", "ordinary") if d in problem.decompositions]
    if "odf" not in names:
        raise InputError(f"--system: {problem.name!r} names no 'odf' decomposition; decompositions: "
                         f"{sorted(problem.decompositions)}")
    return Case(problem.name, system, {d: decompose(system, problem.decomposition_states(d)) for d in names})


def suboptimality(system: LinearStochasticSystem, K: np.ndarray, P_opt: np.ndarray) -> float:
    try:
        err = fixed_gain_error_covariance(system.A, K, system.C, system.W, system.R)
    except UnstableFilterError:
        return float("inf")
    return float(np.trace(err.P) / np.trace(P_opt))


def time_varying_costs(case: Case, dec: OverlappingDecomposition, repeats: int, dt_s: float = 0.1,
                       cores: int | None = None) -> dict:
    """Seconds per covariance step: the full filter against each subsystem's own recursion."""
    s = case.system
    full = discretize(s.A, s.W, s.C, s.R, dt_s)
    P = np.eye(s.n_states)

    def central_step():
        K = kalman_gain(P, full.C, full.Rd)
        return full.Phi @ joseph_update(P, K, full.C, full.Rd) @ full.Phi.T + full.Qd

    with blas_threads(cores):  # the centralized step gets all cores, as the full solve
        central, _ = timed(central_step, repeats, WARMUPS)
    subs = []
    for i, sub in enumerate(dec.subsystems):
        m = dec.subsystem_model(i)
        kal = SubsystemKalman(discretize(m.A, m.W, m.C, m.R, dt_s), np.eye(sub.n_states))

        def sub_step(kal=kal):
            kal.advance(kal.gain())

        subs.append(statistics.median(timed(sub_step, repeats, WARMUPS)[0]))
    c = statistics.median(central)
    return {"central_step_s": c, "subsystem_step_critical_s": max(subs), "subsystem_step_sequential_s": sum(subs),
            "speedup_critical": c / max(subs), "speedup_sequential": c / sum(subs)}


class WorkerPool:
    """Gain workers over Zenoh: a router and one worker process per subsystem index."""

    def __init__(self, k: int, log_dir: Path, zenoh_mode: str | None = None, tuned: bool = True) -> None:
        import zenoh

        from ..runtime.transport.keys import Keys, subsystem_name
        from ..runtime.run.launch import ONE_BLAS_THREAD, Cluster, free_port, wait_for_port
        from ..runtime.transport.service import Service
        from ..runtime.transport.zconfig import session_config

        self.k = k
        self.run = f"b{secrets.token_hex(5)}"
        self.cluster = Cluster(log_dir)
        port = free_port()
        endpoint = f"tcp/127.0.0.1:{port}"
        router = self.cluster.start("router", ["router", "--listen", endpoint])
        wait_for_port("127.0.0.1", port, 20.0, router.popen)
        self.session = zenoh.open(session_config("bench", connect=[endpoint], mode=zenoh_mode))
        key = secrets.token_bytes(32)   # the workers' messages are authenticated as in a run
        self.svc = Service("bench", self.run, self.session, key=key)
        self.keys = Keys(self.run)
        self.svc.subscribe(self.keys.gain_reply(), wire.GainReply)
        self.svc.subscribe(self.keys.status(), wire.Status)
        common = ["--run-id", self.run, "--connect", endpoint, "--log-level", "WARNING",
                  "--tuning", "on" if tuned else "off"]
        if zenoh_mode:
            common += ["--zenoh-mode", zenoh_mode]
        one_thread = {**ONE_BLAS_THREAD,
                      RUN_KEY_ENV: key.hex()}
        # tuned: worker i on CPU (i - 1) mod cores, the same number of workers on each core
        cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
        spawned = {}
        for i in range(1, k + 1):
            spawned[subsystem_name(i)] = time.perf_counter()
            pin = ["--cpu", str(cpus[(i - 1) % len(cpus)])] if tuned and cpus else []
            self.cluster.start(subsystem_name(i), ["subsystem", "--gains-only", *common, "--index", str(i), *pin],
                               env=one_thread)
        ready: dict[str, float] = {}
        deadline = time.monotonic() + 120
        while len(ready) < k:
            if time.monotonic() > deadline:
                self.close()
                raise BenchError(f"gain workers not ready within 120 s: {sorted(set(spawned) - set(ready))}")
            bad = self.cluster.failed()
            if bad is not None:
                self.close()
                raise BenchError(f"{bad.name} exited with status {bad.popen.returncode}:\n{bad.tail()}")
            item = self.svc.next_message(0.2)
            if isinstance(item, Received) and isinstance(item.message.body, wire.Status) \
                    and item.message.body.state is wire.ServiceState.READY and item.message.sender in spawned:
                ready.setdefault(item.message.sender, time.perf_counter() - spawned[item.message.sender])
        self.startup_s = list(ready.values())
        self.svc.send(self.keys.control, wire.Control(wire.Command.START), 0)
        self.job = 0

    def request(self, assignments: list[tuple[int, "SubsystemRequest | LinearStochasticSystem"]]
                ) -> tuple[float, dict[int, wire.GainReply]]:
        """Send each (worker, model) and wait for every reply: (wall s from first send to last reply, replies)."""
        self.job += 1
        t0 = time.perf_counter()
        for worker, m in assignments:
            self.svc.send(self.keys.gain_request(worker), wire.GainRequest(self.job, m.A, m.W, m.C, m.R), self.job)
        replies: dict[int, wire.GainReply] = {}
        deadline = time.monotonic() + 900
        while len(replies) < len(assignments):
            item = self.svc.next_message(max(0.0, deadline - time.monotonic()))
            if item is None:
                raise BenchError(f"no gain reply for job {self.job} from workers "
                                 f"{sorted({w for w, _ in assignments} - set(replies))}")
            if isinstance(item, Received) and isinstance(item.message.body, wire.GainReply) \
                    and item.message.body.job == self.job:
                replies[int(item.message.sender.rsplit("-", 1)[1])] = item.message.body
        wall = time.perf_counter() - t0
        errors = {i: r.error for i, r in replies.items() if r.error}
        if errors:
            raise BenchError(f"gain workers failed: {errors}")
        return wall, replies

    def solve_parallel(self, dec: OverlappingDecomposition, models: list["SubsystemRequest | LinearStochasticSystem"]
                       ) -> tuple[float, float, np.ndarray]:
        """Subsystem i's model to worker i: (end-to-end s incl. contraction, critical-path CPU s, K_E).

        The clock starts with the models in hand; from there: encoding, messages, the solves,
        the replies and the contraction.  SubsystemRequest models carry W~_i = G~_i Q G~_i^T
        formed already; LinearStochasticSystem ones form it while sending
        (benchmarks/tuning.py shows what that costs).
        """
        if len(models) != len(dec.subsystems) or len(models) > self.k:
            raise InputError(f"models: {len(models)} for {len(dec.subsystems)} subsystems and {self.k} workers")
        t0 = time.perf_counter()
        _, replies = self.request([(i + 1, m) for i, m in enumerate(models)])
        K = dec.contract_gain([replies[i + 1].K for i in range(len(models))])
        return time.perf_counter() - t0, max(r.solve_cpu_s for r in replies.values()), K

    def solve_in_one_worker(self, models: list["SubsystemRequest | LinearStochasticSystem"]
                            ) -> tuple[float, list[np.ndarray]]:
        """All models one after the other in worker 1 (one process, one BLAS thread): (sum of solve s, gains)."""
        total, gains = 0.0, []
        for m in models:
            _, replies = self.request([(1, m)])
            total += replies[1].solve_time_s
            gains.append(replies[1].K)
        return total, gains

    def close(self) -> None:
        try:
            self.svc.send(self.keys.control, wire.Control(wire.Command.STOP), 0)
        except Exception as exc:  # a session already closed: the workers are stopped by signal below
            log.debug("stop message not sent: %s", exc)
        try:
            self.session.close()
        finally:
            self.cluster.stop(grace_s=3.0)


def bench_case(case: Case, pool: WorkerPool, repeats: int, cores: int | None = None) -> dict:
    """Time one system; every timed path runs WARMUPS times untimed first.

    The first runs after the workers start were measured up to twice as slow as later ones
    (probably first-touch page faults and buffers growing), for every path alike.
    The non-decomposed solve is timed both here (``cores`` BLAS threads; None: the default)
    and in a worker (one thread); the faster is the reference, so the centralized filter gets
    its best case.  The sequential ODF is likewise the faster of: the subsystem solves one
    after the other in one worker, plus the contraction; all of it in this process.
    Everything else in this process runs with one BLAS thread (see tuning.py).
    """
    s = case.system
    solve = lambda m: solve_filter_are(m.A, m.W, m.C, m.R, check_stability=False)
    with blas_threads(cores):
        here_times, full = timed(lambda: solve(s), repeats, WARMUPS)
    worker_times = timed(lambda: pool.solve_in_one_worker([s]), repeats, WARMUPS, measured=True)[0]
    full_s = min(statistics.median(here_times), statistics.median(worker_times))
    out = {"n": s.n_states, "full_here": stats(here_times), "full_one_thread": stats(worker_times), "full_s": full_s}
    for name, dec in case.decompositions.items():
        # W~_i formed once, before any clock starts, for every path
        requests = [SubsystemRequest.of(dec.subsystem_model(i)) for i in range(len(dec.subsystems))]
        # rounds of sequential and parallel runs, so that both see the machine in the same state;
        # in each round every path runs WARMUPS times untimed first (a process idle while
        # another computed is slow again at first)
        in_worker, in_process, par = [], [], []
        for _ in range(repeats):
            in_worker.append(warmed(lambda: pool.solve_in_one_worker(requests)))
            in_process += timed(lambda: dec.contract_gain([solve(m).K for m in requests]), 1, WARMUPS)[0]
            par.append(warmed(lambda: pool.solve_parallel(dec, requests)))
        gains = in_worker[-1][1]
        contraction, K_seq = timed(lambda: dec.contract_gain(gains), repeats, WARMUPS)
        seq = [w[0] + statistics.median(contraction) for w in in_worker]
        K_par = par[-1][2]
        # each subsystem's solve timed alone, back to back in this process, as the full solve here
        warm = [statistics.median(timed(lambda m=m: solve(m), repeats, WARMUPS)[0]) for m in requests]
        sizes = [sub.n_states for sub in dec.subsystems]
        n = s.n_states
        sequential = min((stats(seq), stats(in_process)), key=lambda d: d["median"])
        out[name] = {
            "k": len(sizes), "subsystem_sizes": sizes,
            "sequential": sequential,
            "sequential_in_one_worker_plus_contraction": stats(seq),
            "sequential_in_this_process": stats(in_process),
            "contraction": stats(contraction),
            "parallel_end_to_end": stats([p[0] for p in par]),
            "parallel_critical": stats([p[1] for p in par]),
            "critical_warm_s": max(warm),
            "cubic_model_critical": n**3 / max(sizes) ** 3,
            "cubic_model_sequential": n**3 / sum(x**3 for x in sizes),
            "gain_parallel_equals_sequential": float(np.abs(K_par - K_seq).max() / max(np.abs(K_seq).max(), 1e-300)),
            "suboptimality": suboptimality(s, K_seq, full.P),
        }
    # one covariance step is cheap: many repeats, so that one slow outlier does not set the median
    out["time_varying"] = time_varying_costs(case, case.decompositions["odf"], max(repeats, 20), cores=cores)
    return out


def summarize(results: dict, cores: int) -> dict:
    ins = results["ins"]
    med = lambda d: d["median"]
    full = ins["full_s"]
    odf = ins["odf"]
    summary = {
        "ins": {
            "full_s": full,
            "full_scipy_s": results["ins_scipy_s"],
            "lean_speedup_over_scipy": results["ins_scipy_s"] / med(ins["full_here"]),
            "odf_sequential_s": med(odf["sequential"]),
            "odf_parallel_critical_s": med(odf["parallel_critical"]),
            "odf_parallel_end_to_end_s": med(odf["parallel_end_to_end"]),
            "speedup_critical": full / med(odf["parallel_critical"]),
            "speedup_end_to_end": full / med(odf["parallel_end_to_end"]),
            "full_in_worker_s": med(ins["full_one_thread"]),
            "speedup_critical_in_workers": med(ins["full_one_thread"]) / med(odf["parallel_critical"]),
            "odf_critical_warm_s": odf["critical_warm_s"],
            "speedup_critical_warm": full / odf["critical_warm_s"],
            "cubic_model": odf["cubic_model_critical"],
            "suboptimality": odf["suboptimality"],
            "ordinary_speedup_critical": full / med(ins["ordinary"]["parallel_critical"]),
        },
        "scaling": [],
        "cores": cores,
        "startup_s": results["startup_s"],
        "details": results,
    }
    for row in results["chain"]:
        odf = row["odf"]
        k = odf["k"]
        used = min(k, cores)
        full = row["full_s"]
        par = med(odf["parallel_end_to_end"])
        seq = med(odf["sequential"])
        summary["scaling"].append({
            "n": row["n"], "k": k, "full_s": full, "odf_sequential_s": seq, "odf_parallel_s": par,
            "odf_parallel_critical_s": med(odf["parallel_critical"]),
            "speedup": full / par, "speedup_critical": full / med(odf["parallel_critical"]),
            "speedup_critical_warm": full / odf["critical_warm_s"],
            "cubic_model_critical": odf["cubic_model_critical"], "cubic_model_sequential": odf["cubic_model_sequential"],
            "parallel_efficiency": seq / par / used, "cores_used": used,
            "suboptimality": odf["suboptimality"],
            "ordinary_speedup": full / med(row["ordinary"]["parallel_end_to_end"]) if "ordinary" in row else None,
            "ordinary_suboptimality": row["ordinary"]["suboptimality"] if "ordinary" in row else None,
            "time_varying_step_speedup_critical": row["time_varying"]["speedup_critical"],
            "time_varying_step_speedup_sequential": row["time_varying"]["speedup_sequential"],
        })
    return summary


def run_bench(sizes: list[int], k: int, repeats: int, progress=None, log_dir: Path | None = None,
              zenoh_mode: str | None = None, tuned: bool = True, system: str | None = None) -> dict:
    """Run every case; ``tuned=False`` leaves out the process settings of tuning.py (for comparison);
    ``system`` (--system: chain:... or a file) replaces the chain sizes by that one system."""
    import scipy.linalg

    extra = None
    if system is not None:
        from ..model.general import load_system

        extra = problem_case(load_system(system))
        sizes = []
        k = len(extra.decompositions["odf"].subsystems)
    for n in sizes:
        if n < 4 or n % 2:
            raise InputError(f"--sizes: {n} must be an even number >= 4 (the chain has 2 states per block)")
        if k > n // 2:
            raise InputError(f"--subsystems: {k} subsystems need at least {k} blocks, n = {n} has {n // 2}")
    temporary = log_dir is None   # the workers' logs: removed after a completed bench
    log_dir = log_dir or Path(tempfile.mkdtemp(prefix="odfdist-bench-"))
    cases = [ins_case()] + ([extra] if extra is not None else [chain_case(n, k) for n in sizes])
    # the INS model solves in well under a millisecond: many more repeats for stable medians
    repeats_for = lambda case: max(repeats, 500) if case.label == "ins" else repeats
    cores = os.cpu_count() or 1
    if tuned:
        heap_for_large_arrays()
    pool = WorkerPool(max(k, 2), log_dir, zenoh_mode, tuned=tuned)
    results = {"startup_s": stats(pool.startup_s), "chain": [], "tuned": tuned}
    # one BLAS thread here but for the non-decomposed solve timed here: spinning BLAS threads
    # of this process would take the cores of the workers
    limit = blas_threads(1) if tuned else contextlib.nullcontext()
    try:
        with limit:
            for done, case in enumerate(cases):
                row = bench_case(case, pool, repeats_for(case), cores if tuned else None)
                if case.label == "ins":
                    s = case.system
                    scipy_times, _ = timed(lambda: scipy.linalg.solve_continuous_are(s.A.T, s.C.T, s.W, s.R),
                                           repeats_for(case))
                    results["ins"] = row
                    results["ins_scipy_s"] = statistics.median(scipy_times)
                else:
                    results["chain"].append(row)
                if progress:
                    progress(done + 1, len(cases))
    finally:
        pool.close()
    if temporary:
        shutil.rmtree(log_dir, ignore_errors=True)
    return summarize(results, cores)


def speedup_figure(summary: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = summary["scaling"]
    n = np.array([r["n"] for r in rows], dtype=float)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.loglog(n, [r["speedup"] for r in rows], "o-", label="ODF parallel, end to end (measured)")
    ax.loglog(n, [r["speedup_critical"] for r in rows], "s--", label="ODF parallel, critical path (measured)")
    ax.loglog(n, [r["full_s"] / r["odf_sequential_s"] for r in rows], "^:", label="ODF sequential (measured)")
    ax.loglog(n, [r["cubic_model_critical"] for r in rows], "k-", lw=0.8, label="cubic model, critical path")
    ax.loglog(n, [r["cubic_model_sequential"] for r in rows], "k:", lw=0.8, label="cubic model, sequential")
    ins = summary["ins"]
    ax.loglog([10], [ins["speedup_critical"]], "r*", ms=12, label="INS model, critical path")
    ax.set_xlabel("states n")
    ax.set_ylabel("speedup over the non-decomposed ARE")
    ax.set_title(f"Gain synthesis, K = {rows[0]['k'] if rows else '-'} subsystems, {summary['cores']} cores")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
