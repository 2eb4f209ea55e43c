"""``odfdist coordinator``: hands out the run configuration, contracts, compares, reports.

* Serves the run configuration on ``odf/<run>/config`` (a queryable polled from the main
  loop, so no Zenoh call is made inside a callback).
* Waits for the source and every subsystem to report ready, then publishes ``start``.
* Every step: receives each subsystem's local estimate, contracts them (x^ = V x~), runs
  the centralized eq. (3-15) estimator in-process on the same measurement, records the
  difference, and acknowledges the step (the source then sends the next measurement).
* Watches liveliness: a service that disappears pauses the run until it comes back (or
  ends it after ``--recover-timeout-s``); a step that makes no progress is nudged (the last
  control message repeated) and ends the run after ``--step-timeout-s``.
* At the end publishes ``stop``, collects every service's counters and writes the report.

:class:`Coordinator` is the state machine (phases :class:`Phase`); it is driven by
``on_message``, ``on_liveliness`` and ``tick(now)`` and sends through a small transport, so
it runs under a fake service and clock in the unit tests as it does over Zenoh here.
"""

from __future__ import annotations

import enum
import json
import logging
import os
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from ..errors import InputError
from ..filters.distributed import CentralizedReference, plan_parts
from . import wire
from .keys import Keys, sender_index, subsystem_name
from .runconfig import RunConfig
from .service import (
    LivelinessChange,
    Received,
    Rejected,
    Reservoir,
    Service,
    ServiceError,
    max_rss_mb,
    open_service,
)
from .spec import RunSpec, ServiceOptions, check_label

log = logging.getLogger("odfdist")
TIMED_STEPS = 200   # measurements kept for timing the centralized filter's step after the run
EXACT_GAIN_TOL = 1e-9   # the subsystems' gains solve the same AREs as the coordinator's: equal to rounding
NUDGE_S = 0.25   # no step completed for this long: repeat the last control message
COLLECT_S = 5.0  # after stop, wait this long for the services' final counters
STATUS_MAX_BYTES = 64 * 1024   # a status holds a pid and counters
PROGRESS_S = 0.5  # a progress line on stdout this often


class Phase(enum.Enum):
    WAITING = "waiting"       # for every service's ready
    GAINS = "gains"           # fixed mode: every subsystem solving its own gain, all at once
    RUNNING = "running"
    PAUSED = "paused"         # a service is gone; waiting for it to come back
    COMPLETED = "completed"
    FAILED = "failed"


class Transport(Protocol):
    """What the coordinator needs of its service: the run's keys, sending, counters."""

    run: str
    keys: Keys
    rejected: Counter

    def send(self, key: str, body: wire.Body, step: int) -> None: ...

    def log_rejection(self, item: Rejected) -> None: ...


class NullDashboard:
    """The dashboard interface, doing nothing (a run without ``--dashboard``)."""

    active = False

    def speedup(self, report: dict) -> None:
        pass

    def set_phase(self, phase: str, error: str | None = None) -> None:
        pass

    def subsystem(self, name: str, *, alive: bool | None = None, step: int | None = None,
                  latency_ms: float | None = None) -> None:
        pass

    def record_step(self, k: int, x, sigma, diff: float, innovation) -> None:
        pass


@dataclass
class StepRecord:
    estimates: dict = field(default_factory=dict)   # index -> x^[S_i]
    gains: dict = field(default_factory=dict)       # index -> K~_i,k at a checked time-varying step
    z: np.ndarray | None = None
    t_measurement_ns: int | None = None


@dataclass
class Lost:
    """A service whose liveliness went away while the run was under way."""

    service: str
    at: float        # monotonic s
    step: int
    wall: float      # time.time() s


def check_record_size(config: RunConfig) -> None:
    """An IMU run keeps every received measurement (for the Kalman filter beside the ODF at the
    end; the log itself is in memory anyway): refuse one whose measurements would not fit in half
    the machine's memory.  Other runs keep bounded records (:class:`StepRecords`), whatever their
    length."""
    if not config.imu:
        return
    need = 8 * config.steps * config.system.n_measurements
    try:
        have = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError):
        return
    if need > have / 2:
        raise InputError(f"--imu: {config.steps} steps need {need / 2**30:.1f} GiB of measurements, more than half "
                         f"of this machine's {have / 2**30:.1f} GiB")


class StepRecords:
    """The coordinator's records of the steps, bounded whatever the run's length.

    The last ``capacity`` steps of the contracted and the centralized estimate (scaled) and of
    the measurements (what the dashboard, conflict checks and a restart need), indexed by step
    in a ring; running maxima of the contracted-minus-centralized difference; and the per-step
    latencies in a reservoir of at most LATENCY_KEEP (every one while the run is shorter).
    """

    LATENCY_KEEP = 200_000

    def __init__(self, n: int, m: int, capacity: int) -> None:
        self.capacity = capacity
        self.contracted = np.zeros((capacity, n))
        self.centralized = np.zeros((capacity, n))
        self.measured = np.zeros((capacity, m))
        self.max_abs_diff = 0.0
        self.max_rel_diff = 0.0
        self.latencies = Reservoir(self.LATENCY_KEEP)

    def row(self, k: int) -> int:
        return k % self.capacity

    def compare(self, k: int) -> None:
        """Fold step k's contracted-minus-centralized difference into the running maxima."""
        c, x = self.centralized[self.row(k)], self.contracted[self.row(k)]
        diff = float(np.abs(x - c).max())
        self.max_abs_diff = max(self.max_abs_diff, diff)
        self.max_rel_diff = max(self.max_rel_diff, diff / max(float(np.abs(c).max()), 1e-300))

    def latency(self, ms: float) -> None:
        self.latencies.add(ms)

    def latency_summary(self) -> dict:
        """{median, p99} of the sampled latencies, ms (None before any)."""
        lat = np.asarray(self.latencies.samples, dtype=float)
        lat = lat[lat > 0]
        if not lat.size:
            return {"median": None, "p99": None}
        i = min(lat.size - 1, int(0.99 * lat.size))
        return {"median": float(np.median(lat)), "p99": float(np.partition(lat, i)[i])}

    def arrays(self) -> dict[str, np.ndarray]:
        return {"rec_contracted": self.contracted, "rec_centralized": self.centralized,
                "rec_measured": self.measured, "rec_latencies": np.array(self.latencies.samples, dtype=float)}

    def restore(self, arrays: dict, meta: dict) -> None:
        self.contracted, self.centralized = arrays["rec_contracted"].copy(), arrays["rec_centralized"].copy()
        self.measured = arrays["rec_measured"].copy()
        self.latencies = Reservoir(self.LATENCY_KEEP, arrays["rec_latencies"], meta["latency_seen"])
        self.max_abs_diff, self.max_rel_diff = meta["max_abs_diff"], meta["max_rel_diff"]


