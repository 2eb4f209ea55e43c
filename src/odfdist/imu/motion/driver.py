"""The alignment in motion as its logs arrive: :class:`InMotion`, the incremental driver of the
coarse step (:mod:`.coarse`), the fine filter (:mod:`.fine`) and the consistency checks
(:mod:`.consistency`); :func:`align_in_motion` for two whole logs.

The filter steps on the IMU's own stamps, at most ``AidedOptions.step_s`` apart, and ends a step
exactly at every GNSS fix's epoch (its tag less the latency declared): the state is propagated
to the fix, the fix applied there.  A whole log and the same samples and fixes streamed in any
chunks give the same numbers to the bit: each step's span is fixed by the samples and the fixes
up to its end only, and a step runs once both are in.
"""

from __future__ import annotations

import math
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from ...errors import InputError
from ..gnss import GnssLog
from ..samples import ImuLog
from .checks import Checked, check_logs
from .coarse import Coarse, Grid, coarse_in_motion
from .consistency import verdict
from .attitude import euler_deg, euler_sigma_deg
from .fine import FineFilter, FixRecord, SensorPoint
from .gains import GainSource, gain_source
from .navigation import Navigators
from .options import AidedOptions, AidedResult, Estimated
from .report import diagnose
from .states import BA, BG, DP, DV, SA, SG, TAU
from .timeline import Samples

EPS_S = 1e-9


@dataclass(frozen=True)
class StepView:
    """What one step left, for a watcher: time_s; roll, pitch, heading and their 1 sigma (3,) deg;
    the heading hypotheses alive; the velocity (3,) m/s NED; the body's turn rate about the
    vertical, rad/s; the fix taken at this step (imu.motion.fine.FixRecord), or None."""

    time_s: float
    euler_deg: np.ndarray
    sigma_deg: np.ndarray
    components: int
    velocity_m_s: np.ndarray
    turn_rate_rad_s: float
    fix: FixRecord | None

    @classmethod
    def of(cls, fine: FineFilter, time_s: float, fixed: bool) -> "StepView":
        h = fine.history
        C, cov = h.attitude[-1], h.attitude_cov[-1]
        w = fine.motion.w_ib[0] if fine.motion is not None else np.zeros(3)
        return cls(time_s, euler_deg(C), euler_sigma_deg(C, cov), h.components[-1], fine.nav.velocity[0].copy(),
                   float((C @ w)[2]), h.fixes[-1] if fixed else None)
SEARCH_S = 30.0     # the coarse window is searched for over this much more of the log at a time, s


