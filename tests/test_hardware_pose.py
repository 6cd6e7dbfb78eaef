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
from postgrasp.hardware.pose import PoseValidator, UdpPoseSender, UdpPoseSource, sign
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


# ----------------------------------------------------------------------------- who may send, and what (issue 19)


def _open_source(**kw):
    src = UdpPoseSource("127.0.0.1", 0, kw.pop("validator", None) or _v(), **kw)
    src.open()
    return src


def _rejected(src, n, timeout=1.0) -> list:
    """The next ``n`` rejections of ``src`` (waiting up to ``timeout``)."""
    out: list = []
    end = time.monotonic() + timeout
    while len(out) < n and time.monotonic() < end:
        out += src.rejections()
        time.sleep(0.005)
    return out


def _accepted(src, after, timeout=1.0):
    return src.wait(after, time.monotonic() + timeout)


def test_a_sender_not_allowed_never_reaches_the_planner():
    """127.0.0.2 is loopback too, but not the configured sender: rejected as ``sender``, counted."""
    src = _open_source()
    try:
        spoof = UdpPoseSender(*src.address, bind=("127.0.0.2", 0))
        t0 = time.monotonic()
        spoof.send([15.0, -8.0])
        rej = _rejected(src, 1)
        assert [r.reason for r in rej] == ["sender"] and "127.0.0.2:" in rej[0].detail
        assert src.latest() is None and src.stream is None and src.validator.rejected["sender"] == 1
        tx = UdpPoseSender(*src.address)
        tx.send([1.0, 2.0])
        assert _accepted(src, t0).pose.tolist() == [1.0, 2.0] and src.stream[0] == "127.0.0.1"
        spoof.send([15.0, -8.0])
        assert [r.reason for r in _rejected(src, 1)] == ["sender"] and src.latest().pose.tolist() == [1.0, 2.0]
        spoof.close()
        tx.close()
    finally:
        src.close()


def test_a_host_port_sender_allows_that_port_only():
    port = free_udp_port()
    src = _open_source(senders=[f"localhost:{port}"])
    try:
        assert src.senders == (f"127.0.0.1:{port}",)
        other = UdpPoseSender(*src.address)
        other.send([1.0, 2.0])
        assert [r.reason for r in _rejected(src, 1)] == ["sender"]
        tx = UdpPoseSender(*src.address, bind=("127.0.0.1", port))
        t0 = time.monotonic()
        tx.send([1.0, 2.0])
        assert _accepted(src, t0) is not None and src.stream == ("127.0.0.1", port)
        other.close()
        tx.close()
    finally:
        src.close()


def test_a_second_stream_ends_the_use_of_both():
    """A forgotten twin on the same port: from its first datagram on, no pose of either stream is used."""
    src = _open_source()
    try:
        real, twin = UdpPoseSender(*src.address), UdpPoseSender(*src.address)
        t0 = time.monotonic()
        real.send([1.0, 2.0])
        assert _accepted(src, t0) is not None
        twin.send([1.1, 2.0])  # plausible, no jump: it is the second sender that gives it away
        rej = _rejected(src, 1)
        assert [r.reason for r in rej] == ["second_stream"] and "no pose from either is used" in rej[0].detail
        assert src.latest() is None and src.conflict is not None
        t1 = time.monotonic()
        real.send([1.0, 2.0])
        assert _accepted(src, t1, timeout=0.2) is None
        assert [r.reason for r in _rejected(src, 1)] == ["second_stream"]
        real.close()
        twin.close()
    finally:
        src.close()


KEY = b"0123456789abcdef0123456789abcdef"


def test_with_a_key_only_signed_datagrams_count():
    src = _open_source(key=KEY)
    try:
        signed = UdpPoseSender(*src.address, key=KEY)
        t0 = time.monotonic()
        signed.send([1.0, 2.0])
        assert _accepted(src, t0).pose.tolist() == [1.0, 2.0]
        # the same address and port: a spoofed pose, unsigned, wrongly signed, tampered
        payload = json.dumps({"pose": [5.0, -3.0], "stamp": time.time()}).encode()
        good = sign(payload, KEY)
        for data in (payload, sign(payload, b"another key of 32 bytes, wrong!!"), good.replace(b"5.0", b"6.0"),
                     payload + b"\n" + b"0" * 64):
            signed.sock.sendto(data, src.address)
        rej = _rejected(src, 4)
        assert [r.reason for r in rej] == ["auth"] * 4, rej
        assert src.latest().pose.tolist() == [1.0, 2.0] and src.conflict is None
        t1 = time.monotonic()
        signed.sock.sendto(good, src.address)
        assert _accepted(src, t1).pose.tolist() == [5.0, -3.0]
        signed.close()
    finally:
        src.close()


def test_unsigned_datagrams_from_another_port_do_not_count_as_a_second_stream():
    """Without the key, a datagram cannot claim the stream nor end it."""
    src = _open_source(key=KEY)
    try:
        signed, intruder = UdpPoseSender(*src.address, key=KEY), UdpPoseSender(*src.address)
        t0 = time.monotonic()
        signed.send([1.0, 2.0])
        assert _accepted(src, t0) is not None
        intruder.send([1.0, 2.0])
        assert [r.reason for r in _rejected(src, 1)] == ["auth"] and src.conflict is None
        signed.close()
        intruder.close()
    finally:
        src.close()


