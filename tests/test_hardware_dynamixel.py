"""The Dynamixel backend on the real dynamixel-sdk, against the Protocol 2.0 emulator."""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("dynamixel_sdk")

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from servo_emulator import (  # noqa: E402
    hang_guard,  # noqa: F401 (autouse)
    ADDR_CURRENT_LIMIT,
    ADDR_GOAL_CURRENT,
    ADDR_MAX_POS,
    ADDR_MIN_POS,
    ADDR_OPERATING_MODE,
    ServoEmulator,
    crc16,
    example_hand_dict,
    packet,
    start_positions,
    stuff,
    unstuff,
)

from postgrasp.hardware import HardwareError, MotorCommError  # noqa: E402
from postgrasp.hardware.config import hand_config_from_dict  # noqa: E402
from postgrasp.hardware.dynamixel import DynamixelBackend  # noqa: E402

IDS = [1, 2, 3, 4, 5]


@pytest.fixture
def emu():
    e = ServoEmulator(IDS, seed=11)
    yield e
    e.stop()


def _hand(emu, **sections):
    hand = hand_config_from_dict(example_hand_dict(emu.port, 9, **sections))
    emu.place(start_positions(hand))
    return hand


@pytest.fixture
def backend(emu):
    hand = _hand(emu)
    emu.start()
    b = DynamixelBackend(hand.motors)
    yield b, hand
    b.close(None)


# ----------------------------------------------------------------------------- the emulator's protocol


def test_crc_matches_the_sdk():
    import dynamixel_sdk as sdk

    ph = sdk.PacketHandler(2.0)
    data = bytes(range(0, 250, 7))
    assert crc16(data) == ph.updateCRC(0, list(data), len(data))
    # The ROBOTIS manual's example: ping of ID 1 has CRC 0x4E19.
    assert packet(1, 1, b"")[-2:] == bytes([0x19, 0x4E])


def test_byte_stuffing_round_trip():
    raw = bytes([3, 0xFF, 0xFF, 0xFD, 0x01, 0xFF, 0xFF, 0xFD])
    s = stuff(raw)
    assert s.count(0xFD) == 4 and unstuff(s) == raw


# ----------------------------------------------------------------------------- backend


def test_open_configures_current_based_position_mode(backend, emu):
    b, hand = backend
    st = b.open()
    for s in hand.servos:
        srv = emu.servos[s.id]
        assert srv.get(ADDR_OPERATING_MODE, 1) == 5
        assert srv.get(ADDR_CURRENT_LIMIT, 2) == round(300 / 2.69)
        assert srv.get(ADDR_GOAL_CURRENT, 2) == round(300 / 2.69)
        assert (srv.get(ADDR_MIN_POS, 4), srv.get(ADDR_MAX_POS, 4)) == (s.min_ticks, s.max_ticks)
    np.testing.assert_allclose(st.positions, 45.0)
    assert st.errors == (0,) * 5
    assert emu.torque_log == []  # open never touches torque


def test_enable_command_and_read_in_degrees(backend, emu):
    b, hand = backend
    b.open()
    refs = np.array([48.0, 42.0, 45.0, 45.0, 45.0])
    b.enable(np.full(5, 45.0))
    assert all(emu.torques().values())
    ticks = b.command(refs)
    assert ticks == hand.refs_to_ticks(refs)
    assert ticks[1] == round(3072 - 42 / 0.087890625)  # index is mirrored (direction -1)
    time.sleep(0.02)
    st = b.read()
    np.testing.assert_allclose(st.positions, refs, atol=0.05)
    np.testing.assert_allclose(st.goals, refs, atol=0.05)
    assert list(st.goal_ticks) == ticks
    assert np.all(st.currents > 0)


def test_one_sync_write_and_one_sync_read_per_step(backend, emu):
    b, _ = backend
    b.open()
    rx = emu.counts["rx"]
    b.command(np.full(5, 45.0))
    b.read()
    assert emu.counts["rx"] - rx == 2


def test_reads_survive_corrupted_and_lost_packets(backend, emu):
    b, _ = backend
    b.open()
    emu.corrupt = 0.05
    emu.loss = 0.03
    for _ in range(30):
        b.read()
    assert b.retries_total > 0 and emu.counts["corrupted"] + emu.counts["lost"] > 0
    emu.loss = 0.5  # so bad that reconnections happen: the new port must carry on
    with pytest.raises(MotorCommError):
        for _ in range(50):
            b.read()
            b.command(np.full(5, 45.0))
    emu.loss = emu.corrupt = 0.0
    assert b.reconnects > 0
    b.command(np.full(5, 46.0))
    b.read()
    assert emu.goals()[1] == 1024 + round(46 / 0.087890625)


