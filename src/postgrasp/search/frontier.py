"""Level-synchronous search with pruning, shared by branch-and-bound and dynamic programming.

The frontier at depth h holds prefixes (or merged states) in the
lexicographic order of their best prefixes.  Expanding every frontier entry by
every action in index order keeps that order, so the first entry among tied
minima is always the lexicographically smallest sequence.

Pruning: a child whose prefix cost plus an admissible bound on its remaining
cost exceeds an upper bound U on the optimum (plus the tie tolerance) cannot be
optimal or tied with the optimum, and is dropped.  All cost terms are
non-negative, so the bound of :meth:`Model.remaining_lower_bound` is admissible.

With a deadline, the clock is read before each level; once it has passed, or
when the level would end past it (forecast from the CPU time per entry of the
level before, :func:`_forecast`), or when the frontier limit is reached, the
incumbent is returned with ``optimal = False`` and the gap to the least bound
of the frontier.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import DeadlineError, SearchError
from .base import TIE_RTOL, Model, SearchResult, pick_first_min, tie_tolerance

#: Largest frontier expansion (prefixes x actions) a level may create: about 80 bytes each.
MAX_CHILDREN = 3_000_000

#: Frontiers up to this size are not merged (the merge costs more than it saves); see benchmarks/.
MERGE_ABOVE = 128


def level_search(
    model: Model,
    pose: np.ndarray,
    motors: np.ndarray,
    target: np.ndarray,
    previous: int | None,
    margin: np.ndarray | None = None,
    *,
    codes: np.ndarray | None = None,
    deadline: float | None = None,
    warm=None,
    switch_at: int | None = None,
    lower=None,
    lower_above: int = 0,
) -> "SearchResult | Frontier":
    """Search all sequences of length ``model.horizon``.

    Parameters
    ----------
    codes : ndarray of int64, shape (A,), optional
        When given, prefixes whose summed codes and last action agree are merged
        (dynamic programming over net action counts); the codes must encode
        the action's net effect exactly (see :mod:`postgrasp.search.dp`).
    deadline : float, optional
        A :func:`time.perf_counter` time: stop then with the incumbent.
    warm : sequence of int, optional
        A sequence to start the incumbent from (see :meth:`Model.incumbent`).
    switch_at : int, optional
        When a level's frontier holds more entries than this, stop and return
        it as a :class:`Frontier` (for a depth-first search to continue from).
    lower : callable, optional
        ``lower()`` makes (on first need) ``bound(poses, motors, last, remaining, margins)``
        (a :class:`~postgrasp.search.bounds.StateBound`): a level whose children
        are pruned with :meth:`Model.remaining_lower_bound` to more than
        ``lower_above`` survivors is pruned again with it.
    """
    m = model
    A, H = m.n_actions, m.horizon
    acts = np.arange(A)
    upper, incumbent = m.incumbent(pose, motors, target, previous, margin, warm, deadline)
    limit = upper + tie_tolerance(upper) if math.isfinite(upper) else np.inf
    bounded = math.isfinite(limit)

    s = pose[None, :]
    c = np.zeros((1, m.n_motors))  # cumulative normalised increments Σσ: m̂ = m + δ Σσ (the definition)
    use_margin = m.nu is not None and margin is not None
    g = np.zeros((1, m.nu.shape[1] if use_margin else 0))  # cumulative margin changes Σν
    G = np.zeros(1)
    last = np.array([m.previous_index(previous)])
    key = np.zeros(1, dtype=np.int64)
    parents: list[np.ndarray] = []
    actions: list[np.ndarray] = []
    nodes = 0
    track = deadline is not None and bounded  # keep the frontier's bounds for the gap

    tight = None
    bound = m.remaining_lower_bound(target, s, H) if track else np.zeros(1)
    last_level = None  # (CPU seconds, entries) of the level before: the next one's forecast
    for h in range(H):
        S = G.shape[0]
        if deadline is not None:
            cpu = time.thread_time()
            if time.perf_counter() + _forecast(last_level, S) > deadline or S * A > MAX_CHILDREN:
                return _stopped(upper, incumbent, G + bound, nodes)
        if switch_at is not None and S > switch_at and bounded:
            return Frontier(h, s, c, g if use_margin else None, G, last, key, _prefixes(parents, actions, S),
                            upper, tuple(incumbent), nodes)
        if S * A > MAX_CHILDREN:
            raise SearchError(
                f"the search frontier at depth {h + 1} of {H} would hold {S * A:,} prefixes "
                f"(limit {MAX_CHILDREN:,}); this state has too many near-optimal sequences for an exact search "
                "at this horizon: use a shorter horizon" + ("" if codes is not None else ', or search = "dp"')
            )
        par = np.repeat(np.arange(S), A)
        act = np.tile(acts, S)
        cn = c[par] + m.sigma[act]
        qn = motors + m.step * cn
        ok = m.feasible(qn)
        par, act, qn, cn = par[ok], act[ok], qn[ok], cn[ok]
        sn = s[par] + (m.mu[act] if m.constant_table else m.delta(motors + m.step * c[par], act))
        gn = g[par] + m.nu[act] if use_margin else g[par]
        Gn = G[par] + m.stage_cost(target, sn, qn, act, last[par], margin + gn if use_margin else None)
        nodes += Gn.shape[0]
        if bounded:
            lb = m.remaining_lower_bound(target, sn, H - h - 1)
            keep = Gn + lb <= limit
            par, act, sn, cn, Gn, gn = par[keep], act[keep], sn[keep], cn[keep], Gn[keep], gn[keep]
            if track:
                lb = lb[keep]
            if lower is not None and Gn.shape[0] > lower_above:  # the weak bound pruned too little
                qn = qn[keep]
                tight = tight or lower()
                lt = tight(sn, qn, act, H - h - 1, margin + gn if use_margin else None)
                keep = Gn + lt <= limit
                par, act, sn, cn, Gn, gn = par[keep], act[keep], sn[keep], cn[keep], Gn[keep], gn[keep]
                if track:
                    lb = np.maximum(lb, lt)[keep]
        if Gn.shape[0] == 0:
            # Every child is infeasible (with a finite bound the optimum always survives).
            _infeasible()
        if codes is not None:
            kn = key[par] + codes[act]
            if Gn.shape[0] > MERGE_ABOVE:  # merging pays off only on larger frontiers; both are exact
                chosen = _merge(kn * A + act, Gn)
                par, act, sn, cn, Gn, kn = par[chosen], act[chosen], sn[chosen], cn[chosen], Gn[chosen], kn[chosen]
                gn = gn[chosen]
                if track:
                    lb = lb[chosen]
            key = kn
        if deadline is not None:
            last_level = (time.thread_time() - cpu, S)
        s, c, G, last, g = sn, cn, Gn, act, gn
        if track:
            bound = lb
        parents.append(par)
        actions.append(act)
    best = idx = pick_first_min(G)
    seq = []
    for h in range(H - 1, -1, -1):
        seq.append(int(actions[h][idx]))
        idx = int(parents[h][idx])
    return SearchResult(tuple(reversed(seq)), float(G[best]), nodes)


@dataclass(frozen=True)
class Frontier:
    """A level of the search handed over to another search: S entries at depth ``depth``."""

    depth: int
    poses: np.ndarray  # (S, D)
    csum: np.ndarray  # (S, M): Σσ
    gsum: np.ndarray | None  # (S, K): Σν, with a margin model
    cost: np.ndarray  # (S,): prefix costs
    last: np.ndarray  # (S,)
    key: np.ndarray  # (S,): summed action codes (0 without merging)
    prefixes: np.ndarray  # (S, depth)
    upper: float
    incumbent: tuple
    nodes: int


def _prefixes(parents: list, actions: list, S: int) -> np.ndarray:
    """The prefix of each of the S frontier entries, shape (S, depth)."""
    out = np.empty((S, len(actions)), dtype=np.int64)
    idx = np.arange(S)
    for h in range(len(actions) - 1, -1, -1):
        out[:, h] = actions[h][idx]
        idx = parents[h][idx]
    return out


def _forecast(last_level: tuple[float, int] | None, entries: int) -> float:
    """Seconds a level of ``entries`` will take: the CPU time of the level before, per entry.

    Never below that level's time (a level's fixed cost: the NumPy calls of bounds and costs);
    CPU time, so that a level during which the process waited for a core does not inflate it.
    A level forecast to end past the deadline is not started: the search stops by the deadline
    instead of one level after it.
    """
    if last_level is None:
        return 0.0
    seconds, before = last_level
    return seconds * max(1.0, entries / max(before, 1))


def _stopped(upper: float, incumbent: tuple, open_bounds: np.ndarray, nodes: int) -> SearchResult:
    """The anytime answer at a deadline: the incumbent, its gap to the least bound still open."""
    if not np.isfinite(upper):
        raise DeadlineError("the decision deadline passed before any feasible action sequence was found")
    lower = min(upper, float(open_bounds.min())) if open_bounds.size else upper
    return SearchResult(tuple(incumbent), float(upper), nodes, optimal=False, gap=upper - lower)


def _merge(group: np.ndarray, cost: np.ndarray) -> np.ndarray:
    """Indices (ascending) of the entry kept per group: the first within the tie tolerance of the group's minimum."""
    order = np.argsort(group, kind="stable")
    gs = group[order]
    cs = cost[order]
    new = np.empty(gs.shape[0], dtype=bool)
    new[0] = True
    np.not_equal(gs[1:], gs[:-1], out=new[1:])
    starts = np.flatnonzero(new)
    gmin = np.minimum.reduceat(cs, starts)
    gid = np.cumsum(new) - 1
    bound = gmin + TIE_RTOL * np.maximum(1.0, np.abs(gmin))
    pos = np.where(cs <= bound[gid], np.arange(gs.shape[0]), gs.shape[0])
    first = np.minimum.reduceat(pos, starts)
    return np.sort(order[first])


def _infeasible():
    from ..errors import InfeasibleError

    raise InfeasibleError("no action sequence keeps every motor reference inside its range")
