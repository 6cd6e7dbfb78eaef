"""Gymnasium environments: the pose-adjustment task on the table plant and on the MuJoCo hand (pip extra ``gym``).

``import postgrasp`` registers ``postgrasp/PoseAdjust-v0`` (the paper's table
plant, eq. 3) and ``postgrasp/PoseAdjustMujoco-v0`` (the MuJoCo hand) with
Gymnasium when Gymnasium is imported (:mod:`postgrasp._gymhook`), so that
``import postgrasp`` itself never imports Gymnasium.  Gymnasium is imported
here and only here.

>>> import gymnasium as gym, postgrasp as pg
>>> env = gym.make("postgrasp/PoseAdjust-v0", target=[15.0, -8.0])
>>> obs, info = env.reset(seed=0)
>>> policy = pg.policies.RecedingHorizon(env.unwrapped.cfg)
>>> obs, reward, terminated, truncated, info = env.step(policy(obs, info))

The contract (docs/gym.md has the long form):

- **actions** ``Discrete(A)``, the config's action set; ``info["action_mask"]``
  (int8, shape (A,)) marks the actions that keep every motor reference in its
  range (the masked-action convention: ``action_space.sample(mask=...)``,
  also ``env.action_masks()``).  An infeasible action is refused with
  :class:`~postgrasp.errors.InputError` and never executed.
- **observation** a ``Dict``: ``pose`` (D,) and ``target`` (D,) in
  [−180, 180]°, ``motors`` (M,) in the motor range, ``previous`` the last
  executed action (``Discrete(A + 1)``, A before the first action).  All
  float64, the plant's values unchanged (a pose beyond ±180° would be
  clipped in the observation only; the paper's tasks stay far inside).
- **reward** minus the stage cost of the executed step under the config's
  weights, every term of eq. (4) evaluated at the *observed* outcome
  (s_{k+1}, m_{k+1}, the action, the previous action): an episode's return
  is minus the cost the planner's objective charges along the executed
  trajectory.  ``info["terms"]`` has the per-term stage cost.
- **terminated** when ‖s_d − s_{k+1}‖ < threshold, **truncated** at the
  config's step limit (the paper's stop rules, :class:`postgrasp.loop.StopRules`).
- **seeding** ``reset(seed=s)`` re-seeds ``np_random``; it is the only
  generator: the target sampler draws from it first, then the plant draws
  its noise from it, so with a fixed target ``reset(seed=s)`` gives the
  plant noise of ``run_episode(..., seed=s)`` and ``postgrasp simulate --seed s``.
- **render** ``render_mode="rgb_array"``: the episode figure so far (table
  plant) or the MuJoCo frame.
"""

from __future__ import annotations

import os
from typing import Any, Callable

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .costs import NO_ACTION, TERM_NAMES, build_terms
from .errors import ConfigError, InputError, PlantError
from .loop import StopRules
from .plants import make_plant
from .presets import default_targets, paper_config
from .problem import Config, PlantSpec, check_pose

__all__ = ["PoseAdjustEnv", "ENV_IDS", "POSE_BOUND", "register_envs", "stage_cost"]

#: Observation bound of the pose and target entries, degrees.
POSE_BOUND = 180.0

#: Registered ids and their fixed keyword arguments.
ENV_IDS = {"postgrasp/PoseAdjust-v0": {"plant": "table"}, "postgrasp/PoseAdjustMujoco-v0": {"plant": "mujoco"}}

_OPTIONS = ("config", "task", "target", "plant", "render_mode")


def register_envs() -> None:
    """Register :data:`ENV_IDS` with Gymnasium (again is a no-op)."""
    for env_id, kwargs in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(env_id, entry_point="postgrasp.envs:PoseAdjustEnv", kwargs=dict(kwargs))


