"""The distributed run: ``launch``, the services one by one, and ``make-certs``."""

from __future__ import annotations

import argparse
import sys

from ..model.checks import check_int
from ..runtime.run.spec import DashboardSpec, ImuSpec, LaunchSpec, MotionSpec, MotionStreams, RunSpec, parse_check
from ..runtime.transport.options import LOG_LEVELS, ServiceOptions, service_key
from ..runtime.transport.zconfig import ZENOH_MODES, check_endpoints, split_endpoints
from .common import (
    STATES_HELP,
    Formatter,
    UsageError,
    add_design_option,
    add_ros_options,
    add_system_option,
    emit,
    output_dir,
    progress_bar,
)
from .aligngnss import AT_REST_ONLY, require_grade
from .launchsummary import launch_summary

#: the run options of add_run_options, by argparse dest
RUN_OPTIONS = ("scenario", "system", "check", "design", "duration_s", "rate_hz", "mode", "decomposition", "seed", "ready_timeout_s",
               "step_timeout_s", "recover_timeout_s", "dashboard", "dashboard_host", "dashboard_hold_s",
               "bench_json", "imu", "lat_deg", "lon_deg", "height_m", "format", "sensor_type", "grade", "coarse_s",
               "zupt_sigma_m_s", "axes", "topic", "noise", "coarse", "start_s", "end_s", "publish_attitude", "ros_keys",
               "ros_domain", "model_window", "latency_window", "gnss", "gnss_topics", "gnss_sigma", "lever_arm_m",
               "gnss_latency_s", "lever_arm_sigma_m", "gnss_latency_sigma_s", "gnss_clock_offset_s")


# ---------------------------------------------------------------- options to specs
def service_options(args, service: str | None = None) -> ServiceOptions:
    """The service's options; its key: the ring launch handed ``service`` (its own links' keys), else
    the run's one key (--key-file, ODFDIST_RUN_KEY), else none."""
    return ServiceOptions(run_id=getattr(args, "run_id", None), connect=tuple(split_endpoints(getattr(args, "connect", None))),
                          zenoh_config=args.zenoh_config, zenoh_mode=getattr(args, "zenoh_mode", None),
                          log_level=args.log_level, config_timeout_s=getattr(args, "config_timeout_s", 30.0),
                          key=service_key(getattr(args, "key_file", None), service))


def imu_spec(args) -> ImuSpec | None:
    """--imu PATH (or a live STREAM) and its options; the place from the options, else from the log's own truth."""
    if args.imu is None:
        return None
    from ..imu.log import LogSource, read_log
    from ..ros2 import is_stream, parse_stream
    from .align import alignment_options, log_source, place_from

    if is_stream(args.imu):
        parse_stream(args.imu, "--imu", args.ros_keys, args.ros_domain)
        missing = [o for o, v in (("--lat-deg", args.lat_deg), ("--lon-deg", args.lon_deg), ("--height-m", args.height_m))
                   if v is None]
        if missing:
            raise UsageError(f"{', '.join(missing)}: a live stream carries no place; give the alignment's place")
        if args.start_s is not None or args.end_s is not None or args.topic is not None:
            raise UsageError(f"--imu {args.imu}: --start-s, --end-s and --topic are for a recorded log")
        steps = int(round((args.duration_s - args.coarse_s) * args.rate_hz))
        if steps < 10:
            raise UsageError(f"--duration-s {args.duration_s:g}: a live run needs the coarse window (--coarse-s "
                             f"{args.coarse_s:g}) and at least 10 filter steps after it")
        return ImuSpec(LogSource("", "csv"), alignment_options(args, args.lat_deg, args.lon_deg, args.height_m,
                                                                model_window="coarse"), steps=steps, stream=args.imu)

    lat, lon, height = args.lat_deg, args.lon_deg, args.height_m
    if None in (lat, lon, height):   # the place from the log's own truth (it is read again to align)
        lat, lon, height, _ = place_from(args, read_log(args.imu, args.format, args.sensor_type, args.axes,
                                                                args.topic))
    return ImuSpec(log_source(args, args.imu), alignment_options(args, lat, lon, height))


