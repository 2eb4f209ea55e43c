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

A :class:`Disturbance` makes the base move as a parked vehicle does: the attitude sways about
its mean (per axis a narrow-band sum of sinusoids about a period, random phases), the IMU sits at
a lever arm r (body, m) from the centre the vehicle sways about, and the mount vibrates (a
band-limited acceleration, Butterworth band-pass of white noise).  Then, with w the body rate
against NED (from the Euler rates), C = C_nb and r fixed in the body,

    gyro  = w + C^T w_ie,    v = C (w x r),    a = C (dw/dt x r + w x (w x r)),
    accel = C^T (a + 2 w_ie x v - g_n) + vibration,

sampled as instantaneous rates (rate logs) or as increments over each interval (increment logs:
the exact rotation vector between the sampled attitudes, the trapezoid of the specific force).
The truth of a disturbed log is its attitude at the last sample (where the alignment ends).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError
from ..model.checks import check_int, check_number, output_folder
from ..model.earth import Place, check_latitude
from ..model.units import DEG
from .grade import Grade
from .log import SENSOR_TYPES, TRUTH_SUFFIX, WRITABLE_FORMATS, ImuLog, from_frd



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
        check_latitude(self.lat_deg, "`lat_deg`")
        check_number(self.lon_deg, "`lon_deg`", minimum=-180, maximum=360)
        check_number(self.height_m, "`height_m`", minimum=-500, maximum=20_000)
        check_number(self.roll_deg, "`roll_deg`", minimum=-180, maximum=180)
        check_number(self.pitch_deg, "`pitch_deg`", minimum=-89, maximum=89)
        check_number(self.heading_deg, "`heading_deg`", minimum=-360, maximum=360)

    @cached_property
    def place(self) -> Place:
        """Where it stands, with its gravity and Earth rate (computed once per trajectory)."""
        return Place(self.lat_deg, self.lon_deg, self.height_m)

    @property
    def attitude(self) -> Rotation:
        """C_nb, body -> NED."""
        return Rotation.from_euler("ZYX", [self.heading_deg, self.pitch_deg, self.roll_deg], degrees=True)

    def ideal_rates(self) -> tuple[np.ndarray, np.ndarray]:
        """(w_b rad/s, f_b m/s^2), (3,) each: what perfect sensors read."""
        to_body, place = self.attitude.inv(), self.place
        w_b = to_body.apply(place.earth_rate_ned_rad_s)
        f_b = to_body.apply(-place.gravity_ned_m_s2)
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
class Disturbance:
    """sway_deg (3,) amplitude of roll, pitch, heading sway (deg, peak of each component sum's rms *
    rt-2); sway_period_s (3,) their central periods; lever_arm_m (3,) body FRD from the sway centre
    to the IMU; vibration_m_s2: rms of the mount's band-limited acceleration per sample, in
    vibration_band_hz (lo, hi)."""

    sway_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sway_period_s: tuple[float, float, float] = (3.0, 4.0, 6.0)
    lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vibration_m_s2: float = 0.0
    vibration_band_hz: tuple[float, float] = (8.0, 30.0)

    def __post_init__(self) -> None:
        for name, values, n in (("`sway_deg`", self.sway_deg, 3), ("`sway_period_s`", self.sway_period_s, 3),
                                ("`lever_arm_m`", self.lever_arm_m, 3), ("`vibration_band_hz`", self.vibration_band_hz, 2)):
            if len(values) != n:
                raise InputError(f"{name}: {list(values)} must be {n} numbers")
            for v in values:
                check_number(v, name)
        for v in self.sway_deg:
            check_number(v, "`sway_deg`", minimum=0, maximum=10)
        for v in self.sway_period_s:
            check_number(v, "`sway_period_s`", minimum=0, strict=True)
        check_number(self.vibration_m_s2, "`vibration_m_s2`", minimum=0)
        lo, hi = self.vibration_band_hz
        if not 0 < lo < hi:
            raise InputError(f"`vibration_band_hz`: {lo:g},{hi:g} must be 0 < low < high")

    @property
    def active(self) -> bool:
        return any(self.sway_deg) or self.vibration_m_s2 > 0


SWAY_COMPONENTS = 6   # sinusoids per axis, periods spread +-30 % about the central one


