"""Identifying the effect table on a hand: probes through the runtime's loop, logged and resumable.

The probe plan (:class:`ProbePlan`) is the offline calibration's (:func:`postgrasp.calibration.calibrate`):
from the grasp (the references the hand holds when the calibration first starts), random walks to N
start states inside the motor range (the same walks for the same seed), and every action probed once
from each start.  :class:`ProbePolicy` carries it out as a scripted policy of the one closed loop on
:class:`~postgrasp.hardware.runtime.Runtime`, so every motion goes through the runtime's clamping,
watchdogs, servo-error checks, signals and torque policy:

- to reach start i: back to the grasp, then walk i;
- probe a: execute a, observe; restore the start's references (the opposite action when the set has
  one, else a clamped move), observe again: the probe's change is ``after − before``, its hysteresis
  ``restored − before``;
- then, with ``probe_start="walk"`` (the default), the start is established again (back to the grasp,
  walk i) before the next probe, so that every probe starts from the start state its walk reaches with
  the walk as its history, as :func:`~postgrasp.calibration.calibrate` probes a simulator from its
  snapshot; with ``probe_start="restore"`` the next probe starts from the restored references (a third
  of the moves, but on a hand with friction hysteresis every probe after the first follows a probe and
  its reversal: the MuJoCo hand's thumb–index rotation entries then come out 0.3–0.6° off, a bias
  that more starts do not remove, docs/hardware.md); a restored pose farther than ``restore_tol`` from
  the pose before (on any axis) is counted, and establishes the start again in either mode;
- at the end, back to the grasp: the hand ends at the references it started from.  The object's pose
  there is measured against the pose at the start (:attr:`ProbePolicy.drift`): on a hand whose grasp is
  repeatable it comes back within the hysteresis; on a plant whose pose is the sum of its motions (the
  table twin, whose true opposite actions are not exact opposites) it does not, and the caller says so
  (grasp the object again before ``run``; on the twin, restart it).

A probe is rejected, counted and logged with its reason when a pose reading was rejected while it
ran (``pose_jump``, ``pose_marker_missing``, ... : the pose jumped or was lost), or the motion did
not settle or a command was clamped or lost (``settle_timeout``, ``clamped``, ``goal_lost``).  Every probe
is a ``/postgrasp/probe`` message of the MCAP log, flushed at once; :func:`logged_probes` reads them
back, so a rerun skips what the log holds.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ..calibration import CalibrationResult, start_walks
from ..errors import InputError
from ..loop import Stop

__all__ = ["ProbePlan", "ProbePolicy", "ProbeRecord", "HandCalibration", "check_log", "logged_probes", "log_home",
           "REJECT_FAULTS", "PROBE_STARTS"]

_AGAIN = "another log, or fresh=True to replace it"
#: Faults during a probe that reject it (besides every ``pose_*`` rejection).
REJECT_FAULTS = ("settle_timeout", "clamped", "goal_lost")
#: How each probe after a start's first reaches the start: its walk again, or the previous probe's reversal.
PROBE_STARTS = ("walk", "restore")


class ProbePlan:
    """Start states and probes of a calibration on a hand (see the module docstring).

    Parameters
    ----------
    cfg : Config
        The action set and motor range.
    home : array_like, shape (M,)
        The grasp's references, degrees.
    starts, walk, seed : int
        As for :func:`postgrasp.calibration.calibrate`.
    """

    def __init__(self, cfg, home, starts: int, walk: int, seed: int, probe_start: str = "walk"):
        if probe_start not in PROBE_STARTS:
            raise InputError("probe_start", probe_start, f"must be one of {', '.join(PROBE_STARTS)}")
        self.cfg = cfg
        self.probe_start = probe_start
        self.home = np.asarray(home, dtype=float)
        self.starts, self.walk, self.seed = int(starts), int(walk), int(seed)
        incr = cfg.actions.increments
        self.walks = start_walks(cfg, self.home, starts, walk, seed)
        self.refs = [self.home + incr[w].sum(axis=0) if w else self.home.copy() for w in self.walks]
        self.actions = [[int(a) for a in np.flatnonzero(cfg.motors.contains(r[None, :] + incr))]
                        for r in self.refs]

    @property
    def probes(self) -> list[tuple[int, int]]:
        """Every (start, action) of the plan, in order."""
        return [(i, a) for i, acts in enumerate(self.actions) for a in acts]

    def describe(self, done=frozenset()) -> str:
        """The plan as text (``--dry-run``): the grasp, each start's walk and references, its probes."""
        names = self.cfg.actions.names
        todo = [p for p in self.probes if p not in done]
        how = ("each probe from its start walked to again" if self.probe_start == "walk"
               else "each probe from the previous one's restored references")
        lines = [f"# probe plan: {self.starts} start states (walks of {self.walk}, seed {self.seed}) from the grasp "
                 f"{_fmt(self.home)}°; {len(self.probes)} probes, {len(self.probes) - len(todo)} in the log, "
                 f"{len(todo)} to do; {how}"]
        for i, (w, r, acts) in enumerate(zip(self.walks, self.refs, self.actions)):
            left = [names[a] for a in acts if (i, a) not in done]
            walk = " ".join(names[a] for a in w) or "(the grasp)"
            lines.append(f"start {i:3d}: walk {walk:<20} refs {_fmt(r)}  probe {' '.join(left) or '(done)'}")
        return "\n".join(lines) + "\n"

    def signature(self) -> dict:
        """What identifies the plan in the log (a rerun must match it to resume)."""
        return {"starts": self.starts, "walk": self.walk, "seed": self.seed, "probe_start": self.probe_start,
                "home": [float(v) for v in self.home]}


