"""The paper's stochastic table plant, eq. (3)."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from ..errors import ConfigError, PlantError
from ..problem import Config, check_pose
from ..validation import bounded
from .base import Observation, SeedLike, make_rng, motor_jacobian

__all__ = ["TablePlant", "check_table"]


def check_table(name: str, value, shape: tuple[int, int]) -> np.ndarray:
    """A finite float table of ``shape`` (A, D), or a ConfigError naming ``name``."""
    try:
        mu = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(name, value, f"must be a table of numbers, shape {shape}") from None
    if mu.shape != shape or not bounded(mu):
        raise ConfigError(name, np.asarray(value, dtype=object).tolist(), f"must be finite (within ±1e+09), shape {shape}")
    return mu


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
    drift_effects : array_like, shape (A, D), optional
        A second true table that replaces ``effects`` from step ``drift_step``
        of every episode on (a drift of the truth mid-episode).
    drift_step : int, optional
        Required with ``drift_effects``: the number of executed steps after
        which the truth changes (0 = from the start).
    field_prefix : str
        Prefix of the field names in errors (``"plant.options."`` from a config).

    From a config, :meth:`from_config` reads these from ``[plant.options]``
    (``effects``, ``drift_effects``, ``drift_step``).

    A continuous reference increment (:meth:`apply_increment`, the
    :class:`~postgrasp.plants.base.ContinuousPlant` capability) moves the pose
    by (1 + ρ_k) J Δm + ξ_k, J the least-squares motor Jacobian of the true
    table (:func:`~postgrasp.plants.base.motor_jacobian`): eq. (3) knows the
    effect of the action set only, and J is its best linear extension (for
    an action's own increment J δσ_a differs from μ_a by the table's
    non-linearity, e.g. a7 ≠ a1 + a5 in Table 1).
    """

    #: The ``[plant.options]`` keys the table plant accepts.
    OPTIONS: ClassVar[tuple[str, ...]] = ("effects", "drift_effects", "drift_step")

    info_keys: ClassVar[frozenset[str]] = frozenset({"step"})

    def __init__(self, cfg: Config, seed: SeedLike = None, effects=None, initial_pose=None,
                 drift_effects=None, drift_step: int | None = None, *, field_prefix: str = ""):
        self.cfg = cfg
        shape = cfg.effects.mu.shape
        self.mu = cfg.effects.mu if effects is None else check_table(field_prefix + "effects", effects, shape)
        self.drift_mu = None if drift_effects is None else check_table(
            field_prefix + "drift_effects", drift_effects, shape)
        name = field_prefix + "drift_step"
        if (drift_step is None) != (drift_effects is None):
            raise ConfigError(name, drift_step, "drift_effects and drift_step go together")
        if drift_step is not None and (isinstance(drift_step, bool) or not isinstance(drift_step, (int, np.integer))
                                       or drift_step < 0):
            raise ConfigError(name, drift_step, "must be an integer >= 0")
        self.drift_step = None if drift_step is None else int(drift_step)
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

    @classmethod
    def from_config(cls, cfg: Config, seed: SeedLike = None) -> "TablePlant":
        """The plant of a config, with its true table from ``[plant.options]`` when given."""
        opts = dict(cfg.plant.options)
        unknown = sorted(set(opts) - set(cls.OPTIONS))
        if unknown:
            raise ConfigError(f"plant.options.{unknown[0]}", opts[unknown[0]],
                              f"unknown option of the table plant (known: {', '.join(cls.OPTIONS)})")
        return cls(cfg, seed=seed, effects=opts.get("effects"), drift_effects=opts.get("drift_effects"),
                   drift_step=opts.get("drift_step"), field_prefix="plant.options.")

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
        if not self.cfg.motors.contains(motors):
            lo, hi = self.cfg.motors.lower, self.cfg.motors.upper
            raise PlantError(
                f"action = {action}: would move the motor references to {motors.tolist()}, outside [{lo:g}, {hi:g}]"
            )
        rho, xi = self._noise()
        if self.drift_mu is not None and self.steps >= self.drift_step:
            mean = self.drift_mu[action]
        elif self.effects_model is None:
            mean = self.mu[action]
        else:
            mean = self.effects_model.delta(self.motors[None, :], np.array([action]))[0]
        self.pose = self.pose + (1.0 + rho) * mean + xi
        self.motors = motors
        self.steps += 1
        return self.observe()

    def _noise(self) -> tuple[float, np.ndarray]:
        e = self.cfg.plant.effect_error
        rho = self.rng.uniform(-e, e)
        return rho, self.rng.normal(0.0, self.cfg.plant.noise_sd, size=self.pose.shape[0])

    def _true_table(self) -> np.ndarray:
        """The true mean effect of every action at the current step and references, (A, D) (as :meth:`apply`'s)."""
        if self.drift_mu is not None and self.steps >= self.drift_step:
            return self.drift_mu
        if self.effects_model is None:
            return self.mu
        A = self.mu.shape[0]
        return self.effects_model.delta(np.repeat(self.motors[None, :], A, axis=0), np.arange(A))

    def apply_increment(self, delta) -> Observation:
        """Move the references by any increment ``delta`` (M,): s += (1 + ρ) J Δm + ξ (see the class notes)."""
        d = np.asarray(delta, dtype=float).reshape(-1)
        M = self.motors.shape[0]
        if d.shape != (M,) or not np.all(np.isfinite(d)):
            raise PlantError(f"delta = {np.asarray(delta).tolist()}: must be {M} finite reference increments")
        motors = self.motors + d
        lo, hi = self.cfg.motors.lower, self.cfg.motors.upper
        if np.any(motors < lo) or np.any(motors > hi):
            raise PlantError(f"delta = {d.tolist()}: would move the motor references to {motors.tolist()}, "
                             f"outside [{lo:g}, {hi:g}]")
        rho, xi = self._noise()
        jac = motor_jacobian(self.incr, self._true_table())
        self.pose = self.pose + (1.0 + rho) * (jac @ d) + xi
        self.motors = motors
        self.steps += 1
        return self.observe()
