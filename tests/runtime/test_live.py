"""A live ROS 2 run over a real router: ``imu-sim --publish ros2:/imu/data`` in one process,
``launch --imu ros2:/imu/data`` in another.  The distributed attitude is exact against the
centralized filter, within 3 sigma of the truth, and equal to ``align`` of the same samples
(the spool, with the model from the coarse window as the live run builds it); the spool holds
the simulated samples; the published attitude, decoded by rosbags, is the report's."""

import json
import threading
import time

import numpy as np
import pytest
import zenoh

rosbags = pytest.importorskip("rosbags")
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from odfdist.imu.gradesource import load_grade  # noqa: E402
from odfdist.imu.simulate import StationaryTrajectory, simulate_stationary  # noqa: E402
from odfdist.ros2 import IMU_TYPE, Attachment, RosTopic, ned_orientation  # noqa: E402
from odfdist.runtime.transport.zconfig import session_config  # noqa: E402

from .livestream import launch_beside_publisher, odfdist  # noqa: E402

COARSE_S, DURATION_S, SEED = 20.0, 36.0, 2
PLACE = ["--lat-deg", "45", "--lon-deg", "10", "--height-m", "100"]


def test_a_live_stream_aligns_in_real_time_and_the_attitude_comes_back(router, tmp_path, capsys):
    endpoint, _ = router
    attitude_topic = RosTopic("/odfdist/attitude")
    received, tokens = [], []
    conf = session_config("source", connect=[endpoint])
    with zenoh.open(conf) as session:
        session.declare_subscriber(attitude_topic.data_key(None), lambda s: received.append(
            (s.payload.to_bytes(), None if s.attachment is None else s.attachment.to_bytes())))
        session.declare_subscriber("odf/*/attitude", lambda s: tokens.append(("json", s.payload.to_bytes())))
        session.liveliness().declare_subscriber("@ros2_lv/0/**", lambda s: tokens.append(("token", str(s.key_expr))))
        returncode, out, err = launch_beside_publisher(
            ("--router", endpoint, "--imu", "ros2:/imu/data", *PLACE, "--coarse-s", COARSE_S, "--duration-s",
             DURATION_S, "--log-dir", tmp_path / "run", "--publish-attitude", "ros2:/odfdist/attitude", "--json",
             "--timeout-s", 120),
            ("--publish", "ros2:/imu/data", "--connect", endpoint, "--duration-s", 60, "--speed", 4, "--seed", SEED))
        assert returncode == 0, err
        time.sleep(0.5)
    report = json.loads(out)
    steps = report["steps"]
    assert steps == int(round((DURATION_S - COARSE_S) * 10)) == report["steps_planned"]
    assert report["max_rel_diff"] < 1e-9 and report["check"]["steps_checked"] == steps
    assert report["speedup"]["step"]["throughput_note"].startswith("paced by the live stream")
    truth = np.array([1.0, -2.0, 135.0])
    answer = np.array([report["roll_deg"], report["pitch_deg"], report["heading_deg"]])
    sigma = np.array([report["sigma_deg"][a] for a in ("roll", "pitch", "heading")])
    assert np.all(np.abs(answer - truth) < 3 * sigma), (answer, sigma)
    assert "sensor_msgs/Imu messages on 0/imu/data/" in report["stream"]["received"]
    assert "gaps" not in report["stream"]["received"] and "refused" not in report["stream"]["received"]

    # align of the same samples (the spool), the model from the coarse window, to the run's last step
    spool = tmp_path / "run" / "stream.csv"
    end_s = COARSE_S + steps / 10.0
    from odfdist.cli import main

    capsys.readouterr()
    assert main(["align", str(spool), *PLACE, "--coarse-s", str(COARSE_S), "--model-window", "coarse",
                 "--end-s", repr(end_s), "--json"]) == 0
    offline = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose([offline["roll_deg"], offline["pitch_deg"], offline["heading_deg"]], answer, rtol=0,
                               atol=1e-9)

    # the spool is the simulated stream's samples, body FRD, time from the first stamp
    rows = np.loadtxt(spool, delimiter=",", skiprows=1)
    sim = simulate_stationary(StationaryTrajectory(45.0, 10.0, 100.0, 1.0, -2.0, 135.0), load_grade("navigation"),
                              60.0, 100.0, SEED, "rate")
    first = int(np.argmin(np.abs(sim.gyro[:, 0] - rows[0, 1])))   # the stream as the source first heard it
    n = len(rows)
    np.testing.assert_array_equal(rows[:, 1:4], sim.gyro[first:first + n])
    np.testing.assert_array_equal(rows[:, 4:7], sim.accel[first:first + n])
    np.testing.assert_allclose(rows[:, 0], sim.time_s[first:first + n] - sim.time_s[first], rtol=0, atol=1e-9)

    # the attitude published back: rmw_zenoh CDR and attachment, decoded by rosbags; the last is the report's
    assert received, "no attitude on the ROS topic"
    store = get_typestore(Stores.ROS2_JAZZY)
    sequences = [Attachment.decode(att).sequence for _, att in received]
    assert sequences == list(range(1, len(received) + 1))
    final = store.deserialize_cdr(received[-1][0], IMU_TYPE)
    q = final.orientation
    from scipy.spatial.transform import Rotation

    from odfdist.imu.coarse import euler_deg

    euler = euler_deg(ned_orientation(Rotation.from_quat([q.x, q.y, q.z, q.w])))
    np.testing.assert_allclose(euler, answer, rtol=0, atol=1e-9)
    assert final.header.frame_id == "imu_link" and final.angular_velocity_covariance[0] == -1
    heading_var_enu = final.orientation_covariance.reshape(3, 3)[2, 2]    # about up: heading's (at small tilt)
    assert heading_var_enu == pytest.approx(np.radians(report["sigma_deg"]["heading"]) ** 2, rel=0.01)
    published = [json.loads(p) for kind, p in tokens if kind == "json"]
    json_final = published[-1]
    assert json_final["final"] and json_final["heading_deg"] == pytest.approx(report["heading_deg"], abs=1e-12)
    # while aligning: about every 0.1 s of the run, each a step whose samples had arrived, in order
    while_aligning = [p["step"] for p in published[:-1]]
    assert len(while_aligning) >= 0.3 * report["wall_s"] / 0.1 and while_aligning == sorted(set(while_aligning))
    live_tokens = [t for kind, t in tokens if kind == "token"]
    assert any("/MP/%/%/odfdist_alignment/%odfdist%attitude/sensor_msgs::msg::dds_::Imu_/RIHS01_" in t
               for t in live_tokens)
    assert any("/MP/%/%/odfdist_imu_sim/%imu%data/" in t for t in live_tokens)


