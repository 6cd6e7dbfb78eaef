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

- **actions** ``Discrete(A)``, the config's action set; every action is
  accepted.  ``info["action_mask"]`` (int8, shape (A,)) and
  ``env.action_masks()`` (bool, the ``MaskablePPO`` convention) mark the
  actions that keep every motor reference in its range.  An infeasible
  action follows the ``infeasible`` option: ``"hold"`` (default) executes
  nothing and charges the stage cost of the refused step (the pose held, the
  motor references it asked for, so P_lim charges the overshoot);
  ``"terminate"`` ends the episode and charges that cost once per step left
  to the config's step limit (what holding until then would cost).  A plant
  failure (the MuJoCo hand losing its grasp) ends the episode the same way,
  with ``info["plant_error"]``.
- **observation** ``observation="flat"`` (default): one float64 ``Box``,
  :func:`gymnasium.spaces.flatten` of the dict observation (``observation="dict"``):
  ``motors`` (M,), ``pose`` (D,), ``previous`` one-hot (A + 1,), ``target`` (D,)
  (and ``margin`` (K,) first with a predictive margin model); ``pose`` and
  ``target`` in [−180, 180]°, ``previous`` the last executed action (A before the first).
- **reward** minus the stage cost of the executed step under the config's
  weights, every term of eq. (4) evaluated at the *observed* outcome
  (s_{k+1}, m_{k+1}, the action, the previous action): an episode's return
  is minus the cost the planner's objective charges along the executed
  trajectory.  ``info["terms"]`` has the per-term stage cost.
- **terminated** when ‖s_d − s_{k+1}‖ < threshold (``info["is_success"]``,
  also ``info["success"]``); **truncated** at the step limit: under
  ``gymnasium.make`` Gymnasium's ``TimeLimit`` (``max_episode_steps``,
  registered as the config default 50) is the only limit; an environment
  constructed directly truncates at its config's ``task.max_steps``.
- **seeding** ``reset(seed=s)`` re-seeds ``np_random``; it is the only
  generator: the target sampler draws from it first, then the plant draws
  its noise from it, so with a fixed target ``reset(seed=s)`` gives the
  plant noise of ``run_episode(..., seed=s)`` and ``postgrasp simulate --seed s``.
- **render** ``render_mode="rgb_array"``: a frame drawn with numpy (table
  plant: the pose plane and the motor references) or the MuJoCo frame.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any, Callable

import numpy as np

try:
    import gymnasium as gym
    from gymnasium import spaces
except ModuleNotFoundError as exc:  # the optional extra: one line that names it
    raise ModuleNotFoundError(f"postgrasp.envs needs the gym extra: pip install 'postgrasp[gym]' ({exc.name})",
                              name=exc.name) from None

from .costs import NO_ACTION, TERM_NAMES, build_terms
from .errors import ConfigError, InputError, PlantError
from .loop import StopRules
from .plants import make_plant
from .presets import default_targets, paper_config
from .problem import Config, PlantSpec, Task, check_pose

__all__ = ["ENV_IDS", "INFEASIBLE_RULES", "MAX_EPISODE_STEPS", "OBSERVATIONS", "POSE_BOUND", "PoseAdjustEnv",
           "register_envs", "stage_cost"]

#: Observation bound of the pose and target entries, degrees.
POSE_BOUND = 180.0

#: Registered ids and their fixed keyword arguments.
ENV_IDS = {"postgrasp/PoseAdjust-v0": {"plant": "table"}, "postgrasp/PoseAdjustMujoco-v0": {"plant": "mujoco"}}

#: What an infeasible action does (the first is the default): see :class:`PoseAdjustEnv`.
INFEASIBLE_RULES = ("hold", "terminate")

#: The observation layouts (the first is the default).
OBSERVATIONS = ("flat", "dict")

#: The registered ``max_episode_steps``: the config default of ``task.max_steps`` (the paper's 50).
MAX_EPISODE_STEPS = next(f.default for f in dataclasses.fields(Task) if f.name == "max_steps")

_OPTIONS = ("config", "task", "target", "plant", "render_mode", "infeasible", "observation")


def register_envs() -> None:
    """Register :data:`ENV_IDS` with Gymnasium, step limit :data:`MAX_EPISODE_STEPS` (again is a no-op)."""
    for env_id, kwargs in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(env_id, entry_point="postgrasp.envs:PoseAdjustEnv", kwargs=dict(kwargs),
                         max_episode_steps=MAX_EPISODE_STEPS)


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