class Coordinator:
    """The run's state machine: phase, steps, counters; the centralized reference beside it."""

    def __init__(self, svc: Transport, config: RunConfig, spec: RunSpec, dashboard=None,
                 state_dir: Path | None = None, prepared=None, centralized=None) -> None:
        """prepared : for an IMU run, the log prepared as the source prepares it (imu.align.Prepared):
        the attitude is reported from it and the contracted estimate; centralized : the
        centralized filter's own process (runtime.reference.CentralizedProcess) the speedup is
        measured against, or None (no speedup figures)."""
        self.svc = svc
        self.config = config
        self.spec = spec
        self.prepared = prepared
        check_record_size(config)
        self.dashboard = dashboard if dashboard is not None else NullDashboard()
        scaled = config.system.scaled()
        self.S = config.system.state_scale
        parts = plan_parts(scaled, config.subsystems, config.mode, config.rate_hz)
        self.dec = parts["decomposition"]
        self.model, self.B = parts["model"], parts["B"]
        self.design_rows: list[np.ndarray] | None = None    # the structured design's K~_i
        self.information: np.ndarray | None = None          # the weighted design's totals
        self.design_s = 0.0                                  # the central synthesis of the structured design
        self.K_fixed = self._design_gain(parts) if config.mode == "fixed" else None
        self.C_scaled = scaled.C
        self.check_every = config.check_every
        self.checked = 0
        # the centralized eq. (3-15) estimator's whole trajectory beside the run (--check every),
        # and the actual error covariance of the contracted estimate: for the 1-sigma bands and
        # the attitude's 1 sigma of an IMU run
        track = (self.dashboard.active and self.check_every == 1) or prepared is not None
        self.reference = CentralizedReference(parts, config.P0, track_covariance=track, K=self.K_fixed) \
            if self.check_every == 1 else None
        self.centralized = centralized
        self.gain_phase: dict = {}      # job, t0, replies, the figures once complete
        self.full_are = None            # reference.AreTiming
        self.full_step = None           # reference.StepTiming
        self.suboptimality: dict | None = None   # the run's gain against the optimal filter (fixed mode)
        self.timed_z: list[np.ndarray] = []   # the first measurements, for the centralized step timing
        self.final_P: np.ndarray | None = None
        self.N = config.system.measurement_scale
        self.K = config.n_subsystems
        self.step = 0   # estimates of x^_step are complete; waiting for x^_(step + 1)
        self.reference_step = 0  # the centralized estimator has produced x^_reference_step
        self.pending: dict[int, StepRecord] = {}
        self.state_dir = state_dir
        self.records = StepRecords(config.system.n_states, config.system.n_measurements, wire.STEP_WINDOW + 16)
        # an IMU run's measurements as received, for the Kalman filter beside it at the end
        self.received_z = [] if prepared is not None else None
        self.ready: dict[str, dict] = {}
        self.done: dict[str, dict] = {}
        self.alive: set[str] = set()
        self.nudges = 0
        self.recoveries: list[dict] = []
        self.lost: dict[str, Lost] = {}
        # each subsystem's states at the last completed step (what a restarted one resumes from)
        self.checkpoints = {i: (0, np.zeros(len(config.subsystems[i - 1]))) for i in range(1, config.n_subsystems + 1)}
        self.expected = ["source"] + [subsystem_name(i) for i in range(1, self.K + 1)]
        self.phase = Phase.WAITING
        self.error: str | None = None
        self.integrity: list[str] = []   # conflicting messages seen: the run cannot be trusted
        self.t_begin = self.t_running = self.t_end = 0.0
        self.last_progress = self.last_nudge = 0.0

    # ---------------------------------------------------------------- phases
    @property
    def finished(self) -> bool:
        return self.phase in (Phase.COMPLETED, Phase.FAILED)

    @property
    def wait_s(self) -> float:
        """How long the main loop may wait for the next message before calling tick again."""
        return 0.02 if self.phase in (Phase.WAITING, Phase.GAINS) else 0.1

    def _set_phase(self, phase: Phase, now: float, notice: str | None = None) -> None:
        self.phase = phase
        if phase is Phase.FAILED:
            self.error = notice
            log.error("%s", notice)
        if self.finished:
            self.t_end = now
        self.dashboard.set_phase(phase.value, notice)

    def _fail(self, now: float, why: str) -> None:
        self._set_phase(Phase.FAILED, now, why)

    def _send_control(self, command: wire.Command, step: int) -> None:
        self.svc.send(self.svc.keys.control, wire.Control(command), step)

    def begin(self, now: float, resumed: bool = False) -> None:
        """Start waiting for the services; a resumed coordinator tells them where the run stands
        (the source repeats the first unacknowledged measurement, the subsystems re-send what
        this coordinator never got)."""
        self.t_begin = self.t_running = now
        if resumed:
            self._start_running(now)

    def _start_running(self, now: float) -> None:
        self._set_phase(Phase.RUNNING, now)
        self.last_progress = self.last_nudge = now
        self._send_control(wire.Command.START, self.step)

    # ---------------------------------------------------------------- inputs
    def on_message(self, item: Received, now: float) -> None:
        msg = item.message
        body = msg.body
        if isinstance(body, wire.Status):
            entry = {"pid": body.pid, **body.detail}
            (self.ready if body.state is wire.ServiceState.READY else self.done)[msg.sender] = entry
            index = sender_index(msg.sender)
            if body.state is wire.ServiceState.READY and entry.get("gain_pending") and 1 <= index <= self.K \
                    and self.config.design != "paper" and self.phase in (Phase.RUNNING, Phase.PAUSED):
                # a restarted subsystem: its design's gain again (it waits for it before joining)
                self.svc.send(self.svc.keys.gain_request(index),
                              self._design_request(index, 2 if self.config.design == "weighted" else 1), 0)
        elif isinstance(body, wire.Measurement):
            k = msg.step
            if k >= self.config.steps or k > self.step + wire.STEP_WINDOW:
                self.svc.rejected["step" if k >= self.config.steps else "window"] += 1
                return
            rec = self.pending.get(k)
            recent = self.step - self.records.capacity < k < self.step
            known = rec.z if rec is not None and rec.z is not None else (
                self.records.measured[self.records.row(k)] if recent else None)
            if known is not None:
                self._conflict(now, not np.array_equal(known, body.z), f"two different measurements for step {k}")
                self.svc.rejected["duplicate" if k >= self.step else "late"] += 1
                return
            rec = self.pending.setdefault(k, StepRecord())
            rec.z, rec.t_measurement_ns = body.z, msg.t_ns
            self.advance_reference()
        elif isinstance(body, wire.Estimate):
            self._on_estimate(msg, body, now)
        elif isinstance(body, wire.GainReply):
            self._on_gain_reply(msg, body, now)

    def _conflict(self, now: float, differs: bool, what: str) -> None:
        """A repeat that differs from what arrived first: a forgery racing the genuine message, or a
        service gone wrong.  The run fails at once; the report lists every conflict."""
        if not differs:
            return
        self.svc.rejected["conflict"] += 1
        self.integrity.append(what)
        if not self.finished:
            self._fail(now, f"integrity error: {what}")

    def _on_estimate(self, msg: wire.Message, body: wire.Estimate, now: float) -> None:
        k = msg.step - 1  # an estimate of x^_(k+1) completes step k
        index = body.index
        n_i = len(self.config.subsystems[index - 1]) if 1 <= index <= self.K else -1
        if n_i < 0 or sender_index(msg.sender) != index or body.x.shape != (n_i,):
            self.svc.rejected["field"] += 1
            self.svc.log_rejection(Rejected(msg.sender, "field", f"estimate index {index!r} / shape "
                                                                 f"{body.x.shape} do not fit"))
            return
        if k < self.step:
            self.svc.rejected["late"] += 1
            return
        if k >= self.config.steps or k > self.step + wire.STEP_WINDOW:
            self.svc.rejected["step" if k >= self.config.steps else "window"] += 1
            return
        rec = self.pending.setdefault(k, StepRecord())
        if index in rec.estimates:
            self._conflict(now, not np.array_equal(rec.estimates[index], body.x),
                           f"two different estimates from {msg.sender} for step {k}")
            self.svc.rejected["duplicate"] += 1
            return
        rec.estimates[index] = body.x
        if body.gain.size:
            rec.gains[index] = body.gain
        latency = (msg.t_ns - rec.t_measurement_ns) / 1e6 if rec.t_measurement_ns else None
        self.dashboard.subsystem(msg.sender, step=msg.step, latency_ms=latency)

    # ---------------------------------------------------------------- gain phase
    def _design_gain(self, parts: dict) -> np.ndarray:
        """The run's contracted steady-state gain (scaled), by its design, from this coordinator's
        own solves of the subsystem AREs: what the subsystems' gains must equal."""
        from ..filters.structured import (
            information_totals,
            structured_optimal_gain,
            subsystem_rows,
            subsystem_weights,
        )

        gains = [parts["gains"][i] for i in range(self.config.n_subsystems)]
        paper = self.dec.contract_gain(gains)
        if self.config.design == "weighted":
            variances = [parts["variances"][i] for i in range(self.config.n_subsystems)]
            self.information = information_totals(self.dec, variances)
            weights = [subsystem_weights(self.dec, i, v, self.information) for i, v in enumerate(variances)]
            return self.dec.contract_gain(gains, weights)
        if self.config.design == "structured":
            t0 = time.perf_counter()
            result = structured_optimal_gain(self.dec.system, self.dec, paper)
            self.design_rows = subsystem_rows(self.dec, result.K)
            self.design_s = time.perf_counter() - t0
            log.info("structured gain: tr P %.6g -> %.6g in %d iterations (%.3g s)", result.start_cost, result.cost,
                     result.iterations, self.design_s)
            return result.K
        return paper

    def _design_request(self, index: int, job: int) -> wire.GainRequest:
        """What subsystem ``index`` is asked: solve its own gain (job 1), apply its structured rows,
        or (weighted, job 2) compute its overlap weights from the complete holders' information."""
        empty = (np.zeros((0, 0)),) * 4
        if self.config.design == "structured":
            return wire.GainRequest(job, *empty, K=self.design_rows[index - 1])
        if self.config.design == "weighted" and job == 2:
            return wire.GainRequest(job, *empty, information=self.information)
        return wire.GainRequest(job, *empty)

    def _begin_gains(self, now: float) -> None:
        """Every service is ready: time the centralized ARE in its own process (the services idle),
        then ask every subsystem for its own gain at once (eq. 3-12 on its subsystem model)."""
        if self.centralized is not None and self.full_are is None:
            self.full_are = self.centralized.are()
            self.dashboard.speedup(self.speedup())
        self.gain_phase = {"job": 1, "t0": time.perf_counter(), "replies": {}}
        self._set_phase(Phase.GAINS, now)
        self.last_progress = now
        for i in range(1, self.K + 1):
            self.svc.send(self.svc.keys.gain_request(i), self._design_request(i, 1), 0)

    def _on_gain_reply(self, msg: wire.Message, body: wire.GainReply, now: float) -> None:
        index = sender_index(msg.sender)
        g = self.gain_phase
        if self.phase is not Phase.GAINS or body.job != g.get("job") or not 1 <= index <= self.K \
                or index in g["replies"]:
            self.svc.rejected["late" if self.phase is not Phase.GAINS else "duplicate"] += 1
            return
        if body.error:
            self._fail(now, f"{msg.sender}: {body.error}")
            return
        sub = self.dec.subsystems[index - 1]
        if self.config.design == "weighted" and g["job"] == 2 and body.variances.shape != (sub.n_states,):
            self._fail(now, f"{msg.sender}: overlap weights of shape {body.variances.shape}, expected ({sub.n_states},)")
            return
        if body.K.shape != (sub.n_states, len(sub.measurement_idx)):
            self._fail(now, f"{msg.sender}: gain of shape {body.K.shape}, expected "
                            f"({sub.n_states}, {len(sub.measurement_idx)})")
            return
        g["replies"][index] = body
        if len(g["replies"]) < self.K:
            return
        if self.config.design == "weighted" and g["job"] == 1:   # now the overlap weights, in the subsystems
            g.update(solves=g["replies"], job=2, replies={})
            for i in range(1, self.K + 1):
                self.svc.send(self.svc.keys.gain_request(i), self._design_request(i, 2), 0)
            return
        solves = g.get("solves", g["replies"])
        weights = [g["replies"][i].variances for i in range(1, self.K + 1)] \
            if self.config.design == "weighted" else None
        K_E = self.dec.contract_gain([g["replies"][i].K for i in range(1, self.K + 1)], weights)
        # contraction included, and a structured design's central synthesis before the requests went out
        g["end_to_end_s"] = time.perf_counter() - g["t0"] + self.design_s
        g["critical_s"] = max(r.solve_cpu_s for r in solves.values()) + self.design_s
        g["solve_wall_s"] = max(r.solve_time_s for r in solves.values())
        g["central_design_s"] = self.design_s
        # the subsystems' gains against this coordinator's own solve of the same subsystem AREs
        g["gain_rel_diff"] = float(np.abs(K_E - self.K_fixed).max() / max(np.abs(self.K_fixed).max(), 1e-300))
        if g["gain_rel_diff"] > EXACT_GAIN_TOL:
            self._fail(now, f"the subsystems' contracted gain differs from the coordinator's by "
                            f"{g['gain_rel_diff']:.3g} (relative)")
            return
        log.info("gain phase: %d subsystem gains in %.4g s end to end (slowest solve %.4g s CPU)",
                 self.K, g["end_to_end_s"], g["critical_s"])
        self.dashboard.speedup(self.speedup())
        self.t_running = now   # the run's wall time starts with its first step, after the gain phase
        self._start_running(now)

    def on_liveliness(self, change: LivelinessChange, now: float) -> None:
        service = change.service
        if service.startswith("subsystem-"):
            self.dashboard.subsystem(service, alive=change.alive)
        if change.alive:
            self.alive.add(service)
            return
        self.alive.discard(service)
        if self.phase in (Phase.RUNNING, Phase.PAUSED) and service in self.expected and service not in self.lost:
            notice = f"{service} is gone (liveliness lost) at step {self.step}"
            if self.spec.recover_timeout_s <= 0:
                self._fail(now, notice)
                return
            log.warning("%s; pausing up to %g s for it to restart", notice, self.spec.recover_timeout_s)
            self.lost[service] = Lost(service, now, self.step, time.time())
            self._set_phase(Phase.PAUSED, now, notice + "; waiting for it to restart")

    # ---------------------------------------------------------------- time
    def tick(self, now: float) -> list[int]:
        """Advance whatever the messages and the clock allow; returns the steps completed."""
        if self.phase is Phase.WAITING:
            if all(s in self.ready for s in self.expected):
                log.info("all %d services ready; starting %d steps", len(self.expected), self.config.steps)
                self.t_running = now
                if self.config.mode == "fixed" and any(self.ready[subsystem_name(i)].get("gain_pending")
                                                       for i in range(1, self.K + 1)):
                    self._begin_gains(now)
                else:
                    self._start_running(now)
            elif now - self.t_begin > self.spec.ready_timeout_s:
                missing = [s for s in self.expected if s not in self.ready]
                self._fail(now, f"not ready within --ready-timeout-s {self.spec.ready_timeout_s:g}: {missing}")
            return []
        if self.phase is Phase.GAINS:
            if now - self.last_progress > self.spec.step_timeout_s:
                missing = sorted(set(range(1, self.K + 1)) - set(self.gain_phase["replies"]))
                self._fail(now, f"gain phase: no gain from subsystem(s) {missing} within --step-timeout-s "
                                f"{self.spec.step_timeout_s:g}")
            return []
        if self.phase is Phase.PAUSED:
            self._recover(now)
            if self.phase is not Phase.RUNNING:
                return []
        if self.phase is not Phase.RUNNING:
            return []
        completed = self.complete_steps()
        if completed:
            self.persist()  # before the ack: a successor never resumes behind what was acknowledged
            self.last_progress = now
        for k in completed:
            self._send_control(wire.Command.ACK, k)
        if self.reference is not None:
            self.reference.prepare()  # while the source sends the next measurement
        if self.step >= self.config.steps:
            self._set_phase(Phase.COMPLETED, now)
            return completed
        if not completed and now - self.last_progress > NUDGE_S and now - self.last_nudge > NUDGE_S:
            # a message was lost (or a declaration was not yet known when it was sent): repeat
            # the last control message; every service handles repeats idempotently
            self.nudges += 1
            self.last_nudge = now
            if self.step == 0:
                self._send_control(wire.Command.START, 0)
            else:
                self._send_control(wire.Command.ACK, self.step - 1)
        if now - self.last_progress > self.spec.step_timeout_s:
            self._fail(now, f"no progress for --step-timeout-s {self.spec.step_timeout_s:g} at step {self.step}")
        return completed

    def _recover(self, now: float) -> None:
        """Alive again: a restarted service restores its checkpoint before it declares its
        liveliness token, and a reconnected one never lost its state."""
        for service in [s for s in self.lost if s in self.alive]:
            entry = self.lost.pop(service)
            self.recoveries.append({"service": service, "step": entry.step, "wall": entry.wall,
                                    "paused_s": now - entry.at, "resumed_step": self.step})
            log.info("%s is back after %.2f s; resuming at step %d", service, now - entry.at, self.step)
        if self.lost:
            overdue = [s for s, e in self.lost.items() if now - e.at > self.spec.recover_timeout_s]
            if overdue:
                self._fail(now, f"{overdue} did not come back within --recover-timeout-s "
                                f"{self.spec.recover_timeout_s:g} (lost at step {self.lost[overdue[0]].step})")
            return
        # restarting services wait for start; everyone repeats what the last step needs
        self._start_running(now)

    # ---------------------------------------------------------------- steps
    def advance_reference(self) -> None:
        """Step the centralized estimator as far as the measurements allow, before the subsystems' estimates
        arrive, so that it is off the critical path."""
        while self.reference_step < self.config.steps:
            rec = self.pending.get(self.reference_step)
            if rec is None or rec.z is None:
                return
            records = self.records
            if self.reference is not None:
                records.centralized[records.row(self.reference_step + 1)] = self.reference.step(rec.z / self.N)
            records.measured[records.row(self.reference_step)] = rec.z
            if self.received_z is not None:
                self.received_z.append(np.array(rec.z))
            if self.centralized is not None and len(self.timed_z) < TIMED_STEPS:
                self.timed_z.append(rec.z / self.N)
            self.reference_step += 1
            if self.reference_step == self.config.steps and self.reference is not None and self.reference.P is not None:
                self.final_P = self.reference.P.copy()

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
            records = self.records
            if self.check_every > 1 and self.checks(k):
                self._check_one_step(k, rec)   # before x^_(k+1) takes a ring row
            records.contracted[records.row(k + 1)] = x
            if self.checks(k):
                records.compare(k + 1)
                self.checked += 1
            if rec.t_measurement_ns:
                records.latency((time.time_ns() - rec.t_measurement_ns) / 1e6)
            if self.dashboard.active and ((k + 1) % self.dashboard.every == 0 or k + 1 == self.config.steps):
                self._record(k, rec, x)
            del self.pending[k]
            self.step += 1
            done.append(k)
        return done

    def checks(self, k: int) -> bool:
        """Whether step k is compared with the centralized filter (--check every, N, off)."""
        return self.check_every == 1 or (self.check_every > 1 and k % self.check_every == 0)

    def _check_one_step(self, k: int, rec: StepRecord) -> None:
        """--check N: the centralized eq. (3-15) update from the contracted prior x^_k,
        x^_(k+1) = Phi x^_k + B K_E,k (z_k - C x^_k), K_E,k = V blockdiag(K~_i,k) U (the subsystems'
        time-varying gains of step k, attached to their estimates; the fixed gain this coordinator
        solved itself), stored as the centralized estimate of step k + 1."""
        prior = self.contracted_at(k) if k else np.zeros(self.config.system.n_states)
        if self.config.mode == "fixed":
            K = self.K_fixed
        else:
            if len(rec.gains) < self.K:
                self._fail(self.last_progress, f"step {k}: a checked step without every subsystem's gain "
                                               f"(from {sorted(rec.gains)})")
                return
            K = self.dec.contract_gain([rec.gains[i] for i in range(1, self.K + 1)])
        nu = rec.z / self.N - self.model.C @ prior
        self.records.centralized[self.records.row(k + 1)] = self.model.Phi @ prior + self.B @ (K @ nu)

    def _record(self, k: int, rec: StepRecord, x: np.ndarray) -> None:
        """One point of the dashboard: estimate and 1 sigma (roll, pitch, heading first for an IMU run)."""
        nu = rec.z / self.N - self.C_scaled @ self.contracted_at(k)
        current = self.reference_step == k + 1 and self.reference is not None and self.reference.P is not None
        sigma = np.sqrt(np.clip(np.diag(self.reference.P), 0, None)) * self.S if current \
            else np.full(len(self.S), np.nan)
        values, sigmas = x * self.S, sigma
        if self.prepared is not None:
            from ..imu.align import attitude_from_estimate

            P = self.reference.P * np.outer(self.S, self.S) if current else np.zeros((len(self.S),) * 2)
            attitude = attitude_from_estimate(self.prepared, values, P, k + 1)
            values = np.concatenate([attitude.euler_deg, values])
            sigmas = np.concatenate([attitude.sigma_deg if current else np.full(3, np.nan), sigmas])
        diff = float(np.abs(x - self.centralized_at(k + 1)).max()) if self.checks(k) else float("nan")
        self.dashboard.record_step(k + 1, values, sigmas, diff, nu)

    def waiting_for(self) -> list[str]:
        """The services whose message the current step still lacks (launch restarts one that stalls)."""
        if self.phase is not Phase.RUNNING:
            return []
        rec = self.pending.get(self.step)
        if rec is None or rec.z is None:
            return ["source"]
        return [subsystem_name(i) for i in range(1, self.K + 1) if i not in rec.estimates]

    def contracted_at(self, k: int) -> np.ndarray:
        """The contracted estimate x^_k (scaled), for one of the last ``records.capacity`` steps."""
        return self.records.contracted[self.records.row(k)]

    def centralized_at(self, k: int) -> np.ndarray:
        return self.records.centralized[self.records.row(k)]

    def alignment_report(self) -> dict:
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

        prep = self.prepared
        S2 = np.outer(self.S, self.S)
        n = self.config.steps
        fields = {"filter": "odf", "gain": self.config.mode,
                  **estimate_fields(prep, self.contracted_at(n) * self.S, self.final_P * S2, n)}
        x_kf, P_kf = kalman_on(prep, np.array(self.received_z[:n]))
        kalman = {"filter": "kalman", "gain": "time-varying", **estimate_fields(prep, x_kf, P_kf, n)}
        for entry in (fields, kalman):
            error = truth_error_fields(prep, entry)
            if error is not None:
                entry["truth_error_deg"] = error
        # the innovations of the filter the run equals (checked at every step), on the same measurements
        innovations = nis_summary(run_filter(prep, "odf", self.config.mode), prep.mechanization.period_s)
        return {**fields, **context_fields(prep), "kalman": kalman,
                "innovations": {k: v for k, v in innovations.items() if k != "windows"}}

    # ---------------------------------------------------------------- own checkpoint
    STATE_FILE = "state.bin"
    STATE_MAGIC = b"ODFDIST-STATE-1\n"

    def config_hash(self) -> str:
        """What makes two runs the same run: the options that decide every number."""
        import hashlib

        s = self.spec
        fields = {"scenario": s.scenario, "duration_s": s.duration_s, "rate_hz": s.rate_hz, "mode": s.mode,
                  "decomposition": s.decomposition, "seed": s.seed, "imu": s.imu.to_dict() if s.imu else None,
                  "steps": self.config.steps, "system": s.system, "check_every": s.check_every, "design": s.design}
        return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()

    def persist(self) -> None:
        """Write this coordinator's state at the completed step, atomically: an npz of plain arrays
        (no pickle) with a JSON header, behind a SHA-256 checksum, so that a restarted coordinator
        resumes the run where this one stopped and a damaged file is found out."""
        if self.state_dir is None:
            return
        import hashlib
        import io

        ref = self.reference.state() if self.reference is not None else \
            {"x": np.zeros(0), "k": 0, "P": None, "next_K": None, "kalman_P": None, "history": {}}
        arrays = {"ref_x": ref["x"]}
        for name in ("P", "next_K"):
            if ref[name] is not None:
                arrays[f"ref_{name}"] = ref[name]
        for i, P in enumerate(ref["kalman_P"] or []):
            arrays[f"kalman_P_{i}"] = P
        for k, Ps in ref["history"].items():
            for i, P in enumerate(Ps):
                arrays[f"history_{k}_{i}"] = P
        for i, (_, x) in self.checkpoints.items():
            arrays[f"checkpoint_{i}"] = x
        arrays.update(self.records.arrays())
        if self.received_z is not None:
            arrays["received_z"] = np.array(self.received_z).reshape(-1, self.config.system.n_measurements)
        meta = {"run": self.svc.run, "config_hash": self.config_hash(), "step": self.step,
                "reference_step": self.reference_step, "reference_k": ref["k"],
                "kalmans": len(ref["kalman_P"] or []), "history": {str(k): len(v) for k, v in ref["history"].items()},
                "checkpoint_steps": {str(i): s for i, (s, _) in self.checkpoints.items()},
                "nudges": self.nudges, "recoveries": self.recoveries, "ready": self.ready,
                "max_abs_diff": self.records.max_abs_diff, "max_rel_diff": self.records.max_rel_diff,
                "latency_seen": self.records.latencies.seen}
        buffer = io.BytesIO()
        np.savez(buffer, meta=np.array(json.dumps(meta)), **arrays)
        data = buffer.getvalue()
        tmp = self.state_dir / (self.STATE_FILE + ".tmp")
        tmp.write_bytes(self.STATE_MAGIC + hashlib.sha256(data).hexdigest().encode() + b"\n" + data)
        os.replace(tmp, self.state_dir / self.STATE_FILE)

    def resume(self) -> bool:
        """Load the state a previous coordinator of this run left; True if there was one.

        Refused with a ServiceError naming the file: a damaged file (checksum), another run's or
        another configuration's state, and a run already finished (nothing to resume)."""
        if self.state_dir is None:
            return False
        path = self.state_dir / self.STATE_FILE
        if not path.exists():
            return False
        import hashlib
        import io

        blob = path.read_bytes()
        head, _, rest = blob.partition(b"\n")
        digest, _, data = rest.partition(b"\n")
        if head + b"\n" != self.STATE_MAGIC or hashlib.sha256(data).hexdigest().encode() != digest:
            raise ServiceError(f"--state-dir: {path} is damaged (its checksum does not match); remove the folder "
                               "to start the run afresh")
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
            meta = json.loads(str(arrays.pop("meta")))
        except (OSError, ValueError, KeyError) as exc:
            raise ServiceError(f"--state-dir: {path} cannot be read ({exc})") from None
        if meta.get("run") != self.svc.run or meta.get("config_hash") != self.config_hash():
            raise ServiceError(f"--state-dir: {path} holds run {meta.get('run')!r} with another configuration, "
                               f"not this run {self.svc.run!r}")
        if meta["step"] >= self.config.steps:
            raise ServiceError(f"--state-dir: {path} holds a finished run ({meta['step']} steps): nothing to "
                               "resume (use another --log-dir or --run-id for a new run)")
        if self.reference is not None:
            self.reference.restore({
                "x": arrays["ref_x"], "k": meta["reference_k"], "P": arrays.get("ref_P"),
                "next_K": arrays.get("ref_next_K"),
                "kalman_P": [arrays[f"kalman_P_{i}"] for i in range(meta["kalmans"])] if meta["kalmans"] else None,
                "history": {int(k): [arrays[f"history_{k}_{i}"] for i in range(n)]
                            for k, n in meta["history"].items()}})
        self.step, self.reference_step = meta["step"], meta["reference_step"]
        self.checkpoints = {int(i): (s, arrays[f"checkpoint_{i}"]) for i, s in meta["checkpoint_steps"].items()}
        self.nudges, self.recoveries, self.ready = meta["nudges"], meta["recoveries"], meta["ready"]
        self.records.restore(arrays, meta)
        if self.received_z is not None:
            self.received_z = list(arrays.get("received_z", np.zeros((0, self.config.system.n_measurements))))
        # measurements the reference had used beyond the completed step: the step records need them
        for k in range(self.step, self.reference_step):
            self.pending[k] = StepRecord(z=np.array(self.records.measured[self.records.row(k)]))
        log.warning("resuming run %s at step %d from %s", self.svc.run, self.step, self.state_dir)
        return True

    def checkpoint_reply(self, key: str) -> bytes | None:
        """The checkpoint message for ``odf/<run>/checkpoint/<index>``, or None."""
        tail = key.rsplit("/", 1)[1]
        index = int(tail) if tail.isascii() and tail.isdigit() else -1
        if index not in self.checkpoints:
            return None
        step, x = self.checkpoints[index]
        P = np.zeros((0, 0))
        if self.config.mode == "time-varying" and self.reference is not None:
            covs = self.reference.subsystem_covariances(step)
            if covs is None:
                return None
            P = covs[index - 1]
        # without the centralized trajectory (--check N or off) a time-varying subsystem replays its
        # own covariance recursion to the step (it does not depend on the measurements)
        return wire.encode(wire.Checkpoint(index, x, P), run=self.svc.run, step=step, sender="coordinator",
                           key=getattr(self.svc, "key", None))

    # ---------------------------------------------------------------- speedup
    def time_centralized_steps(self) -> None:
        """After the run (the services idle): the centralized filter's step timed in its own process
        on this run's first measurements."""
        if self.centralized is not None and self.timed_z and self.full_step is None:
            self.full_step = self.centralized.steps(np.array(self.timed_z))
        if self.centralized is not None and self.K_fixed is not None and self.suboptimality is None:
            self.suboptimality = self.centralized.suboptimality(self.K_fixed)

    def speedup(self) -> dict:
        """The speedup report, side by side in this run (None where not measured)."""
        from .keys import subsystem_name as name

        g = self.gain_phase
        are = self.full_are
        gain = None
        if self.config.mode == "fixed" and "end_to_end_s" in g:
            full_s = are.wall_s if are is not None and not are.error else None
            gain = {"full_s": full_s, "full_cpu_s": are.cpu_s if are is not None else None,
                    "critical_s": g["critical_s"], "end_to_end_s": g["end_to_end_s"],
                    "slowest_solve_wall_s": g["solve_wall_s"],
                    "speedup_critical": _ratio(full_s, g["critical_s"]),
                    "speedup_end_to_end": _ratio(full_s, g["end_to_end_s"]),
                    "gain_rel_diff": g["gain_rel_diff"], "design": self.config.design,
                    "central_design_s": g.get("central_design_s", 0.0),
                    "subsystem_solve_cpu_s": [g["replies"][i].solve_cpu_s for i in range(1, self.K + 1)],
                    "full_error": are.error if are is not None and are.error else None,
                    "suboptimality": self.suboptimality}
        latency_ms = self.records.latency_summary()["median"]
        computes = [self.done.get(name(i), {}).get("step_compute_ms") for i in range(1, self.K + 1)]
        measured = [c for c in computes if isinstance(c, (int, float))]
        critical_ms = max(measured) if measured else None
        wall = (self.t_end or self.t_running) - self.t_running
        per_step_ms = 1e3 * wall / self.step if self.step and self.t_end else None
        full_ms = self.full_step.median_ms if self.full_step is not None else None
        machine = os.cpu_count() or 1
        # the best any schedule of the subsystems' own compute can do on this machine's cores
        bound_ms = max(critical_ms, sum(measured) / machine) if measured else None
        lock_step = self.spec.window == 1
        step = {"full_ms": full_ms, "critical_ms": critical_ms, "speedup_critical": _ratio(full_ms, critical_ms),
                "latency_ms": latency_ms, "latency_window": self.spec.window,
                "speedup_latency": _ratio(full_ms, latency_ms) if lock_step else None,
                "latency_note": None if lock_step else
                f"with {self.spec.window} measurements in flight the latency includes their wait in the queue; "
                "--window 1 measures one step's own",
                "wall_per_step_ms": per_step_ms,
                "steps_per_s": 1e3 / per_step_ms if per_step_ms else None,
                "speedup_throughput": _ratio(full_ms, per_step_ms),
                "compute_bound": _ratio(full_ms, bound_ms),
                "verdict": None if full_ms is None or critical_ms is None or full_ms >= critical_ms else
                f"no distribution of this system can beat its centralized step: the full filter's step "
                f"({full_ms:.3g} ms) is shorter than one subsystem's own compute ({critical_ms:.3g} ms), let alone a "
                "message between processes",
                "subsystem_compute_ms": computes,
                "full_what": self.full_step.what if self.full_step is not None else None,
                "full_steps_timed": self.full_step.steps if self.full_step is not None else 0}
        cores = {"machine": os.cpu_count(),
                 "centralized": self.centralized.cores if self.centralized is not None else None,
                 "distributed": {"processes": self.K + 2, "subsystems": self.K, "blas_threads_each": 1}}
        return {"gain_synthesis": gain, "step": step, "cores": cores,
                "gain_synthesis_note": None if self.config.mode == "fixed" else
                "no steady-state gain in time-varying mode: each subsystem runs its own Riccati recursion every "
                "step, and the step figures compare them"}

    # ---------------------------------------------------------------- report
    def report(self, sent: tuple[int, int], faults: dict[str, int]) -> dict:
        """The run's JSON report; ``sent``: this coordinator's (messages, bytes)."""
        services = {**self.done}
        messages = sent[0] + sum(_count(d.get("sent_messages")) for d in services.values())
        nbytes = sent[1] + sum(_count(d.get("sent_bytes")) for d in services.values())
        rejected = Counter(self.svc.rejected)
        faults = Counter(faults)
        for d in services.values():
            for table, total in ((d.get("rejected"), rejected), (d.get("faults_injected"), faults)):
                for reason, count in (table.items() if isinstance(table, dict) else ()):
                    total[str(reason)] += _count(count)
        integrity = list(self.integrity)
        for name, d in services.items():
            seen = d.get("rejected", {}).get("conflict", 0) if isinstance(d.get("rejected"), dict) else 0
            if _count(seen):
                integrity.append(f"{name} received {_count(seen)} conflicting messages")
        subsystems = []
        for i in range(1, self.K + 1):
            r = self.ready.get(subsystem_name(i), {})
            d = self.done.get(subsystem_name(i), {})
            subsystems.append({"index": i, "states": list(self.config.subsystems[i - 1]), "pid": r.get("pid"),
                               "gain_time_s": d.get("gain_time_s", r.get("gain_time_s")),
                               "peers": r.get("peers"), "step_compute_ms": d.get("step_compute_ms"),
                               "max_rss_mb": d.get("max_rss_mb", r.get("max_rss_mb"))})
        steps = self.step
        return {
            "run_id": self.svc.run, "scenario": self.config.scenario, "mode": self.config.mode,
            "design": self.config.design,
            "rate_hz": self.config.rate_hz, "steps": steps, "steps_planned": self.config.steps,
            "phase": self.phase.value, "error": self.error, "integrity_errors": integrity,
            "final_estimate": dict(zip(self.config.system.state_names,
                                       map(float, self.contracted_at(self.step) * self.S))),
            # None where no step was completed: nothing was compared
            "max_abs_diff": self.records.max_abs_diff if steps and self.checked else None,
            "max_rel_diff": self.records.max_rel_diff if steps and self.checked else None,
            "latency_ms": self.records.latency_summary(),
            "messages": messages, "bytes": nbytes,
            "messages_per_step": messages / max(steps, 1), "bytes_per_step": nbytes / max(steps, 1),
            "rejected": dict(rejected), "nudges": self.nudges, "recoveries": self.recoveries,
            "faults_injected": dict(faults),
            "subsystems": subsystems,
            "source_pid": self.ready.get("source", {}).get("pid"),
            "coordinator_pid": os.getpid(),
            "wall_s": (self.t_end or self.t_running) - self.t_running,
            "check": {"every": check_label(self.check_every), "steps_checked": self.checked,
                      "kind": {1: "the centralized filter's whole trajectory", 0: "none"}.get(
                          self.check_every, "the centralized update from the contracted prior, every "
                                            f"{self.check_every}th step")},
            "speedup": self.speedup(),
            "memory_mb": {"coordinator": max_rss_mb(), "source": self.done.get("source", {}).get("max_rss_mb"),
                          **{s["index"]: s["max_rss_mb"] for s in subsystems}},
            **(self.alignment_report() if self.prepared is not None and steps == self.config.steps
               and self.final_P is not None else {}),
        }


