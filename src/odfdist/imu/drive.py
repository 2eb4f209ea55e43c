"""Driven trajectories with truth: a vehicle on a level road, its IMU readings and its GNSS log.

A profile is a list of segments, each a duration, s, a forward acceleration, m/s^2, and a turn
rate, deg/s (clockwise seen from above, about the body's down axis), held over the segment.
The vehicle keeps level (roll = pitch = 0), so with speed u and heading psi (from north,
clockwise), both integrated exactly from the piecewise-constant controls,

    v_n = u (cos psi, sin psi, 0),      dv_n/dt = a (cos psi, sin psi, 0) + u r (-sin psi, cos psi, 0),

and the position follows by Simpson's rule over each sample interval (lat, lon, height on
WGS-84; the height stays that of the start).  The ideal readings are the local-navigation-frame
equations solved for the sensors (Groves, *Principles of GNSS, Inertial, and Multisensor
Integrated Navigation Systems*, 2nd ed., eqs. 5.37 and 5.53):

    w_ib^b = (0, 0, r) + C_nb^T (w_ie^n + w_en^n),
    f^b    = C_nb^T (dv_n/dt + (2 w_ie^n + w_en^n) x v_n - g_n),

with w_en^n = (v_E / (N + h), -v_N / (M + h), -v_E tan L / (N + h)) and normal gravity.  The
grade's errors are added as for a stationary log (:mod:`.simulate`); the GNSS log samples the
truth at its own rate, plus white noise of the sigmas it states.  The tests check the ideal
readings against python-ins' ``sim.generate_imu`` (an independent differentiation of the same
trajectory).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError
from ..model.checks import check_int, check_number
from ..model.earth import EARTH_RATE_RAD_S, check_latitude, normal_gravity_along, principal_radii_m
from ..model.units import DEG, UG
from .gnss import GnssLog
from .grade import Grade
from .samples import ImuLog, Truth
from .simulate import _bias


@dataclass(frozen=True)
class Segment:
    """duration_s, s; accel_m_s2, forward, m/s^2; turn_deg_s, clockwise about the body's down axis."""

    duration_s: float
    accel_m_s2: float = 0.0
    turn_deg_s: float = 0.0


def _car() -> tuple[Segment, ...]:
    """About five minutes: at rest, away, a right turn, braking to a stop, away again, a left turn,
    a slalom, a stop."""
    return (Segment(20.0), Segment(5.0, 2.0), Segment(25.0), Segment(10.0, 0.0, 9.0), Segment(30.0),
            Segment(5.0, -2.0), Segment(10.0), Segment(6.0, 2.5), Segment(20.0), Segment(12.0, 0.0, -7.5),
            Segment(30.0), Segment(8.0, 0.0, 6.0), Segment(8.0, 0.0, -6.0), Segment(40.0, 0.0),
            Segment(15.0, 0.0, 6.0), Segment(30.0), Segment(7.5, -2.0), Segment(20.0))


def _figure_eight() -> tuple[Segment, ...]:
    """Away to 10 m/s, a full circle to the right and one to the left (18 deg/s, 20 s each), a stop."""
    return (Segment(10.0), Segment(5.0, 2.0), Segment(20.0, 0.0, 18.0), Segment(20.0, 0.0, -18.0),
            Segment(5.0, -2.0), Segment(10.0))


def _straight() -> tuple[Segment, ...]:
    """Away to 15 m/s, then five minutes straight at constant speed."""
    return (Segment(10.0), Segment(7.5, 2.0), Segment(300.0))


def _stop_and_go() -> tuple[Segment, ...]:
    """Five minutes of traffic on one straight road: away, a stop, away again, a crawl, with no turn
    at all (heading shows only while the speed changes; the stops show the gyros' biases)."""
    stint = (Segment(5.0, 2.0), Segment(15.0), Segment(5.0, -2.0), Segment(12.0))
    return (Segment(10.0),) + stint * 3 + (Segment(4.0, 0.5), Segment(40.0), Segment(4.0, -0.5), Segment(15.0),
                                           Segment(6.0, 2.0), Segment(60.0), Segment(6.0, -2.0), Segment(20.0))


