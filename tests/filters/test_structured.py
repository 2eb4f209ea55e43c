"""The structured and weighted ODF gains: the gradient against finite differences, the information
pattern, the realization by subsystem rows, and the ratios against an independent Lyapunov solve."""

import numpy as np
import pytest
import scipy.linalg

from odfdist.decomposition.overlapping import decompose
from odfdist.filters.gains import design_filters
from odfdist.filters.structured import (
    cost_gradient,
    information_pattern,
    information_weights,
    odf_designs,
    subsystem_rows,
)
from odfdist.model.general import load_system
from odfdist.model.scenario import load_scenario


@pytest.fixture(scope="module")
def paper():
    sc = load_scenario("paper")
    system = sc.system()
    return system, sc.decomposition_states("odf"), odf_designs(system, sc.decomposition_states("odf"))


def independent_rms(system, K):
    """1 sigma of a fixed gain's actual steady-state error, by scipy's Lyapunov solver in scaled coordinates."""
    S, N = system.state_scale, system.measurement_scale
    s = system.scaled()
    Ks = K * N[None, :] / S[:, None]
    F = s.A - Ks @ s.C
    P = scipy.linalg.solve_continuous_lyapunov(F, -(s.W + Ks @ s.R @ Ks.T))
    return np.sqrt(np.diag(P)) * S


def test_the_gradient_matches_finite_differences():
    s = load_system("chain:n=12,k=3").linear.scaled()
    dec = decompose(s, load_system("chain:n=12,k=3").decomposition_states("odf"))
    mask = information_pattern(dec)
    K = np.where(mask, 0.3 * np.random.default_rng(0).normal(size=mask.shape) + 0.5 * s.C.T, 0.0)
    J, G = cost_gradient(s, K)
    h = 1e-6
    for (i, j) in np.argwhere(mask)[:12]:
        E = np.zeros_like(K)
        E[i, j] = h
        numeric = (cost_gradient(s, K + E)[0] - cost_gradient(s, K - E)[0]) / (2 * h)
        assert numeric == pytest.approx(G[i, j], rel=1e-5, abs=1e-8 * abs(J))


def test_the_designs_keep_the_information_pattern_and_the_rows_rebuild_the_gain(paper):
    system, states, designs = paper
    dec = decompose(system, states)
    mask = information_pattern(dec)
    for name, d in designs.items():
        assert np.all(d.filter.K[~mask] == 0), name   # zeros where no subsystem holds the measurement
        K = dec.contract_gain(d.subsystem_gains, d.row_weights)
        assert np.allclose(K, d.filter.K, rtol=1e-12, atol=0), name
    assert np.allclose(dec.contract_gain(subsystem_rows(dec, designs["structured"].filter.K)),
                       designs["structured"].filter.K, rtol=1e-12, atol=0)


def test_the_structured_gain_is_within_one_percent_of_optimal_on_every_state(paper):
    system, states, designs = paper
    optimal = design_filters(system, {})["full"]
    best = independent_rms(system, optimal.K)
    for name, d in designs.items():
        assert np.allclose(independent_rms(system, d.filter.K), d.filter.rms, rtol=1e-6), name
    ratios = {n: independent_rms(system, d.filter.K) / best for n, d in designs.items()}
    assert ratios["structured"].max() <= 1.01
    assert ratios["weighted"].max() < ratios["paper"].max()     # better than the paper's on the worst state
    slowest = designs["structured"].filter.closed_loop_max_real
    assert abs(slowest - optimal.closed_loop_max_real) <= 0.1 * abs(optimal.closed_loop_max_real)
    assert designs["structured"].structured.converged


def test_information_weights_sum_to_one_and_trust_only_holders_of_the_whole_dynamics():
    g = load_system("chain:n=20,k=2")
    dec = decompose(g.linear, g.decomposition_states("odf"))
    covs = [np.diag(np.full(sub.n_states, 1.0 + i)) for i, sub in enumerate(dec.subsystems)]
    weights = information_weights(dec, covs)
    total = np.zeros(g.linear.n_states)
    for sub, w in zip(dec.subsystems, weights):
        total[list(sub.state_idx)] += w
    assert np.allclose(total, 1.0)
    A = g.linear.A
    for sub, w in zip(dec.subsystems, weights):
        for a, t in enumerate(sub.state_idx):
            others = [h for h in dec.subsystems if h is not sub and t in h.state_idx]
            complete = lambda h: set(np.flatnonzero(A[t])) - {t} <= set(h.state_idx)   # noqa: E731
            if not others:
                assert w[a] == 1.0
            elif complete(sub) and all(complete(h) for h in others):
                assert w[a] == pytest.approx(2 / 3 if sub.index == 0 else 1 / 3)   # variance 1 against 2
            elif complete(sub):
                assert w[a] == 1.0
            elif any(complete(h) for h in others):
                assert w[a] == 0.0
            else:
                assert w[a] == 0.5


def test_gains_design_puts_the_chosen_gain_under_filters_odf_and_lists_every_design():
    import json
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "odfdist", "gains", "--design", "structured", "--json"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["design"] == "structured" and set(report["designs"]) == {"paper", "weighted", "structured"}
    assert report["filters"]["odf"]["rms_ratio"] == report["designs"]["structured"]["rms_ratio"]
    c = report["designs"]["structured"]["convergence"]
    assert c["converged"] and c["trace_P"] < c["trace_P_start"] and c["history"] == sorted(c["history"], reverse=True)
    text = subprocess.run([sys.executable, "-m", "odfdist", "gains"], capture_output=True, text=True, timeout=120).stdout
    assert "ODF gain designs" in text and "structured:" in text and "centrally, once" in text


def test_weighting_changes_nothing_where_no_state_is_shared():
    """On a disjoint (ordinary) decomposition every weight is 1: the weighted time-varying ODF is the
    paper's, step for step."""
    from odfdist.filters.discrete import time_varying_odf
    from odfdist.filters.structured import time_varying_weighted_odf
    from odfdist.model.setup import prepare

    sc = load_scenario("paper")
    setup = prepare(sc, 20.0, 10.0)
    dec = decompose(setup.scaled, sc.decomposition_states("ordinary"))
    a = time_varying_odf(dec, setup.model, setup.P0, setup.steps)
    b = time_varying_weighted_odf(dec, setup.model, setup.P0, setup.steps)
    assert np.array_equal(a.gains, b.gains)
    dec = decompose(setup.scaled, sc.decomposition_states("odf"))
    assert not np.allclose(time_varying_odf(dec, setup.model, setup.P0, setup.steps).gains,
                           time_varying_weighted_odf(dec, setup.model, setup.P0, setup.steps).gains)
