"""The paper's protocol (Tables 2 and 3, the horizon comparison) and its aggregation.

Seeding contract: trial ``i`` of target ``t`` in group ``g`` of repeat ``r``
draws its plant noise from ``SeedSequence(seed, spawn_key=(r, g, t, i))``.
The result of a trial therefore depends only on the seed and its place in the
protocol, never on the executor, the number of workers or the order of
execution.  The H = 1 runs of the horizon comparison use the same streams as
the 2-D H = 3 runs (common random numbers), so the comparison is paired.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable, Sequence

import numpy as np

from .episode import Episode, run_episode, run_episodes
from .metrics import METRIC_NAMES, episode_metrics
from .planner import Planner
from .plants.table import TablePlant
from .presets import TILT_TARGETS, TWO_DIM_TARGETS, paper_config

__all__ = [
    "TrialSpec",
    "TrialResult",
    "paper_protocol",
    "run_trial",
    "run_chunk",
    "run_trials",
    "aggregate",
    "PAPER_TABLE2",
    "PAPER_TABLE3",
    "PAPER_SWITCHES",
    "TRIALS",
]

TRIALS = 20
GROUP_KEYS = {"single_axis": 0, "two_dim": 1}

#: Table 2: target -> (final error, average error, steps, action energy).
PAPER_TABLE2 = {
    (10.0,): (0.50, 5.24, 7.35, 14.60),
    (15.0,): (0.43, 7.69, 11.25, 22.30),
    (20.0,): (0.63, 10.03, 15.40, 30.80),
    (-10.0,): (0.48, 5.23, 7.45, 14.80),
    (-15.0,): (0.44, 7.71, 11.30, 22.60),
    (-20.0,): (0.57, 9.97, 15.45, 30.90),
}
#: Table 3: target -> (final error, average error, steps, action energy).
PAPER_TABLE3 = {
    (10.0, 5.0): (1.05, 5.94, 7.15, 14.15),
    (15.0, -8.0): (0.99, 8.68, 12.95, 25.80),
    (-10.0, 8.0): (1.16, 6.61, 8.65, 17.10),
    (-15.0, -10.0): (0.96, 9.43, 11.30, 22.55),
    (20.0, 0.0): (0.94, 10.28, 16.25, 32.40),
}
#: Section 3.2: mean action switches in the 2-D task per horizon.
PAPER_SWITCHES = {1: 3.70, 3: 3.13}
TABLE_METRICS = ("final_error", "average_error", "steps", "action_energy")


@dataclass(frozen=True)
class TrialSpec:
    """One trial, fully determined by its fields (picklable, for any executor)."""

    task: str  # "tilt" or "2d"
    horizon: int
    target: tuple[float, ...]
    seed: int
    key: tuple[int, ...]  # spawn key (repeat, group, target index, trial)
    group: str  # "single_axis", "two_dim" or "horizon_1"
    search: str = "auto"
    keep_episode: bool = False

    @property
    def repeat(self) -> int:
        return self.key[0]


@dataclass(frozen=True)
class TrialResult:
    spec: TrialSpec
    metrics: dict
    episode: Episode | None = None


_PLANNERS: dict[tuple[str, int, str], Planner] = {}


def _planner(task: str, horizon: int, search: str) -> Planner:
    key = (task, horizon, search)
    if key not in _PLANNERS:
        _PLANNERS[key] = Planner(paper_config(task, horizon=horizon), search=search)
    return _PLANNERS[key]


def _trial_metrics(ep: Episode) -> dict:
    metrics = episode_metrics(ep).as_dict()
    metrics["motor_min"] = float(ep.motors.min())
    metrics["motor_max"] = float(ep.motors.max())
    return metrics


def run_chunk(specs: Sequence[TrialSpec]) -> list[dict]:
    """Run trials that share (task, horizon, search) in lock step; their metrics, in order.

    Each trial's result is the same as :func:`run_trial`'s, to the bit.
    """
    if not specs:
        return []
    first = specs[0]
    if any((s.task, s.horizon, s.search) != (first.task, first.horizon, first.search) for s in specs):
        raise ValueError("a chunk must share task, horizon and search")
    planner = _planner(first.task, first.horizon, first.search)
    plants = [TablePlant(planner.cfg) for _ in specs]
    seeds = [np.random.SeedSequence(s.seed, spawn_key=s.key) for s in specs]
    episodes = run_episodes(planner, plants, [s.target for s in specs], seeds, record_terms=False)
    return [_trial_metrics(ep) for ep in episodes]


def run_trial(spec: TrialSpec) -> TrialResult:
    """Run one trial of the protocol (with its episode if ``spec.keep_episode``)."""
    planner = _planner(spec.task, spec.horizon, spec.search)
    plant = TablePlant(planner.cfg)
    ep = run_episode(planner, plant, spec.target, seed=np.random.SeedSequence(spec.seed, spawn_key=spec.key))
    return TrialResult(spec, _trial_metrics(ep), ep if spec.keep_episode else None)


def paper_protocol(repeats: int = 1, seed: int = 0, trials: int = TRIALS, search: str = "auto") -> list[TrialSpec]:
    """All trials of ``repeats`` runs of the paper's protocol."""
    specs: list[TrialSpec] = []
    for r in range(repeats):
        for t, target in enumerate(TILT_TARGETS):
            for i in range(trials):
                specs.append(TrialSpec("tilt", 3, target, seed, (r, 0, t, i), "single_axis", search))
        for t, target in enumerate(TWO_DIM_TARGETS):
            for i in range(trials):
                specs.append(TrialSpec("2d", 3, target, seed, (r, 1, t, i), "two_dim", search))
                specs.append(TrialSpec("2d", 1, target, seed, (r, 1, t, i), "horizon_1", search))
    return specs


