"""The in-motion alignment's JSON fields (``align --gnss`` and a moving-base run's report): the
static alignment's keys where they mean the same, plus the position, velocity, both biases and
the moments heading converged."""

from __future__ import annotations

from scipy.spatial.transform import Rotation

from ..model.units import DEG, UG
from .aided import AidedOptions, AidedResult
from .coarse import euler_deg
from .fine import angle_error_deg


def aided_fields(result: AidedResult, options: AidedOptions) -> dict:
    """The answer at the logs' end, the static alignment's keys where they mean the same, plus the
    position, velocity, both biases and the moments heading converged."""
    e, s = result.euler_deg[-1], result.sigma_deg[-1]
    c = result.coarse
    coarse = euler_deg(Rotation.from_matrix(c.attitude))
    return {"filter": options.filter, "alignment_mode": "in motion, GNSS-aided",
            "roll_deg": float(e[0]), "pitch_deg": float(e[1]), "heading_deg": float(e[2]),
            "sigma_deg": dict(zip(("roll", "pitch", "heading"), map(float, s))),
            "gyro_bias_deg_h": (result.gyro_bias_rad_s / DEG * 3600).tolist(),
            "gyro_bias_sigma_deg_h": (result.gyro_bias_sigma_rad_s / DEG * 3600).tolist(),
            "accel_bias_ug": (result.accel_bias_m_s2 / UG).tolist(),
            "accel_bias_sigma_ug": (result.accel_bias_sigma_m_s2 / UG).tolist(),
            "position": dict(zip(("lat_deg", "lon_deg", "height_m"), map(float, result.position))),
            "position_sigma_m": result.position_sigma_m.tolist(),
            "velocity_ned_m_s": result.velocity_m_s.tolist(), "velocity_sigma_m_s": result.velocity_sigma_m_s.tolist(),
            "coarse": {"roll_deg": float(coarse[0]), "pitch_deg": float(coarse[1]), "heading_deg": float(coarse[2]),
                       "sigma_deg": dict(zip(("roll", "pitch", "heading"), map(float, c.sigma_deg))),
                       "window_s": [c.start_s, c.end_s], "velocity_change_m_s": c.dv_m_s},
            "heading_claimed_from_s": c.end_s, "heading_known_1deg_s": result.heading_known_s,
            "heading_at_final_sigma_s": result.heading_final_s,
            "grade": options.grade.name, "filter_rate_hz": options.rate_hz,
            "lever_arm_m": list(options.lever_arm_m), "gnss_latency_s": options.latency_s}


def truth_fields(truth, answer: dict) -> dict:
    """The truth's attitude at the log's end and the answer's error against it (deg), where the
    log carries truth (imu.samples.Truth); else nothing."""
    if not truth.has_attitude:
        return {}
    err = angle_error_deg([answer["roll_deg"], answer["pitch_deg"], answer["heading_deg"]],
                          [truth.roll_deg, truth.pitch_deg, truth.heading_deg])
    return {"truth_deg": {"roll": truth.roll_deg, "pitch": truth.pitch_deg, "heading": truth.heading_deg},
            "truth_error_deg": dict(zip(("roll", "pitch", "heading"), map(float, err)))}


BESIDE_KEYS = ("roll_deg", "pitch_deg", "heading_deg", "sigma_deg", "heading_known_1deg_s")


def beside_fields(result: AidedResult, options: AidedOptions) -> dict:
    """Another filter's answer on the same logs, shown beside the one used (the Kalman filter's
    beside the ODF's): its attitude, 1 sigma and when heading was known to 1 deg."""
    fields = aided_fields(result, options)
    return {key: fields[key] for key in BESIDE_KEYS}


def log_fields(imu, gnss, result: AidedResult, answer: dict) -> dict:
    """What the answer was computed from: the IMU log's source, the GNSS log's (its fixes, those
    used, where their sigma came from) and, where the IMU log carries truth, the error against it."""
    return {**truth_fields(imu.truth, answer), "source": imu.source,
            "gnss": {"source": gnss.source, "fixes": gnss.fixes, "fixes_used": result.fixes_used,
                     "sigma_source": gnss.sigma_source}}
