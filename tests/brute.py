"""A plain brute-force reference planner, written independently of postgrasp.

It enumerates every sequence with itertools.product and evaluates the cost of
DESIGN.md, "The method, exactly", with scalar Python arithmetic.
"""

from __future__ import annotations

import itertools

TIE_RTOL = 1e-9


def kernel_margin(grasp, motors):
    """ν(m_k) of a state-dependent margin model, (A, K) nested lists: Gaussian-kernel weights relative to the
    nearest anchor, normalised, times each anchor's per-action changes (frozen over the horizon)."""
    import math

    anchors = grasp.margin_anchors.tolist()
    eff = grasp.margin_anchor_effect.tolist()
    b = grasp.margin_bandwidth
    d2 = [sum((x - y) ** 2 for x, y in zip(row, motors)) for row in anchors]
    w = [math.exp(-0.5 * (d - min(d2)) / (b * b)) for d in d2]
    total = sum(w)
    A, K = len(eff[0]), len(eff[0][0])
    return [[sum(w[n] * eff[n][a][k] for n in range(len(w))) / total for k in range(K)] for a in range(A)]


def sequence_cost(cfg, pose, motors, target, seq, previous, margin=None):
    """Cost of ``seq`` or None if infeasible."""
    sigma = cfg.actions.sigma.tolist()
    mu = cfg.effects.mu.tolist()
    step = cfg.actions.step
    lo, hi, c = cfg.motors.lower, cfg.motors.upper, cfg.motors.margin
    Q = cfg.task.Q.tolist()
    w = cfg.weights
    support = list(cfg.grasp.support)
    floor = cfg.grasp.floor.tolist()
    D, M = len(pose), len(motors)
    s = list(pose)
    csum = [0.0] * M
    total = 0.0
    prev = previous
    nu = cfg.grasp.margin_effect.tolist() if (cfg.grasp.predictive and margin is not None) else None
    if nu is not None and cfg.grasp.margin_anchors is not None:
        nu = kernel_margin(cfg.grasp, motors)
    gmin = None if nu is None else cfg.grasp.margin_min.tolist()
    gscale = None if nu is None else cfg.grasp.margin_scale.tolist()
    g = None if nu is None else [float(v) for v in margin]
    jac = None if cfg.effects.jacobian is None else cfg.effects.jacobian.tolist()
    ref = None if cfg.effects.reference is None else cfg.effects.reference.tolist()
    for a in seq:
        if jac is None:
            s = [s[d] + mu[a][d] for d in range(D)]
        else:  # state-dependent effects, at the references before the action
            before = [motors[j] + step * csum[j] for j in range(M)]
            s = [s[d] + mu[a][d] + sum(jac[a][d][j] * (before[j] - ref[j]) for j in range(M)) for d in range(D)]
        csum = [csum[j] + sigma[a][j] for j in range(M)]
        m = [motors[j] + step * csum[j] for j in range(M)]  # m̂_h = m_k + δ Σσ, as defined
        if any(v < lo or v > hi for v in m):
            return None
        e = [target[d] - s[d] for d in range(D)]
        total += w.pose * sum(e[i] * Q[i][j] * e[j] for i in range(D) for j in range(D))
        total += w.magnitude * sum(x * x for x in sigma[a])
        lim = 0.0
        for v in m:
            lim += (max(0.0, lo + c - v) / c) ** 2 + (max(0.0, v - (hi - c)) / c) ** 2
        total += w.limit * lim
        total += w.stability * sum((max(0.0, floor[i] - m[j]) / step) ** 2 for i, j in enumerate(support))
        if nu is not None:  # predictive grasp margin: ĝ = g + Σν
            g = [g[k] + nu[a][k] for k in range(len(g))]
            total += w.stability * sum((max(0.0, gmin[k] - g[k]) / gscale[k]) ** 2 for k in range(len(g)))
        if prev is not None:
            total += w.switching * sum((sigma[a][j] - sigma[prev][j]) ** 2 for j in range(M))
        prev = a
    return total


def brute_plan(cfg, pose, motors, target, previous, horizon=None, margin=None):
    """(best sequence, best cost) or None when nothing is feasible."""
    H = cfg.horizon if horizon is None else horizon
    A = cfg.actions.n_actions
    costs = []
    for seq in itertools.product(range(A), repeat=H):
        J = sequence_cost(cfg, pose, motors, target, seq, previous, margin)
        if J is not None:
            costs.append((J, seq))
    if not costs:
        return None
    best = min(J for J, _ in costs)
    tol = TIE_RTOL * max(1.0, abs(best))
    tied = [seq for J, seq in costs if J <= best + tol]
    return min(tied), best