GNSS_SUFFIX = ".gnss.csv"   # imu-sim --drive writes the GNSS log beside the IMU log
PROFILES = {"car": _car, "figure-eight": _figure_eight, "straight": _straight, "stop-and-go": _stop_and_go}


def profile(name: str) -> tuple[Segment, ...]:
    """A named profile's segments (PROFILES)."""
    if name not in PROFILES:
        raise InputError(f"`profile`: {name!r} is not one of {list(PROFILES)}")
    return PROFILES[name]()


@dataclass(frozen=True)
class DriveTruth:
    """The trajectory at each IMU sample: time_s (N,); lat_deg, lon_deg, height_m (N,);
    vel_ned_m_s (N, 3); euler_deg (N, 3) roll, pitch, heading in [0, 360); gyro_rad_s and
    accel_m_s2 (N, 3) the ideal body FRD readings."""

    time_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    height_m: np.ndarray
    vel_ned_m_s: np.ndarray
    euler_deg: np.ndarray
    gyro_rad_s: np.ndarray
    accel_m_s2: np.ndarray


def drive_truth(segments, rate_hz: float, lat_deg: float, lon_deg: float = 0.0, height_m: float = 0.0,
                heading_deg: float = 0.0) -> DriveTruth:
    """The trajectory of ``segments`` (:class:`Segment`) sampled at ``rate_hz``, from rest at the
    place and heading given (deg, m); the module docstring has the equations."""
    check_number(rate_hz, "`rate_hz`", minimum=0, strict=True)
    check_latitude(lat_deg, "`lat_deg`")
    dt = 1.0 / rate_hz
    counts = [int(round(s.duration_s * rate_hz)) for s in segments]
    if any(c < 1 for c in counts):
        raise InputError(f"`segments`: every duration must be at least one sample ({dt} s)")
    accel = np.concatenate([np.full(c, s.accel_m_s2) for s, c in zip(segments, counts)])
    turn = np.concatenate([np.full(c, s.turn_deg_s * DEG) for s, c in zip(segments, counts)])
    n = len(accel) + 1
    speed = np.concatenate([[0.0], np.cumsum(accel * dt)])
    if speed.min() < -1e-9:
        raise InputError("`segments`: the speed goes below zero (the vehicle drives forward only)")
    speed = np.maximum(speed, 0.0)
    psi = heading_deg * DEG + np.concatenate([[0.0], np.cumsum(turn * dt)])
    # the controls of each interval held to its end (the last sample's rates: the last interval's)
    a_k = np.append(accel, accel[-1] if len(accel) else 0.0)
    r_k = np.append(turn, turn[-1] if len(turn) else 0.0)
    heading = np.column_stack([np.cos(psi), np.sin(psi), np.zeros(n)])
    across = np.column_stack([-np.sin(psi), np.cos(psi), np.zeros(n)])
    vel = speed[:, None] * heading
    vel_dot = a_k[:, None] * heading + (speed * r_k)[:, None] * across
    # Simpson over each interval: the midpoint's speed and heading are exact (linear in the interval)
    mid = 0.5 * (speed[1:] + speed[:-1])[:, None] * np.column_stack([np.cos(0.5 * (psi[1:] + psi[:-1])),
                                                                      np.sin(0.5 * (psi[1:] + psi[:-1]))])
    step_ne = dt / 6.0 * (vel[:-1, :2] + 4.0 * mid + vel[1:, :2])
    lat = np.empty(n)
    lon = np.empty(n)
    lat[0], lon[0] = lat_deg * DEG, lon_deg * DEG
    for k in range(n - 1):   # radii at the interval's start: metres to radians, to well under a millimetre
        m_h, n_h = principal_radii_m(np.degrees(lat[k]), height_m)
        lat[k + 1] = lat[k] + step_ne[k, 0] / m_h
        lon[k + 1] = lon[k] + step_ne[k, 1] / (n_h * np.cos(lat[k]))
    h = np.full(n, float(height_m))
    m_h, n_h = principal_radii_m(np.degrees(lat), h)
    w_ie = EARTH_RATE_RAD_S * np.column_stack([np.cos(lat), np.zeros(n), -np.sin(lat)])
    w_en = np.column_stack([vel[:, 1] / n_h, -vel[:, 0] / m_h, -vel[:, 1] * np.tan(lat) / n_h])
    g_n = np.column_stack([np.zeros(n), np.zeros(n), normal_gravity_along(lat, h)])
    C_nb = Rotation.from_euler("z", psi[:, None])
    gyro = np.column_stack([np.zeros(n), np.zeros(n), r_k]) + C_nb.inv().apply(w_ie + w_en)
    accel_b = C_nb.inv().apply(vel_dot + np.cross(2.0 * w_ie + w_en, vel) - g_n)
    euler = np.column_stack([np.zeros(n), np.zeros(n), np.degrees(psi) % 360.0])
    return DriveTruth(np.arange(n) * dt, np.degrees(lat), np.degrees(lon), h, vel, euler, gyro, accel_b)


