"""The run specification: every option of a distributed run, in one typed object.

``odfdist launch`` builds one :class:`LaunchSpec` from its command line; the run's own part,
:class:`RunSpec`, is written once as JSON (``spec.json`` in the log folder) and read by the
coordinator (``odfdist coordinator --spec FILE``), which derives from it the
:class:`~odfdist.runtime.run.runconfig.RunConfig` it hands every other service over Zenoh.  A
coordinator started by hand builds the same RunSpec from its own options.  Every check
names the command-line option the user gave, with the value.

What every service needs to join a run (its id, how to reach the router, its key) is
:class:`~odfdist.runtime.transport.options.ServiceOptions`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from ...errors import InputError
from ...filters.distributed import MODES
from ...model.checks import check_int, check_number, run_steps
from ..transport import wire
from ..transport.keys import check_run_id
from ..transport.options import LOG_LEVELS
from ..transport.zconfig import ZENOH_MODES, check_endpoints

def check_label(every: int) -> str:
    """--check's value as the user writes it: every, off, or N."""
    return {1: "every", 0: "off"}.get(every, str(every))


def parse_check(text: str) -> int:
    """--check every|N|off -> 1, N, 0."""
    if text == "every":
        return 1
    if text == "off":
        return 0
    if text.isascii() and text.isdigit() and int(text) >= 1:
        return int(text)
    raise InputError(f"--check: {text!r} must be every, off or a step interval N >= 1")


MAX_SEED = 2**32 - 1   # numpy's SeedSequence takes any non-negative int; a 32-bit range is plenty


@dataclass(frozen=True)
class DashboardSpec:
    """port : TCP port (0: any free one); host : address to serve on; hold_s : keep serving this
    long after the run ends; bench_json : benchmark results to show."""

    port: int = 0
    host: str = "127.0.0.1"
    hold_s: float = 0.0
    bench_json: str | None = None

    def __post_init__(self) -> None:
        check_int(self.port, "--dashboard", minimum=0, maximum=65535)
        check_number(self.hold_s, "--dashboard-hold-s", minimum=0)


@dataclass(frozen=True)
class ImuSpec:
    """An IMU log to align over the distributed runtime: where the log comes from and how it is read
    (imu.log.LogSource: path, format, sensor type, axes, a bag's topic, the part kept) and the
    alignment's options (imu.options.AlignmentOptions: the place, the grade with its figures, the
    noise's source, the coarse method and window, the zero-velocity 1 sigma, the filter rate, which
    is the RunSpec's rate_hz); the distributed fine alignment is feed-forward.

    A live stream's run: ``source.path`` is the stream's spool (a csv log the source writes as
    samples arrive), ``steps`` the fine alignment's planned length in filter steps and the options'
    ``model_window`` ``coarse`` (the model from the coarse window,
    :func:`odfdist.imu.align.model_part`); ``stream`` names where it comes from (``ros2:/imu/data``)."""

    source: Any        # imu.log.LogSource (the numerics' type; imported where used)
    options: Any       # imu.options.AlignmentOptions
    steps: int | None = None
    stream: str | None = None

    def __post_init__(self) -> None:
        if self.steps is not None:
            check_int(self.steps, "steps", minimum=10)
            if self.options.model_window != "coarse":
                raise InputError("imu: a live stream's run takes its model from the coarse window (model_window coarse)")

    @property
    def live(self) -> bool:
        return self.steps is not None

    @property
    def path(self) -> str:
        return self.source.path

    def with_path(self, path: str) -> "ImuSpec":
        """The same, its log at ``path`` (a live stream's spool, placed by launch)."""
        return replace(self, source=replace(self.source, path=path))

    def to_dict(self) -> dict:
        return {"source": {k: v for k, v in asdict(self.source).items() if v is not None},
                "options": self.options.to_dict(), "steps": self.steps, "stream": self.stream}

    @classmethod
    def from_dict(cls, data: dict, source: str = "imu") -> "ImuSpec":
        from ...imu.log import LogSource
        from ...imu.options import AlignmentOptions

        known = {f.name for f in fields(cls)}
        if not isinstance(data, dict) or set(data) - known or not {"source", "options"} <= set(data) \
                or not isinstance(data["source"], dict) or "path" not in data["source"]:
            raise InputError(f"{source}: {data!r} is not an IMU specification (fields {sorted(known)})")
        try:
            log_source = LogSource(**data["source"])
        except TypeError as exc:
            raise InputError(f"{source}: source {data['source']!r}: {exc}") from None
        return cls(log_source, AlignmentOptions.from_dict(data["options"], f"{source}: options"),
                   data.get("steps"), data.get("stream"))

    def prepare(self):
        """The log read, coarse-aligned and mechanized, and the model: imu.align.Prepared."""
        from ...imu.align import inspect_still, prepare_alignment

        log = self.source.read(growing=self.live)   # a live spool's last line may be half written
        # a log that stops and goes: the still span align uses too
        log, still, inspection = inspect_still(log, self.options, not self.source.cut and not self.live)
        return prepare_alignment(log, self.options, inspection, planned_steps=self.steps, still=still)


