"""``align``: a real IMU log in, attitude and biases out; the log and alignment options that
``noise``, ``imu-sim`` and ``launch --imu`` share."""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from ..imu.log import AXES, FORMATS, SENSOR_TYPES
from .common import Formatter, UsageError, emit, output_dir, progress_bar, warn
from .flags import as_flags

CONVENTIONS = """conventions: body axes forward-right-down, navigation frame north-east-down; roll, pitch,
heading are ZYX Euler angles of the body against NED, heading clockwise from north in [0, 360).
Formats (--format auto tells them apart):
  csv           header with time, gyro_x, gyro_y, gyro_z, accel_x, accel_y, accel_z (python-ins
                names), body FRD; rates (rad/s, m/s^2) or increments over the preceding interval
                (rad, m/s) by --sensor-type; units in the header as 'gyro_x (deg/s)' are honoured
                (gyro: rad/s, deg/s, deg/h or rad, deg; accel: m/s^2, g, mg or m/s)
  gnss-ins-sim  the simulator's output folder: time.csv, gyro-0.csv (deg/s), accel-0.csv (m/s^2), rates,
                with ref_att_euler.csv and ref_pos.csv read as truth
  psins         the PSINS array [wm_x wm_y wm_z vm_x vm_y vm_z t]: increments (rad, m/s), body
                right-front-up, navigation frame east-north-up; whitespace text, .npy or .mat
  rosbag        a ROS 1 .bag, a rosbag2 folder, .mcap or .db3 (pip install 'odfdist[ros]'): one
                sensor_msgs/msg/Imu topic (--topic), rates, body forward-left-up (REP-103) turned to
                FRD, or FRD where the frame_id ends in _ned (REP-145); time from the header stamps
A csv log in other body axes says so with --axes (flu: forward-left-up, ROS REP-103; rfu:
right-front-up). A file FILE.truth.json beside a csv or PSINS log (odfdist imu-sim writes one)
is read as truth. Warnings (the log's physics against what was given) go to stderr and to the
JSON's "warnings"."""


def arcmin(deg: float) -> str:
    return f"{deg * 60:.2f}'"


