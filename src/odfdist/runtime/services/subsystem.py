"""``odfdist subsystem --index I``: one overlapped subsystem filter.

At start-up it fetches its own configuration from the coordinator (its blocks, its own
model and prior covariance: runconfig.SubsystemSetup, never the full system's matrices) and
solves its own gain (fixed mode) or prepares its own covariance recursion (time-varying mode).
Every step k it waits for z_k, computes its innovation and correction, publishes to each
neighbour the contribution that one adds to its next states (compensation and correction,
:mod:`odfdist.filters.distributed`) and to the coordinator its estimate (its own advance and
the contributions it sent, from which the coordinator assembles its next states), then waits
for its neighbours' contributions and advances its states.  Messages are buffered by step; a
duplicate or a late message is rejected and counted.  After the run it times its own step arithmetic as the coordinator
times the centralized filter's (a loop of TIMED_STEPS), so the two compare like with like.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, replace

import numpy as np

from ...errors import InputError
from ...filters.riccati import load_lapack
from ...model.checks import check_int
from ..transport import wire
from ..transport.keys import sender_index, subsystem_name
from ..run.runconfig import SubsystemSetup
from ..transport.processstats import Reservoir, SteppingCpu, max_rss_mb, rss_mb
from ..transport.faults import hang_here, hang_step
from ..transport.service import Received, Rejected, Service, ServiceError, open_service
from ..transport.options import ServiceOptions
from .subsystemgains import answer_gain_request, prepare_own_gain, serve_gains, solve_gain

log = logging.getLogger("odfdist")
HISTORY = 8          # steps of sent messages kept for re-sending
TIMED_STEPS = 200    # steps of the own arithmetic timed after the run (as the centralized filter's)
TIMED_BUDGET_S = 1.0  # ... or fewer, where they would take longer (the coordinator waits for the final counters)
RESEND_S = 0.1       # a step's messages are re-sent at most this often
READY_REPEAT_S = 1.0
BUNDLE_STEPS = 4     # estimates held at most while measurements are queued (one delivery for them)
HOLD_S = 0.005       # ... and at most this long, should the neighbours' exchanges be slow to come


class SubsystemService:
    def __init__(self, svc: Service, config: SubsystemSetup, index: int, setup_time_s: float = 0.0) -> None:
        """setup_time_s : how long building the filter from its configuration took, s."""
        if config.index != index:
            raise ServiceError(f"--index: the coordinator's configuration is for subsystem {config.index}, not {index}")
        self.svc = svc
        self.config = config
        self.index = index
        self.N = config.measurement_scale
        # the gain (fixed mode) is solved when the coordinator asks, all subsystems at once
        self.own_model = config.model
        self.filter = config.filter
        self.setup_time_s = setup_time_s
        self.gain_time_s: float | None = None
        self.step = 0
        self.measurements: dict[int, np.ndarray] = {}
        self.exchanges: dict[int, dict[int, np.ndarray]] = {}   # step -> {sender: contribution}
        self.own: np.ndarray | None = None   # the current step's own advance, once its correction is made
        self.inbound = {j + 1 for j in self.filter.inbound_from}
        self.inbound_order = sorted(self.inbound)
        keys = svc.keys
        self.exchange_keys = {o.to: keys.exchange(o.to + 1, index) for o in self.filter.outbound}
        self.estimate_key = keys.estimate(index)
        self.sent: dict[int, list[tuple[str, wire.Body, int]]] = {}   # step -> (key, body, step) published
        self.resent: dict[int, float] = {}   # step -> monotonic time of its last re-send
        self.used: dict[int, np.ndarray] = {}  # the last HISTORY measurements used (scaled), to tell conflicts
        self.compute = ComputeTimes()
        self.cpu = SteppingCpu()
        self.own_variances = np.zeros(0)

    @property
    def gain_pending(self) -> bool:
        return self.config.mode == "fixed" and self.filter.K_fixed is None

    def solve_own_gain(self) -> wire.GainReply:
        """Solve this subsystem's ARE (eq. 3-12 on A~_ii, G~_i, C~_i, R~_i) and keep the gain; the
        reply carries its own steady-state variances (for the weighted design's overlap weights)."""
        reply = solve_gain(self.own_model, f"subsystem {self.index} of {self.config.n_subsystems}")
        if not reply.error:
            self.filter.set_gain(reply.K)
            self.gain_time_s = reply.solve_time_s
            self.own_variances = reply.variances
        return reply

    def apply_gain(self, body: wire.GainRequest) -> wire.GainReply:
        """The structured design: apply the rows the coordinator computed (K~_i, scaled)."""
        try:
            self.filter.set_gain(np.array(body.K))
        except InputError as exc:
            return wire.GainReply(body.job, np.zeros((0, 0)), 0.0, 0.0, 0.0, str(exc))
        self.gain_time_s = 0.0
        return wire.GainReply(body.job, body.K, 0.0, 0.0, 0.0, "")

    def apply_weights(self, body: wire.GainRequest) -> wire.GainReply:
        """The weighted design: this subsystem's overlap weights from its own variances and the
        complete holders' summed information of its states (filters.structured.subsystem_weights)."""
        from ...filters.structured import own_weights

        if self.own_variances.size == 0:   # restarted: its own gain first
            reply = self.solve_own_gain()
            if reply.error:
                return replace(reply, job=body.job)
        if body.information.shape != (self.config.n_states,):
            return wire.GainReply(body.job, np.zeros((0, 0)), 0.0, 0.0, 0.0,
                                  f"weights: information of shape {body.information.shape} (or no own gain yet)")
        f = self.filter
        weights = own_weights(f.state_idx, self.config.complete, f.inv_multiplicity, self.own_variances,
                              body.information)
        self.filter.inv_multiplicity = weights
        return wire.GainReply(body.job, self.filter.K_fixed, 0.0, 0.0, 0.0, "", weights)

    @property
    def state_names(self) -> list[str]:
        return list(self.config.state_names)

    def restore(self, msg: wire.Message) -> None:
        """Start (or restart) from the coordinator's checkpoint: the states at its last completed step."""
        P = msg.body.P if self.config.mode == "time-varying" else None
        if P is not None and P.size == 0:
            P = self.replay_covariance(msg.step)
        try:
            self.filter.restore(msg.body.x, P)
        except ValueError as exc:
            raise ServiceError(f"checkpoint from the coordinator does not fit subsystem {self.index}: {exc}") from None
        self.step = msg.step
        self.own = None
        self.measurements = {k: v for k, v in self.measurements.items() if k >= self.step}
        self.sent = {k: v for k, v in self.sent.items() if k >= self.step - HISTORY}
        if self.step:
            log.info("resuming from the coordinator's checkpoint at step %d", self.step)

    def replay_covariance(self, step: int) -> np.ndarray:
        """Time-varying mode: this subsystem's prior covariance at ``step``, by its own recursion from
        P0 (it does not depend on the measurements), for a checkpoint that carries none (a run
        without the coordinator's centralized trajectory, --check N or off)."""
        from ...filters.discrete import SubsystemKalman

        kalman = SubsystemKalman(self.filter.kalman.model, self.config.P0.copy())
        for _ in range(step):
            kalman.advance(kalman.gain())
        return kalman.P

    def accept(self, msg: wire.Message) -> None:
        """Buffer a measurement or exchange by step; reject (and count) duplicates and late ones.

        A repeated measurement means some peer or the coordinator missed something (the
        coordinator repeats its last control message when a step makes no progress, and the source
        then repeats every unacknowledged measurement): the filter re-sends what it sent for the
        step it is at and the one before, and for the repeated step and the one before where it
        has used that one already; the receivers drop what they already have.  Its own steps too,
        because the estimates go out before the exchanges are in: the coordinator may complete
        step k while this filter and its neighbours still wait for each other's lost step-k
        exchanges, and the step it then nudges, k + 1, is one they have not reached (no filter can
        be further behind: its estimate of k + 1 needs its step k done).  Only a repeated
        measurement triggers re-sending, so re-sent messages never trigger more.
        """
        body = msg.body
        k = msg.step
        if k > self.step + wire.STEP_WINDOW:
            self._reject("window", f"{body.TYPE} for step {k}, {wire.STEP_WINDOW}+ steps ahead of step {self.step}")
            return
        if isinstance(body, wire.Measurement):
            z = body.z / self.N
            consumed = k < self.step or (k == self.step and self.own is not None)
            known = self.measurements.get(k, self.used.get(k))
            if known is not None and not np.array_equal(known, z):
                self._reject("conflict", f"two different measurements for step {k}")
                return
            if consumed or k in self.measurements:
                self._reject("duplicate" if not k < self.step else "late",
                             f"measurement for step {k}: {'already used' if consumed else 'duplicate'} "
                             f"(now at step {self.step})")
                for step in sorted({k - 1, k, self.step - 1, self.step} if consumed else {self.step - 1, self.step}):
                    self.resend(step)
                return
            self.measurements[k] = z
            return
        sender = sender_index(msg.sender)
        if sender not in self.inbound or body.to != self.index:
            self._reject("sender", f"exchange from {msg.sender!r} to {body.to!r}: not a peer of {self.svc.name}")
            return
        if k < self.step:
            self._reject("late", f"exchange for step {k} from {msg.sender}: late (now at step {self.step})")
            return
        slot = self.exchanges.setdefault(k, {})
        if sender in slot:
            differs = not np.array_equal(slot[sender], body.contribution)
            self._reject("conflict" if differs else "duplicate",
                         f"exchange for step {k} from {msg.sender}: {'different from the first' if differs else 'duplicate'}")
            return
        slot[sender] = body.contribution

    def _reject(self, reason: str, text: str) -> None:
        """Count and log (rate-limited) a message not used; a conflict is reported to the coordinator
        in this service's counters and fails the run there."""
        self.svc.rejected[reason] += 1
        self.svc.log_rejection(Rejected(self.svc.name, reason, text))

    def resend(self, k: int) -> None:
        """Publish again what this filter sent for step k (kept for the last HISTORY steps), at most
        once per RESEND_S for a step, so that repeats cannot make this service amplify a flood."""
        now = time.monotonic()
        if now - self.resent.get(k, -1e9) < RESEND_S:
            return
        self.resent[k] = now
        self.svc.flush()   # what is held goes out before the repeats
        for key, body, step in self.sent.get(k, []):
            self.svc.send(key, body, step)

    def publish(self, k: int, key: str, body: wire.Body, step: int, defer: bool = False) -> None:
        """Send (or hold, ``defer``: Service.send), and keep what was sent for step k for re-sending
        (the last HISTORY steps)."""
        self.svc.send(key, body, step, defer)
        self.sent.setdefault(k, []).append((key, body, step))

    def progress(self) -> bool:
        """Do whatever the buffered messages allow; True if a step was completed."""
        f = self.filter
        k = self.step
        if self.own is None and k in self.measurements:
            self.cpu.begin(k)
            t0, put0 = time.thread_time(), self.svc.put_cpu_s
            z = self.measurements.pop(k)
            self.used[k] = z
            self.used.pop(k - HISTORY, None)
            xc = f.stacked(f.correction(f.innovation(z)))
            sent = f.sent(xc)
            # the estimate goes out first, the exchanges after it: the coordinator adds the contributions
            # itself (filters.distributed.NextStates), so the latency waits for neither the exchanges'
            # puts nor their trip; the neighbours need them only for step k + 1
            self.own = f.own_advance(xc)
            every = self.config.check_every
            checked = f.mode == "time-varying" and every > 1 and k % every == 0   # the coordinator checks it
            gain = f.current_gain() if checked else np.zeros((0, 0))
            # held while further measurements are queued (should_flush): the coordinator takes a few
            # steps' estimates in one delivery; the neighbours' exchanges cannot wait and go at once
            self.publish(k, self.estimate_key, wire.Estimate(self.index, self.own, sent, gain), k + 1, defer=True)
            if self.should_flush():
                self.svc.flush()
            for j, contribution in f.contributions(sent):
                self.publish(k, self.exchange_keys[j], wire.Exchange(j + 1, contribution), k)
            self.svc.trace.mark("exchanges sent", k)
            # time-varying mode: the covariance step and the next gain once the messages are out, while
            # the neighbours' contributions travel (it does not depend on them)
            f.after_send()
            self.svc.trace.mark("covariance step done", k)
            self.compute.add_first(time.thread_time() - t0, self.svc.put_cpu_s - put0)
        if self.own is None:
            return False
        slot = self.exchanges.get(k, {})   # none to wait for where no subsystem sends to this one
        if len(slot) != len(self.inbound):
            return False
        t0 = time.thread_time()
        f.finish(self.own, [slot[j] for j in self.inbound_order])
        self.svc.trace.mark("step finished", k)
        self.exchanges.pop(k, None)
        self.own = None
        self.sent.pop(k - HISTORY, None)
        self.resent.pop(k - HISTORY, None)
        self.compute.add_second(time.thread_time() - t0)
        self.step = k + 1
        self.cpu.mark(self.step)
        return True

    def should_flush(self) -> bool:
        """Whether the estimates held go out now: BUNDLE_STEPS are held, or the measurement of the next
        step to begin is not here (lock-step, or the queue drained: this filter's next wait is for the
        source, and the coordinator must not wait for its neighbours' exchanges as well)."""
        upcoming = self.step + 1 if self.own is not None else self.step
        return self.svc.deferred >= BUNDLE_STEPS or upcoming not in self.measurements

    def time_own_steps(self) -> float | None:
        """Median time, ms, of this subsystem's whole step arithmetic (innovation, correction,
        contributions, advance, and in time-varying mode the covariance step and next gain) over
        TIMED_STEPS steps back to back (fewer where they pass TIMED_BUDGET_S) on a copy of its
        filter after the run, as the coordinator times the centralized filter's step: the
        like-for-like figure of the critical path.  In this thread's CPU time, because every
        subsystem times itself at once and K of them may share fewer cores (CPU time is what a
        core of its own would take).  The inbound contributions are zeros (the cost does not
        depend on their values).  None before any measurement arrived."""
        import copy

        if not self.used:
            return None
        f = copy.deepcopy(self.filter)
        if f.mode == "fixed" and f.K_fixed is None:
            return None
        zs = list(self.used.values())
        received = [np.zeros(f.n_states)] * len(self.inbound)
        budget_end = time.perf_counter() + TIMED_BUDGET_S
        times: list[float] = []
        while len(times) < TIMED_STEPS and (len(times) < 2 or time.perf_counter() < budget_end):
            t0 = time.thread_time()
            f.whole_step(zs[len(times) % len(zs)], received)
            times.append(time.thread_time() - t0)
        return 1e3 * float(np.median(times))


class ComputeTimes:
    """This service's own compute time per step, s of this thread's CPU time (what a core of its
    own would take): from taking z_k to the estimate and exchanges sent (correction,
    contributions, own advance) and, in time-varying mode, the covariance step after them, plus
    from the last inbound exchange to its next states; waiting for messages excluded, and the
    Zenoh puts (all in the first part) counted apart (``puts``: the transport's share, in this
    thread).  Bounded reservoirs."""

    CAPACITY = 4096

    def __init__(self) -> None:
        self.first = self.first_put = 0.0
        self.steps = Reservoir(self.CAPACITY)
        self.puts = Reservoir(self.CAPACITY)

    def add_first(self, seconds: float, put_s: float) -> None:
        self.first, self.first_put = seconds - put_s, put_s

    def add_second(self, seconds: float) -> None:
        self.steps.add(self.first + seconds)
        self.puts.add(self.first_put)

    def median_ms(self) -> float | None:
        return 1e3 * float(np.median(self.steps.samples)) if self.steps.samples else None

    def put_median_ms(self) -> float | None:
        return 1e3 * float(np.median(self.puts.samples)) if self.puts.samples else None


@dataclass(frozen=True)
class SubsystemSpec:
    """index : the subsystem this service filters, 1 .. K of the run's decomposition;
    gains_only : serve the bench's gain requests instead of joining a run (no configuration);
    tuned : large temporaries on the C heap and SCHED_BATCH for the solving thread (runtime/services/tuning.py);
    cpu : run on this CPU only; motion : a subsystem of a moving-base run (runtime.services.motionsubsystem)."""

    index: int
    gains_only: bool = False
    tuned: bool = False
    cpu: int | None = None
    motion: bool = False

    def __post_init__(self) -> None:
        check_int(self.index, "--index", minimum=1)
        if self.cpu is not None:
            check_int(self.cpu, "--cpu", minimum=0)


def run_subsystem(session, options: ServiceOptions, spec: SubsystemSpec, stop_event: threading.Event) -> int:
    index = spec.index
    svc = Service(subsystem_name(index), options.run_id, session, stop_event, options.key)
    svc.subscribe(svc.keys.control, wire.Control, max_bytes=1024)
    if spec.motion:
        from .motionsubsystem import run_motion_subsystem

        return run_motion_subsystem(svc, index, stop_event)
    if spec.gains_only:
        svc.subscribe(svc.keys.gain_request(index), wire.GainRequest)
        load_lapack()
        return serve_gains(svc, index, stop_event)
    svc.subscribe(svc.keys.gain_request(index), wire.GainRequest, max_bytes=4096)   # the run's: no model
    msg = svc.query(svc.keys.subsystem_config(index), wire.SubsystemConfig, options.config_timeout_s,
                    "configuration", refusal_is_final=True)
    t0 = time.perf_counter()
    config = SubsystemSetup.from_message(msg)
    sub = SubsystemService(svc, config, index, time.perf_counter() - t0)
    prepare_own_gain(config.mode, sub.filter.n_states)
    m, n_i = config.n_measurements, sub.filter.n_states
    sub.restore(svc.query(svc.keys.checkpoint(index), wire.Checkpoint, options.config_timeout_s, "checkpoint"))
    svc.subscribe(svc.keys.measurement, wire.Measurement, shapes=lambda: {"z": (m,)})
    svc.subscribe(svc.keys.exchange(index), wire.Exchange, shapes=lambda: {"contribution": (n_i,)})
    token = svc.declare_alive()

    def ready() -> dict:
        return {"states": sub.state_names, "gain_time_s": sub.gain_time_s, "gain_pending": sub.gain_pending,
                "setup_time_s": sub.setup_time_s, "index": index, "step": sub.step,
                "peers": sorted(sub.inbound), "max_rss_mb": max_rss_mb()}

    svc.send_status(wire.ServiceState.READY, ready())
    last_ready = time.monotonic()
    log.info("ready: %d states %s, set up in %.3g s", len(sub.state_names), sub.state_names, sub.setup_time_s)
    started = False
    hang = hang_step()
    while not stop_event.is_set():
        item = svc.next_message(HOLD_S if svc.deferred else 0.5)
        if item is None:   # progress() holds an estimate only while the next measurement is here: a stall
            svc.flush()
        if not started and time.monotonic() - last_ready > READY_REPEAT_S:
            svc.send_status(wire.ServiceState.READY, ready())  # until the coordinator starts the run
            last_ready = time.monotonic()
        if not isinstance(item, Received):
            continue
        msg = item.message
        if isinstance(msg.body, wire.Control):
            if msg.body.command is wire.Command.STOP:
                break
            if sub.gain_pending:   # restarted, or a resumed coordinator: no gain phase for this one
                if config.design != "paper":
                    continue           # the coordinator sends this design's gain request; until then wait
                reply = sub.solve_own_gain()
                if reply.error:
                    raise ServiceError(reply.error)
            started = True   # start, or an ack: the run is under way (a restarted subsystem joined it)
        elif isinstance(msg.body, wire.GainRequest):
            answer_gain_request(svc, index, msg, sub)
            continue
        else:
            sub.accept(msg)
        if started:
            while sub.progress():
                if hang is not None and sub.step >= hang:
                    svc.flush()
                    hang_here(stop_event)
    svc.flush()
    svc.send_status(wire.ServiceState.DONE, {**svc.counters(), "step": sub.step, "gain_time_s": sub.gain_time_s,
                                             "step_compute_ms": sub.compute.median_ms(),
                                             "step_put_ms": sub.compute.put_median_ms(),
                                             "step_arith_ms": sub.time_own_steps(),
                                             "max_rss_mb": max_rss_mb(), "rss_mb": rss_mb(), **sub.cpu.figures()})
    token.undeclare()
    return 0


def main(options: ServiceOptions, spec: SubsystemSpec) -> int:
    from .tuning import batch_scheduling, heap_for_large_arrays, pin_to_cpu

    if spec.tuned:
        heap_for_large_arrays()
    if spec.cpu is not None:
        pin_to_cpu(spec.cpu)  # before the session, so that its threads stay on this CPU too
    with open_service("subsystem", options, log_name=subsystem_name(spec.index)) as (session, stop):
        if spec.tuned:
            batch_scheduling()  # this (solving) thread only; the session's threads exist already
        return run_subsystem(session, options, spec, stop)
