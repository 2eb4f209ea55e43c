"""Exact observability/controllability analysis and the paper's conditions."""

from .observability import (
    PBHResult,
    RankResult,
    controllability,
    observability,
    observability_rank_exact,
    pbh_observability,
)
from .paper_conditions import paper_full_observable, paper_gamma, paper_pi
from .sweep import parse_values, sweep

__all__ = [
    "PBHResult", "RankResult", "controllability", "observability", "observability_rank_exact",
    "pbh_observability", "paper_full_observable", "paper_gamma", "paper_pi", "parse_values", "sweep",
]