@dataclass(frozen=True)
class MotionStreams:
    """A live moving-base run's streams (``launch --imu ros2:/imu/data --gnss ros2:/fix,/fix_velocity``):
    the IMU's and the GNSS fix's and velocity's (each ``ros2:/TOPIC`` or ``zenoh:KEY``), the ROS key
    scheme and domain, the IMU's body axes (None: from its frame_id), how long the IMU stream may
    be silent before the run ends with the answer so far (s), and how much of it to align (s of
    the IMU's time from its first sample)."""

    imu: str
    fix: str
    velocity: str
    ros_keys: str = "rmw_zenoh"
    ros_domain: int = 0
    axes: str | None = None
    stream_timeout_s: float = 5.0
    duration_s: float = 600.0

    def __post_init__(self) -> None:
        self.names()
        check_number(self.stream_timeout_s, "--stream-timeout-s", minimum=0, strict=True)
        check_number(self.duration_s, "--duration-s", minimum=0, strict=True)

    def names(self):
        """(imu, fix, velocity) as odfdist.ros2.StreamName."""
        from ...ros2 import parse_stream

        return (parse_stream(self.imu, "--imu", self.ros_keys, self.ros_domain),
                parse_stream(self.fix, "--gnss", self.ros_keys, self.ros_domain),
                parse_stream(self.velocity, "--gnss", self.ros_keys, self.ros_domain))


@dataclass(frozen=True)
class MotionSpec:
    """A moving-base alignment over the runtime (``launch --imu IMU --gnss GNSS``): the IMU log
    (imu.log.LogSource), the GNSS log (imu.gnssbag.GnssSource), the grade (a preset's name, a TOML
    or Kalibr file: imu.gradesource.load_grade), the GNSS antenna's lever arm (body FRD, m; None: not
    known) and its 1 sigma (m; None: the default), its latency (s) and its 1 sigma (s); the filter's
    rate is the RunSpec's rate_hz.  The ODF's gain is the subsystems'.
    live: the streams of a live run, whose logs (``imu``, ``gnss``) are then the spools its
    coordinator records them into (launch names them)."""

    imu: Any           # imu.log.LogSource
    gnss: Any          # imu.gnssbag.GnssSource
    grade: str
    lever_arm_m: tuple[float, float, float] | None = None
    latency_s: float = 0.0
    live: MotionStreams | None = None
    lever_arm_sigma_m: float | None = None
    latency_sigma_s: float | None = None

    def options(self, rate_hz: float):
        """The alignment's imu.motion.options.AidedOptions (the ODF's)."""
        from ...imu.gradesource import load_grade
        from ...imu.motion.options import LATENCY_SIGMA_S, AidedOptions

        lever = tuple(self.lever_arm_m) if self.lever_arm_m is not None else None
        return AidedOptions(load_grade(self.grade), rate_hz, lever, self.latency_s, "odf", self.lever_arm_sigma_m,
                            LATENCY_SIGMA_S if self.latency_sigma_s is None else self.latency_sigma_s)

    def read(self, rate_hz: float):
        """(imu.samples.ImuLog, imu.gnss.GnssLog, imu.motion.options.AidedOptions): both logs read and
        checked (the IMU on its own stamps, jitter and all)."""
        options = self.options(rate_hz)
        imu = self.imu.read(even=False)
        return imu, self.gnss.read(imu.epoch_ns), options

    def to_dict(self) -> dict:
        return {"imu": {k: v for k, v in asdict(self.imu).items() if v is not None},
                "gnss": {k: v for k, v in asdict(self.gnss).items() if v is not None},
                "grade": self.grade, "latency_s": self.latency_s,
                **({"lever_arm_m": list(self.lever_arm_m)} if self.lever_arm_m is not None else {}),
                **{k: getattr(self, k) for k in ("lever_arm_sigma_m", "latency_sigma_s") if getattr(self, k) is not None},
                **({"live": asdict(self.live)} if self.live is not None else {})}

    @classmethod
    def from_dict(cls, data: dict, source: str = "motion") -> "MotionSpec":
        from ...imu.gnssbag import GnssSource
        from ...imu.log import LogSource

        known = {f.name for f in fields(cls)}
        if not isinstance(data, dict) or set(data) - known or not {"imu", "gnss", "grade"} <= set(data) \
                or not all(isinstance(data[k], dict) and "path" in data[k] for k in ("imu", "gnss")):
            raise InputError(f"{source}: {data!r} is not a moving-base specification (fields {sorted(known)})")
        try:
            logs = LogSource(**data["imu"]), GnssSource(**data["gnss"])
        except TypeError as exc:
            raise InputError(f"{source}: {exc}") from None
        lever = data.get("lever_arm_m")
        if lever is not None and (not isinstance(lever, (list, tuple)) or len(lever) != 3):
            raise InputError(f"{source}: lever_arm_m {lever!r} is not three numbers (m)")
        live = data.get("live")
        if live is not None:
            try:
                live = MotionStreams(**live)
            except TypeError as exc:
                raise InputError(f"{source}: live: {exc}") from None
        return cls(*logs, str(data["grade"]), tuple(lever) if lever is not None else None, data.get("latency_s", 0.0),
                   live, data.get("lever_arm_sigma_m"), data.get("latency_sigma_s"))

    def with_spools(self, folder: str) -> "MotionSpec":
        """A live run's spec with its logs the spools in ``folder`` (stream.csv, stream.gnss.csv)."""
        from ...imu.gnssbag import GnssSource
        from ...imu.log import LogSource

        return replace(self, imu=LogSource(str(Path(folder) / "stream.csv"), "csv"),
                       gnss=GnssSource(str(Path(folder) / "stream.gnss.csv")))


