"""Identify an action-effect table from probe data, on any plant.

Each action is probed from ``N`` starting states: the plant is brought to a
start state (a short random walk of feasible actions from its reset grasp),
the action is executed once, and the observed pose change is recorded.  The
table is the per-action **median** of the changes (robust to observation
noise, slips and outliers); the spread is the scaled median absolute
deviation; grasp-kept counts say how often the grasp survived the probe.

Start states come from the plant's ``save_state``/``restore_state`` when it
has them (one walk per start, every action probed from the same state), and
otherwise by replaying the walk after ``reset`` before each probe (exact for a
deterministic plant, statistically equivalent for a stochastic one).

When the plant's observations carry a grasp margin (``info["margin"]``, as
the MuJoCo hand's do), the per-action median change of the margin is
identified too, for a margin-aware P_stab.

What an identification turns into lives beside it: planner config pieces
(:mod:`postgrasp.calibration_config`) and its report
(:mod:`postgrasp.calibration_report`).  Online learning in closed loop,
:class:`~postgrasp.adapt.OnlineEffectTable`, is :mod:`postgrasp.adapt` (still
importable from here).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import calibration_config, calibration_report
from .adapt import OnlineEffectTable
from .errors import InputError, PlantError
from .plants.base import Plant, StatefulPlant
from .problem import Config, EffectTable, GraspFloor, MotorRange

__all__ = ["CalibrationResult", "EffectStatistics", "effect_statistics", "median_interval", "start_walks", "calibrate",
           "calibrate_config", "OnlineEffectTable", "MAD_SCALE", "CONFIDENCE"]

#: Median absolute deviation × this = standard deviation for normal data.
MAD_SCALE = 1.4826
#: Coverage of the confidence interval of each table entry.
CONFIDENCE = 0.95


def median_interval(values, level: float = CONFIDENCE) -> tuple[float, float]:
    """A distribution-free confidence interval of the median: two order statistics.

    With the n finite values sorted, ``(x_(j), x_(n+1-j))`` for the largest j with
    P(B ≤ j − 1) ≤ (1 − level)/2, B ~ Binomial(n, 1/2): it covers the true median with
    probability ≥ ``level`` whatever the distribution (10 values: x_(2)..x_(9), 97.9 %).
    Fewer than 6 values cannot reach 95 %: ``(-inf, inf)``.
    """
    x = np.sort(np.asarray(values, dtype=float)[np.isfinite(values)])
    n = x.size
    alpha = (1.0 - level) / 2
    j, tail = 0, 0.0
    while n and j < n // 2:
        nxt = tail + math.comb(n, j) / 2.0 ** n  # P(B <= j)
        if nxt > alpha:
            break
        tail, j = nxt, j + 1
    if j == 0:
        return -math.inf, math.inf
    return float(x[j - 1]), float(x[n - j])


@dataclass(frozen=True, eq=False)
class EffectStatistics:
    """Per-entry statistics of probe samples (N, A, D): median, spread, confidence interval, count."""

    mu: np.ndarray
    spread: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    n: np.ndarray


def effect_statistics(samples: np.ndarray, level: float = CONFIDENCE) -> EffectStatistics:
    """The table from samples of shape (N, A, D), NaN where a probe is missing or rejected.

    ``mu`` the median (0 where an entry has no sample), ``spread`` the scaled median absolute
    deviation, ``ci_low``/``ci_high`` the median's interval (:func:`median_interval`), ``n`` the
    samples per entry.  Both calibrations (a simulated plant, a hand) use it.
    """
    samples = np.asarray(samples, dtype=float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns (never kept) become 0 below
        mu = np.nanmedian(samples, axis=0)
        spread = MAD_SCALE * np.nanmedian(np.abs(samples - mu[None]), axis=0)
    lo = np.full(mu.shape, -np.inf)
    hi = np.full(mu.shape, np.inf)
    for idx in np.ndindex(mu.shape):
        lo[idx], hi[idx] = median_interval(samples[(slice(None), *idx)], level)
    return EffectStatistics(np.where(np.isfinite(mu), mu, 0.0), np.where(np.isfinite(spread), spread, 0.0), lo, hi,
                            np.sum(np.isfinite(samples), axis=0))


def start_walks(cfg: Config, motors0, starts: int, walk: int, seed: int,
                spread: float | None = None) -> list[list[int]]:
    """The walks from ``motors0`` to start states 1..N−1 of a calibration (start 0: none).

    The same walks :func:`calibrate` takes on a plant that keeps its grasp on the way (same
    ``seed`` and ``spread``), so a calibration on a hand starts from the same references.
    """
    rng = _walk_rng(seed)
    incr = cfg.actions.increments
    m0 = np.asarray(motors0, dtype=float)
    return [[]] + [_walk(rng, m0, incr, cfg.motors, walk, spread) for _ in range(starts - 1)]


def _walk_rng(seed: int) -> np.random.Generator:
    """The walks' generator of a calibration seed (the first child of ``SeedSequence(seed)``)."""
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """An identified effect table and its statistics.

    Attributes
    ----------
    mu : ndarray, shape (A, D)
        Median pose change of each action, degrees.
    spread : ndarray, shape (A, D)
        Scaled median absolute deviation of the changes, degrees.
    kept : ndarray of int, shape (A,)
        Probes after which the grasp was kept.
    probes : ndarray of int, shape (A,)
        Probes attempted per action.
    samples : ndarray, shape (N, A, D)
        Every observed change (NaN where the grasp was lost).
    margin_effect : ndarray, shape (A,) or (A, K)
        Median change of the plant's grasp margin per action (NaN if the plant reports none).
    margin_start : ndarray, shape (N,)
        The margin at each start state (NaN if none).
    axes : tuple of str
    names : tuple of str
        Action names.
    starts : int
    seconds : float
        Wall time of the calibration.
    timeouts : ndarray of int, shape (A,)
        Probes whose settle timed out (plants that report ``settle_timeout``).
    ci_low, ci_high : ndarray, shape (A, D)
        The confidence interval of each entry's median (:data:`CONFIDENCE`, :func:`median_interval`).
    start_motors : ndarray, shape (N, M)
        The motor references of each start state (NaN rows if not recorded).
    margin_samples : ndarray, shape (N, A, K)
        Every observed margin change (NaN where not probed; where the grasp was
        lost, minus the margin before the probe: the margin fell to zero).
    """

    mu: np.ndarray
    spread: np.ndarray
    kept: np.ndarray
    probes: np.ndarray
    samples: np.ndarray
    margin_effect: np.ndarray
    margin_start: np.ndarray
    axes: tuple[str, ...]
    names: tuple[str, ...]
    starts: int
    seconds: float
    timeouts: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    ci_low: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    ci_high: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    start_motors: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    margin_samples: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 0)))

    @classmethod
    def from_samples(cls, samples, kept, probes, axes, names, starts: int, seconds: float,
                     **extra) -> "CalibrationResult":
        """A result from probe samples (N, A, D) with the shared statistics (:func:`effect_statistics`)."""
        st = effect_statistics(samples)
        A = st.mu.shape[0]
        extra.setdefault("margin_effect", np.full(A, np.nan))
        extra.setdefault("margin_start", np.full(starts, np.nan))
        extra.setdefault("timeouts", np.zeros(A, dtype=int))
        return cls(mu=st.mu, spread=st.spread, kept=np.asarray(kept), probes=np.asarray(probes),
                   samples=np.asarray(samples, dtype=float), axes=tuple(axes), names=tuple(names), starts=starts,
                   seconds=seconds, ci_low=st.ci_low, ci_high=st.ci_high, **extra)

    def wide(self, moving=None) -> list[tuple[int, int]]:
        """Entries (action, axis) whose confidence interval is wider than their value.

        ``moving``: a bool per action (default all); the null action's entries are 0 by
        construction and never warned about.
        """
        width = self.ci_high - self.ci_low
        out = []
        for a, d in zip(*np.nonzero(~(width <= np.abs(self.mu)))):
            if moving is None or moving[a]:
                out.append((int(a), int(d)))
        return out

    def warning(self, moving=None) -> str | None:
        """One line naming the entries whose interval is wider than their value (None: there are none)."""
        wide = self.wide(moving)
        if not wide:
            return None
        items = ", ".join(f"{self.names[a]} {self.axes[d]} {self.mu[a, d]:+.3f} [{self.ci_low[a, d]:+.3f}, "
                          f"{self.ci_high[a, d]:+.3f}]" for a, d in wide)
        return (f"warning: {len(wide)} entr{'y has' if len(wide) == 1 else 'ies have'} a {CONFIDENCE:.0%} confidence "
                f"interval wider than the value (probe more starts): {items}")

    def table(self) -> EffectTable:
        """The identified :class:`~postgrasp.problem.EffectTable`."""
        return EffectTable(self.mu, axes=self.axes)

    # The config builders live in postgrasp.calibration_config, the report in postgrasp.calibration_report.

    def to_config(self, cfg: Config, name: str | None = None) -> Config:
        """See :func:`postgrasp.calibration_config.to_config`."""
        return calibration_config.to_config(self, cfg, name)

    def margin_sensitivity(self, cfg: Config) -> np.ndarray:
        """See :func:`postgrasp.calibration_config.margin_sensitivity`."""
        return calibration_config.margin_sensitivity(self, cfg)

    def grasp_floor(self, cfg: Config, minimum: float, relative: float = 0.2) -> GraspFloor:
        """See :func:`postgrasp.calibration_config.grasp_floor`."""
        return calibration_config.grasp_floor(self, cfg, minimum, relative)

    def margin_model(self, cfg: Config, minimum, scale=0.25, key: str = "margin",
                     bandwidth: float | None = None) -> GraspFloor:
        """See :func:`postgrasp.calibration_config.margin_model`."""
        return calibration_config.margin_model(self, cfg, minimum, scale, key, bandwidth)

    def online_prior(self, cfg: Config) -> np.ndarray:
        """See :func:`postgrasp.calibration_config.online_prior`."""
        return calibration_config.online_prior(self, cfg)

    def as_dict(self) -> dict:
        """See :func:`postgrasp.calibration_report.as_dict`."""
        return calibration_report.as_dict(self)

    def markdown(self, reference: np.ndarray | None = None, reference_name: str = "Table 1") -> str:
        """See :func:`postgrasp.calibration_report.markdown`."""
        return calibration_report.markdown(self, reference, reference_name)


