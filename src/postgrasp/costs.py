"""The cost terms of eq. (4): the single definition of the cost every search uses.

A sequence's cost is a sum of *stage* costs, one per predicted step
h = 0..H−1: stage h sees the action a_h, the previous action a_{h−1} (the last
executed action for h = 0, or none) and the predicted state after the action,
ŝ_{h+1}, m̂_{h+1} (and ĝ_{h+1} with a predictive margin model).  Because a
stage sees nothing else, every term is compatible with every search (the
dynamic programme's merging included).

Each term is one :class:`CostTerm` subclass that declares its *parts*, the
pieces a search can precompute:

======================  ==========================================================
part                    what the searches do with it
======================  ==========================================================
:class:`PoseQuadratic`  λ‖s_d − ŝ‖²_Q: expanded affinely in s_d − s_k by the
                        precomputed exhaustive search; an admissible bound on the
                        remaining stages for branch-and-bound
:class:`ActionCost`     a table (A,): summed once per sequence per planner
:class:`PairCost`       a table (A+1, A) over (previous, action), row −1 = none
:class:`MotorPenalty`   Σ_j f_j(m̂_j), separable by motor, exactly zero on a
                        declared *quiet* interval per motor: a motor whose
                        reachable range stays inside it is skipped
:class:`MarginPenalty`  Σ_k f_k(ĝ_k), the same for the predicted grasp margins
======================  ==========================================================

A term's :meth:`CostTerm.stage` is the sum of its parts, so the generic stage
evaluation (level searches, frontier, greedy bound, a plan's breakdown) and the
precomputed one are the same definition.  A term that fits none of the kinds
sets ``parts = None`` and overrides :meth:`CostTerm.stage`; every search then
evaluates it stage by stage (correct, only slower).

Adding a term: write one subclass here with ``name``, its parts (or ``stage``)
and a ``from_config`` classmethod, decorate it with :func:`default_term`, and
test it in tests/test_costs.py.  :data:`TERM_NAMES`, :func:`build_terms`, every
search, a plan's per-term breakdown and the log's term columns pick it up.  A
weight from the config needs a field of :class:`~postgrasp.problem.CostWeights`.

All terms must be non-negative, which makes branch-and-bound exact.  For the bounds of the searches a
part may also declare what any stage must pay: :meth:`Part.stage_lower_bound` (a constant),
:meth:`Part.transition_lower_bound` (per previous and action; the action and pair tables declare
theirs), and, for a separable penalty, ``monotone`` (least value at the point nearest its quiet interval).

This module is longer than most on purpose: it is the whole definition of the cost (the part
kinds, the terms, their grouping for the searches and the evaluation of one sequence), so that a
contributor adding a term reads and edits this one file.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .errors import SearchError
from .problem import Config

__all__ = [
    "CostTerm",
    "Part",
    "PoseQuadratic",
    "ActionCost",
    "PairCost",
    "SeparablePenalty",
    "MotorPenalty",
    "MarginPenalty",
    "PoseError",
    "ActionMagnitude",
    "MotorLimitMargin",
    "GraspMargin",
    "Switching",
    "StageCost",
    "DEFAULT_TERMS",
    "TERM_NAMES",
    "default_term",
    "build_terms",
    "evaluate_sequence",
]

NO_ACTION = -1  # marks "no previous action"


def _rows(*arrays) -> int:
    """The candidate count N of a stage call (the first array given)."""
    for a in arrays:
        if a is not None:
            return int(np.shape(a)[0])
    return 0


def _sum_stages(parts, target, pose_next, motors_next, action, previous, margin_next) -> np.ndarray:
    """The ``contribution`` callables ``parts`` summed in order, shape (N,); None (exactly zero) is skipped."""
    total = None
    for contribution in parts:
        c = contribution(target, pose_next, motors_next, action, previous, margin_next)
        if c is not None:
            total = c if total is None else total + c
    return np.zeros(_rows(action, pose_next, motors_next, margin_next)) if total is None else total


# ----------------------------------------------------------------------------- parts


class Part:
    """One precomputable piece of a term's stage cost (see the module docstring).

    Every part evaluates its weighted stage cost with the signature of
    :meth:`CostTerm.stage`; ``live`` is False when it is identically zero (a
    zero weight or an all-zero table) and the searches may drop it.
    """

    live = True

    def stage(self, target, pose_next, motors_next, action, previous, margin_next=None) -> np.ndarray:
        raise NotImplementedError

    def contribution(self, target, pose_next, motors_next, action, previous, margin_next=None):
        """:meth:`stage`, or None where it is exactly zero for every candidate (a sum may skip it)."""
        return self.stage(target, pose_next, motors_next, action, previous, margin_next)

    def stage_lower_bound(self) -> float:
        """A constant lower bound on this part's cost of any stage after the first (default 0)."""
        return 0.0

    def transition_lower_bound(self, n_actions: int) -> np.ndarray:
        """A lower bound on this part's stage cost per (previous, action), shape (A+1, A); row −1 = none.

        The default is :meth:`stage_lower_bound` on every row but the last (the first stage).
        """
        return _transition_default(self.stage_lower_bound(), n_actions)