@dataclass
class ProbeRecord:
    """One probe: action ``action`` from start ``start``, observed at step ``k`` (before), then after and
    restored; ``reason`` why it was rejected (None: kept); ``missed``: the restored pose was farther than
    the restore tolerance from the pose before (the start was established again)."""

    start: int
    action: int
    k: int
    before: np.ndarray
    after: np.ndarray
    restored: np.ndarray
    reason: str | None = None
    detail: str = ""
    missed: bool = False

    @property
    def kept(self) -> bool:
        return self.reason is None

    def as_message(self) -> dict:
        from ..io.mcap.schema import num_list

        return {"start": self.start, "action": self.action, "k": self.k, "before": num_list(self.before),
                "after": num_list(self.after), "restored": num_list(self.restored),
                "change": num_list(self.after - self.before), "hysteresis": num_list(self.restored - self.before),
                "kept": self.kept, "reason": self.reason, "detail": self.detail, "restore_missed": self.missed}

    @classmethod
    def from_message(cls, m: dict) -> "ProbeRecord":
        def arr(v):
            return np.array([np.nan if x is None else x for x in v], dtype=float)

        return cls(int(m["start"]), int(m["action"]), int(m["k"]), arr(m["before"]), arr(m["after"]),
                   arr(m["restored"]), m.get("reason"), m.get("detail", ""), bool(m.get("restore_missed")))


def check_log(log, cfg, starts: int, walk: int, seed: int, probe_start: str = "walk") -> None:
    """Refuse to resume from a log of anything but the same calibration (same plan, same planner config).

    Raises
    ------
    InputError
        The log is not a hand calibration, or one with another plan or planner config.
    """
    from ..io.config import config_to_dict
    from ..io.mcap.schema import plain

    meta = log.meta
    if meta.get("source") != "hand calibrate":
        raise InputError("log", log.path, f"is a log of {meta.get('source')!r}, not of hand calibrate "
                         f"({_AGAIN})")
    mine = {"starts": starts, "walk": walk, "seed": seed, "probe_start": probe_start}
    theirs = dict(meta.get("calibration") or {})
    theirs.setdefault("probe_start", "restore")  # logs from before the option probed that way
    for key in ("starts", "walk", "seed", "probe_start"):
        if theirs.get(key) != mine[key]:
            raise InputError("log", log.path, f"holds a calibration with {key} = {theirs.get(key)!r}, not "
                             f"{mine[key]!r} (the same settings resume; {_AGAIN})")
    if meta.get("config") != plain(config_to_dict(cfg)):
        raise InputError("log", log.path, f"holds a calibration of another planner config ({_AGAIN})")


