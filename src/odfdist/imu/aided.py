"""Alignment in motion aided by GNSS: coarse attitude from the vehicle's own accelerations, then a
closed-loop 15-state error-state Kalman filter on GNSS position and velocity.

**Coarse, in motion** (the inertial-frame method with the GNSS velocity; Wu and Pan, "Velocity/
position integration formula", IEEE TAES 49(2), 2013).  With n0 and b0 the navigation and body
frames at the window's start frozen in inertial space, C_nb(t) = C_n0^n(t) C_b0^n0 C_b^b0(t), and
the velocity equation integrated from the window's start gives, for every t in the window,

    beta(t) = C_n^n0(t) v(t) - v(0) + int C_n^n0 (w_ie x v - g_n) ds  =  C_b0^n0 alpha(t),
    alpha(t) = int C_b^b0 f^b ds,

C_b^b0 from the gyros, C_n^n0 from w_in along the GNSS track, v from the GNSS velocity.  C_b0^n0 is
the rotation that best maps the alphas onto the betas (Wahba's problem, scipy's
``Rotation.align_vectors``).  At rest every beta is gravity's, so only roll and pitch are found;
heading needs the velocity to change: the window is the first COARSE_WINDOW_S span over which the
horizontal GNSS velocity changed by COARSE_DV_M_S.  Before it, heading is not claimed.  Its
expected error, from the grade's biases and the GNSS's velocity sigma over the window's velocity
change dv and length W: heading ~ sqrt((b_a W / dv)^2 + (rt2 sigma_v / dv)^2 + (b_g W)^2), roll and
pitch ~ sqrt((b_a / g)^2 + (rt2 sigma_v / (g W))^2); the fine filter starts from these, no lower
than COARSE_FLOOR_DEG (the approximations of the window's integrals).

**Fine** (Groves, *Principles of GNSS, Inertial, and Multisensor Integrated Navigation Systems*,
2nd ed., 2013, section 14.2.4, in the local navigation frame; Titterton and Weston, 2nd ed.,
section 12.3).  Error states, each the estimate minus the truth: the attitude error psi (C_true =
exp([psi x]) C_nb), velocity dv (NED), position dp (N, E, D, m), gyro and accelerometer bias errors.

    dpsi/dt = -w_in x psi + dw_in + C_nb db_g - C_nb n_g
    ddv/dt  = f_n x psi - (2 w_ie + w_en) x dv - (2 dw_ie + dw_en) x v + dg - C_nb db_a + C_nb n_a
    ddp/dt  = dv

with dw_en from dv (the transport rate's derivative), dw_ie from the latitude error dp_N / (M + h),
dg_D = 2 g / R dp_D, and the biases random constants (or Gauss-Markov where the grade says).  The
specific force f_n and the rates change as the vehicle moves, so the model is time-varying: it is
rebuilt every step from the navigation solution.  A GNSS fix (its time tag minus ``latency_s``, at
the filter step nearest it, its position carried over the difference by its velocity) measures

    z_p = p_ins + C_nb l - p_gnss = dp + [(C_nb l) x] psi + noise,
    z_v = v_ins + C_nb (w_ib x l) - v_gnss = dv + [(C_nb (w_ib x l)) x] psi + noise

(l the antenna's lever arm, body FRD, m).  Each update is fed back into the navigation
(:meth:`.navigation.Navigator.correct`).  The 1 sigma reported is this filter's own covariance: it
is the filter used, not a decomposition of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError
from ..model.checks import check_number
from .gnss import GnssLog
from .grade import Grade
from .aidedodf import GainSource, discrete, gain_source
from .coarse import euler_deg, euler_jacobian
from .navigation import Frame, Navigator, rotation_matrix, skew
from .samples import ImuLog
from .strapdown import combine, sample_increments

COARSE_WINDOW_S = 10.0    # the coarse window's length, s
COARSE_DV_M_S = 3.0       # ... over which the horizontal GNSS velocity must change this much, m/s
COARSE_FLOOR_DEG = (0.5, 0.5, 2.0)   # the fine filter's initial roll, pitch, heading sigma at least, deg
KNOWN_DEG = 1.0           # heading "known" once its 1 sigma is below this, deg
NEAR_FINAL = 1.25         # ... and "at its final sigma" once it stays within this factor of it
STATES = 15
FILTERS = ("kalman", "odf")


@dataclass(frozen=True)
class AidedOptions:
    """rate_hz: the filter's rate, Hz (a whole divisor of the IMU's); lever_arm_m (3,) the GNSS
    antenna from the IMU, body FRD, m; latency_s: how late the GNSS time tags are, s."""

    grade: Grade
    rate_hz: float = 10.0
    lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    latency_s: float = 0.0
    filter: str = "kalman"     # whose gain: the Kalman filter's or the ODF's (imu.aidedodf)

    def __post_init__(self) -> None:
        if self.filter not in FILTERS:
            raise InputError(f"`filter`: {self.filter!r}: in motion the filter is one of {list(FILTERS)}")
        check_number(self.rate_hz, "`rate_hz`", minimum=0, strict=True)
        check_number(self.latency_s, "`latency_s`", minimum=0)
        if len(self.lever_arm_m) != 3 or not all(math.isfinite(float(v)) for v in self.lever_arm_m):
            raise InputError(f"`lever_arm_m`: {self.lever_arm_m!r} must be three finite numbers (m)")


@dataclass(frozen=True)
class Coarse:
    """The coarse solution at step ``step`` (the window's end): C_nb (3, 3), sigma_deg (3,) roll,
    pitch, heading expected; start_s, end_s the window; dv_m_s its horizontal velocity change."""

    step: int
    attitude: np.ndarray
    sigma_deg: np.ndarray
    start_s: float
    end_s: float
    dv_m_s: float


@dataclass(frozen=True)
class AidedResult:
    """time_s (M,) the filter steps from the coarse window's end; euler_deg, sigma_deg (M, 3) roll,
    pitch, heading and their 1 sigma; at the end: position (lat_deg, lon_deg, height_m), velocity
    (3,) m/s NED with sigma, the bias estimates with sigma (rad/s, m/s^2); the coarse solution; the
    moments heading's sigma fell below KNOWN_DEG (None: never) and came within NEAR_FINAL of its
    final value to stay;
    heading is claimed from the coarse window's end (``coarse.end_s``); the fixes used; the filter
    whose gain it is."""

    time_s: np.ndarray
    euler_deg: np.ndarray
    sigma_deg: np.ndarray
    position: tuple[float, float, float]
    position_sigma_m: np.ndarray
    velocity_m_s: np.ndarray
    velocity_sigma_m_s: np.ndarray
    gyro_bias_rad_s: np.ndarray
    gyro_bias_sigma_rad_s: np.ndarray
    accel_bias_m_s2: np.ndarray
    accel_bias_sigma_m_s2: np.ndarray
    coarse: Coarse
    heading_known_s: float | None
    heading_final_s: float
    fixes_used: int
    filter_name: str = "kalman"


def samples_per_step(dt_s: float, rate_hz: float) -> int:
    """IMU samples in one filter step; InputError where the rate does not divide the IMU's."""
    per = int(round(1.0 / (rate_hz * dt_s)))
    if per < 1 or abs(per * rate_hz * dt_s - 1.0) > 1e-6:
        raise InputError(f"`rate_hz`: {rate_hz} Hz must divide the IMU's rate {1.0 / dt_s:g} Hz")
    return per


def _gnss_at(gnss: GnssLog, t: np.ndarray, latency_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(lat_rad, h) and v (3,) NED interpolated from the GNSS log at times t (clamped at its ends)."""
    tg = gnss.time_s - latency_s
    lat = np.radians(np.interp(t, tg, gnss.lat_deg))
    h = np.interp(t, tg, gnss.height_m)
    v = np.column_stack([np.interp(t, tg, gnss.vel_ned_m_s[:, i]) for i in range(3)])
    return np.column_stack([lat, h]), v


def _sigmas_until(gnss: GnssLog, t_s: float, latency_s: float) -> tuple[float, float]:
    """The median 1 sigma of position (m) and velocity (m/s) of the fixes up to t_s: what a filter
    starting at t_s knows of the receiver (the fixes after it are not in yet on a live stream)."""
    upto = max(1, int(np.searchsorted(gnss.time_s - latency_s, t_s, side="right")))
    return float(np.median(gnss.sigma_pos_m[:upto])), float(np.median(gnss.sigma_vel_m_s[:upto]))


def coarse_in_motion(phi: np.ndarray, dv_b0: np.ndarray, t: np.ndarray, T: float, gnss: GnssLog,
                     grade: Grade, latency_s: float = 0.0) -> Coarse:
    """The module docstring's coarse alignment over the first window in which the horizontal
    velocity changes by COARSE_DV_M_S; InputError where there is none."""
    place, v = _gnss_at(gnss, t, latency_s)
    span = int(round(COARSE_WINDOW_S / T))
    if len(t) <= span:
        raise InputError(f"`gnss`: the logs overlap {t[-1] - t[0]:.1f} s, shorter than the coarse window "
                         f"({COARSE_WINDOW_S:g} s)")
    change = np.linalg.norm(v[span:, :2] - v[:-span, :2], axis=1)
    moved = np.flatnonzero(change >= COARSE_DV_M_S)
    if not len(moved):
        raise InputError(f"`gnss`: the vehicle's horizontal velocity never changed by {COARSE_DV_M_S:g} m/s "
                         f"within {COARSE_WINDOW_S:g} s (at most {change.max():.2f} m/s): heading needs motion; "
                         "standing still, align without `gnss`")
    s, c = int(moved[0]), int(moved[0]) + span
    C_b_b0, C_n_n0 = np.eye(3), np.eye(3)
    alpha, beta = np.zeros(3), np.zeros(3)
    alphas, betas = [], []
    for k in range(s, c):
        frame = Frame.at(place[k, 0], place[k, 1], v[k])
        alpha = alpha + C_b_b0 @ dv_b0[k]
        w_in = frame.w_ie + frame.w_en
        C_next = C_n_n0 @ rotation_matrix(w_in * T)
        # the integral of C_n^n0 (w_ie x v - g) by the trapezoid over the step
        integrand = (C_n_n0 @ (np.cross(frame.w_ie, v[k]) - frame.g_n)
                     + C_next @ (np.cross(frame.w_ie, v[k + 1]) - frame.g_n))
        beta = beta + 0.5 * T * integrand
        C_b_b0 = C_b_b0 @ rotation_matrix(phi[k])
        C_n_n0 = C_next
        alphas.append(alpha.copy())
        betas.append(C_n_n0 @ v[k + 1] - v[s] + beta)
    R, _ = Rotation.align_vectors(np.array(betas), np.array(alphas))
    attitude = C_n_n0.T @ R.as_matrix() @ C_b_b0
    dv = float(change[s])
    g = float(np.linalg.norm(Frame.at(place[c, 0], place[c, 1], v[c]).g_n))
    _, sigma_v = _sigmas_until(gnss, float(t[c]), latency_s)
    tilt = math.hypot(grade.accel_bias_m_s2 / g, math.sqrt(2) * sigma_v / (g * COARSE_WINDOW_S))
    heading = math.sqrt((grade.accel_bias_m_s2 * COARSE_WINDOW_S / dv) ** 2 + (math.sqrt(2) * sigma_v / dv) ** 2
                        + (grade.gyro_bias_rad_s * COARSE_WINDOW_S) ** 2)
    sigma = np.maximum(np.degrees([tilt, tilt, heading]), COARSE_FLOOR_DEG)
    return Coarse(c, attitude, sigma, float(t[s]), float(t[c]), dv)


def coarse_of(imu: ImuLog, gnss: GnssLog, options: AidedOptions) -> Coarse:
    """The logs' coarse alignment in motion (InputError where the logs cannot be aligned: a rate
    that does not divide the IMU's, logs too short, a vehicle that never moves)."""
    aligner = InMotion.for_log(imu, options)
    aligner.add_fixes(gnss)
    coarse = aligner.try_coarse()
    if coarse is None:
        raise InputError(aligner.waiting_for)
    return coarse


def error_model(nav: Navigator, f_n: np.ndarray, grade: Grade) -> tuple[np.ndarray, np.ndarray]:
    """(F (15, 15), Qc (15, 15)): the module docstring's continuous error model at the navigation
    solution, with f_n (3,) m/s^2 the specific force in NED over the step."""
    fr = nav.frame
    C = nav.attitude
    v = nav.velocity
    F = np.zeros((STATES, STATES))
    lat = nav.lat_rad
    d_en_dv = np.array([[0.0, 1.0 / fr.n_h, 0.0], [-1.0 / fr.m_h, 0.0, 0.0], [0.0, -fr.tan_lat / fr.n_h, 0.0]])
    d_ie_dp = np.zeros((3, 3))
    d_ie_dp[:, 0] = np.linalg.norm(fr.w_ie) * np.array([-math.sin(lat), 0.0, -math.cos(lat)]) / fr.m_h
    F[0:3, 0:3] = -skew(fr.w_ie + fr.w_en)
    F[0:3, 3:6] = d_en_dv
    F[0:3, 6:9] = d_ie_dp
    F[0:3, 9:12] = C
    F[3:6, 0:3] = skew(f_n)
    F[3:6, 3:6] = -skew(2.0 * fr.w_ie + fr.w_en) + skew(v) @ d_en_dv
    F[3:6, 6:9] = 2.0 * skew(v) @ d_ie_dp
    F[5, 8] = 2.0 * fr.g_n[2] / math.sqrt(fr.m_h * fr.n_h)
    F[3:6, 12:15] = -C
    F[6:9, 3:6] = np.eye(3)
    Qc = np.zeros((STATES, STATES))
    Qc[0:3, 0:3] = grade.arw_rad_rt_s ** 2 * np.eye(3)
    Qc[3:6, 3:6] = grade.vrw_m_s_rt_s ** 2 * np.eye(3)
    for block, sigma, tau in ((slice(9, 12), grade.gyro_bias_rad_s, grade.gyro_bias_tau_s),
                              (slice(12, 15), grade.accel_bias_m_s2, grade.accel_bias_tau_s)):
        if tau is not None:
            F[block, block] = -np.eye(3) / tau
            Qc[block, block] = 2.0 * sigma ** 2 / tau * np.eye(3)
    return F, Qc


def _initial_covariance(coarse: Coarse, gnss: GnssLog, grade: Grade, latency_s: float) -> np.ndarray:
    sigma_pos, sigma_vel = _sigmas_until(gnss, coarse.end_s, latency_s)
    sigma_att = np.radians(coarse.sigma_deg)
    # roll, pitch, heading sigmas as an n-frame attitude error (level: north, east, down axes)
    P = np.zeros((STATES, STATES))
    P[0:3, 0:3] = np.diag(sigma_att ** 2)
    P[3:6, 3:6] = sigma_vel ** 2 * 2.0 * np.eye(3)
    P[6:9, 6:9] = sigma_pos ** 2 * 2.0 * np.eye(3)
    P[9:12, 9:12] = grade.gyro_bias_rad_s ** 2 * np.eye(3)
    P[12:15, 12:15] = grade.accel_bias_m_s2 ** 2 * np.eye(3)
    return P


def align_in_motion(imu: ImuLog, gnss: GnssLog, options: AidedOptions,
                    gains: Callable[[np.ndarray], GainSource] | None = None,
                    sample_interval_s: float | None = None) -> AidedResult:
    """Coarse in motion, then the fine filter to the logs' end (the module docstring).  gains(P0):
    where the gain comes from, given the initial covariance (15, 15) (None: ``options.filter``'s
    own, in this process; a distributed run passes its subsystems', runtime.services.motion);
    sample_interval_s: the IMU's interval, s (None: the log's median; a live run fixes it from
    the stream's first samples)."""
    aligner = InMotion.for_log(imu, options, gains, sample_interval_s)
    aligner.add_fixes(gnss)
    aligner.advance(math.inf)
    return aligner.result()


class InMotion:
    """The alignment in motion as its logs arrive, a whole log at once or a stream in any chunks
    giving the same numbers: :meth:`add_samples` (IMU rows in time order), :meth:`add_fixes` (GNSS
    fixes in time order), :meth:`advance` (every filter step whose samples and fixes are in),
    :meth:`result`.

    The IMU's samples become step increments as whole steps arrive (each sample interval's own, so
    chunks do not matter); the coarse window is searched only over the time the fixes cover (the
    GNSS is never extrapolated), so that a stream finds the window ``align_in_motion`` finds in the
    whole log; the fine filter's step k runs once the fixes through t_(k+1) + T/2 are in."""

    def __init__(self, options: AidedOptions, sensor_type: str, start_s: float, sample_interval_s: float,
                 gains: Callable[[np.ndarray], GainSource] | None = None) -> None:
        """sensor_type: ``rate`` or ``increment`` (imu.samples.ImuLog's); start_s: the first sample's
        time, s; sample_interval_s: the IMU's nominal interval, s (the filter step is a whole number
        of them), taken to the nanosecond (a ROS stamp's resolution: so that a stream's interval from
        its first samples and its recording's from all of them are the same number)."""
        self.options, self.sensor_type, self.make_gains = options, sensor_type, gains
        self.start_s, self.dt_s = float(start_s), round(float(sample_interval_s) * 1e9) / 1e9
        self.per = samples_per_step(self.dt_s, options.rate_hz)
        self.T = self.per * self.dt_s
        self.held: list[tuple[np.ndarray, ...]] = []     # samples not yet in a whole step (and the last one)
        self.phi: list[np.ndarray] = []
        self.dv_b0: list[np.ndarray] = []
        self.fix_blocks: list[np.ndarray] = []          # the fixes taken, GnssLog.table's rows
        self._gnss: GnssLog | None = None
        self.gnss_source = "stream"
        self.coarse: Coarse | None = None
        self.waiting_for = "the first samples"      # why heading is not claimed yet (InputError's text)
        self.k = 0                                  # the next filter step
        self.searched_at = -1 << 30                 # len(phi) at the last coarse search
        self.used = 0
        self.times: list[float] = []
        self.eulers: list[np.ndarray] = []
        self.sigmas: list[np.ndarray] = []

    @classmethod
    def for_log(cls, imu: ImuLog, options: AidedOptions, gains=None, sample_interval_s: float | None = None) -> "InMotion":
        aligner = cls(options, imu.sensor_type, float(imu.time_s[0]),
                      imu.dt_s if sample_interval_s is None else sample_interval_s, gains)
        aligner.add_samples(imu.time_s, imu.gyro, imu.accel)
        return aligner

    # ------------------------------------------------------------ input
    def add_samples(self, time_s: np.ndarray, gyro: np.ndarray, accel: np.ndarray) -> None:
        """IMU rows after those held: time (s), gyro and accel (body FRD; rad/s and m/s^2, or rad and
        m/s for increments)."""
        held = self.held + [(np.asarray(time_s, dtype=float), np.asarray(gyro, dtype=float),
                             np.asarray(accel, dtype=float))]
        t = np.concatenate([h[0] for h in held])
        whole = (len(t) - 1) // self.per
        if whole <= 0:
            self.held = held
            return
        used = whole * self.per
        gyro_a, accel_a = np.concatenate([h[1] for h in held]), np.concatenate([h[2] for h in held])
        chunk = ImuLog(t[:used + 1], gyro_a[:used + 1], accel_a[:used + 1], self.sensor_type, "stream", "stream")
        theta, dv, _ = sample_increments(chunk)
        phi, dv_b0 = combine(theta, dv, self.per)
        self.phi.extend(phi)
        self.dv_b0.extend(dv_b0)
        self.held = [(t[used:], gyro_a[used:], accel_a[used:])]

    def add_fixes(self, gnss: GnssLog) -> np.ndarray:
        """Fixes after those held (a GnssLog of them); returns which were taken (N,) bool: a fix
        whose time, less the latency, the filter has already passed came too late, and is left out."""
        horizon = self._step_time(self.k) + 0.5 * self.T if self.coarse is not None else -math.inf
        taken = gnss.time_s - self.options.latency_s > horizon
        if taken.any():
            self.fix_blocks.append(gnss.table()[taken])
            self.gnss_source = gnss.source
            self._gnss = None
        return taken

    @property
    def gnss(self) -> GnssLog:
        """The fixes held, as a GnssLog."""
        if self._gnss is None:
            rows = np.concatenate(self.fix_blocks) if self.fix_blocks else np.empty((0, 9))
            self.fix_blocks = [rows] if len(rows) else []
            self._gnss = GnssLog.from_table(self.gnss_source, rows, "")
        return self._gnss

    def _step_time(self, k: int) -> float:
        """t_k, s: :meth:`_step_times`'s element k, to the bit."""
        return self.start_s + float(k * self.per) * self.dt_s

    def _step_times(self, m: int) -> np.ndarray:
        """t (m + 1,): the times of the first m steps' ends and the start."""
        return self.start_s + np.arange(m + 1) * self.per * self.dt_s

    # ------------------------------------------------------------ the alignment
    def try_coarse(self, now: bool = True) -> Coarse | None:
        """The coarse solution once the data hold its window (then kept), else None with the reason in
        ``waiting_for``; now False: searched only once a second of steps has come since the last
        search (the window found is the same whenever it is searched: it depends on the data up to
        its end only)."""
        if self.coarse is not None:
            return self.coarse
        if not now and len(self.phi) - self.searched_at < max(1, round(1.0 / self.T)):
            return None
        self.searched_at = len(self.phi)
        if self.gnss.fixes < 2:
            self.waiting_for = f"`gnss`: {self.gnss.fixes} GNSS fixes, at least 2 needed"
            return None
        t = self._step_times(len(self.phi))
        covered = int(np.searchsorted(t, self.gnss.time_s[-1] - self.options.latency_s, side="right"))
        if covered < 2:
            self.waiting_for = "`gnss`: no filter step inside the GNSS fixes' span yet"
            return None
        try:
            self.coarse = coarse_in_motion(np.array(self.phi[:covered - 1]), np.array(self.dv_b0[:covered - 1]),
                                           t[:covered], self.T, self.gnss, self.options.grade, self.options.latency_s)
        except InputError as exc:
            self.waiting_for = str(exc)
            return None
        self._start_fine()
        return self.coarse

    def _start_fine(self) -> None:
        coarse, gnss, options = self.coarse, self.gnss, self.options
        c = coarse.step
        t_c = self._step_times(c)[c:c + 1]
        place, v = _gnss_at(gnss, t_c, options.latency_s)
        fix_time = gnss.time_s - options.latency_s
        lon = math.radians(float(np.interp(t_c[0], fix_time, gnss.lon_deg)))
        self.nav = Navigator(coarse.attitude, v[0], place[0, 0], lon, place[0, 1], self.T)
        self.P = _initial_covariance(coarse, gnss, options.grade, options.latency_s)
        self.gains = gain_source(options.filter, self.P) if self.make_gains is None else self.make_gains(self.P)
        self.lever = np.asarray(options.lever_arm_m, dtype=float)
        self.next_fix = int(np.searchsorted(fix_time, t_c[0] + 0.5 * self.T))
        self.k = c

    def advance(self, gnss_through_s: float) -> int:
        """Run every filter step whose samples are in and whose fixes are (the fixes, less the
        latency, complete through gnss_through_s s: the last fix's time on an ordered stream, or
        inf for a whole log or a stream that has ended); returns the steps run."""
        if self.try_coarse(now=gnss_through_s == math.inf) is None:
            return 0
        nav, T, grade = self.nav, self.T, self.options.grade
        gnss = self.gnss
        fix_time = gnss.time_s - self.options.latency_s
        t_next = self._step_times(len(self.phi))
        ran = 0
        while self.k < len(self.phi) and t_next[self.k + 1] + 0.5 * T <= gnss_through_s:
            k = self.k
            C0 = nav.attitude
            nav.advance(self.phi[k], self.dv_b0[k])
            f_n = C0 @ (self.dv_b0[k] / T - nav.accel_bias)
            F, Qc = error_model(nav, f_n, grade)
            Phi, Qd = discrete(F, Qc, T)
            self.P = Phi @ self.P @ Phi.T + Qd        # the actual covariance of the estimate, whichever gain
            self.gains.predict(F, Qc, T)
            # the fixes whose (latency-corrected) time falls in this step's half-interval around t[k + 1]
            while self.next_fix < gnss.fixes and fix_time[self.next_fix] <= t_next[k + 1] + 0.5 * T:
                self.P, x = _update(nav, self.P, self.gains, gnss, self.next_fix, t_next[k + 1] - fix_time[self.next_fix],
                                    self.lever, self.phi[k] / T)
                nav.correct(x)
                self.next_fix += 1
                self.used += 1
            self.times.append(t_next[k + 1])
            attitude = Rotation.from_matrix(nav.attitude)
            self.eulers.append(euler_deg(attitude))
            J = euler_jacobian(attitude)   # the attitude error psi as roll, pitch, heading errors (rad/rad)
            self.sigmas.append(np.degrees(np.sqrt(np.diag(J @ self.P[0:3, 0:3] @ J.T))))
            self.k += 1
            ran += 1
        return ran

    def result(self) -> AidedResult:
        """The answer at the last step run (InputError: heading never claimed, or no step after it)."""
        if self.coarse is None:
            raise InputError(self.waiting_for)
        if not self.times:
            raise InputError(f"`gnss`: no filter step after the coarse window (it ends at {self.coarse.end_s:.1f} s)")
        nav, P = self.nav, self.P
        sigmas_a = np.array(self.sigmas)
        times_a = np.array(self.times)
        known = np.flatnonzero(sigmas_a[:, 2] <= KNOWN_DEG)
        # the last step still above NEAR_FINAL x the final sigma; the final step itself never is
        above = np.flatnonzero(sigmas_a[:, 2] > NEAR_FINAL * sigmas_a[-1, 2])
        at_final = times_a[above[-1] + 1 if len(above) else 0]
        sd = np.sqrt(np.diag(P))
        return AidedResult(times_a, np.array(self.eulers), sigmas_a,
                           (math.degrees(nav.lat_rad), math.degrees(nav.lon_rad), nav.height_m), sd[6:9],
                           nav.velocity.copy(), sd[3:6], nav.gyro_bias.copy(), sd[9:12], nav.accel_bias.copy(),
                           sd[12:15], self.coarse, float(times_a[known[0]]) if len(known) else None, float(at_final),
                           self.used, self.options.filter)


def _update(nav: Navigator, P: np.ndarray, gains: GainSource, gnss: GnssLog, i: int, ahead_s: float,
            lever: np.ndarray, w_ib: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The GNSS fix i (carried ``ahead_s`` s by its velocity to the step's time) as position and
    velocity measurements, with the gain ``gains`` gives: (P after, the actual covariance; x the
    error estimate to feed back)."""
    fr = nav.frame
    C = nav.attitude
    arm_n = C @ lever
    arm_v = C @ np.cross(w_ib, lever)
    lat_g = math.radians(gnss.lat_deg[i])
    lon_g = math.radians(gnss.lon_deg[i])
    v_g = gnss.vel_ned_m_s[i]
    p_ins = np.array([(nav.lat_rad - lat_g) * fr.m_h, (nav.lon_rad - lon_g) * fr.n_h * math.cos(nav.lat_rad),
                      -(nav.height_m - gnss.height_m[i])])
    z = np.concatenate([p_ins + arm_n - v_g * ahead_s, nav.velocity + arm_v - v_g])
    H = np.zeros((6, STATES))
    H[0:3, 0:3] = skew(arm_n)
    H[0:3, 6:9] = np.eye(3)
    H[3:6, 0:3] = skew(arm_v)
    H[3:6, 3:6] = np.eye(3)
    R = np.diag(np.r_[np.full(3, gnss.sigma_pos_m[i] ** 2), np.full(3, gnss.sigma_vel_m_s[i] ** 2)])
    K = gains.gain(P, H, R)                  # Kalman: P H^T (H P H^T + R)^-1; ODF: eq. 3-13
    x = K @ z
    I_KH = np.eye(STATES) - K @ H
    P = I_KH @ P @ I_KH.T + K @ R @ K.T      # Joseph form: the actual covariance for any gain
    return 0.5 * (P + P.T), x
