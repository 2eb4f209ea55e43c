"""ROS bags in: bags written by rosbags' own writers (ROS 1, rosbag2 MCAP and sqlite3, files and
folders) from an imu-sim log align exactly as the same samples in csv do; REP-103 FLU and REP-145
``_ned`` frames; each malformed bag gets one line naming the topic and what is wrong."""

import json

import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from odfdist.cli import main  # noqa: E402
from odfdist.errors import InputError  # noqa: E402
from odfdist.imu.gradesource import load_grade  # noqa: E402
from odfdist.imu.log import ImuLog, read_log  # noqa: E402
from odfdist.imu.rosbag import IMU_TYPE, WRITE_EPOCH_NS, write_rosbag  # noqa: E402
from odfdist.imu.simulate import StationaryTrajectory, simulate_stationary, write_log  # noqa: E402

DURATION_S = 130.0


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """One imu-sim log (navigation grade, 100 Hz) as csv in FLU, and as an ImuLog (FRD rates)."""
    folder = tmp_path_factory.mktemp("bags")
    grade = load_grade("navigation")
    log = simulate_stationary(StationaryTrajectory(45.0, 10.0, 100.0, 1.0, -2.0, 135.0), grade, DURATION_S, 100.0, 3,
                              "rate")
    csv = write_log(log, "csv", folder / "sim.csv", grade, 3, "flu")
    as_log = ImuLog(log.time_s, log.gyro, log.accel, "rate", "sim", "sim")
    return folder, csv, as_log


