"""Level-synchronous search with pruning, shared by branch-and-bound and dynamic programming.

The frontier at depth h holds prefixes (or merged states) in the
lexicographic order of their best prefixes.  Expanding every frontier entry by
every action in index order keeps that order, so the first entry among tied
minima is always the lexicographically smallest sequence.

Pruning: a child whose prefix cost plus an admissible bound on its remaining
cost exceeds an upper bound U on the optimum (plus the tie tolerance) cannot be
optimal or tied with the optimum, and is dropped.  All cost terms are
non-negative, so the bound of :meth:`Model.remaining_lower_bound` is admissible.
"""

from __future__ import annotations

import numpy as np

from ..errors import SearchError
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
) -> SearchResult:
    """Search all sequences of length ``model.horizon``.

    Parameters
    ----------
    codes : ndarray of int64, shape (A,), optional
        When given, prefixes whose summed codes and last action agree are merged
        (dynamic programming over net action counts); the codes must encode
        the action's net effect exactly (see :mod:`postgrasp.search.dp`).
    """
    m = model
    A, H = m.n_actions, m.horizon
    acts = np.arange(A)
    upper = m.greedy_bound(pose, motors, target, previous, margin)
    limit = upper + tie_tolerance(upper) if np.isfinite(upper) else np.inf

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
    for h in range(H):
        S = G.shape[0]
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
        if np.isfinite(limit):
            keep = Gn + m.remaining_lower_bound(target, sn, H - h - 1) <= limit
            par, act, sn, cn, Gn, gn = par[keep], act[keep], sn[keep], cn[keep], Gn[keep], gn[keep]
        if Gn.shape[0] == 0:
            # Every child is infeasible (with a finite bound the optimum always survives).
            _infeasible()
        if codes is not None:
            kn = key[par] + codes[act]
            if Gn.shape[0] > MERGE_ABOVE:  # merging pays off only on larger frontiers; both are exact
                chosen = _merge(kn * A + act, Gn)
                par, act, sn, cn, Gn, kn = par[chosen], act[chosen], sn[chosen], cn[chosen], Gn[chosen], kn[chosen]
                gn = gn[chosen]
            key = kn
        s, c, G, last, g = sn, cn, Gn, act, gn
        parents.append(par)
        actions.append(act)
    best = idx = pick_first_min(G)
    seq = []
    for h in range(H - 1, -1, -1):
        seq.append(int(actions[h][idx]))
        idx = int(parents[h][idx])
    return SearchResult(tuple(reversed(seq)), float(G[best]), nodes)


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
