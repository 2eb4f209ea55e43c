"""Ikeda-Siljak inclusion conditions for random systems and overlaps, and eq. (3-10) for the paper."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import block_diag

from odfdist.decomposition import DecompositionError, decompose
from odfdist.model import GROUP_X1, GROUP_X2, GROUP_X3, LinearStochasticSystem


@st.composite
def system_and_cover(draw):
    n = draw(st.integers(2, 8))
    k = draw(st.integers(1, 4))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n)) * (rng.random((n, n)) < 0.5)
    names = [f"x{i}" for i in range(n)]
    # a random cover: every state in at least one subsystem, some in several
    subs = [set() for _ in range(k)]
    for i in range(n):
        owners = rng.choice(k, size=rng.integers(1, k + 1), replace=False)
        for o in owners:
            subs[o].add(i)
    subs = [sorted(s) for s in subs if s]
    # one local measurement per subsystem (support inside it) and one of a single state
    C_rows = []
    for s in subs:
        row = np.zeros(n)
        row[s] = rng.normal(size=len(s))
        C_rows.append(row)
    C = np.array(C_rows)
    p = draw(st.integers(1, 3))
    G = rng.normal(size=(n, p))
    system = LinearStochasticSystem(A=A, G=G, Q=np.eye(p), C=C, R=np.eye(len(C)),
                                    state_names=names, measurement_names=[f"z{j}" for j in range(len(C))],
                                    noise_names=[f"w{j}" for j in range(p)])
    return system, [[names[i] for i in s] for s in subs]


@given(system_and_cover())
@settings(max_examples=200, deadline=None)
def test_inclusion_conditions_hold(sc):
    system, cover = sc
    dec = decompose(system, cover)
    for name, value in dec.inclusion_residuals().items():
        assert value < 1e-12, name
    # each subsystem's diagonal block is A restricted to its states
    for i, sub in enumerate(dec.subsystems):
        model = dec.subsystem_model(i)
        np.testing.assert_array_equal(model.A, system.A[np.ix_(sub.state_idx, sub.state_idx)])
        np.testing.assert_array_equal(model.C, system.C[np.ix_(sub.measurement_idx, sub.state_idx)])


@given(system_and_cover(), st.integers(0, 2**32 - 1))
@settings(max_examples=100, deadline=None)
def test_contracted_gain_is_v_blockdiag_u_and_the_mean_of_rows(sc, seed):
    system, cover = sc
    dec = decompose(system, cover)
    rng = np.random.default_rng(seed)
    gains = [rng.normal(size=(sub.n_states, len(sub.measurement_idx))) for sub in dec.subsystems]
    K = dec.contract_gain(gains)
    np.testing.assert_allclose(K, dec.V @ block_diag(*gains) @ dec.U, rtol=0, atol=1e-14)
    # the general rule: a state held by k subsystems gets the mean of their k gain rows
    expected = np.zeros((system.n_states, system.n_measurements))
    for sub, Ki in zip(dec.subsystems, gains):
        for a, s in enumerate(sub.state_idx):
            for b, j in enumerate(sub.measurement_idx):
                expected[s, j] += Ki[a, b] / dec.multiplicity[s]
    np.testing.assert_allclose(K, expected, rtol=0, atol=1e-14)


def test_paper_expansion_is_eq_3_10(paper, paper_system):
    dec = decompose(paper_system, paper.decomposition_states("odf"))
    A = paper_system.A
    idx = lambda names: paper_system.state_index(list(names))
    i1, i2, i3 = idx(GROUP_X1), idx(GROUP_X2), idx(GROUP_X3)
    blk = lambda r, c: A[np.ix_(r, c)]
    Z = lambda r, c: np.zeros((len(r), len(c)))
    expected = np.block([
        [blk(i1, i1), blk(i1, i2), Z(i1, i2), blk(i1, i3)],
        [blk(i2, i1), blk(i2, i2), Z(i2, i2), blk(i2, i3)],
        [blk(i2, i1), Z(i2, i2), blk(i2, i2), blk(i2, i3)],
        [blk(i3, i1), Z(i3, i2), blk(i3, i2), blk(i3, i3)],
    ])
    np.testing.assert_array_equal(dec.A_tilde, expected)
    assert dec.overlap_states == GROUP_X2
    assert [s.measurement_names for s in dec.subsystems] == [("vE", "uN"), ("uN",)]
    # V of the spec: [[I4,0,0,0],[0,I3/2,I3/2,0],[0,0,0,I3]] in x1, x2, x3 order
    V = np.block([[np.eye(4), np.zeros((4, 3)), np.zeros((4, 3)), np.zeros((4, 3))],
                  [np.zeros((3, 4)), np.eye(3) / 2, np.eye(3) / 2, np.zeros((3, 3))],
                  [np.zeros((3, 4)), np.zeros((3, 3)), np.zeros((3, 3)), np.eye(3)]])
    np.testing.assert_array_equal(dec.V, V)


def test_ordinary_decomposition_is_disjoint(paper, paper_system):
    dec = decompose(paper_system, paper.decomposition_states("ordinary"))
    assert dec.is_disjoint and dec.overlap_states == ()
    np.testing.assert_array_equal(dec.V @ dec.T, np.eye(10))


@pytest.mark.parametrize("cover, match", [
    ([["vE", "phiN"]], "belong to no subsystem"),
    ([["vE", "nope"]], "nope"),
    ([["vE", "vE"]], "more than once"),
    ([[]], "non-empty"),
    ([["vE", "phiN", "epsN", "nablaE", "uN"], ["phiE", "phiD", "epsD", "epsE", "nablaN"]], "no measurement"),
])
def test_bad_decompositions_say_why(paper_system, cover, match):
    with pytest.raises(DecompositionError, match=match):
        decompose(paper_system, cover)


def test_the_numpy_block_diagonal_is_scipys():
    """decomposition.overlapping.block_diagonal (numpy alone, so that a coordinator loads no
    scipy.linalg) equals scipy.linalg.block_diag on blocks of mixed shapes, empty ones included."""
    from odfdist.decomposition.overlapping import block_diagonal

    rng = np.random.default_rng(2)
    blocks = [rng.normal(size=(2, 3)), np.zeros((0, 2)), rng.normal(size=(4, 1)), rng.normal(size=(3, 3))]
    np.testing.assert_array_equal(block_diagonal(blocks), block_diag(*blocks))
