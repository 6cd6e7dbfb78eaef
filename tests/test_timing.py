"""Timing honesty of the hardware loop: the period kept by absolute deadlines, late plans never executed.

The schedule logic is checked with given times (no clock); the runs are on the twin (the real
dynamixel-sdk over a pty to the servo emulator, poses over UDP), with loose wall-clock bounds
(the machine running the tests may be busy).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from extras import require
from servo_emulator import Rig, ServoEmulator, example_hand_dict, free_udp_port, start_positions
from servo_emulator import hang_guard  # noqa: F401 (autouse)

import postgrasp as pg
from postgrasp.hardware.config import hand_config_from_dict
from postgrasp.hardware.link import OVERRUN_TOLERANCE_S, PeriodSchedule
from postgrasp.hardware.runtime import DEADLINE_TOLERANCE_MS, Runtime, make_io
from postgrasp.loop import PlannerPolicy
from postgrasp.plants import TablePlant

# ----------------------------------------------------------------------------- the schedule, given times


def test_steps_start_at_absolute_deadlines_whatever_the_work_took():
    s = PeriodSchedule(0.1, t0=10.0)
    # the work of each step took 3, 80, 40 ms: the starts stay on t0 + k·period, no drift
    for k, work in enumerate((0.003, 0.080, 0.040), start=1):
        due = s.due
        assert due == pytest.approx(10.0 + 0.1 * k)
        assert s.start(due, ready=due - 0.1 + work) == (pytest.approx(0.0), False)
    assert np.diff(s.starts) == pytest.approx([0.1, 0.1, 0.1])
    # a late wake-up from the sleep to the deadline (a busy machine) keeps the schedule
    late, overrun = s.start(s.due + 0.004, ready=s.due - 0.05)
    assert late == pytest.approx(0.004) and not overrun and s.due == pytest.approx(10.5)
    # work that ends within the tolerance past the deadline too
    assert s.start(s.due + OVERRUN_TOLERANCE_S / 2)[1] is False and s.due == pytest.approx(10.6)


def test_an_overrun_rebases_the_schedule_on_the_late_start():
    s = PeriodSchedule(0.1, t0=0.0)
    assert s.start(0.1, ready=0.05) == (pytest.approx(0.0), False)
    late, overrun = s.start(0.35)  # step 1's work took 250 ms: due at 0.2, it starts when done
    assert late == pytest.approx(0.15) and overrun
    assert s.due == pytest.approx(0.45)  # the period from the late start, not a burst to catch up with 0.3, 0.4
    assert s.start(0.45) == (pytest.approx(0.0), False)


def test_the_schedule_exists_only_with_wait_period():
    hand = hand_config_from_dict(example_hand_dict("/dev/null", 0, runtime={"wait": "period", "period_ms": 40.0}))
    s = PeriodSchedule.of(hand.runtime, 5.0)
    assert s.period == pytest.approx(0.04) and s.due == pytest.approx(5.04)
    assert PeriodSchedule.of(hand_config_from_dict(example_hand_dict("/dev/null", 0)).runtime, 5.0) is None


# ----------------------------------------------------------------------------- on the twin


class Twin:
    """The servo emulator + the table plant's pose stream (postgrasp.twin.Twin), started; a hand config on it."""

    def __init__(self, **sections):
        require("dynamixel")
        self.udp = free_udp_port()
        self.emu = ServoEmulator([1, 2, 3, 4, 5])
        self.data = example_hand_dict(self.emu.port, self.udp, **sections)
        self.hand = hand_config_from_dict(self.data)
        self.emu.place(start_positions(self.hand))  # the servos at the grasp references
        self.emu.start()
        self.rig = Rig(self.hand, self.emu, TablePlant(self.hand.planner, seed=1), self.udp, period_s=0.002).start()

    def runtime(self, **kw) -> Runtime:
        backend, source, _ = make_io(self.hand)
        return Runtime(self.hand, backend, source, target=(15.0, -8.0), signals=False, **kw)

    def close(self):
        self.rig.stop()
        self.emu.stop()


@pytest.fixture
def twin():
    made = []

    def make(**sections):
        made.append(Twin(**sections))
        return made[-1]

    yield make
    for t in made:
        t.close()


