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
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path


class LaunchError(RuntimeError):
    pass


def child_processes(parent: int) -> dict[int, str]:
    """{pid: command line} of the processes whose parent is ``parent`` (Linux /proc)."""
    out = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            ppid = int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1])
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except (OSError, ValueError, IndexError):
            continue
        if ppid == parent:
            out[int(entry)] = cmd
    return out


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(host: str, port: int, timeout_s: float, proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise LaunchError(f"router exited with status {proc.returncode} before listening on {host}:{port}")
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise LaunchError(f"router not listening on {host}:{port} within {timeout_s:g} s")


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen
    log_path: Path
    argv: list[str] = field(default_factory=list)
    env: dict[str, str] | None = None
    restarts: int = 0
    prefix: list[str] = field(default_factory=list)

    def tail(self, lines: int = 12) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


@dataclass
class Cluster:
    """The processes of one run, stopped together."""

    log_dir: Path
    procs: list[Proc] = field(default_factory=list)

    def start(self, name: str, argv: list[str], env: dict[str, str] | None = None,
              prefix: list[str] | None = None) -> Proc:
        """Start ``python -m odfdist ARGV`` as service ``name``; ``prefix`` runs it through another
        command (``["ip", "netns", "exec", NS]`` puts it on a test host of its own)."""
        log_path = self.log_dir / f"{name}.log"
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        prefix = list(prefix or [])
        proc = Proc(name, self._spawn(argv, env, log_path, "wb", prefix), log_path, list(argv), env, prefix=prefix)
        self.procs.append(proc)
        return proc

    @staticmethod
    def _spawn(argv, env, log_path, mode, prefix=()) -> subprocess.Popen:
        with open(log_path, mode) as log_file:
            return subprocess.Popen([*prefix, sys.executable, "-m", "odfdist", *argv], stdout=log_file,
                                    stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                    start_new_session=True)

    def restart(self, proc: Proc) -> None:
        """Start a service that exited again, with the same arguments (its log continues)."""
        proc.restarts += 1
        with open(proc.log_path, "ab") as f:
            f.write(f"--- restart {proc.restarts} (previous exit status {proc.popen.returncode}) ---\n".encode())
        proc.popen = self._spawn(proc.argv, proc.env, proc.log_path, "ab", proc.prefix)

    def failed(self, exclude: tuple[str, ...] = ()) -> Proc | None:
        for p in self.procs:
            if p.name not in exclude and p.popen.poll() not in (None, 0):
                return p
        return None

    def stop(self, grace_s: float = 5.0) -> None:
        """Wait for the services to end by themselves, then SIGTERM, then SIGKILL; router last."""
        order = [p for p in self.procs if p.name != "router"] + [p for p in self.procs if p.name == "router"]
        deadline = time.monotonic() + grace_s
        for p in order:
            if p.name == "router":
                break
            _wait(p.popen, deadline)
        for p in order:
            if p.popen.poll() is None:
                _signal(p.popen, signal.SIGTERM)
                _wait(p.popen, time.monotonic() + 3.0)
            if p.popen.poll() is None:
                _signal(p.popen, signal.SIGKILL)
                p.popen.wait(timeout=5)


def _wait(popen: subprocess.Popen, deadline: float) -> None:
    try:
        popen.wait(timeout=max(0.0, deadline - time.monotonic()))
    except subprocess.TimeoutExpired:
        pass


def _signal(popen: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(popen.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def launch(args) -> dict:
    """Run everything; returns the coordinator's report with launch's own fields added."""
    run_id = args.run_id or f"r{secrets.token_hex(6)}"
    log_dir = Path(args.log_dir) if args.log_dir else Path(tempfile.mkdtemp(prefix=f"odfdist-{run_id}-"))
    log_dir.mkdir(parents=True, exist_ok=True)
    cluster = Cluster(log_dir)
    report_path = log_dir / "report.json"
    t0 = time.perf_counter()

    def interrupted(signum, frame):  # stop the services too: they run in sessions of their own
        raise LaunchError(f"interrupted by signal {signum}")

    previous = {sig: signal.signal(sig, interrupted) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        if args.router:
            endpoint = args.router
        else:
            port = free_port()
            endpoint = f"tcp/127.0.0.1:{port}"
            router = cluster.start("router", ["router", "--listen", endpoint])
            wait_for_port("127.0.0.1", port, 20.0, router.popen)
        common = ["--run-id", run_id, "--connect", endpoint, "--log-level", args.log_level]
        state_dir = log_dir / "coordinator-state"
        if args.restart:
            state_dir.mkdir(exist_ok=True)
        if args.zenoh_mode:
            common += ["--zenoh-mode", args.zenoh_mode]
        if getattr(args, "service_zenoh_config", None):
            common += ["--zenoh-config", args.service_zenoh_config]
        coordinator = cluster.start("coordinator", [
            "coordinator", *common, "--scenario", args.scenario, "--duration-s", repr(args.duration_s),
            "--rate-hz", repr(args.rate_hz), "--mode", args.mode, "--decomposition", args.decomposition,
            "--seed", str(args.seed), "--report", str(report_path),
            "--ready-timeout-s", repr(args.ready_timeout_s), "--step-timeout-s", repr(args.step_timeout_s),
            "--recover-timeout-s", repr(args.recover_timeout_s if args.restart else 0.0), *dashboard_args(args),
            *(["--state-dir", str(state_dir)] if args.restart else [])])
        cluster.start("source", ["source", *common, "--speed", repr(args.speed)])
        k = n_subsystems(args)
        for i in range(1, k + 1):
            cluster.start(f"subsystem-{i}", ["subsystem", *common, "--index", str(i)])
        deadline = time.monotonic() + args.timeout_s
        while True:
            if coordinator.popen.poll() is not None:
                # killed (negative status) or crashed: with --restart it resumes from its state dir;
                # 0 is a completed run and 3 a run that failed for a reason of its own
                if not (args.restart and coordinator.popen.returncode not in (0, 3)
                        and coordinator.restarts < args.max_restarts):
                    break
                cluster.restart(coordinator)
            if args.restart:
                for p in cluster.procs:
                    # a crash (non-zero status); a service told to stop exits with 0.  The router
                    # comes back on the same endpoint, and the sessions reconnect to it.
                    if p.name != "coordinator" and p.popen.poll() not in (None, 0) \
                            and p.restarts < args.max_restarts:
                        cluster.restart(p)
            bad = cluster.failed(exclude=("coordinator",))
            if bad is not None:
                raise LaunchError(f"{bad.name} exited with status {bad.popen.returncode}:\n{bad.tail()}")
            if time.monotonic() > deadline:
                raise LaunchError(f"the run did not complete within --timeout-s {args.timeout_s:g}")
            time.sleep(0.05)
        if coordinator.popen.returncode != 0:
            report = _read_report(report_path)
            why = (report or {}).get("error") or coordinator.tail()
            raise LaunchError(f"coordinator exited with status {coordinator.popen.returncode}: {why}")
    finally:
        cluster.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    report = _read_report(report_path)
    if report is None:
        raise LaunchError(f"no report from the coordinator in {report_path}")
    bad = cluster.failed()
    if bad is not None and not (args.restart and bad.name != "coordinator"):
        raise LaunchError(f"{bad.name} exited with status {bad.popen.returncode}:\n{bad.tail()}")
    report["launch_wall_s"] = time.perf_counter() - t0
    report["log_dir"] = str(log_dir)
    report["processes"] = {p.name: p.popen.pid for p in cluster.procs}
    report["restarts"] = {p.name: p.restarts for p in cluster.procs if p.restarts}
    if report["steps"] != report["steps_planned"]:
        raise LaunchError(f"run incomplete: {report['steps']} of {report['steps_planned']} steps")
    return report


def dashboard_args(args) -> list[str]:
    if getattr(args, "dashboard", None) is None:
        return []
    out = ["--dashboard", str(args.dashboard), "--dashboard-host", args.dashboard_host,
           "--dashboard-hold-s", repr(args.dashboard_hold_s)]
    return out + (["--bench-json", args.bench_json] if args.bench_json else [])


def n_subsystems(args) -> int:
    from ..model.scenario import load_scenario

    return len(load_scenario(args.scenario).decomposition_states(args.decomposition))


def _read_report(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None
