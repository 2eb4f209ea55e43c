"""A key per link: each service holds only its own links' keys, a message opens only for the
receivers it was sealed for, and a compromised subsystem, holding its own keys, cannot forge
another subsystem's exchange or the coordinator's control, in a unit and on a live run."""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from odfdist.runtime.transport import wire
from odfdist.runtime.transport.keys import Keys
from odfdist.runtime.run.launch import LaunchSpec, check_run_plan
from odfdist.runtime.run.processes import child_processes
from odfdist.runtime.transport.linkkeys import KeyRing, key_rings, link_key, run_links
from odfdist.runtime.run.spec import RunSpec

MASTER = bytes(range(32))
CHAIN = "chain:n=60,k=3"   # three subsystems in a row: 1-2 and 2-3 exchange, 1 and 3 do not


def rings(run="lk"):
    neighbours = check_run_plan(LaunchSpec(run=RunSpec(system=CHAIN, duration_s=1.0, mode="time-varying")))
    return neighbours, key_rings(MASTER, run, run_links(3, neighbours))


def test_each_service_holds_only_its_own_links():
    neighbours, ring = rings()
    assert neighbours == {1: {2}, 2: {1, 3}, 3: {2}}
    assert set(ring["subsystem-1"].peers) == {"coordinator", "source", "subsystem-2"}
    assert set(ring["subsystem-2"].peers) == {"coordinator", "source", "subsystem-1", "subsystem-3"}
    assert set(ring["coordinator"].peers) == {"source", "subsystem-1", "subsystem-2", "subsystem-3"}
    # a link's key is the same at both ends, and differs from every other link's
    assert ring["subsystem-1"].peers["subsystem-2"] == ring["subsystem-2"].peers["subsystem-1"]
    keys = [link_key(MASTER, "lk", a, b) for a, b in run_links(3, neighbours)]
    assert len(set(keys)) == len(keys)
    assert link_key(MASTER, "other-run", "coordinator", "source") != link_key(MASTER, "lk", "coordinator", "source")


def test_a_message_opens_for_its_receivers_only():
    _, ring = rings()
    keys = Keys("lk")
    z = wire.Measurement(np.array([0.1, 0.2]), 1.0)
    sealed = wire.encode(z, run="lk", step=3, sender="source", key=ring["source"], receivers=keys.receivers(keys.measurement))
    for receiver in ("coordinator", "subsystem-1", "subsystem-2", "subsystem-3"):
        assert wire.decode(sealed, run="lk", key=ring[receiver]).step == 3
    exchange = wire.Exchange(3, np.ones(4))
    sealed = wire.encode(exchange, run="lk", step=3, sender="subsystem-2", key=ring["subsystem-2"],
                         receivers=keys.receivers(keys.exchange(3, 2)))
    assert wire.decode(sealed, run="lk", key=ring["subsystem-3"]).sender == "subsystem-2"
    for other in ("subsystem-1", "coordinator"):   # sealed for subsystem-3 alone
        with pytest.raises(wire.WireError) as exc:
            wire.decode(sealed, run="lk", key=ring[other])
        assert exc.value.reason == "mac"
    # any byte of the data changed: the tag fails
    bad = bytearray(sealed)
    bad[-1] ^= 1
    with pytest.raises(wire.WireError, match="no tag for subsystem-3 verifies"):
        wire.decode(bytes(bad), run="lk", key=ring["subsystem-3"])


def forgeries(ring1: KeyRing, run: str):
    """What a compromised subsystem 1 can make with its own keys: another subsystem's exchange (2 to 3)
    and the coordinator's stop, each sealed every way it can."""
    keys = Keys(run)
    out = []
    for claimed, body, key, step in (("subsystem-2", wire.Exchange(3, np.full(4, 1e6)), keys.exchange(3, 2), 5),
                                     ("coordinator", wire.Control(wire.Command.STOP), keys.control, 5)):
        data = wire.encode(body, run=run, step=step, sender=claimed)          # the envelope claims the sender
        own = ring1.seal(data, None)                                          # sealed honestly as subsystem-1
        covered = wire.tag_context(wire.service_id(claimed))
        as_claimed = wire.seal(data, claimed, [(wire.service_id(r), wire.mac(k, data, covered))   # the seal claims it too
                                               for r, k in ring1.peers.items()] +
                               [(wire.service_id(t), wire.mac(k, data, covered)) for t in ("subsystem-3", "subsystem-2")
                                for k in ring1.peers.values()])
        out += [(key, own), (key, as_claimed)]
    return out


