"""Filters in discrete time: covariance invariants, convergence to steady state, consistency with the core."""

import numpy as np
import pytest
import scipy.linalg

from odfdist.decomposition import decompose
from odfdist.filters.discrete import actual_covariance, kalman_gain
from odfdist.model.setup import prepare
from odfdist.simulation.montecarlo import build_filters


@pytest.fixture(scope="module")
def short(paper):
    setup = prepare(paper, 60, 10)
    filters, designs = build_filters(setup)
    return setup, filters, designs


def test_kalman_filter_actual_covariance_is_its_own(short):
    _, filters, _ = short
    kf = filters["full_kf"]
    np.testing.assert_allclose(kf.predicted_cov, kf.filter_cov, rtol=1e-8, atol=1e-12)


def test_federated_with_reset_equals_the_kalman_filter(short):
    # information-form fusion of locals with beta_i = 1/2 and reset is the centralized filter
    _, filters, _ = short
    np.testing.assert_allclose(filters["federated_reset"].gains, filters["full_kf"].gains, rtol=1e-7, atol=1e-12)


@pytest.mark.parametrize("name", ["odf_tv", "federated", "full_fixed", "ordinary_fixed", "odf_fixed"])
def test_no_filter_beats_the_kalman_filter(short, name):
    _, filters, _ = short
    kf = filters["full_kf"].predicted_cov
    other = filters[name].predicted_cov
    for k in (1, 10, 100, 600):
        assert np.linalg.eigvalsh(other[k] - kf[k]).min() > -1e-9 * np.abs(kf[k]).max()


def test_time_varying_gain_converges_to_the_steady_state_gain(paper):
    setup = prepare(paper, 40000, 1)
    m = setup.model
    from odfdist.filters.discrete import kalman_filter
    kf = kalman_filter(m, setup.P0, setup.steps)
    Pd = scipy.linalg.solve_discrete_are(m.Phi.T, m.C.T, m.Qd, m.Rd)
    K_ss = kalman_gain(Pd, m.C, m.Rd)
    np.testing.assert_allclose(kf.gains[-1], K_ss, rtol=1e-6, atol=1e-9 * np.abs(K_ss).max())


@pytest.mark.parametrize("rate_hz, tol", [(10, 0.03), (100, 0.003)])
def test_discrete_gain_tends_to_the_continuous_gain(paper, rate_hz, tol):
    # K_d / dt -> K as dt -> 0 (first order in dt)
    setup = prepare(paper, 1, rate_hz)
    m = setup.model
    Pd = scipy.linalg.solve_discrete_are(m.Phi.T, m.C.T, m.Qd, m.Rd)
    Kd = kalman_gain(Pd, m.C, m.Rd)
    filters, designs = build_filters(setup, names=("full_fixed",))
    Kc = setup.to_scaled_gain(designs["full"].K)
    assert np.abs(Kd * rate_hz - Kc).max() < tol * np.abs(Kc).max()


@pytest.mark.parametrize("design", ["full", "ordinary", "odf"])
@pytest.mark.parametrize("rate_hz, tol", [(10, 0.02), (100, 0.002)])
def test_fixed_gain_steady_state_tends_to_the_core_lyapunov_prediction(paper, design, rate_hz, tol):
    setup = prepare(paper, 1, rate_hz)
    m = setup.model
    filters, designs = build_filters(setup, names=("full_fixed",))
    K = setup.to_scaled_gain(designs[design].K)
    B = m.M @ K
    P = scipy.linalg.solve_discrete_lyapunov(m.Phi - B @ m.C, m.Qd + B @ m.Rd @ B.T)
    rms_discrete = np.sqrt(np.diag(P)) * setup.S
    np.testing.assert_allclose(rms_discrete, designs[design].rms, rtol=tol)


def test_time_varying_odf_gain_is_contracted_every_step(paper, short):
    setup, filters, _ = short
    from odfdist.filters.discrete import subsystem_kalmans
    dec = decompose(setup.scaled, paper.decomposition_states("odf"))
    subs = subsystem_kalmans(dec, setup.model.dt_s, setup.P0)
    for k in range(5):
        gains = [s.gain() for s in subs]
        np.testing.assert_allclose(filters["odf_tv"].gains[k], dec.V @ scipy.linalg.block_diag(*gains) @ dec.U,
                                   rtol=1e-13, atol=0)
        for s, g in zip(subs, gains):
            s.advance(g)


def test_actual_covariance_matches_explicit_recursion(short):
    setup, filters, _ = short
    f = filters["odf_fixed"]
    m = setup.model
    P = setup.P0.copy()
    for k in range(20):
        e_cov = (m.Phi - f.B[k] @ m.C) @ P @ (m.Phi - f.B[k] @ m.C).T + m.Qd + f.B[k] @ m.Rd @ f.B[k].T
        P = e_cov
    np.testing.assert_allclose(actual_covariance(m, f.B[:20], setup.P0)[-1], P, rtol=1e-10)