@dataclass(frozen=True)
class Receiver:
    """What a real GNSS receiver does beyond white noise: lever_arm_m (3,) its antenna from the IMU,
    body FRD, m (the fixes are the antenna's); latency_s: its tags late by this against the fix's
    epoch, s; clock_offset_s: its clock ahead of the IMU's by this, s (both only move the tags);
    outages: spans (start_s, end_s) without fixes; position_tau_s: its position error a first-order
    Gauss-Markov process of this correlation time (the sigma stated), s (None: white)."""

    lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    latency_s: float = 0.0
    clock_offset_s: float = 0.0
    outages: tuple[tuple[float, float], ...] = ()
    position_tau_s: float | None = None

    def __post_init__(self) -> None:
        if len(self.lever_arm_m) != 3:
            raise InputError(f"`lever_arm_m`: {len(self.lever_arm_m)} number(s) given, three needed (X,Y,Z, m)")
        for v in self.lever_arm_m:
            check_number(v, "`lever_arm_m`")
        check_number(self.latency_s, "`latency_s`")
        check_number(self.clock_offset_s, "`gnss_clock_offset_s`")
        for span in self.outages:
            if len(span) != 2 or not span[0] < span[1]:
                given = ",".join(f"{float(v):g}" for v in span)
                raise InputError(f"`outages`: {given} is not a span START,END with START < END (s)")
        if self.position_tau_s is not None:
            check_number(self.position_tau_s, "`position_tau_s`", minimum=0, strict=True)


@dataclass(frozen=True)
class SimulatedDrive:
    """An IMU log (rates, body FRD), its GNSS log and the truth; the turn-on biases drawn, SI (3,),
    and the scale factor errors, dimensionless (3,)."""

    imu: ImuLog
    gnss: GnssLog
    truth: DriveTruth
    gyro_bias_rad_s: np.ndarray
    accel_bias_m_s2: np.ndarray
    gyro_scale: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_scale: np.ndarray = field(default_factory=lambda: np.zeros(3))