def test_silent_servo_raises_after_bounded_retries(backend, emu):
    b, _ = backend
    b.open()
    before = b.reconnects  # a loaded machine may have made open() reconnect once already
    emu.silent.add(4)
    t0 = time.monotonic()
    with pytest.raises(MotorCommError, match=r"sync read\) failed after 9 attempts \(2 retries, 2 reconnections\)"):
        b.read()
    assert time.monotonic() - t0 < 1.0
    assert b.reconnects - before == 2
    emu.silent.clear()
    b.read()  # the reconnected port works


def test_read_deadline_bounds_the_retries(backend, emu):
    b, _ = backend
    b.open()
    emu.silent.add(1)
    t0 = time.monotonic()
    with pytest.raises(MotorCommError):
        b.read(deadline=time.monotonic() + 0.001)
    assert time.monotonic() - t0 < 0.1


def test_hardware_error_bits_are_reported(backend, emu):
    b, _ = backend
    b.open()
    emu.inject_hardware_error(3, 0x20)
    st = b.read()
    assert st.errors == (0, 0, 0x20, 0, 0)


def test_configured_servo_with_torque_on_is_not_released(emu):
    hand = _hand(emu)
    emu.servos[2]._put(64, 1, 1)  # torque on, operating mode still 3
    emu.start()
    b = DynamixelBackend(hand.motors)
    with pytest.raises(MotorCommError, match="holds torque with operating_mode"):
        b.open()
    b.close(None)
    assert emu.servos[2].torque


def test_missing_port_is_a_comm_error(tmp_path):
    hand = hand_config_from_dict(example_hand_dict(str(tmp_path / "ttyNONE"), 9))
    with pytest.raises(MotorCommError, match="cannot open"):
        DynamixelBackend(hand.motors).open()


def test_non_finite_goals_are_refused(backend, emu):
    b, _ = backend
    b.open()
    before = list(emu.goal_log)
    with pytest.raises(HardwareError, match="refusing"):
        b.command([45.0, float("nan"), 45.0, 45.0, 45.0])
    assert emu.goal_log == before


# ----------------------------------------------------------------------------- the bus property


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.lists(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e9, max_value=1e9),
                         min_size=5, max_size=5), min_size=1, max_size=4))
def test_no_goal_outside_the_configured_range_reaches_the_bus(backend, emu, commands):
    """Whatever references the backend is asked for, the servos only ever see goals in [min_ticks, max_ticks]."""
    b, hand = backend
    if b.port is None:
        b.open()
    for refs in commands:
        b.command(refs)
    b.read()  # a round trip: the emulator has handled every write before it
    lim = {s.id: (s.min_ticks, s.max_ticks) for s in hand.servos}
    assert emu.goal_log and all(lim[i][0] <= g <= lim[i][1] for i, g in emu.goal_log)


def test_replies_later_than_the_sdk_timeout_are_timeouts(backend, emu):
    b, _ = backend
    b.open()
    # Per status packet: the fifth servo answers after ~100 ms, over five times the ~18 ms timeout, so the
    # read times out even when a loaded machine schedules the reader late (it would then find the early
    # replies already waiting).
    emu.delay_s = 0.02
    with pytest.raises(MotorCommError, match="There is no status packet|Incorrect status packet|no data"):
        b.read()
    time.sleep(0.2)  # the late replies have all arrived; the next read starts on a clean port
    emu.delay_s = 0.0
    b.read()


def test_emulator_checks_the_instruction_crc(emu):
    import serial

    emu.start()
    with serial.Serial(emu.port, 1_000_000, timeout=0.5) as port:
        good = packet(1, 1, b"")
        port.write(good[:-1] + bytes([good[-1] ^ 0xFF]))
        reply = port.read(11)
        assert reply[:5] == b"\xff\xff\xfd\x00\x01" and reply[7] == 0x55 and reply[8] == 3  # CRC error
        port.write(good)
        reply = port.read(14)
        assert reply[8] == 0 and int.from_bytes(reply[9:11], "little") == 1020  # XM430-W350
    assert emu.counts["crc_errors"] == 1
