"""The distributed form of eq. (3-15) equals the centralized estimator (in process, no network)."""

import numpy as np
import pytest

from odfdist.filters.distributed import (
    CentralizedReference,
    build_plan,
    plan_parts,
    run_in_process,
)
from odfdist.model import LinearStochasticSystem
from odfdist.model.setup import prepare
from odfdist.simulation.truth import TruthSimulator

MODES = ["fixed", "time-varying"]
DECOMPOSITIONS = ["odf", "odf3", "ordinary"]


def measurements(model, P0, steps, seed=1):
    truth = TruthSimulator(model, P0, 1, seed)
    return np.array([z[0] for _, _, z in truth.measurements(steps)])


def centralized(scaled, subsystems, mode, rate_hz, P0, Z):
    ref = CentralizedReference(plan_parts(scaled, subsystems, mode, rate_hz), P0)
    out = np.zeros((len(Z) + 1, scaled.n_states))
    for k, z in enumerate(Z):
        out[k + 1] = ref.step(z)
    return out


def relative_difference(X, Xc):
    return (np.abs(X - Xc).max(axis=1)[1:] / np.abs(Xc).max(axis=1)[1:]).max()


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", DECOMPOSITIONS)
def test_paper_scenario_distributed_equals_centralized(paper, mode, name):
    setup = prepare(paper, 60, 10)
    Z = measurements(setup.model, setup.P0, setup.steps)
    subs = paper.decomposition_states(name)
    X = run_in_process(build_plan(setup.scaled, subs, mode, 10, setup.P0), Z)
    Xc = centralized(setup.scaled, subs, mode, 10, setup.P0, Z)
    assert relative_difference(X, Xc) < 1e-12


def test_fixed_centralized_reference_is_the_monte_carlo_odf_filter(paper):
    # the runtime's reference and the simulation's fixed-gain ODF filter are the same estimator
    from odfdist.simulation.montecarlo import build_filters
    setup = prepare(paper, 20, 10)
    Z = measurements(setup.model, setup.P0, setup.steps)
    filters, _ = build_filters(setup, names=("odf_fixed",))
    f = filters["odf_fixed"]
    x = f.init_state(1)
    Xc = centralized(setup.scaled, paper.decomposition_states("odf"), "fixed", 10, setup.P0, Z)
    # the two gains come from ARE solves on matrices that differ by rounding (scaled before or
    # after forming G Q G^T); the subsystem AREs amplify that to about 1e-8
    for k, z in enumerate(Z):
        x = f.step(k, x, z[None, :])
        np.testing.assert_allclose(x[0], Xc[k + 1], rtol=1e-6, atol=1e-8 * np.abs(Xc[k + 1]).max())


@pytest.mark.parametrize("seed", range(8))
def test_random_systems_and_overlaps_distributed_equals_centralized(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 9))
    k = int(rng.integers(2, 5))
    A = rng.normal(size=(n, n)) * 0.3 - np.eye(n)
    names = [f"x{i}" for i in range(n)]
    subs = [sorted(set(rng.choice(n, size=int(rng.integers(1, n)), replace=False))) for _ in range(k)]
    for i in range(n):  # cover every state
        if not any(i in s for s in subs):
            subs[int(rng.integers(k))].append(i)
    C = np.zeros((k, n))
    for j, s in enumerate(subs):
        C[j, s] = rng.normal(size=len(s))
    system = LinearStochasticSystem(A=A, G=np.eye(n), Q=np.eye(n) * 0.1, C=C, R=np.eye(k),
                                    state_names=names, measurement_names=[f"z{j}" for j in range(k)],
                                    noise_names=[f"w{i}" for i in range(n)])
    cover = [[names[i] for i in sorted(s)] for s in subs]
    P0 = np.eye(n)
    setup_model = plan_parts(system, cover, "time-varying", 5.0)["model"]
    Z = measurements(setup_model, P0, 40, seed)
    X = run_in_process(build_plan(system, cover, "time-varying", 5.0, P0), Z)
    Xc = centralized(system, cover, "time-varying", 5.0, P0, Z)
    assert relative_difference(X, Xc) < 1e-11