def _sway(rng: np.random.Generator, amplitude_rad: float, period_s: float):
    """A function t -> (angle, rate, angular acceleration) of one axis's narrow-band sway."""
    freqs = 2 * np.pi / (period_s * rng.uniform(0.7, 1.3, SWAY_COMPONENTS))
    phases = rng.uniform(0, 2 * np.pi, SWAY_COMPONENTS)
    amps = rng.uniform(0.5, 1.0, SWAY_COMPONENTS)
    amps *= amplitude_rad / np.sqrt(0.5 * np.sum(amps ** 2)) / np.sqrt(2)   # rms amplitude / rt-2

    def at(t: np.ndarray):
        arg = np.outer(t, freqs) + phases
        return (np.sin(arg) @ amps, np.cos(arg) @ (amps * freqs), -np.sin(arg) @ (amps * freqs ** 2))

    return at


def _euler_to_body_rate(e: np.ndarray, e_dot: np.ndarray) -> np.ndarray:
    """Body rate against NED (N, 3) from ZYX Euler angles (roll, pitch, heading) e and their rates."""
    roll, pitch = e[:, 0], e[:, 1]
    dr, dp, dy = e_dot[:, 0], e_dot[:, 1], e_dot[:, 2]
    return np.column_stack([dr - dy * np.sin(pitch),
                            dp * np.cos(roll) + dy * np.sin(roll) * np.cos(pitch),
                            -dp * np.sin(roll) + dy * np.cos(roll) * np.cos(pitch)])