def test_a_stream_that_never_comes_fails_in_one_line(router, tmp_path):
    endpoint, _ = router
    launch = odfdist("launch", "--router", endpoint, "--imu", "ros2:/nothing/here", *PLACE, "--coarse-s", "5",
                     "--duration-s", "10", "--ready-timeout-s", "3", "--log-dir", str(tmp_path / "run"))
    out, err = launch.communicate(timeout=60)
    assert launch.returncode != 0
    first = err.strip().splitlines()[0]
    assert "ros2:/nothing/here: no sensor_msgs/Imu arrived within --ready-timeout-s 3 s" in first and "Traceback" not in err


def test_gaps_and_payloads_that_are_not_imu_are_named(router):
    """A subscription reports a gap in rmw_zenoh's sequence numbers (never filling it) and counts a
    payload that is not a sensor_msgs/Imu with its reason, acting on neither."""
    from odfdist.ros2 import ImuMessage, parse_stream
    from odfdist.runtime.transport.rostopic import ImuStream, RosPublisher

    endpoint, _ = router
    stream = parse_stream("ros2:/imu/gappy", "--imu")
    with zenoh.open(session_config("source", connect=[endpoint])) as session:
        sub = ImuStream(session, stream)
        pub = RosPublisher(session, stream)
        time.sleep(0.5)
        for k in range(6):
            if k == 3:
                pub.sequence += 2          # two messages lost on the way
            pub.put(ImuMessage(1_000_000_000 + k * 10_000_000, "imu_link", linear_acceleration=np.array([0, 0, 9.8])))
        session.put(stream.data_key, b"\x00\x01\x00\x00not an imu")
        deadline = time.monotonic() + 5
        while (sub.received < 6 or not sub.refused) and time.monotonic() < deadline:
            time.sleep(0.05)
        line = sub.what_arrived()
        samples = [sub.get(0.1) for _ in range(6)]
        pub.close()
        sub.close()
    assert line.startswith("6 sensor_msgs/Imu messages on 0/imu/gappy/sensor_msgs::msg::dds_::Imu_/*")
    assert "1 refused (first: 0/imu/gappy/" in line and "1 gaps in the sequence (2 messages lost)" in line
    assert [s.sequence for s in samples] == [1, 2, 3, 6, 7, 8]
    # FLU in, FRD out: +g up on z in FLU is -g on FRD's z
    assert samples[0].accel[2] == -9.8


