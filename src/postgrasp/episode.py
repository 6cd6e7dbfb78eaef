"""The closed loop: the only place where a planner and a plant meet."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .costs import TERM_NAMES
from .planner import Plan, Planner
from .plants.base import Plant, SeedLike
from .problem import check_pose

__all__ = ["Episode", "run_episode"]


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
        Per-term planned cost of each decision, columns :data:`postgrasp.costs.TERM_NAMES`.
    latencies : ndarray, shape (K,)
        Wall time of each decision, seconds.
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


def run_episode(
    planner: Planner,
    plant: Plant,
    target,
    seed: SeedLike = None,
    *,
    threshold: float | None = None,
    max_steps: int | None = None,
    on_step: Callable[[int, Plan, object], None] | None = None,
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

    Returns
    -------
    Episode
    """
    cfg = planner.cfg
    tgt = check_pose("target", target, cfg.n_axes)
    thr = cfg.task.threshold if threshold is None else float(threshold)
    kmax = cfg.task.max_steps if max_steps is None else int(max_steps)
    obs = plant.reset(seed=seed)
    poses = [np.asarray(obs.pose, dtype=float)]
    motors = [np.asarray(obs.motors, dtype=float)]
    actions: list[int] = []
    costs: list[float] = []
    terms: list[list[float]] = []
    lat: list[float] = []
    previous: int | None = None
    reason = "max_steps"
    for k in range(kmax + 1):
        if np.linalg.norm(tgt - poses[-1]) < thr:
            reason = "success"
            break
        if k == kmax:
            break
        t0 = time.perf_counter()
        plan = planner.plan(poses[-1], motors[-1], tgt, previous)
        lat.append(time.perf_counter() - t0)
        obs = plant.apply(plan.first)
        previous = plan.first
        actions.append(plan.first)
        costs.append(plan.cost)
        terms.append([plan.terms[n] for n in TERM_NAMES])
        poses.append(np.asarray(obs.pose, dtype=float))
        motors.append(np.asarray(obs.motors, dtype=float))
        if on_step is not None:
            on_step(k, plan, obs)
    return Episode(
        target=tgt,
        poses=np.array(poses),
        motors=np.array(motors),
        actions=np.array(actions, dtype=int),
        costs=np.array(costs),
        terms=np.array(terms).reshape(-1, len(TERM_NAMES)),
        latencies=np.array(lat),
        success=reason == "success",
        reason=reason,
        threshold=thr,
        sigma=cfg.actions.sigma,
    )
