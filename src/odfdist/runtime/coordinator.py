"""``odfdist coordinator``: hands out the run configuration, contracts, compares, reports.

* Serves the run configuration on ``odf/<run>/config`` (a queryable polled from the main
  loop, so no Zenoh call is made inside a callback).
* Waits for the source and every subsystem to report ready, then publishes ``start``.
* Every step: receives each subsystem's local estimate, contracts them (x^ = V x~), runs
  the centralized eq. (3-15) estimator in-process on the same measurement, records the
  difference, and acknowledges the step (the source then sends the next measurement).
* Watches liveliness: a service that disappears during the run, or a step that makes no
  progress within ``--step-timeout-s``, ends the run with an error.
* At the end publishes ``stop``, collects every service's counters and writes the report.
"""

from __future__ import annotations

import json
import logging
import os
import statistics
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..filters.distributed import CentralizedReference, plan_parts
from . import wire
from .keys import subsystem_name
from .runconfig import RunConfig
from .service import LivelinessChange, Service, ServiceError, install_stop_signals, setup_logging

log = logging.getLogger("odfdist")
NUDGE_S = 0.25   # no step completed for this long: repeat the last control message


@dataclass
class StepRecord:
    estimates: dict = field(default_factory=dict)   # index -> x^[S_i]
    z: np.ndarray | None = None
    t_measurement_ns: int | None = None


