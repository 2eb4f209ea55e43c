"""``align IMU_LOG --gnss GNSS_LOG``: alignment in motion aided by GNSS (imu.aided), and ``imu-sim
--drive``: a driven IMU log with its GNSS log beside it."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from .common import UsageError, emit, numbers


def cmd_align_gnss(args) -> int:
    from ..imu.aided import FILTERS, KNOWN_DEG, AidedOptions, align_in_motion
    from ..imu.aidedreport import aided_fields, beside_fields, log_fields
    from ..imu.gradesource import load_grade
    from ..imu.log import LogSource

    t0 = time.perf_counter()
    if args.grade is None:
        raise UsageError("--grade: give the sensor's grade with --gnss (its bias and noise figures are the "
                         "filter's model): navigation, tactical, mems, consumer or a TOML file")
    for option in ("lat_deg", "lon_deg", "height_m", "heading_deg"):
        if getattr(args, option, None) is not None:
            raise UsageError(f"--{option.replace('_', '-')}: with --gnss the place and heading come from the GNSS "
                             "and the motion; leave it out")
    if args.filter not in FILTERS:
        raise UsageError(f"--filter {args.filter}: in motion the filter is one of {', '.join(FILTERS)}")
    log = LogSource(args.imu_path, args.format, args.sensor_type, args.axes, args.topic, args.start_s, args.end_s).read()
    gnss = gnss_source(args).read(log.epoch_ns)
    options = AidedOptions(load_grade(args.grade), args.rate_hz, numbers(args.lever_arm_m, 3, "--lever-arm-m"),
                           args.gnss_latency_s, args.filter)
    result = align_in_motion(log, gnss, options)
    payload = aided_fields(result, options)
    if args.filter != "kalman":   # the optimal filter on the same logs, the reference the ODF is judged by
        optimal = replace(options, filter="kalman")
        payload["kalman"] = beside_fields(align_in_motion(log, gnss, optimal), optimal)
    payload.update(log_fields(log, gnss, result, payload))
    if args.out:
        payload["files"] = write_history(args.out, result, gnss)
    payload["wall_s"] = time.perf_counter() - t0
    emit(args, payload, aided_text(payload, KNOWN_DEG))
    return 0


def gnss_sigmas(args) -> tuple[float | None, float | None]:
    """--gnss-sigma POS,VEL: the receiver's 1 sigma where its log carries none (None, None: not given)."""
    return tuple(numbers(args.gnss_sigma, 2, "--gnss-sigma")) if args.gnss_sigma else (None, None)


def gnss_source(args):
    """--gnss and its options as an imu.gnssbag.GnssSource."""
    from ..imu.gnssbag import GnssSource

    sigma = gnss_sigmas(args)
    topics = args.gnss_topics.split(",") if args.gnss_topics else [None, None]
    if len(topics) != 2:
        raise UsageError(f"--gnss-topics: {args.gnss_topics!r} is not FIX,VELOCITY")
    return GnssSource(args.gnss, *(t or None for t in topics), *sigma)


def aided_text(p: dict, known_deg: float) -> str:
    s = p["sigma_deg"]
    label = {"odf": "ODF", "kalman": "Kalman filter"}[p["filter"]]
    lines = [f"in-motion alignment, GNSS-aided ({p['gnss']['fixes_used']} fixes), grade {p['grade']}, {label} "
             "(1 sigma: the actual error covariance of its gain):",
             f"  roll    {p['roll_deg']:9.4f} deg  +- {s['roll']:.4f}",
             f"  pitch   {p['pitch_deg']:9.4f} deg  +- {s['pitch']:.4f}",
             f"  heading {p['heading_deg']:9.4f} deg  +- {s['heading']:.4f}",
             f"  heading claimed from t = {p['heading_claimed_from_s']:.1f} s (the vehicle's first velocity change); "
             + (f"known to {known_deg:g} deg at t = {p['heading_known_1deg_s']:.1f} s"
                if p["heading_known_1deg_s"] is not None else f"never known to {known_deg:g} deg"),
             "  position {lat_deg:.7f} deg, {lon_deg:.7f} deg, {height_m:.2f} m".format(**p["position"]),
             "  gyro bias " + ", ".join(f"{b:.3f}" for b in p["gyro_bias_deg_h"]) + " deg/h (body FRD)",
             "  accel bias " + ", ".join(f"{b:.0f}" for b in p["accel_bias_ug"]) + " ug (body FRD)"]
    if "kalman" in p:
        k, ks = p["kalman"], p["kalman"]["sigma_deg"]
        lines.append(f"  Kalman filter (same logs): roll {k['roll_deg']:.4f} +- {ks['roll']:.4f}, pitch {k['pitch_deg']:.4f} "
                     f"+- {ks['pitch']:.4f}, heading {k['heading_deg']:.4f} +- {ks['heading']:.4f} deg")
    if "truth_error_deg" in p:
        e = p["truth_error_deg"]
        lines.append(f"  error against truth: roll {e['roll']:.4f}, pitch {e['pitch']:.4f}, heading {e['heading']:.4f} deg")
    return "\n".join(lines)