def latitude_arg(text: str) -> float | str:
    """--lat-deg: degrees, or ``auto`` (from the gyros)."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is neither a number of degrees nor auto") from None


def place_from(args, log) -> tuple[float | str, float, float, str]:
    """The place: the options, else the log's own truth (gnss-ins-sim's ref_pos, a truth file);
    the latitude may be ``auto``."""
    given = [args.lat_deg, args.lon_deg, args.height_m]
    known = [log.truth.lat_deg, log.truth.lon_deg, log.truth.height_m]
    if all(v is not None for v in given):
        return (*given, "given")
    filled = [g if g is not None else k for g, k in zip(given, known)]
    missing = [name for name, v in zip(("--lat-deg", "--lon-deg", "--height-m"), filled) if v is None]
    if missing:
        raise UsageError(f"{', '.join(missing)}: the place of the alignment is needed (the log does not carry it)")
    return (*filled, "from the log's truth")


def result_json(prep, run, name: str, gain: str) -> dict:
    from ..imu.align import estimate_fields, truth_error_fields

    fields = {"filter": name, "gain": gain, **estimate_fields(prep, run.x[-1], run.P[-1], prep.steps, run.mechanization),
              "filter_wall_s": run.wall_s}
    error = truth_error_fields(prep, fields)
    return fields if error is None else {**fields, "truth_error_deg": error}


FILTER_LABEL = {"odf": "ODF", "kalman": "Kalman filter", "ordinary": "ordinary decomposed", "federated": "federated"}


def log_source(args, path: str | None = None):
    """Where the options say the log is and how to read it (imu.log.LogSource)."""
    from ..imu.log import LogSource

    return LogSource(args.imu_path if path is None else path, args.format, args.sensor_type, args.axes, args.topic,
                     getattr(args, "start_s", None), getattr(args, "end_s", None))


def read_args_log(args):
    """The log the options name, read, its axes turned to FRD, cropped to --start-s .. --end-s."""
    return log_source(args).read()


def alignment_options(args, lat: float | str, lon: float, height: float, **fixed):
    """The alignment's options from the command line (align's and launch --imu's: one builder);
    ``lat`` may be ``auto``; ``fixed``: options a command sets itself (launch: the model window)."""
    from ..imu.align import AlignmentOptions
    from ..imu.gradesource import load_grade

    given = {"loop": getattr(args, "loop", None), "heading_deg": getattr(args, "heading_deg", None),
             "heading_sigma_deg": getattr(args, "heading_sigma_deg", None),
             "model_window": getattr(args, "model_window", None)}
    return AlignmentOptions(
        lat_deg=None if lat == "auto" else lat, lon_deg=lon, height_m=height,
        grade=load_grade(args.grade) if args.grade is not None else None,
        rate_hz=args.rate_hz if args.rate_hz is not None else 10.0,
        coarse_s=args.coarse_s, zupt_sigma_m_s=args.zupt_sigma_m_s, noise=args.noise, coarse=args.coarse,
        **{**{k: v for k, v in given.items() if v is not None}, **fixed})


def cmd_align(args) -> int:
    from ..imu.align import context_fields, inspect_still, nis_summary, prepare_alignment, run_filter, summarize
    from ..imu.physics import LogWarning

    if args.gnss is not None:
        from .aligngnss import cmd_align_gnss

        return cmd_align_gnss(args)
    args.filter = args.filter or "odf"
    t0 = time.perf_counter()
    log = read_args_log(args)
    lat, lon, height, place_note = place_from(args, log)
    options = alignment_options(args, lat, lon, height)
    # a log that moves: its still span, unless the user cut it (imu.inspect.inspect_still)
    log, still, inspection = inspect_still(log, options, args.start_s is None and args.end_s is None)
    if inspection.level_only:
        return level_only(args, log, options, inspection, place_note, t0, still)
    if args.heading_deg is not None:
        raise UsageError(f"--heading-deg {args.heading_deg:g}: this sensor gyrocompasses; the heading is measured, "
                         "not given (--heading-deg is for a sensor that can only level)")
    prep = prepare_alignment(log, options, inspection, still=still)
    every = max(1, prep.steps // 2000)
    names = [args.filter] + (["kalman"] if args.filter != "kalman" else [])
    gains = {args.filter: args.gain, "kalman": args.gain if args.filter == "kalman" else "time-varying"}
    histories, fields, runs = {}, {}, {}
    for name in names:
        bar = progress_bar(f"{name} filter") if prep.steps >= 5000 else None
        run = run_filter(prep, name, gains[name], progress=bar)
        runs[name] = run
        fields[name] = result_json(prep, run, name, gains[name])
        if args.out:   # the history is for --out only
            histories[name] = summarize(prep, run, every)
    context = context_fields(prep)
    context["place"]["source"] = place_note if lat != "auto" else "latitude from the gyros"
    innovations = nis_summary(runs[args.filter], prep.mechanization.period_s)
    context["innovations"] = {k: v for k, v in innovations.items() if k != "windows"}
    if innovations["mean_over_expected"] > 2.0:
        context["warnings"].append(LogWarning(
            "innovations", f"the measurements scatter {innovations['mean_over_expected']:.3g}x (in variance) what the "
                           f"{args.filter} filter expects: its 1 sigma is optimistic; a disturbed base? give a larger "
                           "--zupt-sigma-m-s").to_dict())
    payload = {**fields[args.filter], **context}
    if args.filter != "kalman":
        payload["kalman"] = fields["kalman"]
    truth = log.truth
    if truth.has_attitude:
        payload["truth_deg"] = {"roll": truth.roll_deg, "pitch": truth.pitch_deg, "heading": truth.heading_deg}
    if args.out:
        out = output_dir(args.out)
        payload["files"] = [str(p) for p in write_outputs(out, prep, histories, context["limits_deg"], truth, runs)]
    payload["wall_s"] = time.perf_counter() - t0
    warn(payload["warnings"])
    emit(args, payload, align_text(log, prep, fields, payload))
    return 0


def level_only(args, log, options, inspection, place_note: str, t0: float, still=None) -> int:
    """A sensor that cannot find north: levelled, the heading given or not answered."""
    from ..imu.align import angle_error_deg, inspection_fields, level_alignment, log_fields

    result = level_alignment(log, options, inspection, still.others if still is not None else ())
    roll, pitch, heading = (float(v) for v in result.euler_deg)
    payload = {"alignment_mode": "level", "still": still.to_dict() if still is not None else None,
               "roll_deg": roll, "pitch_deg": pitch,
               "heading_deg": None if result.heading_source is None else heading,
               "heading_source": result.heading_source, "heading_reason": result.heading_reason,
               "sigma_deg": {"roll": float(result.sigma_deg[0]), "pitch": float(result.sigma_deg[1]),
                             "heading": None if result.heading_source is None else float(result.sigma_deg[2])},
               "gyro_bias_body_deg_h": result.gyro_bias_body_deg_h.tolist(),
               "gyro_bias_sigma_deg_h": result.gyro_bias_sigma_deg_h.tolist(), "window_s": result.window_s,
               **log_fields(log), "grade": inspection.grade.name, "grade_source": inspection.grade_source,
               "place": {"lat_deg": inspection.lat_deg, "lon_deg": options.lon_deg, "height_m": options.height_m,
                         "source": place_note},
               **inspection_fields(inspection), "warnings": [w.to_dict() for w in inspection.warnings]}
    truth = log.truth
    if truth.has_attitude:
        payload["truth_deg"] = {"roll": truth.roll_deg, "pitch": truth.pitch_deg, "heading": truth.heading_deg}
        err = angle_error_deg([roll, pitch], [truth.roll_deg, truth.pitch_deg])
        payload["truth_error_deg"] = {"roll": float(err[0]), "pitch": float(err[1]),
                                      "heading": None if result.heading_source is None else
                                      float(angle_error_deg(heading, truth.heading_deg))}
    if args.out:
        out = output_dir(args.out)
        payload["files"] = [str(write_allan_png(out / "allan.png", inspection.noise))]
    payload["wall_s"] = time.perf_counter() - t0
    warn(payload["warnings"])
    bias, bias_sd = result.gyro_bias_body_deg_h, result.gyro_bias_sigma_deg_h
    lines = [f"IMU log {log.source}: {log.format}, {log.samples} samples at {payload['log_rate_hz']:g} Hz "
             f"({log.duration_s:g} s), {log.sensor_type}s" + (f", frame {log.frame}" if log.frame else ""),
             f"place lat {inspection.lat_deg:g} deg, height {options.height_m:g} m; grade {inspection.grade.name}"
             + ("" if inspection.grade_source == "given" else f" ({inspection.grade_source})"),
             f"levelled only: {result.heading_reason or 'the heading is given'}", "",
             f"roll (deg)     {roll:12.4f} +- {result.sigma_deg[0]:.4f} ({arcmin(result.sigma_deg[0])})",
             f"pitch (deg)    {pitch:12.4f} +- {result.sigma_deg[1]:.4f} ({arcmin(result.sigma_deg[1])})",
             (f"heading (deg)  {heading:12.4f} +- {result.sigma_deg[2]:.4f} ({result.heading_source})"
              if result.heading_source else "heading (deg)  not answered (above)"),
             "gyro bias, body FRD (deg/h): " + ", ".join(f"{b:.2f} +- {s:.2f}" for b, s in zip(bias, bias_sd))
             + f"  ({', '.join(f'{b / 3600:.4f}' for b in bias)} deg/s)",
             "1 sigma: roll and pitch from the accelerometer bias of the grade and the measured noise over the "
             "whole log; the gyro bias less the Earth rate's known part"
             + (f" (over {1 + len(still.others)} still spans)" if still is not None and still.others else ""),
             noise_line(payload)]
    if "truth_error_deg" in payload:
        e = payload["truth_error_deg"]
        lines.append(f"truth: roll {truth.roll_deg:.4f}, pitch {truth.pitch_deg:.4f} deg; error roll {e['roll']:+.4f}, "
                     f"pitch {e['pitch']:+.4f} deg")
    if payload.get("files"):
        lines.append(f"wrote {', '.join(payload['files'])}")
    lines.append(f"({payload['wall_s']:.2f} s)")
    emit(args, payload, "\n".join(lines))
    return 0


def noise_line(payload: dict) -> str:
    """Where the filter's figures came from, and the disturbance, in one line each."""
    f = payload["figures"]
    d = payload["disturbance"]
    spans = "; ".join(f"{s['start_s']:.1f}-{s['end_s']:.1f} s (rate {s['rms_rate_deg_s']:.3g} deg/s, velocity "
                      f"{s['rms_velocity_m_s']:.3g} m/s)" for s in d["spans"][:5])
    more = f" and {len(d['spans']) - 5} more" if len(d["spans"]) > 5 else ""
    return (f"noise: ARW {f['gyro_arw_deg_rt_h']['value']:.4g} deg/rt-h ({f['gyro_arw_deg_rt_h']['source']}), VRW "
            f"{f['accel_vrw_ug_rt_hz']['value']:.4g} ug/rt-Hz ({f['accel_vrw_ug_rt_hz']['source']}), turn-on biases "
            f"{f['gyro_bias_deg_h']['value']:.4g} deg/h and {f['accel_bias_ug']['value']:.4g} ug "
            f"({f['gyro_bias_deg_h']['source']})\n"
            f"disturbance: rms rate {d['rms_rate_deg_s']:.3g} deg/s, rms velocity {d['rms_velocity_m_s']:.3g} m/s; "
            + (f"disturbed spans: {spans}{more}" if d["spans"] else "no disturbed span"))


