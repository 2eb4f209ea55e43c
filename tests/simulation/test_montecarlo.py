"""Monte Carlo against exact predictions, chi-square bounds and closed forms."""

import json

import numpy as np
import pytest
import scipy.linalg
from scipy.stats import chi2

from odfdist.cli import main
from odfdist.model.discretize import DiscreteModel, van_loan
from odfdist.model.setup import prepare
from odfdist.simulation.montecarlo import FILTER_NAMES, run_monte_carlo, summarize
from odfdist.simulation.truth import TruthSimulator


@pytest.fixture(scope="module")
def mc(paper):
    return run_monte_carlo(paper, 60, 10, 300, seed=7)


def test_monte_carlo_rms_within_chi_square_bounds_of_the_exact_prediction(mc):
    # errors are zero-mean Gaussian: runs * mse / P ~ chi2(runs) per state and step
    runs = mc.runs
    checks = [(name, k, i) for name in mc.rms for k in (10, 100, 600) for i in range(10)]
    p = 1e-3 / len(checks)  # Bonferroni: the whole test fails by chance with probability 1e-3
    lo, hi = chi2.ppf(p / 2, runs), chi2.ppf(1 - p / 2, runs)
    for name, k, i in checks:
        stat = runs * (mc.rms[name][k, i] / mc.predicted_rms[name][k, i]) ** 2
        assert lo < stat < hi, (name, k, mc.setup.system.state_names[i], stat)


def test_nees_of_the_kalman_filter_within_chi_square_bounds(mc):
    lo, hi = mc.nees_bounds(0.95)
    inside = np.mean((mc.nees >= lo) & (mc.nees <= hi))
    assert inside > 0.9
    # and its time average is n within a few percent
    assert abs(np.mean(mc.nees) / 10 - 1) < 0.05


def test_fixed_gain_rms_matches_the_core_lyapunov_prediction_in_steady_state(paper):
    # start the truth in the fixed-gain filter's stationary error distribution, so the
    # whole run is steady state, and compare with the continuous Lyapunov prediction
    setup = prepare(paper, 30, 10)
    from odfdist.simulation.montecarlo import build_filters
    filters, designs = build_filters(setup, names=("full_fixed",))
    f = filters["full_fixed"]
    m = setup.model
    B = f.B[0]
    P_ss = scipy.linalg.solve_discrete_lyapunov(m.Phi - B @ m.C, m.Qd + B @ m.Rd @ B.T)
    runs = 400
    truth = TruthSimulator(m, P_ss, runs, seed=11)
    state = f.init_state(runs)     # estimate 0, so the error starts at x_0 ~ N(0, P_ss)
    sq = np.zeros(10)
    for k in range(setup.steps):
        err = truth.x - state
        sq += (err**2).sum(axis=0)
        state = f.step(k, state, truth.measure())
        truth.advance()
    rms = np.sqrt(sq / (runs * setup.steps)) * setup.S
    lyap = designs["full"].rms
    # statistics: at least 'runs' independent samples (relative sd of rms about 1/sqrt(2 runs) = 3.5%),
    # 5 sigma; discretization at 10 Hz: about 1% (test_discrete)
    np.testing.assert_allclose(rms, lyap, rtol=5 / np.sqrt(2 * runs) + 0.012)


def test_stationary_gauss_markov_and_random_walk_variance():
    tau, sigma, q_rw, dt = 20.0, 2.0, 0.5, 0.1
    A = np.diag([-1 / tau, 0.0])
    W = np.diag([2 * sigma**2 / tau, q_rw])
    Phi, Qd = van_loan(A, W, dt)
    model = DiscreteModel(Phi=Phi, Qd=Qd, M=np.eye(2), C=np.eye(2), Rd=np.eye(2), dt_s=dt)
    runs, steps = 4000, 300
    truth = TruthSimulator(model, np.diag([sigma**2, 0.0]), runs, seed=5)
    for _ in range(steps):
        truth.advance()
    var_gm = np.mean(truth.x[:, 0] ** 2)
    var_rw = np.mean(truth.x[:, 1] ** 2)
    lo, hi = chi2.ppf(1e-4, runs) / runs, chi2.ppf(1 - 1e-4, runs) / runs
    assert lo < var_gm / sigma**2 < hi             # stationary: sigma^2
    assert lo < var_rw / (q_rw * steps * dt) < hi  # random walk: q t


def test_results_are_reproducible_by_seed(paper):
    a = run_monte_carlo(paper, 5, 10, 20, seed=3, names=("full_kf", "odf_tv"))
    b = run_monte_carlo(paper, 5, 10, 20, seed=3, names=("full_kf", "odf_tv"))
    c = run_monte_carlo(paper, 5, 10, 20, seed=4, names=("full_kf", "odf_tv"))
    for name in a.rms:
        np.testing.assert_array_equal(a.rms[name], b.rms[name])
        assert not np.array_equal(a.rms[name], c.rms[name])


def test_summary_structure(mc):
    s = summarize(mc)
    assert set(s["filters"]) == set(FILTER_NAMES)
    for name, entry in s["filters"].items():
        assert set(entry["final_rms"]) == set(s["states"])
        assert all(v > 0 for v in entry["final_predicted_rms"].values())
    assert s["filters"]["full_kf"]["ratio_to_optimal"] == {k: 1.0 for k in s["states"]}
    assert set(s["accuracy"]["full_kf"]) == {"phiN", "phiE", "phiD"}


def test_simulate_command_writes_figures_histories_and_summary(tmp_path, capsys):
    out = tmp_path / "sim"
    assert main(["simulate", "--duration-s", "4", "--rate-hz", "5", "--runs", "6", "--seed", "2",
                 "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    for name in ("fig5_1.png", "fig5_2.png", "fig5_3.png", "rms.png", "nees.png", "histories.npz", "summary.json"):
        assert (out / name).stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 6 and summary["rate_hz"] == 5 and printed["seed"] == 2
    data = np.load(out / "histories.npz")
    assert data["rms_odf_tv"].shape == (21, 10)


@pytest.mark.parametrize("argv, needle", [
    (["--runs", "0"], "--runs"),
    (["--rate-hz", "-1"], "--rate-hz"),
    (["--duration-s", "0.3", "--rate-hz", "1"], "whole number"),
    (["--duration-s", "nan"], "--duration-s"),
])
def test_simulate_bad_arguments(tmp_path, capsys, argv, needle):
    assert main(["simulate", "--out", str(tmp_path / "x"), *argv]) == 2
    assert needle in capsys.readouterr().err
