"""Pose sources and reading validation; the loop-level safety property under a hostile pose stream."""

from __future__ import annotations

import json
import math
import threading
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from extras import needs, require
from servo_emulator import ServoEmulator, example_hand_dict, free_udp_port, start_positions
from servo_emulator import hang_guard  # noqa: F401 (autouse)

from postgrasp.hardware import PoseRejected
from postgrasp.hardware.config import hand_config_from_dict
from postgrasp.hardware.pose import PoseValidator, UdpPoseSender, UdpPoseSource
from postgrasp.hardware.runtime import Runtime, make_io


def _v(**kw):
    return PoseValidator(2, kw.pop("max_age_s", 0.25), kw.pop("max_jump_deg", 10.0), **kw)


def test_validator_accepts_good_readings():
    v = _v()
    out = v.check([1.0, 2.0], time.time())
    assert out.dtype == float and out.tolist() == [1.0, 2.0] and v.accepted == 1


@pytest.mark.parametrize(
    "pose,age,reason",
    [
        ([float("nan"), 0.0], 0.0, "non_finite"),
        ([0.0, float("inf")], 0.0, "non_finite"),
        ([0.0, 0.0], 1.0, "stale"),
        ([0.0, 0.0], -1.0, "stale"),
        ([0.0], 0.0, "malformed"),
        ("12", 0.0, "malformed"),
        ([0.0, "x"], 0.0, "malformed"),
        ([0.0, 1e308], 0.0, "out_of_range"),
        ([-180.5, 0.0], 0.0, "out_of_range"),
    ],
)
def test_validator_rejects(pose, age, reason):
    v = _v()
    with pytest.raises(PoseRejected) as e:
        v.check(pose, time.time() - age)
    assert e.value.reason == reason and v.rejected[reason] == 1 and v.accepted == 0


def test_validator_rejects_jumps_from_the_last_accepted():
    v = _v(max_jump_deg=5.0)
    v.check([0.0, 0.0], time.time())
    with pytest.raises(PoseRejected, match=r"jump.*6.00° from the last accepted \[0.0, 0.0\] \(limit 5°\)"):
        v.check([6.0, 0.0], time.time())
    v.check([4.0, -4.0], time.time())  # still relative to [0, 0]
    with pytest.raises(PoseRejected):
        v.check([10.0, -4.0], time.time())


def test_non_finite_stamp_is_rejected():
    with pytest.raises(PoseRejected, match="non_finite"):
        _v().check([0.0, 0.0], float("nan"))


def test_udp_source_receives_validates_and_waits():
    src = UdpPoseSource("127.0.0.1", 0, _v())
    src.open()
    try:
        tx = UdpPoseSender(*src.address)
        t0 = time.monotonic()
        assert src.wait(t0, time.monotonic() + 0.05) is None
        tx.send([1.0, 2.0])
        r = src.wait(t0, time.monotonic() + 1.0)
        assert r is not None and r.pose.tolist() == [1.0, 2.0] and r.received > t0
        # Garbage, NaN (as JSON NaN), a missing key: each rejected with its reason, nothing accepted.
        tx.send_raw(b"{not json")
        tx.send_raw(json.dumps({"pose": [1.0, 2.0]}).encode())
        tx.send_raw(b'{"pose": [NaN, 0], "stamp": %f}' % time.time())
        tx.send([1.5, 2.5], stamp=time.time() - 10)
        deadline = time.monotonic() + 1.0
        reasons: list[str] = []
        while len(reasons) < 4 and time.monotonic() < deadline:
            reasons += [r.reason for r in src.rejections()]
            time.sleep(0.005)
        assert sorted(reasons) == ["malformed", "malformed", "non_finite", "stale"]
        assert src.latest().pose.tolist() == [1.0, 2.0]
        tx.close()
    finally:
        src.close()


def test_udp_source_port_in_use_is_a_config_error():
    from postgrasp.errors import ConfigError

    a = UdpPoseSource("127.0.0.1", 0, _v())
    a.open()
    try:
        b = UdpPoseSource("127.0.0.1", a.address[1], _v())
        with pytest.raises(ConfigError, match="pose_source.port"):
            b.open()
    finally:
        a.close()


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=3),
                          st.one_of(st.floats(min_value=-1e3, max_value=1e3), st.sampled_from([math.nan, math.inf]))),
                max_size=20))
def test_validator_never_lets_a_bad_reading_through(readings):
    v = _v()
    now = time.time()
    last = None
    for pose, age in readings:
        try:
            out = v.check(pose, now - age)
        except PoseRejected:
            continue
        assert out.shape == (2,) and np.all(np.isfinite(out)) and np.all(np.abs(out) <= 180)
        assert math.isfinite(age) and abs(age) <= 0.25 + 1.0  # the clock moved a little meanwhile
        if last is not None:
            assert np.max(np.abs(out - last)) <= 10.0
        last = out


# ----------------------------------------------------------------------------- the loop-level property


_pose_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-400, max_value=400),
    st.sampled_from([0.0, 89.9, -1e308, 1e308]),
)


@pytest.fixture(scope="module")
def loop_bench():
    require("dynamixel")
    emu = ServoEmulator([1, 2, 3, 4, 5], seed=1).start()
    yield emu
    emu.stop()


@pytest.mark.slow
@needs.dynamixel
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(stream=st.lists(st.lists(_pose_values, min_size=2, max_size=2), min_size=1, max_size=12),
       target=st.lists(st.floats(min_value=-60, max_value=60), min_size=2, max_size=2))
def test_whatever_the_pose_stream_sends_no_goal_leaves_the_range(loop_bench, stream, target):
    """The servos are driven by the real loop while the UDP stream sends anything at all
    (NaN, inf, huge values, jumps): every goal on the bus stays in each servo's range, and
    every goal maps to references inside the motor range [0, 90]°."""
    emu = loop_bench
    udp = free_udp_port()
    data = example_hand_dict(emu.port, udp, runtime={"wait": "period", "period_ms": 1.0, "max_steps": 12},
                             safety={"watchdog_ms": 250.0},
                             pose_source={"max_jump_deg": 45.0, "max_age_ms": 1000.0})  # the widest jump check
    hand = hand_config_from_dict(data)
    with emu.lock:
        for sid, t in start_positions(hand).items():
            s = emu.servos[sid]
            s._put(64, 1, 0)
            s._put(116, 4, t)
            s.position = float(t)
            s._sync_present()
        emu.goal_log.clear()
    tx = UdpPoseSender("127.0.0.1", udp)
    stop = threading.Event()

    def hostile():
        i = 0
        while not stop.wait(0.002):
            tx.send_raw(json.dumps({"pose": stream[i % len(stream)], "stamp": time.time()}).encode())
            i += 1

    th = threading.Thread(target=hostile, daemon=True)
    th.start()
    try:
        backend, source, _ = make_io(hand)
        res = Runtime(hand, backend, source, target=target, signals=False).run()
    finally:
        stop.set()
        th.join(1)
        tx.close()
    # Any of these is a safe outcome (a loaded machine may miss a servo status within the watchdog);
    # the property under test is the bus below.
    assert res.reason in {"success", "max_steps", "watchdog_pose", "watchdog_servo", "infeasible"}, res.message
    lim = {s.id: s for s in hand.servos}
    for sid, goal in emu.goal_log:
        s = lim[sid]
        assert s.min_ticks <= goal <= s.max_ticks
        assert -0.05 <= s.ticks_to_deg(goal) <= 90.05
