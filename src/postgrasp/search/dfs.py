"""Depth-first branch-and-bound: memory-bounded, anytime, exact.

The search keeps a stack instead of a level-synchronous frontier, so its
memory grows with H·A, not with the number of near-optimal prefixes.  A node
is expanded by evaluating its A children in one vectorised stage-cost call
(the same operations as the level searches, so the same costs to the bit);
the children that can still beat the incumbent are pushed in increasing order
of prefix cost plus bound, so the most promising one is searched first.

- Incumbent: the better of the greedy sequence and the warm start (the
  previous plan shifted by one, completed greedily), from the first
  microseconds.
- Bound: :class:`~postgrasp.search.bounds.RemainingBound` (the per-stage floors
  of every term and the relaxed pose programme).
- Merging: under a constant effect table, prefixes of the same depth with the
  same net action counts and last action reach the same state and have the
  same future (see :mod:`postgrasp.search.dp`); a prefix is dropped when such
  a prefix already seen is cheaper by more than the tie tolerance, or no more
  expensive and lexicographically smaller.
- Ties: every leaf within the tie tolerance of the best cost so far is kept;
  the answer is the lexicographically smallest leaf within the tolerance of the
  final best, as for every other method.
- Deadline: the clock is read before every expansion; once past, the incumbent
  is returned with ``optimal = False`` and ``gap`` = its cost minus the least
  bound on the stack (every unexplored sequence descends from a stacked node).
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import DeadlineError, InfeasibleError
from .base import Model, SearchMethod, SearchResult, tie_tolerance
from .bounds import RemainingBound
from .dp import action_codes

__all__ = ["DepthFirst"]

#: Expansions (batches) between two reads of the clock: a read costs well under 1 % of an expansion.
CLOCK_EVERY = 1

#: Nodes of the same depth on top of the stack expanded together in one vectorised pass (benchmarks/).
BATCH = 8


class DepthFirst(SearchMethod):
    """Exact depth-first branch-and-bound with merging, for any effect model (merging: constant tables only)."""

    name = "depth_first"

    def __init__(self, model: Model, batch: int = None):
        super().__init__(model)
        self.batch = BATCH if batch is None else int(batch)
        self.bound = RemainingBound(model)
        if self.bound.pose is not None:
            self.bound.table  # built now (milliseconds at H = 10), not inside the first decision's deadline
        self.codes = None
        if model.constant_table:
            codes, _ = action_codes(model)
            self.codes = [int(c) for c in codes]

    def rebind(self, model: Model) -> "DepthFirst":
        return type(self)(model, batch=self.batch)

    def solve(self, pose, motors, target, previous, margin=None, *, deadline=None, warm=None):
        m = self.model
        upper, incumbent = m.incumbent(pose, motors, target, previous, margin, warm, deadline)
        bound = self.bound.at(target, motors, margin)
        use_margin = m.nu is not None and margin is not None
        prev0 = m.previous_index(previous)
        gz = np.zeros(m.nu.shape[1]) if use_margin else None
        root_f = float(bound(pose[None, :], motors[None, :], np.array([prev0]), m.horizon,
                             (margin + gz)[None, :] if use_margin else None)[0])
        stack = [[root_f, 0.0, 0, pose, np.zeros(m.n_motors), gz, prev0, 0, ()]]
        return self._run(stack, bound, upper, incumbent, 0, motors, target, margin, deadline)

    def solve_from(self, frontier, motors, target, margin=None, *, deadline=None) -> SearchResult:
        """Continue the search from a level search's :class:`~postgrasp.search.frontier.Frontier`."""
        m = self.model
        fr = frontier
        bound = self.bound.at(target, motors, margin)
        use_margin = m.nu is not None and margin is not None and fr.gsum is not None
        q = motors + m.step * fr.csum
        f = fr.cost + bound(fr.poses, q, fr.last, m.horizon - fr.depth, margin + fr.gsum if use_margin else None)
        limit = fr.upper + tie_tolerance(fr.upper)
        live = np.flatnonzero(f <= limit)
        live = live[np.argsort(f[live], kind="stable")[::-1]]  # popped in increasing f, then level order
        merge = self.codes is not None
        stack = [[float(f[i]), float(fr.cost[i]), fr.depth, fr.poses[i], fr.csum[i],
                  fr.gsum[i] if use_margin else None, int(fr.last[i]), int(fr.key[i]) if merge else 0,
                  tuple(int(a) for a in fr.prefixes[i])] for i in live]
        return self._run(stack, bound, fr.upper, fr.incumbent, fr.nodes, motors, target, margin, deadline)

    def _run(self, stack, bound, upper, incumbent, nodes, motors, target, margin, deadline) -> SearchResult:
        m = self.model
        A, H = m.n_actions, m.horizon
        acts = np.arange(A)
        use_margin = m.nu is not None and margin is not None
        codes = self.codes
        sigma, mu, nu, step = m.sigma, m.mu, m.nu, m.step
        constant = m.constant_table
        clock = time.perf_counter
        zeros_a = np.zeros(A, dtype=np.int64)

        best = upper
        limit = best + tie_tolerance(best) if np.isfinite(best) else np.inf
        leaves = [(upper, tuple(incumbent))] if np.isfinite(upper) else []
        seen: list[dict] = [dict() for _ in range(H + 1)]
        # node: [f, G, depth, pose, Σσ, Σν, last, code, prefix]; f = inf marks a node dropped by merging
        expansions = 0
        K = self.batch
        while stack:
            node = stack.pop()
            if node[0] > limit:
                continue
            expansions += 1
            if deadline is not None and expansions % CLOCK_EVERY == 0 and clock() > deadline:
                stack.append(node)
                return self._stopped(best, leaves, stack, limit, nodes)
            h = node[2]
            batch = [node]
            while stack and len(batch) < K and stack[-1][2] == h:  # the next siblings (or cousins) on top
                other = stack.pop()
                if other[0] <= limit:
                    batch.append(other)
            k = len(batch)
            if k == 1:
                par = zeros_a
                act = acts
                G = np.array([node[1]])
                S, C = node[3][None, :], node[4][None, :]
                Gs = node[5][None, :] if use_margin else None
                L = np.full(A, node[6])
            else:
                par = np.repeat(np.arange(k), A)
                act = np.tile(acts, k)
                G = np.array([n[1] for n in batch])
                S, C = np.array([n[3] for n in batch]), np.array([n[4] for n in batch])
                Gs = np.array([n[5] for n in batch]) if use_margin else None
                L = np.array([n[6] for n in batch])[par]
            cn = C[par] + sigma[act]
            qn = motors + step * cn
            ok = m.feasible(qn)
            if not ok.all():
                par, act, cn, qn, L = par[ok], act[ok], cn[ok], qn[ok], L[ok]
                if act.shape[0] == 0:
                    continue
            sn = S[par] + (mu[act] if constant else m.delta(motors + step * C[par], act))
            gn = Gs[par] + nu[act] if use_margin else None
            gm = margin + gn if use_margin else None
            Gn = G[par] + m.stage_cost(target, sn, qn, act, L, gm)
            nodes += act.shape[0]
            if h + 1 == H:
                for i in np.flatnonzero(Gn <= limit):
                    J = float(Gn[i])
                    leaves.append((J, batch[par[i]][8] + (int(act[i]),)))
                    if J < best:
                        best = J
                        limit = best + tie_tolerance(best)
                continue
            fn = Gn + bound(sn, qn, act, H - h - 1, gm)
            keep = np.flatnonzero(fn <= limit)
            if keep.shape[0] == 0:
                continue
            keep = keep[np.argsort(fn[keep], kind="stable")[::-1]]  # pushed last = popped first: least f, lowest index
            table = seen[h + 1]
            tol = tie_tolerance(best) if np.isfinite(best) else 0.0
            fl, Gl, al, pl = fn.tolist(), Gn.tolist(), act.tolist(), par.tolist()
            for i in keep.tolist():
                a, p = al[i], batch[pl[i]]
                child = [fl[i], Gl[i], h + 1, sn[i], cn[i], None if gn is None else gn[i], a, 0, p[8] + (a,)]
                if codes is not None:
                    ck = p[7] + codes[a]
                    child[7] = ck
                    key = (ck, a)
                    other = table.get(key)
                    if other is not None:
                        Go = other[1]
                        if Go <= child[1] and (child[1] - Go > tol or other[8] < child[8]):
                            continue  # dominated by a prefix already seen: same future, no better
                        if child[1] < Go and (Go - child[1] > tol or child[8] < other[8]):
                            other[0] = np.inf  # the one seen before is dominated: drop it if still stacked
                            table[key] = child
                    else:
                        table[key] = child
                stack.append(child)
        if not leaves:
            raise InfeasibleError("no action sequence keeps every motor reference inside its range")
        cut = best + tie_tolerance(best)
        seq = min(q for J, q in leaves if J <= cut)
        cost = next(J for J, q in leaves if q == seq and J <= cut)
        return SearchResult(seq, float(cost), nodes)

    @staticmethod
    def _stopped(best, leaves, stack, limit, nodes) -> SearchResult:
        if not leaves:
            raise DeadlineError("the decision deadline passed before any feasible action sequence was found")
        cut = best + tie_tolerance(best)
        seq = min(q for J, q in leaves if J <= cut)
        cost = next(J for J, q in leaves if q == seq and J <= cut)
        open_f = [n[0] for n in stack if n[0] <= limit]
        lower = min([cost] + open_f)
        return SearchResult(seq, float(cost), nodes, optimal=False, gap=float(cost) - lower)
