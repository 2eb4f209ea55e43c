"""Scenario files: the shipped paper scenario and clear errors for bad files."""

import math
import tomllib
from importlib import resources

import numpy as np
import pytest

from odfdist.model import ScenarioError, load_scenario, scenario_from_mapping


def paper_data():
    return tomllib.loads(resources.files("odfdist.scenarios").joinpath("paper.toml").read_text())


def test_paper_scenario_holds_table_5_1(paper):
    s = paper.sensors
    for name in ("nablaN", "nablaE"):
        assert s[name].kind == "gauss-markov" and s[name].tau_s == 20 and s[name].sigma == 3.12e-3
    assert s["epsE"].kind == "gauss-markov" and s["epsE"].tau_s == 30
    assert s["epsN"].kind == "random-walk" and s["epsD"].kind == "random-walk"
    # Table 5-1's q are 2 sigma^2 / tau rounded to three digits
    for name in ("nablaN", "nablaE", "epsE"):
        assert math.isclose(s[name].q, 2 * s[name].sigma**2 / s[name].tau_s, rel_tol=5e-3)
    assert paper.lat_deg == 37.5 and paper.units == "ft"


def test_si_conversion_round_trips(paper):
    back = paper.converted("si").converted("ft")
    assert math.isclose(back.gravity, paper.gravity, rel_tol=1e-14)
    for k in paper.sensors:
        assert math.isclose(back.sensors[k].q, paper.sensors[k].q, rel_tol=1e-14)
    si = paper.converted("si")
    assert math.isclose(si.gravity, 32.174 * 0.3048, rel_tol=1e-14)
    np.testing.assert_allclose(si.system().state_scale[[0, 4]], paper.system().state_scale[[0, 4]] * 0.3048)


def mutate(path, value):
    data = paper_data()
    node = data
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[k]
    if value is KeyError:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return data


@pytest.mark.parametrize("path, value, expected", [
    ("lat_deg", 123.0, "lat_deg"),
    ("lat_deg", "north", "lat_deg"),
    ("units", "furlong", "units"),
    ("gravity", 0.0, "gravity"),
    ("sensors.nablaN.tau_s", -20, "sensors.nablaN.tau_s"),
    ("sensors.nablaN.model", "pink-noise", "sensors.nablaN.model"),
    ("sensors.epsN.q", -1.0, "sensors.epsN.q"),
    ("sensors.epsN.tau_s", 5, "sensors.epsN.tau_s"),
    ("sensors.epsE.sigma", KeyError, "sensors.epsE.sigma"),
    ("sensors.epsD", KeyError, "epsD"),
    ("sensors.nablaX", {"model": "random-walk", "sigma": 1.0, "q": 1.0}, "nablaX"),
    ("measurement_noise_psd.uN", -1e-4, "measurement_noise_psd.uN"),
    ("initial_sigma.phiD", KeyError, "initial_sigma.phiD"),
    ("initial_sigma.epsN", 1.0, "initial_sigma.epsN"),
    ("decompositions.odf", [["vE", "bogus"]], "bogus"),
    ("decompositions.odf", [["vE", "uN"]], "belong to no subsystem"),
    ("colour", "red", "colour"),
])
def test_bad_scenario_names_field_and_value(path, value, expected):
    with pytest.raises(ScenarioError) as info:
        scenario_from_mapping(mutate(path, value), "bad.toml")
    message = str(info.value)
    assert expected in message and "bad.toml" in message
    if value is not KeyError and not isinstance(value, (dict, list)) and path != "colour":
        assert repr(value) in message or str(value) in message


def test_bad_toml_and_missing_file(tmp_path):
    bad = tmp_path / "broken.toml"
    bad.write_text("lat_deg = = 3\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="neither a built-in scenario"):
        load_scenario(tmp_path / "absent.toml")


def test_scenario_file_round_trip(tmp_path, paper):
    text = resources.files("odfdist.scenarios").joinpath("paper.toml").read_text()
    f = tmp_path / "copy.toml"
    f.write_text(text.replace("lat_deg = 37.5", "lat_deg = 45.0"))
    s = load_scenario(f)
    assert s.lat_deg == 45.0 and s.sensors == paper.sensors
