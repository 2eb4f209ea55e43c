"""The OS processes of a run: each service started in its own process group with its log,
watched, and stopped (SIGTERM, then SIGKILL) so that none outlives the run; ports, a router's
readiness, a process's children and how it ended."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ...errors import OdfdistError
from ..transport.linkkeys import LINK_KEYS_ENV
from ..transport.options import RUN_KEY_ENV
from ..transport.service import PARENT_ENV


class LaunchError(OdfdistError):
    """The run did not complete; the message says which service failed and how, or why."""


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
        # the run's master secret stays with launch: a service holds its own links' keys only
        inherited = {k: v for k, v in os.environ.items() if k not in (RUN_KEY_ENV, LINK_KEYS_ENV)}
        env = {**inherited, "PYTHONUNBUFFERED": "1", PARENT_ENV: str(os.getpid()), **(env or {})}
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

    def kill(self) -> None:
        """SIGKILL every process at once (launch interrupted a second time)."""
        for p in self.procs:
            if p.popen.poll() is None:
                _signal(p.popen, signal.SIGKILL)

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
    """Wait until the deadline; a process still running then is signalled by the caller."""
    with contextlib.suppress(subprocess.TimeoutExpired):
        popen.wait(timeout=max(0.0, deadline - time.monotonic()))


def _signal(popen: subprocess.Popen, sig: int) -> None:
    """Signal a service's process group; one that has already exited has nothing left to signal."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(popen.pid, sig)


STOPPED_S = 5.0   # with --restart, a service stopped (SIGSTOP: state T) this long is killed and restarted


def is_stopped(pid: int) -> bool:
    """Whether a process is stopped (state T, e.g. by SIGSTOP), from /proc."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "T"
    except (OSError, IndexError):
        return False


def how_it_ended(returncode: int) -> str:
    """'was killed by SIGKILL' or 'exited with status 1'."""
    if returncode < 0:
        try:
            return f"was killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"was killed by signal {-returncode}"
    return f"exited with status {returncode}"
