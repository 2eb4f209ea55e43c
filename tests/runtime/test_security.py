"""TLS, user/password authentication and access control on a real router."""

import json
import queue
import shutil
import time

import pytest

from odfdist.cli import main
from odfdist.runtime.run.processes import Cluster, free_port, wait_for_port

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
            with zenoh.open(config(pki, "service-source.json5", **changes)):
                pass
    with zenoh.open(config(pki, "service-source.json5")) as session:  # the real credentials do connect
        assert session.info.routers_zid()


def test_each_service_may_publish_only_on_its_own_keys(secured):
    """Least privilege: an observer publishes nothing; subsystem 1 cannot publish a measurement;
    the source cannot publish an estimate or a stop; the genuine publishers get through."""
    import zenoh

    endpoint, pki, _ = secured
    got = queue.Queue()
    opened = {name: zenoh.open(config(pki, f"{name}.json5")) for name in
              ("service-coordinator", "service-source", "service-subsystem-1", "observer")}
    try:
        listener = opened["service-coordinator"]
        for key in ("odf/sec/measurement", "odf/sec/estimate/1", "odf/sec/control"):
            listener.declare_subscriber(key, lambda s: got.put((str(s.key_expr), s.payload.to_bytes())))
        time.sleep(1.0)
        opened["observer"].put("odf/sec/measurement", b"observer")                 # may only read
        opened["service-subsystem-1"].put("odf/sec/measurement", b"subsystem-1")   # not its key
        opened["service-source"].put("odf/sec/estimate/1", b"source")              # not its key
        opened["service-source"].put("odf/sec/control", b"source stop")            # not its key
        opened["service-source"].put("odf/other-run/measurement", b"another run")  # outside the run
        opened["service-source"].put("odf/sec/measurement", b"genuine measurement")
        opened["service-subsystem-1"].put("odf/sec/estimate/1", b"genuine estimate")
        time.sleep(1.0)
    finally:
        for session in opened.values():
            session.close()
    received = []
    while not got.empty():
        received.append(got.get())
    assert sorted(received) == [("odf/sec/estimate/1", b"genuine estimate"),
                                ("odf/sec/measurement", b"genuine measurement")]


def test_a_distributed_run_over_tls_with_authentication_and_access_control(secured, capsys, tmp_path):
    endpoint, pki, _ = secured
    code = main(["launch", "--router", endpoint, "--run-id", "sec", "--service-zenoh-config",
                 str(pki / "service-{service}.json5"), "--zenoh-mode", "client", "--duration-s", "10", "--json",
                 "--log-dir", str(tmp_path / "logs")])
    out = capsys.readouterr()
    assert code == 0, out.err
    report = json.loads(out.out)
    assert report["steps"] == 100 and report["max_rel_diff"] < 1e-9