def test_wait_period_keeps_the_period_on_the_twin(twin):
    period = 40.0
    t = twin(runtime={"wait": "period", "period_ms": period, "max_steps": 8})
    rt = t.runtime()
    res = rt.run()
    assert res.reason in ("success", "max_steps"), res.message
    starts = rt.link.schedule.starts
    steps = [r for r in res.records if r.executed]
    assert len(starts) == len(steps) + 1 >= 4
    # The starts follow the schedule exactly: t0 + k·period, never early, re-based only after an overrun.
    due = starts[0] + period / 1000
    for rec, start in zip(steps, starts[1:]):
        late = start - due
        assert late >= 0 and rec.timings["late"] == pytest.approx(late * 1000, abs=1e-6)
        overrun = any(kind == "period_overrun" for kind, _ in rec.faults)
        due = (start if overrun else due) + period / 1000
    # Wall clock, loosely (the machine may be busy): each step's work (pose wait, plan, command, log) takes
    # a few ms, so the median start is on time and the median interval the period.
    lates = [r.timings["late"] for r in steps]
    dt = np.diff(starts) * 1000
    assert np.median(lates) < 0.25 * period, lates
    if res.period_overruns == 0:
        assert abs(np.median(dt) - period) <= 0.15 * period, dt


def test_a_step_longer_than_the_period_is_a_period_overrun(twin):
    """Step 1's work is made to take 3 periods (a pose stream that pauses): counted, the schedule re-based."""
    period = 30.0
    t = twin(runtime={"wait": "period", "period_ms": period, "max_steps": 5})

    def pause(rec):
        if rec.k == 1:
            time.sleep(3 * period / 1000)  # inside step 2's time: logging it (the on_step callback)

    rt = t.runtime(on_step=pause)
    res = rt.run()
    assert res.reason in ("success", "max_steps"), res.message
    overruns = [(k, msg) for k, kind, msg in res.faults if kind == "period_overrun"]
    assert overruns and any("re-bases" in msg for _, msg in overruns)
    starts = np.array(rt.link.schedule.starts)
    dt = np.diff(starts) * 1000
    assert dt.max() >= 2.5 * period  # the long step
    after = dt[int(np.argmax(dt)) + 1:]
    assert after.size == 0 or after.min() >= period - 5.0  # no catching up: the period from the late start


class Preempted(PlannerPolicy):
    """The runtime's planner policy, the process descheduled after every other plan (``lag`` seconds)."""

    def __init__(self, planner, deadline_ms, lag):
        super().__init__(planner, margins=False, deadline_ms=deadline_ms)
        self.lag, self.calls = lag, 0

    def decide(self, tracks):
        out = super().decide(tracks)
        self.calls += 1
        if self.calls % 2 == 0:
            time.sleep(self.lag)
        return out


def test_a_plan_later_than_the_deadline_is_not_executed_and_counted(twin):
    deadline = 10.0
    t = twin(safety={"decision_deadline_ms": deadline, "max_deadline_misses": 100}, runtime={"max_steps": 6})
    policy = Preempted(pg.Planner(t.hand.planner, horizon=8), deadline, lag=3 * deadline / 1000)
    seen = []
    res = t.runtime(policy=policy, on_step=seen.append).run()
    assert res.reason in ("success", "max_steps"), res.message
    decided = [s for s in seen if not np.isnan(s.latency)]
    late = [s for s in decided if s.latency * 1000 > deadline + DEADLINE_TOLERANCE_MS]
    assert len(late) >= policy.calls // 2 >= 3
    assert not any(s.executed for s in late)  # a late plan is never executed as if on time
    assert all(s.latency * 1000 <= deadline + DEADLINE_TOLERANCE_MS for s in decided if s.executed)
    # every late plan is a miss (a miss may also be a decision that found no sequence in time)
    assert res.deadline_misses >= len(late) and res.steps == sum(s.executed for s in decided)
    assert t.rig.follower.actions == [s.action for s in decided if s.executed]  # nothing else reached the bus
    assert all("not executed" in m for _, kind, m in res.faults if kind == "deadline_miss")


def test_a_tiny_deadline_executes_nothing_planned_past_it(twin):
    deadline = 0.7  # ms, H = 8: the greedy incumbent, rarely more, sometimes not even that in time
    t = twin(safety={"decision_deadline_ms": deadline, "max_deadline_misses": 50}, runtime={"max_steps": 6})
    seen = []
    res = t.runtime(planner=pg.Planner(t.hand.planner, horizon=8), on_step=seen.append).run()
    assert res.reason in ("success", "max_steps", "deadline"), res.message
    decided = [s for s in seen if not np.isnan(s.latency)]
    assert all(s.latency * 1000 <= deadline + DEADLINE_TOLERANCE_MS for s in decided if s.executed)
    refused = [s for s in decided if not s.executed]
    assert res.deadline_misses == len(refused)
    assert t.rig.follower.actions == [s.action for s in decided if s.executed]
