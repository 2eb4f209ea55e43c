"""The coordinator's report: the speedup side by side, the run's JSON report, and an IMU run's
attitude, each a function of a :class:`RunSummary`, the value the coordinator gives of its run
after (or during) it (``Coordinator.summary``)."""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass

import numpy as np

from ..transport.keys import subsystem_name
from ..transport.processstats import max_rss_mb, rss_mb
from ..run.spec import check_label


@dataclass(frozen=True)
class AlignmentInputs:
    """An IMU run's answer: the prepared log (imu.align.Prepared, its spool's for a live run), the
    contracted error-state estimate at the last step and its actual covariance (natural units), and
    every measurement received (steps, m), for the Kalman filter beside it."""

    prepared: object
    x: np.ndarray
    P: np.ndarray
    received_z: np.ndarray


@dataclass(frozen=True)
class RunSummary:
    """What the report says of a run, as the coordinator's parts hold it.

    config : the RunConfig; window : measurements in flight (1: lock-step); phase : its value;
    step : steps complete; final_x : x^ at ``step`` (natural units); records : steprecords.StepRecords
    (latencies, the largest differences from the centralized filter); checked : steps compared;
    check : coordinator.check.CheckKind; ready, done : each service's ready and final status;
    expected : the services; gain_phase : runtime.services.gainphase's figures; timings :
    coordinator.timings.CentralizedTimings; wall_s : the stepping's wall time so far; ended : the
    stepping is over; coordinator_cpu : service.SteppingCpu.figures() of the coordinator;
    alignment : an IMU run's, once it can be reported; stream_spool : a live run's spool path; began_unix_s : when the stepping began (time.time())."""

    run_id: str
    config: object
    window: int
    phase: str
    error: str | None
    integrity: tuple[str, ...]
    step: int
    final_x: np.ndarray
    records: object
    checked: int
    check: object
    check_note: str | None
    rejected: dict
    nudges: int
    recoveries: tuple[dict, ...]
    ready: dict
    done: dict
    expected: tuple[str, ...]
    gain_phase: dict
    timings: object
    wall_s: float
    began_unix_s: float
    ended: bool
    coordinator_cpu: dict
    ended_early: str | None = None
    alignment: AlignmentInputs | None = None
    stream_spool: str | None = None

    @property
    def K(self) -> int:
        return self.config.n_subsystems


def alignment_report(run: RunSummary) -> dict:
    """For an IMU run that completed: the same keys as ``odfdist align``, from the contracted
    estimate and its actual covariance, with the Kalman filter on the same measurements beside it."""
    from ...imu.align import (
        context_fields,
        estimate_fields,
        kalman_on,
        nis_summary,
        run_filter,
        truth_error_fields,
    )

    a = run.alignment
    prep, n = a.prepared, run.step
    fields = {"filter": "odf", "gain": run.config.mode, **estimate_fields(prep, a.x, a.P, n)}
    x_kf, P_kf = kalman_on(prep, a.received_z[:n])
    kalman = {"filter": "kalman", "gain": "time-varying", **estimate_fields(prep, x_kf, P_kf, n)}
    for entry in (fields, kalman):
        error = truth_error_fields(prep, entry)
        if error is not None:
            entry["truth_error_deg"] = error
    # the innovations of the filter the run equals (checked at every step), on the same measurements
    innovations = nis_summary(run_filter(prep, "odf", run.config.mode), prep.mechanization.period_s)
    return {**fields, **context_fields(prep), "kalman": kalman,
            "innovations": {k: v for k, v in innovations.items() if k != "windows"}}