def _feasible(motors: np.ndarray, incr: np.ndarray, motor_range: MotorRange) -> np.ndarray:
    return motor_range.contains(motors[None, :] + incr)


def _walk(rng: np.random.Generator, motors0: np.ndarray, incr: np.ndarray, motor_range: MotorRange,
          length: int, spread: float | None = None) -> list[int]:
    """A walk of feasible non-zero actions that keeps every action feasible at its end.

    Without ``spread``: random actions.  With it: towards a goal drawn uniformly
    within ±``spread`` degrees of ``motors0`` on every motor an action moves, each
    step the feasible action that brings the references closest to it (the first
    drawn among equals), until none brings them closer; the start states then
    cover that box instead of a random walk's neighbourhood of the grasp.
    """
    step = float(np.max(np.abs(incr))) if incr.size else 0.0
    m = motors0.copy()
    moving = np.flatnonzero(np.any(incr != 0, axis=1))
    goal = None
    if spread is not None:
        used = np.any(incr != 0, axis=0)
        goal = motors0 + np.where(used, rng.uniform(-spread, spread, motors0.shape[0]), 0.0)
    seq: list[int] = []
    for _ in range(length):
        ok = [a for a in moving if motor_range.contains(m + incr[a], inset=step)]
        if not ok:
            break
        if goal is None:
            a = int(rng.choice(ok))
        else:
            order = rng.permutation(ok)
            dist = [float(np.square(m + incr[b] - goal).sum()) for b in order]
            i = int(np.argmin(dist))
            if dist[i] >= float(np.square(m - goal).sum()):
                break
            a = int(order[i])
        seq.append(a)
        m = m + incr[a]
    return seq


