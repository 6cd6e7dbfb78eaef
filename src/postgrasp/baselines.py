"""Baselines side by side: what a user would otherwise pick instead of the paper's planner.

``postgrasp study baselines`` runs, on the same targets and the same plant
noise (trial i of target t in repeat r draws from
``SeedSequence(seed, spawn_key=(r, 0, t, i))`` for every baseline, so the
comparison is paired):

======================= ===========================================================
``random``              a uniformly random feasible action
``greedy``              the planner at H = 1
``planner``             the planner at H = 3 (the paper's method)
``planner_best``        the planner at the best horizon of the horizon study
``resolved_rate``       continuous resolved-rate control: Δm = J⁺ (s_d − s), limited to δ
``nearest_rate``        the same Δm, executed as the nearest feasible action
``online``              the planner with online adaptation (Thompson)
======================= ===========================================================

(:mod:`postgrasp.policies` defines the policies.)  The specs run on the
executors (``--workers``, ``--executor ray``), resumable from ``trials.jsonl``;
:func:`baseline_summary` aggregates them (mean ± sd across repeats of the
per-repeat means), :func:`baselines_markdown` and :func:`baselines_png`
write the table and the figure.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .experiments import _stat
from .presets import default_targets
from .problem import Config
from .trials import TrialResult, TrialSpec

__all__ = ["Baseline", "BEST_HORIZON", "BASELINE_METRICS", "baselines", "baseline_specs", "baseline_summary",
           "baselines_markdown", "baselines_png"]

#: The horizon with the fewest switches in the 2-D task of the horizon study
#: (docs/results/horizon/horizon_study.md: 3.09 ± 0.06 at H = 4 against 3.10 ± 0.07 at H = 3).
BEST_HORIZON = 4

#: What the comparison reports, per target and overall.
BASELINE_METRICS = ("success_rate", "steps", "final_error", "average_error", "action_energy", "switches")
_LABELS = {"success_rate": "success", "steps": "steps", "final_error": "final error (°)",
           "average_error": "average error (°)", "action_energy": "action energy", "switches": "switches"}


@dataclass(frozen=True)
class Baseline:
    """One contender: a name, a label, the policy and the horizon it plans with."""

    name: str
    label: str
    policy: str
    horizon: int


def baselines(best_horizon: int = BEST_HORIZON, online: bool = True) -> list[Baseline]:
    """The contenders in table order (``online``: with the planner that learns online)."""
    out = [
        Baseline("random", "random feasible", "random", 3),
        Baseline("greedy", "greedy (H = 1)", "planner", 1),
        Baseline("planner", "planner (H = 3, the paper)", "planner", 3),
    ]
    if best_horizon != 3:
        out.append(Baseline("planner_best", f"planner (H = {best_horizon}, best of the horizon study)", "planner",
                            best_horizon))
    out += [
        Baseline("resolved_rate", "resolved-rate (continuous)", "resolved_rate", 3),
        Baseline("nearest_rate", "resolved-rate, nearest action", "nearest_rate", 3),
    ]
    if online:
        out.append(Baseline("online", "planner + online (thompson)", "planner+online:thompson", 3))
    return out


def baseline_specs(cfg: Config, contenders: Sequence[Baseline], targets, trials: int, repeats: int,
                   seed: int) -> list[TrialSpec]:
    """Every trial: each contender on each target, ``trials`` times, ``repeats`` times (paired noise)."""
    configs = {b.horizon: cfg.replace(horizon=b.horizon) for b in contenders}
    specs = []
    for r in range(repeats):
        for t, target in enumerate(targets):
            for i in range(trials):
                for b in contenders:
                    specs.append(TrialSpec.of(configs[b.horizon], target, seed, (r, 0, t, i), group=b.name,
                                              task=cfg.name, policy=b.policy))
    return specs


def study_targets(cfg: Config) -> tuple:
    """The paper's targets on the table plant, the reachable ones on the MuJoCo hand."""
    return default_targets(cfg.n_axes, cfg.plant.kind)


