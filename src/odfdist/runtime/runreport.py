"""The coordinator's report: the speedup side by side, the run's JSON report, and an IMU run's
attitude.  Functions of a :class:`~odfdist.runtime.coordinator.Coordinator`'s state after (or
during) a run; nothing here changes it."""

from __future__ import annotations

import os
from collections import Counter

import numpy as np

from .keys import subsystem_name
from .service import max_rss_mb, rss_mb
from .spec import check_label


def alignment_report(coord) -> dict:
    """For an IMU run that completed: the same keys as ``odfdist align``, from the contracted
    estimate and its actual covariance, with the Kalman filter on the same measurements beside it."""
    from ..imu.align import (
        context_fields,
        estimate_fields,
        kalman_on,
        nis_summary,
        run_filter,
        truth_error_fields,
    )

    prep = coord.attitude.prepared
    S2 = np.outer(coord.S, coord.S)
    n = coord.step
    fields = {"filter": "odf", "gain": coord.config.mode,
              **estimate_fields(prep, coord.contracted_at(n) * coord.S, coord.steps.final_P * S2, n)}
    x_kf, P_kf = kalman_on(prep, np.array(coord.steps.received_z[:n]))
    kalman = {"filter": "kalman", "gain": "time-varying", **estimate_fields(prep, x_kf, P_kf, n)}
    for entry in (fields, kalman):
        error = truth_error_fields(prep, entry)
        if error is not None:
            entry["truth_error_deg"] = error
    # the innovations of the filter the run equals (checked at every step), on the same measurements
    innovations = nis_summary(run_filter(prep, "odf", coord.config.mode), prep.mechanization.period_s)
    return {**fields, **context_fields(prep), "kalman": kalman,
            "innovations": {k: v for k, v in innovations.items() if k != "windows"}}


def speedup(coord) -> dict:
    """The speedup report, side by side in this run (None where not measured)."""
    g = coord.gain_phase
    are = coord.timings.are
    gain = None
    if coord.config.mode == "fixed" and "end_to_end_s" in g:
        full_s = are.wall_s if are is not None and not are.error else None
        gain = {"full_s": full_s, "full_cpu_s": are.cpu_s if are is not None else None,
                "critical_s": g["critical_s"], "end_to_end_s": g["end_to_end_s"],
                "slowest_solve_wall_s": g["solve_wall_s"],
                "speedup_critical": _ratio(full_s, g["critical_s"]),
                "speedup_end_to_end": _ratio(full_s, g["end_to_end_s"]),
                "gain_rel_diff": g["gain_rel_diff"], "design": coord.config.design,
                "central_design_s": g.get("central_design_s", 0.0),
                "subsystem_solve_cpu_s": [g["replies"][i].solve_cpu_s for i in range(1, coord.K + 1)],
                "full_error": are.error if are is not None and are.error else None,
                "suboptimality": coord.timings.suboptimality}
    latency_ms = coord.records.latency_summary()["median"]
    done = [coord.roster.done.get(subsystem_name(i), {}) for i in range(1, coord.K + 1)]
    # the critical path: each subsystem's step arithmetic timed as the centralized step is (a loop
    # after the run), like for like; the in-run CPU time (cold caches, the encoding, the puts
    # apart) beside it
    ariths = [d.get("step_arith_ms") for d in done]
    computes = [d.get("step_compute_ms") for d in done]
    measured = [c for c in ariths if isinstance(c, (int, float))]
    critical_ms = max(measured) if measured else None
    sizes = [len(states) for states in coord.config.subsystems]
    # the cost model of the step: a covariance step is cubic in the states, a fixed-gain step
    # (matrix times vector) quadratic
    power = 3 if coord.config.mode == "time-varying" else 2
    model_ratio = (coord.config.system.n_states / max(sizes)) ** power
    wall = (coord.t_end or coord.t_running) - coord.t_running
    per_step_ms = 1e3 * wall / coord.step if coord.step and coord.t_end else None
    full_ms = coord.timings.step.median_ms if coord.timings.step is not None else None
    machine = os.cpu_count() or 1
    # the best any schedule of the subsystems' own compute can do on this machine's cores
    bound_ms = max(critical_ms, sum(measured) / machine) if measured else None
    lock_step = coord.spec.window == 1
    live = coord.attitude is not None and coord.attitude.live is not None
    step = {"full_ms": full_ms, "critical_ms": critical_ms, "speedup_critical": _ratio(full_ms, critical_ms),
            "latency_ms": latency_ms, "latency_window": coord.spec.window,
            "speedup_latency": _ratio(full_ms, latency_ms) if lock_step else None,
            "latency_note": None if lock_step else
            f"with {coord.spec.window} measurements in flight the latency includes their wait in the queue; "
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
            "full_what": coord.timings.step.what if coord.timings.step is not None else None,
            "full_steps_timed": coord.timings.step.steps if coord.timings.step is not None else 0}
    cores = {"machine": os.cpu_count(),
             "centralized": coord.timings.cores,
             "distributed": {"processes": coord.K + 2, "subsystems": coord.K, "blas_threads_each": 1}}
    step.update(cpu_fields(coord, per_step_ms, full_ms, machine))
    return {"gain_synthesis": gain, "step": step, "cores": cores,
            "gain_synthesis_note": None if coord.config.mode == "fixed" else
            "no steady-state gain in time-varying mode: each subsystem runs its own Riccati recursion every "
            "step, and the step figures compare them"}