def test_a_compromised_subsystem_cannot_forge_on_other_links():
    _, ring = rings()
    for key, payload in forgeries(ring["subsystem-1"], "lk"):
        receiver = "subsystem-3" if "/exchange/" in key else "subsystem-2"
        with pytest.raises(wire.WireError) as exc:
            wire.decode(payload, run="lk", key=ring[receiver])
        assert exc.value.reason in ("mac", "sender")


def test_a_key_ring_file_is_its_service_own(tmp_path, monkeypatch):
    from odfdist.errors import InputError
    from odfdist.runtime.transport.options import service_key

    _, ring = rings()
    path = tmp_path / "keys-subsystem-1.json"
    path.write_text(ring["subsystem-1"].to_json())
    path.chmod(0o600)
    assert service_key(str(path), "subsystem-1") == ring["subsystem-1"]
    with pytest.raises(InputError, match="the key ring of 'subsystem-1', not of 'subsystem-2'"):
        service_key(str(path), "subsystem-2")
    monkeypatch.setenv("ODFDIST_LINK_KEYS", ring["source"].to_json())
    assert service_key(None, "source") == ring["source"]
    path.chmod(0o644)
    with pytest.raises(InputError, match="readable by others"):
        service_key(str(path), "subsystem-1")


def test_a_live_run_rejects_a_compromised_subsystems_forgeries(router, tmp_path):
    """launch derives the rings from the master (ODFDIST_RUN_KEY, here the test's, so that it can make
    subsystem 1's): a rogue session holding subsystem 1's keys forges subsystem 2's exchanges to 3
    and the coordinator's stop, again and again; the run completes exact, the forgeries rejected."""
    import zenoh

    from odfdist.runtime.transport.zconfig import session_config

    endpoint, _ = router
    run = "lkadv"
    _, ring = rings(run)
    env = {**os.environ, "ODFDIST_RUN_KEY": MASTER.hex()}
    proc = subprocess.Popen([sys.executable, "-m", "odfdist", "launch", "--router", endpoint, "--run-id", run,
                             "--system", CHAIN, "--mode", "time-varying", "--duration-s", "40", "--speed", "4",
                             "--json", "--log-dir", str(tmp_path / "logs")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    # no service was handed the master: each holds its own ring
    deadline = time.monotonic() + 60
    services = {}
    while len(services) < 5 and time.monotonic() < deadline:
        services = {p: c for p, c in child_processes(proc.pid).items() if " odfdist " in c and "router" not in c}
        time.sleep(0.2)
    for pid in services:
        environ = open(f"/proc/{pid}/environ", "rb").read().split(b"\0")
        assert not any(e.startswith(b"ODFDIST_RUN_KEY=") for e in environ)
        assert any(e.startswith(b"ODFDIST_LINK_KEYS=") for e in environ)
    attacks = forgeries(ring["subsystem-1"], run)
    with zenoh.open(session_config("subsystem", connect=[endpoint], mode="client")) as rogue:
        time.sleep(3.0)
        for _ in range(20):
            for key, payload in attacks:
                rogue.put(key, payload)
            time.sleep(0.1)
        out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    report = json.loads(out)
    assert report["steps"] == report["steps_planned"] == 400
    assert report["max_rel_diff"] < 1e-9
    assert report["rejected"].get("mac", 0) + report["rejected"].get("sender", 0) >= 20 * len(attacks)


def test_make_certs_writes_each_service_its_own_ring(tmp_path):
    """make-certs' keys-SERVICE.json: owner-only, each the ring of its service, the links' keys
    agreeing at both ends (every subsystem pair linked: make-certs does not know the neighbours)."""
    from odfdist.cli.distributed import write_key_rings

    write_key_rings(tmp_path, "hosts", 3)
    rings = {p.stem[len("keys-"):]: KeyRing.from_json(p.read_text(), str(p)) for p in tmp_path.glob("keys-*.json")}
    assert set(rings) == {"coordinator", "source", "subsystem-1", "subsystem-2", "subsystem-3"}
    assert all((tmp_path / f"keys-{n}.json").stat().st_mode & 0o077 == 0 for n in rings)
    assert all(r.own == n for n, r in rings.items())
    assert set(rings["subsystem-1"].peers) == {"coordinator", "source", "subsystem-2", "subsystem-3"}
    assert rings["subsystem-1"].peers["subsystem-3"] == rings["subsystem-3"].peers["subsystem-1"]
    assert rings["source"].peers["coordinator"] != rings["subsystem-1"].peers["coordinator"]
