"""Decision latency of the planner against the naive pure-Python loop, measured in the same run.

States are taken from closed-loop episodes of the paper's 2-D task (all five
targets).  Reports medians and p99 per search method and horizon, and the ratio
of the naive loop's median to each method's median.

    python benchmarks/bench_planner.py                     # H = 1..10, every method, naive baseline at H <= 3
    python benchmarks/bench_planner.py --horizons 3 --json out.json
    python benchmarks/bench_planner.py --random-states --anytime 20 --horizons 6 10 --states 120
        # the anytime table: every state with deadline_ms = 20 and without, finished / flagged / gap

Against a previous revision of the code (no slowdown): ``benchmarks/compare.py --baseline-ref REV``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

import postgrasp as pg  # noqa: E402
from naive import NaivePlanner  # noqa: E402
from postgrasp.presets import TWO_DIM_TARGETS  # noqa: E402
from postgrasp.search.registry import METHODS  # noqa: E402


def episode_states(n: int, seed: int = 0):
    """(pose, motors, target, previous) tuples from closed-loop 2-D episodes."""
    cfg = pg.paper_config("2d")
    planner, plant = pg.Planner(cfg), pg.TablePlant(cfg)
    states = []
    trial = 0
    while len(states) < n:
        target = np.array(TWO_DIM_TARGETS[trial % len(TWO_DIM_TARGETS)])
        ep = pg.run_episode(planner, plant, target, seed=np.random.SeedSequence(seed, spawn_key=(trial,)))
        for k in range(ep.steps):
            prev = None if k == 0 else int(ep.actions[k - 1])
            states.append((ep.poses[k], ep.motors[k], target, prev))
        trial += 1
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(states), size=n, replace=False)
    return [states[i] for i in idx]


def random_states(n: int, seed: int = 0):
    """Hard states: uniform references, a target within 0.5-10° of the pose, a random previous action."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        pose = rng.uniform(-20, 20, 2)
        target = pose + rng.normal(0, [0.5, 3.0, 10.0][i % 3], 2)
        out.append((pose, rng.uniform(0, 90, 5), target, int(rng.integers(11))))
    return out


