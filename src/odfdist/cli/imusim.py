"""``imu-sim``: stationary IMU logs with truth (quiet, disturbed or MEMS) written in the field's
formats, or published live as sensor_msgs/Imu."""

from __future__ import annotations

import sys
import time

from ..imu.log import AXES, SENSOR_TYPES, WRITABLE_FORMATS
from .align import CONVENTIONS
from .common import Formatter, UsageError, emit, numbers


def cmd_imu_sim(args) -> int:
    from ..imu.simulate import write_log

    if args.drive is not None:
        from .aligngnss import cmd_imu_sim_drive, simulated_drive

        drive, grade, receiver = simulated_drive(args)
        return publish(args, drive) if args.publish is not None else cmd_imu_sim_drive(args, drive, grade, receiver)
    if args.publish is not None:
        return publish(args)
    if args.out is None:
        raise UsageError("imu-sim: give the file to write (OUT), or --publish STREAM")
    if args.format == "auto":
        raise UsageError(f"--format: imu-sim needs one of {', '.join(WRITABLE_FORMATS)}")
    log, grade, disturbance = simulated(args)
    sensor_type = log.sensor_type
    path = write_log(log, args.format, args.out, grade, args.seed, args.axes)
    axes = args.axes or ("flu" if args.format == "rosbag" else "frd")
    truth = log.truth_euler_deg
    payload = {"path": str(path), "format": args.format, "sensor_type": sensor_type, "samples": len(log.time_s),
               "duration_s": args.duration_s, "rate_hz": args.rate_hz, "grade": grade.name, "seed": args.seed,
               "axes": axes, "disturbed": disturbance.active}
    emit(args, payload, f"wrote {path}: {args.format}, {len(log.time_s)} {sensor_type} samples at {args.rate_hz:g} Hz, "
                        f"grade {grade.name}, seed {args.seed}, body axes {axes}"
                        f"{', disturbed base' if disturbance.active else ''}; truth: roll {truth[0]:.4f}, pitch "
                        f"{truth[1]:.4f}, heading {truth[2]:.4f} deg{' (at the last sample)' if disturbance.active else ''}"
                        f" at lat {args.lat_deg:g}, lon {args.lon_deg:g}, height {args.height_m:g} m")
    return 0


def simulated(args):
    """The stationary log imu-sim's options describe (SimulatedLog), and its grade."""
    from ..imu.gradesource import load_grade
    from ..imu.simulate import Disturbance, StationaryTrajectory, simulate_stationary

    sensor_type = args.sensor_type or ("increment" if args.format == "psins" else "rate")
    trajectory = StationaryTrajectory(args.lat_deg, args.lon_deg, args.height_m, args.roll_deg, args.pitch_deg,
                                      args.heading_deg)
    disturbance = Disturbance(numbers(args.sway_deg, 3, "--sway-deg"), numbers(args.sway_period_s, 3, "--sway-period-s"),
                              numbers(args.lever_arm_m, 3, "--lever-arm-m"), args.vibration_m_s2,
                              numbers(args.vibration_band_hz, 2, "--vibration-band-hz"))
    grade = load_grade(args.grade)
    return simulate_stationary(trajectory, grade, args.duration_s, args.rate_hz, args.seed, sensor_type,
                               disturbance), grade, disturbance