def speedup(run: RunSummary) -> dict:
    """The speedup report, side by side in this run (None where not measured)."""
    g = run.gain_phase
    are = run.timings.are
    gain = None
    if run.config.mode == "fixed" and "end_to_end_s" in g:
        full_s = are.wall_s if are is not None and not are.error else None
        gain = {"full_s": full_s, "full_cpu_s": are.cpu_s if are is not None else None,
                "critical_s": g["critical_s"], "end_to_end_s": g["end_to_end_s"],
                "slowest_solve_wall_s": g["solve_wall_s"],
                "speedup_critical": _ratio(full_s, g["critical_s"]),
                "speedup_end_to_end": _ratio(full_s, g["end_to_end_s"]),
                "gain_rel_diff": g["gain_rel_diff"], "design": run.config.design,
                "central_design_s": g.get("central_design_s", 0.0),
                "subsystem_solve_cpu_s": [g["replies"][i].solve_cpu_s for i in range(1, run.K + 1)],
                "full_error": are.error if are is not None and are.error else None,
                "suboptimality": run.timings.suboptimality}
    latency_ms = run.records.latency_summary()["median"]
    done = [run.done.get(subsystem_name(i), {}) for i in range(1, run.K + 1)]
    # the critical path: each subsystem's step arithmetic timed as the centralized step is (a loop
    # after the run), like for like; the in-run CPU time (cold caches, the encoding, the puts
    # apart) beside it
    ariths = [d.get("step_arith_ms") for d in done]
    computes = [d.get("step_compute_ms") for d in done]
    measured = [c for c in ariths if isinstance(c, (int, float))]
    critical_ms = max(measured) if measured else None
    sizes = [len(states) for states in run.config.subsystems]
    # the cost model of the step: a covariance step is cubic in the states, a fixed-gain step
    # (matrix times vector) quadratic
    power = 3 if run.config.mode == "time-varying" else 2
    model_ratio = (run.config.system.n_states / max(sizes)) ** power
    per_step_ms = 1e3 * run.wall_s / run.step if run.step and run.ended else None
    full_ms = run.timings.step.median_ms if run.timings.step is not None else None
    machine = os.cpu_count() or 1
    # the best any schedule of the subsystems' own compute can do on this machine's cores
    bound_ms = max(critical_ms, sum(measured) / machine) if measured else None
    lock_step = run.window == 1
    live = run.stream_spool is not None
    step = {"full_ms": full_ms, "critical_ms": critical_ms, "speedup_critical": _ratio(full_ms, critical_ms),
            "latency_ms": latency_ms, "latency_window": run.window,
            "speedup_latency": _ratio(full_ms, latency_ms) if lock_step else None,
            "latency_note": None if lock_step else
            f"with {run.window} measurements in flight the latency includes their wait in the queue; "
            "--window 1 measures one step's own",
            "wall_per_step_ms": per_step_ms,
            "steps_per_s": 1e3 / per_step_ms if per_step_ms else None,
            "speedup_throughput": None if live else _ratio(full_ms, per_step_ms),
            "throughput_note": "paced by the live stream: its samples arrive at their own rate" if live else None,
            "compute_bound": _ratio(full_ms, bound_ms),
            "verdict": None if full_ms is None or critical_ms is None or full_ms >= critical_ms else
            f"no distribution of this system can beat its centralized step: the full filter's step "
            f"({full_ms:.3g} ms) is shorter than one subsystem's own compute ({critical_ms:.3g} ms), let alone a "
            "message between processes",
            "subsystem_arith_ms": ariths, "subsystem_compute_ms": computes,
            "subsystem_put_ms": [d.get("step_put_ms") for d in done],
            # what the cost model gives the critical path: (n / largest n_i)^power
            "cost_model": model_ratio, "cost_model_power": power,
            "full_what": run.timings.step.what if run.timings.step is not None else None,
            "full_steps_timed": run.timings.step.steps if run.timings.step is not None else 0}
    cores = {"machine": os.cpu_count(),
             "centralized": run.timings.cores,
             "distributed": {"processes": run.K + 2, "subsystems": run.K, "blas_threads_each": 1}}
    step.update(cpu_fields(run, per_step_ms, full_ms, machine))
    return {"gain_synthesis": gain, "step": step, "cores": cores,
            "gain_synthesis_note": None if run.config.mode == "fixed" else
            "no steady-state gain in time-varying mode: each subsystem runs its own Riccati recursion every "
            "step, and the step figures compare them"}

def cpu_fields(run: RunSummary, wall_per_step_ms: float | None, full_ms: float | None, cores: int) -> dict:
    """Where the step's CPU went: each process's CPU time a step while it stepped (all its threads:
    its loop, Zenoh's, the callbacks'; service.SteppingCpu, reported in its final status), their sum,
    the cores' busy share over the run's wall time, and the bound on the throughput speedup those
    figures set on this machine's cores (no schedule runs a step faster than the processes' CPU spread
    over every core, nor than its busiest process), beside ``compute_bound`` (the subsystems'
    arithmetic alone).  The router and launch are not in it (benchmarks/process_cpu.py has them)."""
    figures = {"coordinator": run.coordinator_cpu, **{name: run.done.get(name, {}) for name in run.expected}}
    per_step: dict[str, float | None] = {}
    for name, d in figures.items():
        cpu_s, steps = d.get("stepping_cpu_s"), d.get("stepping_steps")
        ok = isinstance(cpu_s, (int, float)) and cpu_s >= 0 and type(steps) is int and steps > 0
        per_step[name] = 1e3 * cpu_s / steps if ok else None
    known = [v for v in per_step.values() if v is not None]
    total = sum(known) if len(known) == len(per_step) else None
    bound_ms = max(total / cores, max(known)) if total is not None else None
    return {"process_cpu_ms": per_step, "all_processes_cpu_ms": total,
            "cpu_over_full_step": _ratio(total, full_ms),
            "cores_busy": _ratio(total, wall_per_step_ms * cores) if wall_per_step_ms else None,
            "cpu_bound": _ratio(full_ms, bound_ms)}