def calibrate(
    plant: Plant,
    cfg: Config,
    starts: int = 20,
    walk: int = 4,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
    margin_key: str = "margin",
    spread: float | None = None,
    margin_min=None,
) -> CalibrationResult:
    """Probe every action from ``starts`` start states and fit the table robustly.

    Parameters
    ----------
    plant : Plant
        Any plant; ``save_state``/``restore_state`` are used when present.
    cfg : Config
        The action set, motor range and pose axes (its effect table is not used).
    starts : int
        Number of start states N (>= 1).  Start 0 is the reset grasp itself.
    walk : int
        Length of the random walk to each further start state (>= 0).
    seed : int
        Seeds the walks and the plant's resets.
    progress : callable, optional
        ``progress(done, total)`` after each start.
    margin_key : str
        The ``Observation.info`` entry holding the grasp margin(s) whose
        per-action change is identified too (a number, or a vector of K).
    spread : float, optional
        Walk towards a random goal within ±``spread`` degrees of the grasp on
        each moving motor (``walk`` steps at most) instead of at random: start
        states spread over the workspace, as a state-dependent margin model
        needs (:func:`~postgrasp.calibration_config.margin_model`).
    margin_min : float or array_like, optional
        The minimums a margin model of this calibration will be given
        (``postgrasp calibrate --margin-min``): checked against the margins of
        the plant's first observation, before any probe, so that a wrong count
        fails at once (:func:`~postgrasp.calibration_config.check_margin_min`).

    Returns
    -------
    CalibrationResult

    Raises
    ------
    InputError
        A bad ``starts``, ``walk`` or ``spread``.
    ConfigError
        (``margin_min``) The plant reports no margin under ``margin_key``, or
        ``margin_min`` is neither one number nor one per margin quantity.
    """
    if isinstance(starts, bool) or not isinstance(starts, (int, np.integer)) or starts < 1:
        raise InputError("starts", starts, "must be an integer >= 1")
    if isinstance(walk, bool) or not isinstance(walk, (int, np.integer)) or walk < 0:
        raise InputError("walk", walk, "must be an integer >= 0")
    if spread is not None and (isinstance(spread, bool) or not isinstance(spread, (int, float, np.integer, np.floating))
                               or not (math.isfinite(spread) and spread > 0)):
        raise InputError("spread", spread, "must be a number > 0 (degrees), or None")
    t0 = time.perf_counter()
    incr = cfg.actions.increments
    A, D = cfg.actions.n_actions, cfg.n_axes
    walk_rng, plant_seeds = _walk_rng(seed), np.random.SeedSequence(seed).spawn(2)[1]
    samples = np.full((starts, A, D), np.nan)
    dmargin: list[list] = [[None] * A for _ in range(starts)]
    lost: list[list] = [[None] * A for _ in range(starts)]  # the margin before a probe that lost the grasp
    mstart = np.full(starts, np.nan)
    smotors = np.full((starts, cfg.actions.n_motors), np.nan)
    kept = np.zeros(A, dtype=int)
    probes = np.zeros(A, dtype=int)
    timeouts = np.zeros(A, dtype=int)
    snap = isinstance(plant, StatefulPlant)
    plant_seed = int(plant_seeds.generate_state(1)[0])
    obs0 = plant.reset(seed=plant_seed)
    if margin_min is not None:
        info = obs0.info if isinstance(obs0.info, dict) else {}
        calibration_config.check_margin_min(
            margin_min, np.atleast_1d(np.asarray(info[margin_key])).size if margin_key in info else None)
    motors0 = np.asarray(obs0.motors, dtype=float)
    # A plant that can run the walks' physics on threads and replay them (the MuJoCo hand) walks two
    # start states at a time; the replay draws the noise in the one-by-one order: the same bits.
    walks = _walks_ahead(plant, walk_rng, motors0, incr, cfg.motors, walk, spread) \
        if (snap and hasattr(plant, "walk_physics")) else None
    n = 0
    attempts = 0
    while n < starts:
        attempts += 1
        if attempts > 4 * starts + 10:
            raise PlantError(f"calibration could not reach {starts} start states (the grasp was lost on the way)")
        ahead = None
        if n == 0:
            seq = []
        elif walks is None:
            seq = _walk(walk_rng, motors0, incr, cfg.motors, walk, spread)
        else:
            seq, ahead = next(walks)

        def goto() -> object:
            o = plant.reset()
            for a in seq:
                o = plant.apply(a)
            return o

        try:
            if ahead is None:
                start_obs = goto()
                state = plant.save_state() if snap else None
            else:
                start_obs, state = plant.replay(ahead)
        except PlantError:
            continue
        m_before = start_obs.info.get(margin_key, np.nan) if isinstance(start_obs.info, dict) else np.nan
        mstart[n] = np.atleast_1d(np.asarray(m_before, dtype=float))[0]
        smotors[n] = np.asarray(start_obs.motors, dtype=float)
        feas = _feasible(np.asarray(start_obs.motors, dtype=float), incr, cfg.motors)
        # A plant that probes many actions from one state at once (the MuJoCo hand: its physics on
        # threads) gives what restoring and applying one by one gives, to the bit.
        batch = iter(plant.probe(state, np.flatnonzero(feas))) if (snap and hasattr(plant, "probe")) else None
        for a in range(A):
            if not feas[a]:
                continue
            if snap:
                if batch is None:
                    plant.restore_state(state)
                before = start_obs
            else:
                try:
                    before = goto()
                except PlantError:
                    continue
            probes[a] += 1
            try:
                after = plant.apply(a) if batch is None else next(batch)
                if isinstance(after, PlantError):
                    raise after
            except PlantError:
                if isinstance(before.info, dict) and margin_key in before.info:
                    lost[n][a] = np.atleast_1d(np.asarray(before.info[margin_key], dtype=float))
                continue
            kept[a] += 1
            samples[n, a] = np.asarray(after.pose, dtype=float) - np.asarray(before.pose, dtype=float)
            info = after.info if isinstance(after.info, dict) else {}
            if margin_key in info and margin_key in before.info:
                dmargin[n][a] = np.atleast_1d(np.asarray(info[margin_key], dtype=float)) - np.atleast_1d(
                    np.asarray(before.info[margin_key], dtype=float))
            if info.get("settle_timeout"):
                timeouts[a] += 1
        n += 1
        if progress is not None:
            progress(n, starts)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN margin columns
        K = next((len(v) for row in dmargin for v in row if v is not None), 1)
        dm = np.full((starts, A, K), np.nan)
        for i, row in enumerate(dmargin):
            for a, v in enumerate(row):
                if v is not None:
                    dm[i, a] = v
        meff = np.nanmedian(dm, axis=0)  # (A, K)
        meff = meff[:, 0] if K == 1 else meff
    for i, row in enumerate(lost):
        for a, v in enumerate(row):
            if v is not None and v.shape == (K,):
                dm[i, a] = -v
    return CalibrationResult.from_samples(samples, kept, probes, cfg.effects.axes, cfg.actions.names, starts,
                                          time.perf_counter() - t0, margin_effect=meff, margin_start=mstart,
                                          timeouts=timeouts, start_motors=smotors, margin_samples=dm)


def _walks_ahead(plant, rng, motors0, incr, motor_range, length, spread, batch: int = 2):
    """The walks of start states 1, 2, ... (drawn in the one-by-one order) with their physics, ``batch`` at a time."""
    while True:
        seqs = [_walk(rng, motors0, incr, motor_range, length, spread) for _ in range(batch)]
        yield from zip(seqs, plant.walk_physics(seqs, threads=batch))


def calibrate_config(
    cfg: Config,
    starts: int = 20,
    walk: int = 4,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
    margin_key: str = "margin",
    spread: float | None = None,
    margin_min=None,
) -> tuple[CalibrationResult, Config]:
    """Calibrate ``cfg``'s own plant (``make_plant(cfg, seed)``) and return the result and ``cfg`` with the
    identified table: what ``postgrasp calibrate`` does, and ``postgrasp reproduce --calibrate``."""
    from .plants import make_plant

    res = calibrate(make_plant(cfg, seed=seed), cfg, starts=starts, walk=walk, seed=seed, progress=progress,
                    margin_key=margin_key, spread=spread, margin_min=margin_min)
    return res, res.to_config(cfg)