def publish(args, drive=None) -> int:
    """imu-sim --publish: the simulated (or --from) log as a live sensor_msgs/Imu stream; a drive
    (imu.drive.SimulatedDrive, --drive) with its GNSS on --gnss-topics beside it."""
    from ..imu.log import read_log
    from ..model.checks import check_number
    from ..ros2 import parse_stream
    from ..runtime.transport.rostopic import publish_log
    from ..runtime.transport.service import open_service
    from ..runtime.transport.options import ServiceOptions
    from ..runtime.transport.zconfig import split_endpoints

    stream = parse_stream(args.publish, "--publish", args.ros_keys, args.ros_domain)
    check_number(args.speed, "--speed", minimum=0)
    if args.out is not None:
        raise UsageError(f"--publish {args.publish}: publishes instead of writing {args.out!r}; give one of them")
    gnss = None
    if drive is not None:
        time_s, gyro, accel = drive.imu.time_s, drive.imu.gyro, drive.imu.accel
        end = drive.truth.euler_deg[-1]
        what = (f"a simulated {args.drive} drive, grade {args.grade} (seed {args.seed}; truth at the end roll "
                f"{end[0]:.4f}, pitch {end[1]:.4f}, heading {end[2]:.4f} deg)")
        topics = args.gnss_topics.split(",")
        if len(topics) != 2:
            raise UsageError(f"--gnss-topics: {args.gnss_topics!r} is not FIX,VELOCITY (two ROS 2 topics)")
        gnss_names = [parse_stream(f"ros2:{t}" if t.startswith("/") else t, "--gnss-topics", args.ros_keys,
                                   args.ros_domain) for t in topics]
    elif args.from_log is not None:
        log = read_log(args.from_log, "auto" if args.format == "csv" else args.format, args.sensor_type, args.axes)
        time_s, (gyro, accel), what = log.time_s, log.rates(), f"the log {log.source}"
    else:
        if args.sensor_type == "increment":
            raise UsageError("--sensor-type: a sensor_msgs/Imu stream carries rates")
        log, grade, _ = simulated(args)
        time_s, gyro, accel = log.time_s, log.gyro, log.accel
        t = log.truth_euler_deg
        what = (f"a simulated {grade.name} IMU (seed {args.seed}; truth roll {t[0]:.4f}, pitch {t[1]:.4f}, heading "
                f"{t[2]:.4f} deg at lat {args.lat_deg:g}, lon {args.lon_deg:g}, height {args.height_m:g} m)")
    frame_id = args.frame_id or ("imu_link_ned" if args.axes == "frd" else "imu_link")
    options = ServiceOptions(connect=tuple(split_endpoints(args.connect)))
    t0 = time.perf_counter()
    with open_service("source", options, log_name="imu-sim") as (session, stop):
        sys.stderr.write(f"publishing {what}: {len(time_s)} messages on {stream.data_key} at "
                         f"{'full speed' if args.speed == 0 else f'{args.speed:g}x real time'}\n")
        if drive is not None:
            from ..runtime.transport.gnssstream import GnssPublisher

            gnss = (drive.gnss, GnssPublisher(session, *gnss_names, node="odfdist_imu_sim"))
            sys.stderr.write(f"  and {drive.gnss.fixes} GNSS fixes on {gnss_names[0]} and {gnss_names[1]}\n")
        try:
            sent = publish_log(session, stream, time_s, gyro, accel, args.speed, stop, frame_id, gnss)
        finally:
            if gnss is not None:
                gnss[1].close()
    emit(args, {"published": sent, "key": stream.data_key, "stream": str(stream), "wall_s": time.perf_counter() - t0},
         f"published {sent} sensor_msgs/Imu messages on {stream.data_key} in {time.perf_counter() - t0:.1f} s")
    return 0


