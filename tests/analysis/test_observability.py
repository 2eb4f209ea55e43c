"""Observability and controllability of the alignment model, exact and numeric."""

from fractions import Fraction

import pytest

from odfdist.analysis import controllability, observability, pbh_observability
from odfdist.analysis.exact import krylov_rank


def test_paper_scenario_is_observable_and_controllable(paper_system):
    full = observability(paper_system)
    assert full.complete and full.rank == 10 and full.directions == ()
    assert controllability(paper_system).complete
    assert pbh_observability(paper_system).observable


def test_equal_gyro_poles_bE_bD_leave_a_named_unobservable_direction(paper):
    # (4-5) requires bE != bD
    system = paper.with_parameters(bE="-1/30", bD="-1/30").system()
    r = observability(system)
    assert not r.complete and r.rank == 9
    (direction,) = r.directions
    assert set(direction) <= {"epsE", "epsD", "phiE", "phiD", "phiN", "uN", "vE", "epsN"}
    assert {"epsE", "epsD"} <= set(direction)
    # the direction is an exact null vector of the observability matrix
    ex = system.exact_matrices()
    basis = krylov_rank(ex.A, ex.C)
    v = [Fraction(direction.get(s, 0.0)) for s in system.state_names]
    residual = max(abs(float(sum(a * b for a, b in zip(row, v)))) / max(abs(x) for x in row) for _, row in basis.rows)
    assert residual < 1e-12
    assert not pbh_observability(system, tol=1e-6).observable


@pytest.mark.parametrize("parameter", ["aE", "bE"])
def test_east_sensors_must_be_markov(paper, parameter):
    # (4-4): aE < 0 and bE < 0; a random walk east sensor makes the model unobservable
    system = paper.with_parameters(**{parameter: 0}).system()
    assert not observability(system).complete


def test_zero_noise_on_a_sensor_makes_it_uncontrollable(paper):
    system = paper.with_noise(epsN=0.0).system()
    r = controllability(system)
    assert not r.complete and r.rank == 9
    (direction,) = r.directions
    assert max(direction, key=lambda s: abs(direction[s])) == "epsN"


def test_subsystem_observability_uses_the_block(paper_system):
    # the ordinary N channel measured by vE alone
    r = observability(paper_system, ["vE", "phiN", "epsN", "nablaE"], ["vE"])
    assert r.n == 4 and r.complete
    with pytest.raises(ValueError, match="bogus"):
        observability(paper_system, ["vE", "bogus"], ["vE"])
