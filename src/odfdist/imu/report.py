"""The alignment's JSON report: the estimate, what it was run on (log, place, grade, coarse
alignment, limits), the noise by axis in the field's units, the inspection and the truth errors."""

from __future__ import annotations

import numpy as np

from .allan import NoiseReport
from .fine import angle_error_deg, attitude_from_estimate, biases, static_limits_deg
from .inspect import Inspection
from .log import ImuLog
from .options import NOISE_UNITS
from .prepare import Prepared
from .strapdown import Mechanization


def estimate_fields(prepared: Prepared, x: np.ndarray, P: np.ndarray, k: int,
                    mechanization: Mechanization | None = None) -> dict:
    """The answer at step k from an estimate x (10,) and its actual covariance P (10, 10), natural
    units: roll/pitch/heading (deg) with 1 sigma, gyro drift NED (deg/h) and accel bias NE (ug)."""
    a = attitude_from_estimate(prepared, x, P, k, mechanization)
    gyro, gyro_sd, accel, accel_sd = biases(x, P)
    return {"roll_deg": float(a.euler_deg[0]), "pitch_deg": float(a.euler_deg[1]),
            "heading_deg": float(a.euler_deg[2]),
            "sigma_deg": dict(zip(("roll", "pitch", "heading"), map(float, a.sigma_deg))),
            "gyro_drift_ned_deg_h": gyro.tolist(), "gyro_drift_sigma_deg_h": gyro_sd.tolist(),
            "accel_bias_ne_ug": accel.tolist(), "accel_bias_sigma_ug": accel_sd.tolist()}


def context_fields(prepared: Prepared) -> dict:
    """What the alignment was run on: the log, the place, the grade, the coarse alignment, the limits."""
    log, c = prepared.log, prepared.coarse.euler_deg
    return {"coarse": {"roll_deg": float(c[0]), "pitch_deg": float(c[1]), "heading_deg": float(c[2]),
                       "sigma_deg": dict(zip(("roll", "pitch", "heading"), map(float, prepared.coarse_sigma_deg))),
                       "window_s": prepared.coarse.window_s},
            "limits_deg": static_limits_deg(prepared), "gyrocompass": prepared.grade.can_gyrocompass(prepared.lat_deg),
            **log_fields(log),
            "place": {"lat_deg": prepared.place.lat_deg, "lon_deg": prepared.place.lon_deg,
                      "height_m": prepared.place.height_m,
                      "lat_source": prepared.inspection.lat_source},
            "grade": prepared.grade.name, "grade_source": prepared.inspection.grade_source,
            "still": prepared.still.to_dict() if prepared.still is not None else None,
            "filter_steps": prepared.steps,
            "filter_rate_hz": 1 / prepared.mechanization.period_s, "alignment": prepared.options.loop, "alignment_mode": "gyrocompass",
            "coarse_method": prepared.coarse.method,
            **inspection_fields(prepared.inspection),
            "zupt_sigma_m_s": {"value": prepared.zupt_sigma_m_s, "source": prepared.zupt_source},
            "warnings": [w.to_dict() for w in prepared.warnings]}


def log_fields(log: ImuLog) -> dict:
    """What was read: samples, length (s), rate (Hz), format, sensor type, where from."""
    fields = {"samples": log.samples, "duration_s": log.duration_s, "log_rate_hz": 1 / log.dt_s, "format": log.format,
              "sensor_type": log.sensor_type, "source": log.source}
    if log.frame is not None:
        fields["frame"] = log.frame
    declared = log.declared_noise
    if declared is not None:
        fields["declared_noise"] = {
            "gyro_arw_deg_rt_h": None if declared.gyro is None else declared.white_sigma("gyro") * NOISE_UNITS["white"][1][1],
            "accel_vrw_ug_rt_hz": None if declared.accel is None else declared.white_sigma("accel") * NOISE_UNITS["white"][0][1],
            "gyro_covariance_rad2_s2": None if declared.gyro is None else declared.gyro.tolist(),
            "accel_covariance_m2_s4": None if declared.accel is None else declared.accel.tolist()}
    return fields


def noise_fields(noise: NoiseReport) -> dict:
    """Per axis: every fitted term (SI and the field's units) and the tau range it came from."""
    out = {}
    for axis in noise.axes:
        gyro = axis.axis.startswith("gyro")
        terms = {}
        for name, term in axis.terms.items():
            terms[name] = {"value_si": term.value, "value": term.value * NOISE_UNITS[name][gyro][1],
                           "unit": NOISE_UNITS[name][gyro][0],
                           "tau_range_s": None if term.tau_range_s is None else list(term.tau_range_s)}
        out[axis.axis] = terms
    return out


#: term -> (accel (unit, factor from SI), gyro (unit, factor from SI))


def inspection_fields(inspection: Inspection) -> dict:
    m = inspection.motion
    return {"noise": noise_fields(inspection.noise), "figures": inspection.figures,
            "disturbance": {"rms_rate_deg_s": m.rms_rate_deg_s, "rms_velocity_m_s": m.rms_velocity_m_s,
                            "spans": [s.to_dict() for s in m.spans],
                            "motion_limits": [limit.to_dict() for limit in m.limits]},
            "gyro_ratio_to_earth_rate": inspection.gyro.ratio}


def truth_error_fields(prepared: Prepared, fields: dict) -> dict | None:
    """{roll, pitch, heading} error against the log's truth, deg, or None without truth."""
    t = prepared.log.truth
    if not t.has_attitude:
        return None
    err = angle_error_deg([fields["roll_deg"], fields["pitch_deg"], fields["heading_deg"]],
                          [t.roll_deg, t.pitch_deg, t.heading_deg])
    return dict(zip(("roll", "pitch", "heading"), map(float, err)))
