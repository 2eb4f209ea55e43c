"""Short, stuck and odd inputs get one plain line naming the input and the value (issue: the IMUs
robots carry): no Python reprs, no numpy warnings, no traceback."""

import json
import socket
import warnings

import numpy as np
import pytest

from odfdist.cli import main
from odfdist.imu.grade import PRESETS
from odfdist.imu.simulate import StationaryTrajectory, simulate_stationary, write_log

PLACE = StationaryTrajectory(45.0, 10.0, 100.0, 1.0, -2.0, 135.0)
WHERE = ["--lat-deg", "45", "--lon-deg", "10", "--height-m", "100"]


@pytest.fixture(scope="module")
def quiet(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plain")
    sim = simulate_stationary(PLACE, PRESETS["navigation"], 120, 100, 2)
    return folder, write_log(sim, "csv", folder / "quiet.csv", PRESETS["navigation"], 2)


def rows(path):
    return path.read_text().splitlines()


def one_line(capsys, *argv) -> str:
    code = main(list(argv))
    err = capsys.readouterr().err
    lines = [line for line in err.strip().splitlines() if line]
    assert code != 0 and len(lines) == 1 and "Traceback" not in err and "np." not in err, err
    return lines[0]


def test_a_3_s_log_with_a_1_s_coarse_window_leaks_no_warning(quiet, capsys):
    """The disturbance of a log shorter than one span window: one window, finite figures, no numpy
    RuntimeWarning reaching the user."""
    folder, path = quiet
    short = folder / "short.csv"
    short.write_text("\n".join(rows(path)[:301]) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert main(["align", str(short), *WHERE, "--coarse-s", "1", "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert np.isfinite(payload["disturbance"]["rms_rate_deg_s"]) and np.isfinite(payload["disturbance"]["rms_velocity_m_s"])


def test_noise_names_a_stuck_channel_and_a_term_too_short_to_see(quiet, capsys):
    """A gyro that reads one value throughout is named as stuck, not as a base that moved; a 10 s log
    fits no bias instability at one tau, and says the log is too short for it."""
    folder, path = quiet
    lines = rows(path)
    stuck = folder / "stuck.csv"
    first_gyro_x = lines[1].split(",")[1]
    stuck.write_text("\n".join([lines[0]] + [",".join([r.split(",")[0], first_gyro_x, *r.split(",")[2:]])
                                             for r in lines[1:3001]]) + "\n")
    assert main(["noise", str(stuck), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert main(["noise", str(stuck)]) == 0
    out = capsys.readouterr().out
    assert "gyro_x: stuck: it reads" in out and "in every sample" in out
    assert "gyros: the deviation is not a sum" not in out     # the stuck gyro is not a swaying base
    assert all(t["tau_range_s"] is None for t in payload["axes"]["gyro_x"].values())
    short = folder / "ten.csv"
    short.write_text("\n".join(lines[:1001]) + "\n")
    assert main(["noise", str(short), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    for axis in payload["axes"].values():   # a term is seen where it leads at 3 taus or more
        for name in ("bias_instability", "rate_random_walk", "rate_ramp"):
            assert axis[name]["tau_range_s"] is None
    assert main(["noise", str(short)]) == 0
    out = capsys.readouterr().out
    assert "not seen: bias instability on 6 axes" in out and "not seen: rate random walk on 6 axes" in out


def test_align_refuses_a_stuck_gyro_naming_it(quiet, capsys):
    folder, path = quiet
    lines = rows(path)
    value = lines[1].split(",")[3]
    stuck = folder / "stuck_z.csv"
    stuck.write_text("\n".join([lines[0]] + [",".join([*r.split(",")[:3], value, *r.split(",")[4:]])
                                             for r in lines[1:]]) + "\n")
    line = one_line(capsys, "align", str(stuck), *WHERE)
    assert f"gyro_z reads {float(value):.6g} rad/s in every one of its 12001 samples: a stuck or disconnected" in line


def test_odd_inputs_get_one_plain_line(quiet, capsys, tmp_path):
    folder, path = quiet
    lines = rows(path)
    missing = folder / "missing.csv"
    missing.write_text("\n".join(",".join(r.split(",")[:6]) for r in lines) + "\n")
    line = one_line(capsys, "align", str(missing), *WHERE)
    assert "no column 'accel_z'; the header has: time (s), gyro_x (rad/s)" in line and "[" not in line
    folder_log = tmp_path / "not_a_bag"
    folder_log.mkdir()
    (folder_log / "notes.txt").write_text("x")
    line = one_line(capsys, "align", str(folder_log), *WHERE)
    assert "neither a ROS 2 bag" in line and "gnss-ins-sim output" in line and "it holds notes.txt" in line
    line = one_line(capsys, "gains", "--scenario", "paper", "--lat-deg", "0")
    assert "at --lat-deg 0 the Earth rate couples the attitude errors by Omega sin(lat) = 0 " in line


def test_a_pole_under_lat_deg_auto_is_named(monkeypatch, quiet, capsys):
    """--lat-deg auto where the gyros read the Earth rate all vertical: the pole, named as such."""
    import odfdist.imu.inspect as inspect_stage

    monkeypatch.setattr(inspect_stage, "latitude_from_gyros", lambda w, f, s: (90.0, 0.01))
    _, path = quiet
    line = one_line(capsys, "align", str(path), "--lat-deg", "auto", "--lon-deg", "10", "--height-m", "100")
    assert "--lat-deg auto: the gyros put this log at the north pole" in line and "give --lat-deg" in line


def test_a_dashboard_port_in_use_is_refused_before_any_service_starts(capsys, tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        line = one_line(capsys, "launch", "--system", "chain:n=20,k=2", "--duration-s", "1", "--dashboard", str(port),
                        "--log-dir", str(tmp_path / "logs"))
    assert f"--dashboard: port {port} on 127.0.0.1 is not free" in line
    assert not (tmp_path / "logs").exists()    # nothing started, nothing written
