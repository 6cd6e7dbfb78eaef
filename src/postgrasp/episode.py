"""The closed loop: the only place where a planner and a plant meet."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from .costs import TERM_NAMES
from .errors import InputError, PlantError
from .planner import Plan, Planner
from .plants.base import Plant, SeedLike
from .problem import check_pose

__all__ = ["Episode", "run_episode", "run_episodes"]


@dataclass(frozen=True)
class Episode:
    """One closed-loop run, as arrays.

    Attributes
    ----------
    target : ndarray, shape (D,)
    poses : ndarray, shape (K+1, D)
        Observed poses s_0..s_K.
    motors : ndarray, shape (K+1, M)
        Motor references m_0..m_K.
    actions : ndarray of int, shape (K,)
        Executed actions a_0..a_{K−1}.
    costs : ndarray, shape (K,)
        Planned cost J of each decision.
    terms : ndarray, shape (K, 5)
        Per-term planned cost of each decision, columns :data:`postgrasp.costs.TERM_NAMES`
        (empty, shape (0, 5), when the run was asked not to record them).
    latencies : ndarray, shape (K,)
        Wall time of each decision, seconds (in a lock-step batch: the batch's time
        divided by the number of decisions in it).
    success : bool
        The stop was ``‖s_d − s_K‖ < threshold``.
    reason : str
        ``"success"`` or ``"max_steps"``.
    threshold : float
    sigma : ndarray, shape (A, M)
        The action set's σ (for energies and switches).
    """

    target: np.ndarray
    poses: np.ndarray
    motors: np.ndarray
    actions: np.ndarray
    costs: np.ndarray
    terms: np.ndarray
    latencies: np.ndarray
    success: bool
    reason: str
    threshold: float
    sigma: np.ndarray

    @property
    def steps(self) -> int:
        """K, the number of executed actions."""
        return int(self.actions.shape[0])

    @property
    def errors(self) -> np.ndarray:
        """‖s_d − s_k‖₂ for k = 0..K, shape (K+1,)."""
        return np.linalg.norm(self.target - self.poses, axis=1)


@dataclass
class _Run:
    target: np.ndarray
    poses: list = field(default_factory=list)
    motors: list = field(default_factory=list)
    actions: list = field(default_factory=list)
    costs: list = field(default_factory=list)
    terms: list = field(default_factory=list)
    latencies: list = field(default_factory=list)
    reason: str | None = None

    @property
    def previous(self) -> int | None:
        return self.actions[-1] if self.actions else None


def run_episodes(
    planner: Planner,
    plants: Sequence[Plant],
    targets: Sequence,
    seeds: Sequence[SeedLike] | None = None,
    *,
    threshold: float | None = None,
    max_steps: int | None = None,
    record_terms: bool = True,
    on_step: Callable[[int, int, Plan, object], None] | None = None,
    online=None,
) -> list[Episode]:
    """Close B loops in lock step, planning the B decisions of each step in one batch.

    Episode b is the same as ``run_episode(planner, plants[b], targets[b], seeds[b])``.

    Parameters
    ----------
    planner : Planner
    plants : sequence of Plant
        One plant per episode (distinct objects).
    targets : sequence of array_like, each shape (D,)
    seeds : sequence, optional
        Passed to ``plants[b].reset(seed=...)``.
    threshold, max_steps : optional
        Override the config's task (1.0°/1.5° and 50 in the paper).
    record_terms : bool
        Record the per-term cost of each decision (costs a breakdown per decision).
    on_step : callable, optional
        ``on_step(b, k, plan, observation)`` after each action of episode b.
    online : optional
        Online updating of the effect table (one episode only): an object with
        ``update(action, change)`` and a ``mu`` table, e.g.
        :class:`postgrasp.calibration.OnlineEffectTable`.  After each step the
        observed pose change is fed to it, and the planner is rebuilt whenever
        its table changes.
    """
    if online is not None and len(plants) != 1:
        raise InputError("plants", len(plants), "online updating runs one episode at a time")
    cfg = planner.cfg
    runs = [_Run(check_pose("target", t, cfg.n_axes)) for t in targets]
    seeds = [None] * len(runs) if seeds is None else list(seeds)
    thr = cfg.task.threshold if threshold is None else float(threshold)
    kmax = cfg.task.max_steps if max_steps is None else int(max_steps)
    predictive = cfg.grasp.predictive
    margins: list = [None] * len(runs)  # the observed grasp margins, with a predictive margin model

    def observe_margin(b: int, obs) -> None:
        if predictive:
            info = obs.info if isinstance(obs.info, dict) else {}
            key = cfg.grasp.margin_key
            if key not in info:
                raise PlantError(
                    "the config has a predictive grasp margin ([grasp] margin_effect) but the plant "
                    f"reports no margin (Observation.info[{key!r}])"
                )
            margins[b] = np.atleast_1d(np.asarray(info[key], dtype=float))

    for b, (run, plant, seed) in enumerate(zip(runs, plants, seeds)):
        obs = plant.reset(seed=seed)
        observe_margin(b, obs)
        run.poses.append(np.asarray(obs.pose, dtype=float))
        run.motors.append(np.asarray(obs.motors, dtype=float))
    for k in range(kmax + 1):
        active = []
        for b, run in enumerate(runs):
            if run.reason is not None:
                continue
            if np.linalg.norm(run.target - run.poses[-1]) < thr:
                run.reason = "success"
            elif k == kmax:
                run.reason = "max_steps"
            else:
                active.append(b)
        if not active:
            break
        t0 = time.perf_counter()
        if len(active) == 1:
            r = runs[active[0]]
            plans = [planner.plan(r.poses[-1], r.motors[-1], r.target, r.previous, margins[active[0]])]
        else:
            plans = planner.plan_batch(
                [runs[b].poses[-1] for b in active],
                [runs[b].motors[-1] for b in active],
                [runs[b].target for b in active],
                [runs[b].previous for b in active],
                [margins[b] for b in active] if predictive else None,
            )
        dt = (time.perf_counter() - t0) / len(active)
        for b, plan in zip(active, plans):
            run = runs[b]
            obs = plants[b].apply(plan.first)
            observe_margin(b, obs)
            if online is not None:
                online.update(plan.first, np.asarray(obs.pose, dtype=float) - run.poses[-1])
                mu = online.mu
                if not np.array_equal(mu, planner.cfg.effects.mu):
                    planner = planner.with_effects(mu)
            run.actions.append(plan.first)
            run.costs.append(plan.cost)
            if record_terms:
                run.terms.append([plan.terms[n] for n in TERM_NAMES])
            run.latencies.append(dt)
            run.poses.append(np.asarray(obs.pose, dtype=float))
            run.motors.append(np.asarray(obs.motors, dtype=float))
            if on_step is not None:
                on_step(b, k, plan, obs)
    return [
        Episode(
            target=run.target,
            poses=np.array(run.poses),
            motors=np.array(run.motors),
            actions=np.array(run.actions, dtype=int),
            costs=np.array(run.costs),
            terms=np.array(run.terms).reshape(-1, len(TERM_NAMES)),
            latencies=np.array(run.latencies),
            success=run.reason == "success",
            reason=str(run.reason),
            threshold=thr,
            sigma=cfg.actions.sigma,
        )
        for run in runs
    ]


def run_episode(
    planner: Planner,
    plant: Plant,
    target,
    seed: SeedLike = None,
    *,
    threshold: float | None = None,
    max_steps: int | None = None,
    on_step: Callable[[int, Plan, object], None] | None = None,
    online=None,
) -> Episode:
    """Close the loop until success or ``max_steps`` actions.

    Parameters
    ----------
    planner : Planner
    plant : Plant
    target : array_like, shape (D,)
        s_d, degrees.
    seed : optional
        Passed to ``plant.reset(seed=...)``.
    threshold, max_steps : optional
        Override the config's task (1.0°/1.5°, 50 in the paper).
    on_step : callable, optional
        Called as ``on_step(k, plan, observation)`` after each action.
    online : optional
        Online updating of the effect table (see :func:`run_episodes`).

    Returns
    -------
    Episode
    """
    hook = None if on_step is None else (lambda b, k, plan, obs: on_step(k, plan, obs))
    return run_episodes(
        planner, [plant], [target], [seed], threshold=threshold, max_steps=max_steps, on_step=hook, online=online
    )[0]
