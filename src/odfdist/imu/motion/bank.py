"""Heading hypotheses: a Gaussian sum of error-state filters, so that a heading known to tens of
degrees, or not at all, is carried honestly by filters that each stay small-angle.

A heading error beyond 10 to 15 deg breaks the error-state model (it is linear in psi), and a
filter linearized on a drifting estimate then takes information the motion does not give.  So
where the heading's 1 sigma exceeds SPLIT_DEG (after the coarse step, or later when the drive
stops giving heading and the gyro bias lets it drift), the one Gaussian is split along the
heading direction into components of COMPONENT_SIGMA_DEG (Alspach and Sorenson, "Nonlinear
Bayesian estimation using Gaussian sum approximations", IEEE TAC 17(4), 1972; the bank of yaw
hypotheses of PX4's EKF-GSF yaw estimator, driven here by every error state):

    u = P e_h / sigma_h^2,   x_j = u a_j,   P_j = P - (sigma_h^2 - s^2) u u^T,   w_j ~ N(a_j; 0, sigma_h^2 - s^2)

(e_h the error states' direction of a turn about the down axis, sigma_h^2 = e_h^T P e_h, x_j the
error hypothesis j assumes; a_j offsets 2 s apart over +-3 sigma), so that the sum has
the one Gaussian's mean and covariance and each component the small heading error the model
needs.  Where 3 sigma passes 180 deg the heading is not Gaussian any more: the components go
round the whole circle, equally weighted, each the one Gaussian with its heading moved (alone)
and its heading's row and column scaled to s (the correlations kept, the other states'
covariance unchanged).  Each component
is a full filter on its own solution; at a fix its weight is multiplied by its innovation's
likelihood N(nu_j; 0, S_j).  Components whose weight falls below PRUNE_WEIGHT are dropped;
neighbours in heading whose attitudes agree within MERGE_DISTANCE (a squared Mahalanobis
distance under their summed covariance) are merged by moments; one that is left alone is the
single filter again.  The answer is the sum's mean and covariance (moment matched about the
heaviest component), so a heading that two hypotheses 180 deg apart still share has a 1 sigma
of about 90 deg, and is not claimed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .navigation import Navigators
from .states import STATES, TH

COMPONENT_SIGMA_DEG = 5.0   # each hypothesis' heading 1 sigma, deg
SPLIT_DEG = 10.0            # a heading 1 sigma beyond this is split, deg
MERGE_DISTANCE = 0.5        # neighbours closer than this (squared Mahalanobis, attitude) merge
PRUNE_WEIGHT = 1e-5         # a hypothesis below this weight is dropped
MAX_COMPONENTS = 36


@dataclass(frozen=True)
class Estimate:
    """The bank's answer: nav (one solution, the sum's mean), P (STATES, STATES) its covariance,
    components: how many hypotheses were alive, top_weight: the heaviest one's weight."""

    nav: Navigators
    P: np.ndarray
    components: int
    top_weight: float


def heading_direction(attitude: np.ndarray) -> np.ndarray:
    """e_h (..., STATES): the error states' direction of a change of heading alone at C_nb (..., 3, 3):
    a turn about the navigation frame's down axis, th = C^T (0, 0, 1)."""
    e = np.zeros(attitude.shape[:-2] + (STATES,))
    e[..., TH] = attitude[..., 2, :]
    return e


def heading_sigma_deg(nav: Navigators, P: np.ndarray) -> np.ndarray:
    """The heading's 1 sigma, deg, of each solution's covariance P (N, STATES, STATES)."""
    e = heading_direction(nav.attitude)
    return np.degrees(np.sqrt(np.maximum(np.einsum("ni,nij,nj->n", e, P, e), 0.0)))