def _ratio(a, b) -> float | None:
    return float(a / b) if isinstance(a, (int, float)) and isinstance(b, (int, float)) and b > 0 else None


def _count(value) -> int:
    """A counter from another service's report: an int, else 0 (never trusted to be one)."""
    return value if type(value) is int and value >= 0 else 0


QUERIES_PER_LOOP = 16   # a flood of queries cannot starve the run: the rest wait for the next loop


def serve_queries(queryable, reply) -> None:
    """Answer pending queries of a queryable, at most QUERIES_PER_LOOP per call (polled from the
    main loop, never in a callback)."""
    for _ in range(QUERIES_PER_LOOP):
        query = queryable.try_recv()
        if query is None:
            return
        payload = reply(str(query.key_expr))
        if payload is None:
            query.reply_err(b"no such checkpoint")
        else:
            query.reply(query.key_expr, payload)


def run_coordinator(session, options: ServiceOptions, spec: RunSpec, stop_event: threading.Event,
                    dashboard=None, prepared=None) -> int:
    """Run the coordinator until the run completes or fails; writes the report.

    dashboard: a DashboardState to record into (None: none); prepared: an IMU run's log as
    ``spec.imu.prepare`` gives it (None: made here).  Exit status 0 for a completed run, 3 for a
    run that failed (the report says why).
    """
    if spec.imu is not None and prepared is None:
        prepared = spec.imu.prepare(spec.rate_hz)
    from .reference import CentralizedError, CentralizedProcess

    config = spec.config(prepared)
    svc = Service("coordinator", options.run_id, session, stop_event, options.key)
    centralized = CentralizedProcess(config)
    try:
        return _coordinate(session, svc, options, spec, stop_event, config, dashboard, prepared, centralized)
    except CentralizedError as exc:
        raise ServiceError(str(exc)) from None
    finally:
        centralized.close()