def simulate_drive(truth: DriveTruth, grade: Grade, seed: int, gnss_rate_hz: float = 5.0,
                   sigma_pos_m: float = 1.0, sigma_vel_m_s: float = 0.05,
                   receiver: Receiver = Receiver()) -> SimulatedDrive:
    """The grade's errors on the ideal readings (a turn-on bias and its in-run random walk, a scale
    factor error per axis, white noise of its densities) and a GNSS log at ``gnss_rate_hz`` (Hz, a
    whole divisor of the IMU's rate) with noise of ``sigma_pos_m`` (m, per axis) and
    ``sigma_vel_m_s`` (m/s), of the antenna, tagged and interrupted as ``receiver`` says."""
    check_int(seed, "`seed`", minimum=0)
    check_number(sigma_pos_m, "`sigma_pos_m`", minimum=0)
    check_number(sigma_vel_m_s, "`sigma_vel_m_s`", minimum=0)
    n = len(truth.time_s)
    dt = float(truth.time_s[1] - truth.time_s[0])
    check_number(gnss_rate_hz, "`gnss_rate_hz`", minimum=0, strict=True)
    every = int(round(1.0 / (gnss_rate_hz * dt)))
    if every < 1 or abs(every * gnss_rate_hz * dt - 1.0) > 1e-9:
        raise InputError(f"`gnss_rate_hz`: {gnss_rate_hz} must divide the IMU's rate {1.0 / dt:g} Hz")
    rng = np.random.default_rng(seed)
    gyro_bias = _bias(rng, grade.gyro_bias_rad_s, grade.gyro_bias_tau_s, n, dt)
    accel_bias = _bias(rng, grade.accel_bias_m_s2, grade.accel_bias_tau_s, n, dt)
    # the in-run walk of each bias, and a scale factor error per axis
    gyro_bias = gyro_bias + np.cumsum(rng.standard_normal((n, 3)), axis=0) * grade.gyro_bias_walk_rad_s_rt_s * np.sqrt(dt)
    accel_bias = accel_bias + np.cumsum(rng.standard_normal((n, 3)), axis=0) * grade.accel_bias_walk_m_s2_rt_s * np.sqrt(dt)
    gyro_scale = rng.standard_normal(3) * grade.gyro_scale
    accel_scale = rng.standard_normal(3) * grade.accel_scale
    gyro = (1.0 + gyro_scale) * truth.gyro_rad_s + gyro_bias + rng.standard_normal((n, 3)) * grade.arw_rad_rt_s / np.sqrt(dt)
    accel = (1.0 + accel_scale) * truth.accel_m_s2 + accel_bias + rng.standard_normal((n, 3)) * grade.vrw_m_s_rt_s / np.sqrt(dt)
    end = truth.euler_deg[-1]
    imu = ImuLog(truth.time_s.copy(), gyro, accel, "rate", "simulated drive", "csv",
                 Truth(float(end[0]), float(end[1]), float(end[2]), float(truth.lat_deg[0]),
                       float(truth.lon_deg[0]), float(truth.height_m[0])))
    idx = np.arange(0, n, every)
    t_fix = truth.time_s[idx]
    keep = np.ones(len(idx), dtype=bool)
    for start, end in receiver.outages:
        keep &= ~((t_fix >= start) & (t_fix <= end))
    m_h, n_h = principal_radii_m(truth.lat_deg[idx], truth.height_m[idx])
    pos_noise = rng.standard_normal((len(idx), 3)) * sigma_pos_m
    if receiver.position_tau_s is not None:   # a Gauss-Markov error of the stated sigma, fix to fix
        a = np.exp(-np.diff(t_fix, prepend=t_fix[0]) / receiver.position_tau_s)
        for k in range(1, len(idx)):
            pos_noise[k] = a[k] * pos_noise[k - 1] + np.sqrt(1.0 - a[k] ** 2) * pos_noise[k]
    C = Rotation.from_euler("ZYX", np.radians(truth.euler_deg[idx][:, ::-1]))
    lever = np.asarray(receiver.lever_arm_m, dtype=float)
    arm_n = C.apply(lever)                                    # the antenna from the IMU, NED, m
    arm_v = C.apply(np.cross(truth.gyro_rad_s[idx], lever))  # its velocity about the IMU (the body's turn)
    offset = pos_noise + arm_n
    gnss = GnssLog("simulated drive", t_fix + receiver.latency_s + receiver.clock_offset_s,
                   truth.lat_deg[idx] + np.degrees(offset[:, 0] / m_h),
                   truth.lon_deg[idx] + np.degrees(offset[:, 1] / (n_h * np.cos(np.radians(truth.lat_deg[idx])))),
                   truth.height_m[idx] - offset[:, 2],
                   truth.vel_ned_m_s[idx] + arm_v + rng.standard_normal((len(idx), 3)) * sigma_vel_m_s,
                   np.full(len(idx), float(sigma_pos_m)), np.full(len(idx), float(sigma_vel_m_s)), "the simulation's")
    gnss = GnssLog.from_table(gnss.source, gnss.table()[keep], gnss.sigma_source)
    return SimulatedDrive(imu, gnss, truth, gyro_bias[0], accel_bias[0], gyro_scale, accel_scale)


