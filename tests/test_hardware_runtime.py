"""The real-time loop through the real dynamixel-sdk, against the Protocol 2.0 emulator, with faults.

Every test closes the loop with the table plant: the emulator's goal positions
drive the plant's motor references and the plant's pose comes back over UDP on
127.0.0.1 (tests/servo_emulator.py, class Rig).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from extras import require
from servo_emulator import Rig, ServoEmulator, example_hand_dict, free_udp_port, start_positions
from servo_emulator import hang_guard  # noqa: F401 (autouse)

from postgrasp.hardware.config import hand_config_from_dict
from postgrasp.hardware.runtime import DEADLINE_TOLERANCE_MS, Runtime, make_io
from postgrasp.plants import TablePlant

IDS = [1, 2, 3, 4, 5]


class Bench:
    """Emulator + rig + hand config; ``run()`` runs one episode in this thread."""

    def __init__(self, tmp_path, seed=1, emu_seed=0, **sections):
        self.udp = free_udp_port()
        self.emu = ServoEmulator(IDS, seed=emu_seed)
        self.data = example_hand_dict(self.emu.port, self.udp, **sections)
        self.hand = hand_config_from_dict(self.data)
        self.emu.place(start_positions(self.hand))  # the servos at the grasp references
        self.emu.start()
        self.plant = TablePlant(self.hand.planner, seed=seed)
        self.rig = Rig(self.hand, self.emu, self.plant, self.udp).start()
        self.tmp = tmp_path
        self.log = None

    def run(self, target=(15.0, -8.0), log=True, on_step=None, **kw):
        from postgrasp.io.mcap import EpisodeLogger

        backend, source, _ = make_io(self.hand)
        rt = Runtime(self.hand, backend, source, target=target, on_step=on_step, **kw)
        if log:
            self.log = self.tmp / "run.mcap"
            rt.logger = EpisodeLogger(self.log, self.hand.planner, rt.target, source="run", hand=self.data,
                                      max_steps=rt.max_steps)
        self.runtime = rt
        t0 = time.monotonic()
        res = rt.run()
        self.elapsed = time.monotonic() - t0
        return res

    def close(self):
        self.rig.stop()
        self.emu.stop()


@pytest.fixture
def bench(tmp_path):
    """A Bench factory: the real SDK on the emulator, logging to MCAP (the tests without it need no extra)."""
    require("dynamixel")
    require("mcap")
    made = []

    def make(**kw):
        b = Bench(tmp_path, **kw)
        made.append(b)
        return b

    yield make
    for b in made:
        b.close()


def _ticks_of(hand, refs):
    return {s.id: t for s, t in zip(hand.servos, hand.refs_to_ticks(refs))}


def _read(path):
    from postgrasp.io.mcap import read_log

    return read_log(path)


# ----------------------------------------------------------------------------- the bar: a 2-D episode


def test_2d_episode_reaches_target_through_the_real_sdk(bench):
    b = bench()
    res = b.run()
    assert res.reason == "success", res.message
    assert res.success and res.exit_code == 0
    ep = res.episode
    assert ep.errors[-1] < 1.5 and 5 <= ep.steps <= 30
    # The plant executed exactly the actions the loop commanded, through the bus.
    assert b.rig.follower.actions == ep.actions.tolist()
    assert not b.rig.errors
    # The servos hold the final references, torque on (torque_on_exit = "hold").
    assert b.emu.goals() == _ticks_of(b.hand, res.held)
    assert all(b.emu.torques().values()) and res.torque_on is True
    np.testing.assert_allclose(res.held, ep.motors[-1])
    # Everything is in the log.
    log = _read(b.log)
    assert log.complete and log.stop["reason"] == "success"
    assert len(log.observations) == ep.steps + 1 and len(log.plans) == ep.steps
    assert log.stop["metrics"]["steps"] == ep.steps


def test_the_bus_loop_is_the_simulated_episode(bench):
    """Through the SDK, the emulator and UDP, the loop makes exactly the decisions ``run_episode`` makes."""
    from postgrasp import Planner, run_episode

    b = bench(seed=7)
    res = b.run(target=(-10.0, 8.0))
    cfg = b.hand.planner
    sim = run_episode(Planner(cfg), TablePlant(cfg, seed=7), (-10.0, 8.0))
    assert res.reason == sim.reason == "success"
    assert res.episode.actions.tolist() == sim.actions.tolist()
    np.testing.assert_allclose(res.episode.poses, sim.poses, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.episode.motors, sim.motors, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.episode.costs, sim.costs, rtol=1e-12)


def test_torque_off_on_exit(bench):
    b = bench(safety={"torque_on_exit": "off"})
    res = b.run()
    assert res.reason == "success"
    assert not any(b.emu.torques().values()) and res.torque_on is False


def test_dry_run_never_enables_nor_commands(bench):
    b = bench(runtime={"wait": "period", "period_ms": 5.0, "max_steps": 4})
    res = b.run(dry_run=True)
    assert res.reason == "max_steps"
    assert b.emu.torque_log == [] and b.emu.goal_log == []
    assert not any(b.emu.torques().values()) and res.torque_on is None
    assert all(s.get(11, 1) == 3 and s.get(102, 2) == 0 for s in b.emu.servos.values())  # nothing configured
    log = _read(b.log)
    assert len(log.plans) == 4 and all(not c["executed"] for c in log.commands)


def test_start_outside_the_motor_range_enables_nothing(bench):
    b = bench()
    with b.emu.lock:  # thumb at 95°: outside [0, 90]
        s = b.emu.servos[1]
        s.position = 1024 + 95 / 0.087890625
        s._sync_present()
    res = b.run()
    assert res.reason == "start_out_of_range"
    assert "thumb" in res.message and "95" in res.message
    assert b.emu.torque_log == [] and b.emu.goal_log == []


def test_slow_motion_longer_than_the_watchdog_is_not_a_fault(bench):
    """Settling may take longer than the watchdog while poses and statuses keep coming."""
    b = bench(safety={"watchdog_ms": 120.0}, runtime={"settle_timeout_ms": 2000.0, "max_steps": 3})
    for s in b.emu.servos.values():
        s.speed = 150.0  # ticks/s: one 3° action (34 ticks) takes ~230 ms
    t0 = time.monotonic()
    res = b.run()
    assert res.reason == "max_steps", res.message
    assert time.monotonic() - t0 > 3 * 0.2
    assert not [f for f in res.faults if f[1] == "settle_timeout"]


# ----------------------------------------------------------------------------- bus faults


def test_five_percent_packet_loss_still_completes(bench):
    b = bench(emu_seed=5)
    b.emu.loss = 0.05
    res = b.run()
    assert res.reason == "success", res.message
    assert b.emu.counts["lost"] > 0
    assert b.rig.follower.actions == res.episode.actions.tolist()  # no lost or doubled action
    kinds = {f[1] for f in res.faults}
    assert kinds & {"servo_retry", "goal_resent", "servo_comm"}
    log = _read(b.log)
    assert log.complete and {f["kind"] for f in log.faults} == kinds
    assert len(log.logs) == len(log.faults) + 1 and all(m["level"] == 3 for m in log.logs[:-1])


def test_corrupted_packets_still_complete(bench):
    b = bench(emu_seed=3)
    b.emu.corrupt = 0.05
    res = b.run()
    assert res.reason == "success", res.message
    assert b.emu.counts["corrupted"] > 0


def test_servo_that_stops_answering_trips_the_watchdog(bench):
    b = bench(safety={"watchdog_ms": 250.0})
    state = {}

    def silence(rec):
        if rec.k == 3:
            state["refs"] = rec.command.copy()
            state["t"] = time.monotonic()
            b.emu.silent.add(3)

    res = b.run(on_step=silence)
    took = time.monotonic() - state["t"]
    assert res.reason == "watchdog_servo"
    assert "no servo status for" in res.message and "watchdog 250 ms" in res.message
    silent_ms = float(res.message.split("no servo status for ")[1].split(" ms")[0])
    # The stop decision came within the watchdog time plus one reply timeout (~18 ms) and slack.
    assert 250 <= silent_ms < 250 + 100
    assert res.exit_code == 3
    # Stopped within the watchdog time (plus one ~18 ms reply timeout and scheduling slack).
    assert took < 0.25 + 0.25
    # The references are held: every servo that answers keeps the last commanded goals, torque on.
    goals = b.emu.goals()
    want = _ticks_of(b.hand, res.held)
    assert all(goals[i] == want[i] for i in IDS if i != 3)
    assert all(b.emu.torques().values())
    log = _read(b.log)
    assert log.stop["reason"] == "watchdog_servo" and "holding" in log.stop["message"]


def test_silent_servo_with_torque_off_on_exit_releases_the_others(bench):
    b = bench(safety={"watchdog_ms": 150.0, "torque_on_exit": "off"})

    def silence(rec):
        if rec.k == 2:
            b.emu.silent.add(5)

    res = b.run(on_step=silence)
    assert res.reason == "watchdog_servo"
    torques = b.emu.torques()
    assert not any(torques[i] for i in IDS if i != 5)
    # The silent servo never acknowledged its torque-off: the torque state is unknown, not "off".
    assert torques[5] and res.torque_on is None
    assert "torque off not acknowledged by pinky" in res.message and "may still hold" in res.message
    log = _read(b.log)
    assert log.stop["torque_on_exit"] is None and "pinky" in log.stop["message"]


@pytest.mark.parametrize("bits,word", [(0x20, "overload"), (0x04, "overheating")])
def test_servo_hardware_error_stops_with_a_clear_message(bench, bits, word):
    b = bench()

    def fault(rec):
        if rec.k == 2:
            b.emu.inject_hardware_error(2, bits)

    res = b.run(on_step=fault)
    assert res.reason == "servo_error"
    assert f"servo 'index' (id 2) reports hardware error 0x{bits:02x} ({word})" in res.message
    assert res.exit_code == 3 and res.steps == 3
    log = _read(b.log)
    assert log.stop["reason"] == "servo_error" and word in log.stop["message"]
    assert log.logs[-1]["level"] == 4 and log.logs[-1]["message"].startswith("stop: servo_error: servo 'index'")


# ----------------------------------------------------------------------------- pose faults


def test_pose_stream_that_stalls_trips_the_watchdog(bench):
    b = bench(safety={"watchdog_ms": 200.0})
    state = {}

    def stall(rec):
        if rec.k == 2:
            b.rig.stall = True
            state["t"] = time.monotonic()

    res = b.run(on_step=stall)
    assert res.reason == "watchdog_pose"
    assert "no valid pose for" in res.message
    silent_ms = float(res.message.split("no valid pose for ")[1].split(" ms")[0])
    assert 200 <= silent_ms < 200 + 100
    assert time.monotonic() - state["t"] < 0.2 + 0.25
    goals = b.emu.goals()
    assert goals == _ticks_of(b.hand, res.held)  # held
    # on_step(k) runs once the pose of step k+1 is in: step 3 was commanded, its outcome never observed
    assert res.steps == 3 and len(b.rig.follower.actions) == 4


def test_nan_poses_are_rejected_and_trip_the_watchdog(bench):
    b = bench(safety={"watchdog_ms": 200.0})

    def nan(rec):
        if rec.k == 1:
            b.rig.nan = True

    res = b.run(on_step=nan)
    assert res.reason == "watchdog_pose"
    assert "pose rejected (non_finite)" in res.message
    log = _read(b.log)
    assert "pose_non_finite" in {f["kind"] for f in log.faults}
    assert all(all(v is not None for v in o["pose"]) for o in log.observations)  # no NaN reached the planner


def test_pose_jumps_are_rejected(bench):
    b = bench(safety={"watchdog_ms": 200.0})

    def jump(rec):
        if rec.k == 1:
            b.rig.jump = 30.0

    res = b.run(on_step=jump)
    assert res.reason == "watchdog_pose"
    assert "pose rejected (jump)" in res.message and "limit 10°" in res.message
    assert res.steps == 2  # step 2 was commanded from the last good pose; its outcome jumped


def test_stale_poses_are_rejected(bench):
    from postgrasp.hardware.pose import UdpPoseSender

    b = bench(safety={"watchdog_ms": 200.0})
    b.rig.stall = True
    old = UdpPoseSender("127.0.0.1", b.udp)
    import threading

    stop = threading.Event()

    def stale():
        while not stop.wait(0.01):
            old.send([0.0, 0.0], stamp=time.time() - 5.0)

    t = threading.Thread(target=stale, daemon=True)
    t.start()
    try:
        res = b.run()
    finally:
        stop.set()
        t.join(1)
        old.close()
    assert res.reason == "watchdog_pose" and "pose rejected (stale)" in res.message
    assert res.steps == 0 and b.emu.goal_log[-1:] == b.emu.goal_log[-1:]


# ----------------------------------------------------------------------------- deadline, signals, simulation


def test_decision_deadline(bench):
    import postgrasp as pg

    b = bench(safety={"decision_deadline_ms": 1e-6, "max_deadline_misses": 2})
    res = b.run(planner=pg.Planner(b.hand.planner, horizon=8))  # anytime: not even its incumbent in time
    assert res.reason == "deadline" and "2 consecutive plans missed" in res.message, res.message
    assert res.steps == 0
    assert b.rig.follower.actions == []  # a late plan is never executed


def test_a_plan_stopped_at_the_deadline_is_executed_and_counted(bench, monkeypatch):
    import postgrasp as pg

    from postgrasp.loop import PlannerPolicy

    b = bench(safety={"decision_deadline_ms": 20.0, "max_deadline_misses": 20})
    planner = pg.Planner(b.hand.planner, horizon=6)  # an anytime search (hybrid)
    incumbent = planner.model.incumbent
    # as if every deadline passed just after the greedy sequence was found: each search stops there
    monkeypatch.setattr(planner.model, "incumbent", lambda *a, **k: incumbent(*a[:6]))
    res = b.run(policy=PlannerPolicy(planner, margins=False, deadline_ms=1e-6))
    assert res.reason in ("success", "max_steps"), res.message
    assert res.steps > 0 and len(b.rig.follower.actions) == res.steps
    # executed: each within the runtime's deadline + tolerance (a later plan, the process preempted, is a miss)
    assert res.deadline_hits == res.steps
    assert all(r.latency * 1000 <= 20.0 + DEADLINE_TOLERANCE_MS for r in res.records if r.executed)
    assert all(not r.plan.optimal and r.plan.gap >= 0 for r in res.records if r.plan is not None)
    assert any("gap" in msg for _, kind, msg in res.faults if kind == "deadline_hit")


def test_sigint_in_process_holds_and_exits(bench):
    import os
    import signal

    b = bench()
    before = signal.getsignal(signal.SIGINT)  # the default handler; ignored when the tests run in the background

    def interrupt(rec):
        if rec.k == 2:
            os.kill(os.getpid(), signal.SIGINT)

    res = b.run(on_step=interrupt)
    assert res.reason == "interrupted" and res.exit_code == 130
    assert "SIGINT received" in res.message
    assert b.emu.goals() == _ticks_of(b.hand, res.held)
    assert signal.getsignal(signal.SIGINT) is before  # restored


def test_plant_backend_runs_the_same_loop(tmp_path):
    data = example_hand_dict("/dev/null", 0)
    data["motors"] = {"backend": "plant"}
    data["pose_source"] = {"kind": "plant"}
    hand = hand_config_from_dict(data)
    backend, source, follower = make_io(hand)
    res = Runtime(hand, backend, source).run()
    assert res.reason == "success"
    assert follower.actions == res.episode.actions.tolist()


def test_a_bus_that_does_not_answer_at_start_is_a_comm_error(bench):
    b = bench()
    b.emu.silent.add(4)
    res = b.run()
    assert res.reason == "comm_error" and res.exit_code == 3
    assert "pinging servo 'ring' (id 4)" in res.message
    assert b.emu.torque_log == [] and b.emu.goal_log == []


def test_hang_guard_is_active():
    import signal

    assert signal.getsignal(signal.SIGALRM).__name__ == "expire"
