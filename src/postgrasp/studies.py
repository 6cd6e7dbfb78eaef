"""Studies beyond the paper: the horizon study (the paper's H = 1 vs 3 comparison, extended).

Seeding is the paper protocol's: trial i of target t of task g in repeat r uses
``SeedSequence(seed, spawn_key=(r, g, t, i))`` for every horizon, so horizons are
compared on the same noise (paired).
"""

from __future__ import annotations

import io
import time
from typing import Sequence

import numpy as np

from .episode import run_episode
from .experiments import TRIALS, TrialResult, TrialSpec, _planner, _stat
from .plants.table import TablePlant
from .presets import TILT_TARGETS, TWO_DIM_TARGETS

__all__ = ["horizon_specs", "horizon_summary", "horizon_markdown", "horizon_plot", "measure_latency"]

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
    planner = _planner(task, horizon, search)
    plant = TablePlant(planner.cfg)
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


def horizon_markdown(doc: dict) -> str:
    """The study as a Markdown table."""
    r = doc["repeats"]

    def cell(stat, digits=2):
        return f"{stat['mean']:.{digits}f}" + (f" ± {stat['sd']:.{digits}f}" if r > 1 else "")

    lines = [
        f"Horizon study: {doc['episodes']} episodes ({doc['trials']} trials per target, {r} repeat(s), seed {doc['seed']})",
        "",
        "| task | H | switches | steps | action energy | final error (°) | average error (°) | success | latency median (ms) | latency p99 (ms) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in doc["rows"]:
        lat = row.get("latency_ms", {})
        lines.append(
            f"| {row['task']} | {row['horizon']} | {cell(row['switches'])} | {cell(row['steps'])} | "
            f"{cell(row['action_energy'])} | {cell(row['final_error'])} | {cell(row['average_error'])} | "
            f"{100 * row['success_rate']['mean']:.1f} % | {lat.get('median', float('nan')):.3f} | "
            f"{lat.get('p99', float('nan')):.3f} |"
        )
    return "\n".join(lines) + "\n"


def horizon_plot(doc: dict) -> bytes:
    """Switches, steps and decision latency against the horizon, both tasks (PNG bytes)."""
    from .plots import _plt

    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for task, marker, color in (("tilt", "o", "C0"), ("2d", "s", "C1")):
        rows = [row for row in doc["rows"] if row["task"] == task]
        H = [row["horizon"] for row in rows]
        for ax, key, label in ((axes[0], "switches", "action switches per trial"), (axes[1], "steps", "steps to threshold")):
            mean = np.array([row[key]["mean"] for row in rows])
            sd = np.array([row[key]["sd"] for row in rows])
            ax.errorbar(H, mean, yerr=sd, marker=marker, color=color, capsize=3, label=f"{task} task")
            ax.set_ylabel(label)
        if rows and "latency_ms" in rows[0]:
            axes[2].plot(H, [row["latency_ms"]["median"] for row in rows], marker=marker, color=color,
                         label=f"{task}: median")
            axes[2].plot(H, [row["latency_ms"]["p99"] for row in rows], marker=marker, color=color, ls="--",
                         label=f"{task}: p99")
    axes[2].set_yscale("log")
    axes[2].set_ylabel("decision latency (ms)")
    for ax in axes:
        ax.set_xlabel("prediction horizon H")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title("(A) Switching", fontsize=10)
    axes[1].set_title("(B) Adjustment steps", fontsize=10)
    axes[2].set_title("(C) Decision latency (one core)", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()
