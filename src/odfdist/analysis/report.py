"""One-system analysis report: what ``odfdist analyze`` prints, as a plain dict."""

from __future__ import annotations

import itertools
from fractions import Fraction

import numpy as np

from ..decomposition.overlapping import decompose
from ..filters.gains import solve_or_explain
from ..filters.riccati import RiccatiError
from ..model.alignment import PARAMETER_NAMES, PARAMETER_TO_SENSOR, SENSOR_STATES
from ..model.scenario import Scenario
from .observability import controllability, observability, pbh_observability
from .paper_conditions import paper_full_observable, paper_gamma, paper_pi


def scenario_parameters(scenario: Scenario) -> dict[str, Fraction]:
    return {k: scenario.sensors[PARAMETER_TO_SENSOR[k]].alpha_per_s for k in PARAMETER_NAMES}


def _decomposition_report(system, subsystem_states) -> dict:
    """Each subsystem's exact observability and whether its own ARE (eq. 3-12 on A~_ii) is solvable."""
    dec = decompose(system, subsystem_states)
    subs = []
    for i, sub in enumerate(dec.subsystems):
        r = observability(system, sub.state_names, sub.measurement_names)
        subs.append({
            "states": list(sub.state_names), "measurements": list(sub.measurement_names),
            "observable": r.complete, "rank": r.rank, "n": r.n,
            "unobservable": [dict(d) for d in r.directions],
            "stabilizing_are": stabilizing_are(dec.subsystem_model(i), f"subsystem {i + 1}"),
        })
    return {
        "observable": all(s["observable"] for s in subs),
        "stabilizing_are": all(s["stabilizing_are"]["exists"] for s in subs),
        "rank": sum(s["rank"] for s in subs),
        "n": sum(s["n"] for s in subs),
        "subsystems": subs,
    }


def stabilizing_are(system, what: str = "full system") -> dict:
    """Does the filter ARE of ``system`` have a stabilizing solution, and is it positive definite?
    ``reason`` says why not, naming the modes to blame."""
    try:
        sol = solve_or_explain(system, what)
    except RiccatiError as exc:
        return {"exists": False, "positive_definite": False, "reason": str(exc)}
    S = system.state_scale
    min_eig = float(np.linalg.eigvalsh(sol.P / np.outer(S, S)).min())
    return {"exists": True, "positive_definite": min_eig > 1e-12, "min_scaled_eigenvalue": min_eig, "reason": None}


def analyze_scenario(scenario: Scenario) -> dict:
    """Full system and every decomposition the scenario names (``decompositions``, by name)."""
    system = scenario.system()
    full = observability(system)
    pbh = pbh_observability(system)
    ctrb = controllability(system)
    params = scenario_parameters(scenario)
    return {
        "parameters": {k: str(v) for k, v in params.items()},
        "q": {s: scenario.sensors[s].q for s in SENSOR_STATES},
        "lat_deg": scenario.lat_deg,
        "full": {
            "observable": full.complete, "rank": full.rank, "n": full.n,
            "pbh": {"observable": pbh.observable, "min_relative_singular_value": pbh.min_relative_singular_value,
                    "tol": pbh.tol, "rank_deficient_eigenvalues": [str(e) for e in pbh.rank_deficient]},
        },
        "decompositions": {name: _decomposition_report(system, states)
                           for name, states in scenario.decompositions.items()},
        "controllable": ctrb.complete,
        "controllability": {"rank": ctrb.rank, "n": ctrb.n, "uncontrollable": [dict(d) for d in ctrb.directions]},
        "unobservable": [dict(d) for d in full.directions],
        "stabilizing_are": stabilizing_are(system),
        "paper": {"full": paper_full_observable(params), "gamma": paper_gamma(params), "pi": paper_pi(params)},
    }


PBH_MAX_STATES = 200   # the numeric PBH test takes one SVD per eigenvalue: O(n^4)


def analyze_general(problem) -> dict:
    """A general system (``--system``): the numeric PBH test (up to PBH_MAX_STATES states) and
    the stabilizing ARE of the full system and of every subsystem of every decomposition."""
    system = problem.system()

    def pbh(s):
        if s.n_states > PBH_MAX_STATES:
            return None
        r = pbh_observability(s.scaled())
        return {"observable": r.observable, "min_relative_singular_value": r.min_relative_singular_value}

    decompositions = {}
    for name, states in problem.decompositions.items():
        dec = decompose(system, states)
        subs = []
        for i, sub in enumerate(dec.subsystems):
            model = dec.subsystem_model(i)
            subs.append({"states": list(sub.state_names), "measurements": list(sub.measurement_names),
                         "n": sub.n_states, "pbh": pbh(model),
                         "stabilizing_are": stabilizing_are(model, f"{name} subsystem {i + 1}")})
        decompositions[name] = {"stabilizing_are": all(s["stabilizing_are"]["exists"] for s in subs),
                                "subsystems": subs}
    return {"system": problem.name, "n": system.n_states, "m": system.n_measurements, "p": system.n_noises,
            "full": {"pbh": pbh(system), "stabilizing_are": stabilizing_are(system)},
            "decompositions": decompositions}


def noise_rank_study(scenario: Scenario) -> list[dict]:
    """Claim 3: for every subset of sensor states with q set to 0, is (A, G Q^1/2)
    controllable, and does a stabilizing (positive definite) ARE solution exist?"""
    rows = []
    for k in range(len(SENSOR_STATES) + 1):
        for zeroed in itertools.combinations(SENSOR_STATES, k):
            sc = scenario.with_noise(**{s: 0.0 for s in zeroed})
            system = sc.system()
            ctrb = controllability(system)
            are = stabilizing_are(system)
            rows.append({
                "q_zero": list(zeroed),
                "rank_Q": len(SENSOR_STATES) - k,
                "controllable": ctrb.complete,
                "stabilizing": are["exists"],
                "positive_definite": are["positive_definite"],
            })
    return rows