def _coordinate(session, svc, options, spec, stop_event, config, dashboard, prepared, centralized) -> int:
    coord = Coordinator(svc, config, spec, dashboard, Path(spec.state_dir) if spec.state_dir else None, prepared,
                        centralized)
    resumed = coord.resume()
    config_bytes = wire.encode(config.message(), run=svc.run, step=0, sender="coordinator", key=options.key)
    config_queries = session.declare_queryable(svc.keys.config)
    checkpoint_queries = session.declare_queryable(svc.keys.checkpoint("*"))
    m = config.system.n_measurements
    # size limits from the schema's shapes: an estimate holds at most the largest subsystem's states,
    # a status a few counters; anything larger is rejected before it is unpacked
    svc.subscribe(svc.keys.status(), wire.Status, max_bytes=STATUS_MAX_BYTES)
    svc.subscribe(svc.keys.measurement, wire.Measurement, shapes=lambda: {"z": (m,)})
    largest = max(sub.n_states * (1 + len(sub.measurement_idx)) for sub in coord.dec.subsystems)
    svc.subscribe(svc.keys.estimate(), wire.Estimate, max_bytes=4096 + 8 * largest)
    svc.subscribe(svc.keys.gain_reply(), wire.GainReply, max_bytes=4096 + 8 * largest)
    svc.watch_liveliness()
    token = svc.declare_alive()
    coord.begin(time.monotonic(), resumed)
    next_progress = 0.0
    while not stop_event.is_set() and not coord.finished:
        serve_queries(config_queries, lambda key: config_bytes)
        serve_queries(checkpoint_queries, coord.checkpoint_reply)
        item = svc.next_message(coord.wait_s)
        now = time.monotonic()
        if isinstance(item, Received):
            coord.on_message(item, now)
        elif isinstance(item, LivelinessChange):
            coord.on_liveliness(item, now)
        coord.tick(now)
        if now > next_progress and coord.phase is not Phase.WAITING:
            # launch reads these lines from the log for its progress bar
            waiting = ",".join(coord.waiting_for()) or "-"
            print(f"progress: {coord.step}/{config.steps} {coord.phase.value} waiting={waiting}", flush=True)
            next_progress = now + PROGRESS_S
            if coord.dashboard.active:
                coord.dashboard.speedup(coord.speedup())
    if not coord.finished:
        coord._fail(time.monotonic(), f"stopped by a signal at step {coord.step}")
    if coord.phase is Phase.COMPLETED:
        log.info("timing the centralized filter's step on the run's first %d measurements", len(coord.timed_z))
        coord.time_centralized_steps()   # the run is over and the services idle: the machine is the reference's
        coord.dashboard.speedup(coord.speedup())
    hold_until = time.monotonic() + (spec.dashboard.hold_s if spec.dashboard and dashboard is not None else 0.0)
    while time.monotonic() < hold_until and not stop_event.is_set():
        item = svc.next_message(0.2)
        if isinstance(item, LivelinessChange):
            coord.on_liveliness(item, time.monotonic())
    svc.send(svc.keys.control, wire.Control(wire.Command.STOP), coord.step)
    # collect the services' final counters
    end = time.monotonic() + COLLECT_S
    while time.monotonic() < end and not all(s in coord.done for s in coord.expected if s in coord.ready):
        item = svc.next_message(0.2)
        if isinstance(item, Received) and isinstance(item.message.body, wire.Status):
            coord.on_message(item, time.monotonic())
    report = coord.report((svc.sent_messages, svc.sent_bytes), dict(svc.faults.counts))
    coord.dashboard.speedup(report["speedup"])
    text = json.dumps(report, indent=2)
    if spec.report_path:
        Path(spec.report_path).write_text(text)
    else:
        print(text)
    token.undeclare()
    if coord.error:
        return 3
    log.info("done: %d steps, max rel diff %.3g, median latency %.3g ms", report["steps"], report["max_rel_diff"],
             report["latency_ms"]["median"] or float("nan"))
    return 0


