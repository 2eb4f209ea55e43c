"""Exact rational linear algebra for rank questions.

Ranks are computed over the rationals with fraction-free integer elimination, so that
no answer hinges on a floating tolerance (in the INS model the Earth-rate terms are
1e-5 against g = 32).  Rows are scaled to integers first (row scaling keeps the rank)
and each reduced row is divided by the gcd of its entries to keep integers small.
"""

from __future__ import annotations

from fractions import Fraction
from math import gcd, lcm
from typing import Iterable, Sequence

Row = list[int]


def integer_row(row: Sequence[Fraction]) -> Row:
    """A rational row times the lcm of its denominators, divided by the gcd: same span."""
    den = 1
    for v in row:
        den = lcm(den, v.denominator)
    ints = [int(v * den) for v in row]
    return _primitive(ints)


def _primitive(row: Row) -> Row:
    g = 0
    for v in row:
        g = gcd(g, v)
    if g > 1:
        row = [v // g for v in row]
    return row


class EchelonBasis:
    """An integer row-echelon basis that grows row by row.

    ``add(row)`` reduces the row against the basis and keeps it if it is independent,
    returning True; the rank is ``len(self)``.
    """

    def __init__(self, ncols: int) -> None:
        self.ncols = ncols
        self.rows: list[tuple[int, Row]] = []  # (pivot column, row)

    def __len__(self) -> int:
        return len(self.rows)

    def reduce(self, row: Row) -> Row:
        for pivot, basis_row in self.rows:
            a = row[pivot]
            if a:
                b = basis_row[pivot]
                row = _primitive([b * x - a * y for x, y in zip(row, basis_row)])
        return row

    def add(self, row: Row) -> bool:
        row = self.reduce(row)
        for col, value in enumerate(row):
            if value:
                self.rows.append((col, row))
                return True
        return False

    def nullspace(self) -> list[list[Fraction]]:
        """A basis of {x : B x = 0} for the rows B held, in reduced echelon form."""
        # Full reduction with Fractions: the basis is small (at most ncols rows).
        rref: list[tuple[int, list[Fraction]]] = []
        for pivot, row in sorted(self.rows):
            frow = [Fraction(v, row[pivot]) for v in row]
            rref.append((pivot, frow))
        for i, (pivot, row) in enumerate(rref):
            for j, (other_pivot, other) in enumerate(rref):
                if j != i and other[pivot] != 0:
                    factor = other[pivot]
                    rref[j] = (other_pivot, [o - factor * r for o, r in zip(other, row)])
        pivots = {p for p, _ in rref}
        basis = []
        for free in range(self.ncols):
            if free in pivots:
                continue
            vec = [Fraction(0)] * self.ncols
            vec[free] = Fraction(1)
            for pivot, row in rref:
                vec[pivot] = -row[free]
            basis.append(vec)
        return basis


def matmul_int(rows: Sequence[Row], M: Sequence[Row]) -> list[Row]:
    """(k, n) integer rows times an (n, n) integer matrix."""
    ncols = len(M[0]) if M else 0
    cols_nonzero = [[(k, Mk[j]) for k, Mk in enumerate(M) if Mk[j]] for j in range(ncols)]
    return [[sum(r[k] * v for k, v in col) for col in cols_nonzero] for r in rows]


def scale_to_integers(M: Sequence[Sequence[Fraction]]) -> list[Row]:
    """M times the lcm d of all its denominators: the integer matrix d M."""
    den = 1
    for row in M:
        for v in row:
            den = lcm(den, v.denominator)
    return [[int(v * den) for v in row] for row in M]


def krylov_rank(A: Sequence[Sequence[Fraction]], C: Sequence[Sequence[Fraction]]) -> EchelonBasis:
    """Echelon basis of the rows of the observability matrix [C; C A; ...; C A^(n-1)] (eq. 4-2).

    Stops as soon as a block adds no independent row (then no later block can).
    A is (n, n), C is (m, n), both rational.
    """
    n = len(A)
    basis = EchelonBasis(n)
    if n == 0:
        return basis
    A_int = scale_to_integers(A)  # d A: scaling each block C A^k by d^k keeps the row space
    block = [integer_row(row) for row in C]
    for _ in range(n):
        grew = False
        for row in block:
            if basis.add(row):
                grew = True
        if not grew or len(basis) == n:
            break
        block = [_primitive(r) for r in matmul_int(block, A_int)]
    return basis


def rank_exact(M: Iterable[Sequence[Fraction]], ncols: int) -> int:
    basis = EchelonBasis(ncols)
    for row in M:
        basis.add(integer_row(row))
    return len(basis)


def transpose(M: Sequence[Sequence[Fraction]]) -> list[list[Fraction]]:
    return [list(col) for col in zip(*M)] if M else []


def submatrix(M: Sequence[Sequence[Fraction]], rows: Sequence[int], cols: Sequence[int]) -> list[list[Fraction]]:
    return [[M[i][j] for j in cols] for i in rows]
