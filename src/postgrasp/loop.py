"""The closed loop: observe → stop rules → decide → act → record.

:class:`Loop` is the only place where a policy meets a plant.  Every closed
loop of postgrasp is this one stepper with a different plant side:

- :func:`postgrasp.episode.run_episodes` (and ``run_episode``): simulated
  plants, B episodes in lock step with one batched decision per step
  (:class:`PlantActuator`);
- :class:`postgrasp.hardware.runtime.Runtime`: the servo bus and a pose
  stream, with the deadline, watchdogs, clamping and signals (the runtime is
  the :class:`Actuator`);
- log replay: :func:`postgrasp.io.mcap.log_steps` reads a log back into the
  same :class:`Step` records the loop writes.

Each step k of each active episode:

1. the stop rules (:class:`StopRules`) look at the observed step k: success
   when ``‖s_d − s_k‖ < threshold``, ``max_steps`` when k reaches the limit;
2. the policy decides, for every active episode at once (:class:`PlannerPolicy`
   plans with :meth:`~postgrasp.planner.Planner.plan_batch`;
   :class:`ScriptedPolicy` executes chosen actions, e.g. calibration probes);
3. the actuator may refuse the decision (:meth:`Actuator.admit`: a plan past
   its deadline; the state is then observed again and the step decided again),
   else carries it out (:meth:`Actuator.execute`) and observes step k+1;
4. an optional learner sees the executed step and its outcome
   (:class:`EffectLearner`: online updating of the effect table; the policy's
   table may change between decisions);
5. the completed step is recorded (:meth:`Actuator.record`: log, callbacks).

An actuator or a policy ends an episode with another reason by raising
:class:`Stop`; every reason is in :data:`STOP_REASONS`.  Episodes are
assembled from the steps by :meth:`postgrasp.episode.Episode.from_steps`.

One file over 400 lines because it is one protocol: the record, the stop
rules, the policy, learner and plant-side interfaces and the stepper that
ties them are read (and changed) together; the policies built on it that are
not part of the loop itself live in :mod:`postgrasp.policies`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from .costs import TERM_NAMES
from .errors import DeadlineError, InfeasibleError, PlantError
from .planner import Plan, Planner
from .plants.base import Observation

__all__ = [
    "STOP_REASONS",
    "TIMING_KEYS",
    "STATUS_KEY",
    "Step",
    "Track",
    "Stop",
    "StopRules",
    "Policy",
    "PlannerPolicy",
    "ScriptedPolicy",
    "Learner",
    "EffectLearner",
    "Actuator",
    "PlantActuator",
    "Loop",
]

#: Every reason an episode can stop for, and what it means.
STOP_REASONS = {
    "success": "the pose error fell below the threshold",
    "max_steps": "the step limit was reached without success",
    "watchdog_pose": "no valid pose arrived within the watchdog time",
    "watchdog_servo": "no servo status arrived within the watchdog time",
    "pose_conflict": "a second pose stream was heard: which one is the tracker cannot be told",
    "servo_error": "a servo reported a hardware error",
    "comm_error": "the servo bus failed at start-up",
    "start_out_of_range": "a motor started outside the motor range",
    "deadline": "the planner missed its decision deadline too often",
    "infeasible": "no action sequence keeps the motors inside their range",
    "interrupted": "SIGINT (Ctrl-C)",
    "terminated": "SIGTERM",
    "hangup": "SIGHUP (the terminal or the SSH session closed)",
    "quit": "SIGQUIT (Ctrl-\\)",
    "log_error": "the log could not be written (disk full, file-size limit)",
    "error": "a back-end refused a request (e.g. a simulated plant)",
}

#: The per-step timings a hardware step records, in ms (see :class:`Step`).
TIMING_KEYS = ("read", "pose_wait", "plan", "command", "sleep", "log", "step", "overhead", "late")

#: ``Observation.info`` key (declared in :data:`postgrasp.plants.INFO_KEYS`) under which a
#: hardware observation carries its :class:`~postgrasp.hardware.motors.MotorStatus`
#: (it becomes :attr:`Step.status`).
STATUS_KEY = "servo_status"


@dataclass(slots=True, eq=False)
class Step:
    """Decision step k of one episode: what was observed, decided, commanded and how long it took.

    The one record of a step: episodes are assembled from it
    (:meth:`~postgrasp.episode.Episode.from_steps`), the MCAP log writes it
    (:meth:`~postgrasp.io.mcap.EpisodeLogger.step`) and reads it back
    (:func:`~postgrasp.io.mcap.log_steps`).

    Attributes
    ----------
    k : int
    pose : ndarray, shape (D,)
        Observed pose s_k, degrees.
    refs : ndarray, shape (M,)
        Motor references m_k held while observing, degrees.
    error : float
        ‖s_d − s_k‖₂.
    stamp : float
        Unix seconds of the observation.
    status : MotorStatus or None
        The servo reading of a hardware step.
    margin : ndarray or None
        Observed grasp margins (a predictive margin model).
    plan : Plan or None
        The decision, when a planner made it.
    action : int or None
        The action decided (executed unless the runtime refused or dry-ran it).
    cost : float
        Planned cost J (NaN without a plan).
    terms : tuple of float or None
        Weighted cost per term, in :data:`postgrasp.costs.TERM_NAMES` order.
    latency : float
        Decision wall time, s (a lock-step batch's time divided by its size).
    command : ndarray or None
        m_{k+1} as commanded (None when nothing was commanded).
    ticks : list of int or None
        Goal ticks written (hardware).
    clamped, executed : bool
        The command was clamped; it was carried out (False in a dry run).
    timings : dict of str to float, or None
        None in simulation; hardware steps, in ms (:data:`TIMING_KEYS`): ``read`` (servo reads),
        ``pose_wait`` (waiting for a fresh pose), ``plan``, ``command``,
        ``sleep`` (idle polling while settling), ``log`` (recording the previous
        step), ``step`` (the whole step, from the end of the previous step's
        record to the end of this one, so the loop's time is accounted for
        exactly once), ``overhead`` = step − plan − sleep − pose_wait and, with
        ``wait = "period"``, ``late`` (how far past its scheduled end the step
        ended: the next step's start against its deadline).
    faults : sequence of (kind, message)
        The faults of this step (an empty tuple until the first).
    """

    k: int
    pose: np.ndarray
    refs: np.ndarray
    error: float
    stamp: float = 0.0
    status: Any = None
    margin: np.ndarray | None = None
    plan: Plan | None = None
    action: int | None = None
    cost: float = math.nan
    terms: tuple | None = None
    latency: float = math.nan
    command: np.ndarray | None = None
    ticks: list | None = None
    clamped: bool = False
    executed: bool = False
    timings: dict | None = None
    faults: Sequence = ()


@dataclass(slots=True, eq=False)
class Track:
    """One episode in progress: its target, its steps so far and how it ended.

    ``steps[-1]`` is the step being decided; every earlier step is complete
    and recorded.  ``previous`` is the last executed action (the switching
    term's a_{k−1}); ``reason`` is None while the episode runs.
    """

    target: np.ndarray
    steps: list
    previous: int | None = None
    reason: str | None = None
    message: str = ""
    recorded: int = 0

    @property
    def current(self) -> Step:
        return self.steps[-1]


class Stop(Exception):
    """Raised by an actuator or a policy to end the episode with one of :data:`STOP_REASONS`."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason
        self.message = message


@dataclass(frozen=True)
class StopRules:
    """The paper's stop rules, written once.

    Parameters
    ----------
    threshold : float or None
        Success when ‖s_d − s_k‖ < threshold (None: never, e.g. a probing run).
    max_steps : int
        Stop after this many actions.
    infeasible : bool
        End the episode with ``"infeasible"`` when the policy finds no feasible
        action (the runtime) instead of raising :class:`~postgrasp.errors.InfeasibleError`.
    """

    threshold: float | None
    max_steps: int
    infeasible: bool = False

    @classmethod
    def of(cls, cfg, threshold: float | None = None, max_steps: int | None = None, **kw) -> "StopRules":
        """The rules of a config's task, with optional overrides."""
        return cls(cfg.task.threshold if threshold is None else float(threshold),
                   cfg.task.max_steps if max_steps is None else int(max_steps), **kw)

    def check(self, step: Step) -> tuple[str, str] | None:
        """``(reason, message)`` when the episode stops at the observed ``step``, else None."""
        err = step.error
        if self.threshold is not None and err < self.threshold:
            return "success", f"pose error {err:.3f}° < threshold {self.threshold:g}° after {step.k} steps"
        if step.k >= self.max_steps:
            return "max_steps", f"{step.k} steps without reaching the threshold (error {err:.3f}°)"
        return None


# ----------------------------------------------------------------------------- policies


class Policy(Protocol):
    """Decides the action of each active episode, all at once.

    ``margin_key``: the ``Observation.info`` key of the grasp margins the
    policy needs (None: none).  ``use_effects(mu)``: a new effect table
    (online adaptation); a policy that does not plan ignores it.
    """

    margin_key: str | None

    def decide(self, tracks: Sequence[Track]) -> Sequence[tuple[int, Plan | None]]:
        """``(action, plan or None)`` for each track, from its current step."""
        ...

    def use_effects(self, mu) -> None:
        ...


class PlannerPolicy:
    """Receding-horizon decisions: one plan per track, batched when there are several.

    Parameters
    ----------
    planner : Planner
    margins : bool
        Read the observed grasp margins when the config predicts them (the
        hardware runtime has no margin sensor: False).
    deadline_ms : float, optional
        Plan each track with this deadline (one by one: the deadline is per
        decision), warm-started from its previous plan shifted by one (see
        :meth:`Planner.plan`); when not even a feasible sequence was found in
        time that track's decision is ``(None, None)``.
    """

    def __init__(self, planner: Planner, margins: bool = True, deadline_ms: float | None = None):
        self.planner = planner
        g = planner.cfg.grasp
        self.margin_key = g.margin_key if (margins and g.predictive) else None
        self.deadline_ms = deadline_ms

    def decide(self, tracks):
        if self.deadline_ms is not None:  # a deadline is per decision: each track is planned on its own
            return [self._decide_by_deadline(tr) for tr in tracks]
        if len(tracks) == 1:
            tr = tracks[0]
            s = tr.steps[-1]
            plan = self.planner.plan(s.pose, s.refs, tr.target, tr.previous, s.margin)
            return [(plan.first, plan)]
        steps = [tr.steps[-1] for tr in tracks]
        plans = self.planner.plan_batch(
            [s.pose for s in steps],
            [s.refs for s in steps],
            [tr.target for tr in tracks],
            [tr.previous for tr in tracks],
            [s.margin for s in steps] if self.margin_key is not None else None,
        )
        return [(p.first, p) for p in plans]

    def _decide_by_deadline(self, tr):
        s = tr.steps[-1]
        last = tr.steps[-2] if len(tr.steps) > 1 else None
        warm = last.plan.actions[1:] if last is not None and last.executed and last.plan is not None else None
        try:
            plan = self.planner.plan(s.pose, s.refs, tr.target, tr.previous, s.margin,
                                     deadline_ms=self.deadline_ms, warm=warm)
        except DeadlineError:
            return (None, None)
        return (plan.first, plan)

    def use_effects(self, mu) -> None:
        """Plan with the effect table ``mu`` from now on (rebuilds the planner if it changed).

        ``mu``: a constant table (A, D), or an :class:`~postgrasp.problem.EffectTable` (a state-dependent one).
        """
        if _same_effects(mu, self.planner.cfg.effects):
            return
        self.planner = self.planner.with_effects(mu)


def _same_effects(new, effects) -> bool:
    """Is ``new`` (an (A, D) table or an EffectTable) the table ``effects`` already is?"""
    if isinstance(new, np.ndarray) or not hasattr(new, "mu"):
        return effects.constant and np.array_equal(new, effects.mu)
    if new.constant != effects.constant or not np.array_equal(new.mu, effects.mu):
        return False
    return new.constant or (np.array_equal(new.jacobian, effects.jacobian)
                            and np.array_equal(new.reference, effects.reference))


class ScriptedPolicy:
    """Execute chosen actions instead of planned ones (calibration probes, fixed sequences).

    Parameters
    ----------
    actions : sequence of int, or callable
        Action k of every episode, or ``choose(track) -> int``.  A sequence
        that runs out stops the episode (``max_steps``).
    """

    margin_key = None

    def __init__(self, actions: Sequence[int] | Callable[[Track], int]):
        self._choose = actions if callable(actions) else None
        self.actions = None if callable(actions) else [int(a) for a in actions]

    def decide(self, tracks):
        if self._choose is not None:
            return [(int(self._choose(tr)), None) for tr in tracks]
        out = []
        for tr in tracks:
            k = tr.steps[-1].k
            if k >= len(self.actions):
                raise Stop("max_steps", f"the {len(self.actions)} scripted actions are done")
            out.append((self.actions[k], None))
        return out

    def use_effects(self, mu) -> None:
        """A script does not plan: nothing to update."""


# ----------------------------------------------------------------------------- learning


class Learner(Protocol):
    """Sees every executed step with its outcome, after the outcome is observed."""

    def learn(self, step: Step, outcome: Step, policy: Policy, target: np.ndarray) -> None:
        """Update the model from ``step`` (executed) and ``outcome`` (the next step's observation).

        ``target`` is the episode's s_d (the next decision's error is ``target − outcome.pose``).
        """
        ...


class EffectLearner:
    """Online updating of the effect table in the loop.

    Feeds each executed step (action, the references it started from, the
    observed pose change) to ``model`` (a :class:`~postgrasp.adapt.EffectModel`:
    ``observe(action, motors, change)`` and ``table()``) and hands the policy
    the table to plan the next decision on.  ``on_learn(step, model)``, when
    given, is called after each update (e.g. to log the model state).
    """

    def __init__(self, model, on_learn: Callable[[Step, Any], None] | None = None):
        self.model = model
        self.on_learn = on_learn

    def learn(self, step: Step, outcome: Step, policy: Policy, target: np.ndarray) -> None:
        self.model.observe(step.action, step.refs, outcome.pose - step.pose)
        policy.use_effects(self.model.table(error=np.asarray(target, dtype=float) - outcome.pose, motors=outcome.refs))
        if self.on_learn is not None:
            self.on_learn(step, self.model)


# ----------------------------------------------------------------------------- plant side


class Actuator(Protocol):
    """The plant side of the loop, per episode index b."""

    def observe(self, b: int) -> Observation:
        """Observe again, after a refused decision."""
        ...

    def admit(self, b: int, step: Step) -> bool:
        """May ``step``'s decision be carried out?  False: observe again and decide again."""
        ...

    def execute(self, b: int, step: Step) -> Observation:
        """Carry out ``step.action`` (set ``step.command``, ``step.executed``); return the next observation."""
        ...

    def record(self, b: int, step: Step) -> None:
        """``step`` is complete (or ends the episode, or was refused): log it."""
        ...


class PlantActuator:
    """Simulated plants as the loop's plant side (one per episode).

    ``on_step(b, k, plan, observation)`` is called after each executed action.
    With ``stop_on_plant_error``, a plant that refuses an action (a
    :class:`~postgrasp.errors.PlantError`, e.g. the MuJoCo hand losing its
    grasp) ends that episode with reason ``"error"`` instead of raising (a
    study's trial outcome, not a failure of the study).
    """

    def __init__(self, plants: Sequence, on_step: Callable[[int, int, Plan | None, Observation], None] | None = None,
                 stop_on_plant_error: bool = False):
        self.plants = list(plants)
        self.on_step = on_step
        self.stop_on_plant_error = stop_on_plant_error
        self._outcome: list[Observation | None] = [None] * len(self.plants)

    def start(self, seeds: Sequence) -> list[Observation]:
        """``plant.reset(seed=...)`` of every plant: the first observations."""
        return [p.reset(seed=s) for p, s in zip(self.plants, seeds)]

    def observe(self, b: int) -> Observation:
        return self.plants[b].observe()

    def admit(self, b: int, step: Step) -> bool:
        return True

    def execute(self, b: int, step: Step) -> Observation:
        try:
            obs = self.plants[b].apply(step.action)
        except PlantError as exc:
            if not self.stop_on_plant_error:
                raise
            raise Stop("error", str(exc)) from None
        step.command = obs.motors
        step.executed = True
        self._outcome[b] = obs
        return obs

    def record(self, b: int, step: Step) -> None:
        if self.on_step is not None and step.executed:
            self.on_step(b, step.k, step.plan, self._outcome[b])


# ----------------------------------------------------------------------------- the stepper


class Loop:
    """The stepper: B episodes in lock step, one (batched) decision per step.

    Parameters
    ----------
    policy : Policy
    actuator : Actuator
    rules : StopRules
    learner : Learner, optional
        Called after every executed step (online adaptation).
    record_terms : bool
        Record each planned decision's per-term cost (a breakdown per decision).
    keep_plans : bool
        Keep every step's :class:`~postgrasp.planner.Plan` (False: only the last recorded
        step keeps it, earlier steps keep their action, cost and terms; long lock-step
        batches hold less).

    Use ``begin(targets, observations)``, then ``step()`` until it returns
    False (or ``run()``); ``end(b, reason, message)`` stops episode b from
    outside.  ``tracks[b]`` holds episode b.
    """

    def __init__(self, policy: Policy, actuator: Actuator, rules: StopRules, *, learner: Learner | None = None,
                 record_terms: bool = True, keep_plans: bool = True):
        self.policy = policy
        self.actuator = actuator
        self.rules = rules
        self.learner = learner
        self.record_terms = record_terms
        self.keep_plans = keep_plans
        self.tracks: list[Track] = []

    def begin(self, targets: Sequence[np.ndarray], observations: Sequence[Observation]) -> list[Track]:
        """Start one episode per (validated) target from its first observation."""
        self.tracks = []
        for target, obs in zip(targets, observations):
            tr = Track(target, [])
            tr.steps.append(self._observed(tr, 0, obs))
            self.tracks.append(tr)
        return self.tracks

    @property
    def running(self) -> bool:
        return any(tr.reason is None for tr in self.tracks)

    def run(self) -> list[Track]:
        """Step until every episode has stopped."""
        while self.step():
            pass
        return self.tracks

    def end(self, b: int, reason: str, message: str) -> None:
        """Stop episode b with ``reason``; its last step is recorded if it was not yet."""
        tr = self.tracks[b]
        if tr.reason is not None:
            return
        tr.reason, tr.message = reason, message
        if tr.recorded < len(tr.steps):
            tr.recorded = len(tr.steps)
            self.actuator.record(b, tr.steps[-1])

    def step(self) -> bool:
        """One decision step of every active episode; False when none was active."""
        tracks, rules, act = self.tracks, self.rules, self.actuator
        active = []
        for b, tr in enumerate(tracks):
            if tr.reason is None:
                stop = rules.check(tr.steps[-1])
                if stop is None:
                    active.append(b)
                else:
                    self.end(b, *stop)
        if not active:
            return False
        t0 = time.perf_counter()
        try:
            decisions = self.policy.decide([tracks[b] for b in active])
        except Stop as stop:
            for b in active:
                self.end(b, stop.reason, stop.message)
            return True
        except InfeasibleError as exc:
            if not rules.infeasible:
                raise
            for b in active:
                self.end(b, "infeasible", str(exc))
            return True
        dt = (time.perf_counter() - t0) / len(active)
        admit, execute, record, observed = act.admit, act.execute, act.record, self._observed
        learner, terms, keep = self.learner, self.record_terms, self.keep_plans
        for b, (action, plan) in zip(active, decisions):
            tr = tracks[b]
            steps = tr.steps
            step = steps[-1]
            step.action, step.plan, step.latency = action, plan, dt
            try:
                if not admit(b, step):  # recorded, then replaced by a fresh observation
                    _decided(step, terms)
                    tr.recorded = len(steps)
                    record(b, step)
                    steps[-1] = observed(tr, step.k, act.observe(b))
                    tr.recorded = len(steps) - 1
                    continue
                obs = execute(b, step)
                if step.executed:
                    tr.previous = action
                nxt = observed(tr, step.k + 1, obs)
                steps.append(nxt)
                if learner is not None and step.executed:
                    learner.learn(step, nxt, self.policy, tr.target)
                if plan is not None:
                    _decided(step, terms)
                tr.recorded = len(steps) - 1
                record(b, step)
                if not keep and len(steps) > 2:
                    steps[-3].plan = None  # the last recorded step keeps its plan (a warm start)
            except Stop as stop:
                self.end(b, stop.reason, stop.message)
        return True

    def _observed(self, tr: Track, k: int, obs: Observation) -> Step:
        pose = np.asarray(obs.pose, dtype=float)
        info = obs.info if isinstance(obs.info, dict) else {}
        margin = None
        key = self.policy.margin_key
        if key is not None:
            if key not in info:
                raise PlantError(
                    "the config has a predictive grasp margin ([grasp] margin_effect) but the plant "
                    f"reports no margin (Observation.info[{key!r}])"
                )
            margin = np.atleast_1d(np.asarray(info[key], dtype=float))
        d = tr.target - pose
        # ‖d‖₂ exactly as numpy.linalg.norm computes it for a real vector (sqrt of d·d), without its overhead
        return Step(k, pose, np.asarray(obs.motors, dtype=float), math.sqrt(d.dot(d)), time.time(),
                    info.get(STATUS_KEY), margin)


def _decided(step: Step, terms: bool) -> None:
    """Copy the plan's cost (and per-term cost) into the step."""
    plan = step.plan
    if plan is not None:
        step.cost = plan.cost
        if terms:
            t = plan.terms
            step.terms = tuple(t[n] for n in TERM_NAMES)