def align_json(capsys, *argv):
    code = main(["align", *argv, "--lat-deg", "45", "--lon-deg", "10", "--height-m", "100", "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    return json.loads(out.out)


def attitude(payload):
    return np.array([payload["roll_deg"], payload["pitch_deg"], payload["heading_deg"]])


@pytest.mark.parametrize("name, storage", [("sim.mcap", None), ("sim.db3", None), ("sim.bag", None),
                                           ("folder_mcap", "mcap"), ("folder_sqlite3", "sqlite3")])
def test_a_bag_aligns_as_the_same_samples_in_csv(capsys, sim, name, storage):
    folder, csv, log = sim
    bag = write_rosbag(log, folder / name, storage=storage)
    from_bag = align_json(capsys, str(bag))
    from_csv = align_json(capsys, str(csv), "--axes", "flu")
    assert from_bag["format"] == "rosbag" and from_bag["frame"] == "imu_link as FLU"
    assert from_bag["samples"] == from_csv["samples"]
    # the stamps are integer nanoseconds of the same times: the same attitude to 1e-9 deg
    np.testing.assert_allclose(attitude(from_bag), attitude(from_csv), rtol=0, atol=1e-9)
    np.testing.assert_allclose(attitude(from_bag["kalman"]), attitude(from_csv["kalman"]), rtol=0, atol=1e-9)
    np.testing.assert_allclose(from_bag["sigma_deg"]["heading"], from_csv["sigma_deg"]["heading"], rtol=0, atol=1e-9)


def test_a_distributed_run_reads_the_bag_its_topic_names(sim):
    """launch --imu BAG --topic: the source and coordinator read the bag through ImuSpec: the same
    measurements as the csv of the same samples."""
    from odfdist.imu.align import AlignmentOptions
    from odfdist.imu.log import LogSource
    from odfdist.runtime.run.spec import ImuSpec

    folder, csv, log = sim
    bag = write_rosbag(log, folder / "launch.mcap", topic="/sensors/imu")
    options = AlignmentOptions(45.0, 10.0, 100.0, None)
    from_bag = ImuSpec(LogSource(str(bag), topic="/sensors/imu"), options).prepare()
    from_csv = ImuSpec(LogSource(str(csv), axes="flu"), options).prepare()
    np.testing.assert_allclose(from_bag.z, from_csv.z, rtol=0, atol=1e-12)
    with pytest.raises(InputError, match="'/imu/data' is not in this bag"):
        ImuSpec(LogSource(str(bag), topic="/imu/data"), options).prepare()


def test_a_ned_frame_is_read_as_frd_and_axes_override_it(sim):
    folder, _, log = sim
    ned = read_log(write_rosbag(log, folder / "ned.mcap", frame_id="imu_link_ned"))
    flu = read_log(write_rosbag(log, folder / "flu.mcap", frame_id="imu_link"))
    # either way the FRD samples come back (to the float64 written)
    np.testing.assert_array_equal(ned.gyro, log.gyro)
    np.testing.assert_allclose(flu.accel, log.accel, rtol=0, atol=0)
    assert ned.frame == "imu_link_ned as FRD"
    # --axes flu on the _ned bag: y and z flipped
    forced = read_log(folder / "ned.mcap", axes="flu")
    np.testing.assert_array_equal(forced.accel[:, 2], -log.accel[:, 2])
    # the time from the stamps, from the first: the log's own time to the nanosecond
    np.testing.assert_allclose(ned.time_s, log.time_s - log.time_s[0], rtol=0, atol=1e-9)


def _bag(path, topics, typestore=None, stamps=None):
    """A rosbag2 MCAP folder with ``topics``: {name: (msgtype, count)}; Imu messages at 100 Hz at rest."""
    store = typestore or get_typestore(Stores.ROS2_JAZZY)
    Imu, Header, Time = store.types[IMU_TYPE], store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    Vector3, Quaternion = store.types["geometry_msgs/msg/Vector3"], store.types["geometry_msgs/msg/Quaternion"]
    String = store.types["std_msgs/msg/String"]
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for topic, (msgtype, count) in topics.items():
            conn = writer.add_connection(topic, msgtype, typestore=store)
            for k in range(count):
                t_ns = WRITE_EPOCH_NS + (stamps[k] if stamps is not None else k * 10_000_000)
                if msgtype == IMU_TYPE:
                    msg = Imu(Header(Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9), "imu_link"), Quaternion(0, 0, 0, 1),
                              np.zeros(9), Vector3(0, 0, 7e-5), np.full(9, 1e-6), Vector3(0, 0, 9.81), np.zeros(9),)
                    data = store.serialize_cdr(msg, msgtype)
                else:
                    data = store.serialize_cdr(String(data="x"), msgtype)
                writer.write(conn, WRITE_EPOCH_NS + k * 10_000_000, data)
    return path


def one_line(capsys, *argv) -> str:
    code = main(list(argv))
    err = capsys.readouterr().err
    lines = [line for line in err.strip().splitlines() if line]
    assert code != 0 and len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_bag_errors_name_the_topics(capsys, tmp_path):
    place = ["--lat-deg", "45", "--lon-deg", "10", "--height-m", "100"]
    no_imu = _bag(tmp_path / "no_imu", {"/chatter": ("std_msgs/msg/String", 3)})
    line = one_line(capsys, "align", str(no_imu), *place)
    assert "no sensor_msgs/msg/Imu topic" in line and "/chatter (std_msgs/msg/String)" in line
    two = _bag(tmp_path / "two", {"/imu/a": (IMU_TYPE, 5), "/imu/b": (IMU_TYPE, 7)})
    line = one_line(capsys, "align", str(two), *place)
    assert "--topic" in line and "/imu/a (5 messages)" in line and "/imu/b (7 messages)" in line
    line = one_line(capsys, "align", str(two), "--topic", "/imu/c", *place)
    assert "'/imu/c' is not in this bag" in line
    line = one_line(capsys, "noise", str(no_imu), "--topic", "/chatter")
    assert "is std_msgs/msg/String, not sensor_msgs/msg/Imu" in line
    empty = _bag(tmp_path / "empty", {"/imu/data": (IMU_TYPE, 0)})
    assert "has no messages" in one_line(capsys, "align", str(empty), *place)
    back = _bag(tmp_path / "back", {"/imu/data": (IMU_TYPE, 4)}, stamps=[0, 10_000_000, 5_000_000, 30_000_000])
    line = one_line(capsys, "align", str(back), *place)
    assert "message 2's header stamp 0.005 s is not after message 1's 0.01 s" in line
    csv = tmp_path / "x.csv"
    csv.write_text("time,gyro_x,gyro_y,gyro_z,accel_x,accel_y,accel_z\n")
    assert "--topic" in one_line(capsys, "align", str(csv), "--topic", "/imu", *place)


def test_declared_covariance_is_read_and_serves_when_asked(tmp_path, sim):
    folder, _, log = sim
    from odfdist.imu.rosbag import read_rosbag

    got = read_rosbag(_bag(tmp_path / "cov", {"/imu/data": (IMU_TYPE, 50)}))
    # angular_velocity_covariance all 1e-6 (rad/s)^2 in FLU: in FRD the off-diagonal y-x, z-x signs flip
    expected = np.full((3, 3), 1e-6) * np.outer([1, -1, -1], [1, -1, -1])
    np.testing.assert_allclose(got.declared_noise.gyro, expected, rtol=1e-12)
    assert got.declared_noise.accel is None   # all zeros: unknown
    # sigma 1e-3 rad/s per sample at 100 Hz: ARW 1e-3 * sqrt(0.01) rad/sqrt(s)
    assert got.declared_noise.white_sigma("gyro") == pytest.approx(1e-4, rel=1e-9)
    with pytest.raises(InputError, match="`noise` message: the log's messages give no linear_acceleration_covariance"):
        from odfdist.imu.align import measured_grade
        from odfdist.imu.allan import measure_noise

        gyro, accel = log.rates()
        measured_grade(load_grade("navigation"), measure_noise(gyro, accel, log.dt_s), "message", [], got.declared_noise)


def test_without_rosbags_the_error_names_the_extra(monkeypatch, tmp_path):
    import builtins

    real_import = builtins.__import__

    def no_rosbags(name, *args, **kwargs):
        if name.startswith("rosbags"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_rosbags)
    bag = tmp_path / "x.mcap"
    bag.write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(InputError, match=r"pip install 'odfdist\[ros\]'"):
        read_log(bag)


def test_a_nan_in_a_bag_is_named_plainly(capsys, tmp_path, sim):
    """A NaN in one message: the field and the message named, the value as a plain number."""
    from dataclasses import replace

    _, _, log = sim
    gyro = log.gyro.copy()
    gyro[7, 0] = np.nan
    bag = write_rosbag(replace(log, gyro=gyro), tmp_path / "nan.mcap")
    line = one_line(capsys, "align", str(bag), "--lat-deg", "45", "--lon-deg", "10", "--height-m", "100")
    assert "message 7: angular_velocity.x is nan (every value must be finite)" in line and "np." not in line
