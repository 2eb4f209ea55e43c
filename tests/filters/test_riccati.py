"""The lean Hamiltonian ARE solver against closed forms and scipy."""

import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from odfdist.filters import RiccatiError, solve_filter_are


@pytest.mark.parametrize("a, w, r", [(-1.0, 2.0, 0.5), (0.0, 1e-16, 1e-4), (0.3, 4.0, 2.0)])
def test_scalar_closed_form(a, w, r):
    # a P + P a + w - P^2 / r = 0  =>  P = r (a + sqrt(a^2 + w / r))
    sol = solve_filter_are([[a]], [[w]], [[1.0]], [[r]])
    expected = r * (a + math.sqrt(a * a + w / r))
    assert math.isclose(sol.P[0, 0], expected, rel_tol=1e-10)
    assert math.isclose(sol.K[0, 0], expected / r, rel_tol=1e-10)
    assert sol.closed_loop_max_real < 0


def test_paper_full_system_matches_scipy_and_checks_residual(paper_system):
    s = paper_system
    lean = solve_filter_are(s.A, s.W, s.C, s.R, s.state_scale)
    ref = solve_filter_are(s.A, s.W, s.C, s.R, s.state_scale, method="scipy")
    S = s.state_scale
    np.testing.assert_allclose(lean.P / np.outer(S, S), ref.P / np.outer(S, S), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(lean.K, lean.P @ s.C.T @ np.linalg.inv(s.R), rtol=1e-10)
    assert lean.residual < 1e-10


@given(st.integers(1, 7), st.integers(1, 3), st.booleans(), st.integers(0, 2**32 - 1))
@settings(max_examples=80, deadline=None)
def test_random_systems_match_scipy(n, m, correlated, seed):
    # well-posed problems (full-rank noise, moderate R): both solvers then reach residuals far
    # below the 1e-8 check; ill-conditioned random draws would test conditioning, not the solver.
    # A full R (correlated measurement noises) takes the Cholesky path of R^-1 C, a diagonal one
    # none: both must agree with scipy
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    C = rng.normal(size=(m, n))
    G = rng.normal(size=(n, n))
    W = G @ G.T + 0.1 * np.eye(n)
    if correlated:
        L = rng.normal(size=(m, m))
        R = L @ L.T + 0.5 * np.eye(m)
    else:
        R = np.diag(rng.uniform(0.5, 2.0, m))
    ref = scipy.linalg.solve_continuous_are(A.T, C.T, W, R)
    # a nearly unobservable draw (one output of seven states: cond(P) 5e10 at seed 126) leaves no
    # solver, scipy's included, within the residual check, and the iterations reach it from
    # cond(P) ~ 4e5 (1 draw in 6000): that is the problem's conditioning, left out here; below
    # 1e5 (98 % of draws) 11,719 draws of 12,000 passed all three methods, none failed
    assume(np.linalg.cond(ref) < 1e5)
    for method in ("hamiltonian", "doubling", "sign"):
        sol = solve_filter_are(A, W, C, R, method=method)
        np.testing.assert_allclose(sol.P, ref, rtol=1e-6, atol=1e-8 * np.abs(ref).max())
        np.testing.assert_allclose(sol.K, ref @ C.T @ np.linalg.inv(R), rtol=1e-6, atol=1e-8 * np.abs(sol.K).max())


def test_indefinite_measurement_noise_is_named():
    with pytest.raises(ValueError, match="R: not positive definite"):
        solve_filter_are(np.eye(2) * -1.0, np.eye(2), np.eye(2), [[1.0, 2.0], [2.0, 1.0]])


@pytest.mark.parametrize("n", [60, 120, 204])  # 204: 2n >= 400, the LU form of the sign iteration
def test_sign_and_schur_agree_on_the_chain(n, monkeypatch):
    from odfdist.filters import riccati
    from odfdist.model.chain import oscillator_chain
    calls = {"dsytri": 0, "dgetrs": 0}
    for name in calls:
        def counted(*args, _name=name, _real=getattr(riccati.lapack, name), **kwargs):
            calls[_name] += 1
            return _real(*args, **kwargs)
        monkeypatch.setattr(riccati.lapack, name, counted)
    s = oscillator_chain(n, kappa=1.0, r=1.0)
    a = solve_filter_are(s.A, s.W, s.C, s.R, method="sign")
    symmetric = 2 * n < riccati.SYMMETRIC_SIGN_BELOW
    # one dgetrs at the end solves for P; the iterations invert by one routine or the other
    if symmetric:
        assert calls["dsytri"] > 0 and calls["dgetrs"] <= 1
    else:
        assert calls["dsytri"] == 0 and calls["dgetrs"] > 1
    b = solve_filter_are(s.A, s.W, s.C, s.R, method="hamiltonian")
    np.testing.assert_allclose(a.P, b.P, rtol=1e-8, atol=1e-10 * np.abs(b.P).max())
    assert a.closed_loop_max_real < 0 and np.isclose(a.closed_loop_max_real, b.closed_loop_max_real, rtol=1e-6)


def test_random_constant_without_noise_has_no_stabilizing_solution(paper):
    # a random constant (alpha = 0, q = 0) leaves an uncontrollable mode at 0 on the imaginary axis
    system = paper.with_noise(epsD=0.0).system()
    for method in ("hamiltonian", "doubling", "sign", "auto"):
        with pytest.raises(RiccatiError):
            solve_filter_are(system.A, system.W, system.C, system.R, system.state_scale, method=method)


def test_undetectable_unstable_mode_is_reported():
    A = np.diag([1.0, -1.0])
    C = np.array([[0.0, 1.0]])
    with pytest.raises(RiccatiError):
        solve_filter_are(A, np.eye(2), C, np.eye(1))


@pytest.mark.parametrize("n", [60, 204])
def test_doubling_agrees_with_schur_on_the_chain(n):
    from odfdist.model.chain import oscillator_chain
    s = oscillator_chain(n, kappa=1.0, r=1.0)
    a = solve_filter_are(s.A, s.W, s.C, s.R, method="doubling")
    b = solve_filter_are(s.A, s.W, s.C, s.R, method="hamiltonian")
    np.testing.assert_allclose(a.P, b.P, rtol=1e-8, atol=1e-10 * np.abs(b.P).max())
    assert a.closed_loop_max_real < 0 and np.isclose(a.closed_loop_max_real, b.closed_loop_max_real, rtol=1e-6)


def test_auto_solves_from_doubling_from_n_states_with_numpy_alone():
    """The memory claim of a fixed-mode subsystem: "auto" on a chain of DOUBLING_FROM_N states loads
    no scipy in a fresh interpreter, and gives the Schur method's P (computed here)."""
    import json
    import subprocess
    import sys

    from odfdist.filters import riccati
    from odfdist.model.chain import oscillator_chain
    n = riccati.DOUBLING_FROM_N
    program = (f"import json, sys\nfrom odfdist.filters.riccati import solve_filter_are\n"
               f"from odfdist.model.chain import oscillator_chain\ns = oscillator_chain({n}, kappa=1.0, r=1.0)\n"
               "P = solve_filter_are(s.A, s.W, s.C, s.R, s.state_scale, method='auto').P\n"
               "print(json.dumps([P.tolist(), sorted(m for m in sys.modules if m.startswith('scipy'))]))")
    P, loaded = json.loads(subprocess.run([sys.executable, "-c", program], capture_output=True, text=True,
                                          check=True).stdout)
    assert loaded == []
    s = oscillator_chain(n, kappa=1.0, r=1.0)
    ref = solve_filter_are(s.A, s.W, s.C, s.R, s.state_scale, method="hamiltonian").P
    np.testing.assert_allclose(np.array(P), ref, rtol=1e-8, atol=1e-10 * np.abs(ref).max())


@pytest.mark.parametrize("failure", ["raises", "wrong"])
def test_auto_falls_back_where_doubling_fails(failure, monkeypatch):
    """A doubling that gives up, or returns a P that fails the residual check, leaves "auto" to the
    sign function; both failing, to the Schur method: the answer is the Schur method's."""
    from odfdist.filters import riccati
    from odfdist.model.chain import oscillator_chain
    s = oscillator_chain(riccati.DOUBLING_FROM_N, kappa=1.0, r=1.0)
    ref = solve_filter_are(s.A, s.W, s.C, s.R, s.state_scale, method="hamiltonian").P
    tried = []

    def failing(name):
        def solve(As, Ws, CRC, **kwargs):
            tried.append(name)
            if failure == "raises":
                raise RiccatiError(f"{name} gave up")
            return np.eye(As.shape[0])
        return solve

    for name in ("_doubling_solve", "_sign_solve"):
        monkeypatch.setattr(riccati, name, failing(name))
    sol = solve_filter_are(s.A, s.W, s.C, s.R, s.state_scale, method="auto")
    assert tried == ["_doubling_solve", "_sign_solve"]
    np.testing.assert_allclose(sol.P, ref, rtol=1e-8, atol=1e-10 * np.abs(ref).max())
    assert sol.residual < riccati.RESIDUAL_TOL
