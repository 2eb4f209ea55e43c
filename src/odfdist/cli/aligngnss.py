"""``align IMU_LOG --gnss GNSS_LOG``: alignment in motion aided by GNSS (imu.motion), and ``imu-sim
--drive``: a driven IMU log with its GNSS log beside it."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from .common import UsageError, emit, numbers, warn

STATIC_ONLY = ("lat_deg", "lon_deg", "height_m", "heading_deg")
#: the static alignment's options (dest, default): in motion they have no meaning, so a value given is
#: refused (by align here, by launch in cli.distributed)
AT_REST_ONLY = (("coarse_s", 60.0), ("coarse", "auto"), ("zupt_sigma_m_s", None), ("model_window", "log"),
                ("noise", "log"), ("gain", "time-varying"), ("loop", "feed-forward"), ("heading_sigma_deg", 5.0))


def require_grade(args) -> None:
    """--grade given: in motion its bias and noise figures are the filter's model (UsageError else)."""
    if args.grade is None:
        raise UsageError("--grade: give the sensor's grade with --gnss (its bias and noise figures are the "
                         "filter's model): navigation, tactical, mems, consumer or a TOML file")


def motion_options(args):
    """--grade and the GNSS options as an imu.motion.options.AidedOptions."""
    from ..imu.gradesource import load_grade
    from ..imu.motion.options import LATENCY_SIGMA_S, AidedOptions

    lever = numbers(args.lever_arm_m, 3, "--lever-arm-m") if args.lever_arm_m is not None else None
    return AidedOptions(load_grade(args.grade), args.rate_hz if args.rate_hz is not None else 5.0, lever,
                        args.gnss_latency_s, args.filter or "kalman", args.lever_arm_sigma_m,
                        args.gnss_latency_sigma_s if args.gnss_latency_sigma_s is not None else LATENCY_SIGMA_S)


def cmd_align_gnss(args) -> int:
    from ..imu.log import LogSource
    from ..imu.motion.driver import align_beside
    from ..imu.motion.options import FILTERS
    from ..imu.motion.report import aided_fields, beside_fields, disagreement, log_fields

    t0 = time.perf_counter()
    require_grade(args)
    for option in STATIC_ONLY:
        if getattr(args, option, None) is not None:
            raise UsageError(f"--{option.replace('_', '-')}: with --gnss the place and heading come from the GNSS "
                             "and the motion; leave it out")
    for option, default in AT_REST_ONLY:
        if getattr(args, option, default) != default:
            raise UsageError(f"--{option.replace('_', '-')} {getattr(args, option)}: an option of the alignment at rest; "
                             "in motion the coarse window, the noise and the gain come from the GNSS and the grade: "
                             "leave it out")
    if args.filter is not None and args.filter not in FILTERS:
        raise UsageError(f"--filter {args.filter}: in motion the filter is one of {', '.join(FILTERS)}")
    log = LogSource(args.imu_path, args.format, args.sensor_type, args.axes, args.topic, args.start_s,
                    args.end_s).read(even=False)
    gnss = _within(gnss_source(args).read(log.epoch_ns), log, args)
    options = motion_options(args)
    beside = "kalman" if options.filter == "odf" else "odf"
    try:
        result, other = align_beside(log, gnss, options, beside, args.passes)
    except np.linalg.LinAlgError:
        raise UsageError("--grade, --lever-arm-m: the filter's covariance became singular: a grade's figures or a "
                         "lever arm far beyond any vehicle's (a unit error?)") from None
    payload = {**aided_fields(result, options), "passes": args.passes}
    warnings = list(result.warnings)
    if other is not None:   # the ODF beside the Kalman filter: its decomposition's cost; or the reverse
        payload[beside] = beside_fields(other, replace(options, filter=beside))
        odf, kalman = (payload, payload["kalman"]) if beside == "kalman" else (payload["odf"], payload)
        split = disagreement(odf, kalman, "ODF")
        if split is not None:
            warnings.append(split)
    payload["warnings"] = [w.to_dict() for w in warnings]
    payload.update(log_fields(log, gnss, result, payload))
    if args.out:
        payload["files"] = write_history(args.out, result, gnss)
    payload["wall_s"] = time.perf_counter() - t0
    warn(payload["warnings"])
    emit(args, payload, aided_text(payload))
    return 0


