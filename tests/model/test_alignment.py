"""The alignment model against eq. (4-1) and the spec's equations."""

import math

import numpy as np
import pytest

from odfdist.model import STATE_NAMES, SensorModel, build_alignment_model
from odfdist.model.earth import EARTH_RATE_RAD_S

SENSOR_MODELS = {
    "random-constant": lambda sigma, tau: SensorModel.random_constant(sigma),
    "random-walk": lambda sigma, tau: SensorModel.random_walk(sigma, 1e-16),
    "gauss-markov": lambda sigma, tau: SensorModel.gauss_markov(sigma, tau),
}
NAV_SIGMA = {"uN": 0.1, "vE": 0.1, "phiN": 1e-3, "phiE": 1e-3, "phiD": 1e-2}


def model_with(kinds, lat_deg=37.5):
    taus = {"nablaN": 20, "nablaE": 25, "epsN": 40, "epsE": 30, "epsD": 60}
    sigmas = {"nablaN": 3e-3, "nablaE": 3e-3, "epsN": 5e-8, "epsE": 5e-8, "epsD": 5e-8}
    sensors = {s: SENSOR_MODELS[kinds[s]](sigmas[s], taus[s]) for s in taus}
    return build_alignment_model(sensors, lat_deg=lat_deg, gravity=32.174,
                                 measurement_noise_psd={"vE": 1e-4, "uN": 1e-4}, nav_sigma=NAV_SIGMA), sensors


@pytest.mark.parametrize("kind", list(SENSOR_MODELS))
@pytest.mark.parametrize("lat_deg", [0.0, 37.5, -60.0])
def test_eigenvalues_are_those_of_eq_4_1(kind, lat_deg):
    system, sensors = model_with({s: kind for s in ("nablaN", "nablaE", "epsN", "epsE", "epsD")}, lat_deg)
    omega = EARTH_RATE_RAD_S
    omega_d = -omega * math.sin(math.radians(lat_deg))
    expected = [0, 1j * omega, -1j * omega, 2j * omega_d, -2j * omega_d] + [m.alpha for m in sensors.values()]
    got = np.linalg.eigvals(system.A)
    # match each expected eigenvalue to a distinct computed one
    remaining = list(got)
    for lam in expected:
        k = int(np.argmin([abs(g - lam) for g in remaining]))
        assert abs(remaining[k] - lam) < 1e-6 * max(1.0, abs(lam)) + 1e-9
        remaining.pop(k)


def test_matrix_entries_follow_the_spec_equations(paper_system):
    A = paper_system.A
    i = {s: k for k, s in enumerate(STATE_NAMES)}
    omega_n = EARTH_RATE_RAD_S * math.cos(math.radians(37.5))
    omega_d = -EARTH_RATE_RAD_S * math.sin(math.radians(37.5))
    g = 32.174
    expected = {
        ("uN", "vE"): 2 * omega_d, ("uN", "phiE"): g, ("uN", "nablaN"): 1,
        ("vE", "uN"): -2 * omega_d, ("vE", "phiN"): -g, ("vE", "nablaE"): 1,
        ("phiN", "phiE"): omega_d, ("phiN", "epsN"): 1,
        ("phiE", "phiN"): -omega_d, ("phiE", "phiD"): omega_n, ("phiE", "epsE"): 1,
        ("phiD", "phiE"): -omega_n, ("phiD", "epsD"): 1,
        ("nablaN", "nablaN"): -1 / 20, ("nablaE", "nablaE"): -1 / 20, ("epsE", "epsE"): -1 / 30,
    }
    M = np.zeros((10, 10))
    for (r, c), v in expected.items():
        M[i[r], i[c]] = v
    np.testing.assert_allclose(A, M, rtol=1e-15, atol=0)
    C = np.zeros((2, 10))
    C[0, i["vE"]] = C[1, i["uN"]] = 1
    np.testing.assert_array_equal(paper_system.C, C)
    # noise drives the five sensor states only
    driven = {STATE_NAMES[k] for k in np.flatnonzero(np.any(paper_system.G != 0, axis=1))}
    assert driven == {"nablaN", "nablaE", "epsN", "epsE", "epsD"}


def test_exact_matrices_equal_float_matrices(paper_system):
    ex = paper_system.exact
    np.testing.assert_array_equal(np.array([[float(v) for v in r] for r in ex.A]), paper_system.A)
    np.testing.assert_array_equal(np.array([[float(v) for v in r] for r in ex.C]), paper_system.C)


def test_gauss_markov_q_gives_stationary_sigma():
    m = SensorModel.gauss_markov(3.12e-3, 20)
    # stationary variance of ds = -s/tau dt + w: q tau / 2
    assert math.isclose(m.q * m.tau_s / 2, 3.12e-3**2, rel_tol=1e-12)
    assert m.kind == "gauss-markov" and m.alpha_per_s == -1 / __import__("fractions").Fraction(20)


@pytest.mark.parametrize("kwargs, field", [
    ({"lat_deg": 95.0}, "lat_deg"),
    ({"gravity": -1.0}, "gravity"),
    ({"measurement_noise_psd": {"vE": 1e-4, "uN": 0.0}}, "measurement_noise_psd.uN"),
    ({"nav_sigma": {**NAV_SIGMA, "phiD": -1.0}}, "nav_sigma.phiD"),
])
def test_bad_arguments_name_the_field(kwargs, field):
    sensors = {s: SensorModel.random_walk(1e-8, 1e-16) for s in ("nablaN", "nablaE", "epsN", "epsE", "epsD")}
    args = dict(lat_deg=37.5, gravity=32.174, measurement_noise_psd={"vE": 1e-4, "uN": 1e-4}, nav_sigma=NAV_SIGMA)
    args.update(kwargs)
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        build_alignment_model(sensors, **args)


@pytest.mark.parametrize("make, field", [
    (lambda: SensorModel.gauss_markov(1e-3, -5), "tau_s"),
    (lambda: SensorModel.random_walk(1e-3, 0.0), "q"),
    (lambda: SensorModel(0, -1.0, 1.0), "q"),
    (lambda: SensorModel(0, 1.0, 0.0), "sigma"),
    (lambda: SensorModel("x", 1.0, 1.0), "alpha_per_s"),
])
def test_bad_sensor_models_name_the_field(make, field):
    with pytest.raises(ValueError, match=field):
        make()
