"""The command line: JSON shapes, agreement with the library, clear errors."""

import json
import subprocess
import sys

import numpy as np
import pytest

from odfdist.cli import main


def run_json(capsys, *argv):
    assert main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_analyze_json(capsys):
    out = run_json(capsys, "analyze", "--sensors", "aN=-1/20,aE=-1/20,bN=0,bE=-1/30,bD=0", "--lat-deg", "37.5")
    assert {"full", "decompositions", "controllable", "unobservable", "paper"} <= set(out)
    assert out["full"] == {**out["full"], "observable": True, "rank": 10, "n": 10}
    # every decomposition the scenario names is reported, with each subsystem's own ARE
    assert {"ordinary", "odf"} <= set(out["decompositions"])
    odf = out["decompositions"]["odf"]
    assert [s["states"] for s in odf["subsystems"]][1] == ["uN", "phiE", "phiD", "epsD", "epsE", "nablaN"]
    assert odf["stabilizing_are"] is True and all(s["stabilizing_are"]["exists"] for s in odf["subsystems"])
    assert out["paper"] == {"full": True, "gamma": True, "pi": True}
    assert out["controllable"] is True and out["unobservable"] == []


def test_analyze_reports_unobservable_directions(capsys):
    out = run_json(capsys, "analyze", "--sensors", "bE=-1/30,bD=-1/30")
    assert out["full"]["observable"] is False and out["full"]["rank"] == 9
    assert len(out["unobservable"]) == 1 and "epsE" in out["unobservable"][0]
    assert out["paper"]["full"] is False


def test_sweep_json_counts_and_disagreement_fields(capsys):
    out = run_json(capsys, "sweep", "--values", "0,-1/2,-1/3")
    assert len(out["cases"]) == 243
    case = out["cases"][0]
    assert {"aN", "aE", "bN", "bE", "bD", "full", "ordinary", "overlapping",
            "paper_full", "paper_gamma", "paper_pi"} <= set(case)
    for d in out["disagreements"]:
        assert d["which"] and all(w in ("full", "ordinary", "overlapping") for w in d["which"])


def test_gains_json_matches_library(capsys, paper, paper_system):
    from odfdist.filters import full_filter
    out = run_json(capsys, "gains", "--scenario", "paper")
    assert out["states"] == list(paper_system.state_names)
    assert out["measurements"] == ["vE", "uN"]
    K = np.array(out["filters"]["full"]["K"])
    assert K.shape == (10, 2)
    np.testing.assert_allclose(K, full_filter(paper_system).K, rtol=1e-12)
    for name in ("full", "ordinary", "odf"):
        f = out["filters"][name]
        assert f["closed_loop_max_real"] < 0
        for s in out["states"]:
            assert np.isclose(f["rms_ratio"][s], f["rms"][s] / out["filters"]["full"]["rms"][s])
    assert all(v == 1.0 for v in out["filters"]["full"]["rms_ratio"].values())


@pytest.mark.parametrize("argv, needle", [
    (["analyze", "--sensors", "aX=-1/2"], "aX"),
    (["analyze", "--sensors", "aN=banana"], "banana"),
    (["analyze", "--sensors", "aN"], "NAME=VALUE"),
    (["analyze", "--q", "epsN=-1"], "epsN"),
    (["analyze", "--lat-deg", "91"], "--lat-deg"),
    (["sweep", "--values", "0,zero"], "zero"),
    (["gains", "--scenario", "/nonexistent/file.toml"], "/nonexistent/file.toml"),
])
def test_bad_arguments_exit_2_naming_the_value(capsys, argv, needle):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and "error" in err


def test_console_entry_point_runs_as_module():
    proc = subprocess.run([sys.executable, "-m", "odfdist", "analyze"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "full" in proc.stdout and "10/10" in proc.stdout
