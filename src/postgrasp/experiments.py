"""The paper's protocol (Tables 2 and 3, the horizon comparison) and its aggregation.

The protocol is a list of :class:`~postgrasp.trials.TrialSpec` on the paper's
presets, run by :mod:`postgrasp.executors`; this module imports both, neither
imports it.

Seeding contract: trial ``i`` of target ``t`` in group ``g`` of repeat ``r``
draws its plant noise from ``SeedSequence(seed, spawn_key=(r, g, t, i))``.
The result of a trial therefore depends only on the seed and its place in the
protocol, never on the executor, the number of workers or the order of
execution.  The H = 1 runs of the horizon comparison use the same streams as
the 2-D H = 3 runs (common random numbers), so the comparison is paired.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from .errors import ConfigError
from .executors import run_specs
from .presets import PAPER_SWITCHES, PAPER_TABLE2, PAPER_TABLE3, TILT_TARGETS, TWO_DIM_TARGETS, paper_config
from .problem import Config, EffectTable
from .trials import TrialResult, TrialSpec, run_chunk, run_trial

__all__ = [
    "TrialSpec",
    "TrialResult",
    "paper_protocol",
    "protocol_configs",
    "tilt_config",
    "run_trial",
    "run_chunk",
    "run_trials",
    "aggregate",
    "PAPER_TABLE2",
    "PAPER_TABLE3",
    "PAPER_SWITCHES",
    "TRIALS",
]

# TrialSpec, TrialResult, run_trial and run_chunk live in postgrasp.trials, the paper's tables in
# postgrasp.presets; they stay importable from here.

TRIALS = 20
GROUP_KEYS = {"single_axis": 0, "two_dim": 1}
TABLE_METRICS = ("final_error", "average_error", "steps", "action_energy")


def paper_protocol(
    repeats: int = 1,
    seed: int = 0,
    trials: int = TRIALS,
    search: str = "auto",
    configs: Mapping[str, Config] | None = None,
) -> list[TrialSpec]:
    """All trials of ``repeats`` runs of the paper's protocol.

    ``configs`` (``{"tilt": ..., "2d": ...}``, from :func:`protocol_configs`) are the problems the
    trials run, planner and plant: None is the paper's presets on the table plant.  Horizon and
    search are the protocol's (H = 3, and H = 1 for the comparison), whatever the configs say.
    The seeding contract is the same for every plant.
    """
    if configs is None:
        def spec(task, h, target, key, group):
            return TrialSpec(task, h, target, seed, key, group, search)
    else:
        runs = {(task, h): configs[task].replace(horizon=h, search=search) for task, h in (("tilt", 3), ("2d", 3), ("2d", 1))}

        def spec(task, h, target, key, group):
            return TrialSpec.of(runs[(task, h)], target, seed, key, group, task=task)

    specs: list[TrialSpec] = []
    for r in range(repeats):
        for t, target in enumerate(TILT_TARGETS):
            for i in range(trials):
                specs.append(spec("tilt", 3, target, (r, 0, t, i), "single_axis"))
        for t, target in enumerate(TWO_DIM_TARGETS):
            for i in range(trials):
                specs.append(spec("2d", 3, target, (r, 1, t, i), "two_dim"))
                specs.append(spec("2d", 1, target, (r, 1, t, i), "horizon_1"))
    return specs


def tilt_config(cfg: Config) -> Config:
    """The single-axis task of a 2-D (tilt, rotation) config: the tilt column of its table.

    Everything else (actions, motors, weights, grasp, plant, step limit) is ``cfg``'s; the start,
    threshold and Q are the paper's single-axis task's.  This is how a table calibrated on a plant in
    2-D serves Table 2 (the same probes' tilt column, as ``examples/mujoco-v2-tilt-calibrated.toml``).
    """
    if cfg.effects.axes != ("tilt", "rotation"):
        raise ConfigError("effects.axes", list(cfg.effects.axes), 'must be ["tilt", "rotation"] (the 2-D task)')
    e = cfg.effects
    effects = EffectTable(e.mu[:, :1], axes=("tilt",), jacobian=None if e.jacobian is None else e.jacobian[:, :1],
                          reference=e.reference)
    paper = paper_config("tilt").task
    task = replace(cfg.task, initial_pose=paper.initial_pose, threshold=paper.threshold, Q=None, target=None)
    name = cfg.name.replace("2d", "tilt") if "2d" in cfg.name else f"{cfg.name}-tilt"
    return cfg.replace(effects=effects, task=task, name=name)


def protocol_configs(cfg_2d: Config | None = None) -> dict[str, Config] | None:
    """The configs of the paper's protocol on a plant: ``{"tilt", "2d"}`` from one 2-D config.

    None (no config): the paper's presets (the table plant), as :func:`paper_protocol` runs them.
    """
    if cfg_2d is None:
        return None
    return {"tilt": tilt_config(cfg_2d), "2d": cfg_2d}


def run_trials(
    specs: Sequence[TrialSpec],
    progress: Callable[[int, int], None] | None = None,
    **executor_options,
) -> list[TrialResult]:
    """Run trials with an executor (default: serial, in this process); results in ``specs`` order.

    Keyword options go to :func:`postgrasp.executors.run_specs` (``workers``,
    ``executor``, ``address``, ``store``).
    """
    return run_specs(specs, progress=progress, **executor_options)


def _stat(values: Iterable[float]) -> dict[str, float]:
    v = np.asarray(list(values), dtype=float)
    return {"mean": float(v.mean()), "sd": float(v.std(ddof=1)) if v.size > 1 else 0.0}


#: How a trial ended (its ``reason``), in the order tables list them.
OUTCOMES = ("success", "max_steps", "error")


def _outcomes(metrics: Iterable[dict]) -> dict[str, int]:
    """Trials per stop reason (success, max_steps: the step limit, error: the plant failed, e.g. the
    grasp was lost); trials stored before reasons were recorded count as success or max_steps."""
    out = {k: 0 for k in OUTCOMES}
    for m in metrics:
        reason = m.get("reason") or ("success" if m["success"] else "max_steps")
        out[reason] = out.get(reason, 0) + 1
    return out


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
            row["outcomes"] = _outcomes(m for r in range(repeats) for m in by[(group, target, r)])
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
        row["outcomes"] = _outcomes(m for t in TWO_DIM_TARGETS for r in range(repeats) for m in by[(group, t, r)])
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
