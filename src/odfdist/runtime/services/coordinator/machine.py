"""The coordinator's state machine: the run's phases, what each message and tick does to them.

:class:`Coordinator` is driven by ``on_message``, ``on_liveliness`` and ``tick(now)`` and sends
through a small transport, so it runs under a fake service and clock in the unit tests as it
does over Zenoh (:mod:`.loop`).  It owns its parts and acts on what they return: the gain phase
(runtime.services.gainphase), the steps (:class:`.steps.StepAssembler`: pending steps, contraction,
checks), an IMU run's attitude (:class:`.attitude.AttitudeTracker`, absent for a simulated
system) and the queries' replies (:class:`.queries.Replies`).
"""

from __future__ import annotations

import enum
import logging
import time
from collections import Counter
from pathlib import Path
from typing import Protocol

from ....filters.distributed import NextStates, build_subsystem, plan_parts
from .. import runreport
from ...transport import wire
from ..gainphase import GainEvent, GainOutcome, GainPhase
from ...transport.keys import Keys, sender_index
from ...run.runconfig import RunConfig
from ..savedstate import StateFile
from ...transport.processstats import SteppingCpu
from ...transport.service import LivelinessChange, Received, Rejected
from ...run.spec import RunSpec
from ..steprecords import check_record_size
from ...transport.steptrace import StepTrace
from .attitude import AttitudeTracker
from .check import CheckKind
from .feed import AfterAck, DashboardFeed
from .pacing import Pacing
from .roster import ServiceRoster
from .steps import StepAssembler, Taken
from .timings import CentralizedTimings

log = logging.getLogger("odfdist")


class Phase(enum.Enum):
    WAITING = "waiting"       # for every service's ready
    GAINS = "gains"           # fixed mode: every subsystem solving its own gain, all at once
    RUNNING = "running"
    PAUSED = "paused"         # a service is gone; waiting for it to come back
    COMPLETED = "completed"
    FAILED = "failed"


class RunPhase:
    """The run's phase, its error and its times (monotonic s): waiting began at ``t_begin``, the
    stepping at ``t_running`` (after the gain phase), and it finished at ``t_end``; every change
    goes to the dashboard."""

    def __init__(self, dashboard) -> None:
        self.dashboard = dashboard
        self.phase = Phase.WAITING
        self.error: str | None = None
        self.t_begin = self.t_running = self.t_end = 0.0

    @property
    def finished(self) -> bool:
        return self.phase in (Phase.COMPLETED, Phase.FAILED)

    def set(self, phase: Phase, now: float, notice: str | None = None) -> None:
        self.phase = phase
        if phase is Phase.FAILED:
            self.error = notice
            log.error("%s", notice)
        if self.finished:
            self.t_end = now
        self.dashboard.set_phase(phase.value, notice)

    @property
    def wall_s(self) -> float:
        """The stepping's wall time, s: to its end, or to its last change while it goes on."""
        return (self.t_end or self.t_running) - self.t_running

    @property
    def began_unix_s(self) -> float:
        return time.time() - (time.monotonic() - self.t_running)


class Transport(Protocol):
    """What the coordinator needs of its service: the run's keys, sending, counters."""

    run: str
    keys: Keys
    rejected: Counter
    trace: StepTrace    # benchmark only: the timeline of the steps (runtime.transport.steptrace)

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


def plan_run(config: RunConfig, scaled, covariance: bool = True) -> tuple[dict, list]:
    """The run's decomposition and solves (filters.distributed.plan_parts) and every subsystem's
    filter as it will run: its configuration is served from them, and the next states are
    assembled from the estimates each publishes with its exchanges.  covariance: the full model's
    Qd too (the estimate's actual covariance beside the run); without it Phi and M alone, the same
    numbers, and none of the noise integral's n x n arrays."""
    parts = plan_parts(scaled, config.subsystems, config.mode, config.rate_hz, noise=covariance)
    return parts, [build_subsystem(parts, i, config.P0) for i in range(config.n_subsystems)]


