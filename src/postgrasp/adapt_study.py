"""The adaptation study: online learners against plants whose true table differs from the planner's.

Every cell is (mismatch, learner): the planner starts from the paper's Table 1
and the plant's truth is the mismatch's table (``[plant.options] effects``), or
the MuJoCo hand itself. The learners are the ``[online]`` methods
(:data:`postgrasp.adapt.LEARNERS`) and the *oracle*, the planner given the true
table (for a drift: the table after the drift). All cells run the same targets
with the same seeds (trial i of target t in repeat r draws from
``SeedSequence(seed, spawn_key=(r, 0, t, i))``), so they are compared on the
same noise. The specs run on the executors (``--workers``, ``--executor ray``)
and resume from ``trials.jsonl``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import numpy as np

from .errors import ConfigError
from .experiments import _stat
from .problem import Config, EffectTable
from .trials import TrialResult, TrialSpec, config_trials

__all__ = ["MISMATCHES", "STUDY_LEARNERS", "TARGETS", "MUJOCO_TARGETS", "MUJOCO_TABLE", "mismatch_truth", "adapt_specs",
           "adapt_summary"]

#: The first MuJoCo hand's calibrated 2-D table (``postgrasp calibrate --plant mujoco --starts 20 --walk 4
#: --seed 0`` on the hand of examples/mujoco-hand-v1.toml): the truth of examples/online_updating.py.
MUJOCO_V1_TABLE = (
    (-0.01, -0.01), (0.95, 0.04), (-0.32, 0.88), (-0.33, 0.22), (-0.83, -0.0), (0.49, -1.49),
    (0.45, -0.3), (1.28, -1.57), (-1.19, 0.78), (0.11, 0.47), (0.04, -0.93),
)

#: The default (v3) MuJoCo hand's calibrated 2-D table, rounded to 0.001° (examples/mujoco-2d-calibrated.toml,
#: ``postgrasp calibrate --config examples/mujoco-2d.toml --starts 20``): the oracle of the MuJoCo cell, the
#: best constant table known for that hand (its effects depend on the state; there is no true table).
MUJOCO_TABLE = (
    (-0.003, -0.008), (0.916, -0.258), (-0.239, 0.169), (-0.752, 0.056), (-0.803, 0.134), (0.383, -0.313),
    (0.829, -0.064), (1.251, -0.658), (-1.077, 0.223), (0.546, 0.09), (-0.412, -0.356),
)

#: The mismatches of the table plant, in report order, with what each models.
MISMATCHES = {
    "none": "the planner's table is the truth (does learning do harm?)",
    "mujoco-v1": "the first MuJoCo hand's calibrated table (state-dependent effects, averaged)",
    "mirror": "the rotation axis mirrored (a camera mounted the other way round)",
    "rot90x0.5": "the table rotated by 90° in the pose plane and scaled 0.5",
    "rot135x1.5": "rotated by 135°, scaled 1.5",
    "rot180": "rotated by 180°",
    "flip-index": "the index finger's effect sign-flipped (its part of every action)",
    "drift": "the rotation axis mirrored after 3 steps (a drift of the truth mid-episode)",
}

#: The learners of the study: the [online] methods and the true-table oracle.
STUDY_LEARNERS = ("off", "median", "bayes", "thompson", "optimistic", "oracle")

#: The in-reach targets of the table-plant study (examples/online_updating.py's).
TARGETS = ((4.0, 8.0), (5.0, -8.0), (-5.0, 8.0), (6.0, 0.0), (0.0, 12.0), (-12.0, 0.0), (10.0, 5.0), (-10.0, -8.0))

#: Targets on the MuJoCo hand: the paper's five 2-D targets (the default v3 hand reaches them all with its
#: calibrated table, docs/mujoco.md) and three smaller ones of "In reach".
MUJOCO_TARGETS = ((10.0, 5.0), (15.0, -8.0), (-10.0, 8.0), (-15.0, -10.0), (20.0, 0.0), (10.0, 0.0), (5.0, -3.0),
                  (-5.0, 3.0))

DRIFT_STEP = 3


def _rotation(mu: np.ndarray, degrees: float, scale: float = 1.0) -> np.ndarray:
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    return scale * mu @ np.array([[c, -s], [s, c]]).T


def mismatch_truth(name: str, cfg: Config) -> dict:
    """The ``[plant.options]`` of mismatch ``name`` for a 2-D config whose table is the prior."""
    mu, sigma = cfg.effects.mu, cfg.actions.sigma
    if mu.shape[1] != 2:
        raise ConfigError("effects.mu", list(mu.shape), "the adaptation study needs a 2-D task (tilt, rotation)")
    mirror = mu * np.array([1.0, -1.0])
    tables = {
        "none": mu,
        "mujoco-v1": np.array(MUJOCO_V1_TABLE),
        "mirror": mirror,
        "rot90x0.5": _rotation(mu, 90, 0.5),
        "rot135x1.5": _rotation(mu, 135, 1.5),
        "rot180": _rotation(mu, 180),
        "flip-index": mu - 2.0 * np.outer(sigma[:, 1], mu[int(np.argmax(sigma[:, 1]))]),
    }
    if name == "drift":
        return {"effects": mu.tolist(), "drift_effects": mirror.tolist(), "drift_step": DRIFT_STEP}
    if name not in tables:
        raise ConfigError("mismatch", name, f"must be one of {', '.join(MISMATCHES)}")
    if name == "mujoco-v1" and tables[name].shape != mu.shape:
        raise ConfigError("mismatch", name, "needs the paper's 11 actions")
    return {"effects": np.asarray(tables[name], dtype=float).tolist()}


def _cell_config(cfg: Config, mismatch: str, learner: str) -> Config:
    if mismatch == "mujoco":
        plant = replace(cfg.plant, kind="mujoco", options={}, effect_error=0.0)
        truth = np.array(MUJOCO_TABLE)  # the oracle: the hand's calibrated table
        if truth.shape != cfg.effects.mu.shape:
            raise ConfigError("mismatch", mismatch, "needs the paper's 11 actions and 2 axes")
    else:
        opts = mismatch_truth(mismatch, cfg)
        plant = replace(cfg.plant, kind="table", options=opts)
        truth = np.array(opts.get("drift_effects", opts["effects"]))
    if learner == "oracle":
        return cfg.replace(plant=plant, effects=EffectTable(truth, axes=cfg.effects.axes),
                           online=replace(cfg.online, method="off"), name=f"{mismatch}/oracle")
    return cfg.replace(plant=plant, online=replace(cfg.online, method=learner), name=f"{mismatch}/{learner}")


def adapt_specs(
    cfg: Config,
    mismatches: Sequence[str],
    learners: Sequence[str],
    targets: Sequence,
    trials: int,
    seed: int = 0,
    repeats: int = 1,
) -> list[TrialSpec]:
    """Every trial of the study: each (mismatch, learner) cell on every target, paired seeds.

    ``mismatches`` are names of :data:`MISMATCHES` or ``"mujoco"`` (the MuJoCo hand as the plant).
    """
    specs = []
    for mm in mismatches:
        for learner in learners:
            if learner not in STUDY_LEARNERS:
                raise ConfigError("learner", learner, f"must be one of {', '.join(STUDY_LEARNERS)}")
            c = _cell_config(cfg, mm, learner)
            specs += config_trials(c, targets, trials, seed, repeats, group=f"{mm}/{learner}")
    return specs


def adapt_summary(results: Sequence[TrialResult], repeats: int) -> dict:
    """The study's document: per cell, overall and per target (mean ± sd across repeats)."""
    by: dict[str, dict] = {}
    for res in results:
        cell = by.setdefault(res.spec.group, {})
        cell.setdefault((res.spec.repeat, res.spec.target), []).append(res.metrics)
    rows = []
    for group, cell in by.items():
        mm, learner = group.split("/")
        targets = list(dict.fromkeys(t for _, t in cell))

        def stat(metric, ms_of):
            return _stat(np.mean([float(m[metric]) for m in ms_of(r)]) for r in range(repeats))

        def overall(r):
            return [m for (rr, _), ms in cell.items() if rr == r for m in ms]

        row = {"mismatch": mm, "learner": learner, "episodes": sum(len(v) for v in cell.values())}
        for metric in ("success", "steps", "action_energy", "final_error"):
            row[metric] = stat(metric, overall)
        row["per_target"] = {
            str(list(t)): {"success": stat("success", lambda r, t=t: cell[(r, t)]),
                           "steps": stat("steps", lambda r, t=t: cell[(r, t)])}
            for t in targets
        }
        rows.append(row)
    oracle = {row["mismatch"]: row for row in rows if row["learner"] == "oracle"}
    for row in rows:
        o = oracle.get(row["mismatch"])
        row["steps_vs_oracle"] = None if o is None else row["steps"]["mean"] / o["steps"]["mean"]
    return {"rows": rows, "repeats": repeats, "mismatches": dict(MISMATCHES, mujoco="the MuJoCo hand, Table 1 as prior (oracle: its calibrated table)")}