class InMotion:
    """The module docstring's driver: :meth:`add_samples` (IMU rows in time order), :meth:`add_fixes`
    (GNSS fixes in time order), :meth:`advance` (every step whose samples and fixes are in),
    :meth:`result`."""

    def __init__(self, options: AidedOptions, sensor_type: str,
                 gains: Callable[[np.ndarray], GainSource] | None = None, linearize_at: SensorPoint | None = None,
                 on_step: Callable[[StepView], None] | None = None) -> None:
        """sensor_type: ``rate`` or ``increment`` (imu.samples.ImuLog's); gains(P0): the single
        filter's gain source (None: ``options.filter``'s own, in this process); linearize_at: the
        sensor errors the model is taken at (None: the running estimates); on_step(view): called
        after every step with what it left (a dashboard's feed)."""
        self.options, self.linearize_at, self.on_step = options, linearize_at, on_step
        self.make_gains = gains if gains is not None else (lambda P0: gain_source(options.filter, P0))
        self.samples = Samples(sensor_type)
        self.grid_t: list[float] = []
        self.grid_phi: list[np.ndarray] = []
        self.grid_dv: list[np.ndarray] = []
        self.fix_blocks: list[np.ndarray] = []
        self._gnss: GnssLog | None = None
        self.gnss_source = "stream"
        self.coarse: Coarse | None = None
        self.fine: FineFilter | None = None
        self.waiting_for = "the first samples"
        self.searched_at = -(1 << 30)
        self.t_now = -math.inf          # the fine filter's time, s
        self.next_fix = 0
        self.used = 0

    @classmethod
    def for_log(cls, imu: ImuLog, options: AidedOptions, gains=None, linearize_at=None, on_step=None) -> "InMotion":
        aligner = cls(options, imu.sensor_type, gains, linearize_at, on_step)
        aligner.add_samples(imu.time_s, imu.gyro, imu.accel)
        return aligner

    # ------------------------------------------------------------ input
    def add_samples(self, time_s: np.ndarray, gyro: np.ndarray, accel: np.ndarray) -> None:
        """IMU rows after those held: time (s), gyro and accel (body FRD; rad/s and m/s^2, or rad and
        m/s for increments)."""
        self.samples.add(time_s, gyro, accel)

    def add_fixes(self, gnss: GnssLog) -> np.ndarray:
        """Fixes after those held; returns which were taken (N,) bool: a fix whose epoch (its tag less
        the latency) the filter has already passed came too late, and is left out."""
        taken = gnss.time_s - self.options.latency_s > self.t_now + EPS_S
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

    def _extend_grid(self, final: bool, until_s: float = math.inf) -> None:
        """The coarse step's regular grid (from the first stamp, each step the last stamp at most
        step_s after the one before, at least the next stamp) as far as the samples fix it, or until_s: a boundary is final once a sample beyond the step after it is
        in (or the log has ended)."""
        t = self.samples.time_s
        if not len(t):
            return
        if not self.grid_t:
            self.grid_t.append(float(t[0]))
        step = self.options.step_s
        while self.grid_t[-1] < until_s:
            last = self.grid_t[-1]
            reach = last + step * (1.0 + 1e-9)
            if not final and t[-1] <= reach:
                return
            j = int(np.searchsorted(t, reach, side="right")) - 1
            j = max(j, int(np.searchsorted(t, last, side="right")))
            if j >= len(t):
                return
            phi, dv = self.samples.increments(last, float(t[j]))
            self.grid_t.append(float(t[j]))
            self.grid_phi.append(phi)
            self.grid_dv.append(dv)

    # ------------------------------------------------------------ the coarse step
    def try_coarse(self, now: bool = True, final: bool = False) -> Coarse | None:
        """The coarse solution once the data hold its window (then kept), else None with the reason in
        ``waiting_for``; now False: searched only once a second of samples has come since the last
        search; final: the samples are all in.  The grid is built and searched a SEARCH_S at a time
        (the window found is the same however far it is searched: it depends on the data up to its
        end only)."""
        if self.coarse is not None:
            return self.coarse
        if not now and self.samples.end_s - self.searched_at < 1.0:
            return None
        self.searched_at = self.samples.end_s
        while True:
            before = len(self.grid_t)
            self._extend_grid(final, (self.grid_t[-1] if self.grid_t else -math.inf) + SEARCH_S)
            if self._search() is not None or len(self.grid_t) == before:
                return self.coarse

    def _search(self) -> Coarse | None:
        gnss = self.gnss
        if gnss.fixes < 2:
            self.waiting_for = f"`gnss`: {gnss.fixes} GNSS fixes, at least 2 needed"
            return None
        t = np.array(self.grid_t)
        # the steps before the last fix's epoch: one at it would take the GNSS velocity's rate of change
        # from the fixes before it, where the whole log has the one after it (coarse.gnss_at)
        covered = int(np.searchsorted(t, gnss.time_s[-1] - self.options.latency_s, side="left"))
        first = int(np.searchsorted(t, gnss.time_s[0] - self.options.latency_s, side="left"))
        if covered - first < 2:
            self.waiting_for = "`gnss`: no filter step inside the GNSS fixes' span yet"
            return None
        grid = Grid(t[first:covered], np.array(self.grid_phi[first:covered - 1]).reshape(-1, 3),
                    np.array(self.grid_dv[first:covered - 1]).reshape(-1, 3))
        try:
            self.coarse = coarse_in_motion(grid, gnss, self.options.priors())
        except InputError as exc:
            self.waiting_for = str(exc)
            return None
        self._start_fine()
        return self.coarse

    def _start_fine(self) -> None:
        c, options = self.coarse, self.options
        lat, lon, h = c.position
        nav = Navigators(c.attitude[None], c.velocity, lat, lon, h, options.lever, options.latency_s)
        self.fine = FineFilter(nav, c.covariance, options.grade, options.latency_s, self.make_gains,
                               self.linearize_at)
        self.t_now = c.end_s
        epochs = self.gnss.time_s - options.latency_s
        self.next_fix = int(np.searchsorted(epochs, c.end_s + EPS_S, side="left"))

    # ------------------------------------------------------------ the fine filter
    def advance(self, gnss_through_s: float) -> int:
        """Run every step whose samples are in and whose fixes are (the fixes' epochs complete
        through gnss_through_s s: the last fix's epoch on an ordered stream, or inf for a whole log
        or a stream that has ended); returns the steps run."""
        ended = gnss_through_s == math.inf
        if self.try_coarse(now=ended, final=ended) is None:
            return 0
        fine = self.fine
        gnss = self.gnss
        epochs = gnss.time_s - self.options.latency_s
        table = gnss.table()
        bounds = self._bounds(epochs, gnss_through_s, ended)
        if len(bounds) > 1:
            phi, dv = self.samples.spans(np.array(bounds))
            for k in range(len(bounds) - 1):
                fine.propagate(phi[k], dv[k], bounds[k + 1] - bounds[k])
                self.t_now = bounds[k + 1]
                fixed = False
                while self.next_fix < len(epochs) and epochs[self.next_fix] <= self.t_now + EPS_S:
                    fine.update(table[self.next_fix])
                    self.used += 1
                    self.next_fix += 1
                    fixed = True
                fine.record_step(self.t_now)
                if self.on_step is not None:
                    self.on_step(StepView.of(fine, self.t_now, fixed))
        return len(bounds) - 1

    def _bounds(self, epochs: np.ndarray, gnss_through_s: float, ended: bool) -> list[float]:
        """The fine filter's step ends from now on, as far as the samples and the fixes fix them (the
        module docstring), the current time first: each the last stamp at most a step on, or a
        fix's epoch before it."""
        t = self.samples.time_s
        step = self.options.step_s
        out = [self.t_now]
        f = self.next_fix
        while True:
            now = out[-1]
            reach = now + step * (1.0 + 1e-9)
            if not ended and (t[-1] <= reach or gnss_through_s < reach):
                return out
            j = int(np.searchsorted(t, reach, side="right")) - 1
            j = max(j, int(np.searchsorted(t, now + EPS_S, side="left")))
            if j >= len(t):
                return out
            end = float(t[j])
            while f < len(epochs) and epochs[f] <= now + EPS_S:
                f += 1
            if f < len(epochs) and epochs[f] <= end + EPS_S:
                end = float(epochs[f])
            out.append(end)

    def result(self) -> AidedResult:
        """The answer at the last step run (InputError: no coarse window yet, or no step after it)."""
        if self.coarse is None:
            raise InputError(self.waiting_for)
        fine = self.fine
        h = fine.history
        if not h.time_s:
            raise InputError(f"`gnss`: no filter step after the coarse window (it ends at {self.coarse.end_s:.1f} s)")
        est = fine.estimate()
        nav, P = est.nav, est.P
        sd = np.sqrt(np.diag(P))
        euler, sigma = h.angles()
        steps_t = np.array(h.time_s)
        fixes = h.fixes
        judged = verdict(np.array([f.time_s for f in fixes]), np.array([f.nis_position for f in fixes]),
                         np.array([f.nis_velocity for f in fixes]), steps_t, sigma[:, 2], np.array(h.components))
        estimates = {
            "gyro_bias_rad_s": Estimated(nav.gyro_bias[0].copy(), sd[BG]),
            "accel_bias_m_s2": Estimated(nav.accel_bias[0].copy(), sd[BA]),
            "gyro_scale": Estimated(nav.gyro_scale[0].copy(), sd[SG]),
            "accel_scale": Estimated(nav.accel_scale[0].copy(), sd[SA]),
            "latency_s": Estimated(np.array([nav.latency_s[0]]), np.array([sd[TAU]])),
            "position_m": Estimated(np.zeros(3), sd[DP]),
            "velocity_m_s": Estimated(nav.velocity[0].copy(), sd[DV]),
        }
        return AidedResult(steps_t, euler, sigma, np.array(h.components),
                           (math.degrees(nav.lat_rad[0]), math.degrees(nav.lon_rad[0]), float(nav.height_m[0])),
                           nav.velocity[0].copy(), estimates, self.coarse, self.used, fixes, judged, [],
                           self.options.filter, h.single_fixes)