def test_negligible_blocks_are_not_sent_and_the_estimate_stays_the_centralized_one():
    """A long chain's Phi falls off by orders of magnitude per subsystem: subsystems talk to their
    neighbours only, and the contracted estimate still equals eq. (3-15) on the full Phi."""
    from odfdist.filters.distributed import (
        CentralizedReference,
        build_plan,
        plan_parts,
        run_in_process,
    )
    from odfdist.model.general import load_system

    g = load_system("chain:n=200,k=8")
    scaled = g.linear.scaled()
    states = g.decomposition_states("odf")
    P0 = np.eye(200)
    for mode in ("fixed", "time-varying"):
        plan = build_plan(scaled, states, mode, 10.0, P0)
        assert [sorted(s.inbound_from) for s in plan.subsystems] == \
            [[j for j in (i - 1, i + 1) if 0 <= j < 8] for i in range(8)]
        z = np.random.default_rng(1).normal(size=(40, scaled.n_measurements))
        distributed = run_in_process(plan, z)
        reference = CentralizedReference(plan_parts(scaled, states, mode, 10.0), P0)
        central = np.array([np.zeros(200)] + [reference.step(zk).copy() for zk in z])
        assert np.abs(distributed - central).max() <= 1e-12 * np.abs(central).max()


def test_a_subsystem_built_without_the_noise_discretization_is_the_same_filter():
    """What a subsystem service builds (plan_parts with noise=False: Phi and M only) is the filter
    built from the full discretization."""
    from odfdist.filters.distributed import build_subsystem, plan_parts
    from odfdist.model.general import load_system

    g = load_system("chain:n=40,k=4")
    scaled = g.linear.scaled()
    states = g.decomposition_states("odf")
    for mode in ("fixed", "time-varying"):
        full = plan_parts(scaled, states, mode, 10.0)
        lean = plan_parts(scaled, states, mode, 10.0, only=1, noise=False)
        lean["gains"] = full["gains"]
        a, b = build_subsystem(full, 1, np.eye(40)), build_subsystem(lean, 1, np.eye(40))
        assert np.allclose(a.Phi_local, b.Phi_local, rtol=1e-13, atol=1e-15)
        assert np.allclose(a.B_local, b.B_local, rtol=1e-13, atol=1e-15)
        assert [o.to for o in a.outbound] == [o.to for o in b.outbound]
        for oa, ob in zip(a.outbound, b.outbound):
            assert np.allclose(oa.B_corr, ob.B_corr, rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("mode", MODES)
def test_a_whole_step_is_the_staged_step(paper, mode):
    """SubsystemFilter.whole_step (what the services time) does the staged step's arithmetic: given the
    contributions the others send, the same next states and the same covariance afterwards."""
    import copy

    setup = prepare(paper, 2, 10)
    Z = measurements(setup.model, setup.P0, 3)
    plan = build_plan(setup.scaled, paper.decomposition_states("odf3"), mode, 10, setup.P0)
    for z in Z:
        copies = [copy.deepcopy(s) for s in plan.subsystems]
        stacked = [s.stacked(s.correction(s.innovation(z))) for s in plan.subsystems]
        outbox = [dict(s.messages(xc)) for s, xc in zip(plan.subsystems, stacked)]
        for s, xc, alone in zip(plan.subsystems, stacked, copies):
            received = [outbox[j][s.index] for j in s.inbound_from]
            x = s.advance(xc, received)
            s.after_send()
            np.testing.assert_array_equal(alone.whole_step(z, received), x)
            if mode == "time-varying":
                np.testing.assert_array_equal(alone.kalman.P, s.kalman.P)


def test_the_contraction_by_nonzeros_equals_the_dense_product():
    """Contraction (what the coordinator applies every step) against V @ x~, for chains whose
    overlaps give states one and two holders, and for an overlap of two blocks."""
    from odfdist.decomposition.overlapping import decompose
    from odfdist.filters.distributed import Contraction
    from odfdist.model.general import chain_system

    rng = np.random.default_rng(4)
    for spec in ("chain:n=12,k=3", "chain:n=40,k=8", "chain:n=40,k=4,overlap=2"):
        general = chain_system(spec)
        name, subsystems = next(iter(general.decompositions.items()))
        dec = decompose(general.linear, [list(s) for s in subsystems])
        x_tilde = rng.normal(size=dec.V.shape[1])
        np.testing.assert_allclose(Contraction.of(dec.V)(x_tilde), dec.V @ x_tilde, rtol=1e-15, atol=1e-15)
