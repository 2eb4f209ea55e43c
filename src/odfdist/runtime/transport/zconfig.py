"""Zenoh session configuration: explicit TCP endpoints, multicast scouting off.

The shipped configurations are two json5 files in ``services/`` (installed as the package
``odfdist_services``): ``router.json5`` for the router and ``peer.json5`` for every other
service, used by ``odfdist launch`` and by the docker deployment alike.
Endpoints are filled in at start-up from the command line or from the environment
(``ODFDIST_ZENOH_CONNECT`` / ``ODFDIST_ZENOH_LISTEN``, comma-separated), so the same
file serves a loopback run and a multi-host one.
"""

from __future__ import annotations

import json
import os
import re
from importlib import resources
from pathlib import Path

from ...errors import InputError

ENDPOINT_PATTERN = re.compile(r"^(tcp|tls|udp|quic)/[^\s/]+:\d{1,5}$")
#: the shipped configuration file of each service
SERVICE_CONFIGS = {"router": "router.json5", "coordinator": "peer.json5", "source": "peer.json5",
                   "subsystem": "peer.json5", "bench": "peer.json5"}
ZENOH_MODES = ("peer", "client")
#: make-certs writes this line into a service configuration: the run its access-control list allows
ACL_RUN_MARK = "// odfdist access control for run: "


def check_endpoints(option: str, endpoints: list[str]) -> list[str]:
    for e in endpoints:
        if not ENDPOINT_PATTERN.match(e) or not 0 < int(e.rsplit(":", 1)[1]) < 65536:
            raise InputError(f"{option}: {e!r} is not an endpoint like tcp/127.0.0.1:7447")
    return endpoints


def split_endpoints(text: str | None) -> list[str]:
    return [e.strip() for e in (text or "").split(",") if e.strip()]


def config_template(service: str, path: str | Path | None = None) -> str:
    """The json5 text of a service's configuration: ``path`` if given, else the shipped one."""
    if path is not None:
        p = Path(path)
        if not p.is_file():
            raise InputError(f"--zenoh-config: {str(path)!r} is not a file")
        return p.read_text(encoding="utf-8")
    if service not in SERVICE_CONFIGS:
        raise InputError(f"service: {service!r} has no configuration; known: {list(SERVICE_CONFIGS)}")
    return resources.files("odfdist_services").joinpath(SERVICE_CONFIGS[service]).read_text(encoding="utf-8")


def check_acl_run(path: str | Path | None, run_id: str) -> None:
    """Refuse at once a run id that the configuration's access-control list does not allow.

    make-certs marks the service configurations it writes with the one run its router's ACL
    allows; with another run id every key would be denied by the router and the service
    would only time out.
    """
    if path is None:
        return
    for line in config_template("", path).splitlines():
        if line.startswith(ACL_RUN_MARK):
            allowed = line[len(ACL_RUN_MARK):].strip()
            if allowed != run_id:
                raise InputError(f"--run-id: {run_id!r} is refused by the access-control list of {str(path)!r}, "
                                 f"which allows run {allowed!r} only (make-certs --run-id {run_id} makes one for it)")
            return


def session_config(service: str, *, connect: list[str] | None = None, listen: list[str] | None = None,
                   path: str | Path | None = None, mode: str | None = None, extra: dict | None = None):
    """A zenoh.Config for ``service`` with its endpoints set; raises ValueError naming a bad endpoint.

    mode : override the file's mode ("peer" or "client"; also ODFDIST_ZENOH_MODE).  A client
    listens on nothing.
    """
    import zenoh

    connect = connect if connect is not None else split_endpoints(os.environ.get("ODFDIST_ZENOH_CONNECT"))
    listen = listen if listen is not None else split_endpoints(os.environ.get("ODFDIST_ZENOH_LISTEN"))
    mode = mode or os.environ.get("ODFDIST_ZENOH_MODE") or None
    check_endpoints("--connect", connect)
    check_endpoints("--listen", listen)
    if mode is not None and mode not in ZENOH_MODES:
        raise InputError(f"--zenoh-mode: {mode!r} is not one of {list(ZENOH_MODES)}")
    try:
        conf = zenoh.Config.from_json5(config_template(service, path))
    except zenoh.ZError as exc:
        raise InputError(f"zenoh configuration of {service}: {exc}") from None
    if mode is not None:
        conf.insert_json5("mode", json.dumps(mode))
        if mode == "client":
            conf.insert_json5("listen/endpoints", "[]")
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    for key, value in (extra or {}).items():
        conf.insert_json5(key, json.dumps(value))
    return conf
