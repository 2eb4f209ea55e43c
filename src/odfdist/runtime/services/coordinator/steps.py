"""The steps of a run as the coordinator assembles them.

Each pending step's measurement and estimates, the contraction of the subsystems' next states
(x^ = V x~, paper eq. 3-15's estimate), the checks against the centralized filter
(:mod:`.check`), the subsystems' checkpoints and the bounded records.  No transport and no
clock of its own: it takes messages' bodies and returns what they did (:class:`Taken`,
:class:`StepsDone`), so it is unit-tested alone; the coordinator counts, fails and sends.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ....filters.distributed import CentralizedReference, Contraction, NextStates
from ...transport import wire
from ...transport.keys import subsystem_name
from ...run.runconfig import RunConfig
from ..savedstate import NO_REFERENCE, SavedState
from ..steprecords import StepRecord, StepRecords
from .check import CheckKind, CheckLog, check_after

TIMED_STEPS = 200   # measurements kept for timing the centralized filter's step after the run


@dataclass(frozen=True)
class Taken:
    """What one message did: ``reason`` None where it was taken, else the rejection counted
    (late, duplicate, window, step, field); ``conflict`` where it differs from what came first
    for the same step (the run fails: a forgery or a service gone wrong)."""

    reason: str | None = None
    conflict: str | None = None
    text: str = ""


@dataclass(frozen=True)
class StepsDone:
    """The steps one call completed, in order, and why the run cannot go on (None: it can)."""

    steps: tuple[int, ...] = ()
    failure: str | None = None


class StepAssembler:
    """The run's steps between the messages and the contracted estimate.

    ``step``: every estimate of x^_step is complete, x^_(step + 1) is awaited;
    ``reference_step``: the measurements are in (and a beside-the-run reference has stepped)
    through z_(reference_step - 1).  All vectors in the system's scaled coordinates except the
    measurements as received (``z``, the system's units, ``N`` its scale)."""

    def __init__(self, config: RunConfig, parts: dict, next_states: NextStates, K_fixed: np.ndarray | None,
                 check: CheckKind, track_covariance: bool, keep_measurements: bool, state_dir: Path | None,
                 records_window: bool = False) -> None:
        """track_covariance : keep the actual error covariance of the last steps (``recent_P``;
        needs the reference beside the run); keep_measurements : keep every measurement received
        (an IMU run: the Kalman filter beside the ODF at the end)."""
        self.config = config
        self.parts = parts
        self.dec = parts["decomposition"]
        self.model, self.B = parts["model"], parts["B"]
        self.contract = Contraction.of(self.dec.V)   # a state held by k subsystems: the mean of its k copies
        self.next_states = next_states
        self.K_fixed = K_fixed
        self.N = config.system.measurement_scale
        self.K = config.n_subsystems
        self.check = check
        self.check_every = config.check_every
        self.checked = 0
        self.track_covariance = track_covariance
        self.reference = CentralizedReference(parts, config.P0, track_covariance=track_covariance, K=K_fixed) \
            if check is CheckKind.BESIDE else None
        self.log = CheckLog(config.system.n_states, config.system.n_measurements, state_dir) \
            if check is CheckKind.AFTER else None
        self.check_note: str | None = None   # why the after-run check covers fewer steps than the run
        self.step = 0
        self.reference_step = 0
        self.pending: dict[int, StepRecord] = {}
        self.records = StepRecords(config.system.n_states, config.system.n_measurements, wire.STEP_WINDOW + 16)
        self.records.keep_window = records_window
        self.received_z: list[np.ndarray] | None = [] if keep_measurements else None
        self.timed_z: list[np.ndarray] = []   # the first measurements (scaled), for the centralized step timing
        self.final_P: np.ndarray | None = None
        self.recent_P: dict[int, np.ndarray] = {}   # the actual covariance of the steps in flight (track_covariance)
        # each subsystem's states at the last completed step (what a restarted one resumes from)
        self.checkpoints = {i: (0, np.zeros(len(config.subsystems[i - 1]))) for i in range(1, self.K + 1)}

    # ---------------------------------------------------------------- messages
    def _beyond(self, k: int) -> Taken | None:
        """A message for a step past the run's last, or more than STEP_WINDOW ahead: not buffered."""
        if k >= self.config.steps or k > self.step + wire.STEP_WINDOW:
            return Taken("step" if k >= self.config.steps else "window")
        return None

    def take_measurement(self, k: int, z: np.ndarray, t_ns: int) -> Taken:
        beyond = self._beyond(k)
        if beyond is not None:
            return beyond
        rec = self.pending.get(k)
        recent = self.step - self.records.capacity < k < self.step
        known = rec.z if rec is not None and rec.z is not None else (
            self.records.measured[self.records.row(k)] if recent else None)
        if known is not None:
            conflict = None if np.array_equal(known, z) else f"two different measurements for step {k}"
            return Taken("duplicate" if k >= self.step else "late", conflict)
        rec = self.pending.setdefault(k, StepRecord())
        rec.z, rec.t_measurement_ns = z, t_ns
        self.advance_reference()
        return Taken()

    def take_estimate(self, k: int, sender: str, sender_index: int, body: wire.Estimate, t_sent_ns: int) -> Taken:
        """The estimate of x^_(k+1) from subsystem ``body.index`` (sent by ``sender``)."""
        index = body.index
        n_i = len(self.config.subsystems[index - 1]) if 1 <= index <= self.K else -1
        if n_i < 0 or sender_index != index or body.own.shape != (n_i,) or \
                body.sent.shape != (self.next_states.sent_sizes[index - 1],):
            return Taken("field", text=f"estimate index {index!r} / shapes {body.own.shape}, {body.sent.shape} "
                                       "do not fit")
        if k < self.step:
            return Taken("late")
        beyond = self._beyond(k)
        if beyond is not None:
            return beyond
        rec = self.pending.setdefault(k, StepRecord())
        if index in rec.estimates:
            first = rec.estimates[index]
            same = np.array_equal(first.own, body.own) and np.array_equal(first.sent, body.sent)
            return Taken("duplicate", None if same else f"two different estimates from {sender} for step {k}")
        rec.estimates[index] = body
        rec.t_estimate_sent_ns, rec.t_estimate_in_ns = t_sent_ns, time.time_ns()
        if body.gain.size:
            rec.gains[index] = body.gain
        return Taken()

    def advance_reference(self) -> None:
        """Take the measurements in order as far as they have come (and step a beside-the-run
        reference on them, before the subsystems' estimates arrive)."""
        records = self.records
        while self.reference_step < self.config.steps:
            rec = self.pending.get(self.reference_step)
            if rec is None or rec.z is None:
                return
            k = self.reference_step
            reference = self.reference
            if reference is not None:
                records.centralized[records.row(k + 1)] = reference.step(rec.z / self.N)
            records.measured[records.row(k)] = rec.z
            if self.received_z is not None:
                self.received_z.append(np.array(rec.z))
            if len(self.timed_z) < TIMED_STEPS:
                self.timed_z.append(rec.z / self.N)
            self.reference_step = k + 1
            if reference is not None and reference.P is not None:
                if self.reference_step == self.config.steps:
                    self.final_P = reference.P.copy()
                if self.track_covariance:
                    self.recent_P[self.reference_step] = reference.P.copy()
                    self.recent_P.pop(self.reference_step - 2 * wire.STEP_WINDOW - 2, None)

    def prepare(self) -> None:
        """Off the step's path (after the acknowledgement): a beside-the-run reference's next gain."""
        if self.reference is not None:
            self.reference.prepare()

    # ---------------------------------------------------------------- steps
    def complete(self) -> StepsDone:
        """Finish every step whose measurement and K estimates are in: contract, check, record."""
        done = []
        records = self.records
        while self.step < self.config.steps:
            rec = self.pending.get(self.step)
            if rec is None or rec.z is None or len(rec.estimates) < self.K or self.reference_step <= self.step:
                break
            k = self.step
            estimates = [rec.estimates[i] for i in range(1, self.K + 1)]
            local = self.next_states.assemble([e.own for e in estimates], [e.sent for e in estimates])
            x = self.contract(np.concatenate(local))   # x^ = V x~
            for i, x_i in enumerate(local, start=1):
                self.checkpoints[i] = (k + 1, x_i)
            if self.check is CheckKind.SAMPLED and k % self.check_every == 0:
                failure = self._check_one_step(k, rec)   # before x^_(k+1) takes a ring row
                if failure:
                    return StepsDone(tuple(done), failure)
            records.contracted[records.row(k + 1)] = x
            if self.log is not None:
                self.log.append(rec.z / self.N, x)
            if self.compared_in_run(k):
                records.compare(k + 1)
                self.checked += 1
            if rec.t_measurement_ns:
                t_ns, sent_ns, in_ns = time.time_ns(), rec.t_estimate_sent_ns, rec.t_estimate_in_ns
                records.latency((t_ns - rec.t_measurement_ns) / 1e6,
                                ((sent_ns - rec.t_measurement_ns) / 1e6, (in_ns - sent_ns) / 1e6, (t_ns - in_ns) / 1e6))
            del self.pending[k]
            self.step += 1
            done.append(k)
        return StepsDone(tuple(done))

    def compared_in_run(self, k: int) -> bool:
        """Whether step k is compared as the run goes (beside, or a sampled step)."""
        return self.check is CheckKind.BESIDE or (self.check is CheckKind.SAMPLED and k % self.check_every == 0)

    def _check_one_step(self, k: int, rec: StepRecord) -> str | None:
        """--check N: the centralized eq. (3-15) update from the contracted prior x^_k,
        x^_(k+1) = Phi x^_k + B K_E,k (z_k - C x^_k), K_E,k = V blockdiag(K~_i,k) U (the subsystems'
        time-varying gains of step k, attached to their estimates; the fixed gain this coordinator
        solved itself), stored as the centralized estimate of step k + 1.  Returns why it cannot."""
        prior = self.contracted_at(k) if k else np.zeros(self.config.system.n_states)
        if self.config.mode == "fixed":
            K = self.K_fixed
        else:
            if len(rec.gains) < self.K:
                return f"step {k}: a checked step without every subsystem's gain (from {sorted(rec.gains)})"
            K = self.dec.contract_gain([rec.gains[i] for i in range(1, self.K + 1)])
        nu = rec.z / self.N - self.model.C @ prior
        self.records.centralized[self.records.row(k + 1)] = self.model.Phi @ prior + self.B @ (K @ nu)
        return None

    def finish_check(self) -> None:
        """The after-run check (CheckKind.AFTER), once (the log is let go of after it): the
        centralized trajectory from z_0 over the logged steps, folded into the records' maxima;
        nothing for the other kinds."""
        if self.log is None:
            return
        reference = CentralizedReference(self.parts, self.config.P0, K=self.K_fixed)
        self.checked = check_after(self.log, reference, self.records.fold)
        self.log.close()
        self.log = None

    def waiting_for(self) -> list[str]:
        """The services whose message the current step still lacks: the source where its
        measurement is not in, else the subsystems whose estimate is not."""
        rec = self.pending.get(self.step)
        if rec is None or rec.z is None:
            return ["source"]
        return [subsystem_name(i) for i in range(1, self.K + 1) if i not in rec.estimates]

    def contracted_at(self, k: int) -> np.ndarray:
        """The contracted estimate x^_k (scaled), for one of the last ``records.capacity`` steps."""
        return self.records.contracted[self.records.row(k)]

    def centralized_at(self, k: int) -> np.ndarray:
        return self.records.centralized[self.records.row(k)]

    def saved(self) -> dict:
        """What of the steps a restarted coordinator resumes from (savedstate.SavedState's fields),
        the after-run check's rows flushed to disk first."""
        if self.log is not None:
            self.log.flush()
        records = self.records
        return {"step": self.step, "reference_step": self.reference_step,
                "reference": self.reference.state() if self.reference is not None else NO_REFERENCE,
                "checkpoints": self.checkpoints, "records": records.arrays(),
                "records_meta": {"max_abs_diff": records.max_abs_diff, "max_rel_diff": records.max_rel_diff,
                                 "latency_seen": records.latencies.seen},
                "received_z": None if self.received_z is None else
                np.array(self.received_z).reshape(-1, self.config.system.n_measurements)}

    def restore(self, saved: SavedState) -> None:
        """Resume at ``saved.step``: the reference, checkpoints and records as they were; the
        measurements the reference had used beyond it pending again; the after-run check's log
        cut to the steps before it."""
        if self.reference is not None:
            self.reference.restore(saved.reference)
        self.checkpoints = saved.checkpoints
        self.records.restore(saved.records, saved.records_meta)
        if self.received_z is not None:
            self.received_z = list(saved.received_z if saved.received_z is not None else
                                   np.zeros((0, self.config.system.n_measurements)))
        step, reference_step = saved.step, saved.reference_step
        self.step, self.reference_step = step, reference_step
        for k in range(step, reference_step):
            self.pending[k] = StepRecord(z=np.array(self.records.measured[self.records.row(k)]))
        if self.log is not None and not self.log.truncate(step):
            self.check_note = f"the check log held {self.log.rows} of the {step} steps done before the restart"
            self.log.close()
            self.log = None