def disturbed_readings(trajectory: StationaryTrajectory, disturbance: Disturbance, t: np.ndarray,
                       rng: np.random.Generator) -> tuple[Rotation, np.ndarray, np.ndarray, np.ndarray]:
    """(C_nb (N,), gyro rad/s (N, 3), accel m/s^2 (N, 3), velocity NED m/s (N, 3)): what perfect
    sensors read at times t on the disturbed base (module docstring)."""
    base = np.radians([trajectory.roll_deg, trajectory.pitch_deg, trajectory.heading_deg])
    sways = [_sway(rng, np.radians(a), p) for a, p in zip(disturbance.sway_deg, disturbance.sway_period_s)]
    h = 1e-4   # s: the angular acceleration by central differences of the analytic body rate

    def rates(time: np.ndarray):
        parts = [s(time) for s in sways]
        e = base + np.column_stack([p[0] for p in parts])
        e_dot = np.column_stack([p[1] for p in parts])
        return e, _euler_to_body_rate(e, e_dot)

    e, w = rates(t)
    w_dot = (rates(t + h)[1] - rates(t - h)[1]) / (2 * h)
    C = Rotation.from_euler("ZYX", e[:, ::-1])
    r = np.array(disturbance.lever_arm_m, dtype=float)
    w_ie, g_n = trajectory.place.earth_rate_ned_rad_s, trajectory.place.gravity_ned_m_s2
    wxr = np.cross(w, r)
    v = C.apply(wxr)
    a = C.apply(np.cross(w_dot, r) + np.cross(w, wxr))
    gyro = w + C.inv().apply(w_ie)
    accel = C.inv().apply(a + 2 * np.cross(w_ie, v) - g_n)
    if disturbance.vibration_m_s2 > 0:
        from scipy.signal import butter, sosfiltfilt

        dt = float(t[1] - t[0])
        nyquist = 0.5 / dt
        lo, hi = disturbance.vibration_band_hz
        if hi >= nyquist:
            raise InputError(f"`vibration_band_hz`: {hi:g} Hz must lie below the log's Nyquist rate {nyquist:g} Hz")
        sos = butter(2, [lo / nyquist, hi / nyquist], btype="band", output="sos")
        vib = sosfiltfilt(sos, rng.standard_normal((len(t), 3)), axis=0)
        accel = accel + vib * (disturbance.vibration_m_s2 / np.sqrt(np.mean(vib ** 2)))
    return C, gyro, accel, v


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
    end_euler_deg: np.ndarray | None = None    # (3,) roll, pitch, heading at the last sample (disturbed logs)

    @property
    def truth_euler_deg(self) -> np.ndarray:
        """Roll, pitch, heading (deg, heading in [0, 360)) at the last sample."""
        t = self.trajectory
        e = np.array([t.roll_deg, t.pitch_deg, t.heading_deg]) if self.end_euler_deg is None else self.end_euler_deg
        return np.array([e[0], e[1], e[2] % 360.0])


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
                        seed: int, sensor_type: str = "rate", disturbance: Disturbance | None = None) -> SimulatedLog:
    check_number(duration_s, "`duration_s`", minimum=0, strict=True)
    check_number(rate_hz, "`rate_hz`", minimum=0, strict=True)
    check_int(seed, "`seed`", minimum=0)
    if sensor_type not in SENSOR_TYPES:
        raise InputError(f"`sensor_type`: {sensor_type!r} is not one of {list(SENSOR_TYPES)}")
    n = int(round(duration_s * rate_hz)) + 1
    dt = 1.0 / rate_hz
    rng = np.random.default_rng(seed)
    w_b, f_b = trajectory.ideal_rates()
    gyro_bias = _bias(rng, grade.gyro_bias_rad_s, grade.gyro_bias_tau_s, n, dt)
    accel_bias = _bias(rng, grade.accel_bias_m_s2, grade.accel_bias_tau_s, n, dt)
    gyro_noise = rng.standard_normal((n, 3)) * grade.arw_rad_rt_s
    accel_noise = rng.standard_normal((n, 3)) * grade.vrw_m_s_rt_s
    end = None
    if disturbance is not None and disturbance.active:
        t = np.arange(n) * dt
        C, w_b, f_b, _ = disturbed_readings(trajectory, disturbance, t, np.random.default_rng([seed, 1]))
        yaw, pitch, roll = C[-1].as_euler("ZYX", degrees=True)
        end = np.array([roll, pitch, yaw % 360.0])
        if sensor_type == "increment":
            # the exact rotation between sampled attitudes (inertial: the Earth's turn included) and the
            # body-frame velocity change; increments over the preceding interval
            body_i = Rotation.from_rotvec(np.outer(t, trajectory.place.earth_rate_ned_rad_s)) * C
            turn = (body_i[:-1].inv() * body_i[1:]).as_rotvec()
            mean_f = 0.5 * (f_b[:-1] + f_b[1:])
            w_b = np.vstack([turn[:1], turn]) / dt
            f_b = np.vstack([mean_f[:1], mean_f])
    if sensor_type == "rate":
        gyro = w_b + gyro_bias + gyro_noise / np.sqrt(dt)
        accel = f_b + accel_bias + accel_noise / np.sqrt(dt)
    else:
        gyro = (w_b + gyro_bias) * dt + gyro_noise * np.sqrt(dt)
        accel = (f_b + accel_bias) * dt + accel_noise * np.sqrt(dt)
    return SimulatedLog(np.arange(n) * dt, gyro, accel, sensor_type, trajectory, gyro_bias[0], accel_bias[0], end)


# ---------------------------------------------------------------- writers
def truth_record(log: SimulatedLog, grade: Grade, seed: int) -> dict:
    t = log.trajectory
    roll, pitch, heading = (float(v) for v in log.truth_euler_deg)
    return {"roll_deg": roll, "pitch_deg": pitch, "heading_deg": heading,
            "lat_deg": t.lat_deg, "lon_deg": t.lon_deg, "height_m": t.height_m,
            "gyro_bias_body_deg_h": (log.gyro_bias_rad_s / DEG * 3600).tolist(),
            "accel_bias_body_ug": (log.accel_bias_m_s2 / 9.80665e-6).tolist(),
            "grade": asdict(grade), "seed": seed, "sensor_type": log.sensor_type,
            "attitude_at": "the last sample"}


