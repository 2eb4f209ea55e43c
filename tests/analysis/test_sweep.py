"""The sweep against the paper's conditions: (4-4)..(4-6) must be reproduced exactly."""

import itertools
from fractions import Fraction

import pytest

from odfdist.analysis import (
    paper_full_observable,
    paper_gamma,
    paper_pi,
    parse_values,
    sweep,
)
from odfdist.analysis.sweep import COMPARISONS


@pytest.fixture(scope="module")
def grid(paper):
    return sweep(paper, parse_values("0,-1/2,-1/3,-1/5"))


def test_sweep_reproduces_full_conditions_4_4_to_4_6(grid):
    assert grid["summary"]["cases"] == 4**5
    assert grid["summary"]["disagreements"]["full"]["total"] == 0
    # the grid contains both observable and unobservable cases, so the test can fail
    fulls = [c["full"] for c in grid["cases"]]
    assert any(fulls) and not all(fulls)


def test_sweep_lists_every_disagreement(grid):
    listed = {tuple(d[k] for k in ("aN", "aE", "bN", "bE", "bD")) for d in grid["disagreements"]}
    for case in grid["cases"]:
        key = tuple(case[k] for k in ("aN", "aE", "bN", "bE", "bD"))
        differs = any(case[a] != case[b] for a, b in COMPARISONS)
        assert (key in listed) == differs


def test_computed_gamma_is_inside_computed_pi(grid):
    # claim 2's inclusion, checked on the computed sets
    assert grid["summary"]["ordinary_not_overlapping"] == 0


def test_sweep_covers_every_tuple(paper):
    values = parse_values("0,-1/2")
    result = sweep(paper, values)
    got = {tuple(Fraction(c[k]) for k in ("aN", "aE", "bN", "bE", "bD")) for c in result["cases"]}
    assert got == set(itertools.product(values, repeat=5))


def test_paper_predicates_on_the_paper_scenario():
    p = dict(aN=Fraction(-1, 20), aE=Fraction(-1, 20), bN=Fraction(0), bE=Fraction(-1, 30), bD=Fraction(0))
    assert paper_full_observable(p) and paper_gamma(p) and paper_pi(p)
    # three equal parameters violate (4-6)
    assert not paper_full_observable({**p, "bN": Fraction(-1, 20)})
    # aE = bN is excluded from Gamma but not from Pi
    q = {**p, "bN": Fraction(-1, 20)}
    assert not paper_gamma(q) and paper_pi(q)


@pytest.mark.parametrize("text", ["", "a,b", "0,0", "1/0"])
def test_bad_values_are_rejected(text):
    with pytest.raises(ValueError, match="values"):
        parse_values(text)


def relaxed(p, with_ae_bn):
    """The paper's Gamma/Pi with aN < 0 relaxed to aN <= 0 (the closed form the computation finds)."""
    signs = p["aN"] <= 0 and p["aE"] < 0 and p["bE"] < 0 and p["bN"] <= 0 and p["bD"] <= 0
    prod = (p["aN"] - p["bE"]) * (p["bE"] - p["bD"]) * (p["bD"] - p["aN"])
    if with_ae_bn:
        prod *= p["aE"] - p["bN"]
    return signs and prod != 0


def test_computed_sets_are_the_papers_with_aN_relaxed_on_stable_grids(grid):
    # On grids of non-positive poles the computed sets differ from (4-7), (4-8) only at aN = 0.
    for case in grid["cases"]:
        p = {k: Fraction(case[k]) for k in ("aN", "aE", "bN", "bE", "bD")}
        assert case["ordinary"] == relaxed(p, True)
        assert case["overlapping"] == relaxed(p, False)
        if p["aN"] < 0:
            assert case["ordinary"] == case["paper_gamma"] and case["overlapping"] == case["paper_pi"]