#: options of a simulated or static run that a moving-base run does not take (dest, default)
NOT_IN_MOTION = (("scenario", "paper"), ("system", None), ("design", "paper"), ("duration_s", 600.0), ("mode", None),
                 ("decomposition", "odf"), ("seed", 1), ("publish_attitude", None),
                 ("subsystems", None), ("speed", 0.0), ("window", 8), ("state_dir", None), *AT_REST_ONLY)


def motion_spec(args) -> MotionSpec | None:
    """--imu IMU --gnss GNSS: a moving-base run (its grade required, the place from the GNSS)."""
    if getattr(args, "gnss", None) is None:
        return None
    from ..imu.gnssbag import GnssSource
    from ..imu.log import LogSource
    from ..ros2 import is_stream
    from .aligngnss import gnss_sigmas, gnss_source
    from .align import log_source
    from .common import numbers

    live = is_stream(args.gnss)
    if args.imu is None or is_stream(args.imu) != live:
        raise UsageError(f"--gnss {args.gnss}: give the IMU with --imu, " + (
            "a live stream beside the live GNSS (ros2:/imu/data or zenoh:KEY)" if live else
            "a recorded log beside the recorded GNSS log (a live IMU stream takes --gnss ros2:/FIX,/VELOCITY)"))
    require_grade(args)
    for option in ("lat_deg", "lon_deg", "height_m"):
        if getattr(args, option) is not None:
            raise UsageError(f"--{option.replace('_', '-')}: with --gnss the place comes from the GNSS; leave it out")
    given = [f"--{dest.replace('_', '-')} {getattr(args, dest)}" for dest, default in NOT_IN_MOTION
             if getattr(args, dest, default) != default and not (live and dest == "duration_s")]
    if given:
        raise UsageError(f"{', '.join(given)}: not for a moving-base run (--gnss): its model is the grade's, its two "
                         "subsystems the ODF's of the moving-base model with their own Kalman recursions, one "
                         "exchange a GNSS fix, its length the logs'")
    lever = numbers(args.lever_arm_m, 3, "--lever-arm-m") if args.lever_arm_m is not None else None
    extra = (args.lever_arm_sigma_m, args.gnss_latency_sigma_s)
    if live:
        return MotionSpec(LogSource("", "csv"), GnssSource("", *gnss_sigmas(args), args.gnss_clock_offset_s), args.grade,
                          lever, args.gnss_latency_s, live_gnss(args), *extra)
    return MotionSpec(log_source(args, args.imu), gnss_source(args), args.grade, lever, args.gnss_latency_s, None, *extra)


def live_gnss(args) -> MotionStreams:
    """--imu STREAM --gnss ros2:/FIX,/VELOCITY (or zenoh:FIX_KEY,VELOCITY_KEY): the live streams."""
    kind, _, rest = args.gnss.partition(":")
    topics = rest.split(",")
    if len(topics) != 2 or not all(topics):
        raise UsageError(f"--gnss {args.gnss}: a live GNSS is {kind}:FIX,VELOCITY, such as ros2:/fix,/fix_velocity "
                         "(a NavSatFix topic and a TwistWithCovarianceStamped or TwistStamped one)")
    if args.gnss_topics:
        raise UsageError(f"--gnss-topics {args.gnss_topics}: a recorded bag's option; a live GNSS names its topics "
                         f"in --gnss ({args.gnss})")
    return MotionStreams(args.imu, f"{kind}:{topics[0]}", f"{kind}:{topics[1]}", args.ros_keys, args.ros_domain,
                         args.axes, args.stream_timeout_s, args.duration_s)