def logged_probes(log, plan: ProbePlan) -> list[ProbeRecord]:
    """The probes of the plan that a log of the same calibration holds (:func:`check_log` first)."""
    out = {}
    for m in log.probes:
        r = ProbeRecord.from_message(m)
        out[(r.start, r.action)] = r
    return [out[p] for p in plan.probes if p in out]


def log_home(log) -> np.ndarray | None:
    """The grasp references of a logged calibration (None if it has none)."""
    home = (log.meta.get("calibration") or {}).get("home")
    return None if home is None else np.array(home, dtype=float)


class ProbePolicy:
    """The scripted probing policy (see the module docstring).

    Parameters
    ----------
    cfg : Config
    starts, walk, seed : int
        The plan (:class:`ProbePlan`).
    home : array_like, optional
        The grasp's references (a resumed calibration's); default: the references held at the
        first decision.
    begin : callable, optional
        ``begin(policy) -> probes already done`` at the first decision, once :attr:`plan` is known
        (open the log there: set :attr:`logger`); those probes are not probed again.
    restore_tol : float
        Largest ``|restored − before|`` (degrees, any axis) before the start is established again.
    probe_start : str
        ``"walk"`` (every probe from its start walked to again) or ``"restore"`` (from the previous
        probe's restored references); see the module docstring.
    faults : list
        The runtime's fault list ``(k, kind, message)`` (read to reject probes).
    on_probe : callable, optional
        Called with each new :class:`ProbeRecord`.

    Attributes
    ----------
    logger : EpisodeLogger or None
        Each probe is written to ``/postgrasp/probe`` and flushed.
    complete : bool
        The whole plan was carried out.
    start_pose, end_pose : ndarray or None
        The object's pose at the grasp when the calibration first started (a resumed one's from its
        log; None if unknown) and back at the grasp at the end (None before).
    moves : ndarray, shape (A + 1, M)
        The runtime's ``moves``: the action set's increments, and a last row rewritten for each
        move toward given references that no action makes.
    """

    margin_key = None

    def __init__(self, cfg, starts: int, walk: int, seed: int, home=None, begin=None, restore_tol: float = 1.0,
                 faults=None, on_probe=None, probe_start: str = "walk"):
        if probe_start not in PROBE_STARTS:
            raise InputError("probe_start", probe_start, f"must be one of {', '.join(PROBE_STARTS)}")
        self.cfg = cfg
        self.probe_start = probe_start
        self.starts, self.walk, self.seed = starts, walk, seed
        self.home = None if home is None else np.asarray(home, dtype=float)
        self.begin = begin
        self.plan: ProbePlan | None = None
        self.complete = False
        self.incr = cfg.actions.increments
        self.A = self.incr.shape[0]
        self.moves = np.vstack([self.incr, np.zeros((1, self.incr.shape[1]))])
        self.max_step = np.max(np.abs(self.incr), axis=0)
        self.motors = cfg.motors
        self.tol = 0.25 * cfg.actions.step
        self.restore_tol = float(restore_tol)
        self.records: list[ProbeRecord] = []
        self.done: set[tuple[int, int]] = set()
        self.new: list[ProbeRecord] = []
        self.logger = None
        self.faults = faults if faults is not None else []
        self.on_probe = on_probe
        self._script = None
        self._last: tuple[int, int] = (-1, -1)  # (k, move) of the last decision
        self.start_pose: np.ndarray | None = None
        self.end_pose: np.ndarray | None = None

    def _start(self, step) -> None:
        """At the first decision: the plan from the grasp (``home``, else the references held now)."""
        home = step.refs.copy() if self.home is None else self.home
        self.plan = ProbePlan(self.cfg, home, self.starts, self.walk, self.seed, self.probe_start)
        done = self.begin(self) if self.begin is not None else ()
        self.records = list(done)
        self.start_pose = self._grasp_pose(step, home)
        self.done = {(r.start, r.action) for r in self.records}
        self._script = self._run()
        next(self._script)  # to the first observation

    # ------------------------------------------------------------------ the Policy protocol

    def decide(self, tracks):
        step = tracks[0].steps[-1]
        if self._script is None:
            self._start(step)
        if step.k == self._last[0]:  # the runtime refused the last decision (a deadline miss): again
            return [(self._last[1], None)]
        try:
            move = self._script.send(step)
            self._last = (step.k, move)
        except StopIteration:
            self.complete = True
            self.end_pose = step.pose.copy()
            n = len(self.records)
            kept = sum(r.kept for r in self.records)
            start = "unknown" if self.start_pose is None else _fmt(self.start_pose) + "°"
            raise Stop("max_steps", f"probe plan complete: {n} probes ({kept} kept), back at the grasp references; "
                       f"the object at {_fmt(self.end_pose)}°, {start} at the start") from None
        return [(move, None)]

    def _grasp_pose(self, step, home) -> np.ndarray | None:
        """The object's pose at the grasp when the calibration first started: a resumed one's first probe's
        (start 0 is the grasp, its first probe the first motion), else the pose now if the hand is at the
        grasp, else None."""
        first = self.records[0] if self.records else None
        if first is not None and (first.start, first.action) == self.plan.probes[0]:
            return first.before.copy()
        if np.max(np.abs(step.refs - home)) < self.tol:
            return step.pose.copy()
        return None

    @property
    def drift(self) -> float:
        """Largest ``|end − start|`` pose over the axes (degrees) once :attr:`complete`, else (or unknown) NaN."""
        if self.start_pose is None or self.end_pose is None:
            return float("nan")
        return float(np.max(np.abs(self.end_pose - self.start_pose)))

    def use_effects(self, mu) -> None:
        """Probing does not plan: nothing to update."""

    # ------------------------------------------------------------------ the script

    def _run(self):
        """A generator: receives each observed step, yields the next move (an index into :attr:`moves`)."""
        obs = yield None
        plan = self.plan
        assert plan is not None
        for i, acts in enumerate(plan.actions):
            todo = [a for a in acts if (i, a) not in self.done]
            if not todo:
                continue
            obs = yield from self._goto(obs, plan.home)
            for a in plan.walks[i]:
                obs = yield a
            start = obs.refs.copy()
            for n, a in enumerate(todo):
                before = obs
                obs = yield a
                after = obs
                obs = yield from self._goto(obs, start)
                rec = self._record(i, a, before, after, obs)
                again = rec.missed or self.probe_start == "walk"  # the walk again (or the start did not come back)
                if again and n + 1 < len(todo):
                    obs = yield from self._goto(obs, plan.home)
                    for w in plan.walks[i]:
                        obs = yield w
        yield from self._goto(obs, plan.home)

    def _goto(self, obs, goal):
        """Moves from ``obs.refs`` to ``goal``: an action that makes the change, else the action that
        comes closest (inside the motor range), else a clamped straight move."""
        for _ in range(10_000):
            delta = goal - obs.refs
            if np.max(np.abs(delta)) < self.tol:
                return obs
            obs = yield self._toward(obs.refs, goal)
        raise Stop("error", f"cannot bring the references {_fmt(obs.refs)} to {_fmt(goal)}")

    def _toward(self, refs, goal) -> int:
        delta = goal - refs
        moving = np.any(self.incr != 0, axis=1)
        exact = np.flatnonzero(moving & (np.max(np.abs(self.incr - delta), axis=1) < self.tol))
        if exact.size:
            return int(exact[0])
        nxt = refs[None, :] + self.incr
        inside = self.motors.contains(nxt) & moving
        dist = np.linalg.norm(goal[None, :] - nxt, axis=1)
        dist[~inside] = np.inf
        a = int(np.argmin(dist))
        if dist[a] < np.linalg.norm(delta) - self.tol:
            return a
        self.moves[self.A] = np.clip(delta, -self.max_step, self.max_step)
        return self.A

    def _record(self, i: int, a: int, before, after, restored) -> "ProbeRecord":
        rec = ProbeRecord(i, a, before.k, before.pose.copy(), after.pose.copy(), restored.pose.copy())
        bad = [(kind, msg) for k, kind, msg in self.faults
               if before.k <= k < restored.k and (kind.startswith("pose_") or kind in REJECT_FAULTS)]
        if bad:
            rec.reason, rec.detail = bad[0][0], bad[0][1]
        rec.missed = float(np.max(np.abs(rec.restored - rec.before))) > self.restore_tol
        self.records.append(rec)
        self.new.append(rec)
        self.done.add((i, a))
        if self.logger is not None:
            self.logger.write("/postgrasp/probe", rec.as_message())
            self.logger.flush()
        if self.on_probe is not None:
            self.on_probe(rec)
        return rec


