"""Monte Carlo of the alignment filters in time.

Filters compared (all started from x^_0 = 0 with the scenario's initial covariance):

=================  ==========================================================
``full_fixed``     eq. (3-15) with the optimal steady-state gain
``ordinary_fixed`` eq. (3-15) with the ordinary decomposed gain
``odf_fixed``      eq. (3-15) with the ODF gain K_E = V blockdiag(K~_i) U
``full_kf``        time-varying discrete Kalman filter of the full system
``odf_tv``         time-varying ODF (subsystem covariances, gains contracted every step)
``federated_reset`` Carlson federated filter, one local filter per measurement, reset every step
``federated``      the same without reset (locals independent, output fused)
=================  ==========================================================

Everything runs in scaled coordinates and is mapped back to the scenario's units for
output.  For every filter the exact error covariance sequence is known (see
:mod:`odfdist.filters.discrete`), so the Monte Carlo RMS can be checked against it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..decomposition.overlapping import decompose
from ..errors import InputError
from ..filters.discrete import (
    federated_no_reset,
    federated_reset,
    fixed_gain_filter,
    kalman_filter,
    time_varying_odf,
)
from ..filters.gains import design_filters
from ..model.scenario import Scenario
from ..model.setup import AlignmentSetup, prepare
from .truth import TruthSimulator

FILTER_NAMES = ("full_fixed", "ordinary_fixed", "odf_fixed", "full_kf", "odf_tv", "federated_reset", "federated")
#: the steady-state design (odfdist gains) each filter tends to, where there is one
STEADY_STATE_DESIGN = {"full_fixed": "full", "ordinary_fixed": "ordinary", "odf_fixed": "odf",
                       "full_kf": "full", "federated_reset": "full"}
OPTIMAL = "full_kf"


#: the filters of a general system (--system): the federated filters run one full-size local
#: filter per measurement, which is no comparison at a large m
GENERAL_FILTER_NAMES = ("full_fixed", "ordinary_fixed", "odf_fixed", "full_kf", "odf_tv")
HISTORY_BUDGET_BYTES = 2 * 1024**3   # the exact covariance and gain histories of every filter


def filter_names(problem) -> tuple[str, ...]:
    """The filters a problem can run: the federated ones only for an alignment scenario, the
    decomposed ones where the problem names their decomposition."""
    if isinstance(problem, Scenario):
        return FILTER_NAMES
    have = set(problem.decompositions)
    need = {"ordinary_fixed": "ordinary", "odf_fixed": "odf", "odf_tv": "odf"}
    return tuple(n for n in GENERAL_FILTER_NAMES if need.get(n, "odf") in have or n in ("full_fixed", "full_kf"))


def check_history_size(setup: AlignmentSetup, names) -> None:
    """Refuse a run whose exact covariance histories ((steps + 1, n, n) and the gains (steps, n, m) of
    every filter) would not fit HISTORY_BUDGET_BYTES, naming the options that set it."""
    n, m = setup.system.n_states, setup.system.n_measurements
    need = len(names) * (setup.steps + 1) * n * (2 * n + m) * 8
    if need > HISTORY_BUDGET_BYTES:
        raise InputError(f"`duration_s`: {setup.steps} steps of a {n}-state system need {need / 1024**3:.1f} GiB for "
                         f"the exact covariance histories of {len(names)} filters (at most "
                         f"{HISTORY_BUDGET_BYTES / 1024**3:.0f} GiB): shorten `duration_s` or lower `rate_hz`")


def build_filters(setup: AlignmentSetup, names=FILTER_NAMES, design: str = "paper") -> dict:
    """The filters by name; ``odf_fixed`` has the ODF gain of ``design`` (filters.structured)."""
    from ..filters.structured import odf_designs

    sc = setup.scenario
    designs = design_filters(setup.system, {d: sc.decomposition_states(d) for d in ("ordinary", "odf")
                                            if d in sc.decompositions})
    if design != "paper" and "odf" in designs:
        designs["odf"] = odf_designs(setup.system, sc.decomposition_states("odf"), (design,),
                                     paper=designs["odf"])[design].filter
    filters = {}
    for name in names:
        if name in ("full_fixed", "ordinary_fixed", "odf_fixed"):
            K = setup.to_scaled_gain(designs[STEADY_STATE_DESIGN[name]].K)
            filters[name] = fixed_gain_filter(name, setup.model, K, setup.P0, setup.steps)
        elif name == "full_kf":
            filters[name] = kalman_filter(setup.model, setup.P0, setup.steps)
        elif name == "odf_tv":
            dec = decompose(setup.scaled, sc.decomposition_states("odf"))
            filters[name] = time_varying_odf(dec, setup.model, setup.P0, setup.steps)
        elif name in ("federated_reset", "federated"):
            groups = [[j] for j in range(setup.system.n_measurements)]
            make = federated_reset if name == "federated_reset" else federated_no_reset
            filters[name] = make(setup.model, setup.P0, groups, setup.steps, name=name)
        else:
            raise InputError(f"filter: unknown filter {name!r}; known: {list(FILTER_NAMES)}")
    return filters, designs


@dataclass
class MonteCarloResult:
    setup: AlignmentSetup
    runs: int
    seed: int
    time_s: np.ndarray                 # (steps + 1,)
    rms: dict                          # filter -> (steps + 1, n) RMS error over runs, natural units
    predicted_rms: dict                # filter -> (steps + 1, n) exact predicted RMS, natural units
    truth_run0: np.ndarray             # (steps + 1, n) natural units
    estimate_run0: dict                # filter -> (steps + 1, n) natural units
    nees: np.ndarray                   # (steps + 1,) mean NEES of the time-varying optimal filter
    designs: dict                      # steady-state designs (odfdist gains)

    def nees_bounds(self, prob: float = 0.95) -> tuple[float, float]:
        """Two-sided chi-square bounds of the run-averaged NEES (runs x n degrees of freedom)."""
        from scipy.stats import chi2
        dof = self.runs * self.setup.system.n_states
        a = (1 - prob) / 2
        return chi2.ppf(a, dof) / self.runs, chi2.ppf(1 - a, dof) / self.runs


def run_monte_carlo(scenario, duration_s: float, rate_hz: float, runs: int, seed: int,
                    names=None, progress: Callable[[int, int], None] | None = None,
                    design: str = "paper") -> MonteCarloResult:
    """scenario : an alignment Scenario or a GeneralSystem; names : the filters (None: all it can run);
    design : the ODF gain design of ``odf_fixed`` (paper, structured, weighted)."""
    names = filter_names(scenario) if names is None else names
    setup = prepare(scenario, duration_s, rate_hz, runs)
    check_history_size(setup, names)
    filters, designs = build_filters(setup, names, design)
    steps, n = setup.steps, setup.system.n_states
    S = setup.S
    truth = TruthSimulator(setup.model, setup.P0, runs, seed)
    states = {name: f.init_state(runs) for name, f in filters.items()}
    sumsq = {name: np.zeros((steps + 1, n)) for name in filters}
    est0 = {name: np.zeros((steps + 1, n)) for name in filters}
    truth0 = np.zeros((steps + 1, n))
    kf = filters.get(OPTIMAL)
    nees = np.full(steps + 1, np.nan)
    if kf is not None:
        P_inv = np.linalg.inv(kf.filter_cov)
    for k in range(steps + 1):
        x = truth.x
        truth0[k] = x[0]
        for name, f in filters.items():
            xh = f.estimate(states[name], k)
            err = x - xh
            sumsq[name][k] = np.einsum("ri,ri->i", err, err)
            est0[name][k] = xh[0]
            if name == OPTIMAL:
                nees[k] = np.einsum("ri,ij,rj->", err, P_inv[k], err) / runs
        if k == steps:
            break
        z = truth.measure()
        for name, f in filters.items():
            states[name] = f.step(k, states[name], z)
        truth.advance()
        if progress:
            progress(k + 1, steps)
    rms = {name: np.sqrt(v / runs) * S for name, v in sumsq.items()}
    predicted = {name: np.sqrt(np.clip(np.einsum("kii->ki", f.predicted_cov), 0, None)) * S
                 for name, f in filters.items()}
    return MonteCarloResult(
        setup=setup, runs=runs, seed=seed, time_s=np.arange(steps + 1) / rate_hz,
        rms=rms, predicted_rms=predicted, truth_run0=truth0 * S,
        estimate_run0={k: v * S for k, v in est0.items()}, nees=nees, designs=designs,
    )


def static_limits(scenario: Scenario) -> dict[str, float]:
    """Classical stationary-alignment accuracy limits, rad: level nabla/g, heading eps_E / (Omega cos L)."""
    s = scenario.sensors
    omega_n = scenario.earth_rate_rad_s * math.cos(math.radians(scenario.lat_deg))
    return {
        "phiN": s["nablaE"].sigma / scenario.gravity,
        "phiE": s["nablaN"].sigma / scenario.gravity,
        "phiD": s["epsE"].sigma / omega_n,
    }


def summarize(result: MonteCarloResult) -> dict:
    """summary.json: per filter and state the final RMS, its exact prediction, the
    steady-state Lyapunov RMS of the filter's design, and ratios to the optimal filter."""
    states = list(result.setup.system.state_names)
    final = {name: dict(zip(states, map(float, r[-1]))) for name, r in result.rms.items()}
    predicted = {name: dict(zip(states, map(float, r[-1]))) for name, r in result.predicted_rms.items()}
    optimal_final = result.predicted_rms[OPTIMAL][-1] if OPTIMAL in result.predicted_rms else None
    filters = {}
    for name in result.rms:
        entry = {
            "final_rms": final[name],
            "final_predicted_rms": predicted[name],
            "final_rms_over_predicted": {s: final[name][s] / predicted[name][s] for s in states},
        }
        design = STEADY_STATE_DESIGN.get(name)
        if design is not None:
            lyap = result.designs[design].rms
            entry["steady_state_lyapunov_rms"] = dict(zip(states, map(float, lyap)))
        if optimal_final is not None:
            entry["ratio_to_optimal"] = {s: float(result.predicted_rms[name][-1][i] / optimal_final[i])
                                         for i, s in enumerate(states)}
            entry["mc_ratio_to_optimal"] = {s: float(result.rms[name][-1][i] / result.rms[OPTIMAL][-1][i])
                                            for i, s in enumerate(states)}
        filters[name] = entry
    lo, hi = result.nees_bounds(0.95)
    inside = float(np.mean((result.nees >= lo) & (result.nees <= hi))) if OPTIMAL in result.rms else None
    sc = result.setup.scenario
    limits = static_limits(sc) if isinstance(sc, Scenario) else {}
    accuracy = {name: {s: {"final_rms_rad": final[name][s], "static_limit_rad": limits[s],
                           "ratio": final[name][s] / limits[s]} for s in limits} for name in final}
    return {
        "scenario": sc.name, "units": sc.units, "duration_s": float(result.time_s[-1]),
        "rate_hz": result.setup.rate_hz, "runs": result.runs, "seed": result.seed,
        "states": states, "filters": filters,
        "nees": {"filter": OPTIMAL, "bounds_95": [lo, hi], "fraction_inside": inside,
                 "mean": float(np.nanmean(result.nees))},
        "accuracy": accuracy,
    }
