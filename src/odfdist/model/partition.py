"""Which states and measurements each subsystem of a decomposition holds, checked.

A decomposition is named by its subsystems' state lists; whether those fit the system (every
subsystem non-empty and of known, distinct states, every state covered, every subsystem given a
measurement and every measurement a subsystem) is a property of the system alone, checked here
where a system file's decompositions are read (model.general) and again where the
decomposition's expansion is built on it (decomposition.overlapping, Sec. 3 of the paper).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..errors import InputError
from .system import LinearStochasticSystem


class DecompositionError(InputError):
    """A decomposition does not fit its system; the message says which subsystem and why."""


def assign_measurements(C, subsystems_idx: Sequence[Sequence[int]]) -> list[list[int]]:
    """For each subsystem, the measurements whose support lies in its states.

    ``C`` is any (m, n) nested sequence of numbers (floats or Fractions).
    """
    supports = [{j for j, v in enumerate(row) if v != 0} for row in C]
    return [[k for k, sup in enumerate(supports) if sup <= set(idx)] for idx in subsystems_idx]


@dataclass(frozen=True)
class Partition:
    """state_idx : K lists of state indices (each subsystem's, in its own order);
    measurement_idx : K lists of the measurements each holds; multiplicity : (n,) how many
    subsystems hold each state."""

    state_idx: list[list[int]]
    measurement_idx: list[list[int]]
    multiplicity: np.ndarray


def partition_states(system: LinearStochasticSystem, subsystem_states: Sequence[Sequence[str]]) -> Partition:
    """The subsystems' states and measurements in ``system``; raises DecompositionError if a
    subsystem is empty, names an unknown state or a state twice, the subsystems leave a state
    uncovered, a subsystem gets no measurement, or a measurement fits no subsystem."""
    if isinstance(subsystem_states, (str, bytes)) or len(subsystem_states) < 1:
        raise DecompositionError(f"subsystems: {subsystem_states!r} must be a list of state-name lists")
    names = system.state_names
    lookup = {s: i for i, s in enumerate(names)}
    idx_lists: list[list[int]] = []
    for i, states in enumerate(subsystem_states):
        if isinstance(states, str) or len(states) == 0:
            raise DecompositionError(f"subsystems[{i}]: {states!r} must be a non-empty list of state names")
        unknown = [s for s in states if s not in lookup]
        if unknown:
            raise DecompositionError(f"subsystems[{i}]: unknown state(s) {unknown}; states: {list(names)}")
        dup = sorted({s for s in states if list(states).count(s) > 1})
        if dup:
            raise DecompositionError(f"subsystems[{i}]: state(s) {dup} listed more than once")
        idx_lists.append([lookup[s] for s in states])
    n = system.n_states
    multiplicity = np.zeros(n, dtype=int)
    for idx in idx_lists:
        multiplicity[idx] += 1
    uncovered = [names[j] for j in range(n) if multiplicity[j] == 0]
    if uncovered:
        raise DecompositionError(f"subsystems: state(s) {uncovered} belong to no subsystem")

    meas_lists = assign_measurements(system.C, idx_lists)
    for i, ml in enumerate(meas_lists):
        if not ml:
            raise DecompositionError(
                f"subsystems[{i}] {list(subsystem_states[i])}: no measurement's support lies within its "
                "states, so its filter would receive no measurement"
            )
    orphan = [system.measurement_names[k] for k in range(system.n_measurements)
              if not any(k in ml for ml in meas_lists)]
    if orphan:
        raise DecompositionError(
            f"measurement(s) {orphan}: no subsystem holds all the states they depend on, so they would be dropped"
        )

    return Partition(idx_lists, meas_lists, multiplicity)