def _choice(field: str, value, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ConfigError(field, value, f"must be one of {', '.join(repr(x) for x in allowed)}")
    return value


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
    infeasible : {"hold", "terminate"}, optional
        An action that would take a motor reference out of its range:
        ``"hold"`` (default) executes nothing (the state, ``previous`` and the
        plant unchanged; the step counts) and the reward is minus the stage
        cost of the refused step at the pose held and the references it asked
        for; ``"terminate"`` also executes nothing but ends the episode, the
        reward being that cost times the steps left to ``task.max_steps``
        (at least one).  ``info["infeasible"]`` is True on such a step.
    observation : {"flat", "dict"}, optional
        ``"flat"`` (default): a float64 ``Box``, ``gymnasium.spaces.flatten``
        of the ``"dict"`` observation (``env.unwrapped.dict_space``).

    Raises
    ------
    postgrasp.errors.ConfigError
        An unknown keyword, a bad config, task, target, plant or option value.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, config=None, task: str | None = None, target=None, plant: str | None = None,
                 render_mode: str | None = None, infeasible: str = "hold", observation: str = "flat", **unknown):
        if unknown:
            key = next(iter(unknown))
            raise ConfigError(key, unknown[key],
                              f"is not an option of the postgrasp environments ({', '.join(_OPTIONS)})")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError("render_mode", render_mode, "must be None or 'rgb_array'")
        self.infeasible = _choice("infeasible", infeasible, INFEASIBLE_RULES)
        self.observation = _choice("observation", observation, OBSERVATIONS)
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
        self.action_space = spaces.Discrete(cfg.actions.n_actions)
        self.dict_space = _dict_space(cfg)
        self.observation_space = self.dict_space if observation == "dict" else spaces.flatten_space(self.dict_space)
        self._incr = cfg.actions.increments
        self._onehot = np.eye(cfg.actions.n_actions + 1)
        self._margin_key = cfg.grasp.margin_key if cfg.grasp.predictive else None
        self._history: list | None = None
        self._done = False
        self._limit: int | None = None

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
        # Under gymnasium.make (a spec), TimeLimit is the one step limit; made directly, the config's.
        self._limit = self.rules.max_steps if self.spec is None else None
        return self._obs(), self._info({})

    def step(self, action):
        """Execute one action; the reward is minus its stage cost at the observed outcome.

        Every action of the action space is accepted: an infeasible one follows
        the ``infeasible`` rule, a plant failure ends the episode.
        """
        if self._history is None or self._done:
            raise gym.error.ResetNeeded("call reset() before step() (and after an episode ends)")
        a = self._check_action(action)
        if not self._mask()[a]:
            return self._refused(a, self.infeasible == "terminate", {"infeasible": True})
        try:
            obs = self.plant.apply(a)
        except PlantError as exc:  # e.g. the hand lost its grasp: the episode ends, the learner goes on
            return self._refused(a, True, {"plant_error": str(exc)})
        self._observed(obs)
        terms = stage_cost(self.cfg, self.terms, self.target, self.pose, self.motors, a, self.previous, self.margin)
        self.previous = a
        self.k += 1
        self._history.append((self.pose, self.motors, a))
        terminated = self._success()
        truncated = not terminated and self._limit is not None and self.k >= self._limit
        self._done = terminated or truncated
        return self._obs(), -float(sum(terms.values())), bool(terminated), bool(truncated), self._info(terms)

    def _refused(self, a: int, end: bool, extra: dict):
        """A step that executes nothing: charged at the pose held and the references ``a`` asked for.

        ``info["terms"]`` is that one step's cost; ending the episode charges it once per step left.
        """
        asked = self.motors + self._incr[a]
        terms = stage_cost(self.cfg, self.terms, self.target, self.pose, asked, a, self.previous, self.margin)
        times = max(1, self.rules.max_steps - self.k) if end else 1
        self.k += 1
        truncated = not end and self._limit is not None and self.k >= self._limit
        self._done = end or truncated
        info = {**self._info(terms), **extra}
        return self._obs(), -times * float(sum(terms.values())), bool(end), bool(truncated), info

    def render(self):
        """An RGB frame (H, W, 3) uint8: the MuJoCo hand, or the pose plane and motor references (table plant)."""
        if self.render_mode is None:
            gym.logger.warn("render() without render_mode: make the environment with render_mode='rgb_array'")
            return None
        if self._history is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        if self.cfg.plant.kind == "mujoco":
            from .plants.mujoco.render import render_rgb

            return render_rgb(self.plant, size=(240, 320))
        return _table_frame(self)

    def action_masks(self) -> np.ndarray:
        """The feasible actions now (bool, shape (A,)): the ``MaskablePPO`` convention."""
        return self._mask().astype(bool)

    # ------------------------------------------------------------------ helpers

    @property
    def error(self) -> float:
        """‖s_d − s_k‖₂ of the current observation."""
        d = self.target - self.pose
        return float(np.sqrt(d.dot(d)))

    def _success(self) -> bool:
        return bool(self.rules.threshold is not None and self.error < self.rules.threshold)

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
        nxt = self.motors[None, :] + self._incr
        self._feasible = np.all((nxt >= self.cfg.motors.lower) & (nxt <= self.cfg.motors.upper), axis=1).astype(np.int8)

    def _mask(self) -> np.ndarray:
        """The feasible actions (int8, (A,)) at the current references (computed once per observation)."""
        return self._feasible

    def _check_action(self, action) -> int:
        A = self.action_space.n
        if isinstance(action, np.ndarray) and action.shape == ():
            action = action.item()
        if isinstance(action, bool) or not isinstance(action, (int, np.integer)) or not 0 <= action < A:
            raise InputError("action", action, f"must be an action index in 0..{A - 1} (the action space)")
        return int(action)

    def _obs(self):
        prev = self.action_space.n if self.previous is None else self.previous
        pose = np.clip(self.pose, -POSE_BOUND, POSE_BOUND)
        if self.observation == "flat":  # = spaces.flatten(self.dict_space, the dict), keys in its order
            head = () if self._margin_key is None else (self.margin,)
            return np.concatenate((*head, self.motors, pose, self._onehot[prev], self.target))
        obs = {"pose": pose, "motors": self.motors.copy(), "target": self.target.copy(), "previous": np.int64(prev)}
        if self._margin_key is not None:
            obs["margin"] = self.margin.copy()
        return obs

    def _info(self, terms: dict) -> dict:
        success = self._success()
        info = {"action_mask": self._mask().copy(), "error": self.error, "k": self.k, "is_success": success,
                "success": success, "infeasible": False}
        if terms:
            info["terms"] = {n: terms[n] for n in TERM_NAMES}
        if self.margin is not None:
            info["margin"] = self.margin.copy()
        return info

    def episode(self):
        """The episode so far as an :class:`~postgrasp.episode.Episode` (executed steps only; costs NaN)."""
        from .episode import Episode

        poses = np.array([h[0] for h in self._history])
        motors = np.array([h[1] for h in self._history])
        actions = np.array([h[2] for h in self._history[1:]], dtype=int)
        K = actions.size
        success = self._success()
        reason = "success" if success else ("max_steps" if self.k >= self.rules.max_steps else "running")
        return Episode(self.target.copy(), poses, motors, actions, np.full(K, np.nan),
                       np.zeros((0, len(TERM_NAMES))), np.full(K, np.nan), success, reason,
                       float(self.rules.threshold or 0.0), self.cfg.actions.sigma)