def report(run: RunSummary, sent: tuple[int, int, int], faults: dict[str, int]) -> dict:
    """The run's JSON report; ``sent``: this coordinator's (messages, puts, bytes)."""
    services = {**run.done}
    messages = sent[0] + sum(_count(d.get("sent_messages")) for d in services.values())
    puts = sent[1] + sum(_count(d.get("sent_puts")) for d in services.values())
    nbytes = sent[2] + sum(_count(d.get("sent_bytes")) for d in services.values())
    rejected = Counter(run.rejected)
    faults = Counter(faults)
    for d in services.values():
        for table, total in ((d.get("rejected"), rejected), (d.get("faults_injected"), faults)):
            for reason, count in (table.items() if isinstance(table, dict) else ()):
                total[str(reason)] += _count(count)
    integrity = list(run.integrity)
    for name, d in services.items():
        seen = d.get("rejected", {}).get("conflict", 0) if isinstance(d.get("rejected"), dict) else 0
        if _count(seen):
            integrity.append(f"{name} received {_count(seen)} conflicting messages")
    subsystems = []
    for i in range(1, run.K + 1):
        r = run.ready.get(subsystem_name(i), {})
        d = run.done.get(subsystem_name(i), {})
        subsystems.append({"index": i, "states": list(run.config.subsystems[i - 1]), "pid": r.get("pid"),
                           "gain_time_s": d.get("gain_time_s", r.get("gain_time_s")),
                           "peers": r.get("peers"), "step_arith_ms": d.get("step_arith_ms"),
                           "step_compute_ms": d.get("step_compute_ms"), "step_put_ms": d.get("step_put_ms"),
                           "max_rss_mb": d.get("max_rss_mb", r.get("max_rss_mb")),
                           "rss_mb": d.get("rss_mb")})
    steps = run.step
    return {
        "run_id": run.run_id, "scenario": run.config.scenario, "mode": run.config.mode,
        "design": run.config.design,
        "rate_hz": run.config.rate_hz, "steps": steps, "steps_planned": run.config.steps,
        "phase": run.phase, "error": run.error, "integrity_errors": integrity,
        "final_estimate": dict(zip(run.config.system.state_names, map(float, run.final_x))),
        # None where no step was completed: nothing was compared
        "max_abs_diff": run.records.max_abs_diff if steps and run.checked else None,
        "max_rel_diff": run.records.max_rel_diff if steps and run.checked else None,
        "latency_ms": run.records.latency_summary(),
        # where a step's latency goes (runtime.services.steprecords.StepRecords.LATENCY_PARTS), each part's median
        "latency_parts_ms": run.records.latency_parts_summary(),
        "messages": messages, "puts": puts, "bytes": nbytes,
        # puts: what the transport carried, several messages of a key in one bundle (wire.bundle)
        "messages_per_step": messages / max(steps, 1), "puts_per_step": puts / max(steps, 1),
        "bytes_per_step": nbytes / max(steps, 1),
        # each service's puts a step (the coordinator's own too): where the transport's work is made
        "puts_per_step_by_service": {"coordinator": sent[1] / max(steps, 1),
                                     **{name: _count(d.get("sent_puts")) / max(steps, 1) for name, d in services.items()}},
        "rejected": dict(rejected), "nudges": run.nudges, "recoveries": list(run.recoveries),
        "faults_injected": dict(faults),
        "subsystems": subsystems,
        "source_pid": run.ready.get("source", {}).get("pid"),
        "coordinator_pid": os.getpid(),
        "wall_s": run.wall_s,
        "stepping_began_unix_s": run.began_unix_s,   # when wall_s starts, the hosts' clock (benchmarks/process_cpu.py)
        "check": {"every": check_label(run.config.check_every), "steps_checked": run.checked,
                  "when": run.check.value, "kind": run.check.describe(run.config.check_every),
                  "note": run.check_note},
        "speedup": speedup(run),
        "memory_mb": {"coordinator": max_rss_mb(), "source": run.done.get("source", {}).get("max_rss_mb"),
                      **{s["index"]: s["max_rss_mb"] for s in subsystems}},
        "memory_now_mb": {"coordinator": rss_mb(), "source": run.done.get("source", {}).get("rss_mb"),
                          **{s["index"]: s["rss_mb"] for s in subsystems}},
        "ended_early": run.ended_early,
        **(alignment_report(run) if run.alignment is not None else {}),
        **({"stream": stream_fields(run)} if run.stream_spool is not None else {}),
    }


def stream_fields(run: RunSummary) -> dict:
    """A live run's stream: where from, its first stamp and frame, and what the source received."""
    from .source import read_stream_info

    return {**read_stream_info(run.stream_spool), "spool": run.stream_spool,
            "received": run.done.get("source", {}).get("stream")}


def _ratio(a, b) -> float | None:
    return float(a / b) if isinstance(a, (int, float)) and isinstance(b, (int, float)) and b > 0 else None


def _count(value) -> int:
    """A counter from another service's report: an int, else 0 (never trusted to be one)."""
    return value if type(value) is int and value >= 0 else 0
