"""Steady-state filter design: Riccati and Lyapunov solvers, full and decomposed gains."""

from .gains import (
    FilterDesign,
    decomposed_filter,
    design_filters,
    evaluate_gain,
    full_filter,
    rms_ratios,
    subsystem_gains,
)
from .lyapunov import ErrorCovariance, UnstableFilterError, fixed_gain_error_covariance
from .riccati import RiccatiError, RiccatiSolution, solve_filter_are

__all__ = [
    "FilterDesign", "decomposed_filter", "design_filters", "evaluate_gain", "full_filter", "rms_ratios",
    "subsystem_gains", "ErrorCovariance", "UnstableFilterError", "fixed_gain_error_covariance",
    "RiccatiError", "RiccatiSolution", "solve_filter_are",
]