def test_ctrl_c_ends_a_live_run_with_the_answer_so_far(router, tmp_path):
    """launch's first Ctrl-C on a live run: the coordinator ends at the last completed step and the
    report (exact, the attitude of the steps it had) is printed; exit status 130."""
    import signal

    endpoint, _ = router
    steps_seen = []
    with zenoh.open(session_config("source", connect=[endpoint])) as session:
        # the run is under way once the attitude it publishes has passed step 20
        session.declare_subscriber("odf/*/attitude", lambda s: steps_seen.append(json.loads(s.payload.to_bytes())["step"]))
        launch = odfdist("launch", "--router", endpoint, "--imu", "ros2:/imu/data", *PLACE, "--coarse-s", "10",
                         "--duration-s", "600", "--log-dir", str(tmp_path / "run"), "--json", "--timeout-s", "120")
        time.sleep(3.0)
        publisher = odfdist("imu-sim", "--publish", "ros2:/imu/data", "--connect", endpoint, "--duration-s", "300",
                            "--speed", "2", "--seed", "3")
        try:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and not (steps_seen and max(steps_seen) >= 20) and launch.poll() is None:
                time.sleep(0.2)
            launch.send_signal(signal.SIGINT)
            out, err = launch.communicate(timeout=60)
        finally:
            publisher.kill()
            publisher.communicate()
            if launch.poll() is None:
                launch.kill()
    assert steps_seen and max(steps_seen) >= 20, err
    assert launch.returncode == 130, err
    report = json.loads(out)
    assert report["ended_early"].startswith("interrupted (Ctrl-C) after ")
    assert 20 <= report["steps"] < report["steps_planned"] == 5900
    assert report["max_rel_diff"] < 1e-9 and report["check"]["steps_checked"] == report["steps"]
    assert abs(report["heading_deg"] - 135.0) < 3 * report["sigma_deg"]["heading"]


def test_a_stream_of_garbage_is_named_on_the_console_as_it_goes(router, tmp_path):
    """Only payloads that are not sensor_msgs/Imu: launch says so within seconds (the count and the
    first reason), and --ready-timeout-s, counting from no valid message, ends it naming them."""
    endpoint, _ = router
    from odfdist.ros2 import parse_stream

    stream = parse_stream("ros2:/imu/garbage", "--imu")
    stop = threading.Event()

    def garbage():
        with zenoh.open(session_config("source", connect=[endpoint])) as session:
            while not stop.wait(0.05):
                session.put(stream.data_key, b"\x00\x01\x00\x00not an imu")

    thread = threading.Thread(target=garbage, daemon=True)
    thread.start()
    try:
        launch = odfdist("launch", "--router", endpoint, "--imu", "ros2:/imu/garbage", *PLACE, "--coarse-s", "5",
                         "--duration-s", "10", "--ready-timeout-s", "4", "--log-dir", str(tmp_path / "run"))
        out, err = launch.communicate(timeout=60)
    finally:
        stop.set()
        thread.join(5)
    assert launch.returncode != 0 and "Traceback" not in err
    lines = err.strip().splitlines()
    notices = [line for line in lines if line.startswith("--imu ros2:/imu/garbage: ") and "refused (first:" in line]
    assert notices and "too short for a CDR sensor_msgs/Imu" in notices[0], err
    error = next(line for line in lines if "error:" in line)
    assert "no sensor_msgs/Imu arrived within --ready-timeout-s 4 s" in error and "refused (first:" in error


