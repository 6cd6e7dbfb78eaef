"""What every search method shares: the compiled model and the result."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..costs import NO_ACTION, CostTerm, build_terms
from ..problem import Config

#: Relative tolerance under which two sequence costs count as tied.
TIE_RTOL = 1e-9


def tie_tolerance(best: float) -> float:
    """Absolute tolerance of ties around the best cost ``best``."""
    return TIE_RTOL * max(1.0, abs(best))


class Model:
    """A config compiled into the arrays a search needs.

    Parameters
    ----------
    cfg : Config
        The problem.
    horizon : int, optional
        Overrides ``cfg.horizon``.
    """

    def __init__(self, cfg: Config, horizon: int | None = None):
        self.cfg = cfg
        self.horizon = int(cfg.horizon if horizon is None else horizon)
        self.mu = np.ascontiguousarray(cfg.effects.mu, dtype=float)
        self.sigma = np.ascontiguousarray(cfg.actions.sigma, dtype=float)
        self.incr = np.ascontiguousarray(cfg.actions.increments, dtype=float)
        self.n_actions, self.n_motors = self.sigma.shape
        self.n_axes = self.mu.shape[1]
        self.lower = cfg.motors.lower
        self.upper = cfg.motors.upper
        self.terms: tuple[CostTerm, ...] = build_terms(cfg)

    def stage_cost(self, target, pose_next, motors_next, action, previous) -> np.ndarray:
        """Sum of the weighted stage costs of all terms, shape (N,)."""
        total = self.terms[0].stage(target, pose_next, motors_next, action, previous)
        for t in self.terms[1:]:
            total = total + t.stage(target, pose_next, motors_next, action, previous)
        return total

    def feasible(self, motors: np.ndarray) -> np.ndarray:
        """Rows of ``motors`` (N, M) inside the motor range, shape (N,)."""
        return np.all((motors >= self.lower) & (motors <= self.upper), axis=1)

    @staticmethod
    def previous_index(previous: int | None) -> int:
        return NO_ACTION if previous is None else int(previous)


@dataclass(frozen=True)
class SearchResult:
    """The optimum one search found.

    Attributes
    ----------
    sequence : tuple of int
        The optimal action sequence, length H.
    cost : float
        Its cost as the search computed it.
    nodes : int
        Work done: candidate prefixes or states the search evaluated.
    """

    sequence: tuple[int, ...]
    cost: float
    nodes: int


class SearchMethod:
    """Base class of the searches: ``solve(pose, motors, target, previous)``."""

    name = ""

    def __init__(self, model: Model):
        self.model = model

    def solve(
        self, pose: np.ndarray, motors: np.ndarray, target: np.ndarray, previous: int | None
    ) -> SearchResult:
        """Find the optimal sequence from one state.

        Raises
        ------
        postgrasp.errors.InfeasibleError
            When no sequence keeps the motors in range.
        """
        raise NotImplementedError
