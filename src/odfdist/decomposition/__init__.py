"""Ikeda-Siljak expansion and contraction of named linear systems."""

from .overlapping import (
    DecompositionError,
    OverlappingDecomposition,
    Subsystem,
    assign_measurements,
    decompose,
)

__all__ = ["DecompositionError", "OverlappingDecomposition", "Subsystem", "assign_measurements", "decompose"]