def main(options: ServiceOptions, spec: RunSpec) -> int:
    from ..model.alignment import state_units
    from ..model.scenario import load_scenario

    state = server = None
    prepared = spec.imu.prepare(spec.rate_hz) if spec.imu is not None else None
    with open_service("coordinator", options) as (session, stop):
        if spec.dashboard is not None:
            from .dashboard import Dashboard, DashboardState, find_bench

            config = spec.config(prepared)
            names = list(config.system.state_names)
            limits = None
            units = {s: label for s, (_, label) in
                     state_units(names, "si" if spec.imu else load_scenario(spec.scenario).units).items()}
            if spec.imu is not None:   # the attitude first, in degrees
                names = ["roll", "pitch", "heading"] + names
                units = {"roll": "deg", "pitch": "deg", "heading": "deg", **units}
                from ..imu.align import static_limits_deg

                lim = static_limits_deg(prepared)
                limits = {"roll": lim["level"], "pitch": lim["level"], "heading": lim["heading"]}
            state = DashboardState(
                run_id=options.run_id, mode=config.mode, steps=config.steps, rate_hz=config.rate_hz,
                state_names=names, measurement_names=config.system.measurement_names, state_units=units,
                subsystems={subsystem_name(i + 1): s for i, s in enumerate(config.subsystems)},
                bench_path=find_bench(spec.dashboard.bench_json), limits=limits)
            server = Dashboard(state, spec.dashboard.host, spec.dashboard.port)
            # launch reads this line from the log to print the address
            print(f"dashboard: http://{spec.dashboard.host}:{server.port}/", flush=True)
        try:
            return run_coordinator(session, options, spec, stop, state, prepared)
        finally:
            if server is not None:
                server.close()