def test_a_live_receiver_gives_the_fixes_a_bag_of_the_same_messages_gives(router, tmp_path):
    """GNSS fixes published live (NavSatFix and TwistWithCovarianceStamped, rmw_zenoh keys) and
    taken by a GnssStream equal the fixes read_gnss_rosbag reads from a bag rosbags wrote of the
    same log: the same sigma from the covariances, the same ENU-to-NED velocity at each fix.  A
    payload that is not a fix, a fix without one (status -1) and a stamp out of order are counted
    with the first reason, and never used."""
    from rosbags.rosbag2 import Writer

    from odfdist.imu.gnss import GnssLog
    from odfdist.imu.gnssbag import read_gnss_rosbag, write_gnss_messages
    from odfdist.imu.drive import drive_truth, profile, simulate_drive
    from odfdist.ros2 import parse_stream
    from odfdist.ros2gnss import FixMessage
    from odfdist.runtime.transport.gnssstream import GnssPublisher, GnssStream, gnss_streams

    log = simulate_drive(drive_truth(profile("figure-eight"), 100.0, 45.0, 10.0, 100.0, 30.0), load_grade("mems"), 1,
                         sigma_pos_m=1.5, sigma_vel_m_s=0.07).gnss
    rows = slice(0, 40)
    epoch_ns = 1_767_225_600_000_000_000
    bag = tmp_path / "gnss_bag"
    store = get_typestore(Stores.ROS2_JAZZY)
    part = GnssLog.from_table(log.source, log.table()[rows], log.sigma_source)
    with Writer(bag, version=8) as writer:
        write_gnss_messages(writer, store, part, epoch_ns, ros1=False)
    from_bag = read_gnss_rosbag(bag, epoch_ns)

    endpoint, _ = router
    fix, velocity = parse_stream("ros2:/fix", "--gnss"), parse_stream("ros2:/fix_velocity", "--gnss")
    with zenoh.open(session_config("source", connect=[endpoint])) as session:
        receiver = GnssStream(session, fix, velocity)
        publisher = GnssPublisher(session, fix, velocity, node="test_receiver")
        time.sleep(0.5)
        for i in range(part.fixes):
            publisher.put(part, i, epoch_ns + int(round(part.time_s[i] * 1e9)))
            if i == 10:   # a fix without one, one stamped before the last, and a payload that is no fix
                publisher.fix.put(FixMessage(epoch_ns + int(round(part.time_s[i] * 1e9)) + 1000, "gnss", -1, 1,
                                             0.0, 0.0, 0.0, np.zeros(9), 0))
                publisher.fix.put(FixMessage(epoch_ns, "gnss", 0, 1, 45.0, 10.0, 0.0, np.zeros(9), 0))
                session.put(gnss_streams(fix, velocity, True)[0].data_key, b"\x00\x01\x00\x00not a fix")
        deadline = time.monotonic() + 5
        taken = []
        while sum(t.fixes for t in taken) < part.fixes and time.monotonic() < deadline:
            taken.append(receiver.take(epoch_ns))
            time.sleep(0.05)
        line = receiver.what_arrived()
        publisher.close()
        receiver.close()
    live = np.concatenate([t.table() for t in taken])
    bagged = from_bag.table()
    assert live.shape == bagged.shape, line
    np.testing.assert_array_equal(live, bagged)
    np.testing.assert_allclose(live[:, 7:9], [[1.5, 0.07]] * part.fixes, rtol=1e-12)
    # the 40 and the two refused once decoded; the payload that is no fix refused as it came
    assert line.startswith(f"{part.fixes + 2} NavSatFix on 0/fix/sensor_msgs::msg::dds_::NavSatFix_/*, {part.fixes} "
                           f"velocities on 0/fix_velocity/*/*, {part.fixes} fixes completed, 3 refused (first: "), line
    assert receiver.refused == {"no fix": 1, "out of order": 1, line.split("(first: ")[1].split(":")[0]: 1}