def baseline_summary(results: Sequence[TrialResult], contenders: Sequence[Baseline], targets, repeats: int,
                     seed: int, trials: int, cfg: Config) -> dict:
    """The study's document: per contender, overall and per target, each metric's mean ± sd across repeats."""
    by: dict[tuple, list[dict]] = {}
    for res in results:
        s = res.spec
        by.setdefault((s.group, s.target, s.repeat), []).append(res.metrics)
    targets = [tuple(float(v) for v in t) for t in targets]

    def cell(name: str, metric: str, tlist) -> dict:
        key = "success" if metric == "success_rate" else metric
        return _stat(np.mean([float(m[key]) for t in tlist for m in by[(name, t, r)]]) for r in range(repeats))

    rows = []
    for b in contenders:
        row = {"name": b.name, "label": b.label, "policy": b.policy, "horizon": b.horizon,
               "overall": {m: cell(b.name, m, targets) for m in BASELINE_METRICS},
               "per_target": [{"target": list(t), **{m: cell(b.name, m, [t]) for m in BASELINE_METRICS}}
                              for t in targets]}
        stops = {}
        for t in targets:
            for r in range(repeats):
                for m in by[(b.name, t, r)]:
                    stops[_stop(m)] = stops.get(_stop(m), 0) + 1
        row["stops"] = stops
        rows.append(row)
    return {"study": "baselines", "config": cfg.name, "plant": cfg.plant.kind, "axes": list(cfg.effects.axes),
            "targets": [list(t) for t in targets], "repeats": repeats, "trials": trials, "seed": seed,
            "episodes": len(results), "rows": rows}


def _stop(metrics: dict) -> str:
    return "success" if metrics["success"] else "failure"


def _fmt(stat: dict, metric: str) -> str:
    if metric == "success_rate":
        return f"{100 * stat['mean']:.1f} ± {100 * stat['sd']:.1f} %"
    return f"{stat['mean']:.2f} ± {stat['sd']:.2f}"


def baselines_markdown(doc: dict) -> str:
    """The overall table and one table per target (mean ± sd across repeats)."""
    head = "| baseline | " + " | ".join(_LABELS[m] for m in BASELINE_METRICS) + " |\n"
    rule = "|---|" + "---|" * len(BASELINE_METRICS) + "\n"
    out = [f"Baselines on the {doc['plant']} plant ({doc['config']}): {doc['episodes']} episodes, "
           f"{doc['trials']} trials per target and baseline, {doc['repeats']} repeat(s), seed {doc['seed']}; "
           "mean ± sd across repeats of the per-repeat means.\n",
           "\n## Overall (all targets)\n\n", head, rule]
    for row in doc["rows"]:
        out.append(f"| {row['label']} | " + " | ".join(_fmt(row["overall"][m], m) for m in BASELINE_METRICS) + " |\n")
    for j, target in enumerate(doc["targets"]):
        out += [f"\n## Target {target}\n\n", head, rule]
        for row in doc["rows"]:
            cells = row["per_target"][j]
            out.append(f"| {row['label']} | " + " | ".join(_fmt(cells[m], m) for m in BASELINE_METRICS) + " |\n")
    return "".join(out)


def baselines_png(doc: dict) -> bytes:
    """One panel per metric: grouped bars, one group per target and one for all targets, one bar per baseline."""
    from .plots import png_bytes, pyplot

    plt = pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(15, 8))
    groups = [", ".join(f"{v:g}" for v in t) for t in doc["targets"]] + ["all"]
    n = len(doc["rows"])
    width = 0.8 / n
    x = np.arange(len(groups))
    for ax, metric in zip(axes.flat, BASELINE_METRICS):
        scale = 100.0 if metric == "success_rate" else 1.0
        for j, row in enumerate(doc["rows"]):
            cells = [*row["per_target"], row["overall"]]
            mean = np.array([c[metric]["mean"] for c in cells]) * scale
            sd = np.array([c[metric]["sd"] for c in cells]) * scale
            ax.bar(x + (j - (n - 1) / 2) * width, mean, width, yerr=sd, capsize=2, color=f"C{j}", label=row["label"])
        ax.set_xticks(x)
        ax.set_xticklabels(groups, fontsize=8, rotation=20)
        ax.set_ylabel(_LABELS[metric] + (" (%)" if metric == "success_rate" else ""))
        ax.grid(axis="y", alpha=0.3)
        ax.axvline(len(groups) - 1.5, color="k", lw=0.8, alpha=0.5)
    axes.flat[0].set_ylim(0, 105)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(n, 4), fontsize=9)
    fig.suptitle(f"Baselines on the {doc['plant']} plant ({doc['config']}), targets "
                 f"({', '.join(doc['axes'])}); mean ± sd over {doc['repeats']} repeats", fontsize=11)
    fig.tight_layout(rect=(0, 0.07, 1, 0.96))
    return png_bytes(fig)