@pytest.mark.parametrize("pose,stamp", [
    ({"tilt": 1.0, "rotation": 2.0}, None),
    ([True, False], None),
    (["1.5", "2"], None),
    ([1.0, 2.0], "now"),
    ([1.0, 2.0], True),
    ([10 ** 400, 0], None),
    ([[1.0], [2.0]], None),
    (np.array([True, False]), None),
])
def test_poses_and_stamps_must_be_numbers(pose, stamp):
    v = _v()
    with pytest.raises(PoseRejected) as e:
        v.check(pose, time.time() if stamp is None else stamp)
    assert e.value.reason == "malformed" and v.accepted == 0


@pytest.mark.parametrize("data", [
    b"[" * 1000,
    b'{"pose": [' + b"9" * 400 + b', 0], "stamp": %d}',
    b'{"pose": [' + b"9" * 5000 + b', 0], "stamp": %d}',
    b'{"pose": [1, 2], "stamp": %d, "pad": "' + b"x" * 5000 + b'"}',
    b'{"pose": [[1], [2]], "stamp": %d}',
    b'{"pose": {"a": 1}, "stamp": %d}',
    b'{"pose": [true, false], "stamp": %d}',
    b'{"pose": ["1.5", "2"], "stamp": %d}',
    b'{"pose": [1, 2], "stamp": "%d"}',
    b'{"pose": [1, 2], "stamp": true}',
    b'{"pose": [1, 2], "stamp": %d, "extra": 1}',
    b'{"pose": [1, 2], "stamp": 1e999999}',
    b"\xff\xfe",
])
def test_hostile_datagrams_are_rejected_and_the_stream_goes_on(data):
    src = _open_source()
    try:
        tx = UdpPoseSender(*src.address)
        if b"%d" in data:
            data = data.replace(b"%d", str(int(time.time())).encode())
        tx.send_raw(data)
        rej = _rejected(src, 1)
        assert len(rej) == 1 and rej[0].reason in {"malformed", "non_finite"}, rej
        t0 = time.monotonic()
        tx.send([1.0, 2.0])  # the thread survived it
        assert _accepted(src, t0).pose.tolist() == [1.0, 2.0] and src._thread.is_alive()
        tx.close()
    finally:
        src.close()


def test_stamps_must_increase_and_a_replay_200_ms_late_is_rejected():
    src = _open_source()
    try:
        tx = UdpPoseSender(*src.address)
        t0 = time.monotonic()
        first = json.dumps({"pose": [1.0, 2.0], "stamp": time.time()}).encode()
        tx.send_raw(first)
        assert _accepted(src, t0) is not None
        now, t1 = time.time(), time.monotonic()
        tx.send([1.1, 2.0], stamp=now)
        assert _accepted(src, t1).pose.tolist() == [1.1, 2.0]
        tx.send([1.2, 2.0], stamp=now - 0.010)  # backwards, though only 10 ms old
        time.sleep(0.2)
        tx.send_raw(first)  # the first datagram again, 200 ms late (max_age 250 ms)
        rej = _rejected(src, 2)
        assert [r.reason for r in rej] == ["replay", "replay"], rej
        assert src.latest().pose.tolist() == [1.1, 2.0]
        tx.close()
    finally:
        src.close()


def test_the_sender_and_key_keys_of_the_hand_config(tmp_path):
    from postgrasp.errors import ConfigError

    def load(**ps):
        return hand_config_from_dict(example_hand_dict("/dev/null", 9870, pose_source=ps), base=tmp_path)

    assert load().pose_source.senders == () and load().pose_source.allowed_senders == ("127.0.0.1",)
    assert load(host="0.0.0.0").pose_source.allowed_senders == ("127.0.0.1",)
    assert load(senders=["localhost", "10.0.0.7:5005"]).pose_source.senders == ("127.0.0.1", "10.0.0.7:5005")
    (tmp_path / "pose.key").write_bytes(KEY + b"\n")
    hand = load(key_file="pose.key")
    assert hand.pose_source.key_file == str(tmp_path / "pose.key")
    _b, source, _f = make_io(hand)
    assert source.key == KEY and source.senders == ("127.0.0.1",)
    (tmp_path / "short.key").write_bytes(b"secret")
    for ps, field, needle in [({"senders": []}, "pose_source.senders", "non-empty"),
                              ({"senders": "127.0.0.1"}, "pose_source.senders", "non-empty"),
                              ({"senders": [7]}, "pose_source.senders", "host:port"),
                              ({"senders": ["127.0.0.1:0"]}, "pose_source.senders", "valid port"),
                              ({"senders": ["no-such-host.invalid"]}, "pose_source.senders", "does not resolve"),
                              ({"key_file": "missing.key"}, "pose_source.key_file", "cannot be read"),
                              ({"key_file": "short.key"}, "pose_source.key_file", "at least 16")]:
        with pytest.raises(ConfigError) as e:
            load(**ps)
        assert e.value.field == field and needle in str(e.value), str(e.value)


@pytest.mark.parametrize("ps, needle", [
    ({"senders": ["127.0.0.1:99999"]}, "pose_source.senders = '127.0.0.1:99999'"),
    ({"key_file": "nope.key"}, "pose_source.key_file"),
])
def test_a_bad_sender_or_key_is_one_line_exit_2_before_any_io(tmp_path, capsys, ps, needle):
    from servo_emulator import toml_dumps

    from postgrasp.cli import main

    path = tmp_path / "hand.toml"
    path.write_text(toml_dumps(example_hand_dict("/dev/null", free_udp_port(), pose_source=ps)))
    assert main(["hand", "check", "--config", str(path)]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and len(cap.err.strip().splitlines()) == 1 and needle in cap.err, cap.err
