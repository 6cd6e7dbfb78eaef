"""Policies: the receding-horizon planner over the Gymnasium environment's observations, and the baselines.

:class:`RecedingHorizon` turns the planner into a policy over the observations
of :class:`postgrasp.envs.PoseAdjustEnv` (one observation, or a batch from a
vector environment); through the environment it makes exactly the decisions
:func:`postgrasp.run_episode` makes.

The baselines of ``postgrasp study baselines`` are loop policies
(:class:`postgrasp.loop.Policy`: ``decide(tracks)``), named in :data:`POLICIES`
and run by :func:`run_policy_trials` (what :func:`postgrasp.trials.run_chunk`
calls for a :class:`~postgrasp.trials.TrialSpec` with a ``policy``):

- ``planner``: the config's receding-horizon planner (:class:`~postgrasp.loop.PlannerPolicy`;
  greedy is the planner at H = 1);
- ``random``: a uniformly random feasible action (:class:`RandomFeasible`);
- ``resolved_rate``: the continuous resolved-rate controller (:class:`ResolvedRate`):
  Δm = J⁺ (s_d − s), J the least-squares motor Jacobian of the config's table,
  scaled down so that no motor moves more than the action step δ, executed
  as a continuous reference increment (plants with
  :class:`~postgrasp.plants.base.ContinuousPlant`);
- ``nearest_rate``: the same Δm mapped to the feasible action nearest to it;
- ``planner+online:NAME``: the planner with the online learner NAME of
  :func:`postgrasp.adapt.make_learner` (``thompson``, ``bayes``, ``median``).

A continuous decision is an :class:`Increment`; its episode's ``sigma`` is
the set of distinct increments / δ it executed and its ``actions`` index
them, so that action energy (Σ‖Δm/δ‖²) and switches (a change of increment)
are the metrics of :func:`postgrasp.episode_metrics` unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from .episode import Episode
from .errors import ConfigError, InputError, PlantError
from .loop import Loop, PlannerPolicy, PlantActuator, Stop, StopRules
from .planner import Planner
from .plants import make_plant
from .plants.base import ContinuousPlant, motor_jacobian
from .problem import Config

__all__ = ["RecedingHorizon", "RandomFeasible", "ResolvedRate", "Increment", "POLICIES", "make_policy",
           "run_policy_trials"]

#: The policy names of :func:`make_policy` (``planner+online:NAME`` besides).
POLICIES = ("planner", "random", "resolved_rate", "nearest_rate")
ONLINE = "planner+online:"


class RecedingHorizon:
    """The receding-horizon planner as a policy: ``policy(obs, info) -> action``, or SB3's ``predict``.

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
    It reads both observation layouts of :class:`postgrasp.envs.PoseAdjustEnv`:
    the dict one and the flat one (Gymnasium's flattening of the dict: margin
    (K, predictive configs only), motors (M), pose (D), previous one-hot (A + 1),
    target (D)), unnormalised (a ``VecNormalize`` in front would change them).
    ``previous`` is the switching term's a_{k−1} (A: none); with a predictive
    margin model the observed margins come from the observation (or ``info["margin"]``).
    A batch (a vector environment's stacked observations) is planned with
    :meth:`~postgrasp.planner.Planner.plan_batch`, whose plans equal the single ones.
    """

    def __init__(self, cfg: Config, search: str | None = None, horizon: int | None = None):
        self.planner = Planner(cfg, search=search, horizon=horizon)
        self.n_actions = cfg.actions.n_actions
        K, M, D = cfg.grasp.n_margins, cfg.actions.n_motors, cfg.n_axes
        edges = np.cumsum([0, K, M, D, self.n_actions + 1, D])
        self._flat = dict(zip(("margin", "motors", "pose", "previous", "target"),
                              (slice(int(lo), int(hi)) for lo, hi in pairwise(edges))))
        self._size = int(edges[-1])
        self._margins = K > 0
        self.plan = None

    def _previous(self, value) -> int | None:
        p = int(value)
        return None if p == self.n_actions else p

    def _fields(self, obs) -> dict:
        """The dict observation (one or a batch) of either layout."""
        if isinstance(obs, Mapping):
            return obs
        x = np.asarray(obs, dtype=float)
        if x.shape[-1:] != (self._size,):
            raise InputError("obs", list(x.shape), f"must be a dict observation or a flat one of {self._size} "
                             "entries (the environment's observation_space)")
        out = {k: x[..., s] for k, s in self._flat.items()}
        out["previous"] = np.argmax(out["previous"], axis=-1)
        if not self._margins:
            del out["margin"]
        return out

    def __call__(self, obs, info: dict | None = None):
        obs = self._fields(obs)
        pose = np.asarray(obs["pose"], dtype=float)
        margin = obs.get("margin", None if info is None else info.get("margin"))
        if pose.ndim == 1:
            self.plan = self.planner.plan(pose, obs["motors"], obs["target"], self._previous(obs["previous"]), margin)
            return self.plan.first
        prev = [self._previous(p) for p in np.asarray(obs["previous"]).reshape(-1)]
        margins = None if margin is None else list(np.asarray(margin, dtype=float))
        plans = self.planner.plan_batch(pose, obs["motors"], obs["target"], prev, margins)
        self.plan = plans
        return np.array([p.first for p in plans], dtype=np.int64)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """Stable-Baselines3's ``predict``: ``(actions, state)`` for one observation or a vector env's batch.

        Parameters
        ----------
        observation : ndarray or dict of ndarray
            One observation of the environment's space, or a batch with a leading axis.
        state, episode_start
            Unused (the planner has no recurrent state); ``state`` is returned as given.
        deterministic : bool
            Unused: the planner is deterministic.

        Returns
        -------
        actions : ndarray of int64
            Shape () for one observation, (n,) for a batch.
        state : tuple of ndarray or None
            ``state`` unchanged.
        """
        return np.asarray(self(observation), dtype=np.int64), state


# ----------------------------------------------------------------------------- baselines (loop policies)


@dataclass(frozen=True, eq=False)
class Increment:
    """A continuous decision: move the references by ``delta`` (M,), degrees."""

    delta: np.ndarray


def _feasible(cfg: Config, refs: np.ndarray) -> np.ndarray:
    nxt = refs[None, :] + cfg.actions.increments
    return np.all((nxt >= cfg.motors.lower) & (nxt <= cfg.motors.upper), axis=1)


class RandomFeasible:
    """A uniformly random action among those that keep every reference in range.

    Parameters
    ----------
    cfg : Config
    rng : numpy.random.Generator
    """

    margin_key = None

    def __init__(self, cfg: Config, rng: np.random.Generator):
        self.cfg, self.rng = cfg, rng

    def decide(self, tracks):
        out = []
        for tr in tracks:
            ok = np.flatnonzero(_feasible(self.cfg, tr.steps[-1].refs))
            if ok.size == 0:
                raise Stop("infeasible", "no action keeps the motor references in range")
            out.append((int(ok[self.rng.integers(ok.size)]), None))
        return out

    def use_effects(self, mu) -> None:
        """Random decisions use no model."""


class ResolvedRate:
    """Resolved-rate control on the config's table: Δm = J⁺ (s_d − s), limited to the action step.

    Parameters
    ----------
    cfg : Config
    nearest : bool
        Execute the feasible action whose increment δσ_a is nearest to Δm
        (ties: the lowest index) instead of Δm itself.
    gain : float
        Δm = gain · J⁺ (s_d − s) before the limit (1: the whole error at once, in the linear model).

    Notes
    -----
    J (D, M) is :func:`~postgrasp.plants.base.motor_jacobian` of δσ and μ.
    Δm is scaled by one factor so that ``max_j |Δm_j| ≤ δ`` (its direction kept),
    then each reference is kept inside the motor range.
    """

    margin_key = None

    def __init__(self, cfg: Config, nearest: bool = False, gain: float = 1.0):
        self.cfg, self.nearest, self.gain = cfg, bool(nearest), float(gain)
        self.use_effects(cfg.effects.mu)

    def use_effects(self, mu) -> None:
        self.jacobian = motor_jacobian(self.cfg.actions.increments, mu)
        self.pinv = np.linalg.pinv(self.jacobian)

    def increment(self, pose, refs, target) -> np.ndarray:
        """The limited Δm (M,) from pose s, references m, target s_d."""
        dm = self.gain * (self.pinv @ (np.asarray(target, dtype=float) - pose))
        step = self.cfg.actions.step
        peak = float(np.max(np.abs(dm))) if dm.size else 0.0
        if peak > step:
            dm = dm * (step / peak)
        lo, hi = self.cfg.motors.lower, self.cfg.motors.upper
        return np.clip(refs + dm, lo, hi) - refs

    def decide(self, tracks):
        out = []
        for tr in tracks:
            s = tr.steps[-1]
            dm = self.increment(s.pose, s.refs, tr.target)
            if not self.nearest:
                out.append((Increment(dm), None))
                continue
            ok = _feasible(self.cfg, s.refs)
            if not ok.any():
                raise Stop("infeasible", "no action keeps the motor references in range")
            dist = np.einsum("am,am->a", self.cfg.actions.increments - dm, self.cfg.actions.increments - dm)
            dist[~ok] = np.inf
            out.append((int(np.argmin(dist)), None))
        return out


def make_policy(name: str, cfg: Config, rng: np.random.Generator | None = None, stream=None):
    """The loop policy ``name`` for ``cfg`` and its learner (or None): ``(policy, learner)``.

    ``planner`` learns online as ``run_episode`` does (the config's ``[online] method``, usually off);
    ``planner+online:NAME`` with the learner NAME of :func:`postgrasp.adapt.make_learner`, seeded from
    the plant's ``stream`` as ``run_episode`` seeds it (:func:`postgrasp.adapt.learner_seed`).

    Raises
    ------
    ConfigError
        An unknown name (or an unknown learner in ``planner+online:NAME``).
    """
    from .trials import planner_for

    if name == "random":
        return RandomFeasible(cfg, rng if rng is not None else np.random.default_rng()), None
    if name in ("resolved_rate", "nearest_rate"):
        return ResolvedRate(cfg, nearest=name == "nearest_rate"), None
    if name == "planner" or name.startswith(ONLINE):
        from .adapt import learner_seed, make_learner
        from .loop import EffectLearner

        model = make_learner(cfg, None if name == "planner" else name[len(ONLINE):])
        if model is None:
            return PlannerPolicy(planner_for(cfg)), None
        model.reset(seed=learner_seed(stream))
        return PlannerPolicy(planner_for(cfg)), EffectLearner(model)
    raise ConfigError("policy", name, f"must be one of {', '.join(POLICIES)} or {ONLINE}NAME")


class _Actuator(PlantActuator):
    """Simulated plants for the baselines: continuous increments too, and a refused request ends the episode."""

    def execute(self, b, step):
        plant = self.plants[b]
        try:
            if isinstance(step.action, Increment):
                if not isinstance(plant, ContinuousPlant):
                    raise ConfigError("policy", "resolved_rate", f"needs a plant that accepts continuous references "
                                      f"(apply_increment); {type(plant).__name__} does not")
                obs = plant.apply_increment(step.action.delta)
                step.command, step.executed = obs.motors, True
                return obs
            return super().execute(b, step)
        except PlantError as exc:
            raise Stop("error", str(exc)) from None


def _episode(track, rules: StopRules, cfg: Config) -> Episode:
    steps = track.steps
    decided = steps[:-1]
    if decided and isinstance(decided[0].action, Increment):
        incs = np.array([s.action.delta for s in decided]) / cfg.actions.step
        sigma, inverse = np.unique(incs, axis=0, return_inverse=True)
        for s, a in zip(decided, np.asarray(inverse).reshape(-1)):
            s.action = int(a)
    else:
        sigma = cfg.actions.sigma
    return Episode.from_steps(steps, track.target, track.reason, rules.threshold, sigma, terms=False)


def run_policy_trials(specs, streams) -> list[Episode]:
    """The episodes of trial specs with a ``policy`` (one at a time; a plant reused across a config's trials).

    ``streams[i]`` seeds the plant of ``specs[i]``; a policy with randomness draws from
    ``SeedSequence(seed, spawn_key=(*key, 0))``.  A request the plant refuses (a lost grasp)
    ends the episode with reason ``"error"``.
    """
    out = []
    plants: dict[int, object] = {}
    for spec, stream in zip(specs, streams):
        cfg = spec.config
        plant = plants.get(id(cfg))
        if plant is None:
            plant = plants[id(cfg)] = make_plant(cfg)
        rng = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(*spec.key, 0)))
        policy, learner = make_policy(spec.policy, cfg, rng, stream)
        rules = StopRules.of(cfg)
        side = _Actuator([plant])
        loop = Loop(policy, side, rules, learner=learner, record_terms=False)
        try:
            first = side.start([stream])
        except PlantError as exc:
            raise PlantError(f"{spec.policy}: the plant could not start: {exc}") from None
        loop.begin([np.asarray(spec.target, dtype=float)], first)
        out.append(_episode(loop.run()[0], rules, cfg))
    return out
