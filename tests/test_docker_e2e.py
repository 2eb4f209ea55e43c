"""docker compose, end to end: the image built (from a Debian-made base where no registry answers),
the services brought up, the run completed and exact at every step, the dashboard served on the
published port, and ``down`` leaving no container, network or volume behind.  Skipped, saying
why, where no Docker daemon or compose is reachable."""

import json
import os
import secrets
import shutil
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from odfdist.runtime.run.processes import free_port

ROOT = Path(__file__).resolve().parents[1]
DOCKER = ROOT / "docker"
BASE_FROM_DEBIAN = "odfdist-base:bookworm"
ZENOH_IMAGE = "eclipse/zenoh:1.10.2"


def run(argv, timeout, **kwargs):
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, **kwargs)


def compose_command() -> list[str] | None:
    if shutil.which("docker") and run(["docker", "compose", "version"], 30).returncode == 0:
        return ["docker", "compose"]
    if shutil.which("docker-compose") and run(["docker-compose", "--version"], 30).returncode == 0:
        return ["docker-compose"]
    return None


def why_not() -> str | None:
    if not shutil.which("docker"):
        return "no docker command"
    info = run(["docker", "info", "--format", "{{.ServerVersion}}"], 30)
    if info.returncode != 0:
        return f"no Docker daemon reachable ({info.stderr.strip().splitlines()[-1] if info.stderr.strip() else 'docker info failed'})"
    if compose_command() is None:
        return "neither 'docker compose' nor docker-compose"
    return None


def have_image(name: str, pull: bool = True) -> bool:
    if run(["docker", "image", "inspect", name], 30).returncode == 0:
        return True
    return pull and run(["docker", "pull", name], 120).returncode == 0


def base_image() -> str:
    """python:3.11-slim where it can be had, else one made from Debian packages (once)."""
    if have_image("python:3.11-slim"):
        return "python:3.11-slim"
    if have_image(BASE_FROM_DEBIAN, pull=False):
        return BASE_FROM_DEBIAN
    if not shutil.which("debootstrap"):
        pytest.skip("python:3.11-slim cannot be pulled and debootstrap is not installed (docker/base-from-debian.sh)")
    made = run([str(DOCKER / "base-from-debian.sh"), BASE_FROM_DEBIAN], 1500)
    assert made.returncode == 0, made.stderr[-2000:]
    return made.stdout.strip()


def resources(project: str) -> dict[str, list[str]]:
    label = f"label=com.docker.compose.project={project}"
    return {kind: run(["docker", *cmd, "--filter", label], 60).stdout.split()
            for kind, cmd in (("containers", ["ps", "-aq"]), ("networks", ["network", "ls", "-q"]),
                              ("volumes", ["volume", "ls", "-q"]))}


def report_from(logs: str) -> dict | None:
    """The coordinator's JSON report (printed on stdout at the end of the run) from its log."""
    lines = logs.splitlines()
    starts = [i for i, line in enumerate(lines) if line == "{"]
    for start in reversed(starts):
        for end in range(start + 1, len(lines)):
            if lines[end] == "}":
                try:
                    return json.loads("\n".join(lines[start:end + 1]))
                except ValueError:
                    break
    return None


@pytest.mark.skipif(why_not() is not None, reason=str(why_not()))
def test_compose_runs_a_paper_scenario_end_to_end(tmp_path):
    compose = compose_command()
    base = base_image()
    made = run([str(DOCKER / "wheels.sh"), sys.executable], 1500)   # odfdist's wheel from this tree, every time
    assert made.returncode == 0, made.stderr[-2000:]
    files = ["-f", str(DOCKER / "compose.yaml")]
    if not have_image(ZENOH_IMAGE):
        files += ["-f", str(DOCKER / "compose.odfdist-router.yaml")]   # the router from odfdist's own image
    project = f"odfe2e{os.getpid()}"
    port = free_port()
    env = {**os.environ, "ODFDIST_RUN_KEY": secrets.token_hex(32), "ODFDIST_RUN_ID": project,
           "ODFDIST_BASE_IMAGE": base, "ODFDIST_DURATION_S": "30", "ODFDIST_SPEED": "0",
           "ODFDIST_DASHBOARD_HOLD_S": "20", "ODFDIST_DASHBOARD_PORT": str(port), "COMPOSE_DOCKER_CLI_BUILD": "1"}
    cmd = [*compose, "-p", project, *files]
    try:
        up = run([*cmd, "up", "--build", "-d"], 1500, env=env, cwd=DOCKER)
        assert up.returncode == 0, up.stdout[-2000:] + up.stderr[-3000:]
        coordinator = run([*cmd, "ps", "-q", "coordinator"], 60, env=env, cwd=DOCKER).stdout.strip()
        assert coordinator, "no coordinator container"
        # the dashboard from the published port while the coordinator holds it after the run
        deadline = time.monotonic() + 600
        state = None
        while time.monotonic() < deadline:
            try:
                state = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/state", timeout=10).read())
                if state["run"]["phase"] in ("completed", "failed"):
                    break
            except OSError:
                pass
            time.sleep(1.0)
        logs = lambda: run([*cmd, "logs", "--no-color"], 120, env=env, cwd=DOCKER).stdout  # noqa: E731
        assert state is not None and state["run"]["phase"] == "completed", logs()[-4000:]
        assert state["run"]["step"] == 300
        page = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=30).read().decode()
        assert "odfdist" in page.lower()
        # the report, which the coordinator prints when the hold ends
        report = None
        while report is None and time.monotonic() < deadline:
            report = report_from(run(["docker", "logs", coordinator], 60).stdout)
            if report is None:
                time.sleep(2.0)
        assert report is not None, logs()[-4000:]
        assert report["steps"] == report["steps_planned"] == 300 and report["error"] is None
        assert report["check"]["steps_checked"] == 300 and report["max_rel_diff"] < 1e-9
        assert not report["integrity_errors"]
    finally:
        down = run([*cmd, "down", "-v", "--remove-orphans", "--timeout", "5"], 300, env=env, cwd=DOCKER)
    assert down.returncode == 0, down.stderr[-2000:]
    assert resources(project) == {"containers": [], "networks": [], "volumes": []}