@dataclass(frozen=True)
class RunSpec:
    """The coordinator's part of a run: what to run, how long to wait, where to report.

    scenario : built-in name or TOML path; duration_s, rate_hz : the run's length and
    measurement rate (a whole number of steps); mode : ``fixed`` (steady-state gains, eq.
    3-15) or ``time-varying`` (Kalman); decomposition : the scenario's decomposition by name;
    seed : the truth simulation's seed; the time-outs in s; report_path : where the JSON report
    goes (None: stdout); state_dir : keep the coordinator's state here (restartable); imu : an IMU
    log to align instead of the scenario's simulation (its length is the log's: duration_s is
    not used, rate_hz is the filter's rate); system : any linear system instead of the scenario
    (``chain:n=400,k=8`` or a .toml / .npz file, :mod:`odfdist.model.general`); check_every : compare
    the contracted estimate with the centralized one at every step (1: the centralized filter's
    whole trajectory, after the stepping or beside it: runtime.services.coordinator.check), at every N-th step (N > 1: the centralized update from
    the contracted prior, so that the check costs nothing between), or never (0); design : the
    ODF's steady-state gain (fixed mode): ``paper`` (each subsystem's own ARE), ``structured``
    (computed by the coordinator, each subsystem applies its rows), ``weighted`` (the paper's
    gains, overlap weights computed by each subsystem from its peers' variances); window : the
    measurements the source lets run ahead (launch's --window, 1 when paced or lock-step), which
    says what the measured latency is: one step's own (1) or one step's with the queue (more);
    attitude_out : an IMU run's attitude published while aligning and at the end as ROS 2
    sensor_msgs/Imu (``ros2:/TOPIC`` or ``zenoh:KEY``; None: only the native JSON on
    ``odf/<run>/attitude``), with ros_keys and ros_domain; latency_window : every this many steps
    the coordinator prints the window's latency percentiles (0: never).
    """

    scenario: str = "paper"
    duration_s: float = 600.0
    rate_hz: float = 10.0
    mode: str = "fixed"
    decomposition: str = "odf"
    seed: int = 1
    ready_timeout_s: float = 60.0
    step_timeout_s: float = 10.0
    recover_timeout_s: float = 30.0
    dashboard: DashboardSpec | None = None
    report_path: str | None = None
    state_dir: str | None = None
    imu: ImuSpec | None = None
    system: str | None = None
    check_every: int = 1
    design: str = "paper"
    window: int = 1
    attitude_out: str | None = None
    ros_keys: str = "rmw_zenoh"
    ros_domain: int = 0
    latency_window: int = 10_000
    motion: MotionSpec | None = None

    def __post_init__(self) -> None:
        from ...filters.structured import DESIGNS

        if self.motion is not None:
            self._check_motion()
            return

        if self.attitude_out is not None:
            if self.imu is None:
                raise InputError(f"--publish-attitude {self.attitude_out}: an IMU run's option (--imu)")
            self.attitude_stream()
        check_int(self.window, "--window", minimum=1, maximum=wire.STEP_WINDOW)
        check_int(self.latency_window, "--latency-window", minimum=0)
        if self.design not in DESIGNS:
            raise InputError(f"--design: {self.design!r} is not one of {list(DESIGNS)}")
        if self.design != "paper" and self.mode != "fixed":
            raise InputError(f"--design {self.design}: a steady-state gain design, for --mode fixed only")
        check_int(self.check_every, "--check", minimum=0)
        if self.imu is not None and self.system is not None:
            raise InputError(f"--system {self.system} and --imu: an IMU run aligns with the paper's model")
        if self.imu is not None and self.check_every != 1:
            raise InputError(f"--check: an IMU run checks every step (its attitude's 1 sigma is the centralized "
                             f"filter's covariance), not {check_label(self.check_every)}")
        if self.imu is None:
            run_steps(self.duration_s, self.rate_hz, duration_name="--duration-s", rate_name="--rate-hz")
        else:
            check_number(self.rate_hz, "--rate-hz", minimum=0, strict=True)
            if self.imu.options.rate_hz != self.rate_hz:
                raise InputError(f"imu: the alignment's filter rate {self.imu.options.rate_hz:g} Hz is not the run's "
                                 f"--rate-hz {self.rate_hz:g}")
        if self.mode not in MODES:
            raise InputError(f"--mode: {self.mode!r} is not one of {list(MODES)}")
        check_int(self.seed, "--seed", minimum=0, maximum=MAX_SEED)
        check_number(self.ready_timeout_s, "--ready-timeout-s", minimum=0, strict=True)
        check_number(self.step_timeout_s, "--step-timeout-s", minimum=0, strict=True)
        check_number(self.recover_timeout_s, "--recover-timeout-s", minimum=0)

    def _check_motion(self) -> None:
        """A moving-base run's options: its own, and none of the others'."""
        if self.imu is not None:
            raise InputError("imu: a moving-base run's IMU log is its motion's (motion.imu), not an ImuSpec")
        for given, option in ((self.system, "--system"), (self.attitude_out, "--publish-attitude"),
                              (self.state_dir, "--restart's state")):
            if given is not None:
                raise InputError(f"{option}: not for a moving-base run (--gnss)")
        if self.check_every != 1:
            raise InputError(f"--check {check_label(self.check_every)}: a moving-base run checks every GNSS epoch "
                             "against the in-process ODF")
        if self.mode != "time-varying" or self.design != "paper":
            raise InputError(f"--mode {self.mode} --design {self.design}: a moving-base run's gains are the "
                             "subsystems' own Kalman recursions (time-varying, the paper's design)")
        check_number(self.rate_hz, "--rate-hz", minimum=0, strict=True)
        check_number(self.step_timeout_s, "--step-timeout-s", minimum=0, strict=True)
        check_number(self.ready_timeout_s, "--ready-timeout-s", minimum=0, strict=True)
        self.motion.options(self.rate_hz)      # the lever arm, latency and grade checked as align --gnss checks them

    def attitude_stream(self):
        """Where the attitude goes (odfdist.ros2.StreamName), or None."""
        from ...ros2 import parse_stream

        if self.attitude_out is None:
            return None
        return parse_stream(self.attitude_out, "--publish-attitude", self.ros_keys, self.ros_domain)

    # ------------------------------------------------------------ JSON, written once by launch
    def to_json(self) -> str:
        data = asdict(self)
        if self.motion is not None:
            data["motion"] = self.motion.to_dict()
        return json.dumps(data, indent=2)

    @classmethod
    def from_json(cls, text: str, source: str = "spec") -> "RunSpec":
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise InputError(f"{source}: not JSON: {exc}") from None
        if not isinstance(data, dict):
            raise InputError(f"{source}: top level must be an object")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(f"{source}: unknown field(s) {unknown}; known: {sorted(known)}")
        if data.get("dashboard") is not None:
            if not isinstance(data["dashboard"], dict):
                raise InputError(f"{source}: dashboard must be an object, got {data['dashboard']!r}")
            try:
                data["dashboard"] = DashboardSpec(**data["dashboard"])
            except TypeError as exc:
                raise InputError(f"{source}: dashboard: {exc}") from None
        if data.get("imu") is not None:
            data["imu"] = ImuSpec.from_dict(data["imu"], f"{source}: imu")
        if data.get("motion") is not None:
            data["motion"] = MotionSpec.from_dict(data["motion"], f"{source}: motion")
        return cls(**data)

    @classmethod
    def read(cls, path: str | Path) -> "RunSpec":
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as exc:
            raise InputError(f"--spec: cannot read {str(path)!r}: {exc.strerror}") from None
        return cls.from_json(text, f"--spec {path}")

    def problem(self):
        """The run's Scenario (an IMU run: the paper's) or GeneralSystem (--system)."""
        from ...model.general import load_problem

        return load_problem("paper" if self.imu else self.scenario, self.system)

    def subsystem_states(self) -> tuple[tuple[str, ...], ...]:
        """The state names of each subsystem of the run's decomposition."""
        if self.motion is not None:
            from ...imu.motion.gains import SUBSYSTEMS

            return SUBSYSTEMS
        return self.problem().decomposition_states(self.decomposition)

    def config(self, prepared=None):
        """The RunConfig the coordinator serves: the scenario's system, P0 and decomposition; for an
        IMU run the alignment model of the log (``prepared``: an imu.align.Prepared already made)."""
        from ...model.setup import check_run_arguments, initial_covariance
        from .runconfig import RunConfig

        if self.imu is not None:
            prep = prepared if prepared is not None else self.imu.prepare()
            setup = prep.setup
            return RunConfig(setup.system, setup.P0, self.subsystem_states(), self.mode, setup.rate_hz, setup.steps,
                             self.seed, setup.scenario.name, self.imu.to_dict())
        problem = self.problem()
        # the system, P0 and the steps: the discrete model is the coordinator's and the source's to make
        steps = check_run_arguments(self.duration_s, self.rate_hz)
        system = problem.system()
        subsystems = problem.decomposition_states(self.decomposition)
        return RunConfig(system, initial_covariance(problem, system), subsystems, self.mode, self.rate_hz, steps,
                         self.seed, problem.name, check_every=self.check_every, design=self.design)