def align_text(log, prep, fields: dict, payload) -> str:
    """The table: ``fields`` is {filter: its JSON fields}, the chosen filter first."""
    lat, lon, h = payload["place"]["lat_deg"], payload["place"]["lon_deg"], payload["place"]["height_m"]
    c, cs = payload["coarse"], payload["coarse"]["sigma_deg"]
    lines = [f"IMU log {log.source}: {log.format}, {log.samples} samples at {payload['log_rate_hz']:g} Hz "
             f"({log.duration_s:g} s), {log.sensor_type}s" + (f", frame {log.frame}" if log.frame else ""),
             f"place lat {lat:.6g} deg, lon {lon:g} deg, height {h:g} m ({payload['place']['source']}); "
             f"grade {payload['grade']}" + ("" if payload["grade_source"] == "given" else f" ({payload['grade_source']})"),
             f"coarse alignment over the first {c['window_s']:g} s: roll {c['roll_deg']:.4f}, pitch {c['pitch_deg']:.4f}, "
             f"heading {c['heading_deg']:.3f} deg (expected 1 sigma {cs['roll']:.4f}, {cs['pitch']:.4f}, "
             f"{cs['heading']:.3f} deg)",
             f"coarse method: {payload['coarse_method']} ({'sway-proof, ' if payload['coarse_method'] == 'inertial' else ''}"
             f"1 sigma from the grade's biases and the noise used)",
             noise_line(payload),
             f"zero-velocity measurement: 1 sigma {payload['zupt_sigma_m_s']['value']:.3g} m/s per step "
             f"({payload['zupt_sigma_m_s']['source']})",
             f"fine alignment: {prep.steps} steps at {payload['filter_rate_hz']:g} Hz, {payload['alignment']}; "
             "1 sigma = the actual error covariance of each filter; innovations: mean NIS / 2 = "
             f"{payload['innovations']['mean_over_expected']:.3g} (1: consistent), "
             f"{payload['innovations']['beyond_95_percent']:.1%} beyond the 95 % bound", ""]
    cols = list(fields.values())
    head = "".join(f"{FILTER_LABEL[f['filter']] + ' (' + f['gain'] + ')':>34}" for f in cols)
    lines.append(f"{'':<22}{head}")
    for angle in ("roll", "pitch", "heading"):
        cells = "".join(f"{f[angle + '_deg']:>13.4f} +- {f['sigma_deg'][angle]:.4f}"
                        f" ({arcmin(f['sigma_deg'][angle]):>7})" for f in cols)
        lines.append(f"{angle + ' (deg)':<22}{cells}")
    for i, axis in enumerate("NED"):
        cells = "".join(f"{f['gyro_drift_ned_deg_h'][i]:>19.5f} +- {f['gyro_drift_sigma_deg_h'][i]:<10.5f}" for f in cols)
        lines.append(f"{'gyro drift ' + axis + ' (deg/h)':<22}{cells}")
    for i, axis in enumerate("NE"):
        cells = "".join(f"{f['accel_bias_ne_ug'][i]:>19.1f} +- {f['accel_bias_sigma_ug'][i]:<10.1f}" for f in cols)
        lines.append(f"{'accel bias ' + axis + ' (ug)':<22}{cells}")
    lim = payload["limits_deg"]
    lines += ["", f"static limits: level {lim['level']:.4f} deg (accel bias / g), heading {lim['heading']:.4f} deg "
                  "(east gyro bias / (Earth rate cos lat))"]
    if not payload["gyrocompass"]:
        lines.append(f"this grade cannot gyrocompass: its heading limit is {lim['heading']:.1f} deg; the heading "
                     "above is known no better than that")
    if "truth_deg" in payload:
        t = payload["truth_deg"]
        lines.append(f"truth: roll {t['roll']:.4f}, pitch {t['pitch']:.4f}, heading {t['heading']:.4f} deg; error "
                     + "; ".join(f"{FILTER_LABEL[f['filter']]} " + ", ".join(
                         f"{v:+.4f}" for v in f["truth_error_deg"].values()) for f in cols) + " deg")
    if payload.get("files"):
        lines.append(f"wrote {', '.join(payload['files'])}")
    lines.append(f"({payload['wall_s']:.2f} s)")
    return "\n".join(lines)


