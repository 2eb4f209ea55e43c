"""``odfdist launch``: the whole distributed run on this machine, one OS process per service.

Starts the router (unless ``--router ENDPOINT`` names one already running, e.g. zenohd),
the coordinator, the source and K subsystem filters as separate processes with their own
Zenoh sessions (``python -m odfdist <service>``), waits for the coordinator's report,
shuts everything down and leaves no process behind.  A service that fails, or a run that
does not complete, makes launch exit non-zero with the failing service's last log lines.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Callable

from ...model.checks import output_folder
from .events import DashboardEvent, ProgressEvent, parse_event
from ..transport.options import RUN_KEY_ENV
from .processes import (
    STOPPED_S,
    Cluster,
    LaunchError,
    Proc,
    _signal,
    free_port,
    how_it_ended,
    is_stopped,
    wait_for_port,
)
from .spec import LaunchSpec


EXACT_TOL = 1e-9  # the contracted estimate must equal the centralized one to this (relative)


def prepare_log_dir(path: str | None, run_id: str) -> tuple[Path, bool]:
    """(the run's log folder, whether it is a temporary one to remove at the end)."""
    if path is None:
        return Path(tempfile.mkdtemp(prefix=f"odfdist-{run_id}-")), True
    folder = output_folder(path, "--log-dir")
    (folder / "report.json").unlink(missing_ok=True)  # an earlier run's report must never stand for this one
    return folder, False


def check_router(endpoint: str, timeout_s: float = 3.0) -> None:
    """A tcp/tls router endpoint must accept connections (so an unreachable one is named at once)."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    if proto not in ("tcp", "tls"):
        return
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            return
    except OSError as exc:
        raise LaunchError(f"--router: nothing accepts connections at {endpoint} ({exc.strerror or exc}): "
                          "start the router first, or leave out --router to have launch start one") from None


def check_dashboard_port(dashboard) -> None:
    """A fixed ``--dashboard`` port must be free on its host before any service starts (the coordinator
    serves it only after the services are ready: a taken port would be found only then)."""
    if dashboard is None or not dashboard.port:
        return
    try:
        with socket.socket(socket.AF_INET6 if ":" in dashboard.host else socket.AF_INET) as probe:
            probe.bind((dashboard.host, dashboard.port))
    except OSError as exc:
        raise LaunchError(f"--dashboard: port {dashboard.port} on {dashboard.host} is not free "
                          f"({exc.strerror or exc}): another program serves it; give another port or 0 for any") from None


class Progress:
    """Reads the coordinator's progress and dashboard events (runtime.run.events) from its log as the run goes."""

    def __init__(self, proc: Proc, on_step: Callable[[int, int], None] | None,
                 on_notice: Callable[[str], None] | None) -> None:
        self.proc, self.on_step, self.on_notice = proc, on_step, on_notice
        self.offset = 0
        self.step = 0
        self.steps = 0
        self.waiting: list[str] = []
        self.changed = time.monotonic()   # when the step last advanced
        self.seen = 0.0                   # when the last progress line was read

    def poll(self) -> None:
        try:
            with open(self.proc.log_path, "rb") as f:
                f.seek(self.offset)
                chunk = f.read()
        except OSError:
            return
        end = chunk.rfind(b"\n") + 1
        self.offset += end
        for line in chunk[:end].decode(errors="replace").splitlines():
            event = parse_event(line)
            if isinstance(event, ProgressEvent):
                self.waiting = list(event.waiting)
                if event.step != self.step or not self.seen:   # a stall counts from the first event
                    self.changed = time.monotonic()
                self.seen = time.monotonic()
                self.step, self.steps = event.step, event.steps
                if self.on_step is not None:
                    self.on_step(self.step, self.steps)
            elif isinstance(event, DashboardEvent) and self.on_notice is not None:
                self.on_notice(f"dashboard: {event.url}")


class Watchdog:
    """With --restart: services alive but holding the run up are killed, so that the restart of
    crashed services brings them back.

    * stopped (SIGSTOP: state T) for STOPPED_S;
    * making no progress: the step the coordinator (itself still reporting) waits on has not
      moved for ``stall_s``; the services it waits for go one at a time (a subsystem waiting for a
      hung peer's exchange looks the same from the coordinator), the next if the step still
      stalls, and round again once each has gone.
    """

    def __init__(self, cluster: Cluster, progress: "Progress", stall_s: float) -> None:
        self.cluster, self.progress, self.stall_s = cluster, progress, stall_s
        self.stopped: dict[str, float] = {}   # service -> when it was first seen stopped
        self.stalled_step = -1                # the step stuck, and whom its stall has killed
        self.stall_killed: set[str] = set()

    def _kill(self, proc: Proc) -> None:
        _signal(proc.popen, signal.SIGKILL)
        proc.popen.wait(timeout=5)

    def check(self, now: float) -> None:
        for p in self.cluster.procs:
            if p.popen.poll() is None and is_stopped(p.popen.pid):
                self.stopped.setdefault(p.name, now)
                if now - self.stopped[p.name] > STOPPED_S:
                    self._kill(p)
                    self.stopped.pop(p.name, None)
            else:
                self.stopped.pop(p.name, None)
        progress = self.progress
        if progress.step != self.stalled_step:
            self.stalled_step, self.stall_killed = progress.step, set()
        if progress.waiting and now - progress.seen < 2.0 and now - progress.changed > self.stall_s:
            candidates = [n for n in progress.waiting if n not in self.stall_killed]
            if not candidates:   # each has gone once: round again
                self.stall_killed, candidates = set(), list(progress.waiting)
            victim = next((p for p in self.cluster.procs if p.name == candidates[0] and p.popen.poll() is None), None)
            if victim is not None:
                self.stall_killed.add(victim.name)
                self._kill(victim)
            progress.changed = now


#: every service's environment: K + 2 processes share the cores, and an idle multithreaded BLAS
#: spins and takes them (the coordinator's centralized reference process sets its own threads)
ONE_BLAS_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def check_run_plan(spec: LaunchSpec) -> dict[int, set[int]]:
    """Build the run here first (scenario, decomposition, every subsystem's gain in fixed mode),
    so that a run that cannot work fails with one line before any process starts; returns each
    subsystem's neighbours (1-based: those it exchanges contributions with, either way)."""
    from ...filters.distributed import exchange_pairs, plan_parts
    from ..services.steprecords import check_record_size

    config = spec.run.config()
    check_record_size(config)
    parts = plan_parts(config.system.scaled(), config.subsystems, config.mode, config.rate_hz)
    neighbours: dict[int, set[int]] = {i: set() for i in range(1, config.n_subsystems + 1)}
    for i, j in exchange_pairs(parts):
        neighbours[i + 1].add(j + 1)
        neighbours[j + 1].add(i + 1)
    return neighbours


def check_motion_plan(spec: LaunchSpec) -> dict[int, set[int]]:
    """A moving-base run: both logs read and the coarse alignment in motion found here first, so
    that a run that cannot work fails with one line before any process starts; its subsystems
    exchange nothing with each other (their gains meet in the coordinator), so no neighbours."""
    from ...imu.motion.driver import coarse_of

    run = spec.run
    if run.motion.live is None:   # a live run's logs are still to come
        coarse_of(*run.motion.read(run.rate_hz))
    return {i: set() for i in range(1, len(run.subsystem_states()) + 1)}


class LinkKeys:
    """The run's key rings, derived by launch from its master secret (linkkeys): each service's
    environment gets its own ring only."""

    def __init__(self, master: bytes, run_id: str, n_subsystems: int) -> None:
        self.master, self.run_id, self.n = master, run_id, n_subsystems
        self.neighbours: dict[int, set[int]] | None = None

    def env(self, service: str) -> dict[str, str]:
        from ..transport.linkkeys import LINK_KEYS_ENV, key_rings, run_links

        if service.startswith("subsystem-") and self.neighbours is None:
            raise LaunchError("the subsystems' links need the decomposition (check_run_plan) first")
        ring = key_rings(self.master, self.run_id, run_links(self.n, self.neighbours or {}))[service]
        return {LINK_KEYS_ENV: ring.to_json()}


def launch(spec: LaunchSpec, on_step: Callable[[int, int], None] | None = None,
           on_notice: Callable[[str], None] | None = None) -> dict:
    """Run everything; returns the coordinator's report with launch's own fields added.

    on_step(k, steps) : called as the run progresses; on_notice(text) : a line for the user
    (the dashboard's address).  A temporary log folder is removed after a completed run and
    kept (and named in the error) after a failed one.
    """
    run_id = spec.run_id or f"r{secrets.token_hex(6)}"
    live = spec.run.imu is not None and spec.run.imu.live
    # a live moving-base run: no source (its coordinator records the streams), but Ctrl-C ends it with its answer
    interruptible = live or (spec.run.motion is not None and spec.run.motion.live is not None)
    if live and spec.speed > 0:
        raise LaunchError(f"--speed {spec.speed:g}: a live stream ({spec.run.imu.stream}) comes at its own pace")
    # the run's secret: the master of its link keys (linkkeys), in no service's hands; each service
    # gets its own links' keys in its environment (never on a command line).  A deployment across
    # hosts derives them the same way (make-certs), or shares one key (ODFDIST_RUN_KEY).
    given = os.environ.get(RUN_KEY_ENV)
    links = LinkKeys(bytes.fromhex(given) if given else secrets.token_bytes(32), run_id,
                     len(spec.run.subsystem_states()))
    if spec.run.motion is not None:
        links.neighbours = check_motion_plan(spec)
    elif not live:
        links.neighbours = check_run_plan(spec)   # a live run's model needs the stream's coarse window
    if spec.router:
        check_router(spec.router)
    check_dashboard_port(spec.run.dashboard)
    log_dir, temporary = prepare_log_dir(spec.log_dir, run_id)
    cluster = Cluster(log_dir)
    report_path = log_dir / "report.json"
    t0 = time.perf_counter()
    signals = []
    started: dict[str, Proc] = {}   # the coordinator, once started (a live run's first Ctrl-C goes to it)
    progress = None

    def interrupted(signum, frame):  # stop the services too: they run in sessions of their own
        signals.append(signum)
        coordinator = started.get("coordinator")
        if len(signals) > 1:   # a second Ctrl-C: no more waiting
            cluster.kill()
        elif interruptible and coordinator is not None and coordinator.popen.poll() is None:
            # a live run's first Ctrl-C: the coordinator ends at the last completed step and reports
            os.kill(coordinator.popen.pid, signal.SIGUSR1)
            if on_notice is not None:
                on_notice("interrupted: ending at the last completed step (Ctrl-C again to stop at once)")
            return
        raise LaunchError(f"interrupted by {signal.Signals(signum).name}")

    previous = {sig: signal.signal(sig, interrupted) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        coordinator, progress = _start_services(spec, cluster, links, log_dir, report_path, live, on_step, on_notice)
        started["coordinator"] = coordinator
        _supervise(spec, cluster, coordinator, progress)
        report = _checked_report(coordinator, report_path)
    except LaunchError as exc:
        raise LaunchError(f"{exc}\nlogs kept in {log_dir}") from None
    finally:
        cluster.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    bad = cluster.failed()
    if bad is not None and not (spec.restart and bad.name != "coordinator"):
        raise LaunchError(_service_failed(bad, progress, spec) + f"\nlogs kept in {log_dir}")
    if temporary:   # a completed run: its logs go (a failed one's are kept, above)
        shutil.rmtree(log_dir, ignore_errors=True)
    report["launch_wall_s"] = time.perf_counter() - t0
    report["log_dir"] = None if temporary else str(log_dir)
    report["processes"] = {p.name: p.popen.pid for p in cluster.procs}
    report["restarts"] = {p.name: p.restarts for p in cluster.procs if p.restarts}
    report["window"] = 1 if spec.speed > 0 else spec.window
    return report


def _start_services(spec: LaunchSpec, cluster: Cluster, links: "LinkKeys", log_dir: Path, report_path: Path,
                    live: bool, on_step, on_notice) -> tuple[Proc, "Progress"]:
    """The router (unless --router names one), the source, the coordinator and every subsystem, each
    with its own links' keys and one BLAS thread; a live run's source first, until the stream's
    coarse window is in (the run's model comes from it).  Returns the coordinator and its progress."""
    if spec.router:
        endpoint = spec.router
    else:
        port = free_port()
        endpoint = f"tcp/127.0.0.1:{port}"
        router = cluster.start("router", ["router", "--listen", endpoint, "--run-id", links.run_id])
        wait_for_port("127.0.0.1", port, 20.0, router.popen)
    common = ["--run-id", links.run_id, "--connect", endpoint, "--log-level", spec.log_level]
    if spec.zenoh_mode:
        common += ["--zenoh-mode", spec.zenoh_mode]

    def zenoh_config(service: str) -> list[str]:
        """--zenoh-config for a service: the one file, or its own where the path names {service}."""
        if not spec.service_zenoh_config:
            return []
        return ["--zenoh-config", spec.service_zenoh_config.replace("{service}", service)]

    def start(name: str, argv: list[str]) -> Proc:
        return cluster.start(name, [*argv[:1], *common, *zenoh_config(name), *argv[1:]],
                             env={**links.env(name), **ONE_BLAS_THREAD})

    # a moving-base run keeps no state: a restarted coordinator aligns the logs again from the start
    keep_state = spec.restart and spec.run.motion is None
    state_dir = log_dir / "coordinator-state"
    if keep_state:
        state_dir.mkdir(exist_ok=True)
    run = replace(spec.run, report_path=str(report_path), state_dir=str(state_dir) if keep_state else None,
                  recover_timeout_s=spec.run.recover_timeout_s if spec.restart else 0.0,
                  window=1 if spec.speed > 0 else spec.window)
    if run.motion is not None and run.motion.live is not None:   # the coordinator records the streams here
        run = replace(run, motion=run.motion.with_spools(str(log_dir)))
    source_argv = ["source", "--speed", repr(spec.speed), "--window", str(spec.window)]
    if live:
        # the source records the stream from now on; the model comes from its spool's coarse window
        run = replace(run, imu=run.imu.with_path(str(log_dir / "stream.csv")))
        source = start("source", [*source_argv, *live_source_options(spec, run)])
        wait_for_coarse_window(run, source, spec, on_notice)
        links.neighbours = check_run_plan(replace(spec, run=run))
    spec_path = log_dir / "spec.json"
    spec_path.write_text(run.to_json())
    coordinator = start("coordinator", ["coordinator", "--spec", str(spec_path)])
    progress = Progress(coordinator, on_step, on_notice)
    if not live and run.motion is None:   # a moving-base run has no source: its coordinator reads the logs
        start("source", source_argv)
    for i in range(1, len(run.subsystem_states()) + 1):
        start(f"subsystem-{i}", ["subsystem", "--index", str(i), *(["--motion"] if run.motion else [])])
    return coordinator, progress


def _supervise(spec: LaunchSpec, cluster: Cluster, coordinator: Proc, progress: "Progress") -> None:
    """Follow the run until the coordinator exits: its progress, and with --restart a crashed or
    stalled service restarted (the coordinator resumes from its state folder); a service that fails
    otherwise, or a run past --timeout-s, is a LaunchError."""
    deadline = time.monotonic() + spec.timeout_s
    watchdog = Watchdog(cluster, progress, stall_s=spec.run.step_timeout_s / 2)
    while True:
        progress.poll()
        if coordinator.popen.poll() is not None:
            # killed (negative status) or crashed: with --restart it resumes from its state dir;
            # 0 is a completed run and 3 a run that failed for a reason of its own
            if not (spec.restart and coordinator.popen.returncode not in (0, 3)
                    and coordinator.restarts < spec.max_restarts):
                break
            cluster.restart(coordinator)
        if spec.restart:
            watchdog.check(time.monotonic())
            for p in cluster.procs:
                # a crash (non-zero status); a service told to stop exits with 0.  The router
                # comes back on the same endpoint, and the sessions reconnect to it.
                if p.name != "coordinator" and p.popen.poll() not in (None, 0) and p.restarts < spec.max_restarts:
                    cluster.restart(p)
        bad = cluster.failed(exclude=("coordinator",))
        if bad is not None:
            raise LaunchError(_service_failed(bad, progress, spec))
        if time.monotonic() > deadline:
            raise LaunchError(f"the run did not complete within --timeout-s {spec.timeout_s:g} "
                              f"(at step {progress.step} of {progress.steps or '?'})")
        time.sleep(0.05)
    progress.poll()


def _checked_report(coordinator: Proc, report_path: Path) -> dict:
    """The coordinator's report, or a LaunchError saying why the run does not count: the coordinator
    failed, no report, steps missing, integrity errors, or the estimate off the centralized one."""
    if coordinator.popen.returncode != 0:
        report = _read_report(report_path)
        why = (report or {}).get("error") or coordinator.tail()
        raise LaunchError(f"coordinator {how_it_ended(coordinator.popen.returncode)}: {why}")
    report = _read_report(report_path)
    if report is None:
        raise LaunchError(f"no report from the coordinator in {report_path}")
    if report["steps"] != report["steps_planned"] and not report.get("ended_early"):
        raise LaunchError(f"run incomplete: {report['steps']} of {report['steps_planned']} steps")
    if report.get("integrity_errors"):
        raise LaunchError(f"integrity errors: {'; '.join(report['integrity_errors'][:3])}")
    checked = report["check"]["steps_checked"]
    if checked and (report["max_rel_diff"] is None or report["max_rel_diff"] > EXACT_TOL):
        raise LaunchError(f"the contracted estimate differs from the centralized one by {report['max_rel_diff']} "
                          f"(relative), more than {EXACT_TOL:g}")
    return report


def live_source_options(spec: LaunchSpec, run) -> list[str]:
    """The source's options for a live stream: where from, the spool, and a configuration wait that
    covers the coarse window (the coordinator starts once the window is in)."""
    imu = run.imu
    return ["--live", imu.stream, "--spool", imu.path, "--ros-keys", run.ros_keys, "--ros-domain", str(run.ros_domain),
            *(["--axes", spec.stream_axes] if spec.stream_axes else []), "--stream-timeout-s", repr(spec.stream_timeout_s),
            "--config-timeout-s", repr(imu.options.coarse_s + run.ready_timeout_s + 60.0)]


def spool_span_s(path: Path) -> float | None:
    """The time the spool's last whole row holds (s from the stream's first sample), None before any."""
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - 4096))
            tail = f.read().decode("ascii", errors="replace")
    except OSError:
        return None
    rows = [line for line in tail.split("\n")[:-1] if line and not line.startswith("time")]
    if not rows:
        return None
    try:
        return float(rows[-1].split(",", 1)[0])
    except ValueError:
        return None


