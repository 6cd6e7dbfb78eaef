"""Studies beyond the paper: the horizon study (the paper's H = 1 vs 3 comparison, extended).

The study's specs, its decision-latency measurement and its summary document
live here; the document's Markdown is :func:`postgrasp.io.results.horizon_study_markdown`
and its figure :func:`postgrasp.plots.horizon_study_png`.

Seeding is the paper protocol's: trial i of target t of task g in repeat r uses
``SeedSequence(seed, spawn_key=(r, g, t, i))`` for every horizon, so horizons are
compared on the same noise (paired).
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np

from .episode import run_episode
from .experiments import TRIALS, _stat
from .plants import make_plant
from .presets import TILT_TARGETS, TWO_DIM_TARGETS
from .trials import TrialResult, TrialSpec, paper_trial_config, planner_for

__all__ = ["horizon_specs", "horizon_summary", "measure_latency"]

TASKS = (("tilt", 0, TILT_TARGETS), ("2d", 1, TWO_DIM_TARGETS))
STUDY_METRICS = ("switches", "steps", "action_energy", "final_error", "average_error", "success_rate")


def horizon_specs(
    horizons: Sequence[int], repeats: int, seed: int, trials: int = TRIALS, search: str = "auto"
) -> list[TrialSpec]:
    """Every trial of the horizon study: both tasks, the paper's targets, each horizon."""
    specs = []
    for r in range(repeats):
        for task, g, targets in TASKS:
            for t, target in enumerate(targets):
                for i in range(trials):
                    for H in horizons:
                        specs.append(TrialSpec(task, int(H), target, seed, (r, g, t, i), task, search))
    return specs


def measure_latency(task: str, horizon: int, search: str, seed: int, episodes: int = 6) -> np.ndarray:
    """Single-decision wall times (s) on closed-loop episodes of the task, one decision at a time."""
    planner = planner_for(paper_trial_config(task, horizon, search))
    plant = make_plant(planner.cfg)
    targets = TILT_TARGETS if task == "tilt" else TWO_DIM_TARGETS
    out = []
    for e in range(episodes):
        ep = run_episode(planner, plant, targets[e % len(targets)], seed=np.random.SeedSequence(seed, spawn_key=(99, e)))
        for k in range(ep.steps):
            prev = None if k == 0 else int(ep.actions[k - 1])
            t0 = time.perf_counter()
            planner.plan(ep.poses[k], ep.motors[k], ep.target, prev)
            out.append(time.perf_counter() - t0)
    return np.array(out)


def horizon_summary(
    results: Sequence[TrialResult], horizons: Sequence[int], repeats: int, seed: int, trials: int,
    latencies: dict | None = None,
) -> dict:
    """The study's document: per task and horizon, metrics (mean/sd across repeats) and latency."""
    by: dict[tuple, list[dict]] = {}
    for res in results:
        s = res.spec
        by.setdefault((s.task, s.horizon, s.repeat), []).append(res.metrics)
    rows = []
    for task, _, _ in TASKS:
        for H in horizons:
            row: dict = {"task": task, "horizon": int(H)}
            for name in STUDY_METRICS:
                key = "success" if name == "success_rate" else name
                row[name] = _stat(np.mean([float(m[key]) for m in by[(task, H, r)]]) for r in range(repeats))
            if latencies is not None:
                lat = latencies[(task, H)]
                row["latency_ms"] = {
                    "median": float(np.median(lat) * 1e3),
                    "p99": float(np.percentile(lat, 99) * 1e3),
                    "decisions": int(lat.size),
                }
            rows.append(row)
    return {
        "study": "horizon",
        "horizons": [int(h) for h in horizons],
        "repeats": repeats,
        "seed": seed,
        "trials": trials,
        "episodes": len(results),
        "rows": rows,
    }


#: Names that moved (the study's Markdown to io.results, its figure to plots), still importable from here.
_MOVED = {"horizon_markdown": ("io.results", "horizon_study_markdown"), "horizon_plot": ("plots", "horizon_study_png")}


def __getattr__(name: str):
    if name in _MOVED:
        import importlib

        module, attr = _MOVED[name]
        return getattr(importlib.import_module(f"{__package__}.{module}"), attr)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
