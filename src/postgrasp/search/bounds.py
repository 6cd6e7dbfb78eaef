"""A tighter admissible bound on the cost of the remaining stages: what every remaining step must pay.

:meth:`Model.remaining_lower_bound <postgrasp.search.base.Model.remaining_lower_bound>`
counts the pose error alone (plus constant floors).  :class:`RemainingBound`
adds, from the cost terms' declarations only (no term is named here):

- a *relaxed* dynamic programme over (distance to the target, last action):
  an action a shortens the Q-distance to the target by at most ρ_a (its largest
  pose change in that norm) and costs at least τ[previous, a] (the sum of the
  parts' :meth:`~postgrasp.costs.Part.transition_lower_bound`: the
  action-magnitude and switching floors).  Its value
  L_r(d, p) = min_a [w·max(0, d − ρ_a)² + τ[p, a] + L_{r−1}(max(0, d − ρ_a), a)]
  is tabulated once per planner on a grid of d and read at the grid point
  below d (L is non-decreasing in d, so that is admissible);
- per separable penalty (motor or margin), stage by stage, its least value over
  the interval each column can still reach (exact for columns no action moves;
  for other columns only when the part declares ``monotone``);
- the pose-only bound of every other pose part.

Sums of bounds on disjoint parts of the cost are admissible because every part
is non-negative; the result is also at least the pose-only bound.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from ..costs import SeparablePenalty
from .base import Model

__all__ = ["RemainingBound"]

#: Grid points of the relaxed programme's distance axis.
GRID = 2048


class RemainingBound:
    """Admissible bound on the remaining cost of prefixes, for one model.

    Parameters
    ----------
    model : Model
    """

    def __init__(self, model: Model):
        self.model = m = model
        A = m.n_actions
        cost = m.cost
        # τ: the floors of the parts that have no state-dependent bound here.
        tau = np.zeros((A + 1, A))
        for p in cost.actions + cost.pairs:
            tau += p.transition_lower_bound(A)
        for p in cost.generic:
            tau += p.transition_lower_bound(A)
        self.tau = tau
        self.pose = cost.pose[0] if cost.pose else None
        self.other_pose = list(zip(cost.pose[1:], m._max_steps[1:]))
        if self.pose is not None:
            self.max_step = m._max_steps[0]
            if m.constant_table:
                Q = self.pose.Q
                rho = np.sqrt(np.maximum(np.einsum("ad,de,ae->a", m.mu, Q, m.mu), 0.0))
            else:
                rho = np.full(A, self.max_step)
            self.rho = np.minimum(rho, self.max_step)
            #: (D, A): Qμ_aᵀ, the progress of each action along the error direction (constant tables only)
            self.progress = np.ascontiguousarray(self.pose.Q @ m.mu.T) if m.constant_table else None
        self.separable = []
        for p in cost.motors + cost.margins:
            self._add_separable(p)

    def _add_separable(self, part: SeparablePenalty) -> None:
        m = self.model
        if part.source == "motors":
            steps = m.step * m.sigma
            clip = (m.range.lower, m.range.upper)
        else:
            if m.nu is None:
                return
            steps, clip = m.nu, (-np.inf, np.inf)
        cols = np.arange(steps.shape[1]) if part.columns is None else part.columns
        up = np.maximum(steps[:, cols].max(axis=0), 0.0)
        down = np.maximum(-steps[:, cols].min(axis=0), 0.0)
        keep = np.ones(cols.size, dtype=bool) if part.monotone else (up == 0) & (down == 0)
        if not keep.any():
            return
        pos = slice(None) if keep.all() else np.flatnonzero(keep)  # positions among the part's columns
        qlo = np.broadcast_to(part.quiet_lower, (cols.size,))[pos]
        qhi = np.broadcast_to(part.quiet_upper, (cols.size,))[pos]
        self.separable.append((part, cols[pos], pos, up[pos], down[pos], qlo, qhi, clip))

    @cached_property
    def table(self) -> tuple[np.ndarray, float]:
        """The relaxed programme: ``T[r, k, p]`` ≤ L_r(kΔ, p) for r = 0..H, and Δ."""
        m = self.model
        A, H = m.n_actions, m.horizon
        w = self.pose.weight
        span = max(float(self.rho.max()), 1e-9) * (H + 1)
        delta = span / (GRID - 1)
        d = delta * np.arange(GRID)
        T = np.zeros((H + 1, GRID, A + 1))
        after = np.maximum(0.0, d[:, None] - self.rho[None, :])  # (K, A)
        stage = w * after * after  # (K, A)
        idx = np.minimum((after / delta).astype(np.int64), GRID - 1)  # grid point at or below
        # a distance past the grid end reads the last point: admissible (L is non-decreasing)
        # stage[k, a] + τ[p, a] per action: (K, A+1), the same for every r
        base = [np.ascontiguousarray(stage[:, a])[:, None] + self.tau[:, a][None, :] for a in range(A)]
        idx_a = [np.ascontiguousarray(idx[:, a]) for a in range(A)]
        for r in range(1, H + 1):
            prevT = np.ascontiguousarray(T[r - 1].T)  # (A+1, K)
            # T[r][k, p] = min_a (stage[k, a] + τ[p, a]) + nxt[k, a]: a running minimum over the actions
            # (elementwise over (K, A+1) slabs: a reduction along the short action axis is much slower)
            out = T[r]
            for a in range(A):
                nxt = prevT[a][idx_a[a]]  # (K,): L_{r-1}(after_a, a)
                tot = base[a] + nxt[:, None]  # (K, A+1)
                if a == 0:
                    out[...] = tot
                else:
                    np.minimum(out, tot, out=out)
        return T, delta

    def at(self, target, motors, margin=None) -> "StateBound":
        """The bound for the prefixes of one decision (observed motors ``motors``, margins ``margin``)."""
        return StateBound(self, target, motors, margin)


class StateBound:
    """:class:`RemainingBound` specialised to one decision: ``bound(poses, motors, last, remaining, margins)``.

    Per separable column, what can be settled once per decision is: a column no
    action moves costs the same at every stage (a constant per stage); a
    column whose whole reachable range over the horizon stays inside its quiet
    interval costs nothing; only the other columns are evaluated per prefix.
    """

    def __init__(self, rb: RemainingBound, target, motors, margin):
        m = rb.model
        H = m.horizon
        self.rb, self.target = rb, target
        self.per_stage = float(rb.tau[:-1].min())
        self.live = []
        if rb.pose is not None:
            self.T, self.delta = rb.table
            self.far = self.delta * (self.T.shape[1] - 1)
            self.steps = [np.arange(1, r + 1, dtype=float)[None, :] for r in range(H + 1)]
        for part, cols, pos, up, down, qlo, qhi, (lo, hi) in rb.separable:
            src = motors if part.source == "motors" else margin
            if src is None:
                continue
            x0 = np.asarray(src, dtype=float)[cols]
            fixed = (up == 0) & (down == 0)
            idx = np.arange(cols.size) if isinstance(pos, slice) else pos
            if fixed.any():
                self.per_stage += part.weight * float(part.penalty(x0[fixed][None, :], idx[fixed]).sum())
            a = np.maximum(x0 - H * down, lo)
            b = np.minimum(x0 + H * up, hi)
            moving = ~fixed & ((a < qlo) | (b > qhi))
            if moving.any():
                k = np.flatnonzero(moving)
                i = [np.arange(1, r + 1, dtype=float)[None, :, None] for r in range(H + 1)]  # (1, r, 1)
                reach = [(j * down[k], j * up[k]) for j in i]  # per remaining r: how far down / up, stage by stage
                self.live.append((part, cols[k], idx[k], up[k], down[k], qlo[k], qhi[k], lo, hi,
                                  k.size == cols.size and isinstance(pos, slice), reach))

    def _directional(self, err, dist, remaining: int) -> np.ndarray:
        """The pose part's bound along the error's own direction u = e/‖e‖_Q, plus the constant floors.

        ‖e_j‖_Q ≥ ⟨u, e_j⟩_Q ≥ ‖e‖_Q − j·p*, with p* = max_a ⟨u, μ_a⟩_Q the
        fastest progress any action makes along u (Cauchy–Schwarz); usually
        much less than max_a ‖μ_a‖_Q when no action points at the target.
        """
        rb = self.rb
        p = np.maximum((err @ rb.progress).max(axis=1), 0.0) / np.maximum(dist, 1e-300)  # 0 where dist = 0
        gap = np.maximum(0.0, dist[:, None] - p[:, None] * self.steps[remaining])
        return rb.pose.weight * np.einsum("nj,nj->n", gap, gap) + remaining * float(rb.tau[:-1].min())

    def __call__(self, poses, motors, last, remaining: int, margins=None) -> np.ndarray:
        """Bound on the cost of the ``remaining`` stages after prefixes, shape (N,).

        Parameters
        ----------
        poses : ndarray, shape (N, D)
            ŝ at the end of each prefix.
        motors : ndarray, shape (N, M)
            m̂ at the end of each prefix.
        last : ndarray of int, shape (N,)
            The prefix's last action (−1: none).
        remaining : int
        margins : ndarray, shape (N, K), optional
            ĝ at the end of each prefix (with a margin model).
        """
        rb, target = self.rb, self.target
        N = poses.shape[0]
        if remaining <= 0:
            return np.zeros(N)
        if rb.pose is not None:
            err = target - poses
            if rb.pose.identity:
                dist = np.sqrt(np.einsum("nd,nd->n", err, err))
            else:
                dist = np.sqrt(np.maximum(np.einsum("nd,de,ne->n", err, rb.pose.Q, err), 0.0))
            k = (dist * (1.0 / self.delta)).astype(np.int64)
            if dist.max() >= self.far:  # past the grid: the pose-only bound is tighter there
                np.minimum(k, self.T.shape[1] - 1, out=k)
                out = np.maximum(self.T[remaining][k, last], rb.pose.remaining_lower_bound(
                    target, poses, remaining, rb.max_step) + remaining * float(rb.tau[:-1].min()))
            else:
                out = self.T[remaining][k, last]
            if rb.progress is not None:
                out = np.maximum(out, self._directional(err, dist, remaining))
            if self.per_stage:
                out = out + remaining * (self.per_stage - float(rb.tau[:-1].min()))
        else:
            out = np.full(N, remaining * self.per_stage)
        for part, r in rb.other_pose:
            out = out + part.remaining_lower_bound(target, poses, remaining, r)
        if self.live:
            for part, cols, idx, up, down, qlo, qhi, lo, hi, whole, reach in self.live:
                src = motors if part.source == "motors" else margins
                x0 = src[:, cols][:, None, :]  # (N, 1, C)
                a = np.maximum(x0 - reach[remaining][0], lo)
                b = np.minimum(x0 + reach[remaining][1], hi)
                # the reachable point nearest the quiet interval (x0 lies in [a, b])
                x = np.minimum(np.maximum(np.minimum(np.maximum(x0, qlo), qhi), a), b)
                pen = part.penalty(x, slice(None) if whole else idx)
                out = out + part.weight * pen.sum(axis=(1, 2))
        return out