def _transition_default(bound: float, n_actions: int) -> np.ndarray:
    out = np.full((n_actions + 1, n_actions), float(bound))
    out[-1] = 0.0
    return out


class PoseQuadratic(Part):
    """``weight · ‖s_d − ŝ_{h+1}‖²_Q``.

    Parameters
    ----------
    weight : float
    Q : array_like, shape (D, D)
        Symmetric positive semi-definite.
    """

    def __init__(self, weight: float, Q):
        self.weight = float(weight)
        self.Q = np.asarray(Q, dtype=float)
        self.identity = bool(np.array_equal(self.Q, np.eye(self.Q.shape[0])))
        self.live = self.weight != 0.0

    def stage(self, target, pose_next, motors_next, action, previous, margin_next=None):
        err = target - pose_next
        if self.identity:
            q = np.einsum("nd,nd->n", err, err)
        else:
            q = np.einsum("nd,de,ne->n", err, self.Q, err)
        return self.weight * q

    def remaining_lower_bound(self, target, poses, remaining: int, max_step: float) -> np.ndarray:
        """Admissible bound on this part's cost over ``remaining`` more stages, shape (N,).

        After j more actions the error is at least ``‖s_d − ŝ‖_Q − j·max_step``
        (triangle inequality in the Q-seminorm; ``max_step`` bounds one
        action's pose change in that norm), so the remaining cost is at least
        ``weight Σ_j max(0, d − j·max_step)²``.
        """
        err = target - poses
        d = np.sqrt(np.maximum(np.einsum("nd,de,ne->n", err, self.Q, err), 0.0))
        steps = max_step * np.arange(1, remaining + 1)
        gap = np.maximum(0.0, d[:, None] - steps[None, :])
        return self.weight * np.einsum("nj,nj->n", gap, gap)


def _table(table) -> np.ndarray:
    """A cost table as a contiguous float array, refused (SearchError) with a negative or non-finite entry."""
    out = np.ascontiguousarray(table, dtype=float)
    if not np.all(np.isfinite(out) & (out >= 0.0)):
        raise SearchError(f"cost terms must be non-negative and finite: a cost table holds {out.min()!r}")
    return out


class ActionCost(Part):
    """``table[a_h]``: a weighted cost per action, shape (A,)."""

    def __init__(self, table):
        self.table = _table(table)
        self.live = bool(np.any(self.table))

    def stage(self, target, pose_next, motors_next, action, previous, margin_next=None):
        return self.table[action]

    def stage_lower_bound(self) -> float:
        return float(self.table.min())

    def transition_lower_bound(self, n_actions: int) -> np.ndarray:
        return np.broadcast_to(self.table, (n_actions + 1, n_actions)).copy()


