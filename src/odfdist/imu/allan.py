"""Sensor noise measured from a log at rest: the overlapping Allan deviation and its noise terms.

For each axis the overlapping Allan deviation sigma(tau) of the rate (rad/s or m/s^2) is computed
(:func:`overlapping_adev`: IEEE Std 952-1997, annex C; NIST SP 1065, eq. 11, as allantools' ``oadev``
computes it, which the tests hold it to) on octave-spaced averaging times from one sample to a
fifth of the log, and the Allan variance is fitted by non-negative least squares as
the sum of the five classical terms (IEEE Std 952, table C.1; El-Sheimy, Hou and Niu, *IEEE
Trans. Instrum. Meas.* 57(1), 2008):

    sigma^2(tau) = 3 Q^2 / tau^2 + N^2 / tau + (2 ln 2 / pi) B^2 + K^2 tau / 3 + R^2 tau^2 / 2

Q quantization (rad; m/s), N white noise (angle random walk, rad/rt-s; velocity random walk,
m/s/rt-s), B bias instability (rad/s; m/s^2), K rate random walk (rad/s/rt-s; m/s^2/rt-s), R
rate ramp (rad/s^2; m/s^3: a sensor warming up after turn-on drifts so).
Each row of the fit is divided by the measured variance (a relative fit, every tau weighs alike
on the log-log plot) and weighted by the root of the number of independent averages at that tau.
A term's tau range is where it is the largest of the four in the fit, and a term is *seen* only
where it leads at MIN_LEADING_TAUS averaging times or more (a term leading at one tau is a kink
the fit bent, not a term the log shows); a term not seen has no range and its value is only an
upper bound of what the log can show.  The longest tau is a fifth of the log, so the slower terms
(bias instability, rate random walk) need logs five times longer than where they lead.  A
channel that reads one value throughout (a dead or disconnected sensor, or a noise-free
simulation) is *stuck*: it has no noise to measure.

Sway and vibration on a real vehicle are motion the sensor measures, not noise: the gyros see
the sway, the accelerometers the vibration, and the mechanization follows both.  Their deviation
has a hump (rising as tau below their period, falling as 1 / tau above it) that no sum of the four
terms follows.  So a sensor's white noise counts as *resolved* only where the fit follows the
measured deviation at every tau within RESOLVED_MISFIT standard errors of the estimate (the
deviation's relative standard error is about 1 / rt(2 (K - 1)) with K = T / tau averages); for an
unresolved sensor the log gives only an upper bound on its white noise, min over tau of
sigma(tau) rt(tau) (no term can exceed the whole), and the filter keeps the grade's figure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import nnls

from ..errors import InputError

TERMS = ("quantization", "white", "bias_instability", "rate_random_walk", "rate_ramp")
POWERS = np.array([-2.0, -1.0, 0.0, 1.0, 2.0])          # of tau in each term's Allan variance
#: Allan variance = COEFFICIENT * value^2 * tau^power
COEFFICIENT = np.array([3.0, 1.0, 2.0 * math.log(2.0) / math.pi, 1.0 / 3.0, 0.5])
MIN_CLUSTERS = 5        # the longest tau is a fifth of the log
RESOLVED_MISFIT = 5.0   # standard errors: a fit further from the measured deviation anywhere is not the noise
MIN_LEADING_TAUS = 3    # a term is seen where it leads at this many averaging times or more
AXIS_NAMES = ("gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z")


@dataclass(frozen=True)
class NoiseTerm:
    """One fitted term: value (SI, see the module docstring) and the tau range (s) where it leads."""

    name: str
    value: float
    tau_range_s: tuple[float, float] | None


@dataclass(frozen=True)
class AxisNoise:
    """One axis: taus_s (T,), adev (T,) measured (rad/s or m/s^2), and the fitted terms by name."""

    axis: str
    taus_s: np.ndarray
    adev: np.ndarray
    terms: dict[str, NoiseTerm]
    duration_s: float = 0.0
    stuck_at: float | None = None   # the one value a stuck channel reads (rad/s or m/s^2); None: it varies

    def fitted_adev(self, taus_s: np.ndarray) -> np.ndarray:
        values = np.array([self.terms[t].value for t in TERMS])
        return np.sqrt(term_variances(values, taus_s).sum(axis=1))

    @property
    def white(self) -> float:
        return self.terms["white"].value

    @property
    def misfit(self) -> float:
        """The fit's largest departure from the measured deviation, in standard errors of the estimate
        (infinite for a column that does not vary)."""
        if not np.all(self.adev > 0):
            return math.inf
        clusters = self.duration_s / self.taus_s
        return float(np.max(np.abs(np.log(self.fitted_adev(self.taus_s) / self.adev)) * np.sqrt(2 * (clusters - 1))))

    @property
    def resolved(self) -> bool:
        return self.misfit <= RESOLVED_MISFIT

    def shortest_log_s(self, term: str) -> float | None:
        """The shortest log, s, in which ``term`` would be seen: where the fit's value for it (an
        upper bound where not seen) would lead the others from some tau, the log must reach
        MIN_LEADING_TAUS half-octave taus beyond it, its longest a fifth of the log; None where the
        fit gives the term nothing (no log length is implied)."""
        values = np.array([self.terms[t].value for t in TERMS])
        i = TERMS.index(term)
        if values[i] <= 0:
            return None
        taus = np.logspace(-3, 8, 221)
        shares = term_variances(values, taus)
        leads = np.nonzero(np.argmax(shares, axis=1) == i)[0]
        if not len(leads):
            return None
        return float(taus[leads[0]] * 2.0 ** ((MIN_LEADING_TAUS - 1) / 2.0) * MIN_CLUSTERS)

    @property
    def white_upper_bound(self) -> float:
        """What the white noise cannot exceed: min over tau of sigma(tau) rt(tau)."""
        return float(np.min(self.adev * np.sqrt(self.taus_s)))


def term_variances(values: np.ndarray, taus_s: np.ndarray) -> np.ndarray:
    """(T, 5) Allan variance of each term at each tau."""
    return COEFFICIENT[None, :] * values[None, :] ** 2 * np.asarray(taus_s)[:, None] ** POWERS[None, :]


def octave_taus(dt_s: float, duration_s: float) -> np.ndarray:
    """Averaging times dt * 2^(j/2), j = 0, 1, ..., up to duration / MIN_CLUSTERS."""
    top = duration_s / MIN_CLUSTERS
    if top < 4 * dt_s:
        raise InputError(f"noise: a {duration_s:g} s log is too short for an Allan analysis (needs >= "
                         f"{20 * dt_s:g} s)")
    j = np.arange(0, int(2 * math.log2(top / dt_s)) + 1)
    return dt_s * 2.0 ** (j / 2.0)


def fit_terms(taus_s: np.ndarray, avar: np.ndarray, duration_s: float) -> np.ndarray:
    """(5,) non-negative term values (Q, N, B, K, R) fitting the Allan variance ``avar`` (T,)."""
    weight = np.sqrt(duration_s / taus_s) / avar
    design = COEFFICIENT[None, :] * taus_s[:, None] ** POWERS[None, :] * weight[:, None]
    coefficients, _ = nnls(design, avar * weight)
    return np.sqrt(coefficients)


def overlapping_adev(rate: np.ndarray, dt_s: float, taus_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(taus used (T,), s; sigma (T,)): the overlapping Allan deviation of rate samples (N,) at
    averaging times ``taus_s`` rounded to whole samples m (each once, 0 < m <= N), NIST SP 1065
    eq. (11) on the phase x (the rate less its mean, integrated from x_0 = 0):
    sigma^2(m dt) = sum_i (x_(i+2m) - 2 x_(i+m) + x_i)^2 / (2 (m dt)^2 (N + 1 - 2m)), 0 where
    N + 1 <= 2m (no second difference fits)."""
    y = np.asarray(rate, dtype=float)
    phase = np.concatenate([[0.0], np.cumsum(y - y.mean()) * dt_s])
    m = np.unique(np.round(np.asarray(taus_s, dtype=float) / dt_s))
    m = m[(m > 0) & (m < len(phase))].astype(int)
    adev = np.empty(len(m))
    for j, mj in enumerate(m):
        second = phase[2 * mj:] - 2.0 * phase[mj:len(phase) - mj] + phase[:len(phase) - 2 * mj]
        adev[j] = math.sqrt(float(second @ second) / (2.0 * len(second))) / (mj * dt_s) if len(second) else 0.0
    return m * dt_s, adev


