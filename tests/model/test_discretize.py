"""Van Loan discretization against closed forms and an independent quadrature."""

import math

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from odfdist.model.discretize import discretize, van_loan, zoh_integral


@pytest.mark.parametrize("tau_s, sigma, dt_s", [(20.0, 3.12e-3, 0.1), (30.0, 4.93e-8, 1.0), (0.5, 1.0, 2.0)])
def test_gauss_markov_closed_form_and_stationary_variance(tau_s, sigma, dt_s):
    q = 2 * sigma**2 / tau_s
    Phi, Qd = van_loan([[-1 / tau_s]], [[q]], dt_s)
    assert math.isclose(Phi[0, 0], math.exp(-dt_s / tau_s), rel_tol=1e-13)
    assert math.isclose(Qd[0, 0], q * tau_s / 2 * (1 - math.exp(-2 * dt_s / tau_s)), rel_tol=1e-10)
    # the discrete recursion keeps the continuous stationary variance sigma^2
    assert math.isclose(Qd[0, 0] / (1 - Phi[0, 0] ** 2), sigma**2, rel_tol=1e-10)


@pytest.mark.parametrize("q, dt_s", [(1.62e-16, 0.1), (1.0, 3.0)])
def test_random_walk_grows_by_q_dt(q, dt_s):
    Phi, Qd = van_loan([[0.0]], [[q]], dt_s)
    assert Phi[0, 0] == 1.0 and math.isclose(Qd[0, 0], q * dt_s, rel_tol=1e-13)


def test_zoh_integral_closed_form():
    a, dt = -0.3, 0.7
    assert math.isclose(zoh_integral([[a]], dt)[0, 0], (math.exp(a * dt) - 1) / a, rel_tol=1e-13)


def test_van_loan_equals_quadrature_for_a_random_system():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(4, 4))
    G = rng.normal(size=(4, 2))
    W = G @ G.T
    dt = 0.4
    Phi, Qd = van_loan(A, W, dt)
    np.testing.assert_allclose(Phi, scipy.linalg.expm(A * dt), rtol=1e-12)
    integrand = lambda s: scipy.linalg.expm(A * s) @ W @ scipy.linalg.expm(A * s).T
    ref, _ = scipy.integrate.quad_vec(integrand, 0.0, dt, epsabs=1e-13, epsrel=1e-12)
    np.testing.assert_allclose(Qd, ref, rtol=1e-9, atol=1e-12)


def test_measurement_noise_is_intensity_over_dt(paper_system):
    dm = discretize(paper_system.A, paper_system.W, paper_system.C, paper_system.R, 0.1)
    np.testing.assert_allclose(dm.Rd, paper_system.R / 0.1)
    with pytest.raises(ValueError, match="dt_s"):
        van_loan([[0.0]], [[1.0]], 0.0)


@pytest.mark.parametrize("dt", [0.001, 0.1, 2.0])
def test_the_doubling_gives_van_loans_integrals(dt):
    """From DOUBLING_FROM_N states discretize takes Qd and M by scaling and doubling (n x n products
    only): the same integrals as Van Loan's 2n x 2n exponentials, to rounding, for a random system
    (unstable and oscillating modes), an integrator (A = 0: Qd = W dt, M = dt I exactly) and a
    400-state chain, which discretize itself treats by doubling."""
    from odfdist.model.discretize import DOUBLING_FROM_N, by_doubling
    from odfdist.runtime.run.spec import RunSpec

    rng = np.random.default_rng(7)
    A = rng.normal(size=(12, 12)) / 3
    G = rng.normal(size=(12, 12))
    W = G @ G.T
    for a, w in ((A, W), (np.zeros((3, 3)), np.diag([1.0, 2.0, 3.0]))):
        _, Qd = van_loan(a, w, dt)
        _, Qd2, M2 = by_doubling(a, w, dt)
        assert np.abs(Qd2 - Qd).max() <= 1e-13 * np.abs(Qd).max()
        assert np.abs(M2 - zoh_integral(a, dt)).max() <= 1e-13 * np.abs(M2).max()
    np.testing.assert_array_equal(by_doubling(np.zeros((3, 3)), np.eye(3), dt)[1], dt * np.eye(3))
    scaled = RunSpec(system="chain:n=400,k=8", duration_s=1, rate_hz=10).config().system.scaled()
    assert scaled.n_states >= DOUBLING_FROM_N
    model = discretize(scaled.A, scaled.W, scaled.C, scaled.R, dt)
    Phi, Qd = van_loan(scaled.A, scaled.W, dt)
    # 2 s is about 10 squarings of the chain's fastest mode: rounding grows with them, in both methods
    np.testing.assert_allclose(model.Phi, Phi, rtol=0, atol=1e-12 * np.abs(Phi).max())
    assert np.abs(model.Qd - Qd).max() <= 1e-12 * np.abs(Qd).max()
    assert np.abs(model.M - zoh_integral(scaled.A, dt)).max() <= 1e-12 * np.abs(model.M).max()


@pytest.mark.parametrize("dt", [0.1, 2.0])
def test_the_truth_models_exponential_free_doubling_equals_the_exponentials(dt):
    """truth_model (what the source simulates from) takes Phi by its Taylor series over the first
    interval and squarings, no exponential: equal to scipy's expm(A dt) and to Van Loan's Qd to
    rounding, on a 400-state chain (doubled) and a random 12-state system (Van Loan itself)."""
    from odfdist.model.discretize import DOUBLING_FROM_N, by_doubling, truth_model
    from odfdist.runtime.run.spec import RunSpec

    scaled = RunSpec(system="chain:n=400,k=8", duration_s=1, rate_hz=10).config().system.scaled()
    assert scaled.n_states >= DOUBLING_FROM_N
    model = truth_model(scaled.A, scaled.W, scaled.C, scaled.R, dt)
    Phi, Qd = van_loan(scaled.A, scaled.W, dt)
    # rounding grows with the squarings (about 10 at 2 s), in both methods
    assert np.abs(model.Phi - scipy.linalg.expm(scaled.A * dt)).max() <= 1e-12 * np.abs(Phi).max()
    assert np.abs(model.Qd - Qd).max() <= 1e-12 * np.abs(Qd).max()
    assert model.M.shape == (0, 0) and np.array_equal(model.Rd, scaled.R / dt)
    rng = np.random.default_rng(3)
    A = rng.normal(size=(12, 12)) / 3
    G = rng.normal(size=(12, 12))
    Phi2, Qd2, _ = by_doubling(A, G @ G.T, dt, integral=False)
    Phi1, Qd1 = van_loan(A, G @ G.T, dt)
    assert np.abs(Phi2 - Phi1).max() <= 1e-13 * np.abs(Phi1).max()
    assert np.abs(Qd2 - Qd1).max() <= 1e-13 * np.abs(Qd1).max()