def _within(gnss, log, args):
    """The GNSS cut to the IMU's span where --start-s or --end-s cut the IMU (with the latency's reach
    either side): the rest of a receiver's log is not the drive aligned."""
    from ..imu.motion.options import MAX_LATENCY_S

    if args.start_s is None and args.end_s is None:
        return gnss
    keep = (gnss.time_s >= log.time_s[0] - MAX_LATENCY_S) & (gnss.time_s <= log.time_s[-1] + MAX_LATENCY_S)
    if keep.sum() < 2:
        raise UsageError(f"--start-s, --end-s: the IMU's {log.time_s[0]:.6g} to {log.time_s[-1]:.6g} s keep "
                         f"{int(keep.sum())} of the {gnss.fixes} GNSS fixes: no drive to align on")
    return type(gnss).from_table(gnss.source, gnss.table()[keep], gnss.sigma_source)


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
    return GnssSource(args.gnss, *(t or None for t in topics), *sigma, args.gnss_clock_offset_s)


def _known_line(p: dict) -> str:
    known = p["heading_known_1deg_s"]
    below = p["known_below_deg"]
    if known is not None:
        return f"known to {below:g} deg from t = {known:.1f} s (its sigma below it, one hypothesis, the innovations consistent)"
    if p["heading_claims"]:
        last = p["heading_claims"][-1]
        return f"not known to {below:g} deg at the end (claimed from {last['from_s']:.1f} s, withdrawn at {last['withdrawn_s']:.1f} s)"
    return f"never known to {below:g} deg"


def aided_text(p: dict) -> str:
    s = p["sigma_deg"]
    label = {"odf": "ODF", "kalman": "Kalman filter"}[p["filter"]]
    c = p["consistency"]
    imu, gnss = p["imu"], p["gnss"]
    hyp = p["heading_hypotheses"]
    lines = [f"in-motion alignment, GNSS-aided ({gnss['fixes_used']} fixes), grade {p['grade']}, {label} "
             "(1 sigma: the actual error covariance of its gain):",
             f"  roll    {p['roll_deg']:9.4f} deg  +- {s['roll']:.4f}",
             f"  pitch   {p['pitch_deg']:9.4f} deg  +- {s['pitch']:.4f}",
             f"  heading {p['heading_deg']:9.4f} deg  +- {s['heading']:.4f}"
             + (f"  (not known: {hyp['at_end']} hypotheses alive, the sigma that of their sum)" if hyp["at_end"] > 1 else ""),
             f"  heading: from t = {p['heading_estimated_from_s']:.1f} s (the vehicle's first change of velocity; "
             f"{hyp['at_start']} hypothesis(es) then, {hyp['at_end']} at the end); {_known_line(p)}",
             f"  consistency: mean NIS {c['mean_nis_position']:.2f} (position), {c['mean_nis_velocity']:.2f} (velocity) "
             "over their degrees of freedom; " + ("consistent throughout" if c["consistent"] else
                                                  f"{len(c['inconsistent_spans'])} inconsistent span(s)"),
             f"  IMU {imu['samples']} samples at {imu['rate_hz']:.6g} Hz on its own stamps (intervals "
             f"{1e3 * imu['interval_s'][0]:.3g} to {1e3 * imu['interval_s'][1]:.3g} ms), t = {imu['span_s'][0]:.6g} to "
             f"{imu['span_s'][1]:.6g} s; GNSS {gnss['fixes']} fixes, t = {gnss['span_s'][0]:.6g} to {gnss['span_s'][1]:.6g} s"
             + (f", the motion matches at {gnss['clock_match']['lag_s']:+.2f} s" if "clock_match" in gnss else ""),
             f"  filter steps at most {1 / p['filter_rate_hz']:.3g} s apart on the IMU's stamps, each fix at its epoch"
             + ("; the model taken at a first pass's sensor errors (the times above are of the second pass)"
                if p.get("passes") == 2 else "; the model at the running estimates (one pass, as a live run)"),
             "  position {lat_deg:.7f} deg, {lon_deg:.7f} deg, {height_m:.2f} m".format(**p["position"]),
             "  gyro bias " + ", ".join(f"{b:.3f}" for b in p["gyro_bias_deg_h"]) + " deg/h, accel bias "
             + ", ".join(f"{b:.0f}" for b in p["accel_bias_ug"]) + " ug (body FRD)",
             f"  GNSS latency {p['gnss_latency_estimated_s']:+.3f} +- {p['gnss_latency_sigma_s']:.3f} s (estimated)"]
    for key, name in (("kalman", "Kalman filter"), ("odf", "ODF")):
        if key in p:
            k, ks = p[key], p[key]["sigma_deg"]
            lines.append(f"  {name} (same logs): roll {k['roll_deg']:.4f} +- {ks['roll']:.4f}, pitch {k['pitch_deg']:.4f} "
                         f"+- {ks['pitch']:.4f}, heading {k['heading_deg']:.4f} +- {ks['heading']:.4f} deg")
    if "truth_error_deg" in p:
        e = p["truth_error_deg"]
        lines.append(f"  error against truth: roll {e['roll']:.4f}, pitch {e['pitch']:.4f}, heading {e['heading']:.4f} deg")
    if p["warnings"]:
        lines.append(f"  {len(p['warnings'])} warning(s) (above): the answer is to be read with them")
    return "\n".join(lines)