def cpu_fields(coord, wall_per_step_ms: float | None, full_ms: float | None, cores: int) -> dict:
    """Where the step's CPU went: each process's CPU time a step while it stepped (all its threads:
    its loop, Zenoh's, the callbacks'; service.SteppingCpu, reported in its final status), their sum,
    the cores' busy share over the run's wall time, and the bound on the throughput speedup those
    figures set on this machine's cores (no schedule runs a step faster than the processes' CPU spread
    over every core, nor than its busiest process), beside ``compute_bound`` (the subsystems'
    arithmetic alone).  The router and launch are not in it (benchmarks/process_cpu.py has them)."""
    figures = {"coordinator": coord.cpu.figures(), **{name: coord.roster.done.get(name, {}) for name in coord.roster.expected}}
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


def report(coord, sent: tuple[int, int, int], faults: dict[str, int]) -> dict:
    """The run's JSON report; ``sent``: this coordinator's (messages, puts, bytes)."""
    services = {**coord.roster.done}
    messages = sent[0] + sum(_count(d.get("sent_messages")) for d in services.values())
    puts = sent[1] + sum(_count(d.get("sent_puts")) for d in services.values())
    nbytes = sent[2] + sum(_count(d.get("sent_bytes")) for d in services.values())
    rejected = Counter(coord.svc.rejected)
    faults = Counter(faults)
    for d in services.values():
        for table, total in ((d.get("rejected"), rejected), (d.get("faults_injected"), faults)):
            for reason, count in (table.items() if isinstance(table, dict) else ()):
                total[str(reason)] += _count(count)
    integrity = list(coord.integrity)
    for name, d in services.items():
        seen = d.get("rejected", {}).get("conflict", 0) if isinstance(d.get("rejected"), dict) else 0
        if _count(seen):
            integrity.append(f"{name} received {_count(seen)} conflicting messages")
    subsystems = []
    for i in range(1, coord.K + 1):
        r = coord.roster.ready.get(subsystem_name(i), {})
        d = coord.roster.done.get(subsystem_name(i), {})
        subsystems.append({"index": i, "states": list(coord.config.subsystems[i - 1]), "pid": r.get("pid"),
                           "gain_time_s": d.get("gain_time_s", r.get("gain_time_s")),
                           "peers": r.get("peers"), "step_arith_ms": d.get("step_arith_ms"),
                           "step_compute_ms": d.get("step_compute_ms"), "step_put_ms": d.get("step_put_ms"),
                           "max_rss_mb": d.get("max_rss_mb", r.get("max_rss_mb")),
                           "rss_mb": d.get("rss_mb")})
    steps = coord.step
    return {
        "run_id": coord.svc.run, "scenario": coord.config.scenario, "mode": coord.config.mode,
        "design": coord.config.design,
        "rate_hz": coord.config.rate_hz, "steps": steps, "steps_planned": coord.config.steps,
        "phase": coord.phase.value, "error": coord.error, "integrity_errors": integrity,
        "final_estimate": dict(zip(coord.config.system.state_names,
                                   map(float, coord.contracted_at(coord.step) * coord.S))),
        # None where no step was completed: nothing was compared
        "max_abs_diff": coord.records.max_abs_diff if steps and coord.steps.checked else None,
        "max_rel_diff": coord.records.max_rel_diff if steps and coord.steps.checked else None,
        "latency_ms": coord.records.latency_summary(),
        # where a step's latency goes (runtime.steprecords.StepRecords.LATENCY_PARTS), each part's median
        "latency_parts_ms": coord.records.latency_parts_summary(),
        "messages": messages, "puts": puts, "bytes": nbytes,
        # puts: what the transport carried, several messages of a key in one bundle (wire.bundle)
        "messages_per_step": messages / max(steps, 1), "puts_per_step": puts / max(steps, 1),
        "bytes_per_step": nbytes / max(steps, 1),
        "rejected": dict(rejected), "nudges": coord.nudges, "recoveries": coord.roster.recoveries,
        "faults_injected": dict(faults),
        "subsystems": subsystems,
        "source_pid": coord.roster.ready.get("source", {}).get("pid"),
        "coordinator_pid": os.getpid(),
        "wall_s": (coord.t_end or coord.t_running) - coord.t_running,
        "check": {"every": check_label(coord.check_every), "steps_checked": coord.steps.checked,
                  "when": coord.check.value, "kind": coord.check.describe(coord.check_every),
                  "note": coord.steps.check_note},
        "speedup": speedup(coord),
        "memory_mb": {"coordinator": max_rss_mb(), "source": coord.roster.done.get("source", {}).get("max_rss_mb"),
                      **{s["index"]: s["max_rss_mb"] for s in subsystems}},
        "memory_now_mb": {"coordinator": rss_mb(), "source": coord.roster.done.get("source", {}).get("rss_mb"),
                          **{s["index"]: s["rss_mb"] for s in subsystems}},
        "ended_early": coord.ended_early,
        **(alignment_report(coord) if coord.attitude is not None and coord.steps.final_P is not None and not coord.error
           and (steps == coord.config.steps or coord.ended_early) else {}),
        **({"stream": stream_fields(coord)} if coord.attitude is not None and coord.attitude.live is not None else {}),
    }


def stream_fields(coord) -> dict:
    """A live run's stream: where from, its first stamp and frame, and what the source received."""
    from .source import read_stream_info

    return {**read_stream_info(coord.spec.imu.path), "spool": coord.spec.imu.path,
            "received": coord.roster.done.get("source", {}).get("stream")}


def _ratio(a, b) -> float | None:
    return float(a / b) if isinstance(a, (int, float)) and isinstance(b, (int, float)) and b > 0 else None


def _count(value) -> int:
    """A counter from another service's report: an int, else 0 (never trusted to be one)."""
    return value if type(value) is int and value >= 0 else 0
