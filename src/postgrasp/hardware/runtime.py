"""The real-time loop on a hand: the hardware side of the one closed loop, with its safety rules.

One :class:`Runtime` drives any :class:`~.motors.MotorBackend` and any
:class:`~.pose.PoseSource`: Dynamixel servos and a UDP tracker, or the
simulated plant behind both.  The stepper is :class:`postgrasp.loop.Loop`
(observe, stop rules, decide, act, record, as in simulation); the runtime is
its plant side and keeps only what is hardware: the bus and the pose stream
under their watchdogs (:class:`~.link.Link`), timing, the decision deadline,
clamping, signals and the torque policy.  It runs as :meth:`Runtime.start`,
:meth:`Runtime.step` until it returns False, :meth:`Runtime.shutdown`
(:meth:`Runtime.run` does all three).

Each step k:

1. observe: the latest valid pose received after the previous motion settled,
   and a servo status (positions, goals, currents, hardware errors);
2. stop with success when ``‖s_d − s_k‖ < threshold``, with ``max_steps`` when
   k reaches the step limit (the shared :class:`~postgrasp.loop.StopRules`);
3. plan from (s_k, m_k) (or take the policy's action: a scripted probe) with
   the decision deadline: a search stopped by it returns its best sequence,
   executed and logged with its gap (``deadline_hit``); a miss (no feasible
   sequence in time, or any plan later than the deadline + :data:`DEADLINE_TOLERANCE_MS`)
   is not executed (``max_deadline_misses`` in a row stop the loop);
4. command m_{k+1} = m_k + δσ_a, clamped to one action's increment per motor
   and to the motor range (the backend clamps the ticks again to each servo's
   range, and the servos hold the same range as position limits);
5. wait until every servo is within ``settle_tolerance_deg`` of its goal (or
   ``settle_timeout_ms``), or until the next step's scheduled start (``wait =
   "period"``: step k starts at t_0 + k·``period_ms``, absolute deadlines; a step
   that ends late is a ``period_overrun`` and the schedule re-bases on its end,
   :class:`~.link.PeriodSchedule`); goals missing on a servo (a lost sync write)
   are sent again.

Stops, each with a reason and a one-line message (:data:`STOP_REASONS`):
success, max_steps, watchdog_pose / watchdog_servo (no valid pose / no
servo status for ``watchdog_ms``), servo_error (a hardware error bit),
comm_error (the bus failed at start), start_out_of_range, deadline,
infeasible, interrupted (SIGINT), terminated (SIGTERM), hangup (SIGHUP),
quit (SIGQUIT), log_error (the log could not be written), error (a back-end
refused a request).  On every stop the
goals stay at the last safe references (the last commanded ones) and torque is
left as ``safety.torque_on_exit`` says (untouched in a dry run and when it
was never enabled); a torque-off write no servo acknowledged (the bus is gone)
leaves the torque state unknown (``torque_on`` None, said in the message).

Before anything is written or sent, :meth:`Runtime.claim` takes what the run
needs for itself: the serial port's lock and the pose socket; either refusal
is a :class:`~postgrasp.errors.PostgraspError` (``postgrasp run`` exits 2
with nothing written).

One file over 400 lines because it is one job: the loop's hardware plant side
and its lifecycle (start, step, shutdown, the torque policy on every exit);
the bus and pose-stream waits are :mod:`.link`.
"""

from __future__ import annotations

import signal
import threading
import time
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field, replace
from typing import Protocol, runtime_checkable

import numpy as np

from ..episode import Episode
from ..errors import ConfigError, InputError, PostgraspError
from ..io.mcap.writer import LogWriteError
from ..loop import STATUS_KEY, STOP_REASONS, EffectLearner, Loop, PlannerPolicy, Step, Stop, StopRules
from ..planner import Planner
from ..plants.base import Observation
from . import MotorCommError
from .config import HandConfig
from .link import Link, PeriodSchedule, make_io