class PairCost(Part):
    """``table[a_{h−1}, a_h]``: a weighted cost per (previous, action), shape (A+1, A).

    Row ``A`` (index −1) is "no previous action" (only the first stage can see it).
    """

    def __init__(self, table):
        self.table = _table(table)
        self.live = bool(np.any(self.table))

    def stage(self, target, pose_next, motors_next, action, previous, margin_next=None):
        return self.table[previous, action]

    def stage_lower_bound(self) -> float:
        return float(self.table[:-1].min())  # every stage after the first has a previous action

    def transition_lower_bound(self, n_actions: int) -> np.ndarray:
        return self.table.copy()


class SeparablePenalty(Part):
    """``weight Σ_i f_i(x_i)`` over some columns of one predicted quantity, f ≥ 0.

    Parameters
    ----------
    weight : float
    penalty : callable
        ``penalty(x, k)``: the unweighted, elementwise, non-negative f of the
        columns at positions ``k`` of ``columns`` (an int, an int array of
        positions, or ``slice(None)`` for all of them, with ``x``'s last axis
        in that order).
    columns : sequence of int, optional
        The columns it depends on; None = all of them (then ``k`` is the column index).
    quiet : (array_like, array_like), optional
        ``(lo, hi)``, scalars or one per column: f is exactly zero on
        ``[lo, hi]``, so a search may skip a column whose reachable range stays
        inside.  Default ``(inf, -inf)``: never known to be zero, always evaluated.
    monotone : bool, optional
        True declares that each f_i is non-increasing below its quiet interval
        and non-decreasing above it, so that its least value over an interval is
        at the point nearest the quiet interval: the searches' bounds then count
        what every remaining stage must pay (default False: only columns no
        action moves are counted).
    """

    source = ""  # "motors" or "margin": which predicted quantity

    def __init__(self, weight: float, penalty: Callable, columns=None, quiet=(np.inf, -np.inf), monotone=False):
        self.weight = float(weight)
        self.monotone = bool(monotone)
        self.penalty = penalty
        self.columns = None if columns is None else np.asarray(columns, dtype=int).reshape(-1)
        self.quiet_lower = np.asarray(quiet[0], dtype=float)
        self.quiet_upper = np.asarray(quiet[1], dtype=float)
        # Loose but exact skip test of the generic stage: nothing below max(lo) or above min(hi).
        self._lo = float(self.quiet_lower.max()) if self.quiet_lower.size else -np.inf
        self._hi = float(self.quiet_upper.min()) if self.quiet_upper.size else np.inf
        self.live = self.weight != 0.0 and (self.columns is None or self.columns.size > 0)

    def quiet(self, k: int) -> tuple[float, float]:
        """The quiet interval of the column at position ``k``."""
        lo = self.quiet_lower if self.quiet_lower.ndim == 0 else self.quiet_lower[k]
        hi = self.quiet_upper if self.quiet_upper.ndim == 0 else self.quiet_upper[k]
        return float(lo), float(hi)

    def contribution(self, target, pose_next, motors_next, action, previous, margin_next=None):
        x = motors_next if self.source == "motors" else margin_next
        if x is not None and self.columns is not None:
            x = x[:, self.columns]
        if x is None or x.size == 0 or not (x.min() < self._lo or x.max() > self._hi):
            return None  # every value inside the quiet interval
        return self.weight * self.penalty(x, slice(None)).sum(axis=1)

    def stage(self, target, pose_next, motors_next, action, previous, margin_next=None):
        c = self.contribution(target, pose_next, motors_next, action, previous, margin_next)
        return np.zeros(_rows(action, pose_next, motors_next, margin_next)) if c is None else c


class MotorPenalty(SeparablePenalty):
    """``weight Σ_j f_j(m̂_{h+1,j})``: separable by motor (see :class:`SeparablePenalty` for the parameters)."""

    source = "motors"


class MarginPenalty(SeparablePenalty):
    """``weight Σ_k f_k(ĝ_{h+1,k})``: separable by predicted grasp margin; zero without a margin model."""

    source = "margin"


