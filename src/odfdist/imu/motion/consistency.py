"""Whether the filter's innovations agree with their covariance, and what it may claim.

At every fix the normalized innovation squared NIS = z^T S^-1 z of the position and of the
velocity (each chi-square with 3 degrees of freedom when the model holds) is kept; over the fixes
of the last WINDOW_S their mean over 3 is compared with its chi-square bound at the chance
FALSE_ALARM a window: a mean of n_eff independent chi-square(3) / 3, n_eff the fixes in the
window at most EFFECTIVE_RATE_HZ apart (a receiver's errors are correlated over a second or so;
counting every fix of a 10 Hz receiver as independent would make the bound too tight).  A window
beyond its bound is inconsistent: the data contradict the model (a latency or a lever arm wrong
beyond their priors, GNSS noise above its stated sigma, a grade better than the sensor, two logs
that are not the same drive), and the 1 sigma reported cannot be taken at its word there.

Heading is claimed known to KNOWN_DEG when its 1 sigma is below KNOWN_DEG, one hypothesis is
left and the last window is consistent; the claim is withdrawn when any of them stops holding.
``heading_known_s`` is when the claim standing at the end was made (None: it is not standing).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy.special import chdtri

WINDOW_S = 20.0            # the consistency window, s
FALSE_ALARM = 1e-3         # a consistent window is called inconsistent with this chance
EFFECTIVE_RATE_HZ = 1.0    # fixes counted as independent at most this often
KNOWN_DEG = 1.0            # heading "known" below this 1 sigma, deg
DOF = 3


@dataclass(frozen=True)
class Span:
    """A span of time (s) and the worst windowed NIS ratio in it (mean NIS / its degrees of freedom)."""

    start_s: float
    end_s: float
    worst: float


@dataclass(frozen=True)
class Verdict:
    """The run's consistency: the windowed NIS ratios at every fix (position, velocity, each (F,)),
    their bound (F,), the inconsistent spans of each, the whole run's mean ratios; the heading
    claims (start, end) and the one standing at the end (heading_known_s, None: none)."""

    time_s: np.ndarray
    position_ratio: np.ndarray
    velocity_ratio: np.ndarray
    bound: np.ndarray
    position_spans: list[Span]
    velocity_spans: list[Span]
    mean_position_ratio: float
    mean_velocity_ratio: float
    claims: list[tuple[float, float | None]] = field(default_factory=list)

    @property
    def consistent(self) -> bool:
        return not self.position_spans and not self.velocity_spans

    @property
    def heading_known_s(self) -> float | None:
        return self.claims[-1][0] if self.claims and self.claims[-1][1] is None else None

    def worst(self) -> tuple[str, Span] | None:
        """The worst inconsistent span and which measurement ("position", "velocity"), or None."""
        spans = [("position", s) for s in self.position_spans] + [("velocity", s) for s in self.velocity_spans]
        return max(spans, key=lambda p: p[1].worst) if spans else None


def bound_ratio(n_fixes: np.ndarray, span_s: np.ndarray) -> np.ndarray:
    """The upper FALSE_ALARM bound of a mean of chi-square(DOF) / DOF over n_eff independent fixes."""
    n_eff = np.maximum(1.0, np.minimum(n_fixes, np.floor(span_s * EFFECTIVE_RATE_HZ) + 1.0))
    return chdtri(DOF * n_eff, FALSE_ALARM) / (DOF * n_eff)     # chi2 quantile 1 - FALSE_ALARM


def _spans(time_s: np.ndarray, ratio: np.ndarray, bound: np.ndarray) -> list[Span]:
    bad = ratio > bound
    spans, start = [], None
    for k, b in enumerate(bad):
        if b and start is None:
            start = k
        if start is not None and (not b or k == len(bad) - 1):
            end = k if b else k - 1
            spans.append(Span(float(time_s[start]), float(time_s[end]), float(ratio[start:end + 1].max())))
            start = None
    return spans


class RunningConsistency:
    """The module docstring's windows, bound and claim rule one fix and one step at a time (the
    report's :func:`verdict`, and the dashboard as the run goes): ``fix`` returns the fix's (position
    ratio, velocity ratio, bound), ``step`` whether heading's claim holds at the step (the last window
    of the fixes at or before it consistent; none yet: consistent)."""

    def __init__(self) -> None:
        self.window: deque[tuple[float, tuple[float, float]]] = deque()   # (time_s, the running sums before it)
        self.sums = (0.0, 0.0)                              # the running sums of NIS / DOF: position, velocity
        self.reached: deque[tuple[float, bool]] = deque()   # (fix time_s, consistent) no step has reached yet
        self.consistent = True                              # the last window reached: consistent (none yet: True)
        self.bounds: dict[tuple[int, int], float] = {}

    def bound(self, count: int, span_s: float) -> float:
        """bound_ratio of a window of count fixes over span_s, kept by what it depends on (the fixes
        and the whole 1 / EFFECTIVE_RATE_HZ in the span): a chi-square quantile costs 0.3 ms."""
        key = (count, math.floor(span_s * EFFECTIVE_RATE_HZ))
        if key not in self.bounds:
            self.bounds[key] = float(bound_ratio(np.array([count]), np.array([span_s]))[0])
        return self.bounds[key]

    def fix(self, time_s: float, nis_position: float, nis_velocity: float) -> tuple[float, float, float]:
        before = self.sums
        self.sums = (before[0] + nis_position / DOF, before[1] + nis_velocity / DOF)
        self.window.append((time_s, before))
        while self.window[0][0] <= time_s - WINDOW_S:
            self.window.popleft()
        count = len(self.window)
        start_s, at_start = self.window[0]
        position = (self.sums[0] - at_start[0]) / count
        velocity = (self.sums[1] - at_start[1]) / count
        bound = self.bound(count, time_s - start_s)
        self.reached.append((time_s, bool(position <= bound and velocity <= bound)))
        return position, velocity, bound

    def step(self, time_s: float, heading_sigma_deg: float, components: int) -> bool:
        while self.reached and self.reached[0][0] <= time_s:
            self.consistent = self.reached.popleft()[1]
        return bool(heading_sigma_deg < KNOWN_DEG and components == 1 and self.consistent)


def verdict(fix_time_s: np.ndarray, nis_position: np.ndarray, nis_velocity: np.ndarray,
            step_time_s: np.ndarray, heading_sigma_deg: np.ndarray, components: np.ndarray) -> Verdict:
    """The module docstring's consistency and claims from the fixes' NIS and the steps' heading 1 sigma."""
    t = np.asarray(fix_time_s, dtype=float)
    if not len(t):
        return Verdict(t, t, t, t, [], [], float("nan"), float("nan"))
    running = RunningConsistency()
    pos, vel, bound = np.array([running.fix(float(tk), float(p), float(v))
                                for tk, p, v in zip(t, nis_position, nis_velocity)]).T
    claims: list[tuple[float, float | None]] = []
    for time_s, sigma, alive in zip(step_time_s, heading_sigma_deg, components):
        holds = running.step(float(time_s), float(sigma), int(alive))
        if holds and (not claims or claims[-1][1] is not None):
            claims.append((float(time_s), None))
        elif not holds and claims and claims[-1][1] is None:
            claims[-1] = (claims[-1][0], float(time_s))
    return Verdict(t, pos, vel, bound, _spans(t, pos, bound), _spans(t, vel, bound),
                   float(np.mean(nis_position) / DOF), float(np.mean(nis_velocity) / DOF), claims)