class Coordinator:
    def __init__(self, svc: Service, config: RunConfig, dashboard=None, state_dir: Path | None = None) -> None:
        self.svc = svc
        self.config = config
        self.dashboard = dashboard
        scaled = config.system.scaled()
        self.S = config.system.state_scale
        parts = plan_parts(scaled, config.subsystems, config.mode, config.rate_hz)
        self.dec = parts["decomposition"]
        self.C_scaled = scaled.C
        self.reference = CentralizedReference(parts, config.P0, track_covariance=dashboard is not None)
        self.N = config.system.measurement_scale
        self.K = config.n_subsystems
        self.step = 0   # estimates of x^_step are complete; waiting for x^_(step + 1)
        self.reference_step = 0  # the centralized estimator has produced x^_reference_step
        self.pending: dict[int, StepRecord] = {}
        self.state_dir = state_dir
        self.contracted = self._array("contracted", (config.steps + 1, config.system.n_states))
        self.centralized = self._array("centralized", (config.steps + 1, config.system.n_states))
        self.latency = self._array("latency_ms", (config.steps,))
        self.ready: dict[str, dict] = {}
        self.done: dict[str, dict] = {}
        self.alive: set[str] = set()
        self.nudges = 0
        self.recoveries: list[dict] = []
        # each subsystem's states at the last completed step (what a restarted one resumes from)
        self.checkpoints = {i: (0, np.zeros(len(config.subsystems[i - 1]))) for i in range(1, config.n_subsystems + 1)}
        self.expected = ["source"] + [subsystem_name(i) for i in range(1, self.K + 1)]

    # ---------------------------------------------------------------- messages
    def handle(self, key: str, msg: wire.Message) -> None:
        if msg.type == "status":
            state = msg.body["state"]
            entry = {"pid": msg.body["pid"], **msg.body["detail"]}
            if state == "ready":
                self.ready[msg.sender] = entry
            elif state == "done":
                self.done[msg.sender] = entry
            else:
                raise ServiceError(f"{msg.sender} reported an error: {msg.body['detail']}")
        elif msg.type == "measurement":
            k = msg.step
            if k < self.step or (k in self.pending and self.pending[k].z is not None):
                self.svc.rejected["duplicate" if k >= self.step else "late"] += 1
                return
            rec = self.pending.setdefault(k, StepRecord())
            rec.z, rec.t_measurement_ns = msg.body["z"], msg.t_ns
            self.advance_reference()
        elif msg.type == "estimate":
            k = msg.step - 1  # an estimate of x^_(k+1) completes step k
            index = msg.body["index"]
            n_i = len(self.config.subsystems[index - 1]) if 1 <= index <= self.K else -1
            if n_i < 0 or msg.sender != subsystem_name(index) or msg.body["x"].shape != (n_i,):
                self.svc.rejected["field"] += 1
                log.warning("rejected estimate from %s: index %r / shape %s do not fit", msg.sender, index,
                            msg.body["x"].shape)
                return
            if k < self.step:
                self.svc.rejected["late"] += 1
                return
            rec = self.pending.setdefault(k, StepRecord())
            if index in rec.estimates:
                self.svc.rejected["duplicate"] += 1
                return
            rec.estimates[index] = msg.body["x"]
            if self.dashboard is not None:
                latency = (msg.t_ns - rec.t_measurement_ns) / 1e6 if rec.t_measurement_ns else None
                self.dashboard.subsystem(msg.sender, step=msg.step, latency_ms=latency)

    def advance_reference(self) -> None:
        """Step the centralized estimator as far as the measurements allow, before the subsystems' estimates
        arrive, so that it is off the critical path."""
        while self.reference_step < self.config.steps:
            rec = self.pending.get(self.reference_step)
            if rec is None or rec.z is None:
                return
            self.centralized[self.reference_step + 1] = self.reference.step(rec.z / self.N)
            self.reference_step += 1

    def complete_steps(self) -> list[int]:
        """Finish every step whose measurement and K estimates are in; returns the steps done."""
        done = []
        while self.step < self.config.steps:
            rec = self.pending.get(self.step)
            if rec is None or rec.z is None or len(rec.estimates) < self.K or self.reference_step <= self.step:
                break
            k = self.step
            x = self.dec.V @ np.concatenate([rec.estimates[i] for i in range(1, self.K + 1)])
            for i in range(1, self.K + 1):
                self.checkpoints[i] = (k + 1, rec.estimates[i])
            self.contracted[k + 1] = x
            self.latency[k] = (time.time_ns() - rec.t_measurement_ns) / 1e6
            if self.dashboard is not None:
                nu = rec.z / self.N - self.C_scaled @ self.contracted[k]
                sigma = np.sqrt(np.clip(np.diag(self.reference.P), 0, None)) * self.S \
                    if self.reference_step == k + 1 else np.full(len(self.S), np.nan)
                self.dashboard.record_step(k + 1, x * self.S, sigma,
                                           float(np.abs(x - self.centralized[k + 1]).max()), nu)
            del self.pending[k]
            self.step += 1
            done.append(k)
        return done

    # ---------------------------------------------------------------- own checkpoint
    def _array(self, name: str, shape: tuple) -> np.ndarray:
        """A plain array, or with --state-dir one on disk (written as the run goes, kept across a restart)."""
        if self.state_dir is None:
            return np.zeros(shape)
        path = self.state_dir / f"{name}.npy"
        if path.exists() and (self.state_dir / "state.pkl").exists():
            arr = np.lib.format.open_memmap(path, mode="r+")
            if arr.shape == shape:
                return arr
        return np.lib.format.open_memmap(path, mode="w+", dtype=float, shape=shape)

    def persist(self) -> None:
        """Write this coordinator's state at the completed step (atomically), so that a restarted
        coordinator resumes the run where this one stopped."""
        if self.state_dir is None:
            return
        import pickle

        state = {"run": self.svc.run, "step": self.step, "reference_step": self.reference_step,
                 "reference": self.reference.state(), "checkpoints": self.checkpoints,
                 "nudges": self.nudges, "recoveries": self.recoveries, "ready": self.ready}
        tmp = self.state_dir / "state.pkl.tmp"
        tmp.write_bytes(pickle.dumps(state))
        os.replace(tmp, self.state_dir / "state.pkl")

    def resume(self) -> bool:
        """Load the state a previous coordinator of this run left; True if there was one."""
        if self.state_dir is None or not (self.state_dir / "state.pkl").exists():
            return False
        import pickle

        state = pickle.loads((self.state_dir / "state.pkl").read_bytes())
        if state["run"] != self.svc.run:
            raise ServiceError(f"--state-dir holds run {state['run']!r}, not {self.svc.run!r}")
        self.step = self.reference_step = state["step"]
        self.reference.restore(state["reference"])
        self.checkpoints = state["checkpoints"]
        self.nudges, self.recoveries, self.ready = state["nudges"], state["recoveries"], state["ready"]
        log.warning("resuming run %s at step %d from %s", self.svc.run, self.step, self.state_dir)
        return True

    def checkpoint_reply(self, key: str) -> bytes | None:
        """The checkpoint message for ``odf/<run>/checkpoint/<index>``, or None."""
        try:
            index = int(key.rsplit("/", 1)[1])
        except ValueError:
            return None
        if index not in self.checkpoints:
            return None
        step, x = self.checkpoints[index]
        P = np.zeros((0, 0))
        if self.config.mode == "time-varying":
            covs = self.reference.subsystem_covariances(step)
            if covs is None:
                return None
            P = covs[index - 1]
        return wire.encode("checkpoint", self.svc.run, step, "coordinator", {"index": index, "x": x, "P": P})

    # ---------------------------------------------------------------- report
    def report(self, wall_s: float) -> dict:
        diff = np.abs(self.contracted - self.centralized)
        scale = np.maximum(np.abs(self.centralized).max(axis=1), 1e-300)
        rel = diff.max(axis=1)[1:] / scale[1:]
        services = {**self.done}
        messages = self.svc.sent_messages + sum(d.get("sent_messages", 0) for d in services.values())
        nbytes = self.svc.sent_bytes + sum(d.get("sent_bytes", 0) for d in services.values())
        rejected = dict(self.svc.rejected)
        faults = dict(self.svc.faults.counts)
        for d in services.values():
            for reason, count in d.get("rejected", {}).items():
                rejected[reason] = rejected.get(reason, 0) + count
            for action, count in d.get("faults_injected", {}).items():
                faults[action] = faults.get(action, 0) + count
        lat = sorted(float(v) for v in self.latency[: self.step] if v > 0)
        subsystems = []
        for i in range(1, self.K + 1):
            r = self.ready.get(subsystem_name(i), {})
            subsystems.append({"index": i, "states": list(self.config.subsystems[i - 1]), "pid": r.get("pid"),
                               "gain_time_s": r.get("gain_time_s")})
        steps = self.step
        return {
            "run_id": self.svc.run, "scenario": self.config.scenario, "mode": self.config.mode,
            "rate_hz": self.config.rate_hz, "steps": steps, "steps_planned": self.config.steps,
            "max_abs_diff": float(diff.max()), "max_rel_diff": float(rel.max()) if rel.size else 0.0,
            "latency_ms": {"median": statistics.median(lat) if lat else None,
                           "p99": lat[min(len(lat) - 1, int(0.99 * len(lat)))] if lat else None},
            "messages": messages, "bytes": nbytes,
            "messages_per_step": messages / max(steps, 1), "bytes_per_step": nbytes / max(steps, 1),
            "rejected": rejected, "nudges": self.nudges, "recoveries": self.recoveries,
            "faults_injected": faults,
            "subsystems": subsystems,
            "source_pid": self.ready.get("source", {}).get("pid"),
            "coordinator_pid": os.getpid(),
            "wall_s": wall_s,
        }


