"""TLS, user/password authentication and access control on a real router."""

import json
import queue
import shutil
import time

import pytest

from odfdist.cli import main
from odfdist.runtime.launch import Cluster, free_port, wait_for_port

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")


@pytest.fixture
def secured(tmp_path, capsys):
    port = free_port()
    endpoint = f"tls/localhost:{port}"
    pki = tmp_path / "pki"
    assert main(["make-certs", str(pki), "--run-id", "sec", "--listen", endpoint, "--connect", endpoint]) == 0
    capsys.readouterr()
    cluster = Cluster(tmp_path)
    try:
        router = cluster.start("router", ["router", "--zenoh-config", str(pki / "router.json5")])
        wait_for_port("127.0.0.1", port, 20, router.popen)
        yield endpoint, pki, cluster
    finally:
        cluster.stop(grace_s=0.5)


def config(pki, name, **changes):
    import zenoh

    text = (pki / name).read_text()
    data = json.loads("\n".join(line for line in text.splitlines() if not line.startswith("//")))
    for path, value in changes.items():
        node = data
        *head, last = path.split("/")
        for k in head:
            node = node.setdefault(k, {})
        if value is None:
            node.pop(last, None)
        else:
            node[last] = value
    return zenoh.Config.from_json5(json.dumps(data))


def test_unauthenticated_or_wrong_password_or_untrusted_clients_cannot_connect(secured):
    import zenoh

    endpoint, pki, _ = secured
    for changes in ({"transport/auth": None},                               # no credentials
                    {"transport/auth/usrpwd/password": "guess"},           # wrong password
                    {"transport/link": None}):                             # does not trust the CA
        with pytest.raises(zenoh.ZError):
            with zenoh.open(config(pki, "service.json5", **changes)):
                pass
    with zenoh.open(config(pki, "service.json5")) as session:  # the real credentials do connect
        assert session.info.routers_zid()


def test_a_client_without_the_right_cannot_inject_a_measurement(secured):
    import zenoh

    endpoint, pki, _ = secured
    got = queue.Queue()
    with zenoh.open(config(pki, "service.json5")) as service, zenoh.open(config(pki, "service.json5")) as sender, \
            zenoh.open(config(pki, "observer.json5")) as observer, \
            zenoh.open(config(pki, "observer.json5")) as intruder:
        service.declare_subscriber("odf/sec/measurement", lambda s: got.put(("service", s.payload.to_bytes())))
        observer.declare_subscriber("odf/sec/measurement", lambda s: got.put(("observer", s.payload.to_bytes())))
        time.sleep(1.0)
        # authenticated, but its user may not publish: the router drops the put on ingress
        intruder.put("odf/sec/measurement", b"forged by a client without the right")
        sender.put("odf/other-run/measurement", b"outside the run's keys")
        sender.put("odf/sec/measurement", b"genuine")
        time.sleep(1.0)
    received = []
    while not got.empty():
        received.append(got.get())
    assert sorted(received) == [("observer", b"genuine"), ("service", b"genuine")]


def test_a_distributed_run_over_tls_with_authentication_and_access_control(secured, capsys, tmp_path):
    endpoint, pki, _ = secured
    code = main(["launch", "--router", endpoint, "--run-id", "sec", "--service-zenoh-config",
                 str(pki / "service.json5"), "--zenoh-mode", "client", "--duration-s", "10", "--json",
                 "--log-dir", str(tmp_path / "logs")])
    out = capsys.readouterr()
    assert code == 0, out.err
    report = json.loads(out.out)
    assert report["steps"] == 100 and report["max_rel_diff"] < 1e-9