def axis_noise(axis: str, rate: np.ndarray, dt_s: float) -> AxisNoise:
    """The Allan deviation of one axis's rate samples (N,) and its fitted terms."""
    duration = len(rate) * dt_s
    taus_out, adev = overlapping_adev(rate, dt_s, octave_taus(dt_s, duration))
    if np.ptp(rate) == 0:   # one value throughout: nothing to measure (module docstring)
        return AxisNoise(axis, taus_out, np.zeros_like(adev), {t: NoiseTerm(t, 0.0, None) for t in TERMS}, duration,
                         float(rate[0]))
    keep = adev > 0
    if keep.sum() < 3:   # a noise-free column (a simulation): nothing to measure, so nothing resolved
        return AxisNoise(axis, taus_out, adev, {t: NoiseTerm(t, 0.0, None) for t in TERMS}, duration)
    taus_out, adev = taus_out[keep], adev[keep]
    values = fit_terms(taus_out, adev ** 2, duration)
    shares = term_variances(values, taus_out)
    leading = np.argmax(shares, axis=1)
    terms = {}
    for i, name in enumerate(TERMS):
        where = taus_out[leading == i]
        rng = (float(where.min()), float(where.max())) if len(where) >= MIN_LEADING_TAUS and values[i] > 0 else None
        terms[name] = NoiseTerm(name, float(values[i]), rng)
    return AxisNoise(axis, taus_out, adev, terms, duration)


