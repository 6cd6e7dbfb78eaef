"""Exhaustive, vectorised search over all A^H sequences."""

from __future__ import annotations

import numpy as np

from ..errors import InfeasibleError
from .base import Model, SearchMethod, SearchResult, tie_tolerance


class Exhaustive(SearchMethod):
    """Enumerate every sequence, level by level, in lexicographic order.

    Level h holds all A^h prefixes; prefix ``p`` at level h has children
    ``p * A + a`` at level h + 1, so the flat index at level H is the sequence
    read as a base-A number and the first index among tied minima is the
    lexicographically smallest sequence.  Memory and time grow as A^H.
    """

    name = "exhaustive"

    def solve(self, pose, motors, target, previous):
        m = self.model
        A, H = m.n_actions, m.horizon
        actions = np.arange(A)
        s = np.asarray(pose, dtype=float)[None, :]
        q = np.asarray(motors, dtype=float)[None, :]
        tgt = np.asarray(target, dtype=float)
        cost = np.zeros(1)
        ok = np.ones(1, dtype=bool)
        last = np.array([m.previous_index(previous)])
        for _ in range(H):
            n = s.shape[0]
            parent = np.repeat(np.arange(n), A)
            act = np.tile(actions, n)
            s = s[parent] + m.mu[act]
            q = q[parent] + m.incr[act]
            ok = ok[parent] & m.feasible(q)
            cost = cost[parent] + m.stage_cost(tgt, s, q, act, last[parent])
            last = act
        return _pick(cost, ok, A, H)


def _pick(cost: np.ndarray, ok: np.ndarray, A: int, H: int) -> SearchResult:
    if not ok.any():
        raise InfeasibleError("no action sequence keeps every motor reference inside its range")
    masked = np.where(ok, cost, np.inf)
    best = float(masked.min())
    idx = int(np.flatnonzero(masked <= best + tie_tolerance(best))[0])
    seq = tuple(int(d) for d in np.unravel_index(idx, (A,) * H))
    return SearchResult(seq, float(cost[idx]), int(cost.size))