def write_history(out: str, result, gnss) -> list[str]:
    """In folder ``out``: the attitude and its 1 sigma at every filter step (history.csv) and their
    figure (history.png: each angle's 3 sigma against time, log scale, with the GNSS speed beside
    it and the moments heading was claimed and known to KNOWN_DEG marked)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..imu.aided import KNOWN_DEG
    from .common import output_dir

    folder = output_dir(out)
    path = folder / "history.csv"
    np.savetxt(path, np.column_stack([result.time_s, result.euler_deg, result.sigma_deg]), delimiter=",",
               header="time (s),roll (deg),pitch (deg),heading (deg),sigma_roll (deg),sigma_pitch (deg),"
                      "sigma_heading (deg)", comments="", fmt="%.9g")
    fig, ax = plt.subplots(figsize=(10, 4.5))
    for i, name in enumerate(("roll", "pitch", "heading")):
        ax.semilogy(result.time_s, 3.0 * result.sigma_deg[:, i], lw=1.2, label=f"{name}: 3 sigma")
    ax.axvline(result.coarse.end_s, color="k", ls="--", lw=0.8, label="heading claimed (coarse, in motion)")
    if result.heading_known_s is not None:
        ax.axvline(result.heading_known_s, color="k", ls=":", lw=0.8, label=f"heading 1 sigma < {KNOWN_DEG:g} deg")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("attitude 3 sigma (deg), the actual covariance")
    ax.grid(alpha=0.3, which="both")
    speed = ax.twinx()
    speed.plot(gnss.time_s, np.hypot(gnss.vel_ned_m_s[:, 0], gnss.vel_ned_m_s[:, 1]), color="0.6", lw=0.8)
    speed.set_ylabel("GNSS horizontal speed (m/s): the motion", color="0.4")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(f"in-motion alignment ({result.filter_name}): attitude 3 sigma and the motion", fontsize=9)
    fig.tight_layout()
    figure = folder / "history.png"
    fig.savefig(figure, dpi=110)
    plt.close(fig)
    return [str(path), str(figure)]


def simulated_drive(args):
    """imu-sim --drive's options as (an imu.drive.SimulatedDrive: its IMU, GNSS and truth; the grade)."""
    from ..imu.drive import drive_truth, profile, simulate_drive
    from ..imu.gradesource import load_grade

    if args.out is None and args.publish is None:
        raise UsageError("imu-sim --drive: give the IMU csv to write (OUT), or --publish STREAM")
    if args.format not in ("csv", "rosbag"):
        raise UsageError(f"--format {args.format}: imu-sim --drive writes csv (and OUT.gnss.csv) or rosbag (one bag)")
    pos, vel = numbers(args.gnss_sigma, 2, "--gnss-sigma")
    truth = drive_truth(profile(args.drive), args.rate_hz, args.lat_deg, args.lon_deg, args.height_m, args.heading_deg)
    grade = load_grade(args.grade)
    return simulate_drive(truth, grade, args.seed, args.gnss_rate_hz, pos, vel), grade


def cmd_imu_sim_drive(args, drive, grade) -> int:
    """imu-sim --drive OUT: write the drive's IMU log and its GNSS log beside it."""
    from ..imu.drive import write_drive

    truth = drive.truth
    imu_path, gnss_path = write_drive(drive, args.out, grade, args.seed, args.drive, args.format)
    end = truth.euler_deg[-1]
    payload = {"path": str(imu_path), "gnss_path": str(gnss_path), "profile": args.drive, "samples": len(truth.time_s),
               "duration_s": float(truth.time_s[-1]), "rate_hz": args.rate_hz, "gnss_rate_hz": args.gnss_rate_hz,
               "grade": grade.name, "seed": args.seed}
    where = (f"{imu_path}: /imu/data, and the GNSS at {args.gnss_rate_hz:g} Hz on /fix and /fix_velocity"
             if args.format == "rosbag" else f"{imu_path} and {gnss_path} (GNSS, {args.gnss_rate_hz:g} Hz)")
    emit(args, payload, f"wrote {where}: {len(truth.time_s)} IMU samples, {truth.time_s[-1]:.0f} s of a {args.drive} "
                        f"drive, grade {grade.name}; truth at the end: roll "
                        f"{end[0]:.4f}, pitch {end[1]:.4f}, heading {end[2]:.4f} deg")
    return 0
