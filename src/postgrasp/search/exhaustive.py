"""Exhaustive, vectorised search over all A^H sequences."""

from __future__ import annotations

import copy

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
    observed state is computed once per planner, part by part of the cost
    terms (:class:`~postgrasp.costs.StageCost`): the cumulative effect sums
    S1 = Σ_h Σ_{j<h} μ_{a_j} and, per pose part, S2 = Σ_h ‖Σ_{j<h} μ_{a_j}‖²_Q;
    the action parts and the inner stages of the pair parts; per motor the
    distinct reference trajectories.  With e = s_d − s_k a pose part's cost is
    then the affine function λ (H‖e‖²_Q − 2 eᵀQ S1 + S2); a motor part is
    evaluated only for motors whose reachable range leaves its quiet interval,
    feasibility only for motors that can leave the motor range; parts of no
    known kind are evaluated on all N·H stages.  Memory and set-up time grow
    as A^H; above :data:`MAX_SEQUENCES` sequences it refuses with
    :class:`~postgrasp.errors.SearchError`.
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
        cost = m.cost
        A, H, M = m.n_actions, m.horizon, m.n_motors
        N = A**H
        seqs = np.empty((N, H), dtype=np.int64)
        idx = np.arange(N)
        for h in range(H):
            seqs[:, h] = (idx // A ** (H - 1 - h)) % A
        self._columns = [np.ascontiguousarray(seqs[:, h]) for h in range(H)]
        # The parts that do not depend on the effect table, kept for rebind(); summed after the pose parts.
        fixed = [p.table[seqs].sum(axis=1) for p in cost.actions]
        first = None
        for p in cost.pairs:
            inner = np.zeros(N)
            for h in range(1, H):
                inner += p.table[seqs[:, h - 1], seqs[:, h]]
            fixed.append(inner)
            first = p.table if first is None else first + p.table
        self._fixed_static = fixed
        self.first_pair = first  # (A+1, A): + first_pair[prev, a_0]
        self.first_if_none = first is not None and bool(np.any(first[-1]))
        self.generic = cost.generic
        self._prepare_effects()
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
        self.reach_lo = [float(t.min()) for t in self.trajectories]
        self.reach_hi = [float(t.max()) for t in self.trajectories]
        # Per motor: the motor parts touching it (part, position, quiet interval), and a gate:
        # a motor whose reachable range stays inside every quiet interval and inside the motor
        # range (where contains() is true for any tolerance >= 0) adds exactly nothing.
        rng = m.range
        self.motor_parts: list[list] = [[] for _ in range(M)]
        for p in cost.motors:
            cols = range(M) if p.columns is None else p.columns.tolist()
            for k, j in enumerate(cols):
                k = j if p.columns is None else k
                self.motor_parts[j].append((p, k, *p.quiet(k)))
        self.safe = (rng.lower, rng.upper)
        self.gate_lo = [max([rng.lower] + [q[2] for q in parts]) for parts in self.motor_parts]
        self.gate_hi = [min([rng.upper] + [q[3] for q in parts]) for parts in self.motor_parts]
        self.block = N // A
        self.H = H
        self._prepare_margin()
        # Parts of no known kind: every stage of every sequence, evaluated per state.
        if self.generic:
            self.g_motors = m.step * cs  # m̂_{h+1} - m_k
            self.g_actions = seqs.reshape(-1)
            self.g_previous = np.empty_like(seqs)
            self.g_previous[:, 1:] = seqs[:, :-1]

    def _prepare_margin(self) -> None:
        """What the margin model ν determines: the cumulative changes Σ_{j<=h} ν_{a_j} per sequence, (N, H, K)."""
        m = self.model
        cost = m.cost
        seqs = np.stack(self._columns, axis=1)
        self.margin_steps = None if m.nu is None else np.cumsum(m.nu[seqs], axis=1)
        self.margin_parts = []
        if self.margin_steps is not None:
            for p in cost.margins:
                steps = self.margin_steps if p.columns is None else np.ascontiguousarray(self.margin_steps[..., p.columns])
                n = steps.shape[2]
                qlo = np.broadcast_to(p.quiet_lower, (n,))
                qhi = np.broadcast_to(p.quiet_upper, (n,))
                cols = slice(None) if p.columns is None else p.columns
                self.margin_parts.append((p, cols, steps, steps.min(axis=(0, 1)), steps.max(axis=(0, 1)),
                                          qlo, qhi, bool(np.isfinite(qhi).any())))

    def _prepare_effects(self) -> None:
        """What the effect table determines: S1, the pose parts' S2, their sum with the fixed parts.

        Stage by stage and axis by axis on contiguous (N,) arrays (a cumulative sum along the short
        H axis of an (N, H, D) array, or a fancy-indexed gather, is several times slower):
        c_h = c_{h−1} + μ_{a_h}, S1 = Σ_h c_h and S2 = Σ_h Σ_d (c_h Q)_d c_{h,d}.
        """
        m = self.model
        cost = m.cost
        D = m.n_axes
        muT = [np.ascontiguousarray(m.mu[:, d]) for d in range(D)]
        c = [np.take(muT[d], self._columns[0]) for d in range(D)]  # c_0, per axis d: (N,)
        cms = [c]
        for col in self._columns[1:]:
            c = [c[d] + np.take(muT[d], col) for d in range(D)]
            cms.append(c)
        S1 = cms[0]
        for c in cms[1:]:
            S1 = [S1[d] + c[d] for d in range(D)]
        self.S1T = np.ascontiguousarray(np.stack(S1))  # (D, N): Σ_h Σ_{j<=h} μ
        #: (λ, Q as nested lists) of each pose part
        self.quads = [(p.weight, p.Q.tolist()) for p in cost.pose]
        static = []
        for w, Q in self.quads:
            s2 = None
            for c in cms:
                for d in range(D):
                    cq = None  # (c Q)_d = Σ_e c_e Q_ed
                    for e in range(D):
                        if Q[e][d] != 0.0:
                            cq = Q[e][d] * c[e] if cq is None else cq + Q[e][d] * c[e]
                    if cq is not None:
                        s2 = cq * c[d] if s2 is None else s2 + cq * c[d]
            static.append(w * s2 if s2 is not None else np.zeros(self._columns[0].shape[0]))
        static += self._fixed_static
        self.static = static[0] if static else np.zeros(self._columns[0].shape[0])
        for part in static[1:]:
            self.static = self.static + part
        if self.generic:
            self.g_pose = np.stack([np.stack(c, axis=1) for c in cms], axis=1)  # (N, H, D): ŝ_{h+1} - s_k

    def rebind(self, model: Model) -> "Exhaustive":
        """This search for ``model``, which differs from :attr:`model` in its constant effect table and/or
        its constant margin model only.

        Only what they determine is computed again (S1, S2 and the static sum;
        the cumulative margin changes), in the same order as a new search: the
        same costs to the bit.
        """
        if not model.constant_table:
            raise SearchError("the precomputed exhaustive search needs a constant effect table")
        out = copy.copy(self)
        out.model = model
        if model.mu is not self.model.mu:
            out._prepare_effects()
        if model.nu is not self.model.nu:
            out._prepare_margin()
        return out

    # -------------------------------------------------------------- per state

    # Row b of the batch computation and the single-state computation perform the same
    # IEEE operations in the same order (scalars in Python floats, arrays elementwise), so a
    # batch result equals the single-state result to the bit, whatever the batch size.

    def _cost_single(self, pose, motors, target, previous, margin=None) -> np.ndarray:
        D = pose.shape[0]
        e = [float(target[d]) - float(pose[d]) for d in range(D)]
        cost = None
        for w, Q in self.quads:
            qe = []
            for d in range(D):
                acc = 0.0
                for k in range(D):
                    acc = acc + Q[d][k] * e[k]
                qe.append(acc)
            eqe = 0.0
            for d in range(D):
                eqe = eqe + e[d] * qe[d]
            c = (self.static if cost is None else cost) + w * self.H * eqe
            for d in range(D):
                c = c - (2.0 * w * qe[d]) * self.S1T[d]
            cost = c
        if cost is None:
            cost = self.static.copy()
        self._add_state_terms(cost, pose, motors, target, previous, margin)
        return cost

    def _cost_batch(self, poses, motors, targets, previous, margins=None) -> np.ndarray:
        B, D = poses.shape
        e = targets - poses
        cost = None
        for w, Q in self.quads:
            qe = np.zeros((B, D))
            for d in range(D):
                acc = np.zeros(B)
                for k in range(D):
                    acc = acc + Q[d][k] * e[:, k]
                qe[:, d] = acc
            eqe = np.zeros(B)
            for d in range(D):
                eqe = eqe + e[:, d] * qe[:, d]
            c = (self.static[None, :] if cost is None else cost) + (w * self.H * eqe)[:, None]
            for d in range(D):
                c = c - (2.0 * w * qe[:, d])[:, None] * self.S1T[d][None, :]
            cost = c
        if cost is None:
            cost = np.repeat(self.static[None, :], B, axis=0)
        for b in range(B):
            self._add_state_terms(cost[b], poses[b], motors[b], targets[b], previous[b],
                                  None if margins is None else margins[b])
        return cost

    def _add_state_terms(self, cost, pose, motors, target, previous, margin) -> None:
        """Add, in place, everything that depends on more than the pose error e."""
        prev = self.model.previous_index(previous)
        if self.first_pair is not None and (prev >= 0 or self.first_if_none):
            cost.reshape(self.model.n_actions, self.block)[...] += self.first_pair[prev][:, None]
        self._add_motor_terms(cost, motors)
        self._add_margin_terms(cost, margin)
        if self.generic:
            self._add_generic_terms(cost, pose, motors, target, prev, margin)

    def _add_margin_terms(self, cost: np.ndarray, margin) -> None:
        """Add the margin parts in place (when the margins can leave a quiet interval)."""
        if margin is None or not self.margin_parts:
            return
        g = np.asarray(margin)
        for p, cols, steps, lo_r, hi_r, qlo, qhi, upper in self.margin_parts:
            g0 = g[cols]
            if not (np.any(g0 + lo_r < qlo) or (upper and np.any(g0 + hi_r > qhi))):
                continue
            x = g0[None, None, :] + steps  # (N, H, K)
            cost += p.weight * p.penalty(x, slice(None)).sum(axis=(1, 2))

    def _add_motor_terms(self, cost: np.ndarray, motors: np.ndarray) -> None:
        """Add the motor parts and infeasibility (inf) in place, for motors that can leave a quiet interval."""
        rng = self.model.range
        safe_lo, safe_hi = self.safe
        for j in range(len(self.trajectories)):
            mj = float(motors[j])
            low, high = mj + self.reach_lo[j], mj + self.reach_hi[j]
            if low >= self.gate_lo[j] and high <= self.gate_hi[j]:
                continue
            x = mj + self.trajectories[j]  # (T_j, H)
            pen = np.zeros(x.shape[0])
            for p, k, qlo, qhi in self.motor_parts[j]:
                if low < qlo or high > qhi:
                    pen += p.weight * p.penalty(x, k).sum(axis=1)
            if low < safe_lo or high > safe_hi:
                pen[~rng.contains(x)] = np.inf
            cost += pen[self.trajectory_of[j]]

    def _add_generic_terms(self, cost, pose, motors, target, prev, margin) -> None:
        """Add the parts of no known kind, evaluated on all N·H stages."""
        N, H = self.g_previous.shape
        P = (pose + self.g_pose).reshape(N * H, -1)
        Mo = (motors + self.g_motors).reshape(N * H, -1)
        pv = self.g_previous.copy()
        pv[:, 0] = prev
        G = None
        if margin is not None and self.margin_steps is not None:
            G = (np.asarray(margin) + self.margin_steps).reshape(N * H, -1)
        for t in self.generic:
            c = t.stage(target, P, Mo, self.g_actions, pv.reshape(-1), G)
            cost += c.reshape(N, H).sum(axis=1)

    def _result(self, cost: np.ndarray) -> SearchResult:
        idx = pick_first_min(cost)
        A, H = self.model.n_actions, self.H
        seq = tuple(int((idx // A ** (H - 1 - h)) % A) for h in range(H))
        return SearchResult(seq, float(cost[idx]), int(cost.size))

    def solve(self, pose, motors, target, previous, margin=None, *, deadline=None, warm=None):
        # One vectorised pass of bounded size (MAX_SEQUENCES): it always finishes, so the deadline is not checked.
        return self._result(self._cost_single(pose, motors, target, previous, margin))

    def solve_batch(self, poses, motors, targets, previous, margins=None, *, deadline=None, warm=None):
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

    def solve(self, pose, motors, target, previous, margin=None, *, deadline=None, warm=None):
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
