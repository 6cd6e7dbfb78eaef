"""The per-decision cost of online learning, against the decision itself, measured in one run.

On the states of closed-loop episodes of the paper's 2-D task (a mirrored truth, the default learner
``optimistic``, or ``--method``),
each decision is timed in parts:

- ``learn``: the model update from the executed step plus the table for the next decision
  (``EffectModel.observe`` + ``EffectModel.table``);
- ``rebuild``: the planner for that table (``Planner.with_effects``: what the search precomputes);
- ``plan``: the decision on the new table (the learning planner's search);
- baselines in the same run: the fixed-table decision with the default search (exhaustive at H = 3)
  on the same states, and the learning planner's decision alone.

Medians over all decisions; the ratio ``(learn + rebuild) / plan`` is the bar of issue 12 (≤ 0.20).
Two learning planners are measured: the default (``auto``: at H ≤ 4 the exhaustive search, rebound to
each new table, :meth:`Planner.with_effects`) and branch-and-bound (nothing to rebuild but the model,
a slower decision); the last line compares a whole online step with the fixed-table decision.

    python benchmarks/bench_adapt.py [--horizon 3] [--episodes 40] [--method thompson] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import postgrasp as pg
from postgrasp.adapt import OnlineSpec, make_learner


def measure(horizon: int, episodes: int, seed: int, search: str | None = None, method: str = "optimistic") -> dict:
    cfg = pg.paper_config("2d").replace(horizon=horizon, online=OnlineSpec(method=method))
    truth = cfg.effects.mu * np.array([1.0, -1.0])
    fixed = pg.Planner(cfg)
    start = fixed if search is None else pg.Planner(cfg, search=search)
    targets = [(4, 8), (5, -8), (-5, 8), (6, 0), (0, 12), (-12, 0), (10, 5), (-10, -8)]
    parts = {"learn": [], "rebuild": [], "plan": [], "fixed_plan": []}
    for e in range(episodes):
        plant = pg.TablePlant(cfg, effects=truth)
        obs = plant.reset(seed=seed + e)
        model = make_learner(cfg)
        model.reset(seed=seed + e)
        planner, prev, first = start, None, True
        target = np.array(targets[e % len(targets)], dtype=float)
        for _ in range(cfg.task.max_steps):
            if np.linalg.norm(target - obs.pose) < cfg.task.threshold:
                break
            learning, first = not first, False  # the first decision plans on the prior
            t0 = time.perf_counter()
            fixed.plan(obs.pose, obs.motors, target, prev)
            t1 = time.perf_counter()
            plan = planner.plan(obs.pose, obs.motors, target, prev)
            t2 = time.perf_counter()
            nxt = plant.apply(plan.first)
            t3 = time.perf_counter()
            model.observe(plan.first, obs.motors, nxt.pose - obs.pose)
            mu = model.table(error=target - nxt.pose)
            t4 = time.perf_counter()
            planner = planner.with_effects(mu)
            t5 = time.perf_counter()
            parts["fixed_plan"].append(t1 - t0)
            if learning:
                parts["plan"].append(t2 - t1)
            parts["learn"].append(t4 - t3)
            parts["rebuild"].append(t5 - t4)
            obs, prev = nxt, plan.first
    med = {k: float(np.median(v)) * 1e6 for k, v in parts.items()}
    return {
        "horizon": horizon,
        "search": planner.search.name,
        "decisions": len(parts["learn"]),
        "median_us": med,
        "overhead_over_plan": (med["learn"] + med["rebuild"]) / med["plan"],
        "online_step_over_fixed_step": (med["learn"] + med["rebuild"] + med["plan"]) / med["fixed_plan"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizon", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--method", default="optimistic", help="the learner (default optimistic, as --online)")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    out = []
    for search in (None, "branch_and_bound"):
        res = measure(args.horizon, args.episodes, args.seed, search, args.method)
        out.append(res)
        m = res["median_us"]
        print(f"H = {res['horizon']}, learning planner's search: {res['search']}"
              f"{' (auto)' if search is None else ''}, {res['decisions']} decisions (medians, µs):")
        print(f"  learn (update + table)  {m['learn']:8.1f}")
        print(f"  rebuild the planner     {m['rebuild']:8.1f}")
        print(f"  plan (learning planner) {m['plan']:8.1f}")
        print(f"  plan (fixed table, default search) {m['fixed_plan']:8.1f}")
        print(f"  (learn + rebuild) / plan = {res['overhead_over_plan']:.3f}")
        print(f"  online step (learn + rebuild + plan) / fixed decision = {res['online_step_over_fixed_step']:.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