def serve_queries(queryable, reply) -> None:
    """Answer every pending query of a queryable (polled from the main loop, never in a callback)."""
    while True:
        query = queryable.try_recv()
        if query is None:
            return
        payload = reply(str(query.key_expr))
        if payload is None:
            query.reply_err(b"no such checkpoint")
        else:
            query.reply(query.key_expr, payload)


def run_coordinator(session, config: RunConfig, run: str, report_path: str | None, ready_timeout_s: float,
                    step_timeout_s: float, stop_event: threading.Event, dashboard=None, hold_s: float = 0.0,
                    recover_timeout_s: float = 30.0, state_dir: Path | None = None) -> int:
    """dashboard: a DashboardState to record into; hold_s: keep watching liveliness (and the
    dashboard up) this long after the run ends; recover_timeout_s: how long a run stays paused
    after a service is lost, waiting for it to come back (0: fail at once)."""
    svc = Service("coordinator", run, session, stop_event)
    coord = Coordinator(svc, config, dashboard, state_dir)
    resumed = coord.resume()
    config_bytes = wire.encode("config", run, 0, "coordinator", config.body())
    config_queries = session.declare_queryable(svc.keys.config)
    checkpoint_queries = session.declare_queryable(svc.keys.checkpoint("*"))
    m = config.system.n_measurements
    svc.subscribe(svc.keys.status(), "status")
    svc.subscribe(svc.keys.measurement, "measurement", shapes=lambda: {"z": (m,)})
    svc.subscribe(svc.keys.estimate(), "estimate")
    svc.watch_liveliness()
    token = svc.declare_alive()
    t_start = time.perf_counter()
    error = None
    phase = "waiting"
    deadline = time.monotonic() + ready_timeout_s
    if resumed:
        # the services are running: tell them where the run stands; the source repeats the first
        # unacknowledged measurement and the subsystems re-send what this coordinator never got
        phase = "running"
        if dashboard is not None:
            dashboard.set_phase("running")
        last_progress = last_nudge = time.monotonic()
        svc.send(svc.keys.control, "control", coord.step, {"command": "start"})
    lost: dict[str, dict] = {}   # service -> {"at": monotonic time, "step": k, ...} while paused
    try:
        while not stop_event.is_set():
            serve_queries(config_queries, lambda key: config_bytes)
            serve_queries(checkpoint_queries, coord.checkpoint_reply)
            item = svc.next_message(0.02 if phase != "running" else 0.5)
            now = time.monotonic()
            if isinstance(item, LivelinessChange):
                service = item.key.rsplit("/", 1)[1]
                if dashboard is not None and service.startswith("subsystem-"):
                    dashboard.subsystem(service, alive=item.alive)
                if item.alive:
                    coord.alive.add(service)
                else:
                    coord.alive.discard(service)
                    if phase in ("running", "paused") and service in coord.expected and service not in lost:
                        notice = f"{service} is gone (liveliness lost) at step {coord.step}"
                        if recover_timeout_s <= 0:
                            raise ServiceError(notice)
                        log.warning("%s; pausing up to %g s for it to restart", notice, recover_timeout_s)
                        lost[service] = {"service": service, "at": now, "step": coord.step, "wall": time.time()}
                        phase = "paused"
                        if dashboard is not None:
                            dashboard.set_phase("paused", notice + "; waiting for it to restart")
            elif isinstance(item, tuple):
                coord.handle(*item)
            if phase == "waiting":
                if all(s in coord.ready for s in coord.expected):
                    log.info("all %d services ready; starting %d steps", len(coord.expected), config.steps)
                    phase = "running"
                    if dashboard is not None:
                        dashboard.set_phase("running")
                    t_start = time.perf_counter()
                    svc.send(svc.keys.control, "control", 0, {"command": "start"})
                    last_progress = last_nudge = time.monotonic()
                elif now > deadline:
                    missing = [s for s in coord.expected if s not in coord.ready]
                    raise ServiceError(f"not ready within {ready_timeout_s:g} s: {missing}")
                continue
            if phase == "paused":
                # alive again: a restarted service restores its checkpoint before it declares its
                # liveliness token, and a reconnected one never lost its state
                back = [s for s in lost if s in coord.alive]
                for service in back:
                    entry = lost.pop(service)
                    entry["paused_s"] = now - entry["at"]
                    entry["resumed_step"] = coord.step
                    del entry["at"]
                    coord.recoveries.append(entry)
                    log.info("%s is back after %.2f s; resuming at step %d", service, entry["paused_s"], coord.step)
                if lost:
                    overdue = [s for s, e in lost.items() if now - e["at"] > recover_timeout_s]
                    if overdue:
                        raise ServiceError(f"{overdue} did not come back within {recover_timeout_s:g} s "
                                           f"(lost at step {lost[overdue[0]]['step']})")
                    continue
                phase = "running"
                if dashboard is not None:
                    dashboard.set_phase("running")
                # restarting services wait for start; everyone repeats what the last step needs
                svc.send(svc.keys.control, "control", coord.step, {"command": "start"})
                last_progress = last_nudge = now
            completed = coord.complete_steps()
            if completed:
                coord.persist()  # before the ack: a successor never resumes behind what was acknowledged
            for k in completed:
                svc.send(svc.keys.control, "control", k, {"command": "ack"})
            coord.reference.prepare()  # while the source sends the next measurement
            if coord.step >= config.steps:
                break
            now = time.monotonic()
            if completed:
                last_progress = now
            elif now - last_progress > NUDGE_S and now - last_nudge > NUDGE_S:
                # a message was lost (or a declaration was not yet known when it was sent):
                # repeat the last control message; every service handles repeats idempotently
                coord.nudges += 1
                last_nudge = now
                if coord.step == 0:
                    svc.send(svc.keys.control, "control", 0, {"command": "start"})
                else:
                    svc.send(svc.keys.control, "control", coord.step - 1, {"command": "ack"})
            if now - last_progress > step_timeout_s:
                raise ServiceError(f"no progress for {step_timeout_s:g} s at step {coord.step}")
    except ServiceError as exc:
        error = str(exc)
        log.error("%s", error)
    wall_s = time.perf_counter() - t_start
    if dashboard is not None:
        dashboard.set_phase("failed" if error else "completed", error)
        hold_until = time.monotonic() + hold_s
        while time.monotonic() < hold_until and not stop_event.is_set():
            item = svc.next_message(0.2)
            if isinstance(item, LivelinessChange):
                service = item.key.rsplit("/", 1)[1]
                if service.startswith("subsystem-"):
                    dashboard.subsystem(service, alive=item.alive)
    svc.send(svc.keys.control, "control", coord.step, {"command": "stop"})
    # collect the services' final counters
    end = time.monotonic() + 5.0
    while time.monotonic() < end and not all(s in coord.done for s in coord.expected if s in coord.ready):
        item = svc.next_message(0.2)
        if isinstance(item, tuple) and item[1].type == "status":
            try:
                coord.handle(*item)
            except ServiceError:
                pass
    report = coord.report(wall_s)
    report["error"] = error
    text = json.dumps(report, indent=2)
    if report_path:
        Path(report_path).write_text(text)
    else:
        print(text)
    token.undeclare()
    if error:
        return 3
    log.info("done: %d steps, max rel diff %.3g, median latency %.3g ms", report["steps"], report["max_rel_diff"],
             report["latency_ms"]["median"] or float("nan"))
    return 0