def _dict_space(cfg: Config) -> spaces.Dict:
    """The ``"dict"`` observation space (Gymnasium orders its keys: margin, motors, pose, previous, target)."""
    A, M, D = cfg.actions.n_actions, cfg.actions.n_motors, cfg.n_axes
    parts = {
        "pose": spaces.Box(-POSE_BOUND, POSE_BOUND, (D,), np.float64),
        "motors": spaces.Box(cfg.motors.lower, cfg.motors.upper, (M,), np.float64),
        "target": spaces.Box(-POSE_BOUND, POSE_BOUND, (D,), np.float64),
        "previous": spaces.Discrete(A + 1),
    }
    if cfg.grasp.predictive:
        parts["margin"] = spaces.Box(-np.inf, np.inf, (cfg.grasp.n_margins,), np.float64)
    return spaces.Dict(parts)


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


# ----------------------------------------------------------------------------- the table plant's frame (numpy)

_FRAME = (240, 240)  # one panel, pixels (H, W)
_COLORS = {"bg": (255, 255, 255), "grid": (215, 215, 215), "path": (31, 119, 180), "now": (8, 48, 107),
           "target": (214, 39, 40), "ok": (44, 160, 44), "track": (225, 225, 225), "margin": (255, 187, 120),
           "ref": (31, 119, 180), "steps": (120, 120, 120)}


def _segments(img: np.ndarray, xy: np.ndarray, color) -> None:
    """Draw the polyline through pixel points ``xy`` (n, 2) (x right, y down) into ``img``, clipped."""
    if len(xy) == 1:
        xy = np.vstack([xy, xy])
    seg = np.diff(xy, axis=0)
    n = np.maximum(2, np.ceil(np.abs(seg).max(axis=1)).astype(int) + 1)
    t = np.concatenate([np.linspace(0.0, 1.0, k) for k in n])
    start = np.repeat(xy[:-1], n, axis=0)
    pts = np.rint(start + t[:, None] * np.repeat(seg, n, axis=0)).astype(int)
    h, w = img.shape[:2]
    ok = (pts[:, 0] >= 0) & (pts[:, 0] < w) & (pts[:, 1] >= 0) & (pts[:, 1] < h)
    img[pts[ok, 1], pts[ok, 0]] = color


