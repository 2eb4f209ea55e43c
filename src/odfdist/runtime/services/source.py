"""``odfdist source``: publishes the measurements z_k, step by step, with their time.

Where the measurements come from is a small protocol, :class:`MeasurementSource` (``get(k)``
gives (t_s, z_k), ``acknowledge(k)`` lets go of what is done), with three kinds:

* :class:`SimulatedMeasurements`: the truth simulation of the run's system, seeded by the
  run configuration;
* :class:`RecordedMeasurements`: a file (``--from-file FILE.npz`` holding ``z``, (steps, m), in
  the system's units);
* :class:`ImuMeasurements`: an IMU log (the configuration's ``imu``), coarse-aligned and
  mechanized here; z_k is the mechanized horizontal velocity (vE, uN) at filter step k and
  t_s its time in the log;
* :class:`LiveImuMeasurements`: a live IMU stream (``--live ros2:/imu/data``), recorded into
  its spool by a :class:`StreamRecorder` from the moment the source starts (launch builds the
  run's model from the spool's coarse window), mechanized as its samples arrive: z_k is
  published as soon as step k's samples are in, at the stream's own pace.

The source publishes z_0 on the coordinator's ``start`` and z_(k+1) when the coordinator
acknowledges step k, keeping every measurement until it is acknowledged.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from ...errors import InputError
from ...model.checks import check_int, check_number
from ...model.discretize import truth_model
from ...simulation.truth import TruthSimulator
from ..transport import wire
from ..run.runconfig import RunConfig
from ..transport.processstats import SteppingCpu, max_rss_mb, rss_mb
from ..transport.service import Received, Service, ServiceError, open_service
from ..run.spec import ImuSpec
from ..transport.options import ServiceOptions

log = logging.getLogger("odfdist")
READY_REPEAT_S = 1.0


@dataclass(frozen=True)
class SourceSpec:
    """recorded : (steps, m) measurements in the system's units, or None for the truth simulation;
    speed : publish z_k no earlier than k / (rate_hz * speed) s after start, once step k - 1 is
    acknowledged (0: unpaced); window : unpaced, how many measurements may run ahead of the
    last acknowledged step (1: lock-step, one step in flight)."""

    recorded: np.ndarray | None = None
    speed: float = 0.0
    window: int = 8

    def __post_init__(self) -> None:
        check_number(self.speed, "--speed", minimum=0)
        check_int(self.window, "--window", minimum=1, maximum=wire.STEP_WINDOW)  # receivers take no more


def read_recorded(path: str) -> np.ndarray:
    """``z`` (steps, m) of an .npz file, for ``--from-file``."""
    try:
        with np.load(path) as data:
            return np.array(data["z"], dtype=float)
    except (OSError, KeyError, ValueError) as exc:
        raise ServiceError(f"--from-file: cannot read z from {path!r}: {exc}") from None


class MeasurementSource(Protocol):
    """Measurements by step: ``get(k)`` -> (t_s, z_k in the system's units), for k >= every
    acknowledged step; ``acknowledge(k)``: steps <= k are done."""

    def get(self, k: int) -> tuple[float, np.ndarray]: ...

    def acknowledge(self, k: int) -> None: ...


class SimulatedMeasurements:
    """z_k from the seeded truth simulation of the run's system, generated BLOCK steps ahead at a
    time (simulation.truth.TruthSimulator.block: the step-by-step draws, their products in one
    go), dropped once acknowledged."""

    BLOCK = 128   # steps generated at once: (BLOCK, m) measurements held ahead

    def __init__(self, config: RunConfig) -> None:
        scaled = config.system.scaled()
        # Phi and Qd alone, without an exponential's temporaries: the source's peak memory at large n
        model = truth_model(scaled.A, scaled.W, scaled.C, scaled.R, 1.0 / config.rate_hz)
        del scaled
        self.truth = TruthSimulator(model, config.P0, 1, config.seed)
        self.N = config.system.measurement_scale
        self.rate_hz = config.rate_hz
        self.steps = config.steps
        self.first = 0                          # the step of z[0]
        self.z = np.zeros((0, config.system.n_measurements))

    def get(self, k: int) -> tuple[float, np.ndarray]:
        while self.first + len(self.z) <= k:
            _, z = self.truth.block(max(1, min(self.BLOCK, self.steps - self.truth.k)))
            self.z = np.concatenate((self.z, z[:, 0] * self.N))
        return k / self.rate_hz, self.z[k - self.first]

    def acknowledge(self, k: int) -> None:
        drop = min(max(0, k + 1 - self.first), len(self.z))
        if drop >= self.BLOCK:   # let go of whole blocks, not a row a step
            self.z = self.z[drop:]
            self.first += drop


class RecordedMeasurements:
    """z_k from a recorded (steps, m) array in the system's units."""

    def __init__(self, config: RunConfig, recorded: np.ndarray) -> None:
        m = config.system.n_measurements
        if recorded.ndim != 2 or recorded.shape[1] != m or recorded.shape[0] < config.steps:
            raise ServiceError(f"--from-file: z has shape {recorded.shape}, expected ({config.steps}+, {m})")
        if not np.all(np.isfinite(recorded)):
            raise ServiceError("--from-file: z contains NaN or Inf")
        self.z, self.rate_hz = recorded, config.rate_hz

    def get(self, k: int) -> tuple[float, np.ndarray]:
        return k / self.rate_hz, np.array(self.z[k], dtype=float)

    def acknowledge(self, k: int) -> None:
        pass   # the array is the recording itself: nothing to let go of


class ImuMeasurements:
    """z_k = the mechanized (vE, uN) of an IMU log at filter step k; t_s its time in the log."""

    def __init__(self, config: RunConfig) -> None:
        self.prepared = ImuSpec.from_dict(config.imu, "config.imu").prepare()
        if self.prepared.steps != config.steps:
            raise ServiceError(f"the IMU log {self.prepared.log.source!r} gives {self.prepared.steps} steps here, "
                               f"the coordinator's {config.steps}: not the same file")

    def get(self, k: int) -> tuple[float, np.ndarray]:
        return self.prepared.start_s + k * self.prepared.mechanization.period_s, self.prepared.z[k]

    def acknowledge(self, k: int) -> None:
        pass   # the log is in memory for the whole run


STREAM_TIMEOUT_S = 5.0   # a live stream silent this long has stopped
STREAM_INFO_SUFFIX = ".stream.json"   # beside the spool: where the stream came from, its first stamp
ARRIVED_SUFFIX = ".arrived"            # beside the spool: one line, what the subscription has received so far


def read_stream_info(spool: str) -> dict:
    """What the recorder wrote beside a spool: stream, key, first_stamp_ns, frame_id ({} if none)."""
    try:
        data = json.loads(Path(spool + STREAM_INFO_SUFFIX).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


@dataclass(frozen=True)
class LiveSpec:
    """A live IMU stream for the source: ``stream`` (``ros2:/TOPIC`` or ``zenoh:KEY``), the ROS key
    scheme and domain, the messages' body axes (None: from the frame_id), the spool file written
    as samples arrive, and how long a silent stream is waited for (s)."""

    stream: str
    spool: str
    ros_keys: str = "rmw_zenoh"
    ros_domain: int = 0
    axes: str | None = None
    timeout_s: float = STREAM_TIMEOUT_S

    def __post_init__(self) -> None:
        self.stream_name()
        check_number(self.timeout_s, "--stream-timeout-s", minimum=0, strict=True)

    def stream_name(self):
        from ...ros2 import parse_stream

        return parse_stream(self.stream, "--imu", self.ros_keys, self.ros_domain)


class StreamRecorder:
    """A live stream's samples, from the first received: each appended to the spool (a csv log in
    body FRD, time from the first header stamp, every digit of each float, flushed per batch) and
    kept.  A sample whose stamp is not after the last one's is dropped and counted."""

    def __init__(self, session, live: LiveSpec, stop_event: threading.Event) -> None:
        from ...imu.live import SPOOL_HEADER
        from ..transport.rostopic import ImuStream

        self.live = live
        self.stream = ImuStream(session, live.stream_name(), live.axes)
        self.file = open(live.spool, "w", encoding="ascii")
        self.file.write(SPOOL_HEADER + "\n")
        self.file.flush()
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self.out_of_order = 0
        self.time_s: list[float] = []
        self.gyro: list[np.ndarray] = []
        self.accel: list[np.ndarray] = []
        self.arrived = threading.Condition()
        self.last_arrival = time.monotonic()
        self.stop_event = stop_event
        self.thread = threading.Thread(target=self._record, name="stream-recorder", daemon=True)
        self.thread.start()

    def _record(self) -> None:
        said, next_say = None, 0.0
        while not self.stop_event.is_set():
            if time.monotonic() >= next_say:   # for launch, which names what arrived when nothing usable does
                line = self.what_arrived()
                if line != said:
                    Path(self.live.spool + ARRIVED_SUFFIX).write_text(line + "\n", encoding="utf-8")
                    said = line
                next_say = time.monotonic() + 0.5
            sample = self.stream.get(0.2)
            if sample is None:
                continue
            batch = [sample]
            while len(batch) < 1000 and (more := self.stream.get(0.0)) is not None:
                batch.append(more)
            lines = []
            kept = []
            for s in batch:
                if self.first_ns is None:
                    self.first_ns = s.stamp_ns
                    self._write_info(s)
                elif s.stamp_ns <= self.last_ns:
                    self.out_of_order += 1
                    continue
                self.last_ns = s.stamp_ns
                t = (s.stamp_ns - self.first_ns) * 1e-9
                kept.append((t, s))
                lines.append(",".join(repr(float(v)) for v in (t, *s.gyro, *s.accel)))
            if lines:
                self.file.write("\n".join(lines) + "\n")
                self.file.flush()   # the spool holds a sample before anyone can use it
            with self.arrived:
                for t, s in kept:
                    self.time_s.append(t)
                    self.gyro.append(s.gyro)
                    self.accel.append(s.accel)
                self.last_arrival = time.monotonic()
                self.arrived.notify_all()

    def _write_info(self, first) -> None:
        info = {"stream": self.live.stream, "key": self.stream.key, "first_stamp_ns": first.stamp_ns,
                "frame_id": first.frame_id}
        Path(self.live.spool + STREAM_INFO_SUFFIX).write_text(json.dumps(info), encoding="utf-8")

    def count(self) -> int:
        with self.arrived:
            return len(self.time_s)

    def wait_for(self, count: int, timeout_s: float) -> bool:
        """Whether ``count`` samples are in, waiting while the stream keeps arriving (at most
        ``timeout_s`` of silence)."""
        with self.arrived:
            while len(self.time_s) < count:
                silent = time.monotonic() - self.last_arrival
                if silent >= timeout_s or self.stop_event.is_set():
                    return False
                self.arrived.wait(min(0.5, timeout_s - silent))
            return True

    def samples_from(self, first: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        with self.arrived:
            return (np.array(self.time_s[first:]), np.array(self.gyro[first:]).reshape(-1, 3),
                    np.array(self.accel[first:]).reshape(-1, 3))

    def what_arrived(self) -> str:
        text = self.stream.what_arrived()
        if self.out_of_order:
            text += f", {self.out_of_order} dropped (stamp not after the one before)"
        return text

    def close(self) -> None:
        self.stream.close()
        self.thread.join(timeout=2.0)
        self.file.close()


class LiveImuMeasurements:
    """z_k of a live stream: the run's model from its spool's coarse window (as launch built the
    configuration), the mechanization continued as samples arrive (:class:`~odfdist.imu.live.LiveMechanization`)."""

    def __init__(self, config: RunConfig, recorder: StreamRecorder) -> None:
        from ...imu.live import LiveMechanization

        spec = ImuSpec.from_dict(config.imu, "config.imu")
        self.recorder = recorder
        self.prepared = spec.prepare()
        if self.prepared.setup.steps != config.steps:
            raise ServiceError(f"the stream's spool gives {self.prepared.setup.steps} steps here, the coordinator's "
                               f"{config.steps}: not the same spool")
        self.fed = len(self.prepared.log.time_s)
        self.live = LiveMechanization(self.prepared)

    def get(self, k: int) -> tuple[float, np.ndarray]:
        while self.live.steps_ready <= k:
            if not self.recorder.wait_for(self.fed + 1, self.recorder.live.timeout_s):
                raise ServiceError(f"the stream {self.recorder.stream.key} stopped (nothing for "
                                   f"{self.recorder.live.timeout_s:g} s) at step {k} of {self.live.planned}: "
                                   f"{self.recorder.what_arrived()}")
            t, gyro, accel = self.recorder.samples_from(self.fed)
            self.fed += len(t)
            self.live.extend(t, gyro, accel)
        return self.prepared.start_s + k * self.live.period_s, self.live.z(k)

    def acknowledge(self, k: int) -> None:
        pass   # the mechanization keeps its history (the coordinator reports from the spool)


def measurement_source(config: RunConfig, recorded: np.ndarray | None,
                       recorder: StreamRecorder | None = None) -> MeasurementSource:
    if config.imu and ImuSpec.from_dict(config.imu, "config.imu").live:
        if recorder is None:
            raise ServiceError("this run aligns a live stream: start the source with --live STREAM --spool PATH")
        return LiveImuMeasurements(config, recorder)
    if config.imu:
        if recorded is not None:
            raise ServiceError("--from-file: this run replays an IMU log; it takes no recorded measurements")
        return ImuMeasurements(config)
    return RecordedMeasurements(config, recorded) if recorded is not None else SimulatedMeasurements(config)


def run_source(session, options: ServiceOptions, spec: SourceSpec, stop_event: threading.Event,
               live: LiveSpec | None = None) -> int:
    """Publish the measurements as the coordinator acknowledges the steps.

    Unpaced, up to ``spec.window`` measurements run ahead of the last acknowledged step (the
    measurements do not depend on the estimates, so the subsystems and the coordinator work
    on step k + 1 while step k's messages are still on their way), sent once half the window is
    free as one bundle (each receiver woken once for them); paced (``speed`` > 0),
    z_k goes out at its time once step k - 1 is acknowledged.  Idempotent: a repeated start or
    ack (the coordinator repeats them when a step makes no progress) re-publishes every
    unacknowledged measurement already sent, so a lost one is sent again.
    """
    # a live stream is recorded from now on: launch builds the run's model from its coarse window
    recorder = StreamRecorder(session, live, stop_event) if live is not None else None
    try:
        return _run_source(session, options, spec, stop_event, recorder)
    except InputError as exc:
        raise ServiceError(str(exc)) from None
    finally:
        if recorder is not None:
            recorder.close()


def _run_source(session, options: ServiceOptions, spec: SourceSpec, stop_event: threading.Event,
                recorder: StreamRecorder | None) -> int:
    svc = Service("source", options.run_id, session, stop_event, options.key)
    svc.subscribe(svc.keys.control, wire.Control, max_bytes=1024)
    svc.subscribe(svc.keys.ack, wire.Control, max_bytes=1024)
    token = svc.declare_alive()
    config = RunConfig.from_message(svc.fetch_config(options.config_timeout_s))
    store = measurement_source(config, spec.recorded, recorder)
    svc.send_status(wire.ServiceState.READY, {"steps": config.steps})
    last_ready = time.monotonic()
    log.info("ready: %d steps at %g Hz", config.steps, config.rate_hz)
    acked = -1
    sent_upto = -1   # the highest step published
    t_start = None
    speed = spec.speed
    window = 1 if speed > 0 else spec.window
    cpu = SteppingCpu()
    # unpaced, the window is refilled once half of it is free (a live stream's steps go as they come)
    refill_at = max(1, window // 2) if recorder is None else 1
    while not stop_event.is_set():
        item = svc.next_message(0.5)
        if t_start is None and time.monotonic() - last_ready > READY_REPEAT_S:
            svc.send_status(wire.ServiceState.READY, {"steps": config.steps})  # until the coordinator starts
            last_ready = time.monotonic()
        if not isinstance(item, Received):
            continue
        msg = item.message
        command = msg.body.command
        if command is wire.Command.STOP:
            break
        # a start for step s (sent again when a paused run resumes) means steps < s are done
        done = msg.step - 1 if command is wire.Command.START else msg.step
        advanced = done > acked
        if advanced:
            store.acknowledge(done)
            acked = done
            cpu.mark(acked + 1)
        if t_start is None:  # the first start, or (after a restart of this source) the first ack
            cpu.begin(acked + 1)   # a restarted source begins after the steps acknowledged before it
            t_start = time.monotonic() - (acked + 1) / (config.rate_hz * speed) if speed > 0 else time.monotonic()
        first = max(sent_upto + 1, acked + 1) if advanced else acked + 1   # a repeat: all unacknowledged again
        free = acked + 1 + window - first   # the window's free places
        if advanced and first > acked + 1 and free < refill_at:
            continue   # refilled once half the window is free: larger bundles, fewer deliveries a step
        for k in range(first, min(acked + 1 + window, config.steps)):
            if speed > 0:
                delay = t_start + k / (config.rate_hz * speed) - time.monotonic()
                if delay > 0:
                    stop_event.wait(delay)
            t_s, z = store.get(k)
            # unpaced, what the window lets go goes as one bundle (one delivery to each receiver)
            svc.send(svc.keys.measurement, wire.Measurement(z, t_s), k, defer=speed == 0)
            sent_upto = max(sent_upto, k)
        svc.flush()
    extra = {"stream": recorder.what_arrived()} if recorder is not None else {}
    svc.send_status(wire.ServiceState.DONE, {**svc.counters(), "max_rss_mb": max_rss_mb(), "rss_mb": rss_mb(),
                                             **cpu.figures(), **extra})
    token.undeclare()
    return 0


def main(options: ServiceOptions, spec: SourceSpec, live: LiveSpec | None = None) -> int:
    from .tuning import return_large_arrays

    return_large_arrays()   # the set-up's large temporaries do not stay resident for the run
    with open_service("source", options) as (session, stop):
        return run_source(session, options, spec, stop, live)
