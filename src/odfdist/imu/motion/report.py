"""What an alignment in motion says: the answer's fields (the static alignment's keys where they
mean the same), what it was computed from, and the notes on whether it can be trusted.

**Diagnosis.**  An inconsistent run (:mod:`.consistency`) is named with its likeliest cause, each
tested on what the run itself estimated: a latency estimated away from the one declared beyond
3 of its sigma and LATENCY_NAMED_S; the velocity innovations in turns fitted by a lever arm error
(least squares of z_v on C [w x] dl, weighted by each fix's innovation sigma: an error beyond 3
of its sigma and LEVER_NAMED_M); a sensor error estimated beyond BEYOND_PRIOR of the grade's 1
sigma (a grade better than the sensor); the velocity's NIS high where the position's is not
(GNSS velocity noise above its stated sigma).  A sensor error beyond the grade's prior is named
even in a consistent run, as the static alignment names a bias beyond its grade.
"""

from __future__ import annotations

import math

import numpy as np

from ...model.units import DEG, UG
from ..physics import LogWarning
from .attitude import euler_deg, wrap_deg
from .consistency import DOF, EFFECTIVE_RATE_HZ, KNOWN_DEG
from .options import AidedOptions, AidedResult

LATENCY_NAMED_S = 0.02      # a latency estimate this far from the one declared is named, s
LEVER_NAMED_M = 0.5         # a lever arm misfit this large is named, m (an innovation fit's sigma is optimistic:
                            # the innovations are correlated through the filter; below this the default prior holds it)
BEYOND_PRIOR = 3.0          # a sensor error beyond this many of the grade's 1 sigma is named
DISAGREE_SIGMAS = 3.0       # two filters' answers this many sigmas of their difference apart disagree
TURNED_DEG = 90.0           # a lever arm misfit is fitted only on a drive that turned this much in all
LEVER_SHOWN_M = 0.5         # ... and its axes shown where the drive fits them to this (1 sigma), m


def lever_misfit(result: AidedResult) -> tuple[np.ndarray, np.ndarray] | None:
    """(dl (3,) m, its 1 sigma (3,)): the lever arm error that best explains the velocity
    innovations (the module docstring), its sigma counting the fixes at most EFFECTIVE_RATE_HZ
    apart as independent (the innovations of a 10 Hz receiver are not); None where the drive
    turned less than TURNED_DEG in all (the lever arm then shows in nothing)."""
    fixes = result.fix_records
    if len(fixes) < 10:
        return None
    times = np.array([f.time_s for f in fixes])
    rate = np.array([np.linalg.norm(f.turn, ord=2) for f in fixes])   # |w| across the lever arm, rad/s
    if float(np.sum(rate[1:] * np.diff(times))) < math.radians(TURNED_DEG):
        return None
    A = np.concatenate([f.turn / f.sigma[3:6, None] for f in fixes])
    z = np.concatenate([f.innovation[3:6] / f.sigma[3:6] for f in fixes])
    normal = A.T @ A
    if np.linalg.cond(normal) > 1e8:
        return None
    cov = np.linalg.inv(normal)
    per_second = len(fixes) / max(times[-1] - times[0], 1e-9)
    return cov @ (A.T @ z), np.sqrt(np.diag(cov) * max(1.0, per_second / EFFECTIVE_RATE_HZ))


def _sensor_notes(result: AidedResult, options: AidedOptions) -> list[LogWarning]:
    grade = options.grade
    est = result.estimates
    notes = []
    checks = (("gyro", "bias", est["gyro_bias_rad_s"].value, grade.gyro_bias_rad_s, DEG / 3600.0, "deg/h"),
              ("accelerometer", "bias", est["accel_bias_m_s2"].value, grade.accel_bias_m_s2, UG * 1000.0, "mg"),
              ("gyro", "scale factor", est["gyro_scale"].value, grade.gyro_scale, 1e-6, "ppm"),
              ("accelerometer", "scale factor", est["accel_scale"].value, grade.accel_scale, 1e-6, "ppm"))
    for sensor, what, value, prior, unit, label in checks:
        if prior <= 0:
            continue
        for axis, v in zip("xyz", value):
            if abs(v) > BEYOND_PRIOR * prior:
                notes.append(LogWarning(f"{sensor} {what}", f"the {sensor} {axis} {what} is estimated at {v / unit:.4g} "
                                                            f"{label}, the grade {grade.name} says {prior / unit:.4g} "
                                                            f"{label} (1 sigma): a grade better than the sensor?"))
    return notes