def align_in_motion(imu: ImuLog, gnss: GnssLog, options: AidedOptions,
                    gains: Callable[[np.ndarray], GainSource] | None = None, passes: int = 2,
                    checked: Checked | None = None, point: SensorPoint | None = None,
                    on_step: Callable[[StepView], None] | None = None) -> AidedResult:
    """The logs checked (:func:`.checks.check_logs`; ``checked``: already, with this result), coarse
    in motion, the fine filter to the logs' end (the module docstring), and the run's notes
    (:func:`.report.diagnose`).  gains(P0): the single filter's gain source (None:
    ``options.filter``'s own, in this process; a distributed run passes its subsystems',
    runtime.services.coordinator.motion); passes 2: a first pass of the Kalman filter finds the
    sensor errors, and the answer's pass takes its model at them (:func:`first_pass`; ``point``: found
    already); 1: the model at the running estimates, as a live stream must; on_step: the answer's
    pass's watcher (InMotion's)."""
    if checked is None:
        checked = check_logs(imu, gnss, options.grade, options.latency_s, options.lever_arm_m)
    gnss = checked.gnss
    if passes == 2 and point is None:
        point = first_pass(imu, gnss, options)
    aligner = InMotion.for_log(imu, options, gains, point if passes == 2 else None, on_step)
    aligner.add_fixes(gnss)
    aligner.advance(math.inf)
    result = aligner.result()
    return replace(result, warnings=checked.warnings + diagnose(result, options))


