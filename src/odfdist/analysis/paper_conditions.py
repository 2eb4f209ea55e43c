"""The paper's observability conditions as predicates on (aN, aE, bN, bE, bD).

aN, aE are the accelerometer poles alpha_N, alpha_E and bN, bE, bD the gyro poles
beta_N, beta_E, beta_D of eq. (2-2), 1/s.  These restate what the paper says; the
computed answers live in :mod:`.observability` and :mod:`.sweep`.
"""

from __future__ import annotations

from collections import Counter
from fractions import Fraction
from typing import Mapping

Params = Mapping[str, Fraction]


def paper_full_observable(p: Params) -> bool:
    """(4-4) aE < 0, bE < 0; (4-5) aN <= 0, bN <= 0, bD <= 0, bE != bD;
    (4-6) no three or more of the five parameters share one value."""
    cond_4_4 = p["aE"] < 0 and p["bE"] < 0
    cond_4_5 = p["aN"] <= 0 and p["bN"] <= 0 and p["bD"] <= 0 and p["bE"] != p["bD"]
    cond_4_6 = max(Counter(p[k] for k in ("aN", "aE", "bN", "bE", "bD")).values()) < 3
    return cond_4_4 and cond_4_5 and cond_4_6


def _common_signs(p: Params) -> bool:
    return p["aN"] < 0 and p["aE"] < 0 and p["bE"] < 0 and p["bN"] <= 0 and p["bD"] <= 0


def paper_gamma(p: Params) -> bool:
    """Gamma (4-7): ordinary decomposition completely observable, as the paper states it."""
    return _common_signs(p) and (p["aN"] - p["bE"]) * (p["bE"] - p["bD"]) * (p["bD"] - p["aN"]) * (p["aE"] - p["bN"]) != 0


def paper_pi(p: Params) -> bool:
    """Pi (4-8): overlapping decomposition completely observable, as the paper states it."""
    return _common_signs(p) and (p["aN"] - p["bE"]) * (p["bE"] - p["bD"]) * (p["bD"] - p["aN"]) != 0
