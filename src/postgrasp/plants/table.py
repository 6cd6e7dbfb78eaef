"""The paper's stochastic table plant, eq. (3)."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from ..errors import ConfigError, PlantError
from ..problem import Config, check_pose
from .base import Observation, SeedLike, make_rng

__all__ = ["TablePlant"]


class TablePlant:
    """s_{k+1} = s_k + (1 + ρ_k) μ_{a_k} + ξ_k;  m_{k+1} = m_k + δ σ_{a_k}.

    One scalar ρ_k ~ U(−e, e) per step and ξ_k ~ N(0, σ_ξ² I) per component,
    drawn in that order from the plant's generator.  The noise enters the
    state and accumulates; the observation is the state itself.

    Parameters
    ----------
    cfg : Config
        Supplies σ, δ, the motor range, m₀, s₀ and ``cfg.plant`` (e, σ_ξ).
    seed : int, SeedSequence, Generator or None
        Initial seed; ``reset(seed=...)`` re-seeds.
    effects : array_like, shape (A, D), optional
        The plant's *true* mean effects; default ``cfg.effects.mu`` (the
        planner's table).  A different table models a mismatched planner.
    initial_pose : array_like, shape (D,), optional
        Overrides ``cfg.task.initial_pose``.
    """

    info_keys: ClassVar[frozenset[str]] = frozenset({"step"})

    def __init__(self, cfg: Config, seed: SeedLike = None, effects=None, initial_pose=None):
        self.cfg = cfg
        mu = cfg.effects.mu if effects is None else np.array(effects, dtype=float)
        if mu.shape != cfg.effects.mu.shape or not np.all(np.isfinite(mu)):
            raise ConfigError("effects", np.asarray(effects).tolist(), f"must be finite, shape {cfg.effects.mu.shape}")
        self.mu = mu
        # A state-dependent config model is the plant's truth too (unless a table is given).
        self.effects_model = cfg.effects if (effects is None and not cfg.effects.constant) else None
        self.incr = cfg.actions.increments
        self.s0 = (
            cfg.task.initial_pose.copy()
            if initial_pose is None
            else check_pose("initial_pose", initial_pose, cfg.n_axes)
        )
        self.rng = make_rng(seed)
        self.pose = self.s0.copy()
        self.motors = cfg.motors.initial.copy()
        self.steps = 0

    def reset(self, seed: SeedLike = None) -> Observation:
        if seed is not None:
            self.rng = make_rng(seed)
        self.pose = self.s0.copy()
        self.motors = self.cfg.motors.initial.copy()
        self.steps = 0
        return self.observe()

    def observe(self) -> Observation:
        return Observation(self.pose.copy(), self.motors.copy(), {"step": self.steps})

    def apply(self, action: int) -> Observation:
        A = self.mu.shape[0]
        if isinstance(action, bool) or not isinstance(action, (int, np.integer)) or not 0 <= action < A:
            raise PlantError(f"action = {action!r}: must be an action index in 0..{A - 1}")
        motors = self.motors + self.incr[action]
        lo, hi = self.cfg.motors.lower, self.cfg.motors.upper
        if np.any(motors < lo) or np.any(motors > hi):
            raise PlantError(
                f"action = {action}: would move the motor references to {motors.tolist()}, outside [{lo:g}, {hi:g}]"
            )
        e = self.cfg.plant.effect_error
        rho = self.rng.uniform(-e, e)
        xi = self.rng.normal(0.0, self.cfg.plant.noise_sd, size=self.pose.shape[0])
        if self.effects_model is None:
            mean = self.mu[action]
        else:
            mean = self.effects_model.delta(self.motors[None, :], np.array([action]))[0]
        self.pose = self.pose + (1.0 + rho) * mean + xi
        self.motors = motors
        self.steps += 1
        return self.observe()
