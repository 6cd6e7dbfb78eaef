"""The naive baseline: a pure-Python loop over itertools.product (no numpy in the loop)."""

from __future__ import annotations

import itertools


class NaivePlanner:
    """Evaluate every sequence one by one with scalar Python arithmetic."""

    def __init__(self, cfg, horizon):
        self.H = horizon
        self.A = cfg.actions.n_actions
        self.sigma = cfg.actions.sigma.tolist()
        self.mu = cfg.effects.mu.tolist()
        self.step = cfg.actions.step
        self.lo, self.hi, self.c = cfg.motors.lower, cfg.motors.upper, cfg.motors.margin
        self.w = cfg.weights
        self.support = list(cfg.grasp.support)
        self.floor = cfg.grasp.floor.tolist()

    def plan(self, pose, motors, target, previous):
        sigma, mu, w, step = self.sigma, self.mu, self.w, self.step
        lo, hi, c = self.lo, self.hi, self.c
        D, M = len(pose), len(motors)
        best, best_seq = float("inf"), None
        for seq in itertools.product(range(self.A), repeat=self.H):
            s = list(pose)
            csum = [0.0] * M
            J = 0.0
            prev = previous
            ok = True
            for a in seq:
                s = [s[d] + mu[a][d] for d in range(D)]
                csum = [csum[j] + sigma[a][j] for j in range(M)]
                m = [motors[j] + step * csum[j] for j in range(M)]
                if any(v < lo or v > hi for v in m):
                    ok = False
                    break
                J += w.pose * sum((target[d] - s[d]) ** 2 for d in range(D))
                J += w.magnitude * sum(x * x for x in sigma[a])
                J += w.limit * sum((max(0.0, lo + c - v) / c) ** 2 + (max(0.0, v - (hi - c)) / c) ** 2 for v in m)
                J += w.stability * sum((max(0.0, self.floor[i] - m[j]) / step) ** 2 for i, j in enumerate(self.support))
                if prev is not None:
                    J += w.switching * sum((sigma[a][j] - sigma[prev][j]) ** 2 for j in range(M))
                prev = a
            if ok and J < best - 1e-9 * max(1.0, abs(best)):
                best, best_seq = J, seq
        return best_seq, best
