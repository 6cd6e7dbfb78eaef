"""What every search method shares: the compiled model, bounds and the result."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..costs import NO_ACTION, CostTerm, StageCost, build_terms
from ..errors import InfeasibleError
from ..problem import Config

__all__ = ["TIE_RTOL", "tie_tolerance", "Model", "SearchResult", "SearchMethod", "pick_first_min"]

#: Relative tolerance under which two sequence costs count as tied.
TIE_RTOL = 1e-9


def tie_tolerance(best: float) -> float:
    """Absolute tolerance of ties around the best cost ``best``."""
    return TIE_RTOL * max(1.0, abs(best))


def pick_first_min(cost: np.ndarray) -> int:
    """Index of the first entry within the tie tolerance of the minimum (``inf`` = infeasible)."""
    best = float(cost.min())
    if not np.isfinite(best):
        raise InfeasibleError("no action sequence keeps every motor reference inside its range")
    return int(np.argmax(cost <= best + tie_tolerance(best)))


class Model:
    """A config compiled into the arrays a search needs.

    The cost is seen only through :attr:`cost` (a :class:`~postgrasp.costs.StageCost`
    of the terms) and :meth:`remaining_lower_bound`; feasibility only through
    :meth:`feasible` (:meth:`~postgrasp.problem.MotorRange.contains`).

    Parameters
    ----------
    cfg : Config
        The problem.
    horizon : int, optional
        Overrides ``cfg.horizon``.
    terms : sequence of CostTerm, optional
        The cost terms; default :func:`~postgrasp.costs.build_terms` of ``cfg``.
    """

    def __init__(self, cfg: Config, horizon: int | None = None, terms=None):
        self.cfg = cfg
        self.horizon = int(cfg.horizon if horizon is None else horizon)
        self.mu = np.ascontiguousarray(cfg.effects.mu, dtype=float)
        self.sigma = np.ascontiguousarray(cfg.actions.sigma, dtype=float)
        self.incr = np.ascontiguousarray(cfg.actions.increments, dtype=float)
        self.step = cfg.actions.step
        self.n_actions, self.n_motors = self.sigma.shape
        self.n_axes = self.mu.shape[1]
        self.range = cfg.motors
        self.terms: tuple[CostTerm, ...] = build_terms(cfg) if terms is None else tuple(terms)
        #: The stage cost of all terms, grouped by what can be precomputed.
        self.cost = StageCost(self.terms)
        self.effects = cfg.effects
        #: (A, K) change of the grasp margins per action, or None (no predictive margin model).
        self.nu = None if not cfg.grasp.predictive else np.ascontiguousarray(cfg.grasp.margin_effect)
        #: True when the effects are a constant table (the state after a prefix depends only on its counts).
        self.constant_table = cfg.effects.constant

    def stage_cost(self, target, pose_next, motors_next, action, previous, margin_next=None) -> np.ndarray:
        """Sum of the weighted stage costs of all terms, shape (N,) (see :class:`~postgrasp.costs.StageCost`)."""
        return self.cost(target, pose_next, motors_next, action, previous, margin_next)

    def feasible(self, motors: np.ndarray) -> np.ndarray:
        """Rows of ``motors`` (N, M) inside the motor range, shape (N,)."""
        return self.range.contains(motors)

    @staticmethod
    def previous_index(previous: int | None) -> int:
        return NO_ACTION if previous is None else int(previous)

    # ------------------------------------------------------------------ bounds

    def delta(self, motors_before: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Predicted pose change of ``action`` (N,) executed at ``motors_before`` (N, M), shape (N, D)."""
        if self.constant_table:
            return self.mu[action]
        return self.effects.delta(motors_before, action)

    @cached_property
    def _max_steps(self) -> list[float]:
        """Per pose part, a bound on the one-step pose change in its Q-(semi)norm (max_a ‖μ_a‖_Q for a table)."""
        return [self.effects.max_step(p.Q, self.range.lower, self.range.upper) for p in self.cost.pose]

    def remaining_lower_bound(self, target: np.ndarray, poses: np.ndarray, remaining: int) -> np.ndarray:
        """Admissible bound on the cost of the ``remaining`` stages after a prefix ending at ``poses``, shape (N,).

        The sum of each pose part's bound
        (:meth:`~postgrasp.costs.PoseQuadratic.remaining_lower_bound`) and
        ``remaining`` times the constant per-stage bounds of the other parts
        (every term is non-negative, so 0 is always admissible).
        """
        if remaining <= 0:
            return np.zeros(poses.shape[0])
        out = None
        for part, r in zip(self.cost.pose, self._max_steps):
            b = part.remaining_lower_bound(target, poses, remaining, r)
            out = b if out is None else out + b
        if out is None:
            out = np.zeros(poses.shape[0])
        if self.cost.floor > 0:
            out = out + remaining * self.cost.floor
        return out

    def greedy_bound(self, pose, motors, target, previous: int | None, margin=None) -> float:
        """Cost of the greedy feasible sequence (an upper bound on the optimum), or inf."""
        A = self.n_actions
        acts = np.arange(A)
        s = np.asarray(pose, dtype=float)
        m = np.asarray(motors, dtype=float)
        csum = np.zeros(self.n_motors)
        gsum = None if self.nu is None else np.zeros(self.nu.shape[1])
        prev = self.previous_index(previous)
        total = 0.0
        for _ in range(self.horizon):
            sn = s[None, :] + self.delta(np.broadcast_to(m + self.step * csum, (A, self.n_motors)), acts)
            cn = csum[None, :] + self.sigma
            mn = m + self.step * cn
            gn = None if gsum is None else gsum[None, :] + self.nu
            c = self.stage_cost(target, sn, mn, acts, np.full(A, prev), None if gn is None else margin + gn)
            c = np.where(self.feasible(mn), c, np.inf)
            a = int(np.argmin(c))
            if not np.isfinite(c[a]):
                return float("inf")
            total += float(c[a])
            s, csum, prev = sn[a], cn[a], a
            if gn is not None:
                gsum = gn[a]
        return total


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
    """Base class of the searches: ``solve(pose, motors, target, previous)``.

    Inputs are validated float64 arrays: pose (D,), motors (M,), target (D,);
    ``previous`` is an action index or None.
    """

    name = ""

    def __init__(self, model: Model):
        self.model = model

    def solve(
        self, pose: np.ndarray, motors: np.ndarray, target: np.ndarray, previous: int | None, margin=None
    ) -> SearchResult:
        """Find the optimal sequence from one state (``margin``: observed margins (K,) with a margin model).

        Raises
        ------
        postgrasp.errors.InfeasibleError
            When no sequence keeps the motors in range.
        """
        raise NotImplementedError

    def solve_batch(self, poses, motors, targets, previous, margins=None) -> list[SearchResult]:
        """Solve B independent decisions; ``previous`` is a list (None allowed).

        The default solves them one by one; methods that can do better override it.
        Each result equals the single-state :meth:`solve` on the same inputs.
        """
        g = [None] * len(poses) if margins is None else margins
        return [self.solve(poses[b], motors[b], targets[b], previous[b], g[b]) for b in range(len(poses))]