def diagnose(result: AidedResult, options: AidedOptions) -> list[LogWarning]:
    """The run's notes (the module docstring): the inconsistency and its likeliest cause, the
    latency and lever arm estimated where they differ from what was given, the sensor errors
    beyond the grade."""
    notes = _sensor_notes(result, options)
    latency = result.estimates["latency_s"]
    tau, tau_sigma = float(latency.value[0]), float(latency.sigma[0])
    latency_off = abs(tau - options.latency_s) > max(3.0 * tau_sigma, LATENCY_NAMED_S)
    if latency_off:
        arm = (" (or, in turns, an antenna lever arm not given: `lever_arm_m`)" if options.lever_arm_m is None else
               " (or, in turns, a lever arm wrong: `lever_arm_m`; the two look alike there)")
        notes.append(LogWarning("GNSS latency", f"the GNSS tags are {tau:+.3f} +- {tau_sigma:.3f} s late (estimated), "
                                                f"{options.latency_s:g} s declared: give `latency_s` {tau:.3f} and align again (the estimate is taken "
                                                f"about the latency declared, and moves further when given){arm}"))
    misfit = lever_misfit(result)
    lever_off = misfit is not None and bool(np.any((np.abs(misfit[0]) > 3.0 * misfit[1])
                                                   & (np.abs(misfit[0]) > LEVER_NAMED_M)))
    if lever_off:
        given = np.asarray(options.lever)
        fitted = given - misfit[0]
        shown = (misfit[1] < LEVER_SHOWN_M) | (np.abs(misfit[0]) > 3.0 * misfit[1])
        axes = [f"{a} {f:.2f} +- {s:.2f}" for a, f, s, keep in zip("xyz", fitted, misfit[1], shown) if keep]
        notes.append(LogWarning("lever arm", "the velocity innovations in the turns fit an antenna at "
                                + ", ".join(axes) + " m (body FRD; the other axes the drive does not show), not the ("
                                + ", ".join(f"{v:.2f}" for v in given) + ") m given (`lever_arm_m`)"))
    v = result.verdict
    worst = v.worst()
    if worst is not None:
        which, span = worst
        cause = ("the latency" if latency_off else "the lever arm" if lever_off
                 else "a grade better than the sensor" if any(n.quantity.endswith(("bias", "scale factor")) for n in notes)
                 else "GNSS velocity noise above its stated sigma" if which == "velocity" and v.mean_position_ratio <= 2.0
                 else "GNSS position errors beyond their stated sigma (a jump, multipath, a wrong sigma)"
                 if which == "position" else "the data contradict the model")
        notes.insert(0, LogWarning("consistency", f"the {which} innovations are {span.worst:.3g}x their covariance (mean "
                                                  f"NIS over {DOF:d} degrees of freedom) from {span.start_s:.1f} to "
                                                  f"{span.end_s:.1f} s, beyond the {v.bound.max():.3g} a consistent "
                                                  f"filter reaches: the 1 sigma cannot be taken at its word; likeliest "
                                                  f"cause: {cause}"))
    if result.components[-1] > 1:
        notes.append(LogWarning("heading", f"{int(result.components[-1])} heading hypotheses are still alive at the end: "
                                           "the drive has not shown heading (it needs turns or changes of speed)"))
    return notes


def aided_fields(result: AidedResult, options: AidedOptions) -> dict:
    """The answer at the logs' end, the static alignment's keys where they mean the same, plus the
    position, velocity, the sensor and GNSS estimates, the consistency and the claims."""
    e, s = result.euler_deg[-1], result.sigma_deg[-1]
    c = result.coarse
    coarse = euler_deg(c.attitude)
    est = result.estimates
    v = result.verdict
    return {"filter": options.filter, "alignment_mode": "in motion, GNSS-aided",
            "roll_deg": float(e[0]), "pitch_deg": float(e[1]), "heading_deg": float(e[2]),
            "sigma_deg": dict(zip(("roll", "pitch", "heading"), map(float, s))),
            "gyro_bias_deg_h": (est["gyro_bias_rad_s"].value / DEG * 3600).tolist(),
            "gyro_bias_sigma_deg_h": (est["gyro_bias_rad_s"].sigma / DEG * 3600).tolist(),
            "accel_bias_ug": (est["accel_bias_m_s2"].value / UG).tolist(),
            "accel_bias_sigma_ug": (est["accel_bias_m_s2"].sigma / UG).tolist(),
            "gyro_scale_ppm": (est["gyro_scale"].value * 1e6).tolist(),
            "gyro_scale_sigma_ppm": (est["gyro_scale"].sigma * 1e6).tolist(),
            "accel_scale_ppm": (est["accel_scale"].value * 1e6).tolist(),
            "accel_scale_sigma_ppm": (est["accel_scale"].sigma * 1e6).tolist(),
            "gnss_latency_estimated_s": float(est["latency_s"].value[0]),
            "gnss_latency_sigma_s": float(est["latency_s"].sigma[0]),
            "position": dict(zip(("lat_deg", "lon_deg", "height_m"), map(float, result.position))),
            "position_sigma_m": est["position_m"].sigma.tolist(),
            "velocity_ned_m_s": result.velocity_m_s.tolist(), "velocity_sigma_m_s": est["velocity_m_s"].sigma.tolist(),
            "coarse": {"roll_deg": float(coarse[0]), "pitch_deg": float(coarse[1]), "heading_deg": float(coarse[2]),
                       "sigma_deg": dict(zip(("roll", "pitch", "heading"), map(float, c.sigma_deg))),
                       "window_s": [c.start_s, c.end_s], "velocity_change_m_s": c.dv_m_s},
            "heading_hypotheses": {"at_start": int(result.components[0]), "at_end": int(result.components[-1]),
                                   "most": int(result.components.max())},
            "heading_estimated_from_s": c.end_s, "heading_known_1deg_s": v.heading_known_s,
            "heading_claims": [{"from_s": a, "withdrawn_s": b} for a, b in v.claims],
            "consistency": {"consistent": v.consistent, "mean_nis_position": v.mean_position_ratio,
                            "mean_nis_velocity": v.mean_velocity_ratio,
                            "window_bound": float(v.bound.max()) if len(v.bound) else None,
                            "inconsistent_spans": [{"measurement": m, "from_s": sp.start_s, "to_s": sp.end_s,
                                                    "worst": sp.worst} for m, spans in
                                                   (("position", v.position_spans), ("velocity", v.velocity_spans))
                                                   for sp in spans]},
            "grade": options.grade.name, "filter_rate_hz": options.rate_hz,
            "lever_arm_m": list(options.lever), "lever_arm_sigma_m": options.lever_sigma_m,
            "gnss_latency_s": options.latency_s, "known_below_deg": KNOWN_DEG}