@dataclass(frozen=True)
class LaunchSpec:
    """``odfdist launch``: the run, and how launch starts and watches its processes.

    run_id : None: a fresh random id; router : use a router already running at this endpoint;
    service_zenoh_config : a Zenoh configuration for every service; log_dir : keep logs and the
    report here (None: a temporary folder, removed at the end); timeout_s : give up after this
    long; speed : the source's pace in times real time (0: as fast as the filters go); window :
    unpaced, the measurements in flight ahead of the last completed step (1: lock-step);
    restart : restart a service that crashes, up to max_restarts times each; stream_timeout_s :
    a live stream (``run.imu.live``) silent this long has stopped; stream_axes : its messages' body
    axes (None: from their frame_id).
    """

    run: RunSpec = field(default_factory=RunSpec)
    run_id: str | None = None
    router: str | None = None
    service_zenoh_config: str | None = None
    zenoh_mode: str | None = None
    log_dir: str | None = None
    log_level: str = "WARNING"
    timeout_s: float = 900.0
    speed: float = 0.0
    window: int = 8
    restart: bool = False
    max_restarts: int = 5
    stream_timeout_s: float = 5.0
    stream_axes: str | None = None

    def __post_init__(self) -> None:
        if self.run_id is not None:
            check_run_id(self.run_id, "--run-id")
        if self.router is not None:
            check_endpoints("--router", [self.router])
        if self.zenoh_mode is not None and self.zenoh_mode not in ZENOH_MODES:
            raise InputError(f"--zenoh-mode: {self.zenoh_mode!r} is not one of {list(ZENOH_MODES)}")
        if self.log_level not in LOG_LEVELS:
            raise InputError(f"--log-level: {self.log_level!r} is not one of {list(LOG_LEVELS)}")
        check_number(self.timeout_s, "--timeout-s", minimum=0, strict=True)
        check_number(self.speed, "--speed", minimum=0)
        check_int(self.window, "--window", minimum=1, maximum=wire.STEP_WINDOW)  # receivers take no more
        check_int(self.max_restarts, "--max-restarts", minimum=0)
        check_number(self.stream_timeout_s, "--stream-timeout-s", minimum=0, strict=True)
        if self.service_zenoh_config is not None:
            for service in ("coordinator", "source", "subsystem-1"):
                path = self.service_zenoh_config.replace("{service}", service)
                if not Path(path).is_file():
                    raise InputError(f"--service-zenoh-config: {path!r} is not a file")

    def with_run(self, **changes: Any) -> "LaunchSpec":
        return replace(self, run=replace(self.run, **changes))