def time_calls(fn, states, repeat=1):
    """Best-of-``repeat`` wall time per state; states the search refuses (SearchError) are counted, not timed."""
    out, refused = [], 0
    for st in states:
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            try:
                fn(*st)
            except pg.SearchError:
                refused += 1
                break
            best = min(best, time.perf_counter() - t0)
        else:
            out.append(best)
    return np.array(out), refused


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--horizons", type=int, nargs="+", default=list(range(1, 11)))
    ap.add_argument("--methods", nargs="+", default=["auto", *METHODS])
    ap.add_argument("--states", type=int, default=200)
    ap.add_argument("--naive-states", type=int, default=30, help="states for the slow naive baseline")
    ap.add_argument("--naive-max-horizon", type=int, default=3, help="largest H for the naive baseline")
    ap.add_argument("--max-seconds", type=float, default=20.0, help="skip a method/horizon whose first call takes longer")
    ap.add_argument("--random-states", action="store_true",
                    help="time uniformly drawn hard states instead of closed-loop ones")
    ap.add_argument("--anytime", type=float, metavar="MS",
                    help="instead: time the auto planner on every state without and with deadline_ms = MS")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)

    states = random_states(args.states) if args.random_states else episode_states(args.states)
    if args.anytime is not None:
        return anytime(args, states)
    rows = []
    for H in args.horizons:
        cfg = pg.paper_config("2d", horizon=H)
        naive_med = None
        if H <= args.naive_max_horizon:
            naive = NaivePlanner(cfg, H)
            t, _ = time_calls(lambda p, m, tg, pv: naive.plan(p.tolist(), m.tolist(), tg.tolist(), pv),
                              states[: args.naive_states])
            naive_med = float(np.median(t))
            rows.append(dict(H=H, method="naive-python", median_us=naive_med * 1e6,
                             p99_us=float(np.percentile(t, 99)) * 1e6, ratio=1.0, peak_mb=None,
                             n=len(t)))
        for method in args.methods:
            # Peak memory: planner construction plus a few decisions, traced separately from the timing.
            tracemalloc.start()
            try:
                planner = pg.Planner(cfg, search=method)
            except pg.PostgraspError as exc:
                tracemalloc.stop()
                rows.append(dict(H=H, method=method, error=str(exc)))
                continue
            t0 = time.perf_counter()
            warm, _ = time_calls(planner.plan, states[:3])
            first = (time.perf_counter() - t0) / 3
            _, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            if first > args.max_seconds:
                rows.append(dict(H=H, method=method, error=f"a decision took {first:.1f} s; skipped"))
                continue
            n = args.states if first < 0.05 else max(5, int(args.max_seconds / max(first, 1e-6)))
            t, refused = time_calls(planner.plan, states[:n], repeat=3 if first < 0.01 else 1)
            if t.size == 0:
                rows.append(dict(H=H, method=method, error=f"refused all {refused} states (frontier limit)"))
                continue
            med = float(np.median(t))
            rows.append(dict(H=H, method=f"{method} ({planner.search.name})" if method == "auto" else method,
                             median_us=med * 1e6, p99_us=float(np.percentile(t, 99)) * 1e6,
                             ratio=(naive_med / med) if naive_med else None, peak_mb=peak / 2**20, n=len(t),
                             refused=refused))
        sys.stderr.write(f"H = {H} done\n")

    kind = "uniformly drawn hard states" if args.random_states else "states from closed-loop episodes"
    print(f"# decision latency, paper 2-D task, {kind} ({platform.processor() or platform.machine()}, "
          f"numpy {np.__version__})\n")
    print("| H | method | median (µs) | p99 (µs) | naive / method | peak memory (MB) | states |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        if "error" in r:
            print(f"| {r['H']} | {r['method']} | – | – | – | – | {r['error']} |")
            continue
        ratio = f"{r['ratio']:.0f}×" if r["ratio"] else "–"
        peak = f"{r['peak_mb']:.2f}" if r["peak_mb"] is not None else "–"
        n = f"{r['n']}" + (f" (+{r['refused']} refused: frontier limit)" if r.get("refused") else "")
        print(f"| {r['H']} | {r['method']} | {r['median_us']:.0f} | {r['p99_us']:.0f} | {ratio} | {peak} | {n} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")


def anytime(args, states) -> None:
    """Per horizon: the exact decision (no deadline) and the decision with ``deadline_ms``, on every state."""
    ms = args.anytime
    rows = []
    for H in args.horizons:
        planner = pg.Planner(pg.paper_config("2d", horizon=H))
        for st in states[:3]:
            planner.plan(*st)
        exact_t, exact_cpu, exact = [], [], []
        for st in states:  # the exact answer, every state to the end (best of 3 where fast)
            best = cpu = float("inf")
            for _ in range(3):
                t0, c0 = time.perf_counter(), time.process_time()
                plan = planner.plan(*st)
                dt = time.perf_counter() - t0
                best, cpu = min(best, dt), min(cpu, time.process_time() - c0)
                if dt > 0.01:
                    break
            exact_t.append(best)
            exact_cpu.append(cpu)
            exact.append(plan)
        timed, over, gaps, missed = [], [], [], 0
        for st, ref in zip(states, exact):
            t0 = time.perf_counter()
            plan = planner.plan(*st, deadline_ms=ms)
            dt = time.perf_counter() - t0
            timed.append(dt)
            if plan.optimal:
                assert plan.actions == ref.actions and plan.cost == ref.cost, "a finished plan differs from the exact one"
            else:
                missed += 1
                assert plan.cost >= ref.cost - 1e-9 * max(1.0, ref.cost) and plan.cost - plan.gap <= ref.cost + 1e-6
                over.append(dt * 1e3 - ms)
                gaps.append(plan.gap / max(plan.cost, 1e-12))
        e, t, cpu = np.array(exact_t) * 1e3, np.array(timed) * 1e3, np.array(exact_cpu) * 1e3
        rows.append(dict(H=H, method=planner.search.name, states=len(states), exact_p50_ms=float(np.median(e)),
                         exact_p99_ms=float(np.percentile(e, 99)), exact_max_ms=float(e.max()),
                         exact_cpu_p50_ms=float(np.median(cpu)), exact_cpu_p99_ms=float(np.percentile(cpu, 99)),
                         exact_within_ms=float(np.mean(e <= ms)), deadline_ms=ms, p50_ms=float(np.median(t)),
                         p99_ms=float(np.percentile(t, 99)), max_ms=float(t.max()),
                         optimal=float(1 - missed / len(states)), flagged=missed,
                         max_overrun_ms=max(over) if over else None, max_rel_gap=max(gaps) if gaps else None))
        sys.stderr.write(f"H = {H} done\n")
    kind = "uniformly drawn hard states" if args.random_states else "states from closed-loop episodes"
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"# anytime decisions, paper 2-D task, {kind}, search auto, deadline {ms:g} ms "
          f"({platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average {load:.1f} at the end, "
          f"numpy {np.__version__})\n")
    print("Exact: every state searched to the end (wall time, and CPU time of this process: what the search "
          "costs without the waits for a busy core).  With deadline: the same states with `deadline_ms`; "
          "a finished plan is checked equal to the exact one, a flagged one to bracket the exact cost.\n")
    print("| H | method | states | exact p50 (ms) | exact p99 (ms) | exact max (ms) | exact CPU p50 / p99 (ms) "
          "| exact within deadline | with deadline: p50 (ms) | p99 (ms) | max (ms) | proven optimal | flagged "
          "| max overrun (ms) | max gap / cost |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        over = "–" if r["max_overrun_ms"] is None else f"{r['max_overrun_ms']:.2f}"
        gap = "–" if r["max_rel_gap"] is None else f"{r['max_rel_gap']:.2%}"
        print(f"| {r['H']} | {r['method']} | {r['states']} | {r['exact_p50_ms']:.2f} | {r['exact_p99_ms']:.2f} "
              f"| {r['exact_max_ms']:.1f} | {r['exact_cpu_p50_ms']:.2f} / {r['exact_cpu_p99_ms']:.2f} "
              f"| {r['exact_within_ms']:.1%} | {r['p50_ms']:.2f} | {r['p99_ms']:.2f} "
              f"| {r['max_ms']:.2f} | {r['optimal']:.1%} | {r['flagged']} | {over} | {gap} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
