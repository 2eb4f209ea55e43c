"""Zenoh TLS, user/password authentication and access control for a multi-host run.

``odfdist make-certs DIR --run-id RUN`` writes, for a test or a first deployment:

* ``ca.pem`` / ``ca.key``: a private certificate authority (openssl);
* ``router.pem`` / ``router.key``: the router's certificate for the given host names and
  addresses, signed by that CA;
* ``credentials.txt``: user:password lines (random passwords), one user per service
  (``coordinator``, ``source``, ``subsystem-1`` .. ``subsystem-K``) and a read-only observer;
* ``router.json5``: a router listening on a TLS endpoint, requiring a user and password from
  ``credentials.txt``, with an access-control list that denies everything by default and gives
  each service least privilege under ``odf/<run>/``: every service may subscribe and query,
  and may publish only on its own keys (:func:`publishes`); the observer may only subscribe;
* ``service-<name>.json5``: each service's configuration: a Zenoh client of that router over
  TLS with the CA and that service's own credentials (``launch --service-zenoh-config
  DIR/service-{service}.json5`` picks each service's).

Every file holding a secret is written 0600.

All traffic passes the router (clients, not peers), so its checks apply to every message.
"""

from __future__ import annotations

import json
import secrets
import shutil
import subprocess
from pathlib import Path

from ...errors import OdfdistError
from .keys import check_run_id
from .zconfig import ACL_RUN_MARK

OBSERVER_USER = "observer"
#: a per-service configuration: launch --service-zenoh-config PKI/service-{service}.json5
SERVICE_CONFIG_PATTERN = "service-{service}.json5"


class SecurityError(OdfdistError):
    """The certificates or configurations could not be made."""


def _openssl(*args: str, cwd: Path) -> None:
    if shutil.which("openssl") is None:
        raise SecurityError("make-certs needs the openssl command (Debian package openssl)")
    proc = subprocess.run(["openssl", *args], cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SecurityError(f"openssl {args[0]} failed: {proc.stderr.strip()}")


def make_test_pki(out: Path, hosts: list[str], days: int = 365) -> None:
    """A CA and a router certificate whose subjectAltName lists ``hosts`` (names or IP addresses)."""
    out.mkdir(parents=True, exist_ok=True)
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem",
             "-days", str(days), "-subj", "/CN=odfdist test CA", cwd=out)
    _openssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "router.key", "-out", "router.csr",
             "-subj", f"/CN={hosts[0]}", cwd=out)
    import ipaddress

    def san(h: str) -> str:
        try:
            ipaddress.ip_address(h)
            return f"IP:{h}"
        except ValueError:
            return f"DNS:{h}"

    (out / "router.ext").write_text(
        "subjectAltName=" + ",".join(san(h) for h in hosts) + "\nbasicConstraints=CA:FALSE\n"
        "keyUsage=digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth\n")
    _openssl("x509", "-req", "-in", "router.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
             "-out", "router.pem", "-days", str(days), "-extfile", "router.ext", cwd=out)
    for tmp in ("router.csr", "router.ext", "ca.srl"):
        (out / tmp).unlink(missing_ok=True)
    (out / "ca.key").chmod(0o600)
    (out / "router.key").chmod(0o600)


def service_users(subsystems: int) -> list[str]:
    """One user, and one credential, per service of a run with K subsystems."""
    return ["coordinator", "source", *(f"subsystem-{i}" for i in range(1, subsystems + 1))]


def publishes(run_id: str, service: str) -> list[str]:
    """The keys a service may publish on (put, reply, liveliness): its own, and no other's."""
    root = f"odf/{run_id}"
    own = [f"{root}/status/{service}", f"{root}/alive/{service}"]
    if service == "coordinator":
        return own + [f"{root}/control", f"{root}/control/ack", f"{root}/config", f"{root}/config/*",
                      f"{root}/checkpoint/*", f"{root}/attitude",
                      f"{root}/gain/request/*"]
    if service == "source":
        return own + [f"{root}/measurement"]
    index = service.rsplit("-", 1)[1]
    return own + [f"{root}/exchange/*/{index}", f"{root}/estimate/{index}", f"{root}/gain/reply/{index}"]


def secure_configs(out: Path, run_id: str, listen: str, connect: str, subsystems: int = 2) -> dict[str, str]:
    """Write credentials.txt, router.json5, service-<name>.json5 for every service (coordinator,
    source, subsystem-1 .. K) and observer.json5; returns the passwords.

    The router's access-control list is least privilege: every service may subscribe and query
    under ``odf/<run>/`` and be sent what is published there, but may publish only on its own
    keys (the source only measurements; subsystem i only its exchanges, its estimate and its
    status; only the coordinator control, configuration and checkpoints); the observer may only
    subscribe.
    """
    check_run_id(run_id)
    out = out.resolve()
    users = service_users(subsystems)
    passwords = {u: secrets.token_urlsafe(18) for u in users + [OBSERVER_USER]}
    creds = out / "credentials.txt"
    creds.write_text("".join(f"{u}:{p}\n" for u, p in passwords.items()))
    creds.chmod(0o600)
    keys = [f"odf/{run_id}/**"]
    rules = [
        # reading the run: subscriptions, queries, liveliness watching (ingress), and being sent
        # what the others publish (egress)
        {"id": "read run", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"],
         "key_exprs": keys},
        {"id": "deliver", "permission": "allow", "flows": ["egress"],
         "messages": ["put", "delete", "reply", "liveliness_token", "query", "declare_subscriber",
                      "declare_queryable", "declare_liveliness_subscriber", "liveliness_query"],
         "key_exprs": keys},
    ]
    subjects = [{"id": "observers", "usernames": [OBSERVER_USER]}]
    policies = [{"rules": ["read run", "deliver"], "subjects": ["observers"]}]
    for user in users:
        rules.append({"id": f"publish as {user}", "permission": "allow", "flows": ["ingress"],
                      "messages": ["put", "delete", "liveliness_token", "declare_queryable", "reply"],
                      "key_exprs": publishes(run_id, user)})
        subjects.append({"id": user, "usernames": [user]})
        policies.append({"rules": ["read run", "deliver", f"publish as {user}"], "subjects": [user]})
    router = {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {"tls": {"listen_certificate": str(out / "router.pem"), "listen_private_key": str(out / "router.key")},
                     "tx": {"lease": 1500, "keep_alive": 4}},
            "auth": {"usrpwd": {"user": "router", "password": secrets.token_urlsafe(18),
                                "dictionary_file": str(creds)}},
            "shared_memory": {"enabled": False},   # as the shipped configurations (services/peer.json5)
        },
        "access_control": {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
                           "policies": policies},
    }

    def client(user: str) -> dict:
        return {"mode": "client", "connect": {"endpoints": [connect]},
                "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
                "transport": {"link": {"tls": {"root_ca_certificate": str(out / "ca.pem")},
                                       "tx": {"lease": 1500, "keep_alive": 4}},
                              "auth": {"usrpwd": {"user": user, "password": passwords[user]}},
                              "shared_memory": {"enabled": False}}}

    router_path = out / "router.json5"
    router_path.write_text(json.dumps(router, indent=2))
    router_path.chmod(0o600)
    for user in users + [OBSERVER_USER]:
        path = out / (f"service-{user}.json5" if user != OBSERVER_USER else "observer.json5")
        path.write_text(f"{ACL_RUN_MARK}{run_id}\n" + json.dumps(client(user), indent=2))
        path.chmod(0o600)
    return passwords
