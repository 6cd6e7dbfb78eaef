"""Branch-and-bound: level-synchronous enumeration with admissible pruning."""

from __future__ import annotations

from .base import SearchMethod
from .frontier import level_search


class BranchAndBound(SearchMethod):
    """Exact search that drops prefixes which cannot beat an upper bound.

    The upper bound is the cost of the greedy sequence; the lower bound on a
    prefix's remaining cost is
    :meth:`~postgrasp.search.base.Model.remaining_lower_bound` (the pose
    parts' bound plus the terms' constant per-stage bounds; every term is
    non-negative).  Prefixes are never merged, so the method is exact for any
    effect model; its work depends on how tight the bounds are.
    """

    name = "branch_and_bound"

    def solve(self, pose, motors, target, previous, margin=None, *, deadline=None, warm=None):
        return level_search(self.model, pose, motors, target, previous, margin, deadline=deadline, warm=warm)