def run_spec(args, decomposition: str | None = None) -> RunSpec:
    if args.rate_hz is None:   # a static run's measurement rate; a moving-base run's longest step, as align's
        args.rate_hz = 5.0 if getattr(args, "gnss", None) is not None else 10.0
    dashboard = None
    if args.dashboard is not None:
        dashboard = DashboardSpec(args.dashboard, args.dashboard_host, args.dashboard_hold_s, args.bench_json)
    motion = motion_spec(args)
    if motion is not None:
        return RunSpec(rate_hz=args.rate_hz, mode="time-varying", check_every=parse_check(args.check),
                       ready_timeout_s=args.ready_timeout_s, step_timeout_s=args.step_timeout_s,
                       dashboard=dashboard, report_path=getattr(args, "report", None), motion=motion)
    imu = imu_spec(args)
    mode = args.mode or ("time-varying" if imu is not None else "fixed")
    if args.system and args.scenario != "paper":
        raise UsageError(f"--scenario {args.scenario} and --system {args.system}: give one of them")
    return RunSpec(scenario=args.scenario, system=args.system, check_every=parse_check(args.check), design=args.design,
                   duration_s=args.duration_s, rate_hz=args.rate_hz, mode=mode, imu=imu,
                   decomposition=decomposition or args.decomposition, seed=args.seed,
                   ready_timeout_s=args.ready_timeout_s, step_timeout_s=args.step_timeout_s,
                   recover_timeout_s=args.recover_timeout_s, dashboard=dashboard,
                   report_path=getattr(args, "report", None), state_dir=getattr(args, "state_dir", None),
                   attitude_out=args.publish_attitude, ros_keys=args.ros_keys, ros_domain=args.ros_domain,
                   latency_window=args.latency_window)


def decomposition_for(args) -> str:
    """--subsystems K picks the scenario's decomposition with K subsystems (--decomposition first)."""
    from ..model.general import load_problem

    scenario = load_problem("paper" if getattr(args, "imu", None) else args.scenario, getattr(args, "system", None))
    if args.subsystems is None:
        scenario.decomposition_states(args.decomposition)  # names the decompositions there are
        return args.decomposition
    k = check_int(args.subsystems, "--subsystems", minimum=1)
    sizes = {n: len(d) for n, d in scenario.decompositions.items()}
    for name in (args.decomposition, f"odf{k}", *sizes):
        if sizes.get(name) == k:
            return name
    raise UsageError(f"--subsystems: {scenario.name!r} has no decomposition with {k} subsystems; "
                     f"decompositions and their sizes: {sizes}")


# ---------------------------------------------------------------- services
def cmd_router(args) -> int:
    from ..runtime.services import router

    listen = split_endpoints(args.listen)
    check_endpoints("--listen", listen)
    return router.main(service_options(args, "router"), listen)


def cmd_source(args) -> int:
    from ..runtime.services import source

    recorded = source.read_recorded(args.from_file) if args.from_file else None
    live = None
    if args.live is not None:
        if args.spool is None:
            raise UsageError(f"--live {args.live}: give --spool PATH, the file the stream's samples are written to")
        live = source.LiveSpec(args.live, args.spool, args.ros_keys, args.ros_domain, args.axes, args.stream_timeout_s)
    return source.main(service_options(args, "source"), source.SourceSpec(recorded, args.speed, args.window), live)


def cmd_subsystem(args) -> int:
    from ..runtime.services import subsystem

    return subsystem.main(service_options(args, f"subsystem-{args.index}"), subsystem.SubsystemSpec(args.index, args.gains_only,
                                                                          args.tuning == "on", args.cpu, args.motion))


def cmd_coordinator(args, parser: argparse.ArgumentParser) -> int:
    from ..runtime.services import coordinator

    options = service_options(args, "coordinator")
    if args.spec:
        given = [f"--{d.replace('_', '-')}" for d in RUN_OPTIONS + ("report", "state_dir")
                 if getattr(args, d) != parser.get_default(d)]
        if given:
            raise UsageError(f"--spec: the spec file holds the run's options; {', '.join(given)} given too")
        spec = RunSpec.read(args.spec)
    else:
        spec = run_spec(args)
    return coordinator.main(options, spec)


