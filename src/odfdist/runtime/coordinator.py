"""``odfdist coordinator``: hands out the run configuration, contracts, compares, reports.

* Serves the run configuration on ``odf/<run>/config`` (a queryable polled from the main
  loop, so no Zenoh call is made inside a callback).
* Waits for the source and every subsystem to report ready, then publishes ``start``.
* Every step: receives each subsystem's estimate (its own advance and the contributions it
  sent, published with its exchanges), assembles every subsystem's next states from them
  (filters.distributed.NextStates) and contracts them (x^ = V x~), runs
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
import signal
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Protocol

import numpy as np

from ..filters.distributed import CentralizedReference, NextStates, build_subsystem, plan_parts
from . import runreport, wire
from .gainphase import GainEvent, GainOutcome, GainPhase
from .keys import Keys, receivers_of, sender_index, subsystem_name
from .runconfig import RunConfig
from .savedstate import NO_REFERENCE, SavedState, config_hash, read_state, write_state
from .service import (
    LivelinessChange,
    Received,
    Rejected,
    Service,
    ServiceError,
    open_service,
    refusal_payload,
)
from .spec import RunSpec, ServiceOptions
from .steprecords import Lost, StepRecord, StepRecords, check_record_size
from .steptrace import StepTrace

log = logging.getLogger("odfdist")
TIMED_STEPS = 200   # measurements kept for timing the centralized filter's step after the run
NUDGE_S = 0.25   # no step completed for this long: repeat the last control message
COLLECT_S = 5.0  # after stop, wait this long for the services' final counters
STATUS_MAX_BYTES = 64 * 1024   # a status holds a pid and counters
PROGRESS_S = 0.5  # a progress line on stdout this often
DRAIN_MAX = 64    # messages taken from the inbox at most before the steps they allow are completed
ATTITUDE_EVERY_S = 0.1   # an IMU run's attitude goes out at most this often while aligning (and at the end)
LIVE_SETTLE_S = 15.0     # a live run waits this long for the stream's samples of its last step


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
    trace: StepTrace    # benchmark only: the timeline of the steps (runtime.steptrace)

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


class Coordinator:
    """The run's state machine: phase, steps, counters; the centralized reference beside it."""

    def __init__(self, svc: Transport, config: RunConfig, spec: RunSpec, dashboard=None,
                 state_dir: Path | None = None, prepared=None, centralized=None, attitude_out=None) -> None:
        """prepared : for an IMU run, the log prepared as the source prepares it (imu.align.Prepared):
        the attitude is reported from it and the contracted estimate (a live stream's: its first
        samples, the mechanization continued from its spool as the run goes); centralized : the
        centralized filter's own process (runtime.reference.CentralizedProcess) the speedup is
        measured against, or None (no speedup figures); attitude_out : where an IMU run's attitude
        goes while aligning (runtime.attitudeout.AttitudeOut), or None."""
        self.svc = svc
        self.config = config
        self.spec = spec
        self.prepared = prepared
        self.attitude_out = attitude_out
        self.next_attitude_s = 0.0
        self.attitude_due: tuple[int, np.ndarray] | None = None   # (k, x^_(k+1)) not yet published
        self.live = self.spool = None
        self.stream_first_ns: int | None = None   # a live stream's first header stamp: its clock for ROS stamps
        if prepared is not None and spec.imu is not None and spec.imu.live:
            from ..imu.live import LiveMechanization, SpoolReader
            from .source import read_stream_info

            self.live = LiveMechanization(prepared)
            self.spool = SpoolReader(spec.imu.path, skip_rows=len(prepared.log.time_s))
            self.stream_first_ns = read_stream_info(spec.imu.path).get("first_stamp_ns")
        check_record_size(config)
        self.dashboard = dashboard if dashboard is not None else NullDashboard()
        scaled = config.system.scaled()
        self.S = config.system.state_scale
        parts = plan_parts(scaled, config.subsystems, config.mode, config.rate_hz)
        self.parts = parts
        self.dec = parts["decomposition"]
        self.model, self.B = parts["model"], parts["B"]
        # every subsystem's filter as it will run (its configuration is served from them), and how
        # the next states are assembled from the estimates each publishes with its exchanges
        self.filters = [build_subsystem(parts, i, config.P0) for i in range(config.n_subsystems)]
        self.next_states = NextStates.of(self.filters)
        self.gains = GainPhase(config, self.dec, parts) if config.mode == "fixed" else None
        self.K_fixed = self.gains.K_fixed if self.gains is not None else None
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
        self._subsystem_configs: list[bytes] | None = None   # encoded, subsystem i at [i - 1]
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
        self.records.keep_window = bool(spec.latency_window)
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
        self.ended_early: str | None = None   # a live run told to end (Ctrl-C): why, and where
        self.recent_P: dict[int, np.ndarray] = {}   # a live run: the actual covariance of the steps in flight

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
        keys = self.svc.keys
        self.svc.send(keys.ack if command is wire.Command.ACK else keys.control, wire.Control(command), step)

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
            before = self.ready.get(msg.sender)
            (self.ready if body.state is wire.ServiceState.READY else self.done)[msg.sender] = entry
            index = sender_index(msg.sender)
            if body.state is wire.ServiceState.READY and self.phase is Phase.GAINS and before is not None \
                    and before.get("pid") != body.pid and entry.get("gain_pending"):
                # restarted during the gain phase: the request its predecessor took, again
                request = self.gains.request_again(index)
                if request is not None:
                    log.info("%s restarted during the gain phase; asking it again", msg.sender)
                    self.svc.send(self.svc.keys.gain_request(index), request, 0)
            if body.state is wire.ServiceState.READY and entry.get("gain_pending") and 1 <= index <= self.K \
                    and self.config.design != "paper" and self.phase in (Phase.RUNNING, Phase.PAUSED):
                # a restarted subsystem: its design's gain again (it waits for it before joining)
                self.svc.send(self.svc.keys.gain_request(index), self.gains.restart_request(index), 0)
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
        if n_i < 0 or sender_index(msg.sender) != index or body.own.shape != (n_i,) or \
                body.sent.shape != (self.next_states.sent_sizes[index - 1],):
            self.svc.rejected["field"] += 1
            self.svc.log_rejection(Rejected(msg.sender, "field", f"estimate index {index!r} / shapes "
                                                                 f"{body.own.shape}, {body.sent.shape} do not fit"))
            return
        if k < self.step:
            self.svc.rejected["late"] += 1
            return
        if k >= self.config.steps or k > self.step + wire.STEP_WINDOW:
            self.svc.rejected["step" if k >= self.config.steps else "window"] += 1
            return
        rec = self.pending.setdefault(k, StepRecord())
        if index in rec.estimates:
            first = rec.estimates[index]
            self._conflict(now, not (np.array_equal(first.own, body.own) and np.array_equal(first.sent, body.sent)),
                           f"two different estimates from {msg.sender} for step {k}")
            self.svc.rejected["duplicate"] += 1
            return
        rec.estimates[index] = body
        rec.t_estimate_sent_ns, rec.t_estimate_in_ns = msg.t_ns, time.time_ns()
        if body.gain.size:
            rec.gains[index] = body.gain
        latency = (msg.t_ns - rec.t_measurement_ns) / 1e6 if rec.t_measurement_ns else None
        self.dashboard.subsystem(msg.sender, step=msg.step, latency_ms=latency)

    # ---------------------------------------------------------------- gain phase
    @property
    def gain_phase(self) -> dict:
        """The gain phase's figures (runtime.gainphase), empty outside fixed mode."""
        return self.gains.figures if self.gains is not None else {}

    def _begin_gains(self, now: float) -> None:
        """Every service is ready: time the centralized ARE in its own process (the services idle),
        then ask every subsystem for its own gain at once (eq. 3-12 on its subsystem model)."""
        if self.centralized is not None and self.full_are is None:
            self.full_are = self.centralized.are()
            self.dashboard.speedup(self.speedup())
        requests = self.gains.begin()
        self._set_phase(Phase.GAINS, now)
        self.last_progress = now
        for i, request in requests:
            self.svc.send(self.svc.keys.gain_request(i), request, 0)

    def _on_gain_reply(self, msg: wire.Message, body: wire.GainReply, now: float) -> None:
        outcome = self.gains.on_reply(sender_index(msg.sender), msg.sender, body, self.phase is Phase.GAINS) \
            if self.gains is not None else GainOutcome(GainEvent.IGNORED, "late")
        if outcome.event is GainEvent.IGNORED:
            self.svc.rejected[outcome.text] += 1
        elif outcome.event is GainEvent.FAILED:
            self._fail(now, outcome.text)
        elif outcome.event is GainEvent.NEXT:
            for i, request in outcome.requests:
                self.svc.send(self.svc.keys.gain_request(i), request, 0)
        elif outcome.event is GainEvent.DONE:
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
        if completed:   # the source takes an ack of step k as one of every step up to k
            self._send_control(wire.Command.ACK, completed[-1])
        if self.attitude_out is not None:
            self.publish_attitude_due()   # after the acks, off the step's path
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
            # a start at the step under way: to the source it means what the ack of the step before
            # does (repeat what is unacknowledged), and unlike the ack, which only the source hears,
            # it reaches a subsystem that restarted and missed the run's start
            self._send_control(wire.Command.START, self.step)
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
            if (self.live is not None or self.attitude_out is not None) and self.reference is not None \
                    and self.reference.P is not None:
                self.recent_P[self.reference_step] = self.reference.P.copy()
                self.recent_P.pop(self.reference_step - 2 * wire.STEP_WINDOW - 2, None)

    def end_now(self, now: float, why: str) -> None:
        """A live run told to end (launch's Ctrl-C): complete at the last completed step, with the
        report of what it had (at least 10 steps; else the run fails saying so)."""
        if self.finished or self.ended_early:
            return
        if self.live is None or self.phase is not Phase.RUNNING or self.step < 10 or self.step not in self.recent_P:
            self._fail(now, f"{why} at step {self.step} of {self.config.steps}: nothing to report")
            return
        self.ended_early = f"{why} after {self.step} of {self.config.steps} steps"
        self.final_P = self.recent_P[self.step]
        self._set_phase(Phase.COMPLETED, now)

    def complete_steps(self) -> list[int]:
        """Finish every step whose measurement and K estimates are in; returns the steps done."""
        done = []
        while self.step < self.config.steps:
            rec = self.pending.get(self.step)
            if rec is None or rec.z is None or len(rec.estimates) < self.K or self.reference_step <= self.step:
                break
            k = self.step
            estimates = [rec.estimates[i] for i in range(1, self.K + 1)]
            local = self.next_states.assemble([e.own for e in estimates], [e.sent for e in estimates])
            x = self.dec.V @ np.concatenate(local)   # x^ = V x~
            for i, x_i in enumerate(local, start=1):
                self.checkpoints[i] = (k + 1, x_i)
            records = self.records
            if self.check_every > 1 and self.checks(k):
                self._check_one_step(k, rec)   # before x^_(k+1) takes a ring row
            records.contracted[records.row(k + 1)] = x
            if self.checks(k):
                records.compare(k + 1)
                self.checked += 1
            if rec.t_measurement_ns:
                t_ns, sent_ns, in_ns = time.time_ns(), rec.t_estimate_sent_ns, rec.t_estimate_in_ns
                records.latency((t_ns - rec.t_measurement_ns) / 1e6,
                                ((sent_ns - rec.t_measurement_ns) / 1e6, (in_ns - sent_ns) / 1e6, (t_ns - in_ns) / 1e6))
            if self.dashboard.active and ((k + 1) % self.dashboard.every == 0 or k + 1 == self.config.steps):
                self._record(k, rec, x)
            if self.attitude_out is not None:
                self.attitude_due = (k, x)   # published once its samples and covariance are at hand
            if self.spec.latency_window and (k + 1) % self.spec.latency_window == 0:
                w = records.window_summary()   # one line per window: what a soak reads
                print(f"latency: steps {k + 1 - self.spec.latency_window}-{k + 1} median {w['median']} p99 {w['p99']} "
                      f"max {w['max']} ms", flush=True)
            del self.pending[k]
            self.svc.trace.mark("step completed", k)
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
            from ..imu.align import attitude_at

            P = self.reference.P * np.outer(self.S, self.S) if current else np.zeros((len(self.S),) * 2)
            mechanized = self.mechanized_at(k + 1)
            attitude = attitude_at(mechanized, values, P) if mechanized is not None else None
            values = np.concatenate([attitude.euler_deg if attitude else np.full(3, np.nan), values])
            sigmas = np.concatenate([attitude.sigma_deg if current and attitude else np.full(3, np.nan), sigmas])
        diff = float(np.abs(x - self.centralized_at(k + 1)).max()) if self.checks(k) else float("nan")
        self.dashboard.record_step(k + 1, values, sigmas, diff, nu)

    def mechanized_at(self, k: int):
        """The mechanized C_nb at step k (a Rotation) of an IMU run, or None while a live stream's
        samples of step k are still to come."""
        if self.live is None:
            attitudes = self.prepared.mechanization.attitude
            return attitudes[k] if k < len(attitudes) else None
        rows = self.spool.read_new()
        if len(rows):
            self.live.extend(rows[:, 0], rows[:, 1:4], rows[:, 4:7])
        return self.live.attitude(k)

    def stamp_ns(self, t_s: float) -> int:
        """A ROS stamp for the log time t_s: a live stream's own clock (its first stamp + t_s), else now."""
        first = self.stream_first_ns
        return first + int(round(t_s * 1e9)) if first is not None else time.time_ns()

    def publish_attitude_due(self) -> None:
        """The attitude of the last completed step k + 1 (its contracted estimate and the actual
        covariance of that step), at most every ATTITUDE_EVERY_S: once a live stream's samples of
        the step are in (they arrive after its measurement), tried again at every completion and
        tick until then."""
        from ..imu.align import attitude_at

        if self.attitude_due is None or time.monotonic() < self.next_attitude_s:
            return
        k, x = self.attitude_due
        P = self.recent_P.get(k + 1)
        mechanized = self.mechanized_at(k + 1) if P is not None else None
        if mechanized is None:
            return
        attitude = attitude_at(mechanized, x * self.S, P * np.outer(self.S, self.S))
        t_s = self.prepared.start_s + (k + 1) * self.prepared.mechanization.period_s
        self.attitude_out.put(k + 1, t_s, self.stamp_ns(t_s), attitude)
        self.attitude_due = None
        self.next_attitude_s = time.monotonic() + ATTITUDE_EVERY_S

    def settle_live(self, timeout_s: float = LIVE_SETTLE_S) -> None:
        """A live run's end: wait for the stream's samples of the last step, then prepare the whole spool
        as align does (the same numbers as the run's own mechanization: tested), for the report."""
        if self.live is None:
            return
        from dataclasses import replace

        deadline = time.monotonic() + timeout_s
        while self.mechanized_at(self.step) is None:
            if time.monotonic() > deadline:
                self._fail(time.monotonic(), f"the stream's samples of the last step {self.step} did not "
                                             f"arrive within {timeout_s:g} s of the run's end")
                return
            time.sleep(0.05)
        self.prepared = replace(self.spec.imu, steps=self.step).prepare(self.config.rate_hz)
        sent = np.array(self.received_z[:self.step])
        if not np.array_equal(self.prepared.z, sent):
            self._fail(time.monotonic(), "the stream's spool does not give the measurements the source sent")

    def publish_final_attitude(self) -> None:
        """The report's attitude (the last step's, with the actual covariance) as the final one."""
        from ..imu.align import attitude_at

        if self.attitude_out is None or self.prepared is None or self.final_P is None or self.error:
            return
        n = self.step
        S2 = np.outer(self.S, self.S)
        attitude = attitude_at(self.prepared.mechanization.attitude[n], self.contracted_at(n) * self.S,
                               self.final_P * S2)
        t_s = self.prepared.start_s + n * self.prepared.mechanization.period_s
        self.attitude_out.put(n, t_s, self.stamp_ns(t_s), attitude, final=True)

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
        return runreport.alignment_report(self)

    # ---------------------------------------------------------------- own checkpoint
    def config_hash(self) -> str:
        return config_hash(self.spec, self.config.steps)

    def persist(self) -> None:
        """Write this coordinator's state at the completed step (runtime.savedstate), so that a
        restarted coordinator resumes the run where this one stopped."""
        if self.state_dir is None:
            return
        records = self.records
        write_state(self.state_dir, SavedState(
            run=self.svc.run, config_hash=self.config_hash(), step=self.step, reference_step=self.reference_step,
            reference=self.reference.state() if self.reference is not None else NO_REFERENCE,
            checkpoints=self.checkpoints, records=records.arrays(),
            records_meta={"max_abs_diff": records.max_abs_diff, "max_rel_diff": records.max_rel_diff,
                          "latency_seen": records.latencies.seen},
            received_z=None if self.received_z is None else
            np.array(self.received_z).reshape(-1, self.config.system.n_measurements),
            nudges=self.nudges, recoveries=self.recoveries, ready=self.ready))

    def resume(self) -> bool:
        """Load the state a previous coordinator of this run left; True if there was one (refused
        with a ServiceError naming the file where it cannot be this run's: runtime.savedstate)."""
        if self.state_dir is None:
            return False
        saved = read_state(self.state_dir, self.svc.run, self.config_hash(), self.config.steps)
        if saved is None:
            return False
        if self.reference is not None:
            self.reference.restore(saved.reference)
        self.step, self.reference_step = saved.step, saved.reference_step
        self.checkpoints = saved.checkpoints
        self.nudges, self.recoveries, self.ready = saved.nudges, saved.recoveries, saved.ready
        self.records.restore(saved.records, saved.records_meta)
        if self.received_z is not None:
            self.received_z = list(saved.received_z if saved.received_z is not None else
                                   np.zeros((0, self.config.system.n_measurements)))
        # measurements the reference had used beyond the completed step: the step records need them
        for k in range(self.step, self.reference_step):
            self.pending[k] = StepRecord(z=np.array(self.records.measured[self.records.row(k)]))
        log.warning("resuming run %s at step %d from %s", self.svc.run, self.step, self.state_dir)
        return True

    def subsystem_config_reply(self, key: str) -> bytes | str:
        """The reply to a subsystem's query for its own configuration (every subsystem's encoded at
        the first query), or the reason there is none."""
        from .runconfig import subsystem_configs

        index = key.rsplit("/", 1)[1]
        if not (index.isascii() and index.isdigit() and 1 <= int(index) <= self.K):
            return f"--index: {index} is not a subsystem of run {self.svc.run!r} (it has {self.K}: 1 .. {self.K})"
        if self._subsystem_configs is None:
            run_key = getattr(self.svc, "key", None)
            self._subsystem_configs = [
                wire.encode(c, run=self.svc.run, step=0, sender="coordinator", key=run_key,
                            receivers=receivers_of(self.svc.keys.subsystem_config(c.index)))
                for c in subsystem_configs(self.parts, self.config, self.filters)]
        return self._subsystem_configs[int(index) - 1]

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
                           key=getattr(self.svc, "key", None), receivers=receivers_of(key))

    # ---------------------------------------------------------------- speedup, report
    def time_centralized_steps(self) -> None:
        """After the run (the services idle): the centralized filter's step timed in its own process
        on this run's first measurements."""
        if self.centralized is not None and self.timed_z and self.full_step is None:
            self.full_step = self.centralized.steps(np.array(self.timed_z))
        if self.centralized is not None and self.K_fixed is not None and self.suboptimality is None:
            self.suboptimality = self.centralized.suboptimality(self.K_fixed)

    def speedup(self) -> dict:
        """The speedup report, side by side in this run (runtime.runreport.speedup)."""
        return runreport.speedup(self)

    def report(self, sent: tuple[int, int, int], faults: dict[str, int]) -> dict:
        """The run's JSON report; ``sent``: this coordinator's (messages, puts, bytes) (runtime.runreport.report)."""
        return runreport.report(self, sent, faults)