def stage_cost(cfg: Config, terms, target, pose_next, motors_next, action: int, previous: int | None,
               margin_next=None) -> dict[str, float]:
    """The weighted cost of eq. (4)'s terms for ONE executed step, at its observed outcome.

    The terms' own stage evaluation (:meth:`postgrasp.costs.CostTerm.stage`)
    with a batch of one: the same arithmetic the planner's search charges a
    predicted step.

    Parameters
    ----------
    cfg : Config
    terms : tuple of CostTerm
        :func:`postgrasp.costs.build_terms` of ``cfg``.
    target, pose_next : ndarray, shape (D,)
    motors_next : ndarray, shape (M,)
    action : int
    previous : int or None
        The action executed before ``action`` (None: none).
    margin_next : ndarray, optional
        Observed grasp margins after the step (a predictive margin model only).

    Returns
    -------
    dict of str to float, in :data:`postgrasp.costs.TERM_NAMES` order
    """
    a = np.array([int(action)])
    prev = np.array([NO_ACTION if previous is None else int(previous)])
    g = None if (margin_next is None or not cfg.grasp.predictive) else np.atleast_2d(margin_next)
    s, m = np.atleast_2d(pose_next), np.atleast_2d(motors_next)
    return {t.name: float(t.stage(target, s, m, a, prev, g)[0]) for t in terms}