# ----------------------------------------------------------------------------- terms


class CostTerm:
    """One weighted, non-negative term of the sequence cost.

    Subclasses set ``name``, declare ``parts`` (a tuple of :class:`Part`; an
    empty tuple is a term that is identically zero) or set ``parts = None``
    and override :meth:`stage`, and implement :meth:`from_config`.
    """

    name: str = ""

    def __init__(self, weight: float):
        self.weight = float(weight)
        self.parts: tuple[Part, ...] | None = None

    @classmethod
    def from_config(cls, cfg: Config) -> "CostTerm":
        """The term of a config (with its weight)."""
        raise NotImplementedError

    def stage(
        self,
        target: np.ndarray,
        pose_next: np.ndarray,
        motors_next: np.ndarray,
        action: np.ndarray,
        previous: np.ndarray,
        margin_next: np.ndarray | None = None,
    ) -> np.ndarray:
        """Weighted stage cost of N candidates (the sum of the parts).

        Parameters
        ----------
        target : ndarray, shape (D,)
            s_d.
        pose_next : ndarray, shape (N, D)
            ŝ_{h+1}.
        motors_next : ndarray, shape (N, M)
            m̂_{h+1}.
        action : ndarray of int, shape (N,)
            a_h.
        previous : ndarray of int, shape (N,)
            a_{h−1}, or ``-1`` where there is none.
        margin_next : ndarray, shape (N, K), optional
            ĝ_{h+1}, the predicted grasp margins (only with a predictive margin model).

        Returns
        -------
        ndarray, shape (N,)
        """
        if self.parts is None:
            raise NotImplementedError(f"cost term {self.name!r} declares no parts and no stage()")
        return _sum_stages([p.contribution for p in self.parts], target, pose_next, motors_next, action, previous,
                           margin_next)

    def contribution(self, target, pose_next, motors_next, action, previous, margin_next=None):
        """:meth:`stage` (how :class:`StageCost` sums a term that has no parts)."""
        return self.stage(target, pose_next, motors_next, action, previous, margin_next)

    def stage_lower_bound(self) -> float:
        """A constant lower bound (>= 0) on the term's cost of any stage after the first; default 0."""
        return 0.0

    def transition_lower_bound(self, n_actions: int) -> np.ndarray:
        """A lower bound on the term's stage cost per (previous, action), shape (A+1, A); row −1 = none.

        Only used for terms with ``parts = None``; default :meth:`stage_lower_bound` (row −1: 0).
        """
        return _transition_default(self.stage_lower_bound(), n_actions)


#: The term classes of eq. (4), in order; :func:`default_term` appends to it.
DEFAULT_TERMS: list[type[CostTerm]] = []


def default_term(cls: type[CostTerm]) -> type[CostTerm]:
    """Class decorator: make ``cls`` one of the terms :func:`build_terms` builds for every config."""
    DEFAULT_TERMS.append(cls)
    return cls


@default_term
class PoseError(CostTerm):
    """λ_e ‖s_d − ŝ_{h+1}‖²_Q."""

    name = "pose_error"

    def __init__(self, weight: float, Q: np.ndarray):
        super().__init__(weight)
        self.parts = (PoseQuadratic(weight, Q),)
        self.Q = self.parts[0].Q

    @classmethod
    def from_config(cls, cfg):
        return cls(cfg.weights.pose, cfg.task.Q)


@default_term
class ActionMagnitude(CostTerm):
    """λ_θ ‖σ_{a_h}‖² (eq. 2's ‖a‖²/‖δ‖²)."""

    name = "action_magnitude"

    def __init__(self, weight: float, sigma: np.ndarray):
        super().__init__(weight)
        self.per_action = self.weight * np.einsum("am,am->a", sigma, sigma)
        self.parts = (ActionCost(self.per_action),)

    @classmethod
    def from_config(cls, cfg):
        return cls(cfg.weights.magnitude, cfg.actions.sigma)