def write_allan_png(path, noise):
    """The Allan deviation of every axis with its fitted terms, log-log."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..imu.allan import TERMS, term_variances

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, sensor, unit, scale in ((axes[0], noise.gyro, "deg/h", 180 / np.pi * 3600),
                                    (axes[1], noise.accel, "ug", 1 / 9.80665e-6)):
        for a in sensor:
            line, = ax.loglog(a.taus_s, a.adev * scale, "o", ms=3, label=f"{a.axis} measured")
            ax.loglog(a.taus_s, a.fitted_adev(a.taus_s) * scale, "-", lw=1, color=line.get_color(),
                      label=f"{a.axis} fit" + ("" if a.resolved else " (not the noise: motion)"))
            values = np.array([a.terms[t].value for t in TERMS])
            shares = term_variances(values, a.taus_s)
            for i, name in enumerate(TERMS):
                if values[i] > 0 and a.terms[name].tau_range_s is not None:
                    ax.loglog(a.taus_s, np.sqrt(shares[:, i]) * scale, ":", lw=0.8, color=line.get_color())
        ax.set_xlabel("averaging time tau (s)")
        ax.set_ylabel(f"Allan deviation ({unit})")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    axes[0].set_title("gyros (dotted: the fitted terms)", fontsize=9)
    axes[1].set_title("accelerometers (dotted: the fitted terms)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_outputs(out, prep, histories, limits, truth, runs=None) -> list:
    """history.csv (per filter: attitude, 1 sigma, biases at each kept step), the error plot, the
    innovations (NIS per step and their 10 s means, CSV and plot) and the Allan deviation plot."""
    from ..imu.align import nis_summary

    paths = []
    for name, r in histories.items():
        path = out / f"history-{name}.csv"
        header = ("time_s,roll_deg,pitch_deg,heading_deg,sigma_roll_deg,sigma_pitch_deg,sigma_heading_deg,"
                  "gyro_drift_n_deg_h,gyro_drift_e_deg_h,gyro_drift_d_deg_h,accel_bias_n_ug,accel_bias_e_ug")
        np.savetxt(path, np.column_stack([r.time_s, r.history_euler_deg, r.history_sigma_deg, r.history_gyro_deg_h,
                                          r.history_accel_ug]), delimiter=",", header=header, comments="", fmt="%.10g")
        paths.append(path)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for i, (ax, angle) in enumerate(zip(axes, ("roll", "pitch", "heading"))):
        limit = limits["level" if angle != "heading" else "heading"] * 60
        for name, r in histories.items():
            label = f"{FILTER_LABEL[name]} ({r.gain})"
            if truth.has_attitude:
                err = (r.history_euler_deg[:, i] - [truth.roll_deg, truth.pitch_deg, truth.heading_deg][i] + 180) % 360 - 180
                ax.plot(r.time_s, err * 60, lw=0.8, label=f"{label}: error")
            line, = ax.plot(r.time_s, 3 * r.history_sigma_deg[:, i] * 60, lw=1.2, ls="--", label=f"{label}: 3 sigma")
            ax.plot(r.time_s, -3 * r.history_sigma_deg[:, i] * 60, lw=1.2, ls="--", color=line.get_color())
        ax.axhline(3 * limit, color="k", lw=0.8, ls=":", label="3 x static limit")
        ax.axhline(-3 * limit, color="k", lw=0.8, ls=":")
        ax.set_ylabel(f"{angle} (arcmin)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("log time (s)")
    fig.suptitle("attitude error" + (" against truth" if truth.has_attitude else "") + " and 3 sigma (actual)",
                 fontsize=10)
    fig.tight_layout()
    png = out / "attitude.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    paths.append(png)
    if runs:
        from scipy.stats import chi2

        period = prep.mechanization.period_s
        fig, ax = plt.subplots(figsize=(8, 3.5))
        for name, run in runs.items():
            t = prep.start_s + np.arange(len(run.nis)) * period
            path = out / f"innovations-{name}.csv"
            np.savetxt(path, np.column_stack([t, run.nis]), delimiter=",", header="time_s,nis", comments="", fmt="%.10g")
            paths.append(path)
            s = nis_summary(run, period)
            n = int(round(s["window_s"] / period))
            ax.plot(prep.start_s + (np.arange(len(s["windows"])) + 0.5) * s["window_s"], s["windows"], lw=0.9,
                    label=f"{FILTER_LABEL[name]}: mean NIS / 2 per {s['window_s']:g} s")
        lo, hi = chi2.ppf([0.025, 0.975], 2 * n) / (2 * n)
        ax.axhspan(lo, hi, color="0.85", label="95 % band of a consistent filter")
        ax.axhline(1.0, color="k", lw=0.6)
        ax.set_yscale("log")
        ax.set_xlabel("log time (s)")
        ax.set_ylabel("NIS / 2")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, which="both")
        fig.tight_layout()
        png = out / "innovations.png"
        fig.savefig(png, dpi=110)
        plt.close(fig)
        paths.append(png)
    paths.append(write_allan_png(out / "allan.png", prep.inspection.noise))
    return paths


def add_gnss_options(p: argparse.ArgumentParser) -> None:
    """--gnss and its options: alignment in motion (align, and launch's moving-base run)."""
    g = p.add_argument_group("in motion, aided by GNSS")
    g.add_argument("--gnss", default=None, metavar="GNSS_CSV",
                   help="align in motion on this GNSS log (csv: time (s), lat (deg), lon (deg), height (m), vel_n, vel_e, "
                        "vel_d (m/s), optional sigma_pos (m), sigma_vel (m/s); or a ROS bag with NavSatFix and a velocity "
                        "topic, on the IMU bag's clock); needs --grade")
    g.add_argument("--gnss-topics", default=None, metavar="FIX,VELOCITY",
                   help="a bag's NavSatFix and TwistWithCovarianceStamped/TwistStamped topics (default: its only ones)")
    g.add_argument("--gnss-sigma", default=None, metavar="POS,VEL",
                   help="the receiver's 1 sigma, m and m/s, where the log has no sigma columns")
    g.add_argument("--lever-arm-m", default=None, metavar="X,Y,Z",
                   help="the GNSS antenna from the IMU, body FRD, m (default: not known: zero, to a metre)")
    g.add_argument("--lever-arm-sigma-m", type=float, default=None,
                   help="its 1 sigma per axis, m (default: 0.05 given, 1 not given)")
    g.add_argument("--gnss-latency-s", type=float, default=0.0,
                   help="how late the GNSS time tags are, s (negative: early); the filter estimates it from there")
    g.add_argument("--gnss-latency-sigma-s", type=float, default=None,
                   help="the latency's 1 sigma, s (default 0.3)")
    g.add_argument("--passes", type=int, choices=[1, 2], default=2,
                   help="2: a first pass finds the sensor errors and the answer's model is taken at them; 1: at the "
                        "running estimates, as a live run does (align its spools with --passes 1 to repeat it)")
    g.add_argument("--gnss-clock-offset-s", type=float, default=0.0,
                   help="how far the GNSS clock is ahead of the IMU's, s, taken off every fix's time (the 18 leap "
                        "seconds of GPS time against UTC; a receiver's time of week against boot time)")


def add_imu_options(p: argparse.ArgumentParser, required_place: bool = False) -> None:
    p.add_argument("--lat-deg", type=latitude_arg, default=None, required=required_place,
                   help="latitude of the place, deg, or auto (from the gyros' Earth rate; default: the log's own, "
                        "where it carries one)")
    p.add_argument("--lon-deg", type=float, default=None, required=required_place, help="longitude, deg")
    p.add_argument("--height-m", type=float, default=None, required=required_place,
                   help="height above the WGS-84 ellipsoid, m")
    add_log_options(p)
    p.add_argument("--grade", default=None,
                   help="the sensors' error figures: navigation, tactical, mems, consumer, a TOML file or a Kalibr "
                        "imu.yaml (docs/guide/alignment.md: grades); default: the preset the log shows (its gyro bias against the "
                        "Earth rate, its noise), said in one line")


def add_log_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--format", choices=FORMATS, default="auto", help="the log's format (see below)")
    p.add_argument("--sensor-type", choices=SENSOR_TYPES, default=None,
                   help="rates or increments over the preceding interval (default: the format's own; csv: rate)")
    p.add_argument("--axes", choices=AXES, default=None,
                   help="a csv log's body axes: frd, flu (ROS), rfu (default: frd); a ROS bag's (default: flu, "
                        "frd where the frame_id ends in _ned)")
    p.add_argument("--topic", default=None,
                   help="a ROS bag's sensor_msgs/msg/Imu topic (default: the bag's only one)")
    p.add_argument("--start-s", type=float, default=None, help="use the log from this time on (its own time, s)")
    p.add_argument("--end-s", type=float, default=None, help="use the log up to this time (its own time, s)")


def add_alignment_options(p: argparse.ArgumentParser, distributed: bool = False) -> None:
    """The options of the alignment's model, shared by align and launch --imu."""
    prefix = "with --imu: " if distributed else ""
    p.add_argument("--coarse-s", type=float, default=60.0, help=f"{prefix}the coarse-alignment window, s")
    p.add_argument("--coarse", choices=["auto", "inertial", "analytic"], default="auto",
                   help=f"{prefix}the coarse alignment: inertial-frame (follows sway with the gyros), analytic (mean "
                        "rate and specific force), auto: inertial where the log sways")
    p.add_argument("--zupt-sigma-m-s", type=float, default=None,
                   help=f"{prefix}1 sigma of the zero-velocity measurement per filter step, m/s (default: measured "
                        "from the mechanized velocity)")
    p.add_argument("--model-window", choices=["log", "coarse"], default="log",
                   help=f"{prefix}measure the model's noise and zero-velocity 1 sigma on the whole log, or on the "
                        "coarse window only (as a live stream's run does)")
    p.add_argument("--noise", choices=["log", "grade", "message"], default="log",
                   help=f"{prefix}the filter's ARW and VRW: measured from the log (Allan), the grade's, or a ROS "
                        "bag's messages' own angular_velocity / linear_acceleration covariance")


def add_commands(sub) -> None:
    p = sub.add_parser("align", formatter_class=Formatter, epilog=CONVENTIONS,
                       help="align a real IMU at rest: roll, pitch, heading with their 1 sigma, and the biases",
                       description="Stationary alignment of an IMU log: its noise measured (Allan deviation), its "
                                   "physics checked against the place, units and axes given, coarse alignment over "
                                   "the first --coarse-s, strapdown mechanization at the known place over the rest, "
                                   "and fine alignment of the mechanized velocity by the chosen filter beside the full "
                                   "Kalman filter. Prints roll, pitch and heading with the actual 1 sigma of each "
                                   "filter, the gyro drifts and accelerometer biases, the static limits of the grade, "
                                   "and the error against truth where the log carries it. A sensor whose gyros cannot "
                                   "find north (MEMS) is levelled: roll, pitch, the gyro bias, and the heading only "
                                   "from --heading-deg.")
    p.add_argument("imu_path", metavar="IMU_PATH", help="the log: a file, or a gnss-ins-sim folder")
    add_imu_options(p)
    p.add_argument("--filter", choices=["odf", "kalman", "ordinary", "federated"], default=None,
                   help="the fine-alignment filter, the Kalman filter beside it (default: odf at rest; in motion "
                        "kalman, the ODF beside it)")
    p.add_argument("--gain", choices=["time-varying", "fixed"], default="time-varying",
                   help="time-varying (Kalman-type covariance recursions) or the paper's fixed steady-state gains")
    p.add_argument("--rate-hz", type=float, default=None,
                   help="the filter's rate, Hz: at rest the log's divided by a whole number (default 10); in motion "
                        "(--gnss) its steps at most 1/rate apart on the IMU's own stamps (default 5)")
    add_alignment_options(p)
    p.add_argument("--loop", choices=["feed-forward", "closed"], default="feed-forward",
                   help="feed-forward (the mechanization runs uncorrected) or closed (attitude and velocity reset "
                        "into it every step: the small-angle model holds for any grade)")
    p.add_argument("--heading-deg", type=float, default=None,
                   help="for a sensor that can only level (MEMS): the heading from a magnetometer or a survey, deg")
    p.add_argument("--heading-sigma-deg", type=float, default=5.0, help="with --heading-deg: its 1 sigma, deg")
    p.add_argument("--out", default=None, help="write the history, innovations (CSV), the attitude-error, innovations "
                                               "and Allan plots (PNG) here")
    p.add_argument("--json", action="store_true", help="print JSON")
    add_gnss_options(p)
    p.set_defaults(func=cmd_align)
