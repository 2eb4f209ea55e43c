"""``align`` (a real IMU log in, attitude and biases out) and ``imu-sim`` (stationary logs with truth)."""

from __future__ import annotations

import argparse
import time

import numpy as np

from ..imu.log import FORMATS, SENSOR_TYPES
from .common import Formatter, UsageError, emit, output_dir, progress_bar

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
A file FILE.truth.json beside a csv or PSINS log (odfdist imu-sim writes one) is read as truth."""


def arcmin(deg: float) -> str:
    return f"{deg * 60:.2f}'"


def place_from(args, log) -> tuple[float, float, float, str]:
    """The place: the options, else the log's own truth (gnss-ins-sim's ref_pos, a truth file)."""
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

    fields = {"filter": name, "gain": gain, **estimate_fields(prep, run.x[-1], run.P[-1], prep.steps),
              "filter_wall_s": run.wall_s}
    error = truth_error_fields(prep, fields)
    return fields if error is None else {**fields, "truth_error_deg": error}


FILTER_LABEL = {"odf": "ODF", "kalman": "Kalman filter", "ordinary": "ordinary decomposed", "federated": "federated"}


def cmd_align(args) -> int:
    from ..imu.align import (
        AlignmentOptions,
        context_fields,
        prepare_alignment,
        run_filter,
        summarize,
    )
    from ..imu.grade import load_grade
    from ..imu.log import read_log

    t0 = time.perf_counter()
    log = read_log(args.imu_path, args.format, args.sensor_type)
    lat, lon, height, place_note = place_from(args, log)
    grade = load_grade(args.grade)
    options = AlignmentOptions(lat, lon, height, grade, args.rate_hz, args.coarse_s, args.zupt_sigma_m_s)
    prep = prepare_alignment(log, options)
    every = max(1, prep.steps // 2000)
    names = [args.filter] + (["kalman"] if args.filter != "kalman" else [])
    gains = {args.filter: args.gain, "kalman": args.gain if args.filter == "kalman" else "time-varying"}
    histories, fields = {}, {}
    for name in names:
        bar = progress_bar(f"{name} filter") if prep.steps >= 5000 else None
        run = run_filter(prep, name, gains[name], progress=bar)
        fields[name] = result_json(prep, run, name, gains[name])
        if args.out:   # the history is for --out only
            histories[name] = summarize(prep, run, every)
    context = context_fields(prep)
    context["place"]["source"] = place_note
    payload = {**fields[args.filter], **context}
    if args.filter != "kalman":
        payload["kalman"] = fields["kalman"]
    truth = log.truth
    if truth.has_attitude:
        payload["truth_deg"] = {"roll": truth.roll_deg, "pitch": truth.pitch_deg, "heading": truth.heading_deg}
    if args.out:
        out = output_dir(args.out)
        payload["files"] = [str(p) for p in write_outputs(out, prep, histories, context["limits_deg"], truth)]
    payload["wall_s"] = time.perf_counter() - t0
    emit(args, payload, align_text(log, prep, fields, payload))
    return 0


def align_text(log, prep, fields: dict, payload) -> str:
    """The table: ``fields`` is {filter: its JSON fields}, the chosen filter first."""
    lat, lon, h = payload["place"]["lat_deg"], payload["place"]["lon_deg"], payload["place"]["height_m"]
    c, cs = payload["coarse"], payload["coarse"]["sigma_deg"]
    lines = [f"IMU log {log.source}: {log.format}, {log.samples} samples at {payload['log_rate_hz']:g} Hz "
             f"({log.duration_s:g} s), {log.sensor_type}s",
             f"place lat {lat:g} deg, lon {lon:g} deg, height {h:g} m ({payload['place']['source']}); "
             f"grade {payload['grade']}",
             f"coarse alignment over the first {c['window_s']:g} s: roll {c['roll_deg']:.4f}, pitch {c['pitch_deg']:.4f}, "
             f"heading {c['heading_deg']:.3f} deg (expected 1 sigma {cs['roll']:.4f}, {cs['pitch']:.4f}, "
             f"{cs['heading']:.3f} deg)",
             f"fine alignment: {prep.steps} steps at {payload['filter_rate_hz']:g} Hz, feed-forward; "
             "1 sigma = the actual error covariance of each filter", ""]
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


def write_outputs(out, prep, histories, limits, truth) -> list:
    """history.csv (per filter: attitude, 1 sigma, biases at each kept step) and the error plot."""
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
    return paths + [png]


def cmd_imu_sim(args) -> int:
    from ..imu.grade import load_grade
    from ..imu.simulate import StationaryTrajectory, simulate_stationary, write_log

    if args.format == "auto":
        raise UsageError("--format: imu-sim needs one of csv, gnss-ins-sim, psins")
    sensor_type = args.sensor_type or ("increment" if args.format == "psins" else "rate")
    trajectory = StationaryTrajectory(args.lat_deg, args.lon_deg, args.height_m, args.roll_deg, args.pitch_deg,
                                      args.heading_deg)
    grade = load_grade(args.grade)
    log = simulate_stationary(trajectory, grade, args.duration_s, args.rate_hz, args.seed, sensor_type)
    path = write_log(log, args.format, args.out, grade, args.seed)
    payload = {"path": str(path), "format": args.format, "sensor_type": sensor_type, "samples": len(log.time_s),
               "duration_s": args.duration_s, "rate_hz": args.rate_hz, "grade": grade.name, "seed": args.seed}
    emit(args, payload, f"wrote {path}: {args.format}, {len(log.time_s)} {sensor_type} samples at {args.rate_hz:g} Hz, "
                        f"grade {grade.name}, seed {args.seed}; truth: roll {args.roll_deg:g}, pitch {args.pitch_deg:g},"
                        f" heading {args.heading_deg % 360:g} deg at lat {args.lat_deg:g}, lon {args.lon_deg:g}, "
                        f"height {args.height_m:g} m")
    return 0


def add_imu_options(p: argparse.ArgumentParser, required_place: bool = False) -> None:
    p.add_argument("--lat-deg", type=float, default=None, required=required_place,
                   help="latitude of the place, deg (default: the log's own, where it carries one)")
    p.add_argument("--lon-deg", type=float, default=None, required=required_place, help="longitude, deg")
    p.add_argument("--height-m", type=float, default=None, required=required_place,
                   help="height above the WGS-84 ellipsoid, m")
    p.add_argument("--format", choices=FORMATS, default="auto", help="the log's format (see below)")
    p.add_argument("--sensor-type", choices=SENSOR_TYPES, default=None,
                   help="rates or increments over the preceding interval (default: the format's own; csv: rate)")
    p.add_argument("--grade", default="navigation",
                   help="the sensors' error figures: navigation, tactical or a TOML file (README: grades)")


def add_commands(sub) -> None:
    p = sub.add_parser("align", formatter_class=Formatter, epilog=CONVENTIONS,
                       help="align a real IMU at rest: roll, pitch, heading with their 1 sigma, and the biases",
                       description="Stationary alignment of an IMU log: coarse alignment over the first --coarse-s, "
                                   "strapdown mechanization at the known place over the rest, and fine alignment "
                                   "of the mechanized velocity by the chosen filter beside the full Kalman filter. "
                                   "Prints roll, pitch and heading with the actual 1 sigma of each filter, the gyro "
                                   "drifts and accelerometer biases, the static limits of the grade, and the error "
                                   "against truth where the log carries it.")
    p.add_argument("imu_path", metavar="IMU_PATH", help="the log: a file, or a gnss-ins-sim folder")
    add_imu_options(p)
    p.add_argument("--filter", choices=["odf", "kalman", "ordinary", "federated"], default="odf",
                   help="the fine-alignment filter (the Kalman filter runs beside it)")
    p.add_argument("--gain", choices=["time-varying", "fixed"], default="time-varying",
                   help="time-varying (Kalman-type covariance recursions) or the paper's fixed steady-state gains")
    p.add_argument("--rate-hz", type=float, default=10.0, help="the filter's rate, Hz (the log's divided by a whole number)")
    p.add_argument("--coarse-s", type=float, default=60.0, help="the coarse-alignment window, s")
    p.add_argument("--zupt-sigma-m-s", type=float, default=1e-3,
                   help="1 sigma of the zero-velocity measurement per filter step (sway, vibration), m/s")
    p.add_argument("--out", default=None, help="write the history (CSV) and the attitude-error plot (PNG) here")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_align)

    p = sub.add_parser("imu-sim", formatter_class=Formatter, epilog=CONVENTIONS,
                       help="write a stationary IMU log with truth, in any of the three formats",
                       description="A vehicle standing still at a given place and attitude, its sensors of a "
                                   "given grade (turn-on biases drawn from the seed, white noise); written as csv, "
                                   "a gnss-ins-sim folder or a PSINS array, with the truth.")
    p.add_argument("out", help="the file to write (a folder for gnss-ins-sim)")
    p.add_argument("--format", choices=FORMATS, default="csv", help="the log's format")
    p.add_argument("--sensor-type", choices=SENSOR_TYPES, default=None,
                   help="rates or increments (default: rate; psins: increment)")
    p.add_argument("--lat-deg", type=float, default=45.0, help="latitude, deg")
    p.add_argument("--lon-deg", type=float, default=10.0, help="longitude, deg")
    p.add_argument("--height-m", type=float, default=100.0, help="height above the ellipsoid, m")
    p.add_argument("--roll-deg", type=float, default=1.0, help="roll, deg")
    p.add_argument("--pitch-deg", type=float, default=-2.0, help="pitch, deg")
    p.add_argument("--heading-deg", type=float, default=135.0, help="heading, deg clockwise from north")
    p.add_argument("--grade", default="navigation", help="navigation, tactical or a TOML file")
    p.add_argument("--duration-s", type=float, default=600.0, help="length, s")
    p.add_argument("--rate-hz", type=float, default=100.0, help="sample rate, Hz")
    p.add_argument("--seed", type=int, default=1, help="seed of the biases and the noise (>= 0)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_imu_sim)