QUERIES_PER_LOOP = 16   # a flood of queries cannot starve the run: the rest wait for the next loop
QUERY_POLL_S = 0.01     # queries (configuration, checkpoints) are answered within this long while the run steps


def serve_queries(queryable, reply, key: bytes | None) -> None:
    """Answer pending queries of a queryable, at most QUERIES_PER_LOOP per call (polled from the
    main loop, never in a callback).  ``reply(key)``: the payload, or None ("no such checkpoint")
    or a string saying why there is none (sent tagged under the run's ``key``)."""
    for _ in range(QUERIES_PER_LOOP):
        query = queryable.try_recv()
        if query is None:
            return
        query_key = str(query.key_expr)
        payload = reply(query_key)
        if payload is None or isinstance(payload, str):
            query.reply_err(refusal_payload(payload or "no such checkpoint", key, query_key))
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
    attitude_out = None
    if spec.imu is not None:
        from .attitudeout import AttitudeOut
        from .source import read_stream_info

        frame_id = read_stream_info(spec.imu.path).get("frame_id") or "imu_link" if spec.imu.live else "imu_link"
        attitude_out = AttitudeOut(session, svc.keys.attitude, spec.attitude_stream(), frame_id)
    try:
        return _coordinate_run(session, svc, options, spec, stop_event, config, dashboard, prepared, centralized,
                               attitude_out)
    finally:
        if attitude_out is not None:
            attitude_out.close()


