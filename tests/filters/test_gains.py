"""Filter gains: contraction, optimality, Lyapunov error covariance, units."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from odfdist.decomposition import decompose
from odfdist.filters import (
    decomposed_filter,
    design_filters,
    fixed_gain_error_covariance,
    full_filter,
    rms_ratios,
)
from odfdist.filters.lyapunov import UnstableFilterError

DECOMPOSITIONS = ["ordinary", "odf"]


@pytest.fixture(scope="module")
def designs(paper, paper_system):
    return design_filters(paper_system, paper.decompositions)


def test_optimal_gain_actual_covariance_equals_riccati_covariance(paper_system, designs):
    # for the optimal K the Lyapunov equation's solution is the ARE's P
    s = paper_system
    from odfdist.filters.riccati import solve_filter_are
    sol = solve_filter_are(s.A, s.W, s.C, s.R, s.state_scale)
    S = s.state_scale
    np.testing.assert_allclose(designs["full"].error.P / np.outer(S, S), sol.P / np.outer(S, S), atol=1e-9)


@pytest.mark.parametrize("name", DECOMPOSITIONS)
def test_contracted_gain_equals_explicit_v_blockdiag_u(paper, paper_system, designs, name):
    d = designs[name]
    dec = decompose(paper_system, paper.decomposition_states(name))
    import scipy.linalg

    Kd = scipy.linalg.block_diag(*[s.solution.K for s in d.subsystems])   # the explicit product, by scipy
    np.testing.assert_allclose(d.K, dec.V @ Kd @ dec.U, rtol=1e-14, atol=0)


@pytest.mark.parametrize("name", DECOMPOSITIONS)
def test_decomposed_filters_are_stable_and_never_beat_the_optimal(designs, name):
    d = designs[name]
    assert d.stable and d.closed_loop_max_real < 0
    ratios = rms_ratios(d, designs["full"])
    assert min(ratios.values()) > 1 - 1e-6
    assert np.trace(d.error.P / np.outer(d.system.state_scale, d.system.state_scale)) >= \
        np.trace(designs["full"].error.P / np.outer(d.system.state_scale, d.system.state_scale)) * (1 - 1e-9)


@given(st.integers(0, 2**32 - 1))
@settings(max_examples=30, deadline=None)
def test_any_perturbed_gain_has_larger_error_trace(paper_system, designs, seed):
    # the Kalman gain minimizes the steady-state error covariance among stabilizing gains
    rng = np.random.default_rng(seed)
    K0 = designs["full"].K
    K = K0 * (1 + 0.2 * rng.normal(size=K0.shape))
    s = paper_system
    S = s.state_scale
    try:
        err = fixed_gain_error_covariance(s.A, K, s.C, s.W, s.R, S)
    except UnstableFilterError:
        return
    P_opt = designs["full"].error.P
    diff = (err.P - P_opt) / np.outer(S, S)
    assert np.linalg.eigvalsh(diff).min() > -1e-8


def test_scalar_lyapunov_closed_form():
    # de = (a - k) e + w - k v: P = (w + k^2 r) / (2 (k - a))
    a, k, w, r = -0.5, 2.0, 3.0, 0.25
    err = fixed_gain_error_covariance([[a]], [[k]], [[1.0]], [[w]], [[r]])
    assert np.isclose(err.P[0, 0], (w + k * k * r) / (2 * (k - a)), rtol=1e-12)
    with pytest.raises(UnstableFilterError):
        fixed_gain_error_covariance([[1.0]], [[0.5]], [[1.0]], [[w]], [[r]])


@pytest.mark.parametrize("name", ["full", *DECOMPOSITIONS])
def test_si_units_scale_lengths_only(paper, name):
    ft = paper.system()
    si = paper.converted("si").system()
    if name == "full":
        a, b = full_filter(ft), full_filter(si)
    else:
        states = paper.decomposition_states(name)
        a, b = decomposed_filter(ft, states, name), decomposed_filter(si, states, name)
    length = {"uN", "vE", "nablaN", "nablaE"}
    for i, s in enumerate(ft.state_names):
        factor = 0.3048 if s in length else 1.0
        assert np.isclose(b.rms[i], a.rms[i] * factor, rtol=1e-7), s