@default_term
class MotorLimitMargin(CostTerm):
    """λ_l Σ_j [(max(0, lo + c − m̂_j)/c)² + (max(0, m̂_j − (hi − c))/c)²]."""

    name = "motor_limit"

    def __init__(self, weight: float, lower: float, upper: float, margin: float):
        super().__init__(weight)
        self.low = lower + margin
        self.high = upper - margin
        self.margin = margin
        self.parts = (MotorPenalty(weight, self.penalty, quiet=(self.low, self.high), monotone=True),)

    def penalty(self, x, k):
        under = np.maximum(0.0, self.low - x) / self.margin
        over = np.maximum(0.0, x - self.high) / self.margin
        return under * under + over * over

    @classmethod
    def from_config(cls, cfg):
        return cls(cfg.weights.limit, cfg.motors.lower, cfg.motors.upper, cfg.motors.margin)


@default_term
class GraspMargin(CostTerm):
    """λ_s Σ_{j ∈ support} (max(0, g_j − m̂_j)/δ)²: closure floors on support motors;
    plus, with a predictive margin model, λ_s Σ_k (max(0, g_min,k − ĝ_k)/scale_k)²."""

    name = "grasp_margin"

    def __init__(self, weight: float, support: tuple[int, ...], floor: np.ndarray, step: float,
                 margin_min: np.ndarray | None = None, margin_scale: np.ndarray | None = None):
        super().__init__(weight)
        self.support = np.asarray(support, dtype=int)
        self.floor = np.asarray(floor, dtype=float)
        self.step = float(step)
        self.margin_min = None if margin_min is None else np.asarray(margin_min, dtype=float)
        self.margin_scale = None if margin_scale is None else np.asarray(margin_scale, dtype=float)
        parts: list[Part] = []
        if self.support.size:
            parts.append(MotorPenalty(weight, self.floor_penalty, self.support, quiet=(self.floor, np.inf),
                                      monotone=True))
        if self.margin_min is not None:
            parts.append(MarginPenalty(weight, self.margin_penalty, quiet=(self.margin_min, np.inf), monotone=True))
        self.parts = tuple(parts)

    def floor_penalty(self, x, k):
        short = np.maximum(0.0, self.floor[k] - x) / self.step
        return short * short

    def margin_penalty(self, g, k):
        short = np.maximum(0.0, self.margin_min[k] - g) / self.margin_scale[k]
        return short * short

    @classmethod
    def from_config(cls, cfg):
        g = cfg.grasp
        return cls(cfg.weights.stability, g.support, g.floor, cfg.actions.step, g.margin_min, g.margin_scale)


@default_term
class Switching(CostTerm):
    """λ_c ‖σ_{a_h} − σ_{a_{h−1}}‖², zero where there is no previous action."""

    name = "switching"

    def __init__(self, weight: float, sigma: np.ndarray):
        super().__init__(weight)
        diff = sigma[:, None, :] - sigma[None, :, :]
        A = sigma.shape[0]
        # Row ``A`` (index -1) is "no previous action": zero cost.
        table = np.zeros((A + 1, A))
        table[:A] = self.weight * np.einsum("bam,bam->ba", diff, diff)
        self.table = table  # table[previous, action]
        self.parts = (PairCost(table),)

    @classmethod
    def from_config(cls, cfg):
        return cls(cfg.weights.switching, cfg.actions.sigma)


#: Names of the terms, in the order of eq. (4) (the columns of a plan's breakdown and of the logs).
TERM_NAMES = tuple(cls.name for cls in DEFAULT_TERMS)


def build_terms(cfg: Config) -> tuple[CostTerm, ...]:
    """The terms of eq. (4) for a config, in :data:`TERM_NAMES` order."""
    return tuple(cls.from_config(cfg) for cls in DEFAULT_TERMS)


# ----------------------------------------------------------------------------- the searches' view


