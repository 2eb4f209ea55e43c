import pytest

from odfdist.runtime.run.processes import Cluster, free_port, wait_for_port


@pytest.fixture
def router(tmp_path):
    """A running router: (its endpoint, the cluster to start more services in)."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    cluster = Cluster(tmp_path)
    try:
        proc = cluster.start("router", ["router", "--listen", endpoint])
        wait_for_port("127.0.0.1", port, 20, proc.popen)
        yield endpoint, cluster
    finally:
        cluster.stop(grace_s=0.5)
