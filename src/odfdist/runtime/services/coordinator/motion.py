"""The coordinator of a moving-base run (``launch --imu IMU --gnss GNSS``): the alignment in motion
with its ODF gain computed by the subsystem processes.

The coordinator reads and checks both logs, runs the first pass (the Kalman filter, in process:
where the model is taken), the coarse alignment, the mechanization and the actual covariance P
(imu.motion.driver.align_in_motion, the code ``align --gnss`` runs); its gain source is
:class:`SubsystemGains`, which hands each GNSS epoch to the subsystems (wire.MotionEpoch: their
blocks of every filter step's error model since the last fix, eq. 3-10, and of the fix's H and
R) and contracts their own gains (wire.MotionGain: K~_i, P~_i) into K_E = V blockdiag(K~_i) U
(eq. 3-13).  While heading hypotheses are alive (imu.motion.bank) each is a Kalman filter in the
coordinator and no epoch is sent; where they come down to one the subsystems start again from
that filter's covariance (the next epoch carries P~_i).  It keeps each subsystem's last P~_i, so a restarted one (it answers "no
covariance") is sent the epoch again with it; an epoch with an answer missing is published again
every NUDGE_S and fails the run after --step-timeout-s (and --recover-timeout-s, the wait for a
restarted service, which launch sets with --restart) naming the subsystem.

After the run it checks itself against an independent computation: the same alignment in this
process with the ODF's gain from the expanded system's one Kalman recursion
(imu.motion.gains.ExpandedGains: eq. 3-11 and 3-12 on x~ = T x, the standard-form update; not
the subsystems' code) must give the same contracted gain at every epoch and the same attitude
and 1 sigma at every step to EXACT_TOL; the Kalman filter on the same logs runs beside it (the
optimal filter, and the centralized arithmetic the speedup is judged by).  docs/design.md,
"Moving-base runs over the network", is the protocol.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ....imu.motion.gains import SUBSYSTEMS, ExpandedGains, OdfStructure
from ....imu.motion.states import STATES
from ...run.events import ProgressEvent, emit
from ...run.spec import RunSpec
from ...transport import wire
from ...transport.keys import sender_index, subsystem_name
from ...transport.options import ServiceOptions
from ...transport.processstats import max_rss_mb
from ...transport.service import Received, Rejected, Service, ServiceError, open_service
from ..motiondashboard import NULL_BOARD, serving
from .roster import STATUS_MAX_BYTES

log = logging.getLogger("odfdist")
EXACT_TOL = 1e-9     # the subsystems' gains against the expanded system's: the same equations, other arithmetic
NUDGE_S = 0.5        # an epoch's missing answers: published again this often
PROGRESS_S = 0.5     # progress events at most this often


@dataclass
class EpochFigures:
    """What the epochs took: each epoch's round trip (s, from its first put to its last answer),
    each subsystem's CPU time on it (s, as it measured), the nudges and the restarts served."""

    round_trip_s: list[float] = field(default_factory=list)
    cpu_s: dict[int, list[float]] = field(default_factory=dict)
    nudges: int = 0
    restarts_served: int = 0
    stale: int = 0


