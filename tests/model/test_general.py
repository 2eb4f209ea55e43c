"""General systems (--system): the chain family and system files, and the one-line errors of a
malformed file.  The gains of a file system are checked against an independent solve."""

import json
import subprocess
import sys

import numpy as np
import pytest
import scipy.linalg

from odfdist.errors import InputError
from odfdist.model.chain import chain_decompositions, oscillator_chain
from odfdist.model.general import load_system

TOML = """
name = "two-carts"
states = ["p1", "v1", "p2", "v2"]
measurements = ["z1", "z2"]
A = [[0, 1, 0, 0], [-2, -0.1, 1, 0], [0, 0, 0, 1], [1, 0, -2, -0.1]]
G = [[0, 0], [1, 0], [0, 0], [0, 1]]
Q = [1.0, 1.0]
C = [[1, 0, 0, 0], [0, 0, 1, 0]]
R = [[0.05, 0], [0, 0.05]]
initial_sigma = [1, 1, 1, 1]
[decompositions]
odf = [["p1", "v1"], ["p1", "v1", "p2", "v2"]]
"""


def write(tmp_path, text, name="sys.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_the_chain_spec_is_the_chain_family_with_its_decompositions():
    g = load_system("chain:n=40,k=4,overlap=1,kappa=0.5,seed=3")
    ref = oscillator_chain(40, kappa=0.5, seed=3)
    assert np.array_equal(g.linear.A, ref.A) and g.name == "chain-n40-k4"
    assert g.decomposition_states("odf") == tuple(tuple(s) for s in chain_decompositions(ref, 4, 1)["odf"])
    assert g.initial_sigma_vector() == [1.0] * 40


def test_a_toml_and_an_npz_file_give_the_same_system(tmp_path):
    from_toml = load_system(write(tmp_path, TOML))
    s = from_toml.linear
    npz = tmp_path / "sys.npz"
    np.savez(npz, name="two-carts", states=np.array(s.state_names), measurements=np.array(s.measurement_names),
             A=s.A, G=s.G, Q=s.Q, C=s.C, R=s.R, initial_sigma=np.ones(4),
             decompositions=json.dumps({"odf": [list(x) for x in from_toml.decompositions["odf"]]}))
    from_npz = load_system(str(npz))
    for name in ("A", "G", "Q", "C", "R"):
        assert np.array_equal(getattr(from_npz.linear, name), getattr(s, name))
    assert from_npz.decompositions == from_toml.decompositions


@pytest.mark.parametrize("change, expected", [
    (("A = [[0, 1, 0, 0]", "A = [[0, 1, 0]"), "A is not a numeric array"),
    (("A = [[0, 1, 0, 0], [-2, -0.1, 1, 0], [0, 0, 0, 1], [1, 0, -2, -0.1]]", "A = [[0, 1, 0, 0], [-2, -0.1, 1, 0]]"),
     "A has shape (2, 4); it must be square"),
    (("C = [[1, 0, 0, 0], [0, 0, 1, 0]]", "C = [[1, 0, 0], [0, 0, 1]]"), "C has shape (2, 3); expected (m, 4)"),
    (("R = [[0.05, 0], [0, 0.05]]", "R = [[0.05, 0], [0, -1]]"), "R: must be positive definite"),
    (("odf = [[\"p1\", \"v1\"], [\"p1\", \"v1\", \"p2\", \"v2\"]]", "odf = [[\"p1\", \"v1\"], [\"p2\"]]"),
     "decompositions.odf: subsystems: state(s) ['v2'] belong to no subsystem"),
    (("odf = [[\"p1\", \"v1\"], [\"p1\", \"v1\", \"p2\", \"v2\"]]", "odf = [[\"p1\", \"v1\", \"p2\"], [\"v2\"]]"),
     "no measurement's support lies within its states"),
    (("odf = [[\"p1\", \"v1\"], [\"p1\", \"v1\", \"p2\", \"v2\"]]", "odf = [[\"p1\", \"v9\"]]"),
     "unknown state(s) ['v9']"),
    (("initial_sigma = [1, 1, 1, 1]", "initial_sigma = [1, 1, 0, 1]"), "initial_sigma[p2] = 0; must be > 0"),
])
def test_a_malformed_system_file_is_one_line_naming_the_field(tmp_path, change, expected):
    path = write(tmp_path, TOML.replace(*change))
    with pytest.raises(InputError) as err:
        load_system(path)
    assert expected in str(err.value) and path in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("spec, expected", [
    ("chain:n=41,k=4", "n=41 must be an even number"),
    ("chain:n=40", "lacks k="),
    ("chain:n=40,k=30", "k=30 must be from 1 to the number of blocks n/2 = 20"),
    ("chain:n=40,k=4,r=0", "r=0.0 must be > 0"),
    ("chain:n=40,k=4,size=3", "'size=3'"),
    ("nothere.toml", "is neither chain:n=N,k=K nor a file"),
])
def test_a_bad_system_spec_is_one_line(spec, expected):
    with pytest.raises(InputError) as err:
        load_system(spec)
    assert expected in str(err.value)


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "odfdist", *args], capture_output=True, text=True, timeout=300)


def test_gains_of_a_file_system_match_an_independent_riccati_solve(tmp_path):
    path = write(tmp_path, TOML)
    out = run_cli("gains", "--system", path, "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    s = load_system(path).linear
    P = scipy.linalg.solve_continuous_are(s.A.T, s.C.T, s.W, s.R)   # the optimal filter, independently
    assert np.allclose(report["filters"]["full"]["K"], P @ s.C.T @ np.linalg.inv(s.R), rtol=1e-8)
    assert set(report["filters"]) == {"full", "odf"}
    assert all(r >= 1 - 1e-9 for r in report["filters"]["odf"]["rms_ratio"].values())


def test_an_unstable_subsystem_are_is_named_in_one_line(tmp_path):
    # subsystem 1 holds p2 without v2, its derivative: in its own model p2 is a pure integrator
    # that no noise drives, so its ARE has no stabilizing solution
    text = TOML.replace('odf = [["p1", "v1"], ["p1", "v1", "p2", "v2"]]', 'odf = [["p1", "v1", "p2"], ["p1", "p2", "v2"]]')
    out = run_cli("gains", "--system", write(tmp_path, text))
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert "subsystem 1 of 2 (states p1, v1, p2" in out.stderr and "the mode at 0+0j 1/s in p2 is driven by no noise" \
        in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_analyze_and_simulate_take_a_general_system(tmp_path):
    out = run_cli("analyze", "--system", "chain:n=20,k=2", "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["full"]["stabilizing_are"]["exists"] and set(report["decompositions"]) == {"odf", "ordinary"}
    out = run_cli("simulate", "--system", "chain:n=20,k=2", "--duration-s", "20", "--runs", "10", "--out",
                  str(tmp_path / "sim"), "--json")
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert set(summary["filters"]) == {"full_fixed", "ordinary_fixed", "odf_fixed", "full_kf", "odf_tv"}
    out = run_cli("simulate", "--system", "chain:n=800,k=8", "--out", str(tmp_path / "big"))
    assert out.returncode == 2 and "--duration-s:" in out.stderr and "GiB" in out.stderr
    out = run_cli("gains", "--system", "chain:n=20,k=2", "--sensors", "aN=0")
    assert out.returncode == 2 and "--sensors: applies to the alignment scenarios" in out.stderr
