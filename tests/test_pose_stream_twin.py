"""The pose stream's rules in the loop, on the twin (emulated servos, the real dynamixel-sdk, real UDP):
a delayed stream, a stream too late to be valid, stale poses, a second stream, spoofed poses, a key."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from extras import require
from servo_emulator import (
    Rig,
    ServoEmulator,
    example_hand_dict,
    free_udp_port,
    hang_guard,  # noqa: F401 (autouse)
    start_positions,
    toml_dumps,
)

from postgrasp.hardware.config import hand_config_from_dict
from postgrasp.hardware.link import Link
from postgrasp.hardware.pose import UdpPoseSender
from postgrasp.hardware.runtime import Runtime, make_io
from postgrasp.loop import Stop
from postgrasp.plants import TablePlant

KEY = b"a shared key of thirty-two bytes"


class TiltTwin:
    """The table twin of the paper's tilt problem, streaming with ``delay_s``; ``run()`` runs one episode."""

    def __init__(self, tmp_path, delay_s=0.0, key=False, **sections):
        require("dynamixel")
        self.udp = free_udp_port()
        self.emu = ServoEmulator([1, 2, 3, 4, 5])
        self.data = example_hand_dict(self.emu.port, self.udp, **sections)
        self.data["planner"] = {"preset": "paper-tilt"}
        self.data["runtime"]["target"] = [15.0]
        if key:
            (tmp_path / "pose.key").write_bytes(KEY)
            self.data["pose_source"]["key_file"] = "pose.key"
        self.path = tmp_path / "hand.toml"
        self.path.write_text(toml_dumps(self.data))
        self.hand = hand_config_from_dict(self.data, base=tmp_path)
        self.emu.place(start_positions(self.hand))  # the servos at the grasp references
        self.emu.start()
        self.twin = Rig(self.hand, self.emu, TablePlant(self.hand.planner, seed=0), self.udp, delay_s=delay_s).start()
        self.true_tilt: list[float] = []
        self.tmp = tmp_path

    def run(self, on_step=None, log=None):
        def step(rec):
            self.true_tilt.append(float(self.twin.follower.pose[0]))
            if on_step is not None:
                on_step(rec)

        backend, source, _ = make_io(self.hand)
        rt = Runtime(self.hand, backend, source, signals=False, on_step=step)
        if log is not None:
            from postgrasp.io.mcap import EpisodeLogger

            rt.logger = EpisodeLogger(log, self.hand.planner, rt.target, source="run", hand=self.data,
                                      max_steps=rt.max_steps)
        return rt.run()

    def close(self):
        self.twin.stop()
        self.emu.stop()


@pytest.fixture
def tilt_twin(tmp_path):
    made = []

    def make(**kw):
        t = TiltTwin(tmp_path, **kw)
        made.append(t)
        return t

    yield make
    for t in made:
        t.close()


def test_a_stream_delayed_150_ms_plans_on_poses_measured_after_the_motion(tilt_twin):
    """Before: the loop planned on poses from before the last motion (max tilt 26-30° for 15°, 19-25 steps)."""
    t = tilt_twin(delay_s=0.15)
    res = t.run()
    assert res.reason == "success", res.message
    assert max(t.true_tilt) < 16.0 and res.steps <= 13, (t.true_tilt, res.steps)
    waits = [r.timings["pose_wait"] for r in res.records if "pose_wait" in r.timings]
    assert len(waits) >= res.steps - 1
    assert np.median(waits) >= 140.0  # each step waited for a measurement after its motion


def test_a_stream_delayed_more_than_max_age_never_gives_a_pose(tilt_twin):
    t = tilt_twin(delay_s=0.3, safety={"watchdog_ms": 300.0})
    before = dict(t.emu.goals())
    t0 = time.monotonic()
    res = t.run()
    assert res.reason == "watchdog_pose" and res.steps == 0 and "stale" in res.message, res.message
    assert time.monotonic() - t0 < 3.0 and t.emu.goals() == before  # nothing moved


def _link(udp, **sections):
    hand = hand_config_from_dict(example_hand_dict("/dev/null", udp, motors={"backend": "plant"}, **sections))
    backend, source, _ = make_io(hand)
    source.open()
    backend.open()
    faults: list[str] = []
    return Link(hand, backend, source, lambda kind, msg, step=None: faults.append(kind), lambda: None), faults


def test_a_pose_older_than_max_age_when_used_is_not_planned_on():
    udp = free_udp_port()
    link, _ = _link(udp, safety={"watchdog_ms": 300.0}, pose_source={"max_age_ms": 100.0})
    tx = UdpPoseSender("127.0.0.1", udp)
    try:
        tx.send([1.0, 2.0])
        assert link.pose(-1.0, {}).tolist() == [1.0, 2.0]  # fresh
        time.sleep(0.15)  # the stream stopped: the last pose is 150 ms old now
        t0 = time.monotonic()
        with pytest.raises(Stop) as e:
            link.pose(-1.0, {})
        assert e.value.reason == "watchdog_pose" and time.monotonic() - t0 < 0.3
        tx.send([1.5, 2.0])
        link.last_pose = time.monotonic()
        assert link.pose(-1.0, {}).tolist() == [1.5, 2.0]
    finally:
        tx.close()
        link.source.close()