def write_log(log: SimulatedLog, fmt: str, out: str | Path, grade: Grade, seed: int, axes: str | None = None) -> Path:
    """Write ``log`` as ``fmt`` (csv, gnss-ins-sim, psins, rosbag) at ``out`` (a file, or a folder
    for gnss-ins-sim), a csv log in body ``axes`` (frd, flu, rfu; None: frd), a ROS bag's messages
    in flu (frame_id imu_link, REP-103; None) or frd (imu_link_ned, REP-145); csv, psins and bags
    get the truth beside them in ``<out>.truth.json``."""
    if fmt not in WRITABLE_FORMATS:
        raise InputError(f"`fmt`: {fmt!r} is not one of {list(WRITABLE_FORMATS)}")
    if fmt == "rosbag":
        if axes not in (None, "flu", "frd"):
            raise InputError(f"`axes`: {axes}: a ROS bag's Imu messages are flu (REP-103) or frd (frame_id *_ned)")
        if log.sensor_type != "rate":
            raise InputError("`sensor_type`: a sensor_msgs/Imu message holds rates; give `sensor_type` rate")
        from .rosbag import BAG_SUFFIXES, write_rosbag

        out = Path(out)
        if out.suffix.lower() not in BAG_SUFFIXES:
            raise InputError(f"`out`: {str(out)!r}: a ROS bag is written as .bag (ROS 1), .mcap or .db3 (rosbag2)")
        output_folder(out.parent if str(out.parent) else Path("."), "`out`")
        as_log = ImuLog(log.time_s, log.gyro, log.accel, log.sensor_type, str(out), "rosbag")
        write_rosbag(as_log, out, frame_id="imu_link_ned" if axes == "frd" else "imu_link")
        Path(str(out) + TRUTH_SUFFIX).write_text(json.dumps(truth_record(log, grade, seed), indent=2))
        return out
    axes = axes or "frd"
    if axes != "frd" and fmt != "csv":
        raise InputError(f"`axes`: {axes}: a {fmt} log has its own axes; `axes` is for csv")
    out = Path(out)
    truth = truth_record(log, grade, seed)
    if fmt == "gnss-ins-sim":
        if log.sensor_type != "rate":
            raise InputError("`sensor_type`: gnss-ins-sim logs hold rates")
        folder = output_folder(out, "`out`")
        rates = log.gyro / DEG
        n = len(log.time_s)
        t = log.trajectory
        files = {"time.csv": ("time (sec)", log.time_s[:, None]),
                 "gyro-0.csv": ("gyro_x (deg/s),gyro_y (deg/s),gyro_z (deg/s)", rates),
                 "accel-0.csv": ("accel_x (m/s^2),accel_y (m/s^2),accel_z (m/s^2)", log.accel),
                 "ref_att_euler.csv": ("ref_Yaw (deg),ref_Pitch (deg),ref_Roll (deg)",
                                       np.tile(log.truth_euler_deg[::-1], (n, 1))),
                 "ref_pos.csv": ("ref_pos_lat (deg),ref_pos_lon (deg),ref_pos_alt (m)",
                                 np.tile([t.lat_deg, t.lon_deg, t.height_m], (n, 1)))}
        for name, (header, data) in files.items():
            np.savetxt(folder / name, data, delimiter=",", header=header, comments="", fmt="%.18e")
        return folder
    output_folder(out.parent if str(out.parent) else Path("."), "`out`")
    if out.is_dir():
        raise InputError(f"`out`: {str(out)!r} is a folder; `fmt` {fmt} writes a file")
    if fmt == "csv":
        unit = ("rad/s", "m/s^2") if log.sensor_type == "rate" else ("rad", "m/s")
        header = ",".join(["time (s)"] + [f"gyro_{a} ({unit[0]})" for a in "xyz"] + [f"accel_{a} ({unit[1]})" for a in "xyz"])
        np.savetxt(out, np.column_stack([log.time_s, from_frd(log.gyro, axes), from_frd(log.accel, axes)]), delimiter=",",
                   header=header, comments="", fmt="%.17g")
    else:
        if log.sensor_type != "increment":
            raise InputError("`sensor_type`: the PSINS array holds increments; give `sensor_type` increment")
        table = np.column_stack([from_frd(log.gyro, "rfu"), from_frd(log.accel, "rfu"), log.time_s])
        if out.suffix.lower() == ".npy":
            np.save(out, table)
        elif out.suffix.lower() == ".mat":
            from scipy.io import savemat

            savemat(out, {"imu": table})
        else:
            np.savetxt(out, table, fmt="%.17g")
    Path(str(out) + TRUTH_SUFFIX).write_text(json.dumps(truth, indent=2))
    return out
