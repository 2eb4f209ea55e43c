"""Exact rank against sympy's independent rational rank, and nullspace invariants."""

from fractions import Fraction

import sympy
from hypothesis import given, settings
from hypothesis import strategies as st

from odfdist.analysis.exact import EchelonBasis, integer_row, krylov_rank, rank_exact

small_fraction = st.builds(Fraction, st.integers(-6, 6), st.integers(1, 4))


@st.composite
def rational_matrix(draw, max_rows=6, max_cols=6):
    rows = draw(st.integers(1, max_rows))
    cols = draw(st.integers(1, max_cols))
    base = [[draw(small_fraction) for _ in range(cols)] for _ in range(rows)]
    # add rows that are combinations of earlier ones so that rank deficiency is common
    for _ in range(draw(st.integers(0, 3))):
        a, b = draw(small_fraction), draw(small_fraction)
        i, j = draw(st.integers(0, rows - 1)), draw(st.integers(0, rows - 1))
        base.append([a * x + b * y for x, y in zip(base[i], base[j])])
    return base


@given(rational_matrix())
@settings(max_examples=200, deadline=None)
def test_rank_equals_sympy_rank(M):
    assert rank_exact(M, len(M[0])) == sympy.Matrix(M).rank()


@given(rational_matrix())
@settings(max_examples=100, deadline=None)
def test_nullspace_vectors_are_exact_null_vectors(M):
    basis = EchelonBasis(len(M[0]))
    for row in M:
        basis.add(integer_row(row))
    null = basis.nullspace()
    assert len(null) + len(basis) == len(M[0])
    for v in null:
        assert all(sum(a * b for a, b in zip(row, v)) == 0 for row in M)


@given(st.integers(1, 6).flatmap(lambda n: st.tuples(
    st.lists(st.lists(small_fraction, min_size=n, max_size=n), min_size=n, max_size=n),
    st.lists(st.lists(small_fraction, min_size=n, max_size=n), min_size=1, max_size=2))))
@settings(max_examples=100, deadline=None)
def test_krylov_rank_equals_rank_of_explicit_observability_matrix(AC):
    A, C = AC
    A_s, C_s = sympy.Matrix(A), sympy.Matrix(C)
    O = sympy.Matrix.vstack(*[C_s * A_s**k for k in range(len(A))])
    assert len(krylov_rank(A, C)) == O.rank()