__all__ = ["DEADLINE_TOLERANCE_MS", "EXIT_CODES", "STOP_REASONS", "STOP_SIGNALS", "RunResult", "Runtime",
           "StepRecord", "file_size_errors", "make_io"]

#: The signals that end a run cleanly (stop record, torque policy), and their stop reasons.
STOP_SIGNALS = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated", signal.SIGHUP: "hangup",
                signal.SIGQUIT: "quit"}
#: Exit code of ``postgrasp run`` per stop reason (2 is reserved for bad input): 128 + the signal's number
#: for a signal, :data:`SAFETY_EXIT` for every other stop.
EXIT_CODES = {"success": 0, "max_steps": 1, **{r: 128 + int(sig) for sig, r in STOP_SIGNALS.items()}}
#: Exit code of ``postgrasp run`` for a safety stop (every stop but success, max_steps and a signal).
SAFETY_EXIT = 3

#: A plan is executed only when it came within the decision deadline plus this (ms): the time to return
#: the answer through the policy.  Later plans are not executed (``deadline_miss``), whatever the search.
DEADLINE_TOLERANCE_MS = 1.0


@runtime_checkable
class ExclusiveBus(Protocol):
    """A motor backend whose bus one process at a time may use (:class:`~.dynamixel.DynamixelBackend`)."""

    def claim(self) -> None:
        """Lock the bus for this process, before any byte is sent; a PostgraspError when another holds it."""
        ...