def write_history(out: str, result, gnss) -> list[str]:
    """In folder ``out``: the attitude and its 1 sigma at every filter step (history.csv), each fix's
    innovations and NIS (innovations.csv), and their figure (history.png: each angle's 3 sigma
    against time, log scale, with the GNSS speed beside it and the moments heading was claimed and
    withdrawn marked; the windowed NIS against its bound)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..imu.motion.consistency import KNOWN_DEG
    from .common import output_dir

    folder = output_dir(out)
    path = folder / "history.csv"
    np.savetxt(path, np.column_stack([result.time_s, result.euler_deg, result.sigma_deg, result.components]),
               delimiter=",", header="time (s),roll (deg),pitch (deg),heading (deg),sigma_roll (deg),sigma_pitch (deg),"
                                     "sigma_heading (deg),hypotheses", comments="", fmt="%.9g")
    v = result.verdict
    fixes = result.fix_records
    innovations = folder / "innovations.csv"
    table = np.array([[f.time_s, *f.innovation, *f.sigma, f.nis_position, f.nis_velocity] for f in fixes]) \
        if fixes else np.empty((0, 15))
    windows = np.column_stack([v.position_ratio, v.velocity_ratio, v.bound]) if len(v.time_s) else np.empty((0, 3))
    np.savetxt(innovations, np.column_stack([table, windows]) if len(table) else table, delimiter=",",
               header="time (s),z_pn (m),z_pe (m),z_pd (m),z_vn (m/s),z_ve (m/s),z_vd (m/s),sigma_pn (m),sigma_pe (m),"
                      "sigma_pd (m),sigma_vn (m/s),sigma_ve (m/s),sigma_vd (m/s),nis_position,nis_velocity,"
                      "window_nis_position,window_nis_velocity,window_bound", comments="", fmt="%.9g")
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(10, 7), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    for i, name in enumerate(("roll", "pitch", "heading")):
        ax.semilogy(result.time_s, 3.0 * result.sigma_deg[:, i], lw=1.2, label=f"{name}: 3 sigma")
    ax.axvline(result.coarse.end_s, color="k", ls="--", lw=0.8, label="heading from (coarse, in motion)")
    for a, b in v.claims:
        ax.axvspan(a, b if b is not None else result.time_s[-1], color="g", alpha=0.08)
    ax.axhline(3.0 * KNOWN_DEG, color="g", ls=":", lw=0.8, label=f"heading known: 1 sigma < {KNOWN_DEG:g} deg (shaded)")
    ax.set_ylabel("attitude 3 sigma (deg), the actual covariance")
    ax.grid(alpha=0.3, which="both")
    speed = ax.twinx()
    speed.plot(gnss.time_s, np.hypot(gnss.vel_ned_m_s[:, 0], gnss.vel_ned_m_s[:, 1]), color="0.6", lw=0.8)
    speed.set_ylabel("GNSS horizontal speed (m/s)", color="0.4")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(f"in-motion alignment ({result.filter_name}): attitude 3 sigma, the motion, the consistency", fontsize=9)
    if len(v.time_s):
        ax2.semilogy(v.time_s, v.position_ratio, lw=0.9, label="position: windowed NIS / dof")
        ax2.semilogy(v.time_s, v.velocity_ratio, lw=0.9, label="velocity: windowed NIS / dof")
        ax2.semilogy(v.time_s, v.bound, "k--", lw=0.8, label="bound (consistent below)")
    ax2.set_xlabel("time (s)")
    ax2.grid(alpha=0.3, which="both")
    ax2.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    figure = folder / "history.png"
    fig.savefig(figure, dpi=110)
    plt.close(fig)
    return [str(path), str(innovations), str(figure)]


#: imu-sim's options a drive does not take, with their defaults (a drive's length, attitude and motion are its profile's)
NOT_IN_A_DRIVE = (("duration_s", 600.0), ("roll_deg", 1.0), ("pitch_deg", -2.0), ("sway_deg", "0,0,0"),
                  ("sway_period_s", "3,4,6"), ("vibration_m_s2", 0.0), ("vibration_band_hz", "8,30"),
                  ("from_log", None), ("sensor_type", None))


def receiver_of(args):
    """imu-sim --drive's receiver options as an imu.drive.Receiver."""
    from ..imu.drive import Receiver

    outages = []
    for text in (args.gnss_outage or "").split(";"):
        if text.strip():
            outages.append(tuple(numbers(text, 2, "--gnss-outage")))
    return Receiver(tuple(numbers(args.lever_arm_m, 3, "--lever-arm-m")), args.gnss_latency_s,
                    args.gnss_clock_offset_s, tuple(outages), args.gnss_noise_tau_s)


