"""A large-scale test family: a chain of coupled, lightly damped oscillators.

Block b (b = 0 .. B - 1) has position p_b and velocity v_b:

    d p_b = v_b
    d v_b = -omega_b^2 p_b - 2 zeta omega_b v_b + kappa (p_(b-1) - 2 p_b + p_(b+1)) + w_b
    z_b   = p_b + noise

(end blocks couple to one neighbour).  Each block is observed locally and driven by its own
noise, and the coupling is nearest-neighbour, so the system has the banded, overlapping
structure that decomposed filters are meant for: contiguous groups of blocks make the
subsystems, and the blocks at a group boundary are the overlap.  n = 2 B states.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .system import LinearStochasticSystem


def oscillator_chain(n_states: int, *, kappa: float = 0.2, zeta: float = 0.05, q: float = 1.0,
                     r: float = 0.05, seed: int = 0) -> LinearStochasticSystem:
    """The chain with n_states = 2 B states (B blocks); omega_b drawn in [0.5, 1.5] rad/s from ``seed``."""
    if isinstance(n_states, bool) or not isinstance(n_states, (int, np.integer)) or n_states < 4 or n_states % 2:
        raise InputError(f"n_states: {n_states!r} must be an even integer >= 4")
    B = n_states // 2
    rng = np.random.default_rng(seed)
    omega = rng.uniform(0.5, 1.5, B)
    A = np.zeros((n_states, n_states))
    for b in range(B):
        p, v = 2 * b, 2 * b + 1
        A[p, v] = 1.0
        A[v, p] = -omega[b] ** 2
        A[v, v] = -2 * zeta * omega[b]
        for nb in (b - 1, b + 1):
            if 0 <= nb < B:
                A[v, p] -= kappa
                A[v, 2 * nb] += kappa
    G = np.zeros((n_states, B))
    C = np.zeros((B, n_states))
    for b in range(B):
        G[2 * b + 1, b] = 1.0
        C[b, 2 * b] = 1.0
    names = [f"{kind}{b}" for b in range(B) for kind in ("p", "v")]
    return LinearStochasticSystem(
        A=A, G=G, Q=np.eye(B) * q, C=C, R=np.eye(B) * r, state_names=names,
        measurement_names=[f"z{b}" for b in range(B)], noise_names=[f"w{b}" for b in range(B)],
    )


def chain_decompositions(system: LinearStochasticSystem, k: int, overlap_blocks: int = 1) -> dict[str, list[list[str]]]:
    """{'odf': K overlapping subsystems, 'ordinary': K disjoint ones} of contiguous blocks.

    The ordinary split cuts the chain into K groups of consecutive blocks; the overlapping one
    extends each group by ``overlap_blocks`` blocks into each neighbour.
    """
    B = system.n_states // 2
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= B:
        raise InputError(f"subsystems: {k!r} must be an integer from 1 to the number of blocks {B}")
    edges = np.linspace(0, B, k + 1).round().astype(int)
    names = system.state_names

    def states(lo: int, hi: int) -> list[str]:
        return [names[i] for b in range(max(lo, 0), min(hi, B)) for i in (2 * b, 2 * b + 1)]

    ordinary = [states(edges[i], edges[i + 1]) for i in range(k)]
    odf = [states(edges[i] - overlap_blocks, edges[i + 1] + overlap_blocks) for i in range(k)]
    return {"odf": odf, "ordinary": ordinary}
