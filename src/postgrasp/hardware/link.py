"""The servo bus and the pose stream as the real-time loop uses them, under their watchdogs.

:class:`Link` reads servo statuses (retried until the servo watchdog expires,
error bits checked), waits for the first valid pose after a given time (under
the pose watchdog, reading the servos meanwhile), writes goals (retried) and
waits for a motion to settle (resending lost goals).  Its faults go to the
runtime's ``fault`` callback and every wait honours its ``check_stop``.
:func:`make_io` builds the backend and the pose source a hand config names.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from ..loop import Step, Stop
from . import MotorCommError
from .config import HandConfig
from .motors import MotorStatus, describe_error_bits

__all__ = ["Link", "PeriodSchedule", "make_io"]

#: A step (``wait = "period"``) whose work ends more than this (s) after its scheduled end is a ``period_overrun``:
#: the schedule re-bases on it.  A late wake-up from the sleep to the deadline is not one (it is logged as ``late``).
OVERRUN_TOLERANCE_S = 0.001


def make_io(hand: HandConfig):
    """The motor backend and pose source a hand config names (nothing is opened yet).

    Returns ``(backend, source, follower)``; ``follower`` is the
    :class:`~.motors.ReferenceFollower` of a simulated plant, else None.
    """
    from ..plants import make_plant
    from .motors import PlantMotorBackend, ReferenceFollower
    from .pose import PlantPoseSource, PoseValidator, UdpPoseSource, load_key

    cfg = hand.planner
    ps = hand.pose_source
    validator = PoseValidator(cfg.n_axes, ps.max_age_ms / 1000.0, ps.max_jump_deg, max_abs_deg=ps.max_abs_deg)
    follower = None
    if hand.motors.backend == "plant":
        follower = ReferenceFollower(make_plant(cfg, seed=hand.runtime.seed), cfg, seed=hand.runtime.seed)
        backend = PlantMotorBackend(follower, cfg.actions.motors)
    else:
        from .dynamixel import DynamixelBackend

        backend = DynamixelBackend(hand.motors)
    if ps.kind == "plant":
        source = PlantPoseSource(follower, validator)
    elif ps.kind == "camera":
        source = _camera_source(hand, validator)
    else:
        key = load_key(ps.key_file) if ps.key_file else None
        source = UdpPoseSource(ps.host, ps.port, validator, senders=ps.allowed_senders, key=key)
    return backend, source, follower


def _camera_source(hand: HandConfig, validator):
    """``kind = "camera"``: the marker tracker on the configured frames (the camera opens with the source)."""
    from ..vision.camera import Intrinsics
    from ..vision.frames import FrameSource
    from ..vision.markers import DEFAULT_LAYOUT, MarkerLayout
    from ..vision.tracker import MarkerTracker
    from .camera_source import CameraPoseSource

    ps = hand.pose_source
    intr = Intrinsics.load(ps.intrinsics, "pose_source.intrinsics")
    layout = MarkerLayout.load(ps.layout) if ps.layout else DEFAULT_LAYOUT
    tracker = MarkerTracker(intr, layout, axes=hand.planner.effects.axes, max_reprojection_px=ps.max_reprojection_px,
                            max_jump_deg=ps.max_jump_deg, confirm_frames=ps.confirm_frames)
    return CameraPoseSource(lambda: FrameSource(ps.camera, "pose_source.camera"), tracker, validator)


class PeriodSchedule:
    """The step starts of ``wait = "period"``: absolute monotonic deadlines t_0 + k·period.

    The period is kept by the deadlines, not by sleeping a period after the work: step k+1
    starts at its scheduled time whatever step k's work took, as long as it took less than
    the period.  A step whose work ends past its scheduled end by more than ``tolerance`` (an
    overrun: it took longer than the period) is followed at once by the next step, and the
    schedule re-bases on that start (t_0 = now, k = 0): the later steps keep the period from
    there instead of hurrying to catch up.  A start late only because the sleep to its
    deadline woke late (a busy machine) keeps the schedule: no drift.

    Parameters
    ----------
    period : float
        Seconds.
    t0 : float
        The start of step 0 (monotonic seconds).
    tolerance : float
        Seconds past its deadline a start is still on schedule.

    Attributes
    ----------
    due : float
        The scheduled start of the next step.
    starts : list of float
        Every step's actual start, step 0's first.
    """

    def __init__(self, period: float, t0: float, tolerance: float = OVERRUN_TOLERANCE_S):
        self.period = float(period)
        self.tolerance = float(tolerance)
        self.due = float(t0) + self.period
        self.starts = [float(t0)]

    @classmethod
    def of(cls, rt, t0: float) -> PeriodSchedule | None:
        """The schedule of a :class:`~.config.RuntimeSpec` from ``t0``; None unless ``wait = "period"``."""
        return cls(rt.period_ms / 1000.0, t0) if rt.wait == "period" else None

    def start(self, now: float, ready: float | None = None) -> tuple[float, bool]:
        """The next step starts at ``now``; the previous one's work ended at ``ready`` (default ``now``).

        Returns ``(late, overrun)``: how late (s) the start is against its deadline, and whether
        the work itself ended past it by more than the tolerance (then the schedule re-bases on ``now``).
        """
        late = now - self.due
        overrun = (now if ready is None else ready) - self.due > self.tolerance
        self.starts.append(float(now))
        self.due = (now if overrun else self.due) + self.period
        return late, overrun


class Link:
    """A motor backend and a pose source with the hand's watchdogs, retries and resends.

    Parameters
    ----------
    hand : HandConfig
    backend : MotorBackend
    source : PoseSource
    fault : callable
        ``fault(kind, message, step=None)``: a fault to count and log.
    check_stop : callable
        Raises :class:`~postgrasp.loop.Stop` when a stop was requested (called in every wait).
    """

    #: The step starts of ``wait = "period"`` (set when the loop starts); None with ``wait = "settle"``.
    schedule: PeriodSchedule | None = None

    def __init__(self, hand: HandConfig, backend, source, fault: Callable, check_stop: Callable[[], None]):
        self.hand = hand
        self.backend = backend
        self.source = source
        self.fault = fault
        self.check_stop = check_stop
        self.last_status = self.last_pose = time.monotonic()  # the watchdogs run from these
        self.last_rejection = None

    def sleep(self, seconds: float) -> None:
        """Sleep ``seconds``, checking for a stop at least every 10 ms."""
        self.sleep_until(time.monotonic() + seconds)

    def sleep_until(self, end: float) -> None:
        """Sleep until the monotonic time ``end``, checking for a stop at least every 10 ms."""
        while True:
            self.check_stop()
            left = end - time.monotonic()
            if left <= 0:
                return
            time.sleep(min(left, 0.01))

    def status(self, acc: dict) -> MotorStatus:
        """A servo status, retried until the servo watchdog expires."""
        wd = self.hand.safety.watchdog_ms / 1000.0
        poll = self.hand.runtime.poll_ms / 1000.0
        while True:
            self.check_stop()
            deadline = self.last_status + wd
            t0 = time.perf_counter()
            try:
                st = self.backend.read(deadline=deadline)
            except MotorCommError as exc:
                acc["read"] = acc.get("read", 0.0) + (time.perf_counter() - t0) * 1000
                silent = (time.monotonic() - self.last_status) * 1000
                if time.monotonic() >= deadline:
                    raise Stop("watchdog_servo", f"no servo status for {silent:.0f} ms "
                                                  f"(watchdog {self.hand.safety.watchdog_ms:g} ms): {exc}") from None
                self.fault("servo_comm", str(exc))
                time.sleep(poll)
                continue
            acc["read"] = acc.get("read", 0.0) + (time.perf_counter() - t0) * 1000
            if st.retries:
                self.fault("servo_retry", f"status needed {st.retries} repeated transaction(s)")
            self.last_status = st.stamp
            self.check_errors(st)
            return st

    def check_errors(self, st: MotorStatus) -> None:
        for name, servo_bits, i in zip(self.backend.names, st.errors, range(len(st.errors))):
            if servo_bits:
                ident = ""
                servos = self.hand.servos
                if servos:
                    ident = f" (id {servos[i].id})"
                raise Stop("servo_error", f"servo {name!r}{ident} reports hardware error 0x{servo_bits:02x} "
                                           f"({describe_error_bits(servo_bits)}); torque is off on that servo, "
                                           f"power-cycle or reboot it after removing the cause")

    def pose(self, after: float, acc: dict) -> np.ndarray:
        """The first valid pose received after ``after`` (monotonic) and measured after it, fresh when used.

        With ``after > 0`` the reading's stamp (the sender's clock) must be at or after the
        wall-clock time of ``after``: a pose measured before the motion settled is not the
        motion's outcome, however late it arrives.  A reading more than ``max_age_ms``
        old (by its stamp) when it would be used is skipped too; the loop waits for a newer one.
        The pose watchdog runs from the last valid reading the source *received*
        (used or not), so a long settle with a healthy stream is not a fault, and a stream
        delayed by more than ``max_age_ms`` (every reading stale) is.  While
        waiting, the servos are still read every half watchdog period (their
        watchdog and error bits stay live).
        """
        sf = self.hand.safety
        wd = sf.watchdog_ms / 1000.0
        max_age = self.hand.pose_source.max_age_ms / 1000.0
        measured_after = time.time() - (time.monotonic() - after) if after > 0 else -np.inf
        t0 = time.perf_counter()
        while True:
            self.check_stop()
            self._heard(self.source.latest())
            deadline = min(self.last_pose + wd, time.monotonic() + 0.05)
            r = self.source.wait(after, deadline)
            for rej in self.source.rejections():
                self.last_rejection = rej
                self.fault(f"pose_{rej.reason}", rej.detail)
                if rej.reason == "second_stream":  # no pose of either stream is used from now on: stop at once
                    raise Stop("pose_conflict", rej.detail)
            if r is not None:
                self._heard(r)
                if r.stamp >= measured_after and time.time() - r.stamp <= max_age:
                    acc["pose_wait"] = acc.get("pose_wait", 0.0) + (time.perf_counter() - t0) * 1000
                    return r.pose
                after = max(after, r.received)  # measured too early, or too old by now: wait for a newer one
            self._heard(self.source.latest())
            silent = (time.monotonic() - self.last_pose) * 1000
            if silent >= sf.watchdog_ms:
                why = f"; last rejection: {self.last_rejection}" if self.last_rejection is not None else ""
                raise Stop("watchdog_pose", f"no valid pose for {silent:.0f} ms "
                                             f"(watchdog {sf.watchdog_ms:g} ms){why}")
            if time.monotonic() - self.last_status > wd / 2:
                t1 = time.perf_counter()
                self.status(acc)
                t0 += time.perf_counter() - t1  # servo reads are not pose waiting

    def _heard(self, reading) -> None:
        """The pose watchdog runs from the last valid reading received."""
        if reading is not None:
            self.last_pose = max(self.last_pose, reading.received)

    def settle(self, ticks: list[int] | None, cmd: np.ndarray, acc: dict, rec: Step) -> MotorStatus:
        """Wait for the commanded motion; the last servo status.

        ``wait = "settle"``: poll the servos until every one is within ``settle_tolerance_deg`` of its
        goal, or ``settle_timeout_ms`` (a ``settle_timeout`` fault).  ``wait = "period"``: poll them until
        the next step's scheduled start (:attr:`schedule`), sleep to it exactly (the status returned is
        then at most ``poll_ms`` old) and start that step (``acc["late"]``: ms past its deadline; an
        overrun is a ``period_overrun`` fault).  Goals a servo does not hold are sent again meanwhile.
        """
        rt, sf = self.hand.runtime, self.hand.safety
        poll = rt.poll_ms / 1000.0
        sched = self.schedule if rt.wait == "period" else None
        t_start = time.monotonic()
        end = sched.due if sched is not None else t_start + rt.settle_timeout_ms / 1000.0
        resends = 0
        while True:
            st = self.status(acc)
            if ticks and st.goal_ticks and list(st.goal_ticks) != list(ticks):
                if resends >= sf.max_goal_resends:
                    self.fault("goal_lost", f"goals {list(st.goal_ticks)} still differ from {ticks} after "
                                             f"{resends} resends", rec)
                else:
                    resends += 1
                    self.fault("goal_resent", f"servo goals {list(st.goal_ticks)} != commanded {ticks}; resent", rec)
                    t0 = time.perf_counter()
                    self.write(cmd)
                    acc["command"] = acc.get("command", 0.0) + (time.perf_counter() - t0) * 1000
                    continue
            now = time.monotonic()
            if sched is not None:
                if end - now <= poll:
                    self._idle(end, acc)
                    self._next_step(sched, now, acc, rec)
                    return st
            elif np.max(np.abs(st.positions - cmd)) <= sf.settle_tolerance_deg:
                return st
            elif now >= end:
                self.fault("settle_timeout", f"not settled after {(now - t_start) * 1000:.0f} ms: present "
                                              f"{np.round(st.positions, 2).tolist()}, "
                                              f"goal {np.round(cmd, 2).tolist()}", rec)
                return st
            self._idle(now + poll, acc)

    def _idle(self, end: float, acc: dict) -> None:
        t0 = time.perf_counter()
        self.sleep_until(end)
        acc["sleep"] = acc.get("sleep", 0.0) + (time.perf_counter() - t0) * 1000

    def _next_step(self, sched: PeriodSchedule, ready: float, acc: dict, rec: Step) -> None:
        end = sched.due
        late, overrun = sched.start(time.monotonic(), ready)
        acc["late"] = late * 1000
        if overrun:
            self.fault("period_overrun", f"step ended {(ready - end) * 1000:.1f} ms after its scheduled end (period "
                                         f"{sched.period * 1000:g} ms): the next step starts now and the schedule "
                                         f"re-bases on it", rec)

    def write(self, cmd: np.ndarray) -> list[int] | None:
        wd = self.hand.safety.watchdog_ms / 1000.0
        while True:
            self.check_stop()
            try:
                return self.backend.command(cmd)
            except MotorCommError as exc:
                if time.monotonic() - self.last_status >= wd:
                    raise Stop("watchdog_servo", f"cannot command the servos: {exc}") from None
                self.fault("servo_comm", str(exc))