def _coordinate_run(session, svc, options, spec, stop_event, config, dashboard, prepared, centralized,
                    attitude_out) -> int:
    coord = Coordinator(svc, config, spec, dashboard, Path(spec.state_dir) if spec.state_dir else None, prepared,
                        centralized, attitude_out)
    resumed = coord.resume()
    config_bytes = wire.encode(config.message(), run=svc.run, step=0, sender="coordinator", key=options.key,
                               receivers=receivers_of(svc.keys.config))
    config_queries = session.declare_queryable(svc.keys.config)
    subsystem_queries = session.declare_queryable(svc.keys.subsystem_config())
    checkpoint_queries = session.declare_queryable(svc.keys.checkpoint("*"))
    m = config.system.n_measurements
    # size limits from the schema's shapes: an estimate holds at most the largest subsystem's states,
    # what it sends and its gain, a status a few counters; anything larger is rejected before it is unpacked
    svc.subscribe(svc.keys.status(), wire.Status, max_bytes=STATUS_MAX_BYTES)
    svc.subscribe(svc.keys.measurement, wire.Measurement, shapes=lambda: {"z": (m,)})
    largest = max(sub.n_states * (1 + len(sub.measurement_idx)) for sub in coord.dec.subsystems)
    sent = max(coord.next_states.sent_sizes)
    svc.subscribe(svc.keys.estimate(), wire.Estimate, max_bytes=4096 + 8 * (largest + sent))
    svc.subscribe(svc.keys.gain_reply(), wire.GainReply, max_bytes=4096 + 8 * largest)
    svc.watch_liveliness()
    token = svc.declare_alive()
    coord.begin(time.monotonic(), resumed)
    next_progress = next_queries = 0.0
    drained = 0
    end_requested = threading.Event()
    if coord.live is not None and threading.current_thread() is threading.main_thread():
        # launch's Ctrl-C on a live run: end at the last completed step and report what it had
        signal.signal(signal.SIGUSR1, lambda signum, frame: end_requested.set())
    while not stop_event.is_set() and not coord.finished:
        if end_requested.is_set():
            coord.end_now(time.monotonic(), "interrupted (Ctrl-C)")
            continue
        if time.monotonic() >= next_queries:   # not on every message: three polls of Zenoh a step otherwise
            serve_queries(config_queries, lambda key: config_bytes, options.key)
            serve_queries(subsystem_queries, coord.subsystem_config_reply, options.key)
            serve_queries(checkpoint_queries, coord.checkpoint_reply, options.key)
            next_queries = time.monotonic() + QUERY_POLL_S
        item = svc.next_message(coord.wait_s)
        now = time.monotonic()
        if isinstance(item, Received):
            coord.on_message(item, now)
        elif isinstance(item, LivelinessChange):
            coord.on_liveliness(item, now)
        if item is not None and not svc.inbox.empty() and drained < DRAIN_MAX:
            drained += 1   # what has arrived first (a bundle's steps), then the steps it completes, one ack
            continue
        drained = 0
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
        coord.settle_live()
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
    report = coord.report((svc.sent_messages, svc.sent_puts, svc.sent_bytes), dict(svc.faults.counts))
    coord.publish_final_attitude()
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
