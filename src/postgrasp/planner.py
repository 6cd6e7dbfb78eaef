"""One receding-horizon decision: search the sequences, return a :class:`Plan`."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable

import numpy as np

from .costs import SequenceCost, evaluate_sequence
from .errors import ConfigError, InputError
from .problem import Config
from .search import Model, make_search

__all__ = ["Plan", "Planner"]


@dataclass(frozen=True)
class Plan:
    """The result of one decision.

    Attributes
    ----------
    actions : tuple of int
        The optimal sequence a_0..a_{H−1} (action indices).
    cost : float
        Its total cost J of eq. (4), as the search computed it.
    method : str
        The search method that found it.
    nodes : int
        Work the search did (prefixes or states evaluated).
    terms : dict of str to float
        The weighted cost of each term over the horizon (computed on first
        access); ``sum(terms.values())`` equals ``cost`` up to rounding.
    poses : ndarray, shape (H+1, D)
        Predicted poses ŝ_0..ŝ_H (ŝ_0 is the observed pose), on first access.
    motors : ndarray, shape (H+1, M)
        Predicted motor references m̂_0..m̂_H, on first access.
    optimal : bool
        True when the search finished: ``actions`` is the exact optimum.  False
        when it stopped at ``deadline_ms``: ``actions`` is the best sequence it
        had found.
    gap : float
        ``cost`` minus the largest lower bound on the optimum the search had
        proven: the optimum lies in ``[cost − gap, cost]`` (0 when optimal).
    """

    actions: tuple[int, ...]
    cost: float
    method: str
    nodes: int
    _breakdown: Callable[[], SequenceCost] = field(repr=False, compare=False)
    optimal: bool = True
    gap: float = 0.0

    @property
    def first(self) -> int:
        """The action to execute now, ``actions[0]``."""
        return self.actions[0]

    @cached_property
    def _evaluated(self) -> SequenceCost:
        return self._breakdown()

    @property
    def terms(self) -> dict[str, float]:
        return self._evaluated.terms

    @property
    def poses(self) -> np.ndarray:
        return self._evaluated.poses

    @property
    def motors(self) -> np.ndarray:
        return self._evaluated.motors


class Planner:
    """Receding-horizon planner over a finite action set.

    Parameters
    ----------
    cfg : Config
        The problem (see :func:`postgrasp.paper_config`).
    search : str, optional
        ``"auto"`` (default: ``cfg.search``), ``"exhaustive"``,
        ``"branch_and_bound"``, ``"dp"``, ``"depth_first"`` or ``"hybrid"``.
    horizon : int, optional
        Overrides ``cfg.horizon``.

    Examples
    --------
    >>> import postgrasp as pg
    >>> planner = pg.Planner(pg.paper_config("2d"))
    >>> plan = planner.plan([0.0, 0.0], [45.0] * 5, [10.0, 5.0])
    >>> plan.first
    9
    """

    def __init__(self, cfg: Config, search: str | None = None, horizon: int | None = None):
        if horizon is not None:
            cfg = cfg.replace(horizon=horizon)
        self.cfg = cfg
        self._search_name = search
        self.model = Model(cfg)
        self.search = make_search(self.model, cfg.search if search is None else search)

    def with_effects(self, mu) -> "Planner":
        """A planner for the same problem with the effect table ``mu`` (online updating).

        ``mu``: a constant table (A, D), or an :class:`~postgrasp.problem.EffectTable` (e.g. a
        state-dependent one, :class:`~postgrasp.adapt.MotorLinearGaussian`).

        The cost terms and the rest of the config are shared; the search is
        rebound to the new table (:meth:`~postgrasp.search.SearchMethod.rebind`:
        the exhaustive search computes again only its effect sums), so that a
        learning planner decides with the same search as a fixed one
        (``benchmarks/bench_adapt.py``).
        """
        from .problem import EffectTable

        eff = mu if isinstance(mu, EffectTable) else EffectTable(mu, axes=self.cfg.effects.axes)
        if eff.constant != self.cfg.effects.constant:  # another kind of table: a new planner, the config checked
            return Planner(self.cfg.replace(effects=eff), search=self._search_name)
        out = Planner.__new__(Planner)
        out.cfg = self.cfg.with_effects(eff)
        out._search_name = self._search_name
        out.model = self.model.with_effects(out.cfg)  # the cost terms do not depend on the table: shared
        out.search = self.search.rebind(out.model)
        return out

    def at_state(self, motors) -> "Planner":
        """The planner of one decision at the references ``motors`` (M,).

        With a state-dependent margin model (``[grasp] margin_anchors``) a planner
        whose constant margin model is ν(m) (:meth:`~postgrasp.problem.GraspFloor.margin_at`),
        its search rebound to it (cost terms shared); otherwise this planner.
        :meth:`plan` and :meth:`plan_batch` decide with it.
        """
        if not self.cfg.grasp.state_dependent:
            return self
        out = Planner.__new__(Planner)
        out.cfg = self.cfg.at_margin(self.cfg.grasp.margin_at(motors))
        out._search_name = self._search_name
        out.model = self.model.with_margin(out.cfg)
        out.search = self.search.rebind(out.model)  # the exhaustive search computes its margin sums only
        return out

    @property
    def horizon(self) -> int:
        """The prediction horizon H."""
        return self.model.horizon

    def plan(self, pose, motors, target, previous: int | None = None, margin=None, *,
             deadline_ms: float | None = None, warm=None) -> Plan:
        """Plan from the observed pose and motor references.

        Parameters
        ----------
        pose : array_like, shape (D,)
            Observed pose s_k, degrees.
        motors : array_like, shape (M,)
            Current motor references m_k, degrees.
        target : array_like, shape (D,)
            Desired pose s_d, degrees.
        previous : int or None
            The last executed action (for the switching term), None before the first.
        margin : float or array_like, shape (K,), optional
            The observed grasp margins; required when the config has a
            predictive margin model (``[grasp] margin_effect``), refused otherwise.
        deadline_ms : float, optional
            Time budget of the decision, from the call.  A search that has not
            finished by then returns the best sequence it has found
            (``plan.optimal = False``, with ``plan.gap``); there is one from the
            start (the greedy sequence, or ``warm`` completed greedily).  None
            (default): search to the end.
        warm : sequence of int, optional
            A starting incumbent, typically the previous plan's actions shifted
            by one (``previous_plan.actions[1:]``); it can only speed the search
            up, the answer of a finished search does not depend on it.

        Returns
        -------
        Plan

        Raises
        ------
        postgrasp.errors.ConfigError
            An input of the wrong length, non-finite, a bad ``previous``,
            ``deadline_ms`` or ``warm``.
        postgrasp.errors.InfeasibleError
            No sequence keeps every motor inside its range.
        postgrasp.errors.DeadlineError
            The deadline passed before any feasible sequence was found.
        """
        deadline = _deadline(deadline_ms)
        D, M, A = self.model.n_axes, self.model.n_motors, self.model.n_actions
        s = _vector("pose", pose, D, "one per pose axis")
        t = _vector("target", target, D, "one per pose axis")
        m = _vector("motors", motors, M, "one per motor")
        if previous is not None:
            if isinstance(previous, bool) or not isinstance(previous, (int, np.integer)) or not 0 <= previous < A:
                raise ConfigError("previous", previous, f"must be None or an action index in 0..{A - 1}")
            previous = int(previous)
        g = self._margin(margin)
        here = self.at_state(m)
        result = here.search.solve(s, m, t, previous, g, deadline=deadline, warm=self._warm(warm))
        cfg, terms, seq = here.cfg, self.model.terms, result.sequence
        return Plan(
            actions=seq,
            cost=result.cost,
            method=here.search.name,
            nodes=result.nodes,
            _breakdown=lambda: evaluate_sequence(cfg, terms, s, m, t, seq, previous, g),
            optimal=result.optimal,
            gap=result.gap,
        )

    def _warm(self, warm) -> tuple[int, ...] | None:
        if warm is None:
            return None
        A = self.model.n_actions
        try:
            seq = tuple(warm)
        except TypeError:
            raise InputError("warm", warm, "must be a sequence of action indices") from None
        for a in seq:
            if isinstance(a, bool) or not isinstance(a, (int, np.integer)) or not 0 <= a < A:
                raise InputError("warm", list(seq), f"must hold action indices in 0..{A - 1}")
        return tuple(int(a) for a in seq)

    def _margin(self, margin) -> np.ndarray | None:
        K = self.cfg.grasp.n_margins
        if K == 0:
            if margin is not None:
                raise ConfigError("margin", margin, "the config has no predictive margin model ([grasp] margin_effect)")
            return None
        if margin is None:
            raise ConfigError("margin", None, "is required: the config has a predictive margin model ([grasp] margin_effect)")
        return _vector("margin", margin, K, "one per margin quantity")

    def plan_batch(self, poses, motors, targets, previous, margins=None, *, deadline_ms: float | None = None,
                   warm=None) -> list[Plan]:
        """Plan B independent decisions at once (faster where the search supports it).

        Parameters
        ----------
        poses : array_like, shape (B, D)
        motors : array_like, shape (B, M)
        targets : array_like, shape (B, D)
        previous : sequence of (int or None), length B
        margins : sequence, length B, optional
            Observed grasp margins, with a predictive margin model.
        deadline_ms : float, optional
            Time budget of the whole batch, from the call (see :meth:`plan`):
            every plan is returned by then, flagged where it is not optimal.
        warm : sequence, length B, optional
            A starting incumbent per decision (each None or a sequence).

        Returns
        -------
        list of Plan
            Plan b equals ``plan(poses[b], motors[b], targets[b], previous[b])`` when it is optimal.
        """
        deadline = _deadline(deadline_ms)
        D, M, A = self.model.n_axes, self.model.n_motors, self.model.n_actions
        P = _batch("poses", poses, D)
        Mo = _batch("motors", motors, M)
        T = _batch("targets", targets, D)
        prev = list(previous)
        if not (P.shape[0] == Mo.shape[0] == T.shape[0] == len(prev)):
            raise ConfigError("previous", len(prev), "batch inputs must all have the same length B")
        for p in prev:
            if p is not None and not (isinstance(p, (int, np.integer)) and 0 <= p < A):
                raise ConfigError("previous", p, f"must be None or an action index in 0..{A - 1}")
        G = None
        if self.cfg.grasp.predictive or margins is not None:
            ms = [None] * len(prev) if margins is None else list(margins)
            G = [self._margin(g) for g in ms]
        W = None
        if warm is not None:
            W = [self._warm(w) for w in warm]
            if len(W) != len(prev):
                raise InputError("warm", len(W), "batch inputs must all have the same length B")
        terms, name = self.model.terms, self.search.name
        if self.cfg.grasp.state_dependent:  # one model per decision: each is solved by its own search
            here = [self.at_state(Mo[b]) for b in range(len(prev))]
            cfgs = [p.cfg for p in here]
            results = [p.search.solve(P[b], Mo[b], T[b], prev[b], G[b], deadline=deadline,
                                      warm=None if W is None else W[b]) for b, p in enumerate(here)]
        else:
            cfgs = [self.cfg] * len(prev)
            results = self.search.solve_batch(P, Mo, T, prev, G, deadline=deadline, warm=W)
        return [
            Plan(
                actions=r.sequence,
                cost=r.cost,
                method=name,
                nodes=r.nodes,
                _breakdown=(lambda b=b, r=r: evaluate_sequence(
                    cfgs[b], terms, P[b], Mo[b], T[b], r.sequence, prev[b], None if G is None else G[b])),
                optimal=r.optimal,
                gap=r.gap,
            )
            for b, r in enumerate(results)
        ]


#: The searches stop this long before a deadline (at most, and at most 5 % of the budget): the time to
#: finish the step under way and build the answer (``benchmarks/bench_planner.py --anytime``: max overrun).
DEADLINE_RESERVE_MS = 0.5


def _deadline(deadline_ms) -> float | None:
    """The :func:`time.perf_counter` time at which a search given ``deadline_ms`` stops, or None."""
    t0 = time.perf_counter()
    if deadline_ms is None:
        return None
    if isinstance(deadline_ms, bool) or not isinstance(deadline_ms, (int, float, np.integer, np.floating)) \
            or not (np.isfinite(deadline_ms) and deadline_ms > 0):
        raise InputError("deadline_ms", deadline_ms, "must be a number > 0 (milliseconds), or None")
    budget = float(deadline_ms)
    return t0 + (budget - min(DEADLINE_RESERVE_MS, 0.05 * budget)) / 1000.0


def _batch(name: str, value, width: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ConfigError(name, list(arr.shape), f"must have shape (B, {width})")
    if not np.isfinite(arr).all():
        raise ConfigError(name, "...", "must contain only finite numbers")
    return arr


def _vector(name: str, value, size: int, what: str) -> np.ndarray:
    """A finite float64 vector of length ``size`` (a fast path for ndarrays)."""
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError(name, value, "must be a list of numbers") from None
    if arr.shape[0] != size:
        raise ConfigError(name, arr.tolist(), f"must have {size} entries, {what} (got {arr.shape[0]})")
    if not all(map(math.isfinite, arr.tolist())):  # for a few entries, 5x faster than np.isfinite(arr).all()
        raise ConfigError(name, arr.tolist(), "must contain only finite numbers")
    return arr
