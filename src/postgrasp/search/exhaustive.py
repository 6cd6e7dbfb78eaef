"""Exhaustive, vectorised search over all A^H sequences."""

from __future__ import annotations

import numpy as np

from ..errors import SearchError
from .base import Model, SearchMethod, SearchResult, pick_first_min

#: Largest number of sequences the exhaustive search will enumerate.
MAX_SEQUENCES = 500_000


def _check_size(model: Model, advice: str) -> None:
    """Refuse (SearchError) to enumerate more than :data:`MAX_SEQUENCES` sequences."""
    A, H = model.n_actions, model.horizon
    n = A**H
    if n > MAX_SEQUENCES:
        raise SearchError(
            f"exhaustive search at H = {H} would enumerate {A}^{H} = {n:,} sequences "
            f"(limit {MAX_SEQUENCES:,}); use {advice}"
        )


class Exhaustive(SearchMethod):
    """Enumerate every sequence of length H and take the cheapest feasible one.

    Sequences are held in lexicographic order (flat index = the sequence read
    as a base-A number), so the first index among tied minima is the
    lexicographically smallest sequence.

    Under a constant effect table everything that does not depend on the
    observed state is computed once per planner: the cumulative effect sums
    S1 = Σ_h Σ_{j<h} μ_{a_j} and S2 = Σ_h ‖Σ_{j<h} μ_{a_j}‖²_Q, the magnitude and
    the inner switching costs, and the cumulative motor increments.  With
    e = s_d − s_k the pose error of every sequence is then the affine function
    λ_e (H‖e‖²_Q − 2 eᵀQ S1 + S2), and the motor-limit and grasp terms are
    evaluated only for motors that can come within their margin during the
    horizon.  Memory and set-up time grow as A^H; above :data:`MAX_SEQUENCES`
    sequences it refuses with :class:`~postgrasp.errors.SearchError`.
    """

    name = "exhaustive"

    def __init__(self, model: Model):
        super().__init__(model)
        if not model.constant_table:
            raise SearchError("the precomputed exhaustive search needs a constant effect table")
        _check_size(model, 'search = "dp", "branch_and_bound" or "auto"')
        self._prepare()

    def _prepare(self) -> None:
        m = self.model
        A, H, M = m.n_actions, m.horizon, m.n_motors
        w = m.weights
        N = A**H
        seqs = np.empty((N, H), dtype=np.int64)
        idx = np.arange(N)
        for h in range(H):
            seqs[:, h] = (idx // A ** (H - 1 - h)) % A
        cm = np.cumsum(m.mu[seqs], axis=1)  # (N, H, D): Σ_{j<=h} μ
        self.S1T = np.ascontiguousarray(cm.sum(axis=1).T)  # (D, N): Σ_h Σ_{j<=h} μ
        S2 = np.einsum("nhd,de,nhe->n", cm, m.Q, cm)
        sig2 = np.einsum("am,am->a", m.sigma, m.sigma)
        mag = w.magnitude * sig2[seqs].sum(axis=1)
        sw = m.terms[4].table  # (A+1, A), row -1 = no previous
        inner = np.zeros(N)
        for h in range(1, H):
            inner += sw[seqs[:, h - 1], seqs[:, h]]
        self.static = w.pose * S2 + mag + inner
        self.first_switch = sw  # + sw[prev, a_0]
        cs = np.cumsum(m.sigma[seqs], axis=1)  # (N, H, M) normalised cumulative increments
        # Per motor, the distinct trajectories m̂_{1..H} - m_k over all sequences (few: at most
        # 3^H for σ in {-1, 0, 1}) and each sequence's trajectory index.
        self.trajectories: list[np.ndarray] = []
        self.trajectory_of: list[np.ndarray] = []
        for j in range(M):
            col = np.ascontiguousarray(m.step * cs[:, :, j])
            uniq, inv = np.unique(col, axis=0, return_inverse=True)
            self.trajectories.append(uniq)  # (T_j, H)
            self.trajectory_of.append(inv.reshape(-1))  # (N,)
        self.reach = (
            np.array([t.min() for t in self.trajectories]),
            np.array([t.max() for t in self.trajectories]),
        )
        self.block = N // A
        self.H = H
        mt = m.terms
        self.limit_term, self.grasp_term = mt[2], mt[3]
        self.floors = dict(zip(mt[3].support.tolist(), mt[3].floor.tolist()))
        # Predictive margin: cumulative changes Σ_{j<=h} ν_{a_j} per sequence, (N, H, K).
        if m.nu is not None:
            self.margin_steps = np.cumsum(m.nu[seqs], axis=1)
            self.margin_reach = self.margin_steps.min(axis=(0, 1))
        else:
            self.margin_steps = None

    # -------------------------------------------------------------- per state

    # Row b of the batch computation and the single-state computation perform the same
    # IEEE operations in the same order (scalars in Python floats, arrays elementwise), so a
    # batch result equals the single-state result to the bit, whatever the batch size.

    def _cost_single(self, pose, motors, target, previous, margin=None) -> np.ndarray:
        m = self.model
        w = m.weights
        e = [float(target[d]) - float(pose[d]) for d in range(pose.shape[0])]
        D = len(e)
        qe = []
        for d in range(D):
            acc = 0.0
            for k in range(D):
                acc = acc + float(m.Q[d, k]) * e[k]
            qe.append(acc)
        eqe = 0.0
        for d in range(D):
            eqe = eqe + e[d] * qe[d]
        cost = self.static + w.pose * self.H * eqe
        for d in range(D):
            cost = cost - (2.0 * w.pose * qe[d]) * self.S1T[d]
        prev = m.previous_index(previous)
        if prev >= 0:
            cost.reshape(m.n_actions, self.block)[...] += self.first_switch[prev][:, None]
        self._add_motor_terms(cost, motors)
        self._add_margin_terms(cost, margin)
        return cost

    def _cost_batch(self, poses, motors, targets, previous, margins=None) -> np.ndarray:
        m = self.model
        w = m.weights
        B, D = poses.shape
        e = targets - poses
        qe = np.zeros((B, D))
        for d in range(D):
            acc = np.zeros(B)
            for k in range(D):
                acc = acc + float(m.Q[d, k]) * e[:, k]
            qe[:, d] = acc
        eqe = np.zeros(B)
        for d in range(D):
            eqe = eqe + e[:, d] * qe[:, d]
        cost = self.static[None, :] + (w.pose * self.H * eqe)[:, None]
        for d in range(D):
            cost = cost - (2.0 * w.pose * qe[:, d])[:, None] * self.S1T[d][None, :]
        for b in range(B):
            prev = m.previous_index(previous[b])
            if prev >= 0:
                cost[b].reshape(m.n_actions, self.block)[...] += self.first_switch[prev][:, None]
            self._add_motor_terms(cost[b], motors[b])
            self._add_margin_terms(cost[b], None if margins is None else margins[b])
        return cost

    def _add_margin_terms(self, cost: np.ndarray, margin) -> None:
        """Add the predictive grasp-margin part of P_stab in place (when it can be non-zero)."""
        if self.margin_steps is None or margin is None:
            return
        gr = self.grasp_term
        if gr.weight == 0 or not np.any(np.asarray(margin) + self.margin_reach < gr.margin_min):
            return
        x = np.asarray(margin)[None, None, :] + self.margin_steps  # (N, H, K)
        short = np.maximum(0.0, gr.margin_min - x) / gr.margin_scale
        cost += gr.weight * (short * short).sum(axis=(1, 2))

    def _add_motor_terms(self, cost: np.ndarray, motors: np.ndarray) -> None:
        """Add P_lim, P_stab and infeasibility (inf) in place, for motors that can reach a margin."""
        m = self.model
        lo_r, hi_r = self.reach
        lim, gr = self.limit_term, self.grasp_term
        for j in range(m.n_motors):
            mj = float(motors[j])
            low, high = mj + lo_r[j], mj + hi_r[j]
            limit_active = lim.weight > 0 and (low < lim.low or high > lim.high)
            feas_active = low < m.lower or high > m.upper
            floor = self.floors.get(j)
            grasp_active = floor is not None and gr.weight > 0 and low < floor
            if not (limit_active or feas_active or grasp_active):
                continue
            x = mj + self.trajectories[j]  # (T_j, H)
            pen = np.zeros(x.shape[0])
            if limit_active:
                under = np.maximum(0.0, lim.low - x) / lim.margin
                over = np.maximum(0.0, x - lim.high) / lim.margin
                pen += lim.weight * ((under * under).sum(axis=1) + (over * over).sum(axis=1))
            if grasp_active:
                short = np.maximum(0.0, floor - x) / gr.step
                pen += gr.weight * (short * short).sum(axis=1)
            if feas_active:
                pen[np.any((x < m.lower) | (x > m.upper), axis=1)] = np.inf
            cost += pen[self.trajectory_of[j]]

    def _result(self, cost: np.ndarray) -> SearchResult:
        idx = pick_first_min(cost)
        A, H = self.model.n_actions, self.H
        seq = tuple(int((idx // A ** (H - 1 - h)) % A) for h in range(H))
        return SearchResult(seq, float(cost[idx]), int(cost.size))

    def solve(self, pose, motors, target, previous, margin=None):
        return self._result(self._cost_single(pose, motors, target, previous, margin))

    def solve_batch(self, poses, motors, targets, previous, margins=None):
        cost = self._cost_batch(np.asarray(poses), np.asarray(motors), np.asarray(targets), list(previous), margins)
        return [self._result(row) for row in cost]


class LevelExhaustive(SearchMethod):
    """Enumerate every sequence level by level (no precomputation; any effect model).

    Level h holds all A^h prefixes in lexicographic order; prefix ``p`` has
    children ``p * A + a``.  This is the plainest vectorised enumeration; it
    is what ``"exhaustive"`` means for a state-dependent effect model.
    """

    name = "exhaustive"

    def __init__(self, model: Model):
        super().__init__(model)
        _check_size(model, 'search = "branch_and_bound" or "auto"')

    def solve(self, pose, motors, target, previous, margin=None):
        m = self.model
        A, H = m.n_actions, m.horizon
        actions = np.arange(A)
        s = np.asarray(pose, dtype=float)[None, :]
        c = np.zeros((1, m.n_motors))
        use_margin = m.nu is not None and margin is not None
        g = np.zeros((1, m.nu.shape[1] if use_margin else 0))
        cost = np.zeros(1)
        ok = np.ones(1, dtype=bool)
        last = np.array([m.previous_index(previous)])
        for _ in range(H):
            n = s.shape[0]
            parent = np.repeat(np.arange(n), A)
            act = np.tile(actions, n)
            s = s[parent] + m.delta(motors + m.step * c[parent], act)
            c = c[parent] + m.sigma[act]
            g = g[parent] + m.nu[act] if use_margin else g[parent]
            q = motors + m.step * c
            ok = ok[parent] & m.feasible(q)
            cost = cost[parent] + m.stage_cost(target, s, q, act, last[parent], margin + g if use_margin else None)
            last = act
        cost = np.where(ok, cost, np.inf)
        idx = pick_first_min(cost)
        seq = tuple(int(d) for d in np.unravel_index(idx, (A,) * H))
        return SearchResult(seq, float(cost[idx]), int(cost.size))
