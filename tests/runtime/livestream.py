"""A live run beside its publisher, both `odfdist` commands in their own OS processes."""

import subprocess
import sys
import time

SUBSCRIBE_S = 3.0   # launch's services subscribe first; what they miss before is not part of the run


def odfdist(*argv, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "odfdist", *map(str, argv)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kwargs)


def launch_beside_publisher(launch_argv, publisher_argv, timeout_s: float = 150.0) -> tuple[int, str, str]:
    """``odfdist launch ...``, and SUBSCRIBE_S later ``odfdist imu-sim --publish ...``: launch's
    (exit status, stdout, stderr); the publisher is killed when launch has ended."""
    launch = odfdist("launch", *launch_argv)
    time.sleep(SUBSCRIBE_S)
    publisher = odfdist("imu-sim", *publisher_argv)
    try:
        out, err = launch.communicate(timeout=timeout_s)
    finally:
        publisher.kill()
        publisher.communicate()
        if launch.poll() is None:
            launch.kill()
    return launch.returncode, out, err