def split(nav: Navigators, P: np.ndarray, log_weight: float = 0.0
          ) -> tuple[Navigators, np.ndarray, np.ndarray]:
    """One solution nav (1) with covariance P (STATES, STATES) as hypotheses (the module
    docstring): (their solutions (N), covariances (N, STATES, STATES), log weights (N,))."""
    s = math.radians(COMPONENT_SIGMA_DEG)
    e = heading_direction(nav.attitude[0])
    Pe = P @ e
    var = float(e @ Pe)
    spread = var - s * s
    if spread <= 0.0:
        return nav, P[None].copy(), np.array([log_weight])
    spacing = 2.0 * s
    if 3.0 * math.sqrt(var) >= math.pi:     # round the circle, equally likely
        count = min(MAX_COMPONENTS, int(math.ceil(2.0 * math.pi / spacing)))
        offsets = (np.arange(count) - count // 2) * (2.0 * math.pi / count)
        log_w = np.zeros(count)
        # far off, the regression on heading means nothing: the heading alone turned, its variance
        # scaled to s^2 (a congruence: the correlations kept, the other states' covariance unchanged)
        shifts = offsets[:, None] * e[None, :]
        S = np.eye(len(e)) - (1.0 - s / math.sqrt(var)) * np.outer(e, e)
        P_j = S @ P @ S.T
    else:
        half = int(math.ceil(3.0 * math.sqrt(spread) / spacing))
        if 2 * half + 1 > MAX_COMPONENTS:
            half = (MAX_COMPONENTS - 1) // 2
            spacing = 3.0 * math.sqrt(spread) / half
        offsets = np.arange(-half, half + 1) * spacing
        log_w = -0.5 * offsets ** 2 / spread
        u = Pe / var                          # the regression of every state on heading
        shifts = offsets[:, None] * u[None, :]
        P_j = P - spread * np.outer(u, u)     # given the heading to within s: its variance then s^2
    log_w = log_w - _logsumexp(log_w) + log_weight
    parts = nav.select(np.zeros(len(offsets), dtype=int))
    parts.correct(shifts)       # hypothesis j: the estimate's error is shifts[j]
    return parts, np.broadcast_to(0.5 * (P_j + P_j.T), (len(offsets),) + P.shape).copy(), log_w


def _logsumexp(x: np.ndarray) -> float:
    top = float(np.max(x))
    return top + math.log(float(np.sum(np.exp(x - top))))


def normalized(log_w: np.ndarray) -> np.ndarray:
    """Log weights summing to one."""
    return log_w - _logsumexp(log_w)


def moments(nav: Navigators, P: np.ndarray, log_w: np.ndarray, members: np.ndarray | None = None
            ) -> tuple[Navigators, np.ndarray, float]:
    """The mean (one solution) and covariance (STATES, STATES) of the hypotheses ``members`` (all:
    None), moment matched about the heaviest, and their summed weight."""
    idx = np.arange(nav.count) if members is None else np.asarray(members)
    w = np.exp(log_w[idx] - _logsumexp(log_w[idx]))
    top = int(idx[np.argmax(w)])
    d = nav.difference(top)[idx]
    mean = w @ d
    centred = d - mean
    cov = np.einsum("k,kij->ij", w, P[idx]) + np.einsum("k,ki,kj->ij", w, centred, centred)
    out = nav.select(np.array([top]))
    out.correct(mean[None])
    return out, 0.5 * (cov + cov.T), float(np.exp(_logsumexp(log_w[idx])))


def merge_neighbours(nav: Navigators, P: np.ndarray, log_w: np.ndarray
                     ) -> tuple[Navigators, np.ndarray, np.ndarray]:
    """Neighbours in heading whose attitudes agree within MERGE_DISTANCE merged by moments."""
    if nav.count < 2:
        return nav, P, log_w
    top = int(np.argmax(log_w))
    d = nav.difference(top)
    heading = np.arctan2(nav.attitude[:, 1, 0], nav.attitude[:, 0, 0])
    order = np.argsort((heading - heading[top] + np.pi) % (2.0 * np.pi))
    groups: list[list[int]] = [[int(order[0])]]
    for k in order[1:]:
        last = groups[-1][-1]
        delta = d[k, TH] - d[last, TH]
        S = P[k, TH, TH] + P[last, TH, TH]
        if float(delta @ np.linalg.solve(S, delta)) < MERGE_DISTANCE:
            groups[-1].append(int(k))
        else:
            groups.append([int(k)])
    if len(groups) == nav.count:
        return nav, P, log_w
    navs, covs, weights = [], [], []
    for g in groups:
        if len(g) == 1:
            navs.append(nav.select(np.array(g)))
            covs.append(P[g[0]])
            weights.append(log_w[g[0]])
        else:
            n1, c1, w1 = moments(nav, P, log_w, np.array(g))
            navs.append(n1)
            covs.append(c1)
            weights.append(math.log(w1) if w1 > 0 else -np.inf)
    return Navigators.stack(navs), np.array(covs), np.array(weights)


def prune(nav: Navigators, P: np.ndarray, log_w: np.ndarray) -> tuple[Navigators, np.ndarray, np.ndarray]:
    """The hypotheses of weight PRUNE_WEIGHT and more (the heaviest always), weights renormalized."""
    w = normalized(log_w)
    keep = w >= math.log(PRUNE_WEIGHT)
    keep[int(np.argmax(w))] = True
    if keep.all():
        return nav, P, w
    return nav.select(keep), P[keep], normalized(w[keep])