def truth_fields(truth, answer: dict) -> dict:
    """The truth's attitude at the log's end and the answer's error against it (deg), where the
    log carries truth (imu.samples.Truth); else nothing."""
    if not truth.has_attitude:
        return {}
    err = wrap_deg(np.array([answer["roll_deg"], answer["pitch_deg"], answer["heading_deg"]])
                   - np.array([truth.roll_deg, truth.pitch_deg, truth.heading_deg]))
    return {"truth_deg": {"roll": truth.roll_deg, "pitch": truth.pitch_deg, "heading": truth.heading_deg},
            "truth_error_deg": dict(zip(("roll", "pitch", "heading"), map(float, err)))}


BESIDE_KEYS = ("roll_deg", "pitch_deg", "heading_deg", "sigma_deg", "heading_known_1deg_s")


def beside_fields(result: AidedResult, options: AidedOptions) -> dict:
    """Another filter's answer on the same logs, shown beside the one used (the Kalman filter's
    beside the ODF's): its attitude, 1 sigma and when heading was known to 1 deg."""
    fields = aided_fields(result, options)
    return {key: fields[key] for key in BESIDE_KEYS}


def disagreement(answer: dict, optimal: dict, name: str) -> LogWarning | None:
    """Where the answer and the optimal filter's on the same logs differ beyond DISAGREE_SIGMAS of
    their difference's 1 sigma: the optimal estimate's error is uncorrelated with the difference
    of the two (the Kalman filter's orthogonality), so Var(x_a - x_k) = P_a - P_k (per angle, at
    least 10 % of P_a: the two filters' different linearization points)."""
    lines = []
    for key, label in (("roll", "roll"), ("pitch", "pitch"), ("heading", "heading")):
        a, k = answer[f"{key}_deg"], optimal[f"{key}_deg"]
        sa, sk = answer["sigma_deg"][key], optimal["sigma_deg"][key]
        diff = float(wrap_deg(a - k))
        sd = math.sqrt(max(sa * sa - sk * sk, 0.1 * sa * sa))
        if abs(diff) > DISAGREE_SIGMAS * sd:
            lines.append(f"{label} {diff:+.3g} deg ({abs(diff) / sd:.1f} sigma of the difference)")
    if not lines:
        return None
    return LogWarning("filters disagree", f"the {name} and the Kalman filter on the same logs differ: " + "; ".join(lines)
                      + ": one of them cannot be trusted")


def log_fields(imu, gnss, result: AidedResult, answer: dict, checked=None) -> dict:
    """What the answer was computed from: the IMU log's source and clock, the GNSS log's (its fixes,
    those used, where their sigma came from, the time relation found) and, where the IMU log
    carries truth, the error against it."""
    dt = np.diff(imu.time_s)
    out = {**truth_fields(imu.truth, answer), "source": imu.source,
           "imu": {"samples": imu.samples, "span_s": [float(imu.time_s[0]), float(imu.time_s[-1])],
                   "rate_hz": float(1.0 / np.mean(dt)), "interval_s": [float(dt.min()), float(dt.max())]},
           "gnss": {"source": gnss.source, "fixes": gnss.fixes, "fixes_used": result.fixes_used,
                    "sigma_source": gnss.sigma_source, "span_s": [float(gnss.time_s[0]), float(gnss.time_s[-1])]}}
    if checked is not None and checked.clock.lag_s is not None:
        out["gnss"]["clock_match"] = {"lag_s": checked.clock.lag_s, "correlation": checked.clock.match,
                                      "prominence": checked.clock.prominence}
    return out