class HandCalibration:
    """The identification from a hand's probes: the shared statistics plus what only a hand has.

    Attributes
    ----------
    result : CalibrationResult
        Table, spread, confidence interval, kept/attempted (:meth:`CalibrationResult.from_samples`).
    rejected : dict of str to int
        Rejected probes per reason.
    hysteresis : ndarray, shape (A, D)
        Median ``|restored − before|`` per action and axis (kept probes), degrees.
    hysteresis_max : float
    """

    def __init__(self, plan: ProbePlan, records, seconds: float = 0.0):
        cfg = plan.cfg
        A, D = cfg.actions.n_actions, cfg.n_axes
        samples = np.full((plan.starts, A, D), np.nan)
        hyst = np.full((plan.starts, A, D), np.nan)
        kept = np.zeros(A, dtype=int)
        probes = np.zeros(A, dtype=int)
        self.rejected: dict[str, int] = {}
        self.missed = sum(r.missed for r in records)
        for r in records:
            probes[r.action] += 1
            if r.kept:
                kept[r.action] += 1
                samples[r.start, r.action] = r.after - r.before
                hyst[r.start, r.action] = np.abs(r.restored - r.before)
            else:
                self.rejected[r.reason] = self.rejected.get(r.reason, 0) + 1
        self.result = CalibrationResult.from_samples(samples, kept, probes, cfg.effects.axes, cfg.actions.names,
                                                     plan.starts, seconds)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # actions without a kept probe
            med = np.nanmedian(hyst, axis=0)
        self.hysteresis = np.where(np.isnan(med), 0.0, med)
        self.hysteresis_max = float(np.nanmax(hyst)) if np.any(np.isfinite(hyst)) else 0.0

    def summary(self) -> str:
        """Kept and rejected probes, and the hysteresis, in two lines."""
        res = self.result
        rej = ", ".join(f"{k} x{v}" for k, v in sorted(self.rejected.items())) or "none"
        worst = np.unravel_index(int(np.argmax(self.hysteresis)), self.hysteresis.shape)
        return (f"# probes kept {int(res.kept.sum())}/{int(res.probes.sum())}; rejected: {rej}; restored beyond the "
                f"tolerance (start established again): {self.missed}\n"
                f"# hysteresis |restored − before|: median over probes and axes {float(np.median(self.hysteresis)):.3f}°, "
                f"largest median {res.names[worst[0]]} {res.axes[worst[1]]} {self.hysteresis[worst]:.3f}°, "
                f"max {self.hysteresis_max:.3f}°\n")


def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:g}" for x in np.round(np.asarray(v, dtype=float), 3)) + "]"

