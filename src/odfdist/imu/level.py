"""A sensor that cannot find north, levelled (:func:`level_alignment`): roll and pitch from the mean
specific force, the gyro bias from the mean rate (over every still span of a log that stops and
goes), the heading only where one is given."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..model.earth import EARTH_RATE_RAD_S
from .fine import angle_error_deg
from .inspect import Inspection
from .log import ImuLog
from .options import DEG_H, AlignmentOptions


@dataclass(frozen=True)
class LevelAlignment:
    """What a sensor that cannot find north gives at rest: roll, pitch (deg) from the mean specific
    force over the whole log, with 1 sigma from the accelerometer bias and the measured noise; the
    heading (deg) only where supplied (``heading_source``; else None and ``heading_reason``); the
    gyro bias (body FRD, deg/h) as the mean rate less the Earth rate's known part, with its 1 sigma
    (the Earth rate's horizontal part in an unknown direction where no heading is supplied)."""

    euler_deg: np.ndarray              # (3,), heading NaN where none
    sigma_deg: np.ndarray              # (3,)
    heading_source: str | None
    heading_reason: str | None
    gyro_bias_body_deg_h: np.ndarray
    gyro_bias_sigma_deg_h: np.ndarray
    window_s: float


def level_angles_deg(f_b: np.ndarray) -> np.ndarray:
    """(roll, pitch) deg from a specific force f_b (3,) at rest: f_b = (g sin pitch, -g cos pitch sin roll,
    -g cos pitch cos roll) for ZYX angles."""
    return np.degrees([np.arctan2(-f_b[1], -f_b[2]), np.arctan2(f_b[0], np.hypot(f_b[1], f_b[2]))])


def level_alignment(log: ImuLog, options: AlignmentOptions, inspection: Inspection,
                    other_spans: tuple[ImuLog, ...] = ()) -> LevelAlignment:
    """Roll and pitch over ``log``; the gyro bias over it and, without a heading, over
    ``other_spans`` too (the log's other still spans, :class:`StillChoice`: the same sensor since
    power-on at other attitudes), each span's mean rate less the Earth rate's vertical part along its
    own up, weighted by its length; its 1 sigma the white noise over all of them and the horizontal
    Earth rate's share not reduced (the spans' headings are unknown: it may be the same in each)."""
    gyro, accel = log.rates()
    T = log.duration_s
    f_b, w_b = accel.mean(axis=0), gyro.mean(axis=0)
    grade = inspection.grade
    roll_pitch = level_angles_deg(f_b)
    J = np.empty((2, 3))
    for i in range(3):
        d = np.zeros(3)
        d[i] = 1e-4
        J[:, i] = angle_error_deg(level_angles_deg(f_b + d), level_angles_deg(f_b - d)) / 2e-4
    f_var = grade.accel_bias_m_s2 ** 2 + grade.vrw_m_s_rt_s ** 2 / T
    level_sigma = np.sqrt(np.diag(J @ J.T) * f_var)
    noise_cov = np.eye(3) * grade.arw_rad_rt_s ** 2 / T
    lat = inspection.lat_deg
    w_n = inspection.place.earth_rate_ned_rad_s
    if options.heading_deg is None:
        biases, horizontal_sd, lengths = [], [], []
        for span in (log, *other_spans):
            g_s, a_s = span.rates()
            up = a_s.mean(axis=0) / np.linalg.norm(a_s.mean(axis=0))
            biases.append(g_s.mean(axis=0) - EARTH_RATE_RAD_S * np.sin(np.radians(lat)) * up)
            horizontal_sd.append(np.sqrt(np.clip(np.diag(
                (EARTH_RATE_RAD_S * np.cos(np.radians(lat))) ** 2 / 2 * (np.eye(3) - np.outer(up, up))), 0, None)))
            lengths.append(span.duration_s)
        weights = np.array(lengths) / sum(lengths)
        bias = weights @ np.array(biases)
        bias_cov = np.eye(3) * grade.arw_rad_rt_s ** 2 / sum(lengths) + np.diag((weights @ np.array(horizontal_sd)) ** 2)
        heading, heading_sigma, source = np.nan, np.nan, None
        reason = (f"the gyros cannot find north: heading limit {inspection.gyro.heading_limit_deg(lat):.3g} deg (gyro "
                  f"bias {inspection.gyro.bias_rad_s / DEG_H:.4g} deg/h against the Earth "
                  f"rate's {EARTH_RATE_RAD_S * np.cos(np.radians(lat)) / DEG_H:.4g} deg/h horizontal part); give "
                  "`heading_deg` from a magnetometer or a survey")
    else:
        heading, heading_sigma = options.heading_deg % 360.0, options.heading_sigma_deg
        source, reason = "given (`heading_deg`)", None

        def earth_in_body(h_deg: float) -> np.ndarray:
            return Rotation.from_euler("ZYX", [h_deg, roll_pitch[1], roll_pitch[0]], degrees=True).inv().apply(w_n)

        bias = w_b - earth_in_body(heading)
        dh = (earth_in_body(heading + 1e-3) - earth_in_body(heading - 1e-3)) / 2e-3
        bias_cov = noise_cov + np.outer(dh, dh) * heading_sigma ** 2
    return LevelAlignment(np.array([roll_pitch[0], roll_pitch[1], heading]),
                          np.array([level_sigma[0], level_sigma[1], heading_sigma]), source, reason,
                          bias / DEG_H, np.sqrt(np.diag(bias_cov)) / DEG_H, T)
