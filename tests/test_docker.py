"""The docker deployment, checked without a Docker engine: compose file and Dockerfile structure."""

import re
import shlex
from pathlib import Path

import yaml

from odfdist.cli import build_parser

DOCKER = Path(__file__).resolve().parents[1] / "docker"


def compose():
    return yaml.safe_load((DOCKER / "compose.yaml").read_text())


def test_compose_has_router_source_two_subsystems_and_coordinator():
    services = compose()["services"]
    assert set(services) == {"router", "coordinator", "source", "subsystem-1", "subsystem-2"}
    router = services["router"]
    assert router["image"].startswith("eclipse/zenoh")
    mount = router["volumes"][0].split(":")
    assert (DOCKER / mount[0]).resolve().is_file() and mount[1] == "/etc/zenoh/router.json5"
    # nothing published unauthenticated: the dashboard on this host's loopback only, the router on the
    # compose network only, every service given the run's key (compose refuses to start without one)
    assert services["coordinator"]["ports"] == ["127.0.0.1:${ODFDIST_DASHBOARD_PORT:-8080}:8080"]
    assert "ports" not in services["router"]
    assert all("ODFDIST_RUN_KEY:?" in str(s.get("environment")) for n, s in services.items() if n != "router")
    for name in ("coordinator", "source", "subsystem-1", "subsystem-2"):
        svc = services[name]
        assert svc["environment"]["ODFDIST_ZENOH_CONNECT"].endswith("tcp/router:7447}")
        assert svc["depends_on"] == ["router"]
        assert svc["build"]["dockerfile"] == "docker/Dockerfile"


def test_compose_commands_are_valid_odfdist_service_invocations():
    # the same entry points as odfdist launch: every command parses with the real CLI parser
    parser = build_parser()
    services = compose()["services"]
    for name in ("coordinator", "source", "subsystem-1", "subsystem-2"):
        argv = [re.sub(r"\$\{\w+:-([^}]*)\}", r"\1", a) for a in services[name]["command"]]
        args = parser.parse_args(argv)
        assert args.command == name.split("-")[0] and args.run_id == "docker"
    assert parser.parse_args([re.sub(r"\$\{.*\}", "docker", a) for a in services["subsystem-2"]["command"]]).index == 2


def test_router_config_listens_on_all_interfaces_with_multicast_off():
    import json

    import zenoh

    conf = zenoh.Config.from_json5((DOCKER / "zenoh-router.json5").read_text())
    assert json.loads(conf.get_json("mode")) == "router"
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/[::]:7447"]


def test_dockerfile_is_slim_non_root_and_runs_odfdist():
    lines = [l.strip() for l in (DOCKER / "Dockerfile").read_text().splitlines() if l.strip() and not l.startswith("#")]
    instructions = [l.split()[0] for l in lines if l.split()[0].isupper()]
    assert lines[0] == "ARG BASE=python:3.11-slim" and lines[1] == "FROM ${BASE}"
    users = [l.split()[1] for l in lines if l.startswith("USER ")]
    assert users and users[-1] not in ("root", "0")
    assert instructions.index("USER") > instructions.index("RUN")
    entry = next(l for l in lines if l.startswith("ENTRYPOINT"))
    assert shlex.split(entry.split(" ", 1)[1].replace('"', " ").replace("[", "").replace("]", "").replace(",", " ")) == ["odfdist"]
    for src in ("src", "services", "pyproject.toml"):
        assert any(l.startswith("COPY") and src in l for l in lines), src