# ---------------------------------------------------------------- launch
def launch_spec(args) -> LaunchSpec:
    from ..ros2 import is_stream

    return LaunchSpec(run=run_spec(args, decomposition_for(args)), run_id=args.run_id, router=args.router,
                      service_zenoh_config=args.service_zenoh_config, zenoh_mode=args.zenoh_mode,
                      log_dir=args.log_dir, log_level=args.log_level, timeout_s=args.timeout_s, speed=args.speed,
                      window=args.window,
                      restart=args.restart, max_restarts=args.max_restarts, stream_timeout_s=args.stream_timeout_s,
                      stream_axes=args.axes if args.imu and is_stream(args.imu) else None)


def cmd_launch(args) -> int:
    from ..runtime.run.launch import launch

    spec = launch_spec(args)
    report = launch(spec, on_step=progress_bar("run"), on_notice=lambda line: print(line, file=sys.stderr))
    emit(args, report, launch_summary(report))
    return 130 if report.get("ended_early") else 0   # 128 + SIGINT: the run was cut short, its answer printed


def write_key_rings(out, run_id: str, subsystems: int) -> None:
    """keys-<service>.json: each service's own links' keys (linkkeys), derived from a fresh master
    that is not kept; every pair of subsystems gets a link (make-certs does not know the
    decomposition's neighbours)."""
    import os
    import secrets

    from ..runtime.transport.linkkeys import key_rings, run_links

    for name, ring in key_rings(secrets.token_bytes(32), run_id, run_links(subsystems)).items():
        path = out / f"keys-{name}.json"
        path.unlink(missing_ok=True)
        with os.fdopen(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600), "w") as f:   # never readable by others
            f.write(ring.to_json())


def cmd_make_certs(args) -> int:
    from pathlib import Path

    from ..runtime.transport.keys import check_run_id
    from ..runtime.transport.security import make_test_pki, secure_configs

    check_run_id(args.run_id, "--run-id")
    for option, endpoint in (("--listen", args.listen), ("--connect", args.connect)):
        check_endpoints(option, [endpoint])
        if not endpoint.startswith("tls/"):
            raise UsageError(f"{option}: {endpoint!r}: make-certs writes TLS configurations (certificates, "
                             "passwords); the endpoint must be tls/HOST:PORT")
    out = Path(args.out)
    if out.is_dir() and any(out.iterdir()) and not args.force:
        raise UsageError(f"DIR: {args.out!r} is not empty (it may hold another run's keys); --force overwrites")
    out = output_dir(args.out, "DIR")
    check_int(args.subsystems, "--subsystems", minimum=1, maximum=64)
    make_test_pki(out, args.host or ["localhost", "127.0.0.1"])
    secure_configs(out, args.run_id, args.listen, args.connect, args.subsystems)
    write_key_rings(out, args.run_id, args.subsystems)
    payload = {"dir": str(out), "files": sorted(p.name for p in out.iterdir())}
    emit(args, payload, f"wrote {', '.join(payload['files'])} to {out}\n"
         f"router:   odfdist router --zenoh-config {out / 'router.json5'}\n"
         f"services: odfdist SERVICE --zenoh-config {out / 'service-SERVICE.json5'} --zenoh-mode client "
         f"--run-id {args.run_id} --key-file {out / 'keys-SERVICE.json'}\n"
         f"launch:   odfdist launch --router {args.connect} --run-id {args.run_id} --zenoh-mode client "
         f"--service-zenoh-config '{out / 'service-{service}.json5'}'")
    return 0