def run_trials(
    specs: Sequence[TrialSpec],
    progress: Callable[[int, int], None] | None = None,
    **executor_options,
) -> list[TrialResult]:
    """Run trials with an executor (default: serial, in this process); results in ``specs`` order.

    Keyword options go to :func:`postgrasp.executors.run_specs` (``workers``,
    ``executor``, ``address``, ``store``).
    """
    from .executors import run_specs

    return run_specs(specs, progress=progress, **executor_options)


def _stat(values: Iterable[float]) -> dict[str, float]:
    v = np.asarray(list(values), dtype=float)
    return {"mean": float(v.mean()), "sd": float(v.std(ddof=1)) if v.size > 1 else 0.0}


def aggregate(results: Sequence[TrialResult], repeats: int, seed: int, trials: int = TRIALS) -> dict:
    """Aggregate trial results into the ``results.json`` document.

    A cell is the mean over the ``trials`` trials of a target within one
    repeat; ``mean``/``sd`` are across repeats (sd 0 when ``repeats == 1``).
    """
    by: dict[tuple[str, tuple[float, ...], int], list[dict]] = {}
    for res in results:
        by.setdefault((res.spec.group, res.spec.target, res.spec.repeat), []).append(res.metrics)

    def rows(group: str, targets) -> list[dict]:
        out = []
        for target in targets:
            row: dict = {"target": list(target)}
            for name in (*TABLE_METRICS, "success_rate", "switches"):
                per_repeat = []
                for r in range(repeats):
                    ms = by[(group, target, r)]
                    key = "success" if name == "success_rate" else name
                    per_repeat.append(np.mean([float(m[key]) for m in ms]))
                row[name] = _stat(per_repeat)
            out.append(row)
        return out

    horizon = []
    for h, group in ((1, "horizon_1"), (3, "two_dim")):
        row: dict = {"horizon": h}
        for name in ("switches", *TABLE_METRICS, "success_rate"):
            key = "success" if name == "success_rate" else name
            per_repeat = [
                np.mean([float(m[key]) for t in TWO_DIM_TARGETS for m in by[(group, t, r)]]) for r in range(repeats)
            ]
            row[name] = _stat(per_repeat)
        horizon.append(row)
    all_m = [r.metrics for r in results]
    return {
        "repeats": repeats,
        "seed": seed,
        "trials": trials,
        "single_axis": rows("single_axis", TILT_TARGETS),
        "two_dim": rows("two_dim", TWO_DIM_TARGETS),
        "horizon_comparison": horizon,
        "all_trials_succeeded": bool(all(m["success"] for m in all_m)),
        "total_trials": len(all_m),
        "motor_range_seen": [min(m["motor_min"] for m in all_m), max(m["motor_max"] for m in all_m)],
    }