class SubsystemGains:
    """An imu.motion.gains.GainSource whose subsystem gains come from the subsystem processes: the
    blocks of each step's model are gathered by :meth:`predict` and sent with the fix by
    :meth:`gain`, which waits for every answer and contracts them (eq. 3-13); :meth:`restart`
    has the next epoch carry each subsystem's covariance afresh."""

    name = "odf"

    def __init__(self, svc: Service, P0: np.ndarray, timeout_s: float, fixes: int) -> None:
        """timeout_s : an epoch's answers missing this long fail the run, s."""
        self.svc, self.timeout_s, self.fixes = svc, timeout_s, fixes
        self.T = 0.0                                   # the filter step, s, as the filter gives it
        self.structure = OdfStructure()
        self.n_subsystems = len(self.structure.states)
        self.held: dict[int, np.ndarray] = {}            # each subsystem's last P~_i
        self.blocks: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {i: [] for i in range(1, self.n_subsystems + 1)}
        self.restart(P0)
        self.epoch = 0
        self.gains: list[np.ndarray] = []              # K_E of each epoch, for the check
        self.figures = EpochFigures(cpu_s={i: [] for i in self.held})
        self.last_progress = 0.0

    def restart(self, P0: np.ndarray) -> None:
        """The subsystems start again from P0's diagonal blocks: the next epoch carries them."""
        self.held = {i: self.structure.model_block(i - 1, P0) for i in self.blocks}
        for steps in self.blocks.values():
            steps.clear()
        self.send_covariance = True

    def predict(self, F: np.ndarray, Qc: np.ndarray, T: float) -> None:
        self.T = T
        for i in self.blocks:
            self.blocks[i].append((self.structure.model_block(i - 1, F), self.structure.model_block(i - 1, Qc), T))

    def _request(self, i: int, H: np.ndarray, R: np.ndarray, with_covariance: bool) -> wire.MotionEpoch:
        n = len(self.structure.states[i - 1])
        steps = self.blocks[i]
        F = np.array([b[0] for b in steps]).reshape(len(steps), n, n)
        Qc = np.array([b[1] for b in steps]).reshape(len(steps), n, n)
        T = np.array([b[2] for b in steps], dtype=float)
        H_i, R_i = self.structure.measurement_block(i - 1, H, R)
        return wire.MotionEpoch(self.epoch, T, F, Qc, H_i, R_i, self.held[i] if with_covariance else np.zeros((0, 0)))

    def gain(self, P: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
        """K_E of the subsystems' answers to this fix; P, the actual covariance, is the coordinator's
        own and is not sent."""
        self.epoch += 1
        requests = {i: self._request(i, H, R, self.send_covariance) for i in self.blocks}   # P~_i(0) after a (re)start
        self.send_covariance = False
        for steps in self.blocks.values():
            steps.clear()
        answers = self._exchange(requests)
        for i, body in answers.items():
            self.held[i] = body.P
            self.figures.cpu_s[i].append(body.cpu_s)
        K_E = self.structure.contract([answers[i].K for i in range(1, self.n_subsystems + 1)])
        self.gains.append(K_E)
        return K_E

    def _send(self, i: int, body: wire.MotionEpoch) -> None:
        self.svc.send(self.svc.keys.gain_request(i), body, self.epoch)

    def _exchange(self, requests: dict[int, wire.MotionEpoch]) -> dict[int, wire.MotionGain]:
        svc, figures = self.svc, self.figures
        t0 = time.monotonic()
        for i, body in requests.items():
            self._send(i, body)
        answers: dict[int, wire.MotionGain] = {}
        next_nudge, deadline = t0 + NUDGE_S, t0 + self.timeout_s
        while len(answers) < len(requests):
            item = svc.next_message(max(0.0, min(next_nudge, deadline) - time.monotonic()))
            now = time.monotonic()
            if isinstance(item, Rejected):
                svc.log_rejection(item)
            elif isinstance(item, Received) and isinstance(item.message.body, wire.MotionGain):
                self._take(item.message, requests, answers)
            if len(answers) == len(requests):
                break
            missing = [i for i in requests if i not in answers]
            if now >= deadline:
                raise ServiceError(f"epoch {self.epoch} of {self.fixes}: no answer from "
                                   f"{', '.join(map(subsystem_name, missing))} within {self.timeout_s:g} s "
                                   "(--step-timeout-s, and --recover-timeout-s with --restart)")
            if now >= next_nudge:
                for i in missing:
                    self._send(i, requests[i])
                figures.nudges += 1
                next_nudge = now + NUDGE_S
            if now - self.last_progress >= PROGRESS_S:
                emit(ProgressEvent(self.epoch - 1, self.fixes, "motion", tuple(map(subsystem_name, missing))))
                self.last_progress = now
        figures.round_trip_s.append(time.monotonic() - t0)
        if time.monotonic() - self.last_progress >= PROGRESS_S:
            emit(ProgressEvent(self.epoch, self.fixes, "motion"))
            self.last_progress = time.monotonic()
        return answers

    def _take(self, msg: wire.Message, requests: dict, answers: dict) -> None:
        """One answer: kept, answered again with P~_i (a restarted subsystem), or counted stale."""
        body: wire.MotionGain = msg.body
        i = sender_index(msg.sender)
        if i not in requests or i in answers or body.epoch != self.epoch:
            self.figures.stale += 1
            return
        if body.error == wire.NO_COVARIANCE:
            log.info("%s restarted: sending epoch %d again with its covariance", msg.sender, self.epoch)
            requests[i] = replace(requests[i], P=self.held[i])
            self._send(i, requests[i])
            self.figures.restarts_served += 1
            return
        if body.error:
            raise ServiceError(f"{msg.sender}: {body.error}")
        n, m = requests[i].H.shape[1], requests[i].H.shape[0]
        if body.K.shape != (n, m) or body.P.shape != (n, n) or not np.all(np.isfinite(body.K)):
            raise ServiceError(f"{msg.sender}: epoch {self.epoch}: a gain of shape {body.K.shape} and covariance "
                               f"{body.P.shape}, expected ({n}, {m}) and ({n}, {n}), finite")
        answers[i] = body


class RecordedGains(ExpandedGains):
    """The check's reference (imu.motion.gains.ExpandedGains), its contracted gain of every epoch kept
    and the CPU time of its arithmetic (s, this thread)."""

    def __init__(self, P0: np.ndarray) -> None:
        super().__init__(P0)
        self.gains: list[np.ndarray] = []
        self.cpu_s = 0.0

    def predict(self, F: np.ndarray, Qc: np.ndarray, T: float) -> None:
        c0 = time.thread_time()
        super().predict(F, Qc, T)
        self.cpu_s += time.thread_time() - c0

    def gain(self, P: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
        c0 = time.thread_time()
        K_E = super().gain(P, H, R)
        self.cpu_s += time.thread_time() - c0
        self.gains.append(K_E)
        return K_E


def _wait_ready(svc: Service, n_subsystems: int, timeout_s: float) -> dict[int, int]:
    """{subsystem: pid} once every subsystem said ready; ServiceError naming the missing ones."""
    ready: dict[int, int] = {}
    deadline = time.monotonic() + timeout_s
    while len(ready) < n_subsystems:
        if time.monotonic() > deadline:
            missing = [subsystem_name(i) for i in range(1, n_subsystems + 1) if i not in ready]
            raise ServiceError(f"not ready within --ready-timeout-s {timeout_s:g}: {', '.join(missing)}")
        item = svc.next_message(0.2)
        if isinstance(item, Received) and isinstance(item.message.body, wire.Status):
            body = item.message.body
            i = sender_index(item.message.sender)
            if body.state is wire.ServiceState.READY and 1 <= i <= n_subsystems and body.detail.get("motion"):
                ready[i] = body.pid
    return ready


def _collect_done(svc: Service, n_subsystems: int, wait_s: float = 5.0) -> dict[int, dict]:
    """The subsystems' final counters (their DONE statuses), as many as come within wait_s."""
    done: dict[int, dict] = {}
    deadline = time.monotonic() + wait_s
    while len(done) < n_subsystems and time.monotonic() < deadline:
        item = svc.next_message(0.2)
        if isinstance(item, Received) and isinstance(item.message.body, wire.Status) \
                and item.message.body.state is wire.ServiceState.DONE:
            i = sender_index(item.message.sender)
            if 1 <= i <= n_subsystems:
                done[i] = item.message.body.detail
    return done


def _relative_diff(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| / max |b|."""
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def _history_diff(result, reference) -> float:
    """The largest difference of the attitude and 1 sigma histories (deg), of the final position
    (deg, m), velocity and biases, relative to each quantity's largest value."""
    pairs = [(result.euler_deg, reference.euler_deg), (result.sigma_deg, reference.sigma_deg),
             (np.array(result.position), np.array(reference.position)),
             (result.velocity_m_s, reference.velocity_m_s)] + \
        [(result.estimates[k].value, reference.estimates[k].value) for k in ("gyro_bias_rad_s", "accel_bias_m_s2")]
    if result.euler_deg.shape != reference.euler_deg.shape:
        return float("inf")
    return max(_relative_diff(a, b) for a, b in pairs)


def _gain_diff(gains: list[np.ndarray], reference: list[np.ndarray]) -> float:
    if len(gains) != len(reference):
        return float("inf")
    return max((_relative_diff(a, b) for a, b in zip(gains, reference)), default=0.0)


class Keeps:
    """A gain-source factory for imu.motion.driver.align_in_motion (``make(P0)``) that keeps the
    source it made (``made``), whose figures the report reads after the run."""

    def __init__(self, make) -> None:
        self.make, self.made = make, None

    def __call__(self, P0: np.ndarray):
        self.made = self.make(P0)
        return self.made


def run_motion(session, options: ServiceOptions, spec: RunSpec, stop_event: threading.Event,
               board=NULL_BOARD) -> dict:
    """The moving-base run and its check (module docstring): the report.  A live run
    (spec.motion.live) aligns the streams as they come (coordinator.motionlive) and checks itself
    on the spools it recorded them into.  board: the dashboard (services.motiondashboard), shown
    every step of the distributed pass."""
    from ....imu.motion.checks import check_logs
    from ....imu.motion.driver import align_in_motion, first_pass
    from ....imu.motion.report import beside_fields, diagnose

    motion = spec.motion
    aided = motion.options(spec.rate_hz)
    imu = gnss = recording = checked = point = None
    passes = 2 if motion.live is None else 1     # a live stream: the model at the running estimates
    if motion.live is None:
        imu, gnss, _ = motion.read(spec.rate_hz)
        checked = check_logs(imu, gnss, aided.grade, aided.latency_s, aided.lever_arm_m)
        point = first_pass(imu, checked.gnss, aided)
    else:   # recorded from now on: what is published while the subsystems start is part of the run
        from .motionlive import LiveRecording

        recording = LiveRecording(session, motion, stop_event)
    svc = Service("coordinator", options.run_id, session, stop_event, options.key)
    svc.subscribe(svc.keys.status(), wire.Status, max_bytes=STATUS_MAX_BYTES)
    n_subsystems = len(SUBSYSTEMS)
    svc.subscribe(svc.keys.gain_reply(), wire.MotionGain, max_bytes=1024 * 1024)
    t_ready = time.perf_counter()
    try:
        pids = _wait_ready(svc, n_subsystems, spec.ready_timeout_s)
    except ServiceError:
        if recording is not None:
            recording.close()
        raise
    ready_s = time.perf_counter() - t_ready
    svc.send(svc.keys.control, wire.Control(wire.Command.START), 0)
    remote = Keeps(lambda P0: SubsystemGains(svc, P0, spec.step_timeout_s + spec.recover_timeout_s,
                                             gnss.fixes if gnss is not None else 0))
    c0, t0 = time.process_time(), time.perf_counter()
    live = None
    if motion.live is None:
        result = align_in_motion(imu, gnss, aided, gains=remote, passes=2, checked=checked, point=point,
                                 on_step=board.on_step)
    else:
        live = _align_stream(recording, aided, remote, spec.ready_timeout_s, board.on_step)
        result = live.result
        imu, gnss = _read_spools(motion, live.last_sample_s)
        checked = _checked_stream(imu, gnss, aided)
        result = replace(result, warnings=list(checked.warnings) + diagnose(result, aided))   # as align_in_motion's
    distributed_s, coordinator_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    board.set_phase("checking")   # the check's passes run in this process, unwatched
    # no gain was ever asked where heading hypotheses stayed alive to the end (each a Kalman filter)
    remote_gains: SubsystemGains = remote.made or SubsystemGains(svc, np.eye(STATES), 0.0, 0)
    svc.send(svc.keys.control, wire.Control(wire.Command.STOP), remote_gains.epoch)
    done = _collect_done(svc, n_subsystems)
    t1 = time.perf_counter()
    recorded = Keeps(RecordedGains)
    reference = align_in_motion(imu, gnss, aided, gains=recorded, passes=passes, checked=checked, point=point)
    odf_s = time.perf_counter() - t1
    t2 = time.perf_counter()
    optimal = replace(aided, filter="kalman")
    kalman = beside_fields(align_in_motion(imu, gnss, optimal, passes=passes, checked=checked, point=point), optimal)
    kalman_s = time.perf_counter() - t2
    reference_gains: RecordedGains = recorded.made or RecordedGains(np.eye(STATES))
    gain_diff = _gain_diff(remote_gains.gains, reference_gains.gains)
    history_diff = _history_diff(result, reference)
    report = motion_report(spec, options, aided, result, kalman, remote_gains, done, pids, {
        "distributed_s": distributed_s, "odf_in_process_s": odf_s, "kalman_in_process_s": kalman_s,
        "ready_s": ready_s, "coordinator_cpu_s": coordinator_cpu_s,
        "odf_arith_in_process_s": reference_gains.cpu_s}, gain_diff, history_diff,
        {"counters": svc.counters(), "max_rss_mb": max_rss_mb()}, imu, gnss, checked)
    if live is not None:
        report["stream"] = {"imu": live.imu_arrived, "gnss": live.gnss_arrived, "late_fixes": live.late_fixes,
                            "ended": live.ended, "aligned_s": live.last_sample_s,
                            "spools": [motion.imu.path, motion.gnss.path]}
        report["timing"]["paced_by_stream"] = True
    return report


def _align_stream(recording, aided, gains, first_wait_s: float, on_step=None):
    """coordinator.motionlive.LiveRecording.align, ended early by launch's Ctrl-C (SIGUSR1)."""
    import signal

    end_requested = threading.Event()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGUSR1, lambda signum, frame: end_requested.set())
    return recording.align(aided, gains, end_requested, first_wait_s, on_step)


def _read_spools(motion, last_sample_s: float):
    """The live run's spools read back as the check's logs: the IMU's rows up to the last one fed."""
    from ....errors import InputError

    try:
        imu = replace(motion.imu, end_s=last_sample_s).read(even=False)
        return imu, motion.gnss.read(imu.epoch_ns)
    except InputError as exc:
        raise ServiceError(f"the run's spools cannot be aligned again for its check: {exc}") from None


def motion_report(spec: RunSpec, options: ServiceOptions, aided, result, kalman: dict, gains: SubsystemGains, done: dict,
                  pids: dict, times: dict, gain_diff: float, history_diff: float, coordinator: dict, imu,
                  gnss, checked=None) -> dict:
    """The run's report: the answer (the static alignment's keys), the Kalman filter's beside it
    (``kalman``: imu.motion.report.beside_fields), the notes, the check, where the time went."""
    from ....imu.motion.report import aided_fields, disagreement, log_fields

    figures = gains.figures
    epochs = gains.epoch
    rt = np.array(figures.round_trip_s) * 1e3 if figures.round_trip_s else np.zeros(1)
    sub_cpu_ms = {i: 1e3 * float(np.median(v)) if v else None for i, v in figures.cpu_s.items()}
    max_rel = max(gain_diff, history_diff)
    rejected = sum(sum(d.get("rejected", {}).values()) for d in done.values()) + \
        sum(coordinator["counters"]["rejected"].values())
    answer = aided_fields(result, aided)
    warnings = list(result.warnings)
    split = disagreement(answer, kalman, "ODF")
    if split is not None:
        warnings.append(split)
    return {
        "kind": "motion", "run_id": options.run_id, **answer,
        "kalman": kalman, **log_fields(imu, gnss, result, answer, checked),
        "warnings": [w.to_dict() for w in warnings],
        "steps": epochs, "steps_planned": result.single_fixes, "rate_hz": spec.rate_hz,
        "check": {"kind": "the expanded system's one Kalman recursion (eq. 3-11, 3-12 on x~ = T x) in process on "
                          "the same logs: every epoch's contracted gain and every step's attitude",
                  "steps_checked": epochs},
        "max_rel_diff": max_rel, "gain_max_rel_diff": gain_diff, "history_max_rel_diff": history_diff,
        "integrity_errors": [],
        "rejected_messages": rejected,
        "subsystems": [{"index": i, "pid": pids.get(i), "states": list(gains.structure.dec.subsystems[i - 1].state_names),
                        "epoch_cpu_ms_median": sub_cpu_ms.get(i), **{k: done.get(i, {}).get(k) for k in
                                                                    ("epochs", "process_cpu_s", "max_rss_mb")}}
                       for i in sorted(figures.cpu_s)],
        "timing": {**times, "epochs": epochs,
                   "round_trip_ms": {"median": float(np.median(rt)), "p99": float(np.percentile(rt, 99)),
                                     "max": float(rt.max())},
                   "nudges": figures.nudges, "restarts_served": figures.restarts_served, "stale_answers": figures.stale,
                   # the subsystems' arithmetic an epoch: both in one process, and the slowest of them in its own
                   "odf_arith_ms_per_epoch": 1e3 * times["odf_arith_in_process_s"] / max(epochs, 1),
                   "slowest_subsystem_ms_per_epoch": max((v for v in sub_cpu_ms.values() if v is not None),
                                                         default=None),
                   "speedup_vs_odf_in_process": times["odf_in_process_s"] / max(times["distributed_s"], 1e-12),
                   "speedup_vs_kalman_in_process": times["kalman_in_process_s"] / max(times["distributed_s"], 1e-12)},
        "memory_mb": {"coordinator": coordinator["max_rss_mb"],
                      **{i: done.get(i, {}).get("max_rss_mb") for i in sorted(figures.cpu_s)}},
        "wall_s": times["distributed_s"],
        "error": None if max_rel <= EXACT_TOL else (f"the distributed ODF differs from the expanded system's recursion "
                                                    f"by {max_rel:.3g} (relative), more than {EXACT_TOL:g}"),
    }


def _checked_stream(imu, gnss, aided):
    """The spools' notes, the fixes as the stream took them (a stream's sigmas are not raised).  A
    check that would refuse a recorded log comes after a live answer: it is kept as a warning that
    the answer cannot be trusted, and the answer stays."""
    from ....errors import InputError
    from ....imu.motion.checks import Checked, ClockRelation, check_logs
    from ....imu.physics import LogWarning

    try:
        return replace(check_logs(imu, gnss, aided.grade, aided.latency_s, aided.lever_arm_m), gnss=gnss)
    except InputError as exc:
        note = LogWarning("stream", f"the streams recorded fail a check a recorded log must pass: {exc}: the "
                                    "answer cannot be trusted")
        overlap = (max(float(imu.time_s[0]), float(gnss.time_s[0])), min(float(imu.time_s[-1]), float(gnss.time_s[-1])))
        return Checked(gnss, ClockRelation(None, None, overlap), [note], None)


def main(options: ServiceOptions, spec: RunSpec) -> int:
    """Run, write the report (spec.report_path, else stdout); exit status 0, or 3 for a run that
    failed for a reason of its own (not exact, a subsystem that cannot answer): the report then
    holds only the error.  With --dashboard the page is served from the start, shows the report's
    warnings once it is written, and stays up --dashboard-hold-s after it."""
    import json

    with open_service("coordinator", options) as (session, stop), serving(options, spec, stop) as board:
        try:
            report = run_motion(session, options, spec, stop, board)
        except ServiceError as exc:
            log.error("%s", exc)
            report = {"kind": "motion", "run_id": options.run_id, "error": str(exc)}
        board.finish(report)
        text = json.dumps(report, indent=2)
        if spec.report_path:
            Path(spec.report_path).write_text(text)
        else:
            print(text)
    return 0 if report["error"] is None else 3