class StageCost:
    """The terms' parts grouped by kind: the stage cost every search evaluates.

    Parts are summed in kind order (pose, action, pair, motor, margin), then
    the terms and parts of no known kind; identically zero parts are dropped.

    Attributes
    ----------
    pose, actions, pairs, motors, margins : list of Part
        The live parts of each kind.
    generic : list
        Terms with ``parts = None`` and parts of no known kind: evaluated by ``stage`` only.
    floor : float
        Sum of the constant per-stage lower bounds (every stage after the first).
    """

    def __init__(self, terms):
        self.terms = tuple(terms)
        parts = [p for t in self.terms if t.parts is not None for p in t.parts if p.live]
        kinds = (PoseQuadratic, ActionCost, PairCost, MotorPenalty, MarginPenalty)
        self.pose, self.actions, self.pairs, self.motors, self.margins = (
            [p for p in parts if isinstance(p, k)] for k in kinds
        )
        self.generic = [p for p in parts if not isinstance(p, kinds)] + [t for t in self.terms if t.parts is None]
        self.ordered = self.pose + self.actions + self.pairs + self.motors + self.margins + self.generic
        # contribution() where a part can skip itself, else stage() directly (one call less per stage).
        self._calls = [p.stage if type(p).contribution in (Part.contribution, CostTerm.contribution)
                       else p.contribution for p in self.ordered]
        bounds = [(p, p.stage_lower_bound()) for p in parts] + [
            (t, t.stage_lower_bound()) for t in self.terms if t.parts is None]
        for owner, b in bounds:
            if not b >= 0.0:
                raise SearchError(f"cost terms must be non-negative: {type(owner).__name__} has a per-stage "
                                  f"lower bound of {b!r}")
        self.floor = float(sum(b for _, b in bounds))

    def __call__(self, target, pose_next, motors_next, action, previous, margin_next=None) -> np.ndarray:
        """Sum of the weighted stage costs of all terms, shape (N,)."""
        return _sum_stages(self._calls, target, pose_next, motors_next, action, previous, margin_next)


# ----------------------------------------------------------------------------- one sequence


@dataclass(frozen=True)
class SequenceCost:
    """Cost of one sequence, evaluated stage by stage."""

    total: float
    terms: dict[str, float]
    poses: np.ndarray  # (H+1, D): ŝ_0..ŝ_H
    motors: np.ndarray  # (H+1, M)
    feasible: bool


def evaluate_sequence(
    cfg: Config,
    terms: tuple[CostTerm, ...],
    pose: np.ndarray,
    motors: np.ndarray,
    target: np.ndarray,
    sequence: tuple[int, ...],
    previous: int | None,
    margin: np.ndarray | None = None,
) -> SequenceCost:
    """Evaluate one sequence term by term (a plan's breakdown).

    The H stages are evaluated as H rows of one vectorised call per term.
    """
    seq = np.asarray(sequence, dtype=np.int64)
    poses = np.empty((seq.size + 1, pose.shape[0]))
    poses[0] = pose
    mots = np.empty((seq.size + 1, motors.shape[0]))
    mots[0] = motors
    effects = cfg.effects
    sigma = cfg.actions.sigma
    csum = np.zeros(motors.shape[0])
    for h, a in enumerate(sequence):
        poses[h + 1] = poses[h] + effects.delta(mots[h][None, :], np.array([a]))[0]
        csum = csum + sigma[a]
        mots[h + 1] = motors + cfg.actions.step * csum  # m̂_h = m_k + δ Σ_{j<h} σ_{a_j}
    prev = np.empty_like(seq)
    prev[0] = NO_ACTION if previous is None else int(previous)
    prev[1:] = seq[:-1]
    gnext = None
    if margin is not None and cfg.grasp.predictive:
        gnext = margin[None, :] + np.cumsum(cfg.grasp.margin_effect[seq], axis=0)
    per = {t.name: float(t.stage(target, poses[1:], mots[1:], seq, prev, gnext).sum()) for t in terms}
    total = float(sum(per.values()))
    feasible = bool(np.all(cfg.motors.contains(mots)))
    return SequenceCost(total, per, poses, mots, feasible)