def stream_arrivals(spool: str) -> str | None:
    """The source's line on what the live stream brought so far (messages, refusals with the first
    reason, gaps), or None before it wrote one."""
    from ..services.source import ARRIVED_SUFFIX

    try:
        return Path(spool + ARRIVED_SUFFIX).read_text(encoding="utf-8").strip() or None
    except OSError:
        return None


def wait_for_coarse_window(run, source: Proc, spec: LaunchSpec, on_notice) -> None:
    """Until the spool holds the coarse window and 10 filter steps: the stream's first samples, from
    which the run's model is built.  A stream that never comes, or stops, fails with one line."""
    imu = run.imu
    needed_s = imu.options.coarse_s + 10.0 / run.rate_hz + 0.5
    start = time.monotonic()
    last_span, last_change, next_notice = None, start, start + 5.0
    arrivals_said, next_arrivals = None, start   # what the stream refused, said as it changes (every 2 s at most)
    while True:
        if source.popen.poll() is not None:
            raise LaunchError(f"source {how_it_ended(source.popen.returncode)} while recording {imu.stream}:\n"
                              f"{source.tail()}")
        span = spool_span_s(Path(imu.path))
        now = time.monotonic()
        if span is not None and span >= needed_s:
            return
        if span != last_span:
            last_span, last_change = span, now
        if span is None and now - start > run.ready_timeout_s:
            arrived = stream_arrivals(imu.path) or "the source has not subscribed"
            raise LaunchError(f"--imu {imu.stream}: no sensor_msgs/Imu arrived within --ready-timeout-s "
                              f"{run.ready_timeout_s:g} s ({arrived}; is it published through this router? "
                              f"imu-sim --publish {imu.stream} --connect ENDPOINT publishes one)")
        if span is not None and now - last_change > spec.stream_timeout_s:
            raise LaunchError(f"--imu {imu.stream}: the stream stopped after {span:.1f} s of the {needed_s:.1f} s the "
                              "coarse window needs")
        if on_notice is not None and now >= next_arrivals:
            arrived = stream_arrivals(imu.path)
            if arrived and "refused" in arrived and arrived != arrivals_said:
                on_notice(f"--imu {imu.stream}: {arrived}")
                arrivals_said = arrived
            next_arrivals = now + 2.0
        if on_notice is not None and now >= next_notice:
            on_notice(f"recording {imu.stream}: {span or 0.0:.0f} of {needed_s:.0f} s for the coarse window")
            next_notice = now + 5.0
        time.sleep(0.1)


def _service_failed(proc: Proc, progress: Progress, spec: LaunchSpec) -> str:
    where = f" at step {progress.step} of {progress.steps}" if progress.steps else " before the run started"
    text = f"{proc.name} {how_it_ended(proc.popen.returncode)}{where}"
    if proc.popen.returncode < 0 and not spec.restart:
        text += ("; nothing restarts it without --restart (launch --restart restarts a crashed service, "
                 "which resumes from the coordinator's checkpoint)")
    elif proc.popen.returncode < 0:
        text += f"; restarted {proc.restarts} times, the most --max-restarts {spec.max_restarts} allows"
    tail = proc.tail()
    return text + (f":\n{tail}" if tail and proc.popen.returncode > 0 else "")


def _read_report(path: Path) -> dict | None:
    try:
        report = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return report if isinstance(report, dict) else None