def _box(img: np.ndarray, x0: float, y0: float, x1: float, y1: float, color) -> None:
    h, w = img.shape[:2]
    xa, xb = sorted((int(np.clip(round(x0), 0, w)), int(np.clip(round(x1), 0, w))))
    ya, yb = sorted((int(np.clip(round(y0), 0, h)), int(np.clip(round(y1), 0, h))))
    img[ya:yb, xa:xb] = color


def _pose_panel(env: PoseAdjustEnv) -> np.ndarray:
    """The pose plane of the first two axes (D ≥ 2), or the tilt against the step (D = 1)."""
    h, w = _FRAME
    img = np.empty((h, w, 3), np.uint8)
    img[:] = _COLORS["bg"]
    poses = np.array([p for p, _, _ in env._history])
    thr = float(env.rules.threshold or 0.0)
    if poses.shape[1] >= 2:
        pts, goal = poses[:, :2], env.target[:2]
        r = 1.1 * max(10.0, np.abs(pts).max(), np.abs(goal).max() + thr)
        def px(p):
            return np.column_stack([(p[..., 0] + r) / (2 * r) * (w - 1), (r - p[..., 1]) / (2 * r) * (h - 1)])
    else:
        k = np.arange(len(poses), dtype=float)
        pts, goal = np.column_stack([k, poses[:, 0]]), np.array([0.0, env.target[0]])
        lo = min(poses[:, 0].min(), goal[1] - thr) - 2.0
        hi = max(poses[:, 0].max(), goal[1] + thr) + 2.0
        kmax = max(float(env.rules.max_steps), k[-1], 1.0)
        def px(p):
            return np.column_stack([p[..., 0] / kmax * (w - 1), (hi - p[..., 1]) / (hi - lo) * (h - 1)])
    zero = px(np.zeros((1, 2)))[0]
    img[int(np.clip(zero[1], 0, h - 1)), :] = _COLORS["grid"]
    img[:, int(np.clip(zero[0], 0, w - 1))] = _COLORS["grid"]
    ang = np.linspace(0.0, 2 * np.pi, 64)
    if poses.shape[1] >= 2:
        ring = goal + thr * np.column_stack([np.cos(ang), np.sin(ang)])
        _segments(img, px(ring), _COLORS["ok"])
        g = px(goal[None])[0]
        _segments(img, np.array([[g[0] - 5, g[1]], [g[0] + 5, g[1]]]), _COLORS["target"])
        _segments(img, np.array([[g[0], g[1] - 5], [g[0], g[1] + 5]]), _COLORS["target"])
    else:
        for y in (goal[1] - thr, goal[1] + thr):
            _segments(img, px(np.array([[0.0, y], [kmax, y]])), _COLORS["ok"])
    xy = px(pts)
    _segments(img, xy, _COLORS["path"])
    _box(img, xy[-1, 0] - 3, xy[-1, 1] - 3, xy[-1, 0] + 4, xy[-1, 1] + 4, _COLORS["now"])
    return img


def _motor_panel(env: PoseAdjustEnv) -> np.ndarray:
    """One bar per motor: its range, the limit margins, the reference now; the step count below."""
    h, w = _FRAME
    img = np.empty((h, w, 3), np.uint8)
    img[:] = _COLORS["bg"]
    lo, hi, c = env.cfg.motors.lower, env.cfg.motors.upper, env.cfg.motors.margin
    M = env.motors.size
    row = (h - 30) / M
    def x(v):
        return 10 + (v - lo) / (hi - lo) * (w - 20)
    for j, m in enumerate(env.motors):
        y0, y1 = 10 + j * row + 0.2 * row, 10 + (j + 1) * row - 0.2 * row
        _box(img, x(lo), y0, x(hi), y1, _COLORS["track"])
        _box(img, x(lo), y0, x(lo + c), y1, _COLORS["margin"])
        _box(img, x(hi - c), y0, x(hi), y1, _COLORS["margin"])
        _box(img, x(lo), y0 + 0.25 * (y1 - y0), x(m), y1 - 0.25 * (y1 - y0), _COLORS["ref"])
    frac = min(1.0, env.k / max(1, env.rules.max_steps))
    _box(img, 10, h - 14, 10 + frac * (w - 20), h - 6, _COLORS["steps"])
    return img


def _table_frame(env: PoseAdjustEnv) -> np.ndarray:
    """The table plant's frame (240, 480, 3) uint8: the pose panel and the motor panel side by side."""
    return np.concatenate([_pose_panel(env), _motor_panel(env)], axis=1)


register_envs()  # Gymnasium's idiom: importing the module that defines the environments registers them