# ---------------------------------------------------------------- parsers
def add_service_options(p: argparse.ArgumentParser, router: bool = False, default_level: str = "INFO") -> None:
    p.add_argument("--zenoh-config", default=None,
                   help="a json5 Zenoh configuration instead of the shipped one (services/*.json5)")
    p.add_argument("--log-level", default=default_level, choices=LOG_LEVELS, help="log messages from this level")
    if router:
        p.add_argument("--listen", default=None, help="endpoints to listen on, e.g. tcp/127.0.0.1:7447")
        p.add_argument("--run-id", default=None,
                       help="the run this router serves: a label on its command line (launch sets it), nothing more")
        return
    p.add_argument("--connect", default=None, help="router endpoints, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--run-id", required=True, help="the run's id (1 to 64 of A-Z a-z 0-9 _ -)")
    p.add_argument("--zenoh-mode", choices=ZENOH_MODES, default=None,
                   help="override the configuration's mode (peer: direct links; client: all via the router)")
    p.add_argument("--config-timeout-s", type=float, default=30.0,
                   help="how long to wait for the coordinator's configuration, s")
    p.add_argument("--key-file", default=None,
                   help="the run's secret (hex, a file only its owner may read); without it the environment's "
                        "ODFDIST_RUN_KEY, which launch sets; with a key every message is authenticated")


def add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="paper", help="built-in scenario name or a TOML file")
    add_system_option(p)
    p.add_argument("--check", default="every", metavar="every|N|off",
                   help="compare the contracted estimate with the centralized filter at every step (its whole "
                        "trajectory, run after the stepping on the logged measurements, or beside the run where "
                        "its covariance is needed as it goes: an IMU run, the dashboard), at every N-th step (the "
                        "centralized update from the contracted prior), or never; the report's check says which")
    add_design_option(p)
    p.add_argument("--duration-s", type=float, default=600.0, help="length of the run in data time, s")
    p.add_argument("--rate-hz", type=float, default=None,
                   help="measurement rate, Hz (default 10); with --gnss the filter's steps at most 1/rate apart on the "
                        "IMU's stamps (default 5, as align --gnss)")
    p.add_argument("--mode", choices=["fixed", "time-varying"], default=None,
                   help="fixed: the steady-state gains of eq. 3-15, solved by each subsystem at start-up; "
                        "time-varying: each subsystem's own Kalman covariance recursion (default: fixed; "
                        "time-varying with --imu)")
    p.add_argument("--decomposition", default="odf", help="the scenario's decomposition, by name")
    p.add_argument("--seed", type=int, default=1, help="seed of the truth simulation (>= 0)")
    p.add_argument("--ready-timeout-s", type=float, default=60.0, help="wait this long for every service, s")
    p.add_argument("--step-timeout-s", type=float, default=10.0, help="a step without progress this long fails, s")
    p.add_argument("--recover-timeout-s", type=float, default=30.0,
                   help="a lost service pauses the run this long, waiting for it to restart, s (0: fail at once)")
    p.add_argument("--dashboard", type=int, default=None, metavar="PORT",
                   help="serve the dashboard on this port (0: any free port); its address is printed")
    p.add_argument("--dashboard-host", default="127.0.0.1", help="dashboard address (0.0.0.0 in a container)")
    p.add_argument("--dashboard-hold-s", type=float, default=0.0,
                   help="keep the dashboard up this long after the run ends, s")
    p.add_argument("--latency-window", type=int, default=10_000,
                   help="the coordinator logs the latency percentiles of every this many steps (0: never)")
    p.add_argument("--bench-json", default=None,
                   help="benchmark results to show (default: out/bench/bench.json, else docs/bench/bench.json)")
    from .align import add_alignment_options, add_gnss_options, add_imu_options

    p.add_argument("--imu", default=None, metavar="IMU_PATH",
                   help="align this IMU log instead of simulating the scenario (as odfdist align does; the run's "
                        "length is the log's, --rate-hz the filter's rate, --duration-s is not used); or a live "
                        "stream, ros2:/TOPIC or zenoh:KEY (sensor_msgs/Imu), aligned as it arrives for --duration-s")
    p.add_argument("--publish-attitude", default=None, metavar="STREAM",
                   help="an IMU run: publish the attitude while aligning and at the end as sensor_msgs/Imu "
                        "(ros2:/TOPIC or zenoh:KEY; always as JSON on odf/<run>/attitude)")
    add_ros_options(p)
    add_imu_options(p)
    add_alignment_options(p, distributed=True)
    add_gnss_options(p)


