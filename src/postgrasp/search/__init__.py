"""Exact searches over action sequences, all with one signature.

Every method returns the sequence of least cost among the feasible sequences
of length H, ties (costs within :data:`TIE_RTOL`) going to the
lexicographically smallest sequence of action indices.
"""

from .base import TIE_RTOL, Model, SearchMethod, SearchResult, tie_tolerance
from .exhaustive import Exhaustive
from .registry import SEARCH_METHODS, make

__all__ = ["TIE_RTOL", "Model", "SearchMethod", "SearchResult", "tie_tolerance", "Exhaustive", "SEARCH_METHODS", "make_search"]


def make_search(model: Model, method: str) -> SearchMethod:
    """Build the search method ``method`` for ``model``."""
    return make(model, method)