@contextmanager
def file_size_errors():
    """Ignore SIGXFSZ meanwhile (main thread only): a write past ``RLIMIT_FSIZE`` then fails with EFBIG,
    which the log reports, instead of killing the process with the torque left as it was."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGXFSZ, old)

#: What happened at decision step k (also what goes to the log): the loop's
#: :class:`~postgrasp.loop.Step` (``refs`` is m_k, ``command`` m_{k+1},
#: ``timings`` in ms as :data:`~postgrasp.loop.TIMING_KEYS`).
StepRecord = Step


@dataclass
class RunResult:
    """The outcome of :meth:`Runtime.run`.

    Attributes
    ----------
    reason : str
        One of :data:`STOP_REASONS`.
    message : str
        Why, in one line, with the numbers.
    records : list of Step
    held : ndarray or None
        The references the servos were left holding.
    episode : Episode
        The executed part as an :class:`~postgrasp.episode.Episode`.
    torque_on : bool or None
        Torque state left on exit (None: untouched, or unknown: a torque-off write no servo
        acknowledged, said in ``message``).
    """

    reason: str
    message: str
    records: list[Step]
    held: np.ndarray | None
    episode: Episode
    torque_on: bool | None
    faults: list[tuple[int, str, str]] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return self.reason == "success"

    @property
    def deadline_hits(self) -> int:
        """Plans the search stopped at the decision deadline (executed, with their gap)."""
        return sum(1 for _, kind, _ in self.faults if kind == "deadline_hit")

    @property
    def deadline_misses(self) -> int:
        """Decisions not executed: no feasible sequence in time, or a plan later than the deadline (+ tolerance)."""
        return sum(1 for _, kind, _ in self.faults if kind == "deadline_miss")

    @property
    def period_overruns(self) -> int:
        """Steps (``wait = "period"``) that ended past their scheduled end: the schedule re-based after each."""
        return sum(1 for _, kind, _ in self.faults if kind == "period_overrun")

    @property
    def steps(self) -> int:
        return int(self.episode.steps)

    @property
    def exit_code(self) -> int:
        return EXIT_CODES.get(self.reason, SAFETY_EXIT)


class Runtime:
    """The safe real-time loop: the hardware side of :class:`postgrasp.loop.Loop`.

    The runtime keeps what is hardware (the bus, the pose stream, timing, the
    decision deadline, watchdogs, clamping, signals and the torque policy) and
    is the loop's :class:`~postgrasp.loop.Actuator`; observing, the stop
    rules, deciding and recording are the shared stepper's.  Use :meth:`run`,
    or :meth:`start`, :meth:`step` until it returns False, then :meth:`shutdown`.

    Parameters
    ----------
    hand : HandConfig
    backend : MotorBackend
    source : PoseSource
    target : array_like, optional
        s_d; default ``hand.runtime.target``, then the planner config's ``task.target``.
    logger : EpisodeLogger, optional
        Receives every observation, decision and fault, flushed per step
        (:class:`postgrasp.io.mcap.EpisodeLogger`).
    dry_run : bool
        Never enable torque nor write a goal: from the live pose and references, plan and
        predict each next pose with the effect table, and log the predicted episode.
    signals : bool
        While running (main thread only), end the run cleanly on SIGINT, SIGTERM, SIGHUP and SIGQUIT
        (:data:`STOP_SIGNALS`; a SIGHUP ignored at the start, as under ``nohup``, stays ignored), and
        ignore SIGXFSZ (:func:`file_size_errors`).
    planner : Planner, optional
        Default ``Planner(hand.planner)``.
    on_step : callable, optional
        Called with each :class:`~postgrasp.loop.Step` once it is complete (after logging).
    policy : Policy, optional
        What decides (default: the planner, :class:`~postgrasp.loop.PlannerPolicy`); a
        :class:`~postgrasp.loop.ScriptedPolicy` executes chosen actions (probing)
        through the same clamping, deadline and watchdogs.
    learner : Learner, optional
        Sees every executed step and its outcome (online adaptation).  Default:
        the planner config's ``[online] method`` (the hand config's
        ``[planner] online``), its model state logged per step on
        ``/postgrasp/model``; :attr:`model` is the learner's model.
    rules : StopRules, optional
        Default: the task's threshold and ``runtime.max_steps``, infeasible plans stop
        the run; ``StopRules(None, n, infeasible=True)`` for a probing run without a
        success rule.
    moves : ndarray, shape (K, M), optional
        The increments a scripted policy's action indices stand for (default: the action
        set's); read at every step, so a policy may rewrite a row (a move toward given
        references).  Each command is still clamped to one action's increment per motor
        and to the motor range.
    """

    def __init__(self, hand: HandConfig, backend, source, target=None, logger=None, dry_run: bool = False,
                 signals: bool = True, planner: Planner | None = None, on_step=None, policy=None, learner=None,
                 rules: StopRules | None = None, moves=None):
        from ..problem import check_pose

        self.hand = hand
        self.cfg = hand.planner
        self.backend = backend
        self.source = source
        self.logger = logger
        self.dry_run = dry_run
        self.signals = signals
        self.on_step = on_step
        self.planner = planner or Planner(self.cfg)
        if target is None:
            target = hand.runtime.target if hand.runtime.target is not None else self.cfg.task.target
        if target is None:
            raise ConfigError("runtime.target", None, "is required (or the target argument, or task.target in the planner config)")
        self.target = check_pose("target", target, self.cfg.n_axes)
        self.threshold = self.cfg.task.threshold
        self.max_steps = hand.runtime.max_steps if hand.runtime.max_steps is not None else self.cfg.task.max_steps
        incr = self.cfg.actions.increments
        self.incr = incr if moves is None else moves
        self.max_step = np.max(np.abs(incr), axis=0)  # one action's increment, per motor
        self.lo, self.hi = self.cfg.motors.lower, self.cfg.motors.upper
        self._stop_request: tuple[str, str] | None = None
        self.faults: list[tuple[int, str, str]] = []
        self.link = Link(hand, backend, source, self._fault, self._check_stop)
        self.model = None
        if learner is None and policy is None:
            from ..adapt import make_learner

            self.model = make_learner(self.cfg)
            if self.model is not None:
                self.model.reset()
                learner = EffectLearner(self.model, on_learn=self._log_model)
        self.loop = Loop(PlannerPolicy(self.planner, margins=False, deadline_ms=hand.safety.decision_deadline_ms)
                         if policy is None else policy, self,
                         rules or StopRules(self.threshold, self.max_steps, infeasible=True), learner=learner)
        self.refs: np.ndarray | None = None  # the last safe references (what the servos hold); never changed in place
        self._early: tuple[str, str] | None = None  # a stop before the first observation
        self._opened = self._enabled = self._released = self._claimed = False
        self._log_failure: str | None = None  # why the log could not be written (then nothing more is)
        self._torque_note = ""
        self._misses = 0
        self._acc: dict[str, float] = {}
        self._t_step = time.perf_counter()
        self.held: np.ndarray | None = None
        self.torque_on: bool | None = None

    def _log_model(self, step: Step, model) -> None:
        self._log(lambda lg: lg.model(step.k, model.state()))

    def _log(self, write) -> None:
        """``write(logger)``; a write that fails (disk full, file-size limit) asks the run to stop with
        ``log_error``, and nothing more is written."""
        if self.logger is None or self._log_failure is not None:
            return
        try:
            write(self.logger)
        except (LogWriteError, OSError) as exc:
            self._log_failure = f"the log cannot be written: {exc}"
            self.request_stop("log_error", f"{self._log_failure} (at step {self._k})")

    @property
    def _k(self) -> int:
        tracks = self.loop.tracks
        return tracks[0].steps[-1].k if tracks else 0

    @property
    def reason(self) -> str | None:
        """The stop reason (None while running)."""
        tracks = self.loop.tracks
        return tracks[0].reason if tracks else (self._early[0] if self._early else None)

    # ------------------------------------------------------------------ control

    def request_stop(self, reason: str = "interrupted", message: str = "stop requested") -> None:
        """Ask the loop to stop at its next check (thread- and signal-safe)."""
        if self._stop_request is None:
            self._stop_request = (reason, message)

    def _check_stop(self) -> None:
        if self._stop_request is not None:
            raise Stop(*self._stop_request)

    def _fault(self, kind: str, message: str, rec: Step | None = None) -> None:
        self.faults.append((self._k, kind, message))
        if rec is not None:
            rec.faults = [*rec.faults, (kind, message)]
        self._log(lambda lg: lg.fault(self._k, kind, message))

    # ------------------------------------------------------------------ command

    def clamp(self, refs: np.ndarray, wanted: np.ndarray) -> tuple[np.ndarray, bool]:
        """``wanted`` limited to one action's increment from ``refs`` and to the motor range."""
        cmd = np.clip(wanted, refs - self.max_step, refs + self.max_step)
        cmd = np.clip(cmd, self.lo, self.hi)
        return cmd, bool(np.any(np.abs(cmd - wanted) > 1e-9))

    # ------------------------------------------------------------------ the loop's plant side

    def observe(self, b: int = 0) -> Observation:
        """A fresh observation (after a refused decision): servo status, then the first valid pose."""
        st = self.link.status(self._acc)
        return Observation(self.link.pose(-1.0, self._acc), self.refs, {STATUS_KEY: st})

    def admit(self, b: int, step: Step) -> bool:
        """The decision deadline: is the step's decision executed?

        A plan is executed when it came within ``decision_deadline_ms`` + :data:`DEADLINE_TOLERANCE_MS`
        of the decision's start: a finished search, or one stopped at the deadline with its best
        sequence (a ``deadline_hit`` fault with the gap).  Anything later — the process preempted, a
        search that cannot stop (an exhaustive one) — and no feasible sequence in time are misses: not
        executed, a ``deadline_miss`` fault, the state observed again and the step decided again;
        ``max_deadline_misses`` in a row stop the loop (``deadline``).
        """
        sf = self.hand.safety
        ms = step.latency * 1000
        self._acc["plan"] = ms
        plan = step.plan
        if step.action is None or not ms <= sf.decision_deadline_ms + DEADLINE_TOLERANCE_MS:
            self._misses += 1
            why = "no feasible sequence found" if step.action is None else f"plan took {ms:.1f} ms"
            self._fault("deadline_miss", f"{why} by the {sf.decision_deadline_ms:g} ms deadline "
                                         f"(+{DEADLINE_TOLERANCE_MS:g} ms tolerance); not executed", step)
            if self._misses >= sf.max_deadline_misses:
                raise Stop("deadline", f"{self._misses} consecutive plans missed the "
                                       f"{sf.decision_deadline_ms:g} ms deadline")
            return False
        if plan is not None and not plan.optimal:  # stopped at the deadline with a sequence
            self._fault("deadline_hit", f"search stopped at the {sf.decision_deadline_ms:g} ms deadline "
                                        f"({ms:.1f} ms): executing its best sequence, cost {plan.cost:.6g}, "
                                        f"gap {plan.gap:.6g}", step)
        self._misses = 0
        return True

    def execute(self, b: int, step: Step) -> Observation:
        """Command m_k + δσ_a (clamped), wait for the motion, then for the next valid pose."""
        a, A = step.action, self.incr.shape[0]
        if isinstance(a, bool) or not isinstance(a, (int, np.integer)) or not 0 <= a < A:
            raise InputError("action", a, f"must be an action index in 0..{A - 1}")
        acc, refs = self._acc, self.refs
        wanted = refs + self.incr[a]
        cmd, clamped = self.clamp(refs, wanted)
        step.command, step.clamped = cmd, clamped
        if clamped:
            self._fault("clamped", f"command {np.round(wanted, 3).tolist()} clamped to "
                                   f"{np.round(cmd, 3).tolist()}", step)
        t0 = time.perf_counter()
        if self.dry_run:
            ticks = None
        else:
            ticks = self.link.write(cmd)
            step.executed = True
        step.ticks = ticks
        acc["command"] = (time.perf_counter() - t0) * 1000
        if self.dry_run:
            # Nothing moves: the servos are still read (an error bit still stops the run), and the next
            # pose is the effect table's prediction from the last one, as if the command had been carried
            # out, so that a dry run shows and logs the episode the loop would drive from the live pose.
            st = self.link.status(acc)
            self.refs = cmd
            return Observation(np.asarray(step.pose, dtype=float) + self.cfg.effects.mu[a], cmd, {STATUS_KEY: st})
        self.refs = cmd
        st = self.link.settle(ticks, cmd, acc, step)
        pose = self.link.pose(time.monotonic(), acc)
        return Observation(pose, self.refs, {STATUS_KEY: st})

    def record(self, b: int, step: Step) -> None:
        """Complete the step's timings and log it; writing it is part of the next step's time."""
        t_next = time.perf_counter()
        self._acc = {"log": self._log_obs(step, self._acc, self._t_step, t_next)}
        self._t_step = t_next
        if self._log_failure is not None and self.loop.tracks[0].reason is None:
            self._check_stop()  # the log failed: stop now, before the next decision

    # ------------------------------------------------------------------ start / step / shutdown

    def run(self) -> RunResult:
        """Run one episode; never raises for a hardware problem (it becomes the stop reason)."""
        old_handlers = {}

        def handler(signum, frame):
            if self._stop_request is not None and signum == signal.SIGINT and not self._released:
                raise KeyboardInterrupt  # a second Ctrl-C: abort now (the bus is still released, torque as configured)
            self.request_stop(STOP_SIGNALS[signum], f"{signal.Signals(signum).name} received")  # "; holding [..]°"

        main = self.signals and threading.current_thread() is threading.main_thread()
        if main:
            for sig in STOP_SIGNALS:
                if sig == signal.SIGHUP and signal.getsignal(sig) == signal.SIG_IGN:
                    continue  # nohup: the user asked the run to outlive its terminal
                old_handlers[sig] = signal.signal(sig, handler)
        try:
            with file_size_errors() if main else nullcontext():
                try:
                    if self.start():
                        while self.step():
                            pass
                finally:
                    self._release()
                return self.shutdown()
        finally:
            for sig, h in old_handlers.items():
                signal.signal(sig, h)

    def claim(self) -> None:
        """Take what the run needs for itself, before anything is sent or written: the bus's lock
        (an :class:`ExclusiveBus`), then the pose source (its socket bound).  Once; :meth:`start`
        claims if not done yet.

        Raises
        ------
        PostgraspError
            The serial port is in use by another process (:class:`~postgrasp.locks.PortInUseError`),
            or the pose source cannot be opened (e.g. its port is taken).
        """
        if self._claimed:
            return
        if isinstance(self.backend, ExclusiveBus):
            self.backend.claim()
        try:
            self.source.open()
        except BaseException:
            self.backend.close(None)  # releases the bus's lock; the port is not open, nothing is sent
            raise
        self._claimed = True

    def release(self) -> None:
        """Hold the last safe references, leave torque as configured, release the bus (its lock) and the
        pose source; once (:meth:`shutdown` does it too).  After :meth:`claim` alone it only releases."""
        self._release()

    def start(self) -> bool:
        """Open the pose source and the bus, check the servos, enable torque, observe s_0.

        Returns False when the run stopped already (the reason is :attr:`reason`).

        Raises
        ------
        PostgraspError
            :meth:`claim` refused (the serial port in use, the pose port taken): checked first,
            before the bus is touched.
        """
        try:
            self.claim()
        except PostgraspError as exc:
            why = str(exc)
            self._log(lambda lg: lg.finish("error", why))
            raise
        try:
            self.link.last_status = self.link.last_pose = time.monotonic()
            try:
                self._check_stop()
                self._opened = True  # from here on the port is released on every exit (torque untouched until enabled)
                st = self.backend.open(configure=not self.dry_run)
            except MotorCommError as exc:
                raise Stop("comm_error", str(exc)) from None
            self.link.last_status = st.stamp
            self.link.check_errors(st)
            present = np.asarray(st.positions, dtype=float)
            tol = self.hand.safety.settle_tolerance_deg
            bad = np.flatnonzero((present < self.lo - tol) | (present > self.hi + tol))
            if bad.size:
                j = int(bad[0])
                raise Stop("start_out_of_range", f"motor {self.backend.names[j]!r} is at {present[j]:.2f}°, outside "
                                                 f"the motor range [{self.lo:g}, {self.hi:g}]°; move it inside first")
            self.refs = np.clip(np.round(present, 6), self.lo, self.hi)
            self.link.last_pose = time.monotonic()
            if not self.dry_run:
                self.backend.enable(self.refs)
                self._enabled = True
            self._acc, self._t_step = {}, time.perf_counter()
            pose = self.link.pose(-1.0, self._acc)
            self.link.schedule = PeriodSchedule.of(self.hand.runtime, time.monotonic())  # step 0 starts now
            self.loop.begin([self.target], [Observation(pose, self.refs, {STATUS_KEY: st})])
            return True
        except Stop as stop:
            self._stopped(stop.reason, stop.message)
        except PostgraspError as exc:
            self._error(exc)
        return False

    def step(self) -> bool:
        """One decision step through the shared loop; False once the episode has stopped."""
        tracks = self.loop.tracks
        if not tracks or tracks[0].reason is not None:
            return False
        try:
            self._check_stop()
            self.loop.step()
        except Stop as stop:
            self._stopped(stop.reason, stop.message)
        except PostgraspError as exc:  # a plant or back-end refusing a request: stop, hold, say why
            self._error(exc)
        return tracks[0].reason is None

    def shutdown(self) -> RunResult:
        """Hold the last safe references, leave torque as configured, release the bus and the
        pose source, finish the log; the run's :class:`RunResult`.

        A log that could not be written makes a run that ended well (success, max_steps) a
        ``log_error``; another stop keeps its reason and says it in the message."""
        if self.reason is None:
            self._stopped(*(self._stop_request or ("interrupted", "shut down before the episode ended")))
        self._release()
        tracks = self.loop.tracks
        reason, message = (tracks[0].reason, tracks[0].message) if tracks else self._early
        held = self.held
        if reason not in ("success", "max_steps") and held is not None:
            message += f"; holding {np.round(held, 3).tolist()}°"
        message += self._torque_note
        steps = tracks[0].steps if tracks else []
        reason, message = self._log_failed(reason, message)
        ep = Episode.from_steps(steps, self.target, reason, self.threshold, self.cfg.actions.sigma)
        extra = {"held": None if held is None else [float(v) for v in held], "torque_on_exit": self.torque_on,
                 "dry_run": self.dry_run}
        if self.logger is not None and self._log_failure is not None:
            try:  # the stop record, small, may fit where a step did not (the writer cuts the file back if not)
                self.logger.finish(reason, message, episode=ep if steps else None, extra=extra)
            except (LogWriteError, OSError):
                pass
        else:
            self._log(lambda lg: lg.finish(reason, message, episode=ep if steps else None, extra=extra))
            reason, message = self._log_failed(reason, message)  # the stop record itself failed
            ep = replace(ep, reason=reason) if reason != ep.reason else ep
        return RunResult(reason, message, steps, held, ep, self.torque_on, list(self.faults))

    def _log_failed(self, reason: str, message: str) -> tuple[str, str]:
        """The stop once the log failed: a run that ended well becomes ``log_error``; another stop keeps
        its reason and says it."""
        if self._log_failure is None or reason == "log_error" or self._log_failure in message:
            return reason, message
        if EXIT_CODES.get(reason, SAFETY_EXIT) < SAFETY_EXIT:
            return "log_error", f"{self._log_failure}; the run had stopped: {message}"
        return reason, f"{message}; {self._log_failure}"

    def _stopped(self, reason: str, message: str) -> None:
        if self.loop.tracks:
            self.loop.end(0, reason, message)
        elif self._early is None:
            self._early = (reason, message)

    def _error(self, exc: PostgraspError) -> None:
        message = f"{exc.__class__.__name__}: {exc}"
        self._fault("error", message)
        self._stopped("error", message)

    def _release(self) -> None:
        """Hold the last safe references (unless the servos cannot take them) and close everything, once."""
        if self._released:
            return
        self._released = True
        if self._opened:
            torque = None if (self.dry_run or not self._enabled) else self.hand.safety.torque_on_exit == "hold"
            if self._enabled and self.refs is not None and self.reason not in ("watchdog_servo", "servo_error"):
                try:  # hold the last safe references (they are the goals already; make sure)
                    self.backend.command(self.refs)
                except MotorCommError:
                    pass
            self.held = self.refs if self._enabled else None
            failed = self.backend.close(torque)
            self.torque_on = None if failed else torque
            if failed:
                self._torque_note = (f"; torque off not acknowledged by {', '.join(failed)} (the bus did not "
                                     f"answer): torque unknown, they may still hold")
        elif self._claimed:
            self.backend.close(None)  # releases the bus's lock (the port was never opened)
        try:
            self.source.close()
        except Exception:
            pass

    def _log_obs(self, rec: Step, acc: dict, t_step: float, t_end: float | None = None) -> float:
        """Complete the record's timings, log it; return the ms the logging took."""
        t = dict(acc)
        t["step"] = ((time.perf_counter() if t_end is None else t_end) - t_step) * 1000
        t["overhead"] = t["step"] - t.get("plan", 0.0) - t.get("sleep", 0.0) - t.get("pose_wait", 0.0)
        rec.timings = t
        t0 = time.perf_counter()
        self._log(lambda lg: lg.step(rec, self.cfg))
        dt = (time.perf_counter() - t0) * 1000
        if self.on_step is not None:
            self.on_step(rec)
        return dt
