"""Several hosts: router, subsystems and coordinator in network namespaces of their own (root, iproute2)."""

import json
import os
import shutil
import subprocess
import sys
import time

import pytest

from odfdist.runtime.run.processes import Cluster

pytestmark = pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None,
                                reason="needs root and iproute2 for network namespaces")

HUB = "10.77.0.1"   # the router's host, inside the test's own namespaces only
HOSTS = {"a": "10.77.0.10", "b": "10.77.0.11", "c": "10.77.0.12"}


def ip(*args):
    subprocess.run(["ip", *args], check=True, capture_output=True)


@pytest.fixture
def hosts():
    """Namespaces <p>r (the router's host, with a bridge) and <p>a, <p>b, <p>c, each linked to it by a veth pair."""
    p = f"o{os.getpid() % 100000}"
    made = []
    try:
        ip("netns", "add", p + "r")
        made.append(p + "r")
        ns = lambda n, *a: ip("netns", "exec", n, "ip", *a)
        ns(p + "r", "link", "add", "br0", "type", "bridge")
        ns(p + "r", "addr", "add", f"{HUB}/24", "dev", "br0")
        ns(p + "r", "link", "set", "br0", "up")
        ns(p + "r", "link", "set", "lo", "up")
        for x, addr in HOSTS.items():
            ip("netns", "add", p + x)
            made.append(p + x)
            ip("link", "add", p + x, "type", "veth", "peer", "name", p + x + "r")
            ip("link", "set", p + x, "netns", p + x)
            ip("link", "set", p + x + "r", "netns", p + "r")
            ns(p + "r", "link", "set", p + x + "r", "master", "br0")
            ns(p + "r", "link", "set", p + x + "r", "up")
            ns(p + x, "addr", "add", f"{addr}/24", "dev", p + x)
            ns(p + x, "link", "set", p + x, "up")
            ns(p + x, "link", "set", "lo", "up")
        yield p
    finally:
        for n in made:
            subprocess.run(["ip", "netns", "del", n], capture_output=True)


def wait_reachable(ns, host, port, timeout=30):
    probe = f"import socket; socket.create_connection(('{host}', {port}), timeout=0.5).close()"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if subprocess.run(["ip", "netns", "exec", ns, sys.executable, "-c", probe], capture_output=True).returncode == 0:
            return
        time.sleep(0.2)
    raise AssertionError(f"{host}:{port} not reachable from {ns}")


@pytest.mark.parametrize("cut_s", [0.0, 3.0])
def test_paper_scenario_across_hosts_and_a_cut_link(hosts, tmp_path, cut_s):
    p = hosts
    endpoint = f"tcp/{HUB}:7447"
    cluster = Cluster(tmp_path)
    report = tmp_path / "report.json"
    on = lambda host: ["ip", "netns", "exec", p + host]
    try:
        cluster.start("router", ["router", "--listen", endpoint], prefix=on("r"))
        wait_reachable(p + "a", HUB, 7447)
        common = ["--run-id", "hosts", "--connect", endpoint, "--zenoh-mode", "client"]
        cluster.start("coordinator", ["coordinator", *common, "--duration-s", "30", "--report", str(report),
                                      "--step-timeout-s", "30"], prefix=on("c"))
        cluster.start("source", ["source", *common, "--speed", "5"], prefix=on("c"))
        cluster.start("subsystem-1", ["subsystem", *common, "--index", "1"], prefix=on("a"))
        cluster.start("subsystem-2", ["subsystem", *common, "--index", "2"], prefix=on("b"))
        coordinator = cluster.procs[1].popen
        if cut_s:
            time.sleep(4.0)  # the run is under way
            cut_at = time.time()
            ip("netns", "exec", p + "r", "ip", "link", "set", p + "br", "down")  # cut subsystem 2's host off
            time.sleep(cut_s)
            ip("netns", "exec", p + "r", "ip", "link", "set", p + "br", "up")
        coordinator.wait(timeout=120)
    finally:
        cluster.stop(grace_s=3.0)
    result = json.loads(report.read_text())
    assert result["error"] is None, result["error"]
    assert result["steps"] == 300 and result["max_rel_diff"] < 1e-9   # nothing lost across the cut
    assert {s["pid"] for s in result["subsystems"]} == {cluster.procs[3].popen.pid, cluster.procs[4].popen.pid}
    if cut_s:
        # the 1.5 s lease closes the silent session: the coordinator notices within 2 s, pauses,
        # and resumes when the link is back and the session re-established
        (recovery,) = result["recoveries"]
        assert recovery["service"] == "subsystem-2"
        assert recovery["wall"] - cut_at < 2.0
        assert recovery["paused_s"] > 0.5
    else:
        assert result["recoveries"] == []