def config_from_args(args) -> RunConfig:
    from ..model.scenario import load_scenario
    from ..simulation.montecarlo import check_run_arguments, prepare

    scenario = load_scenario(args.scenario)
    steps = check_run_arguments(args.duration_s, args.rate_hz, 1)
    setup = prepare(scenario, args.duration_s, args.rate_hz)
    subsystems = scenario.decomposition_states(args.decomposition)
    return RunConfig(setup.system, setup.P0, subsystems, args.mode, args.rate_hz, steps, args.seed, scenario.name)


def main(args) -> int:
    import zenoh

    from .zconfig import session_config, split_endpoints

    setup_logging("coordinator", args.log_level)
    config = config_from_args(args)
    stop = threading.Event()
    install_stop_signals(stop)
    state = server = None
    if args.dashboard is not None:
        from .dashboard import Dashboard, DashboardState, find_bench

        state = DashboardState(
            run_id=args.run_id, mode=config.mode, steps=config.steps, rate_hz=config.rate_hz,
            state_names=config.system.state_names, measurement_names=config.system.measurement_names,
            state_units=state_units(args.scenario, config.system.state_names),
            subsystems={subsystem_name(i + 1): s for i, s in enumerate(config.subsystems)},
            bench_path=find_bench(args.bench_json))
        server = Dashboard(state, args.dashboard_host, args.dashboard)
        log.info("dashboard on http://%s:%d/", args.dashboard_host, server.port)
    conf = session_config("coordinator", connect=split_endpoints(args.connect) or None, path=args.zenoh_config,
                          mode=args.zenoh_mode)
    try:
        with zenoh.open(conf) as session:
            return run_coordinator(session, config, args.run_id, args.report, args.ready_timeout_s,
                                   args.step_timeout_s, stop, state, args.dashboard_hold_s, args.recover_timeout_s,
                                   Path(args.state_dir) if args.state_dir else None)
    finally:
        if server is not None:
            server.close()


def state_units(scenario_name: str, names) -> dict[str, str]:
    """Display units of the alignment model's states, from the scenario's length unit."""
    from ..model.alignment import STATE_UNIT_KIND
    from ..model.scenario import load_scenario
    from ..model.units import LENGTH_UNIT_LABEL

    L = LENGTH_UNIT_LABEL[load_scenario(scenario_name).units]
    label = {"velocity": f"{L}/s", "angle": "rad", "accel": f"{L}/s^2", "rate": "rad/s"}
    return {s: label[STATE_UNIT_KIND[s]] for s in names if s in STATE_UNIT_KIND}