class PoseAdjustEnv(gym.Env):
    """Adjust the pose of a held object by finite motor-reference increments.

    Parameters
    ----------
    config : str, PathLike or Config, optional
        A TOML config file or a :class:`~postgrasp.problem.Config`; default
        the paper's preset for ``task``.
    task : {"2d", "tilt"}, optional
        The paper preset to use when ``config`` is None (default ``"2d"``).
    target : array_like or callable, optional
        A fixed target (D,), several targets (n, D) drawn uniformly each
        reset, or ``sampler(np_random) -> (D,)``.  Default: the config's
        ``task.target``, else the paper's targets of the task (table plant)
        or the hand's reachable targets (MuJoCo, :data:`postgrasp.presets.MUJOCO_2D_TARGETS`).
    plant : {"table", "mujoco"}, optional
        The plant kind (set by the registered id); default the config's.
    render_mode : {"rgb_array"}, optional

    Raises
    ------
    postgrasp.errors.ConfigError
        An unknown keyword, a bad config, task, target or plant.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, config=None, task: str | None = None, target=None, plant: str | None = None,
                 render_mode: str | None = None, **unknown):
        if unknown:
            key = next(iter(unknown))
            raise ConfigError(key, unknown[key], f"is not an option of the postgrasp environments ({', '.join(_OPTIONS)})")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError("render_mode", render_mode, "must be None or 'rgb_array'")
        self.cfg = _resolve_config(config, task, plant)
        self.render_mode = render_mode
        cfg = self.cfg
        if cfg.plant.kind == "mujoco":
            from .plants.mujoco.render import choose_gl

            try:  # before MuJoCo is first imported, so that any env made later in the process can render
                choose_gl()
            except PlantError:
                if render_mode is not None:
                    raise
        self._sampler = _target_sampler(target, cfg)
        self.plant = make_plant(cfg)
        self.rules = StopRules.of(cfg)
        self.terms = build_terms(cfg)
        A, M, D = cfg.actions.n_actions, cfg.actions.n_motors, cfg.n_axes
        self.action_space = spaces.Discrete(A)
        lo, hi = cfg.motors.lower, cfg.motors.upper
        self.observation_space = spaces.Dict({
            "pose": spaces.Box(-POSE_BOUND, POSE_BOUND, (D,), np.float64),
            "motors": spaces.Box(lo, hi, (M,), np.float64),
            "target": spaces.Box(-POSE_BOUND, POSE_BOUND, (D,), np.float64),
            "previous": spaces.Discrete(A + 1),
        })
        self._incr = cfg.actions.increments
        self._margin_key = cfg.grasp.margin_key if cfg.grasp.predictive else None
        self._history: list | None = None
        self._done = False

    # ------------------------------------------------------------------ Gymnasium API

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode: draw the target (``options={"target": ...}`` fixes it), reset the plant."""
        super().reset(seed=seed)
        options = dict(options or {})
        fixed = options.pop("target", None)
        if options:
            key = next(iter(options))
            raise ConfigError(f"options.{key}", options[key], "is not a reset option (target)")
        rng = self.np_random
        self.target = self._sampler(rng) if fixed is None else _check_target("options.target", fixed, self.cfg)
        obs = self.plant.reset(seed=rng)  # the plant draws from np_random too
        self._observed(obs)
        self.k = 0
        self.previous: int | None = None
        self._history = [(self.pose, self.motors, None)]
        self._done = False
        return self._obs(), self._info({})

    def step(self, action):
        """Execute one action; the reward is minus its stage cost at the observed outcome."""
        if self._history is None or self._done:
            raise gym.error.ResetNeeded("call reset() before step() (and after an episode ends)")
        a = self._check_action(action)
        obs = self.plant.apply(a)
        self._observed(obs)
        terms = stage_cost(self.cfg, self.terms, self.target, self.pose, self.motors, a, self.previous, self.margin)
        self.previous = a
        self.k += 1
        self._history.append((self.pose, self.motors, a))
        err = self.error
        terminated = self.rules.threshold is not None and err < self.rules.threshold
        truncated = not terminated and self.k >= self.rules.max_steps
        self._done = terminated or truncated
        return self._obs(), -float(sum(terms.values())), bool(terminated), bool(truncated), self._info(terms)

    def render(self):
        """An RGB frame (H, W, 3) uint8: the MuJoCo hand, or the episode figure so far (table plant)."""
        if self.render_mode is None:
            gym.logger.warn("render() without render_mode: make the environment with render_mode='rgb_array'")
            return None
        if self._history is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        if self.cfg.plant.kind == "mujoco":
            from .plants.mujoco.render import render_rgb

            return render_rgb(self.plant, size=(240, 320))
        return _figure_rgb(self)

    def action_masks(self) -> np.ndarray:
        """The feasible actions now (bool, shape (A,)): the ``MaskablePPO`` convention."""
        return self._mask().astype(bool)

    # ------------------------------------------------------------------ helpers

    @property
    def error(self) -> float:
        """‖s_d − s_k‖₂ of the current observation."""
        d = self.target - self.pose
        return float(np.sqrt(d.dot(d)))

    def _observed(self, obs) -> None:
        self.pose = np.asarray(obs.pose, dtype=float).copy()
        self.motors = np.asarray(obs.motors, dtype=float).copy()
        self.plant_info = obs.info if isinstance(obs.info, dict) else {}
        self.margin = None
        if self._margin_key is not None:
            if self._margin_key not in self.plant_info:
                raise PlantError(f"the config has a predictive grasp margin but the plant reports no margin "
                                 f"(Observation.info[{self._margin_key!r}])")
            self.margin = np.atleast_1d(np.asarray(self.plant_info[self._margin_key], dtype=float))

    def _mask(self) -> np.ndarray:
        nxt = self.motors[None, :] + self._incr
        ok = np.all((nxt >= self.cfg.motors.lower) & (nxt <= self.cfg.motors.upper), axis=1)
        return ok.astype(np.int8)

    def _check_action(self, action) -> int:
        A = self.action_space.n
        if isinstance(action, np.ndarray) and action.shape == ():
            action = action.item()
        if isinstance(action, bool) or not isinstance(action, (int, np.integer)) or not 0 <= action < A:
            raise InputError("action", action, f"must be an action index in 0..{A - 1}")
        a = int(action)
        if not self._mask()[a]:
            nxt = self.motors + self._incr[a]
            lo, hi = self.cfg.motors.lower, self.cfg.motors.upper
            raise InputError("action", a, f"would move the motor references to {nxt.tolist()}, outside "
                             f"[{lo:g}, {hi:g}]; info['action_mask'] marks the feasible actions")
        return a

    def _obs(self) -> dict:
        prev = self.action_space.n if self.previous is None else self.previous
        return {
            "pose": np.clip(self.pose, -POSE_BOUND, POSE_BOUND),
            "motors": self.motors.copy(),
            "target": self.target.copy(),
            "previous": np.int64(prev),
        }

    def _info(self, terms: dict) -> dict:
        info = {"action_mask": self._mask(), "error": self.error, "k": self.k,
                "success": bool(self.rules.threshold is not None and self.error < self.rules.threshold)}
        if terms:
            info["terms"] = {n: terms[n] for n in TERM_NAMES}
        if self.margin is not None:
            info["margin"] = self.margin.copy()
        return info

    def episode(self):
        """The episode so far as an :class:`~postgrasp.episode.Episode` (costs NaN: the env does not plan)."""
        from .episode import Episode

        poses = np.array([h[0] for h in self._history])
        motors = np.array([h[1] for h in self._history])
        actions = np.array([h[2] for h in self._history[1:]], dtype=int)
        K = actions.size
        success = bool(self.rules.threshold is not None and self.error < self.rules.threshold)
        reason = "success" if success else ("max_steps" if self.k >= self.rules.max_steps else "running")
        return Episode(self.target.copy(), poses, motors, actions, np.full(K, np.nan),
                       np.zeros((0, len(TERM_NAMES))), np.full(K, np.nan), success, reason,
                       float(self.rules.threshold or 0.0), self.cfg.actions.sigma)


