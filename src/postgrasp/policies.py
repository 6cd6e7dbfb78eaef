"""Policies: the receding-horizon planner over the Gymnasium environment's observations, and the baselines.

:class:`RecedingHorizon` turns the planner into a policy over the observations
of :class:`postgrasp.envs.PoseAdjustEnv` (one observation, or a batch from a
vector environment); through the environment it makes exactly the decisions
:func:`postgrasp.run_episode` makes.

The baselines of ``postgrasp study baselines`` are loop policies
(:class:`postgrasp.loop.Policy`: ``decide(tracks)``) in :mod:`postgrasp.baseline_policies`.
"""

from __future__ import annotations

import numpy as np

from .planner import Planner
from .problem import Config

__all__ = ["RecedingHorizon"]


class RecedingHorizon:
    """The receding-horizon planner as a policy: ``policy(obs, info) -> action``.

    Parameters
    ----------
    cfg : Config
        The environment's config (``env.unwrapped.cfg``).
    search : str, optional
        Overrides ``cfg.search``.
    horizon : int, optional
        Overrides ``cfg.horizon``.

    Notes
    -----
    The observation's ``previous`` entry is the switching term's a_{k−1}
    (A: none); with a predictive margin model the observed margins come
    from ``info["margin"]``.  A batch (a vector environment's stacked
    observations) is planned with :meth:`~postgrasp.planner.Planner.plan_batch`,
    whose plans equal the single ones.
    """

    def __init__(self, cfg: Config, search: str | None = None, horizon: int | None = None):
        self.planner = Planner(cfg, search=search, horizon=horizon)
        self.n_actions = cfg.actions.n_actions
        self.plan = None

    def _previous(self, value) -> int | None:
        p = int(value)
        return None if p == self.n_actions else p

    def __call__(self, obs: dict, info: dict | None = None):
        pose = np.asarray(obs["pose"], dtype=float)
        margin = None if info is None else info.get("margin")
        if pose.ndim == 1:
            self.plan = self.planner.plan(pose, obs["motors"], obs["target"], self._previous(obs["previous"]), margin)
            return self.plan.first
        prev = [self._previous(p) for p in np.asarray(obs["previous"]).reshape(-1)]
        margins = None if margin is None else list(np.asarray(margin, dtype=float))
        plans = self.planner.plan_batch(pose, obs["motors"], obs["target"], prev, margins)
        self.plan = plans
        return np.array([p.first for p in plans], dtype=np.int64)
