"""Zenoh TLS, user/password authentication and access control for a multi-host run.

``odfdist make-certs DIR --run-id RUN`` writes, for a test or a first deployment:

* ``ca.pem`` / ``ca.key``: a private certificate authority (openssl);
* ``router.pem`` / ``router.key``: the router's certificate for the given host names and
  addresses, signed by that CA;
* ``credentials.txt``: user:password lines (random passwords) for the run's services
  (``odfdist``) and for a read-only observer (``observer``);
* ``router.json5``: a router listening on a TLS endpoint, requiring a user and password from
  ``credentials.txt``, with an access-control list that denies everything by default and lets
  only the services' user publish, subscribe, query and declare liveliness under ``odf/<run>/``;
  the observer may only subscribe;
* ``service.json5``: the services' configuration: Zenoh clients of that router over TLS with
  the CA and the services' credentials (use it with ``--zenoh-config``).

All traffic passes the router (clients, not peers), so its checks apply to every message.
"""

from __future__ import annotations

import json
import secrets
import shutil
import subprocess
from pathlib import Path

from ..errors import OdfdistError
from .keys import check_run_id
from .zconfig import ACL_RUN_MARK

SERVICE_USER = "odfdist"
OBSERVER_USER = "observer"
SERVICE_MESSAGES = ["put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
                    "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]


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


def secure_configs(out: Path, run_id: str, listen: str, connect: str) -> dict[str, str]:
    """Write credentials.txt, router.json5 and service.json5 (and observer.json5); returns the passwords."""
    check_run_id(run_id)
    out = out.resolve()
    passwords = {SERVICE_USER: secrets.token_urlsafe(18), OBSERVER_USER: secrets.token_urlsafe(18)}
    creds = out / "credentials.txt"
    creds.write_text("".join(f"{u}:{p}\n" for u, p in passwords.items()))
    creds.chmod(0o600)
    keys = [f"odf/{run_id}/**"]
    router = {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {"tls": {"listen_certificate": str(out / "router.pem"), "listen_private_key": str(out / "router.key")},
                     "tx": {"lease": 1500, "keep_alive": 4}},
            "auth": {"usrpwd": {"user": "router", "password": secrets.token_urlsafe(18),
                                "dictionary_file": str(creds)}},
        },
        "access_control": {
            "enabled": True,
            "default_permission": "deny",
            "rules": [
                {"id": "run services", "permission": "allow", "flows": ["ingress", "egress"],
                 "messages": SERVICE_MESSAGES, "key_exprs": keys},
                # observers may subscribe (ingress) and be sent the data (egress), nothing else
                {"id": "observe", "permission": "allow", "flows": ["ingress"],
                 "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
                 "key_exprs": keys},
                {"id": "deliver to observers", "permission": "allow", "flows": ["egress"],
                 "messages": ["put", "delete", "liveliness_token"], "key_exprs": keys},
            ],
            "subjects": [{"id": "services", "usernames": [SERVICE_USER]},
                         {"id": "observers", "usernames": [OBSERVER_USER]}],
            "policies": [{"rules": ["run services"], "subjects": ["services"]},
                         {"rules": ["observe", "deliver to observers"], "subjects": ["observers"]}],
        },
    }

    def client(user: str) -> dict:
        return {"mode": "client", "connect": {"endpoints": [connect]},
                "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
                "transport": {"link": {"tls": {"root_ca_certificate": str(out / "ca.pem")},
                                       "tx": {"lease": 1500, "keep_alive": 4}},
                              "auth": {"usrpwd": {"user": user, "password": passwords[user]}}}}

    router_path = out / "router.json5"
    router_path.write_text(json.dumps(router, indent=2))
    router_path.chmod(0o600)
    for name, user in (("service.json5", SERVICE_USER), ("observer.json5", OBSERVER_USER)):
        path = out / name
        path.write_text(f"{ACL_RUN_MARK}{run_id}\n" + json.dumps(client(user), indent=2))
        path.chmod(0o600)
    return passwords