class Coordinator:
    """The run's state machine: phase, services, counters; its parts beside it."""

    def __init__(self, svc: Transport, config: RunConfig, spec: RunSpec, dashboard=None,
                 state_dir: Path | None = None, prepared=None, centralized=None, attitude_out=None) -> None:
        """prepared : for an IMU run, the log prepared as the source prepares it (imu.align.Prepared):
        the attitude is reported from it and the contracted estimate (a live stream's: its first
        samples, the mechanization continued from its spool as the run goes); centralized : the
        centralized filter's own process (runtime.services.reference.CentralizedProcess) the speedup is
        measured against, or None (no speedup figures); attitude_out : where an IMU run's attitude
        goes while aligning (runtime.transport.attitudeout.AttitudeOut), or None."""
        self.svc = svc
        self.config = config
        self.spec = spec
        check_record_size(config)
        self.dashboard = dashboard if dashboard is not None else NullDashboard()
        scaled = config.system.scaled()
        self.S = config.system.state_scale
        # the estimate's actual error covariance as the run goes: an IMU run's attitude 1 sigma, the
        # dashboard's bands; either keeps the centralized trajectory beside the run
        covariance_in_run = self.dashboard.active or prepared is not None
        self.parts, self.filters = plan_run(config, scaled, covariance=covariance_in_run)
        parts, self.dec = self.parts, self.parts["decomposition"]
        self.gains = GainPhase(config, self.dec, parts) if config.mode == "fixed" else None
        self.K_fixed = self.gains.K_fixed if self.gains is not None else None
        self.N = config.system.measurement_scale
        self.check = CheckKind.of(config.check_every, covariance_in_run)
        self.steps = StepAssembler(config, parts, NextStates.of(self.filters), self.K_fixed, self.check,
                                   track_covariance=covariance_in_run, keep_measurements=prepared is not None,
                                   state_dir=state_dir, records_window=bool(spec.latency_window))
        self.attitude = AttitudeTracker(prepared, spec, self.steps, self.S, attitude_out) \
            if prepared is not None else None
        self.feed = DashboardFeed(self.dashboard, self.steps, self.attitude, scaled.C, self.S, self.N) \
            if self.dashboard.active else None
        self.after_ack = AfterAck(self.steps, self.feed, self.attitude, self.dashboard.every if self.feed else 1,
                                  spec.latency_window, config.steps)
        self.timings = CentralizedTimings(centralized)
        self.K = config.n_subsystems
        self.state_file = StateFile(state_dir, svc.run, spec, config.steps) if state_dir is not None else None
        self.roster = ServiceRoster(self.K)
        self.pacing = Pacing(spec.step_timeout_s)
        self.run_phase = RunPhase(self.dashboard)
        self.integrity: list[str] = []   # conflicting messages seen: the run cannot be trusted
        self.ended_early: str | None = None   # a live run told to end (Ctrl-C): why, and where
        self.cpu = SteppingCpu()          # this process's CPU while the run steps (the report's process_cpu_ms)

    # ---------------------------------------------------------------- the parts' state, read through
    @property
    def step(self) -> int:
        return self.steps.step

    # ---------------------------------------------------------------- phases
    @property
    def phase(self) -> Phase:
        return self.run_phase.phase

    @property
    def error(self) -> str | None:
        return self.run_phase.error

    @property
    def finished(self) -> bool:
        return self.run_phase.finished

    @property
    def wait_s(self) -> float:
        """How long the main loop may wait for the next message before calling tick again."""
        return 0.02 if self.phase in (Phase.WAITING, Phase.GAINS) else 0.1

    def _fail(self, now: float, why: str) -> None:
        self.run_phase.set(Phase.FAILED, now, why)

    def _send_control(self, command: wire.Command, step: int) -> None:
        self.svc.send(self.svc.keys.ack if command is wire.Command.ACK else self.svc.keys.control,
                      wire.Control(command), step)

    def begin(self, now: float, resumed: bool = False) -> None:
        """Start waiting for the services; a resumed coordinator tells them where the run stands
        (the source repeats the first unacknowledged measurement, the subsystems re-send what
        this coordinator never got)."""
        self.run_phase.t_begin = self.run_phase.t_running = now
        if resumed:
            self._start_running(now)

    def _start_running(self, now: float) -> None:
        self.cpu.begin(self.step)   # a resumed coordinator's first step is the one it resumed at
        self.run_phase.set(Phase.RUNNING, now)
        self.pacing.began(now)
        self._send_control(wire.Command.START, self.step)

    # ---------------------------------------------------------------- inputs
    def on_message(self, item: Received, now: float) -> None:
        msg = item.message
        body = msg.body
        if isinstance(body, wire.Status):
            self._on_status(msg, body, now)
        elif isinstance(body, wire.Measurement):
            self._taken(self.steps.take_measurement(msg.step, body.z, msg.t_ns), msg.sender, now)
        elif isinstance(body, wire.Estimate):
            taken = self.steps.take_estimate(msg.step - 1, msg.sender, sender_index(msg.sender), body, msg.t_ns)
            self._taken(taken, msg.sender, now)
            if taken.reason is None and self.feed is not None:
                self.feed.estimate_taken(msg.sender, msg.step, msg.t_ns)
        elif isinstance(body, wire.GainReply):
            self._on_gains(self.gains.on_reply(sender_index(msg.sender), msg.sender, body, self.phase is Phase.GAINS)
                           if self.gains is not None else GainOutcome(GainEvent.IGNORED, "late"), now)

    def _taken(self, taken: Taken, sender: str, now: float) -> None:
        """Count what a message was rejected for; a conflict fails the run (the report lists every one)."""
        if taken.conflict is not None:
            self.svc.rejected["conflict"] += 1
            self.integrity.append(taken.conflict)
            if not self.finished:
                self._fail(now, f"integrity error: {taken.conflict}")
        if taken.reason is not None:
            self.svc.rejected[taken.reason] += 1
            if taken.text:
                self.svc.log_rejection(Rejected(sender, taken.reason, taken.text))

    def _on_status(self, msg: wire.Message, body: wire.Status, now: float) -> None:
        entry = {"pid": body.pid, **body.detail}
        restarted = self.roster.status(msg.sender, body.state is wire.ServiceState.READY, entry)
        if body.state is wire.ServiceState.READY and entry.get("gain_pending") and self.gains is not None:
            self._on_gains(self.gains.on_ready(sender_index(msg.sender), restarted, self.phase is Phase.GAINS,
                                               self.phase in (Phase.RUNNING, Phase.PAUSED)), now)

    # ---------------------------------------------------------------- gain phase
    def _begin_gains(self, now: float) -> None:
        """Every service is ready: time the centralized ARE in its own process (the services idle),
        then ask every subsystem for its own gain at once (eq. 3-12 on its subsystem model)."""
        if self.timings.time_are():
            self.dashboard.speedup(self.speedup())
        self.run_phase.set(Phase.GAINS, now)
        self.pacing.progressed(now)
        self._on_gains(self.gains.begin(), now)

    def _on_gains(self, outcome: GainOutcome, now: float) -> None:
        """Send the requests the gain phase asks for, and act on what it says."""
        for i, request in outcome.requests:
            self.svc.send(self.svc.keys.gain_request(i), request, 0)
        if outcome.event is GainEvent.IGNORED:
            self.svc.rejected[outcome.text] += 1
        elif outcome.event is GainEvent.FAILED:
            self._fail(now, outcome.text)
        elif outcome.event is GainEvent.DONE:
            self.dashboard.speedup(self.speedup())
            self.run_phase.t_running = now   # the run's wall time starts with its first step, after the gain phase
            self._start_running(now)

    def on_liveliness(self, change: LivelinessChange, now: float) -> None:
        service = change.service
        if service.startswith("subsystem-"):
            self.dashboard.subsystem(service, alive=change.alive)
        gone = self.roster.liveliness(service, change.alive)
        if gone and self.phase in (Phase.RUNNING, Phase.PAUSED):
            notice = f"{service} is gone (liveliness lost) at step {self.step}"
            if self.spec.recover_timeout_s <= 0:
                self._fail(now, notice)
                return
            log.warning("%s; pausing up to %g s for it to restart", notice, self.spec.recover_timeout_s)
            self.roster.lose(service, now, self.step)
            self.run_phase.set(Phase.PAUSED, now, notice + "; waiting for it to restart")

    # ---------------------------------------------------------------- time
    def tick(self, now: float) -> list[int]:
        """Advance whatever the messages and the clock allow; returns the steps completed."""
        if self.phase is Phase.WAITING:
            self._tick_waiting(now)
            return []
        if self.phase is Phase.GAINS:
            if self.pacing.stalled(now):
                self._fail(now, f"gain phase: no gain from subsystem(s) {self.gains.missing()} within --step-timeout-s "
                                f"{self.spec.step_timeout_s:g}")
            return []
        if self.phase is Phase.PAUSED:
            self._recover(now)
        if self.phase is not Phase.RUNNING:
            return []
        done = self.steps.complete()
        completed = list(done.steps)
        for k in completed:
            self.svc.trace.mark("step completed", k)
        if completed:
            self.persist()  # before the ack: a successor never resumes behind what was acknowledged
            self.pacing.progressed(now)
            self._send_control(wire.Command.ACK, completed[-1])   # to the source: every step up to it
            self.cpu.mark(self.step)
            self.after_ack.completed(completed)
        if self.attitude is not None:
            self.attitude.publish_due()   # tried at every tick: a live stream's samples of its step may come late
        if done.failure:
            self._fail(now, done.failure)
            return completed
        self.steps.prepare()   # a beside-the-run reference's next gain, while the source sends
        if self.step >= self.config.steps:
            self.run_phase.set(Phase.COMPLETED, now)
            return completed
        if not completed and self.pacing.nudge_due(now):
            # a message was lost (or a declaration not yet known): every service handles repeats; a start
            # at the step under way means to the source what the ack of the step before does (repeat what
            # is unacknowledged), and unlike the ack it reaches a subsystem that restarted
            self._send_control(wire.Command.START, self.step)
        if self.pacing.stalled(now):
            self._fail(now, f"no progress for --step-timeout-s {self.spec.step_timeout_s:g} at step {self.step}")
        return completed

    def _tick_waiting(self, now: float) -> None:
        missing = self.roster.missing()
        if not missing:
            log.info("all %d services ready; starting %d steps", len(self.roster.expected), self.config.steps)
            self.run_phase.t_running = now
            if self.config.mode == "fixed" and self.roster.gain_pending():
                self._begin_gains(now)
            else:
                self._start_running(now)
        elif now - self.run_phase.t_begin > self.spec.ready_timeout_s:
            self._fail(now, f"not ready within --ready-timeout-s {self.spec.ready_timeout_s:g}: {missing}")

    def _recover(self, now: float) -> None:
        recovery = self.roster.recover(now, self.step, self.spec.recover_timeout_s)
        for service, gone_s in recovery.back:
            log.info("%s is back after %.2f s; resuming at step %d", service, gone_s, self.step)
        if recovery.failure:
            self._fail(now, recovery.failure)
        elif recovery.resumed:   # restarting services wait for start; everyone repeats what the last step needs
            self._start_running(now)

    def end_now(self, now: float, why: str) -> None:
        """A live run told to end (launch's Ctrl-C): complete at the last completed step, with the
        report of what it had (at least 10 steps; else the run fails saying so)."""
        if self.finished or self.ended_early:
            return
        if self.attitude is None or self.phase is not Phase.RUNNING or not self.attitude.can_end_early(self.step):
            self._fail(now, f"{why} at step {self.step} of {self.config.steps}: nothing to report")
            return
        self.ended_early = f"{why} after {self.step} of {self.config.steps} steps"
        self.steps.final_P = self.steps.recent_P[self.step]
        self.run_phase.set(Phase.COMPLETED, now)

    def settle(self) -> None:
        """After the stepping (the run completed): a live run's last samples, then the after-run check."""
        if self.phase is not Phase.COMPLETED:
            return
        if self.attitude is not None:
            failure = self.attitude.settle_live(self.step, self.steps.received_z)
            if failure:
                self._fail(time.monotonic(), failure)
                return
        self.steps.finish_check()   # the after-run check (CheckKind.AFTER), once: its differences join the records' maxima

    def waiting_for(self) -> list[str]:
        """The services whose message the current step still lacks (launch restarts one that stalls)."""
        if self.phase is not Phase.RUNNING:
            return []
        return self.steps.waiting_for()

    # ---------------------------------------------------------------- own checkpoint
    def persist(self) -> None:
        """Write this coordinator's state at the completed step (runtime.services.savedstate), so that a
        restarted coordinator resumes the run where this one stopped."""
        if self.state_file is not None:
            self.state_file.save(self.steps.saved(), self.pacing.nudges, self.roster.recoveries, self.roster.ready)

    def resume(self) -> bool:
        """Load the state a previous coordinator of this run left; True if there was one."""
        saved = self.state_file.load() if self.state_file is not None else None
        if saved is not None:
            self.steps.restore(saved)
            self.pacing.nudges = saved.nudges
            self.roster.restore(saved.ready, saved.recoveries)
            log.warning("resuming run %s at step %d from %s", self.svc.run, self.step, self.state_file.state_dir)
        return saved is not None

    # ---------------------------------------------------------------- speedup, report
    def summary(self) -> runreport.RunSummary:
        """The run as its parts hold it now, for the report (runtime.services.runreport)."""
        steps, roster, attitude = self.steps, self.roster, self.attitude
        alignment = attitude.alignment(self.step, steps.final_P, self.config.system.n_measurements) \
            if attitude is not None and not self.error and (self.step == self.config.steps or self.ended_early) else None
        clock = self.run_phase
        return runreport.RunSummary(
            run_id=self.svc.run, config=self.config, window=self.spec.window, phase=self.phase.value, error=self.error,
            integrity=tuple(self.integrity), step=self.step, final_x=steps.contracted_at(self.step) * self.S,
            records=steps.records, checked=steps.checked, check=self.check, check_note=steps.check_note,
            rejected=dict(self.svc.rejected), nudges=self.pacing.nudges, recoveries=tuple(roster.recoveries),
            ready=dict(roster.ready), done=dict(roster.done), expected=tuple(roster.expected),
            gain_phase=self.gains.figures if self.gains is not None else {}, timings=self.timings,
            wall_s=clock.wall_s, began_unix_s=clock.began_unix_s, ended=bool(clock.t_end),
            coordinator_cpu=self.cpu.figures(), ended_early=self.ended_early, alignment=alignment,
            stream_spool=self.spec.imu.path if attitude is not None and attitude.live is not None else None)

    def speedup(self) -> dict:
        """The speedup report, side by side in this run (runtime.services.runreport.speedup)."""
        return runreport.speedup(self.summary())

    def report(self, sent: tuple[int, int, int], faults: dict[str, int]) -> dict:
        """The run's JSON report; ``sent``: this coordinator's (messages, puts, bytes) (runtime.services.runreport.report)."""
        if self.phase is Phase.COMPLETED:
            self.steps.finish_check()
        return runreport.report(self.summary(), sent, faults)
