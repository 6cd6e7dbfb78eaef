"""The level search while its frontier is small, then depth-first from that frontier."""

from __future__ import annotations

from .base import Model, SearchMethod
from .dfs import DepthFirst
from .dp import action_codes
from .frontier import Frontier, level_search

#: A frontier with more entries than this is handed to the depth-first search (benchmarks/bench_planner.py).
SWITCH_AT = 16384

#: The same with a deadline: smaller levels, so that the clock is read often enough.
SWITCH_AT_DEADLINE = 512

#: A level with more survivors of the pose-only bound than this is pruned again with the tighter (costlier)
#: bound of the depth-first search.
TIGHT_ABOVE = 512


class Hybrid(SearchMethod):
    """Exact search that is level-synchronous (``dp``, or ``branch_and_bound`` for a state-dependent model)
    while the frontier holds at most :data:`SWITCH_AT` entries (:data:`SWITCH_AT_DEADLINE` with a
    deadline), and depth-first beyond.

    On states with few near-optimal sequences (the closed loop) the frontier
    stays small and the search is exactly the level search, vectorised over the
    whole frontier; where the frontier would explode (a target within a degree
    of the pose: thousands of sequences of nearly equal cost) its entries become
    the stack of :class:`~postgrasp.search.dfs.DepthFirst`, whose memory is
    bounded and whose bound counts what every remaining stage must pay.  Both
    phases compute the same costs with the same operations, and both are
    anytime: with a deadline the best sequence so far is returned, flagged,
    with its gap.
    """

    name = "hybrid"

    def __init__(self, model: Model, switch_at: int = SWITCH_AT, tight_above: int = TIGHT_ABOVE,
                 switch_at_deadline: int = SWITCH_AT_DEADLINE):
        super().__init__(model)
        self.switch_at_deadline = min(int(switch_at), int(switch_at_deadline))
        self.tight_above = int(tight_above)
        self.depth_first = DepthFirst(model)
        self.codes = action_codes(model)[0] if model.constant_table else None
        self.switch_at = int(switch_at)
        self._args = (int(switch_at), int(tight_above), int(switch_at_deadline))

    def rebind(self, model: Model) -> "Hybrid":
        return type(self)(model, *self._args)

    def solve(self, pose, motors, target, previous, margin=None, *, deadline=None, warm=None):
        def lower():
            return self.depth_first.bound.at(target, motors, margin)

        out = level_search(self.model, pose, motors, target, previous, margin, codes=self.codes, deadline=deadline,
                           warm=warm, switch_at=self.switch_at if deadline is None else self.switch_at_deadline,
                           lower=lower, lower_above=self.tight_above)
        if isinstance(out, Frontier):
            return self.depth_first.solve_from(out, motors, target, margin, deadline=deadline)
        return out
