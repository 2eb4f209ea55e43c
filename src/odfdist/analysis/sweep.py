"""Sweep the sensor-model poles over a grid and compare computed observability with the paper.

For each 5-tuple (aN, aE, bN, bE, bD) of the given values, exactly:

* ``full``: the full 10-state model is completely observable;
* ``ordinary``: both subsystems of the ordinary (disjoint) decomposition are;
* ``overlapping``: both subsystems of the overlapping decomposition are;

beside the paper's conditions (4-4)..(4-6), Gamma (4-7) and Pi (4-8).  Observability
does not depend on the noise intensities, so only the poles vary.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from fractions import Fraction
from typing import Callable, Sequence

from ..decomposition.overlapping import assign_measurements
from ..errors import InputError
from ..model.alignment import (
    PARAMETER_NAMES,
    PARAMETER_TO_SENSOR,
    STATE_NAMES,
    alignment_matrices_exact,
)
from ..model.earth import earth_rate_ned_exact
from ..model.scenario import Scenario
from ..model.sensors import to_fraction
from .exact import krylov_rank, submatrix
from .paper_conditions import paper_full_observable, paper_gamma, paper_pi

#: (computed key, paper key) pairs compared in each case.
COMPARISONS = (("full", "paper_full"), ("ordinary", "paper_gamma"), ("overlapping", "paper_pi"))


def parse_values(text: str, name: str = "values") -> list[Fraction]:
    """'0,-1/2,-1/3' -> [0, -1/2, -1/3] exactly; duplicates are an error (``name`` in messages)."""
    items = [t for t in (part.strip() for part in text.split(",")) if t]
    if not items:
        raise InputError(f"{name}: {text!r} holds no value")
    values = [to_fraction(item, name) for item in items]
    if len(set(values)) != len(values):
        raise InputError(f"{name}: {text!r} repeats a value")
    return values


def fraction_text(value: Fraction) -> str:
    return str(value)


@dataclass(frozen=True)
class DecompositionIndex:
    """Index sets of one decomposition: per subsystem its states and measurements."""

    states: tuple[tuple[int, ...], ...]
    measurements: tuple[tuple[int, ...], ...]


def decomposition_index(subsystem_states: Sequence[Sequence[str]], C) -> DecompositionIndex:
    idx = {s: i for i, s in enumerate(STATE_NAMES)}
    states = [tuple(idx[s] for s in sub) for sub in subsystem_states]
    meas = assign_measurements(C, states)
    return DecompositionIndex(tuple(states), tuple(tuple(m) for m in meas))


def _subsystems_observable(A, C, dec: DecompositionIndex) -> list[bool]:
    out = []
    for s_idx, m_idx in zip(dec.states, dec.measurements):
        basis = krylov_rank(submatrix(A, s_idx, s_idx), submatrix(C, m_idx, s_idx))
        out.append(len(basis) == len(s_idx))
    return out


def analyze_case(params: dict[str, Fraction], omega_n: Fraction, omega_d: Fraction, gravity: Fraction,
                 ordinary: DecompositionIndex, overlapping: DecompositionIndex) -> dict:
    alphas = {PARAMETER_TO_SENSOR[k]: v for k, v in params.items()}
    A, C = alignment_matrices_exact(alphas, omega_n, omega_d, gravity)
    full = len(krylov_rank(A, C)) == len(A)
    ordinary_subs = _subsystems_observable(A, C, ordinary)
    overlapping_subs = _subsystems_observable(A, C, overlapping)
    case = {k: fraction_text(params[k]) for k in PARAMETER_NAMES}
    case.update(
        full=full,
        ordinary=all(ordinary_subs),
        overlapping=all(overlapping_subs),
        ordinary_subsystems=ordinary_subs,
        overlapping_subsystems=overlapping_subs,
        paper_full=paper_full_observable(params),
        paper_gamma=paper_gamma(params),
        paper_pi=paper_pi(params),
    )
    return case


def sweep(scenario: Scenario, values: Sequence[Fraction], ordinary: str = "ordinary", overlapping: str = "odf",
          progress: Callable[[int, int], None] | None = None) -> dict:
    """Every 5-tuple of ``values`` for (aN, aE, bN, bE, bD); returns {cases, disagreements, summary}."""
    values = [to_fraction(v, "values") for v in values]
    omega_n, omega_d = earth_rate_ned_exact(scenario.lat_deg, scenario.earth_rate_rad_s)
    gravity = to_fraction(scenario.gravity, "gravity")
    _, C = alignment_matrices_exact({s: Fraction(0) for s in PARAMETER_TO_SENSOR.values()}, omega_n, omega_d, gravity)
    ord_idx = decomposition_index(scenario.decomposition_states(ordinary), C)
    ovl_idx = decomposition_index(scenario.decomposition_states(overlapping), C)
    combos = list(itertools.product(values, repeat=5))
    cases, disagreements = [], []
    for count, combo in enumerate(combos, 1):
        params = dict(zip(PARAMETER_NAMES, combo))
        case = analyze_case(params, omega_n, omega_d, gravity, ord_idx, ovl_idx)
        cases.append(case)
        differ = [computed for computed, paper in COMPARISONS if case[computed] != case[paper]]
        if differ:
            disagreements.append({
                **{k: case[k] for k in PARAMETER_NAMES},
                "which": differ,
                **{key: case[key] for pair in COMPARISONS for key in pair},
            })
        if progress:
            progress(count, len(combos))
    summary = {
        "cases": len(cases),
        "disagreements": {
            computed: {
                "total": sum(1 for c in cases if c[computed] != c[paper]),
                "computed_true_paper_false": sum(1 for c in cases if c[computed] and not c[paper]),
                "computed_false_paper_true": sum(1 for c in cases if not c[computed] and c[paper]),
            }
            for computed, paper in COMPARISONS
        },
        # Claim 2 of the spec: Gamma is a subset of Pi.  Computed: ordinary observable => overlapping observable?
        "ordinary_not_overlapping": sum(1 for c in cases if c["ordinary"] and not c["overlapping"]),
        "overlapping_not_ordinary": sum(1 for c in cases if c["overlapping"] and not c["ordinary"]),
    }
    return {"cases": cases, "disagreements": disagreements, "summary": summary}