def align_beside(imu: ImuLog, gnss: GnssLog, options: AidedOptions, beside: str | None, passes: int = 2,
                 parallel: bool = True) -> tuple[AidedResult, AidedResult | None]:
    """The answer of ``options.filter`` and the answer of the filter ``beside`` on the same logs (the
    Kalman filter beside the ODF, the reference it is judged by; the ODF beside the Kalman filter,
    the decomposition's cost shown), sharing the checks and the first pass; beside None: none;
    parallel: the filter beside in a second process where there is a second core (False: where the
    caller already keeps the cores busy)."""
    if beside is None or beside == options.filter:
        beside = None
    # the filter beside runs in a second process where there is a second core (spawned now, so that
    # its start-up overlaps the checks and the first pass); the same numbers either way
    pool = _beside_pool() if beside is not None and parallel else None
    try:
        checked = check_logs(imu, gnss, options.grade, options.latency_s, options.lever_arm_m)
        point = first_pass(imu, checked.gnss, options) if passes == 2 else None
        args = (imu, gnss, replace(options, filter=beside or options.filter))
        kwargs = {"passes": passes, "checked": checked, "point": point}
        later = pool.submit(align_in_motion, *args, **kwargs) if pool is not None else None
        result = align_in_motion(imu, gnss, options, **kwargs)
        if beside is None:
            return result, None
        return result, (later.result() if later is not None else align_in_motion(*args, **kwargs))
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)   # its worker gone before the interpreter ends


def _beside_pool():
    """One spawned worker process where the machine has a second core, else None."""
    if (os.cpu_count() or 1) < 2:
        return None
    return ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"))


def coarse_of(imu: ImuLog, gnss: GnssLog, options: AidedOptions) -> Coarse:
    """The logs' checks and their coarse alignment in motion (InputError where the logs cannot be
    aligned: a check refused, logs too short, a vehicle that never moves)."""
    checked = check_logs(imu, gnss, options.grade, options.latency_s, options.lever_arm_m)
    aligner = InMotion.for_log(imu, options)
    aligner.add_fixes(checked.gnss)
    coarse = aligner.try_coarse(final=True)
    if coarse is None:
        raise InputError(aligner.waiting_for)
    return coarse


def first_pass(imu: ImuLog, gnss: GnssLog, options: AidedOptions) -> SensorPoint:
    """The Kalman filter's final sensor error estimates over the whole log, where the answer's pass
    takes its model's rates and specific force.  An error-state filter linearized on its running
    estimates turns its attitude error's covariance by its own gyro bias error (for a consumer IMU a
    degree a second, tens of degrees before the bias is found), which on a drive without turns moves
    information it does not have (the tilt that an accelerometer bias hides) into the states the
    drive shows: the roll of a consumer IMU on a straight drive 5 to 7 sigma off.  Taken at the
    sensor errors the whole log gives, the model's error is their final error."""
    aligner = InMotion.for_log(imu, replace(options, filter="kalman"))
    aligner.add_fixes(gnss)
    aligner.advance(math.inf)
    if aligner.fine is None:
        raise InputError(aligner.waiting_for)
    nav = aligner.fine.estimate().nav
    return SensorPoint(nav.gyro_bias[0].copy(), nav.gyro_scale[0].copy(), nav.accel_bias[0].copy(),
                       nav.accel_scale[0].copy())