def test_after_a_motion_only_a_pose_measured_after_it_is_used():
    udp = free_udp_port()
    link, _ = _link(udp)
    tx = UdpPoseSender("127.0.0.1", udp)
    try:
        settled = time.monotonic()
        tx.send([1.0, 2.0], stamp=time.time() - 0.05)  # arrives after the settle, measured before it
        later = threading.Timer(0.1, lambda: tx.send([1.5, 2.0]))
        later.start()
        t0 = time.monotonic()
        assert link.pose(settled, {}).tolist() == [1.5, 2.0] and time.monotonic() - t0 >= 0.09
        later.join()
    finally:
        tx.close()
        link.source.close()


def _second_stream(port, start: threading.Event, stop: threading.Event, **kw):
    """A forgotten twin: a plausible constant pose to the same port from another sender, every 10 ms."""
    tx = UdpPoseSender("127.0.0.1", port, **kw)

    def send():
        start.wait()
        while True:
            tx.send([0.5])
            if stop.wait(0.01):
                break
        tx.close()

    th = threading.Thread(target=send, daemon=True)
    th.start()
    return th


def test_a_second_stream_stops_the_run_and_it_never_plans_on_the_mix(tilt_twin, tmp_path):
    require("mcap")
    from postgrasp.io.mcap import read_log

    t = tilt_twin()
    start, stop = threading.Event(), threading.Event()
    th = _second_stream(t.udp, start, stop)
    at: list[int] = []

    def on_step(rec):
        if rec.k == 3:
            at.append(len(t.emu.goal_log))
            start.set()

    try:
        res = t.run(on_step=on_step, log=tmp_path / "run.mcap")
    finally:
        stop.set()
        th.join(1)
    assert res.reason == "pose_conflict" and "a second stream from" in res.message, res.message
    assert res.exit_code == 3
    assert res.steps == 4  # steps 0-3, recorded before the second stream began; none after it
    assert all(abs(r.pose[0] - 0.5) > 1e-9 for r in res.records)  # none of its poses
    log = read_log(tmp_path / "run.mcap")
    assert log.stop["reason"] == "pose_conflict"
    assert any(f.get("kind") == "pose_second_stream" for f in log.faults)


def test_hand_check_fails_on_a_second_stream_and_on_a_spoofed_unsigned_pose(tilt_twin, tmp_path, capsys):
    from postgrasp.cli import main

    t = tilt_twin()
    assert main(["hand", "check", "--config", str(t.path), "--listen", "0.3"]) == 0
    out = capsys.readouterr().out
    assert "from 127.0.0.1:" in out and "rejected: none" in out, out
    start, stop = threading.Event(), threading.Event()
    start.set()
    th = _second_stream(t.udp, start, stop)
    try:
        assert main(["hand", "check", "--config", str(t.path), "--listen", "0.3"]) == 3
    finally:
        stop.set()
        th.join(1)
    err = capsys.readouterr().err
    assert "pose source: second_stream x" in err and "stop the other sender" in err, err


def test_with_a_key_the_twin_signs_and_a_spoofer_on_the_same_host_is_ignored(tilt_twin, capsys):
    from postgrasp.cli import main

    t = tilt_twin(key=True)
    start, stop = threading.Event(), threading.Event()
    th = _second_stream(t.udp, start, stop)  # unsigned, 127.0.0.1: allowed address, no key
    try:
        start.set()
        assert main(["hand", "check", "--config", str(t.path), "--listen", "0.3"]) == 3
        assert "pose source: auth x" in capsys.readouterr().err
        res = t.run()
    finally:
        stop.set()
        th.join(1)
    assert res.reason == "success" and res.steps >= 5, res.message
    assert any(kind == "pose_auth" for _, kind, _ in res.faults)


def test_a_spoofed_pose_at_the_target_from_another_address_is_not_success(tilt_twin):
    """Before: "success after 0 steps". Now the spoofer's datagrams are counted and ignored."""
    t = tilt_twin()
    stop = threading.Event()
    tx = UdpPoseSender("127.0.0.1", t.udp, bind=("127.0.0.2", 0))

    def spoof():
        while not stop.wait(0.005):
            tx.send([15.0])

    th = threading.Thread(target=spoof, daemon=True)
    th.start()
    try:
        res = t.run()
    finally:
        stop.set()
        th.join(1)
        tx.close()
    assert res.reason == "success" and res.steps >= 5, res.message
    assert any(kind == "pose_sender" for _, kind, _ in res.faults)


def test_postgrasp_twin_signs_with_the_hand_configs_key(tmp_path):
    """``postgrasp twin`` (its own process) reads the key_file of its hand config; hand check (its own
    process) accepts its stream, and refuses it with another key."""
    import subprocess
    import sys

    from servo_emulator import TwinProcess

    (tmp_path / "pose.key").write_bytes(KEY + b"\n")
    data = example_hand_dict("/dev/null", free_udp_port(), pose_source={"key_file": "pose.key"})
    with TwinProcess(tmp_path, data) as twin:
        def check():
            return subprocess.run([sys.executable, "-m", "postgrasp", "hand", "check", "--config", twin.hand_path,
                                   "--listen", "0.5"], capture_output=True, text=True, timeout=60)

        r = check()
        assert r.returncode == 0 and "rejected: none" in r.stdout, r.stdout + r.stderr
        (tmp_path / "pose.key").write_bytes(b"another key, also thirty-two b.")
        r = check()
        assert r.returncode == 3 and "pose source: auth x" in r.stderr, r.stdout + r.stderr
