"""Stationary IMU logs with truth, in the three formats :mod:`.log` reads.

The vehicle stands still at a known place and attitude, so the body turns with the Earth
only: the ideal gyro reads w_b = C_bn w_ie,n and the ideal accelerometer f_b = C_bn (0, 0,
-g) (normal gravity), both constant in the body frame, and their increments over an
interval T are exactly w_b T and f_b T.  To these the grade's errors are added per axis:
a turn-on bias drawn once (1 sigma of the grade; a first-order Gauss-Markov process where
the grade gives a correlation time) and white noise of the grade's density (ARW, VRW):
a rate sample is the interval's mean rate, noise 1 sigma density / rt-T; an increment
sample its integral, density * rt-T.  The tests check the ideal readings against
python-ins' ``sim.generate_imu``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError
from ..model.checks import check_int, check_number, output_folder
from ..model.earth import check_latitude, earth_rate_ned_vector, normal_gravity
from .grade import Grade
from .log import FORMATS, SENSOR_TYPES, TRUTH_SUFFIX

DEG = np.pi / 180.0


@dataclass(frozen=True)
class StationaryTrajectory:
    """Where and how the vehicle stands: geodetic place (deg, m) and attitude (deg; ZYX
    Euler angles of body FRD against NED, heading clockwise from north)."""

    lat_deg: float
    lon_deg: float
    height_m: float
    roll_deg: float
    pitch_deg: float
    heading_deg: float

    def __post_init__(self) -> None:
        check_latitude(self.lat_deg, "--lat-deg")
        check_number(self.lon_deg, "--lon-deg", minimum=-180, maximum=360)
        check_number(self.height_m, "--height-m", minimum=-500, maximum=20_000)
        check_number(self.roll_deg, "--roll-deg", minimum=-180, maximum=180)
        check_number(self.pitch_deg, "--pitch-deg", minimum=-89, maximum=89)
        check_number(self.heading_deg, "--heading-deg", minimum=-360, maximum=360)

    @property
    def attitude(self) -> Rotation:
        """C_nb, body -> NED."""
        return Rotation.from_euler("ZYX", [self.heading_deg, self.pitch_deg, self.roll_deg], degrees=True)

    def ideal_rates(self) -> tuple[np.ndarray, np.ndarray]:
        """(w_b rad/s, f_b m/s^2), (3,) each: what perfect sensors read."""
        to_body = self.attitude.inv()
        w_b = to_body.apply(earth_rate_ned_vector(self.lat_deg))
        f_b = to_body.apply(np.array([0.0, 0.0, -normal_gravity(self.lat_deg, self.height_m)]))
        return w_b, f_b


def stationary_draws(count: int, seed: int):
    """(index, StationaryTrajectory) for ``count`` seeded places and attitudes: both hemispheres
    (|lat| 10 to 65 deg), headings in all four quadrants in turn, roll and pitch within 5 deg."""
    rng = np.random.default_rng(seed)
    for i in range(count):
        lat = rng.choice([-1, 1]) * rng.uniform(10, 65)
        yield i, StationaryTrajectory(float(lat), float(rng.uniform(-180, 180)), float(rng.uniform(0, 2000)),
                                      float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)),
                                      float(90 * (i % 4) + rng.uniform(0, 90)))


@dataclass(frozen=True)
class SimulatedLog:
    """time_s (N,), gyro and accel (N, 3) body FRD, rates or increments; the biases drawn (SI)."""

    time_s: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    sensor_type: str
    trajectory: StationaryTrajectory
    gyro_bias_rad_s: np.ndarray
    accel_bias_m_s2: np.ndarray


def _bias(rng: np.random.Generator, sigma: float, tau_s: float | None, n: int, dt: float) -> np.ndarray:
    """(n, 3): a random constant, or a Gauss-Markov process with stationary 1 sigma ``sigma``."""
    b0 = rng.normal(0.0, sigma, 3)
    if tau_s is None:
        return np.broadcast_to(b0, (n, 3)).copy()
    a = np.exp(-dt / tau_s)
    w = rng.normal(0.0, sigma * np.sqrt(1 - a * a), (n, 3))
    out = np.empty((n, 3))
    b = b0
    for k in range(n):
        out[k] = b
        b = a * b + w[k]
    return out


def simulate_stationary(trajectory: StationaryTrajectory, grade: Grade, duration_s: float, rate_hz: float,
                        seed: int, sensor_type: str = "rate") -> SimulatedLog:
    check_number(duration_s, "--duration-s", minimum=0, strict=True)
    check_number(rate_hz, "--rate-hz", minimum=0, strict=True)
    check_int(seed, "--seed", minimum=0)
    if sensor_type not in SENSOR_TYPES:
        raise InputError(f"--sensor-type: {sensor_type!r} is not one of {list(SENSOR_TYPES)}")
    n = int(round(duration_s * rate_hz)) + 1
    dt = 1.0 / rate_hz
    rng = np.random.default_rng(seed)
    w_b, f_b = trajectory.ideal_rates()
    gyro_bias = _bias(rng, grade.gyro_bias_rad_s, grade.gyro_bias_tau_s, n, dt)
    accel_bias = _bias(rng, grade.accel_bias_m_s2, grade.accel_bias_tau_s, n, dt)
    gyro_noise = rng.standard_normal((n, 3)) * grade.arw_rad_rt_s
    accel_noise = rng.standard_normal((n, 3)) * grade.vrw_m_s_rt_s
    if sensor_type == "rate":
        gyro = w_b + gyro_bias + gyro_noise / np.sqrt(dt)
        accel = f_b + accel_bias + accel_noise / np.sqrt(dt)
    else:
        gyro = (w_b + gyro_bias) * dt + gyro_noise * np.sqrt(dt)
        accel = (f_b + accel_bias) * dt + accel_noise * np.sqrt(dt)
    return SimulatedLog(np.arange(n) * dt, gyro, accel, sensor_type, trajectory, gyro_bias[0], accel_bias[0])


# ---------------------------------------------------------------- writers
def truth_record(log: SimulatedLog, grade: Grade, seed: int) -> dict:
    t = log.trajectory
    return {"roll_deg": t.roll_deg, "pitch_deg": t.pitch_deg, "heading_deg": t.heading_deg % 360.0,
            "lat_deg": t.lat_deg, "lon_deg": t.lon_deg, "height_m": t.height_m,
            "gyro_bias_body_deg_h": (log.gyro_bias_rad_s / DEG * 3600).tolist(),
            "accel_bias_body_ug": (log.accel_bias_m_s2 / 9.80665e-6).tolist(),
            "grade": asdict(grade), "seed": seed, "sensor_type": log.sensor_type}


def write_log(log: SimulatedLog, fmt: str, out: str | Path, grade: Grade, seed: int) -> Path:
    """Write ``log`` as ``fmt`` (csv, gnss-ins-sim, psins) at ``out`` (a file, or a folder for
    gnss-ins-sim); csv and psins get the truth beside them in ``<out>.truth.json``."""
    if fmt not in FORMATS[1:]:
        raise InputError(f"--format: {fmt!r} is not one of {list(FORMATS[1:])}")
    out = Path(out)
    truth = truth_record(log, grade, seed)
    if fmt == "gnss-ins-sim":
        if log.sensor_type != "rate":
            raise InputError("--sensor-type: gnss-ins-sim logs hold rates")
        folder = output_folder(out, "--out")
        rates = log.gyro / DEG
        n = len(log.time_s)
        t = log.trajectory
        files = {"time.csv": ("time (sec)", log.time_s[:, None]),
                 "gyro-0.csv": ("gyro_x (deg/s),gyro_y (deg/s),gyro_z (deg/s)", rates),
                 "accel-0.csv": ("accel_x (m/s^2),accel_y (m/s^2),accel_z (m/s^2)", log.accel),
                 "ref_att_euler.csv": ("ref_Yaw (deg),ref_Pitch (deg),ref_Roll (deg)",
                                       np.tile([t.heading_deg, t.pitch_deg, t.roll_deg], (n, 1))),
                 "ref_pos.csv": ("ref_pos_lat (deg),ref_pos_lon (deg),ref_pos_alt (m)",
                                 np.tile([t.lat_deg, t.lon_deg, t.height_m], (n, 1)))}
        for name, (header, data) in files.items():
            np.savetxt(folder / name, data, delimiter=",", header=header, comments="", fmt="%.18e")
        return folder
    output_folder(out.parent if str(out.parent) else Path("."), "--out")
    if out.is_dir():
        raise InputError(f"--out: {str(out)!r} is a folder; --format {fmt} writes a file")
    if fmt == "csv":
        unit = ("rad/s", "m/s^2") if log.sensor_type == "rate" else ("rad", "m/s")
        header = ",".join(["time (s)"] + [f"gyro_{a} ({unit[0]})" for a in "xyz"] + [f"accel_{a} ({unit[1]})" for a in "xyz"])
        np.savetxt(out, np.column_stack([log.time_s, log.gyro, log.accel]), delimiter=",", header=header, comments="",
                   fmt="%.17g")
    else:
        if log.sensor_type != "increment":
            raise InputError("--sensor-type: the PSINS array holds increments; give --sensor-type increment")
        frd_to_rfu = lambda v: np.column_stack([v[:, 1], v[:, 0], -v[:, 2]])  # noqa: E731
        table = np.column_stack([frd_to_rfu(log.gyro), frd_to_rfu(log.accel), log.time_s])
        if out.suffix.lower() == ".npy":
            np.save(out, table)
        elif out.suffix.lower() == ".mat":
            from scipy.io import savemat

            savemat(out, {"imu": table})
        else:
            np.savetxt(out, table, fmt="%.17g")
    Path(str(out) + TRUTH_SUFFIX).write_text(json.dumps(truth, indent=2))
    return out
