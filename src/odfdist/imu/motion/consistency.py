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


def windowed(time_s: np.ndarray, values: np.ndarray, window_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(mean of values over the fixes in (t - window_s, t], count of them) at each fix."""
    start = np.searchsorted(time_s, time_s - window_s, side="right")
    running = np.concatenate([[0.0], np.cumsum(values)])
    count = np.arange(1, len(time_s) + 1) - start
    return (running[1:] - running[start]) / count, count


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


def verdict(fix_time_s: np.ndarray, nis_position: np.ndarray, nis_velocity: np.ndarray,
            step_time_s: np.ndarray, heading_sigma_deg: np.ndarray, components: np.ndarray) -> Verdict:
    """The module docstring's consistency and claims from the fixes' NIS and the steps' heading 1 sigma."""
    t = np.asarray(fix_time_s, dtype=float)
    if not len(t):
        return Verdict(t, t, t, t, [], [], float("nan"), float("nan"))
    pos, count = windowed(t, np.asarray(nis_position) / DOF, WINDOW_S)
    vel, _ = windowed(t, np.asarray(nis_velocity) / DOF, WINDOW_S)
    start = np.searchsorted(t, t - WINDOW_S, side="right")
    bound = bound_ratio(count, t - t[start])
    ok_at_fix = (pos <= bound) & (vel <= bound)
    # the claim at each step: sigma below KNOWN_DEG, one hypothesis, the last window before it consistent
    last_fix = np.searchsorted(t, step_time_s, side="right") - 1
    consistent = np.where(last_fix >= 0, ok_at_fix[np.maximum(last_fix, 0)], True)
    holds = (np.asarray(heading_sigma_deg) < KNOWN_DEG) & (np.asarray(components) == 1) & consistent
    claims: list[tuple[float, float | None]] = []
    for k, h in enumerate(holds):
        if h and (not claims or claims[-1][1] is not None):
            claims.append((float(step_time_s[k]), None))
        elif not h and claims and claims[-1][1] is None:
            claims[-1] = (claims[-1][0], float(step_time_s[k]))
    return Verdict(t, pos, vel, bound, _spans(t, pos, bound), _spans(t, vel, bound),
                   float(np.mean(nis_position) / DOF), float(np.mean(nis_velocity) / DOF), claims)
