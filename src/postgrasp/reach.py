"""Closed-loop trials over targets on any plant (the reach map), and why each failure happened.

:func:`run_reach` runs the planner of a config on its plant for each target,
:func:`classify` names each outcome (success, slip, limit cycle, out of
reach), :func:`summarize` makes one row per target, and :func:`reach_png`
draws the map.  ``postgrasp reach`` is its command.

The trials run on the executors of :mod:`postgrasp.executors` (serially, a
local process pool or Ray) and can be saved in a
:class:`~postgrasp.executors.TrialStore` as they finish, so an interrupted
run resumes; each trial's noise comes from its own seed stream
(:func:`reach_specs`), so the records do not depend on the executor.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from .episode import run_episode
from .errors import PlantError
from .executors import PHYSICS_CHUNK, TrialStore, run_specs
from .plants import make_plant
from .plots import png_bytes, pyplot
from .trials import TrialSpec, planner_for

__all__ = [
    "OUTCOME_STYLE",
    "REACH_GROUP",
    "classify",
    "reach_png",
    "reach_specs",
    "run_reach",
    "run_reach_chunk",
    "summarize",
]


def classify(ep, palm: bool, lost: bool) -> str:
    """Why an episode ended.

    ``success``; ``slip`` (the grasp was lost, or the object touched the palm); ``limit cycle`` (it
    came within twice the threshold of the target but then cycled without settling in:
    the last 16 actions moved the references back and forth, less than 2 steps net per motor);
    ``out of reach`` (otherwise: it never got close -- stalled or cycling at the edge of the
    reachable set).
    """
    if lost or palm:
        return "slip"
    if ep.success:
        return "success"
    acts = ep.actions[-16:]
    if acts.size >= 8 and float(np.min(ep.errors)) < 2 * ep.threshold:
        net = ep.motors[-1] - ep.motors[-acts.size - 1]
        travel = np.abs(np.diff(ep.motors[-acts.size - 1:], axis=0)).sum()
        if np.max(np.abs(net)) <= 6.0 + 1e-9 and travel >= 4 * 3.0:
            return "limit cycle"
    return "out of reach"


#: The group of reach trials' specs (their store is not a study's, and their records are not its metrics).
REACH_GROUP = "reach"


def reach_specs(cfg, targets, trials: int, seed: int) -> list[TrialSpec]:
    """The specs of ``trials`` trials towards each target: trial ``t`` of target ``i`` is trial
    ``k = i * trials + t`` and draws from ``SeedSequence(seed, spawn_key=(k,))`` (the first word of
    that stream seeds the plant's reset, as ``SeedSequence(seed).spawn(n)[k]`` did before)."""
    return [TrialSpec.of(cfg, tgt, seed, (i * trials + t,), REACH_GROUP)
            for i, tgt in enumerate(targets) for t in range(trials)]


def run_reach_chunk(specs: Sequence[TrialSpec]) -> list[dict]:
    """Run reach trials sharing a config, one after the other; one record per spec (an executor's runner).

    The plant is made once per chunk and its grasp established before the first trial, so every
    trial starts the same way (``reset`` with the trial's seed) and its record depends on its spec alone.
    """
    if not specs:
        return []
    planner = planner_for(specs[0].config)
    plant = make_plant(planner.cfg)
    plant.reset()
    return [_reach_trial(planner, plant, s) for s in specs]


def _reach_trial(planner, plant, spec: TrialSpec) -> dict:
    """One reach trial: its record (without the trial number, which :func:`run_reach` adds)."""
    seed = int(np.random.SeedSequence(spec.seed, spawn_key=spec.key).generate_state(1)[0])
    palm = [False]
    margins: list[float] = []

    def on_step(k, plan, obs):
        palm[0] = palm[0] or bool(obs.info.get("palm_contact", False))
        if "margin" in obs.info:
            margins.append(float(obs.info["margin"]))

    t0 = time.perf_counter()
    try:
        ep = run_episode(planner, plant, spec.target, seed=seed, on_step=on_step)
    except PlantError as exc:
        return {"target": list(spec.target), "outcome": "slip", "success": False, "steps": None,
                "final_error": None, "detail": str(exc), "wall_s": round(time.perf_counter() - t0, 3)}
    wall = time.perf_counter() - t0
    return {
        "target": list(spec.target),
        "outcome": classify(ep, palm[0], False),
        "success": bool(ep.success),
        "steps": ep.steps,
        "final_error": round(float(ep.errors[-1]), 4),
        "min_error": round(float(ep.errors.min()), 4),
        "final_pose": np.round(ep.poses[-1], 3).tolist(),
        "min_margin": round(min(margins), 3) if margins else None,
        "wall_s": round(wall, 3),
    }


def run_reach(
    cfg,
    targets,
    trials: int,
    seed: int,
    progress: Callable[[int, int], None] | None = None,
    *,
    workers: int = 1,
    executor: str = "local",
    address: str | None = None,
    store: TrialStore | None = None,
) -> list[dict]:
    """Closed-loop trials on ``cfg``'s plant for each target; one record per trial, targets in order.

    Parameters
    ----------
    cfg : Config
        The planner and the plant.
    targets : sequence of array_like
        s_d, degrees.
    trials : int
        Trials per target.
    seed : int
        Root seed: trial ``k`` (:func:`reach_specs`) draws from ``SeedSequence(seed, spawn_key=(k,))``,
        so the records are the same for any executor and number of workers.
    progress : callable, optional
        ``progress(done, total)`` as trials finish.
    workers, executor, address :
        As :func:`postgrasp.executors.run_specs` (a local process pool or Ray).
    store : TrialStore, optional
        Finished trials are saved there as they finish, and those already in it are not run again
        (build it from :func:`reach_specs` of the same arguments).
    """
    specs = reach_specs(cfg, targets, trials, seed)
    chunk = None if cfg.plant.kind == "table" else PHYSICS_CHUNK
    if progress is not None:  # the bar (and its ETA) from the start, not from the first saved chunk
        progress(0 if store is None else len(store.done), len(specs))
    results = run_specs(specs, workers=workers, executor=executor, address=address, store=store,
                        progress=progress, runner=run_reach_chunk, chunk=chunk)
    return [{"target": r.metrics["target"], "trial": j % trials,
             **{k: v for k, v in r.metrics.items() if k != "target"}} for j, r in enumerate(results)]


def summarize(records: list[dict]) -> list[dict]:
    """One row per target: success rate, mean steps of successes, outcomes."""
    rows: dict[tuple, dict] = {}
    for r in records:
        key = tuple(r["target"])
        row = rows.setdefault(key, {"target": list(key), "trials": 0, "success": 0, "steps": [], "errors": [], "outcomes": {}})
        row["trials"] += 1
        row["success"] += int(r["success"])
        if r["success"]:
            row["steps"].append(r["steps"])
        if r["final_error"] is not None:
            row["errors"].append(r["final_error"])
        row["outcomes"][r["outcome"]] = row["outcomes"].get(r["outcome"], 0) + 1
    out = []
    for row in rows.values():
        out.append({
            "target": row["target"],
            "trials": row["trials"],
            "success_rate": row["success"] / row["trials"],
            "mean_steps": float(np.mean(row["steps"])) if row["steps"] else None,
            "mean_final_error": float(np.mean(row["errors"])) if row["errors"] else None,
            "outcomes": row["outcomes"],
        })
    return out


OUTCOME_STYLE = {
    "success": ("o", "tab:green"),
    "out of reach": ("x", "tab:gray"),
    "limit cycle": ("s", "tab:orange"),
    "slip": ("v", "tab:red"),
}


def reach_png(doc: dict, title: str) -> bytes:
    """The reach map: each target marked by its outcome (2-D: tilt x rotation; 1-D: tilt)."""
    plt = pyplot()
    recs = doc["records"]
    D = len(recs[0]["target"])
    fig, ax = plt.subplots(figsize=(6.4, 5.2) if D == 2 else (7, 2.6), dpi=110)
    for outcome, (marker, color) in OUTCOME_STYLE.items():
        pts = [r for r in recs if r["outcome"] == outcome]
        if not pts:
            continue
        t = np.array([r["target"] for r in pts], dtype=float)
        y = t[:, 1] if D == 2 else np.zeros(len(t))
        ax.scatter(t[:, 0], y, marker=marker, color=color, s=46, label=f"{outcome} ({len(pts)})")
    ax.scatter([0], [0], marker="*", color="k", s=120, label="initial grasp")
    ax.set_xlabel("target tilt (°)")
    if D == 2:
        ax.set_ylabel("target in-plane rotation (°)")
        ax.set_aspect("equal")
    else:
        ax.set_yticks([])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return png_bytes(fig, dpi=None)
