"""``noise``: the noise of an IMU log at rest by the Allan deviation, as a table, allan.png, a
grade TOML and Kalibr's imu.yaml."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

from .align import CONVENTIONS, add_log_options, read_args_log, write_allan_png
from .common import Formatter, UsageError, emit, output_dir


def noise_lines(log, noise, payload: dict, arw: float, vrw: float) -> list[str]:
    """The noise command's table: each axis's terms and where they lead, stuck channels, terms the
    log is too short to see, a base that moved, the figures the filter would use."""
    lines = [f"IMU log {log.source}: {log.format}, {log.samples} samples at {1 / log.dt_s:g} Hz ({log.duration_s:g} s); "
             "overlapping Allan deviation (NIST SP 1065 eq. 11), terms fitted by non-negative least squares", "",
             f"{'axis':<9}" + "".join(f"{h:>37}" for h in ("quantization", "white (ARW / VRW)", "bias instability",
                                                           "rate random walk", "rate ramp"))]
    for axis, terms in payload["axes"].items():
        cells = []
        for name in ("quantization", "white", "bias_instability", "rate_random_walk", "rate_ramp"):
            t = terms[name]
            where = ("tau " + "-".join(f"{v:.3g}" for v in t["tau_range_s"]) + " s") if t["tau_range_s"] else "not seen"
            cells.append(f"{t['value']:.3g} {t['unit']} ({where})")
        lines.append(f"{axis:<9}" + "".join(f"{c:>37}" for c in cells))
    for a in noise.stuck:
        unit = "rad/s" if a.axis.startswith("gyro") else "m/s^2"
        lines.append(f"{a.axis}: stuck: it reads {a.stuck_at:.6g} {unit} in every sample (a dead or disconnected "
                     "sensor, or a noise-free simulation): no noise to measure")
    for name in ("bias_instability", "rate_random_walk"):
        axes = [a for a in noise.axes if a.stuck_at is None and a.terms[name].tau_range_s is None]
        if not axes:
            continue
        needed = [n for n in (a.shortest_log_s(name) for a in axes) if n is not None]
        longer = (f"; the fit's upper bound would lead from a log of about {min(needed):.3g} s" if needed
                  else "; the fit gives it nothing this log can bound")
        lines.append(f"not seen: {name.replace('_', ' ')} on {len(axes)} axes (a term counts where it leads at 3 or more "
                     f"averaging times; the longest here is {noise.longest_tau_s:.3g} s, a fifth of the log{longer}): "
                     "its figure is an upper bound")
    for sensor, label in (("gyro", "gyros"), ("accel", "accelerometers")):
        if any(a.stuck_at is not None for a in noise.sensor(sensor)):
            continue
        if not noise.resolved(sensor):
            lines.append(f"{label}: the deviation is not a sum of noise terms (misfit "
                         f"{max(a.misfit for a in noise.sensor(sensor)):.3g} standard errors): the base moved (sway, "
                         "vibration); the white noise is at most the figure above")
    lines.append(f"the filter would use: ARW {arw:.4g} deg/rt-h, VRW {vrw:.4g} ug/rt-Hz "
                 f"(the largest axis{'' if noise.resolved('gyro') and noise.resolved('accel') else '; upper bounds where not resolved'})")
    declared = payload.get("declared_noise")
    if declared:
        said = [f"{label} {value:.4g} {unit}" for label, value, unit in
                (("ARW", declared["gyro_arw_deg_rt_h"], "deg/rt-h"), ("VRW", declared["accel_vrw_ug_rt_hz"], "ug/rt-Hz"))
                if value is not None]
        lines.append(f"the messages' covariance says: {', '.join(said)} (sigma per sample x sqrt(interval); "
                     "--noise message uses it)")
    return lines


def cmd_noise(args) -> int:
    """The log's noise by the Allan deviation: the table, allan.png and a grade TOML (--out)."""
    from ..imu.align import NOISE_UNITS, log_fields, noise_fields
    from ..imu.allan import measure_noise
    from ..imu.grade import grade_toml
    from ..imu.gradesource import load_grade

    t0 = time.perf_counter()
    log = read_args_log(args)
    gyro, accel = log.rates()
    noise = measure_noise(gyro, accel, log.dt_s)
    base = load_grade(args.grade)
    arw = noise.arw_rad_rt_s * NOISE_UNITS["white"][1][1]
    vrw = noise.vrw_m_s_rt_s * NOISE_UNITS["white"][0][1]
    payload = {**log_fields(log), "axes": noise_fields(noise),
               "resolved": {"gyro": noise.resolved("gyro"), "accel": noise.resolved("accel")},
               "misfit_sigma": {a.axis: a.misfit for a in noise.axes},
               "gyro_arw_deg_rt_h": arw, "accel_vrw_ug_rt_hz": vrw}
    lines = noise_lines(log, noise, payload, arw, vrw)
    if args.out:
        out = output_dir(args.out)
        png = write_allan_png(out / "allan.png", noise)
        toml = out / "grade.toml"
        measured = replace(base, name=f"{base.name}-measured", gyro_arw_deg_rt_h=arw, accel_vrw_ug_rt_hz=vrw)
        note = f"from grade {base.name}: no single log shows the turn-on bias"
        toml.write_text(f"# measured from {log.source} by odfdist noise (Allan deviation, largest axis)\n"
                        + grade_toml(measured, {"gyro_bias_deg_h": note, "accel_bias_ug": note,
                                                "gyro_arw_deg_rt_h": "measured", "accel_vrw_ug_rt_hz": "measured"}))
        payload["files"] = [str(png), str(toml)]
        lines.append(f"wrote {png}, {toml}")
    if args.kalibr:
        from ..imu.kalibr import measured_kalibr

        kalibr, notes = measured_kalibr(noise, log.dt_s, log.topic, base)
        path = Path(args.kalibr)
        try:
            path.write_text(f"# measured from {log.source} by odfdist noise (Allan deviation; Kalibr's continuous-time "
                            "units)\n" + kalibr.to_yaml(notes), encoding="utf-8")
        except OSError as exc:
            raise UsageError(f"--kalibr: cannot write {args.kalibr!r} ({exc.strerror or exc})") from None
        payload.setdefault("files", []).append(str(path))
        payload["kalibr"] = {k: getattr(kalibr, k) for k in ("accelerometer_noise_density", "accelerometer_random_walk",
                                                             "gyroscope_noise_density", "gyroscope_random_walk",
                                                             "update_rate", "rostopic")}
        lines.append(f"wrote {path} (Kalibr imu.yaml: gyroscope_noise_density {kalibr.gyroscope_noise_density:.4g} "
                     f"rad/s/rt-Hz, accelerometer_noise_density {kalibr.accelerometer_noise_density:.4g} m/s^2/rt-Hz)")
    payload["wall_s"] = time.perf_counter() - t0
    lines.append(f"({payload['wall_s']:.2f} s)")
    emit(args, payload, "\n".join(lines))
    return 0


def add_commands(sub) -> None:
    p = sub.add_parser("noise", formatter_class=Formatter, epilog=CONVENTIONS,
                       help="the noise of an IMU log at rest: Allan deviation, ARW, VRW, bias instability",
                       description="The overlapping Allan deviation of every axis of a log at rest (NIST SP 1065) and "
                                   "its noise terms fitted by non-negative least squares: quantization, white noise "
                                   "(angle and velocity random walk), bias instability, rate random walk, each with "
                                   "the tau range it leads; whether the deviation is the sensor's noise at all (a "
                                   "swaying base is motion). --out writes allan.png and grade.toml (the measured "
                                   "figures, turn-on biases from --grade).")
    p.add_argument("imu_path", metavar="IMU_PATH", help="the log: a file, or a gnss-ins-sim folder")
    add_log_options(p)
    p.add_argument("--grade", default="navigation", help="the turn-on biases written into grade.toml")
    p.add_argument("--out", default=None, help="write allan.png and grade.toml here")
    p.add_argument("--kalibr", default=None, metavar="IMU_YAML",
                   help="write the measured noise as Kalibr's imu.yaml (continuous-time densities and random walks, "
                        "the rate and a bag's topic; --grade reads it back)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_noise)