def add_commands(sub) -> None:
    p = sub.add_parser("imu-sim", formatter_class=Formatter, epilog=CONVENTIONS,
                       help="write a stationary IMU log with truth, in any of the three formats",
                       description="A vehicle standing still at a given place and attitude, its sensors of a "
                                   "given grade (turn-on biases drawn from the seed, white noise), optionally on a "
                                   "disturbed base (sway about a centre at a lever arm, band-limited vibration); "
                                   "written as csv (in any body axes), a gnss-ins-sim folder or a PSINS array, with "
                                   "the truth.")
    p.add_argument("out", nargs="?", default=None, help="the file to write (a folder for gnss-ins-sim)")
    p.add_argument("--publish", default=None, metavar="STREAM",
                   help="publish the log live instead, as sensor_msgs/Imu: ros2:/TOPIC (rmw_zenoh keys, attachment "
                        "and liveliness, or --ros-keys bridge) or zenoh:KEY")
    p.add_argument("--from", dest="from_log", default=None, metavar="LOG",
                   help="with --publish: publish this recorded log (any --format align reads) instead of simulating")
    p.add_argument("--speed", type=float, default=1.0,
                   help="with --publish: pace in times real time (0: as fast as Zenoh takes them)")
    p.add_argument("--connect", default="tcp/127.0.0.1:7447",
                   help="with --publish: the Zenoh router to publish through (rmw_zenoh's default endpoint)")
    p.add_argument("--frame-id", default=None,
                   help="with --publish: the messages' frame_id (default imu_link, FLU; *_ned: FRD)")
    from .common import add_ros_options

    add_ros_options(p)
    p.add_argument("--format", choices=WRITABLE_FORMATS, default="csv", help="the log's format")
    p.add_argument("--sensor-type", choices=SENSOR_TYPES, default=None,
                   help="rates or increments (default: rate; psins: increment)")
    p.add_argument("--axes", choices=AXES, default=None,
                   help="the body axes: a csv log's frd (default), flu (ROS) or rfu; a ROS bag's flu (default) or frd")
    p.add_argument("--lat-deg", type=float, default=45.0, help="latitude, deg")
    p.add_argument("--lon-deg", type=float, default=10.0, help="longitude, deg")
    p.add_argument("--height-m", type=float, default=100.0, help="height above the ellipsoid, m")
    p.add_argument("--roll-deg", type=float, default=1.0, help="roll, deg")
    p.add_argument("--pitch-deg", type=float, default=-2.0, help="pitch, deg")
    p.add_argument("--heading-deg", type=float, default=135.0, help="heading, deg clockwise from north")
    p.add_argument("--grade", default="navigation", help="navigation, tactical, mems, consumer or a TOML file")
    p.add_argument("--duration-s", type=float, default=600.0, help="length, s")
    p.add_argument("--rate-hz", type=float, default=100.0, help="sample rate, Hz")
    p.add_argument("--seed", type=int, default=1, help="seed of the biases and the noise (>= 0)")
    p.add_argument("--sway-deg", default="0,0,0", help="roll, pitch, heading sway amplitude, deg")
    p.add_argument("--sway-period-s", default="3,4,6", help="their central periods, s")
    p.add_argument("--lever-arm-m", default="0,0,0",
                   help="from the sway centre to the IMU, body FRD, m; with --drive: the GNSS antenna from the IMU")
    p.add_argument("--vibration-m-s2", type=float, default=0.0, help="rms band-limited vibration per sample, m/s^2")
    p.add_argument("--vibration-band-hz", default="8,30", help="the vibration's band, Hz")
    p.add_argument("--drive", choices=["car", "figure-eight", "straight", "stop-and-go"], default=None,
                   help="a driven log instead (csv rates, body FRD or --axes) and its GNSS log beside it (OUT.gnss.csv)")
    p.add_argument("--gnss-rate-hz", type=float, default=5.0, help="with --drive: the GNSS log's rate, Hz")
    p.add_argument("--gnss-topics", default="/fix,/fix_velocity", metavar="FIX,VELOCITY",
                   help="with --drive --publish: the GNSS's topics (NavSatFix, TwistWithCovarianceStamped), ros2 "
                        "topics or zenoh:KEY")
    p.add_argument("--gnss-sigma", default="1,0.05", metavar="POS,VEL",
                   help="with --drive: the GNSS noise, 1 sigma, m and m/s")
    p.add_argument("--gnss-noise-tau-s", type=float, default=None,
                   help="with --drive: the GNSS position error a Gauss-Markov process of this correlation time, s "
                        "(default: white)")
    p.add_argument("--gnss-latency-s", type=float, default=0.0, help="with --drive: the fixes' tags late by this, s")
    p.add_argument("--gnss-clock-offset-s", type=float, default=0.0,
                   help="with --drive: the GNSS clock ahead of the IMU's by this, s")
    p.add_argument("--gnss-outage", default=None, metavar="START,END[;START,END]",
                   help="with --drive: spans without fixes, s")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_imu_sim)