def add_commands(sub) -> None:
    add_launch_command(sub)
    add_service_commands(sub)
    add_make_certs_command(sub)


def add_launch_command(sub) -> None:
    p = sub.add_parser("launch", formatter_class=Formatter, epilog=STATES_HELP,
                       help="the whole distributed run: router, source, subsystems, coordinator",
                       description="The distributed ODF on this machine: a Zenoh router, the measurement source, "
                                   "one process per subsystem filter and the coordinator, each its own OS process "
                                   "and Zenoh session.  Prints how closely the contracted distributed estimate "
                                   "matches the centralized filter on the same measurements, the per-step latency "
                                   "and the traffic.  With --imu IMU --gnss GNSS --grade G: the alignment in motion, "
                                   "its two ODF subsystems as processes (no source: the coordinator reads both logs), "
                                   "checked against the ODF in one process.  Logs go to a temporary folder, removed "
                                   "after a completed run (--log-dir keeps them).")
    add_run_options(p)
    p.add_argument("--subsystems", type=int, default=None,
                   help="K: use the scenario's decomposition with K subsystems (default: --decomposition)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--router", default=None, help="use a router already running at this endpoint")
    p.add_argument("--service-zenoh-config", default=None,
                   help="Zenoh configuration file for every service; {service} in the path picks each one's "
                        "own (make-certs writes DIR/service-{service}.json5)")
    p.add_argument("--run-id", default=None, help="the run's id (default: a random one)")
    p.add_argument("--zenoh-mode", choices=ZENOH_MODES, default=None,
                   help="services as Zenoh peers (direct links) or clients of the router (default: peers)")
    p.add_argument("--log-dir", default=None, help="keep the services' logs, spec.json and report.json here")
    p.add_argument("--log-level", default="WARNING", choices=LOG_LEVELS, help="the services' log level")
    p.add_argument("--timeout-s", type=float, default=900.0, help="give up after this long, s")
    p.add_argument("--speed", type=float, default=0.0,
                   help="source pace in times real time (1 = the measurement rate; 0: as fast as the filters go)")
    p.add_argument("--window", type=int, default=8,
                   help="unpaced: measurements in flight ahead of the last completed step (1: lock-step, as the "
                        "per-step latency is measured)")
    p.add_argument("--stream-timeout-s", type=float, default=5.0,
                   help="--imu STREAM: a stream silent this long has stopped (the run fails, naming what arrived)")
    p.add_argument("--restart", action="store_true",
                   help="restart a crashed service; it resumes from the coordinator's checkpoint")
    p.add_argument("--max-restarts", type=int, default=5, help="restarts per service with --restart")
    p.set_defaults(func=cmd_launch)