@dataclass(frozen=True)
class NoiseReport:
    """The six axes' noise (gyro x, y, z then accel x, y, z) of a log at rest, and what the
    filter takes from it: ARW (rad/rt-s) and VRW (m/s/rt-s), the largest axis of each."""

    axes: tuple[AxisNoise, ...]
    duration_s: float
    dt_s: float

    @property
    def gyro(self) -> tuple[AxisNoise, ...]:
        return self.axes[:3]

    @property
    def accel(self) -> tuple[AxisNoise, ...]:
        return self.axes[3:]

    def sensor(self, name: str) -> tuple[AxisNoise, ...]:
        return self.gyro if name == "gyro" else self.accel

    def resolved(self, sensor: str) -> bool:
        """Whether every axis of ``sensor`` (gyro, accel) follows the noise model (module docstring)."""
        return all(a.resolved for a in self.sensor(sensor))

    @property
    def stuck(self) -> tuple[AxisNoise, ...]:
        """The axes that read one value throughout."""
        return tuple(a for a in self.axes if a.stuck_at is not None)

    @property
    def longest_tau_s(self) -> float:
        return float(max(a.taus_s.max() for a in self.axes))

    def white(self, sensor: str) -> float:
        """The largest axis's white noise (rad/rt-s or m/s/rt-s): the fitted one where resolved, else the
        upper bound."""
        axes = self.sensor(sensor)
        return max(a.white if self.resolved(sensor) else a.white_upper_bound for a in axes)

    @property
    def arw_rad_rt_s(self) -> float:
        return self.white("gyro")

    @property
    def vrw_m_s_rt_s(self) -> float:
        return self.white("accel")


def measure_noise(gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray, dt_s: float) -> NoiseReport:
    """The noise of every axis from rate samples gyro (N, 3) rad/s and accel (N, 3) m/s^2 at rest."""
    columns = np.column_stack([gyro_rad_s, accel_m_s2])
    axes = tuple(axis_noise(name, columns[:, i], dt_s) for i, name in enumerate(AXIS_NAMES))
    return NoiseReport(axes, len(columns) * dt_s, dt_s)