def write_drive(drive: SimulatedDrive, out, grade: Grade, seed: int, profile_name: str, fmt: str = "csv",
                axes: str = "frd", receiver: Receiver = Receiver()):
    """Write the drive's IMU csv at ``out`` (rates, in body ``axes``) and its GNSS csv at ``<out>.gnss.csv``, or
    (``fmt`` rosbag) one bag at ``out`` (.bag, .mcap, .db3) with the IMU on /imu/data (FLU), the
    fixes on /fix and the velocity on /fix_velocity; its truth (the attitude at the last sample, the
    start's place, the trajectory's name) at ``<out>.truth.json``; returns the two logs' paths."""
    import json
    from pathlib import Path

    from ..model.checks import output_folder
    from .gnss import write_gnss_csv
    from .log import TRUTH_SUFFIX

    out = Path(out)
    output_folder(out.parent if str(out.parent) else Path("."), "`out`")
    imu = drive.imu
    if fmt == "rosbag":
        from .gnssbag import write_gnss_messages
        from .rosbag import BAG_SUFFIXES, WRITE_EPOCH_NS, write_rosbag

        if out.suffix.lower() not in BAG_SUFFIXES:
            raise InputError(f"`out`: {str(out)!r}: a ROS bag is written as .bag (ROS 1), .mcap or .db3 (rosbag2)")
        write_rosbag(imu, out, extra=lambda writer, store, ros1: write_gnss_messages(
            writer, store, drive.gnss, WRITE_EPOCH_NS, ros1))
        gnss_path = out
    elif fmt == "csv":
        from .samples import from_frd

        header = "time (s),gyro_x (rad/s),gyro_y (rad/s),gyro_z (rad/s),accel_x (m/s^2),accel_y (m/s^2),accel_z (m/s^2)"
        np.savetxt(out, np.column_stack([imu.time_s, from_frd(imu.gyro, axes), from_frd(imu.accel, axes)]), delimiter=",",
                   header=header, comments="", fmt="%.17g")
        gnss_path = write_gnss_csv(drive.gnss, Path(str(out) + GNSS_SUFFIX))
    else:
        raise InputError(f"`fmt`: {fmt!r}: a drive is written as csv or rosbag")
    t = imu.truth
    truth = {"roll_deg": t.roll_deg, "pitch_deg": t.pitch_deg, "heading_deg": t.heading_deg, "lat_deg": t.lat_deg,
             "lon_deg": t.lon_deg, "height_m": t.height_m, "grade": grade.name, "seed": seed, "profile": profile_name,
             "gyro_bias_deg_h": (drive.gyro_bias_rad_s / DEG * 3600).tolist(),
             "accel_bias_ug": (drive.accel_bias_m_s2 / UG).tolist(), "gyro_scale_ppm": (drive.gyro_scale * 1e6).tolist(),
             "accel_scale_ppm": (drive.accel_scale * 1e6).tolist(), "axes": axes,
             "receiver": {"lever_arm_m": list(receiver.lever_arm_m), "latency_s": receiver.latency_s,
                          "clock_offset_s": receiver.clock_offset_s, "outages": [list(o) for o in receiver.outages],
                          "position_tau_s": receiver.position_tau_s}}
    Path(str(out) + TRUTH_SUFFIX).write_text(json.dumps(truth, indent=2))
    return out, gnss_path