def add_service_commands(sub) -> None:
    """The services launch starts, each a command of its own (for a deployment across hosts)."""
    p = sub.add_parser("router", formatter_class=Formatter, help="a Zenoh router (a Python session in router mode)",
                       description="A Zenoh router for the run's services (zenohd -c services/router.json5 does "
                                   "the same).")
    add_service_options(p, router=True)
    p.set_defaults(func=cmd_router)

    p = sub.add_parser("source", formatter_class=Formatter, help="publishes the measurements step by step",
                       description="Publishes z_k when the coordinator acknowledges step k - 1: from the seeded "
                                   "truth simulation of the run's system, or from a recorded file.")
    add_service_options(p)
    p.add_argument("--from-file", default=None, help="recorded measurements: an .npz holding z (steps, m)")
    p.add_argument("--speed", type=float, default=0.0,
                   help="pace: times real time (1 = the measurement rate; 0: as fast as the filters go)")
    p.add_argument("--window", type=int, default=8,
                   help="unpaced: measurements published ahead of the last acknowledged step (1: lock-step)")
    p.add_argument("--live", default=None, metavar="STREAM",
                   help="record and mechanize a live IMU stream: ros2:/TOPIC or zenoh:KEY (sensor_msgs/Imu, CDR)")
    p.add_argument("--spool", default=None, help="with --live: write the stream's samples to this csv log")
    add_ros_options(p)
    p.add_argument("--axes", choices=["frd", "flu", "rfu"], default=None,
                   help="with --live: the messages' body axes (default: flu, frd where the frame_id ends in _ned)")
    p.add_argument("--stream-timeout-s", type=float, default=5.0,
                   help="with --live: a stream silent this long has stopped")
    p.set_defaults(func=cmd_source)

    p = sub.add_parser("subsystem", formatter_class=Formatter, help="one overlapped subsystem filter",
                       description="One subsystem filter of the run's decomposition: its own gain (fixed mode) or "
                                   "covariance recursion (time-varying mode), exchanging compensation and "
                                   "correction terms with the other subsystems every step.")
    add_service_options(p)
    p.add_argument("--index", type=int, required=True, help="the subsystem, 1 .. K")
    p.add_argument("--gains-only", action="store_true",
                   help="join no run: solve the gain requests of odfdist bench (the same solve as a run's gain phase)")
    p.add_argument("--tuning", choices=["on", "off"], default="off",
                   help="large temporaries on the C heap, SCHED_BATCH for the solving thread (runtime/services/tuning.py)")
    p.add_argument("--cpu", type=int, default=None, help="run on this CPU only (Linux affinity)")
    p.add_argument("--motion", action="store_true",
                   help="a subsystem of a moving-base run (launch --imu IMU --gnss GNSS): answer its GNSS epochs")
    p.set_defaults(func=cmd_subsystem)

    p = sub.add_parser("coordinator", formatter_class=Formatter,
                       help="configuration, contraction, centralized comparison, report",
                       description="Serves the run configuration, contracts the subsystems' estimates, runs the "
                                   "centralized filter beside them and writes the report.  The run's options come "
                                   "from --spec (as launch writes it) or from the options below.")
    add_service_options(p)
    add_run_options(p)
    p.add_argument("--spec", default=None, help="a run specification (JSON, as launch writes it)")
    p.add_argument("--report", default=None, help="write the JSON report here (default: stdout)")
    p.add_argument("--state-dir", default=None,
                   help="keep this coordinator's state here every step; a restarted coordinator resumes from it")
    p.set_defaults(func=lambda args, parser=p: cmd_coordinator(args, parser))


def add_make_certs_command(sub) -> None:
    p = sub.add_parser("make-certs", formatter_class=Formatter,
                       help="a test CA, router certificate, credentials and TLS/ACL Zenoh configurations",
                       description="A private CA, the router's certificate, random passwords, and Zenoh "
                                   "configurations for a router with TLS, authentication and an access-control "
                                   "list for one run, and for its services (clients of that router).")
    p.add_argument("out", help="folder to write into (created; must be empty unless --force)")
    p.add_argument("--run-id", required=True, help="the one run the access-control list allows")
    p.add_argument("--host", action="append", help="router host name or address (repeat; default localhost, 127.0.0.1)")
    p.add_argument("--listen", default="tls/localhost:7447", help="the router's TLS endpoint")
    p.add_argument("--connect", default="tls/localhost:7447", help="the endpoint the services connect to")
    p.add_argument("--force", action="store_true", help="write into a folder that is not empty")
    p.add_argument("--subsystems", type=int, default=2, help="K: credentials for subsystem-1 .. subsystem-K")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_make_certs)
