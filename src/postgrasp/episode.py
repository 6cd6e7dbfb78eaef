"""Episodes: the record of one closed-loop run, and the simulated loops that produce them.

The loop itself is :class:`postgrasp.loop.Loop`; :func:`run_episodes` and
:func:`run_episode` run it on simulated plants.  An :class:`Episode` is
assembled from the loop's :class:`~postgrasp.loop.Step` records
(:meth:`Episode.from_steps`), by the simulation, the hardware runtime and the
log reader alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from .adapt import learner_seed, make_learner
from .costs import TERM_NAMES
from .errors import InputError
from .loop import EffectLearner, Loop, PlannerPolicy, PlantActuator, StopRules
from .planner import Plan, Planner
from .plants.base import Plant, SeedLike
from .problem import check_pose

__all__ = ["Episode", "run_episode", "run_episodes"]


@dataclass(frozen=True)
class Episode:
    """One closed-loop run, as arrays.

    Attributes
    ----------
    target : ndarray, shape (D,)
    poses : ndarray, shape (K+1, D)
        Observed poses s_0..s_K.
    motors : ndarray, shape (K+1, M)
        Motor references m_0..m_K.
    actions : ndarray of int, shape (K,)
        Executed actions a_0..a_{K−1}.
    costs : ndarray, shape (K,)
        Planned cost J of each decision.
    terms : ndarray, shape (K, 5)
        Per-term planned cost of each decision, columns :data:`postgrasp.costs.TERM_NAMES`
        (empty, shape (0, 5), when the run was asked not to record them).
    latencies : ndarray, shape (K,)
        Wall time of each decision, seconds (in a lock-step batch: the batch's time
        divided by the number of decisions in it).
    success : bool
        The stop was ``‖s_d − s_K‖ < threshold``.
    reason : str
        One of :data:`postgrasp.loop.STOP_REASONS` (``"success"`` or ``"max_steps"`` in simulation).
    threshold : float
    sigma : ndarray, shape (A, M)
        The action set's σ (for energies and switches).
    message : str
        Why the episode stopped, when a back-end stopped it (reason ``"error"``: e.g. the
        plant's "grasp lost ..."); empty otherwise.
    """

    target: np.ndarray
    poses: np.ndarray
    motors: np.ndarray
    actions: np.ndarray
    costs: np.ndarray
    terms: np.ndarray
    latencies: np.ndarray
    success: bool
    reason: str
    threshold: float
    sigma: np.ndarray
    message: str = ""

    @property
    def steps(self) -> int:
        """K, the number of executed actions."""
        return int(self.actions.shape[0])

    @property
    def errors(self) -> np.ndarray:
        """‖s_d − s_k‖₂ for k = 0..K, shape (K+1,)."""
        return np.linalg.norm(self.target - self.poses, axis=1)

    @classmethod
    def from_steps(cls, steps: Sequence, target, reason: str, threshold: float, sigma, terms: bool = True,
                   message: str = "") -> "Episode":
        """The episode of ``steps`` s_0..s_K: the decisions of all but the last step (whose outcome
        was not observed, or which ended the episode).

        Parameters
        ----------
        steps : sequence of :class:`~postgrasp.loop.Step`
        target : ndarray, shape (D,)
        reason : str
        threshold : float
        sigma : ndarray, shape (A, M)
        terms : bool
            Assemble the per-term costs (else ``terms`` has shape (0, n_terms)); a
            decision without them (a scripted action) has a row of NaN.
        message : str
            Why a back-end stopped it (reason ``"error"``).
        """
        n = max(0, len(steps) - 1)
        decided = steps[:n]
        nt = len(TERM_NAMES)
        if terms:
            nan = (np.nan,) * nt
            rows = np.array([nan if s.terms is None else s.terms for s in decided]).reshape(-1, nt)
        else:
            rows = np.array([]).reshape(-1, nt)
        return cls(
            target=target,
            poses=np.array([s.pose for s in steps]).reshape(-1, target.shape[0]),
            motors=np.array([s.refs for s in steps]).reshape(-1, sigma.shape[1]),
            actions=np.array([s.action for s in decided], dtype=int),
            costs=np.array([s.cost for s in decided], dtype=float),
            terms=rows,
            latencies=np.array([s.latency for s in decided], dtype=float),
            success=reason == "success",
            reason=str(reason),
            threshold=threshold,
            sigma=sigma,
            message=str(message),
        )


def run_episodes(
    planner: Planner,
    plants: Sequence[Plant],
    targets: Sequence,
    seeds: Sequence[SeedLike] | None = None,
    *,
    threshold: float | None = None,
    max_steps: int | None = None,
    record_terms: bool = True,
    on_step: Callable[[int, int, Plan, object], None] | None = None,
    online=None,
    stop_on_plant_error: bool = False,
) -> list[Episode]:
    """Close B loops in lock step, planning the B decisions of each step in one batch.

    Episode b is the same as ``run_episode(planner, plants[b], targets[b], seeds[b])``.

    Parameters
    ----------
    planner : Planner
    plants : sequence of Plant
        One plant per episode (distinct objects).
    targets : sequence of array_like, each shape (D,)
    seeds : sequence, optional
        Passed to ``plants[b].reset(seed=...)``.
    threshold, max_steps : optional
        Override the config's task (1.0°/1.5° and 50 in the paper).
    record_terms : bool
        Record the per-term cost of each decision (costs a breakdown per decision).
    on_step : callable, optional
        ``on_step(b, k, plan, observation)`` after each action of episode b.
    online : EffectModel or str, optional
        Online updating of the effect table (one episode only): a learner
        (:class:`postgrasp.adapt.EffectModel`, e.g. ``JointGaussian``) or a
        method name of :data:`postgrasp.adapt.LEARNERS` (built from the
        planner's config by :func:`postgrasp.adapt.make_learner`).  It starts
        from its prior, seeded from the episode's seed
        (:func:`postgrasp.adapt.learner_seed`); after each step the observed
        pose change is fed to it, and the next decision plans on its table
        (:class:`postgrasp.loop.EffectLearner`).  Default: the config's
        ``[online] method`` (``"off"``: no learning).  With several plants and
        a method name, each episode gets its own learner and runs on its own.
    stop_on_plant_error : bool
        A plant that refuses an action (e.g. a lost grasp) ends that episode
        with reason ``"error"`` instead of raising (studies).
    """
    if online is None:
        online = planner.cfg.online.method
    if isinstance(online, str) and make_learner(planner.cfg, online) is None:  # "off" (an unknown name raises)
        online = None
    if online is not None and len(plants) != 1:
        if not isinstance(online, str):
            raise InputError("plants", len(plants), "one learner object runs one episode at a time")
        seeds = [None] * len(plants) if seeds is None else list(seeds)
        return [
            run_episodes(planner, [p], [t], [s], threshold=threshold, max_steps=max_steps, record_terms=record_terms,
                         stop_on_plant_error=stop_on_plant_error,
                         on_step=None if on_step is None else (lambda _, k, plan, obs, b=b: on_step(b, k, plan, obs)),
                         online=online)[0]
            for b, (p, t, s) in enumerate(zip(plants, targets, seeds))
        ]
    if isinstance(online, str):
        online = make_learner(planner.cfg, online)
    if online is not None:
        online.reset(seed=learner_seed(None if seeds is None else list(seeds)[0]))
    cfg = planner.cfg
    targets = [check_pose("target", t, cfg.n_axes) for t in targets]
    seeds = [None] * len(targets) if seeds is None else list(seeds)
    rules = StopRules.of(cfg, threshold, max_steps)
    plant_side = PlantActuator(plants, on_step, stop_on_plant_error)
    loop = Loop(PlannerPolicy(planner), plant_side, rules,
                learner=None if online is None else EffectLearner(online), record_terms=record_terms,
                keep_plans=False)
    loop.begin(targets, plant_side.start(seeds))
    tracks = loop.run()
    return [Episode.from_steps(tr.steps, tr.target, tr.reason, rules.threshold, cfg.actions.sigma, record_terms,
                               tr.message if tr.reason == "error" else "")
            for tr in tracks]


def run_episode(
    planner: Planner,
    plant: Plant,
    target,
    seed: SeedLike = None,
    *,
    threshold: float | None = None,
    max_steps: int | None = None,
    on_step: Callable[[int, Plan, object], None] | None = None,
    online=None,
    stop_on_plant_error: bool = False,
) -> Episode:
    """Close the loop until success or ``max_steps`` actions.

    Parameters
    ----------
    planner : Planner
    plant : Plant
    target : array_like, shape (D,)
        s_d, degrees.
    seed : optional
        Passed to ``plant.reset(seed=...)``.
    threshold, max_steps : optional
        Override the config's task (1.0°/1.5°, 50 in the paper).
    on_step : callable, optional
        Called as ``on_step(k, plan, observation)`` after each action.
    online : optional
        Online updating of the effect table (see :func:`run_episodes`).
    stop_on_plant_error : bool
        See :func:`run_episodes`.

    Returns
    -------
    Episode
    """
    hook = None if on_step is None else (lambda b, k, plan, obs: on_step(k, plan, obs))
    return run_episodes(
        planner, [plant], [target], [seed], threshold=threshold, max_steps=max_steps, on_step=hook, online=online,
        stop_on_plant_error=stop_on_plant_error,
    )[0]