# ----------------------------------------------------------------------------- construction helpers


def _resolve_config(config, task: str | None, plant: str | None) -> Config:
    if config is None:
        cfg = paper_config("2d" if task is None else task)
    elif task is not None:
        raise ConfigError("task", task, "selects a paper preset; a config defines its own task (leave task out)")
    elif isinstance(config, Config):
        cfg = config
    elif isinstance(config, (str, os.PathLike)):
        from .io.config import load_config

        cfg = load_config(config)
    else:
        raise ConfigError("config", config, "must be a TOML file path or a postgrasp Config")
    if plant is not None and plant != cfg.plant.kind:
        from .plants import PLANT_KINDS

        if plant not in PLANT_KINDS:
            raise ConfigError("plant", plant, f"must be one of {', '.join(PLANT_KINDS)}")
        cfg = cfg.replace(plant=PlantSpec(kind=plant, effect_error=cfg.plant.effect_error, noise_sd=cfg.plant.noise_sd))
    return cfg


def _check_target(field: str, value, cfg: Config) -> np.ndarray:
    t = check_pose(field, value, cfg.n_axes)
    if np.any(np.abs(t) > POSE_BOUND):
        raise ConfigError(field, t.tolist(), f"must lie within ±{POSE_BOUND:g}°")
    return t


def _target_sampler(target, cfg: Config) -> Callable[[np.random.Generator], np.ndarray]:
    if callable(target):
        def sample(rng):
            return _check_target("target", target(rng), cfg)
        return sample
    if target is None:
        if cfg.task.target is not None:
            target = cfg.task.target
        else:
            target = default_targets(cfg.n_axes, cfg.plant.kind)
    arr = np.asarray(target, dtype=float) if not isinstance(target, np.ndarray) else target
    if arr.ndim == 2:
        choices = [_check_target(f"target[{i}]", row, cfg) for i, row in enumerate(arr)]
        if not choices:
            raise ConfigError("target", [], "must hold at least one target")
        return lambda rng: choices[int(rng.integers(len(choices)))].copy()
    fixed = _check_target("target", target, cfg)
    return lambda rng: fixed.copy()


def _figure_rgb(env: PoseAdjustEnv) -> np.ndarray:
    from .plots import episode_figure, pyplot

    fig = episode_figure(env.episode(), env.cfg, f"{env.cfg.name}, target {env.target.tolist()}, step {env.k}")
    fig.set_dpi(60)
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    pyplot().close(fig)
    return rgb