def simulated_drive(args):
    """imu-sim --drive's options as (an imu.drive.SimulatedDrive: its IMU, GNSS and truth; the grade;
    its receiver)."""
    from ..imu.drive import drive_truth, profile, simulate_drive
    from ..imu.gradesource import load_grade

    if args.out is None and args.publish is None:
        raise UsageError("imu-sim --drive: give the IMU csv to write (OUT), or --publish STREAM")
    if args.format not in ("csv", "rosbag"):
        raise UsageError(f"--format {args.format}: imu-sim --drive writes csv (and OUT.gnss.csv) or rosbag (one bag)")
    given = [f"--{dest.replace('_', '-') if dest != 'from_log' else 'from'} {getattr(args, dest)}"
             for dest, default in NOT_IN_A_DRIVE if getattr(args, dest) != default]
    if given:
        raise UsageError(f"{', '.join(given)}: not for --drive: a drive's length, attitude and motion are its "
                         "profile's (it starts level at --heading-deg), its readings rates")
    if args.axes not in (None, "frd") and args.format != "csv":
        raise UsageError(f"--axes {args.axes}: a drive's bag is written in ROS's FLU (its frame_id says so); --axes is "
                         "for the csv")
    pos, vel = numbers(args.gnss_sigma, 2, "--gnss-sigma")
    truth = drive_truth(profile(args.drive), args.rate_hz, args.lat_deg, args.lon_deg, args.height_m, args.heading_deg)
    grade = load_grade(args.grade)
    receiver = receiver_of(args)
    return simulate_drive(truth, grade, args.seed, args.gnss_rate_hz, pos, vel, receiver), grade, receiver


def cmd_imu_sim_drive(args, drive, grade, receiver) -> int:
    """imu-sim --drive OUT: write the drive's IMU log and its GNSS log beside it."""
    from ..imu.drive import write_drive

    truth = drive.truth
    imu_path, gnss_path = write_drive(drive, args.out, grade, args.seed, args.drive, args.format, args.axes or "frd",
                                      receiver)
    end = truth.euler_deg[-1]
    payload = {"path": str(imu_path), "gnss_path": str(gnss_path), "profile": args.drive, "samples": len(truth.time_s),
               "duration_s": float(truth.time_s[-1]), "rate_hz": args.rate_hz, "gnss_rate_hz": args.gnss_rate_hz,
               "gnss_fixes": drive.gnss.fixes, "grade": grade.name, "seed": args.seed}
    where = (f"{imu_path}: /imu/data, and the GNSS at {args.gnss_rate_hz:g} Hz on /fix and /fix_velocity"
             if args.format == "rosbag" else f"{imu_path} and {gnss_path} (GNSS, {args.gnss_rate_hz:g} Hz)")
    emit(args, payload, f"wrote {where}: {len(truth.time_s)} IMU samples, {truth.time_s[-1]:.0f} s of a {args.drive} "
                        f"drive, grade {grade.name}; truth at the end: roll "
                        f"{end[0]:.4f}, pitch {end[1]:.4f}, heading {end[2]:.4f} deg")
    return 0
