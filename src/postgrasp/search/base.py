"""What every search method shares: the compiled model, bounds and the result."""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..costs import NO_ACTION, CostTerm, StageCost, build_terms
from ..errors import DeadlineError, InfeasibleError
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

    def with_effects(self, cfg: Config) -> "Model":
        """This model for ``cfg``, a config that differs from :attr:`cfg` in its constant effect table only.

        The cost terms do not depend on the table and are shared, so that online
        learning rebuilds only what the table changes (``benchmarks/bench_adapt.py``).
        """
        out = self._copy(cfg)
        out.effects = cfg.effects
        out.mu = np.ascontiguousarray(cfg.effects.mu, dtype=float)
        out.constant_table = cfg.effects.constant
        return out

    def with_margin(self, cfg: Config) -> "Model":
        """This model for ``cfg``, a config that differs from :attr:`cfg` in its constant margin model only.

        One decision of a state-dependent margin model (:meth:`~postgrasp.problem.Config.at_margin`);
        the cost terms do not depend on ν and are shared.
        """
        out = self._copy(cfg)
        out.nu = np.ascontiguousarray(cfg.grasp.margin_effect)
        return out

    def _copy(self, cfg: Config) -> "Model":
        out = Model.__new__(Model)
        lazy = {k for k, v in vars(Model).items() if isinstance(v, cached_property)}  # computed again on use
        out.__dict__.update({k: v for k, v in self.__dict__.items() if k not in lazy})
        out.cfg = cfg
        return out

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
        return self.rollout(pose, motors, target, previous, margin)[0]

    def rollout(self, pose, motors, target, previous: int | None, margin=None, prefix=()) -> tuple[float, tuple]:
        """Follow ``prefix`` (at most H actions), then the greedy action; ``(cost, sequence)`` or ``(inf, ())``.

        The greedy action is the cheapest feasible stage (lowest index among
        equals).  The cost is accumulated stage by stage with the same
        floating-point operations as the level and depth-first searches, so it
        equals the cost they compute for the same sequence, to the bit.
        """
        A = self.n_actions
        acts = np.arange(A)
        s = np.asarray(pose, dtype=float)
        m = np.asarray(motors, dtype=float)
        csum = np.zeros(self.n_motors)
        gsum = None if (self.nu is None or margin is None) else np.zeros(self.nu.shape[1])
        prev = self.previous_index(previous)
        total = 0.0
        seq = []
        fixed = [int(a) for a in prefix][: self.horizon]
        for h in range(self.horizon):
            cand = acts if h >= len(fixed) else np.array([fixed[h]])
            if cand[0] < 0 or cand[0] >= A:
                return float("inf"), ()
            n = cand.shape[0]
            full = cand is acts  # every action: the tables as they are, no gather
            if full and self.constant_table:
                sn = s[None, :] + self.mu
            else:
                sn = s[None, :] + self.delta(np.broadcast_to(m + self.step * csum, (n, self.n_motors)), cand)
            cn = csum[None, :] + (self.sigma if full else self.sigma[cand])
            mn = m + self.step * cn
            gn = None if gsum is None else gsum[None, :] + (self.nu if full else self.nu[cand])
            c = self.stage_cost(target, sn, mn, cand, np.full(n, prev), None if gn is None else margin + gn)
            c = np.where(self.feasible(mn), c, np.inf)
            i = int(np.argmin(c))
            if not np.isfinite(c[i]):
                return float("inf"), ()
            total += float(c[i])
            a = int(cand[i])
            seq.append(a)
            s, csum, prev = sn[i], cn[i], a
            if gn is not None:
                gsum = gn[i]
        return total, tuple(seq)

    def incumbent(self, pose, motors, target, previous, margin=None, warm=None, deadline=None) -> tuple[float, tuple]:
        """The better of the greedy sequence and ``warm`` completed greedily: ``(cost, sequence)``, maybe ``(inf, ())``.

        Raises
        ------
        postgrasp.errors.DeadlineError
            When ``deadline`` (a :func:`time.perf_counter` time) passed before it was found.
        """
        best = self.rollout(pose, motors, target, previous, margin)
        if warm is not None and len(warm):
            other = self.rollout(pose, motors, target, previous, margin, warm)
            if other[0] < best[0] or (other[0] == best[0] and other[1] < best[1]):
                best = other
        if deadline is not None and time.perf_counter() > deadline:
            raise DeadlineError("the decision deadline passed before any feasible action sequence was found")
        return best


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
    optimal : bool
        False when the search stopped at its deadline: then ``sequence`` is the
        best one found so far.
    gap : float
        ``cost`` minus the largest lower bound on the optimum the search had
        proven (0 when optimal): the optimum lies in ``[cost − gap, cost]``.
    """

    sequence: tuple[int, ...]
    cost: float
    nodes: int
    optimal: bool = True
    gap: float = 0.0


class SearchMethod:
    """Base class of the searches: ``solve(pose, motors, target, previous)``.

    Inputs are validated float64 arrays: pose (D,), motors (M,), target (D,);
    ``previous`` is an action index or None.  Keywords: ``deadline`` (a
    :func:`time.perf_counter` value; a method that can stop early returns its
    best sequence then, with ``optimal = False``, others ignore it) and
    ``warm`` (a sequence of actions, e.g. the previous plan shifted by one,
    used only as a starting incumbent; the answer does not depend on it).
    """

    name = ""

    def __init__(self, model: Model):
        self.model = model

    def rebind(self, model: Model) -> "SearchMethod":
        """This search for ``model``, a model that differs from :attr:`model` in its effect table or its
        margin model only.

        The default builds a new search; a method with a costly set-up that they
        touch only in part (``exhaustive``) computes that part again.
        """
        return type(self)(model)

    def solve(
        self, pose: np.ndarray, motors: np.ndarray, target: np.ndarray, previous: int | None, margin=None,
        *, deadline: float | None = None, warm=None,
    ) -> SearchResult:
        """Find the optimal sequence from one state (``margin``: observed margins (K,) with a margin model).

        Raises
        ------
        postgrasp.errors.InfeasibleError
            When no sequence keeps the motors in range.
        postgrasp.errors.DeadlineError
            When the deadline passed before any feasible sequence was found.
        """
        raise NotImplementedError

    def solve_batch(self, poses, motors, targets, previous, margins=None, *, deadline=None, warm=None
                    ) -> list[SearchResult]:
        """Solve B independent decisions; ``previous`` is a list (None allowed), ``warm`` a list or None.

        The default solves them one by one (``deadline`` is for the whole batch);
        methods that can do better override it.  Each result equals the
        single-state :meth:`solve` on the same inputs when it is optimal.
        """
        g = [None] * len(poses) if margins is None else margins
        w = [None] * len(poses) if warm is None else warm
        return [self.solve(poses[b], motors[b], targets[b], previous[b], g[b], deadline=deadline, warm=w[b])
                for b in range(len(poses))]
