"""Every way the host can end ``postgrasp run`` ends it safely (issue 19, item 3).

Signals, a full disk (a small ``RLIMIT_FSIZE`` in the child), a second run on the same serial port, a
refused run next to an existing log, and the servo bus unplugged mid-run.  The emulated servos and the
closed-loop twin run in this test process; ``postgrasp run`` is a real subprocess that opens the
emulator's pseudo-terminal through the real dynamixel-sdk, and the outcome is read on the emulated
servos (torque, goals), in the exit code, on stderr and in the MCAP log.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest

pytest.importorskip("dynamixel_sdk")
pytest.importorskip("mcap")

from servo_emulator import (
    INST_PING,
    Rig,
    ServoEmulator,
    example_hand_dict,
    free_udp_port,
    hang_guard,  # noqa: F401 (autouse)
    start_positions,
    toml_dumps,
)

from postgrasp.hardware.config import hand_config_from_dict
from postgrasp.io.mcap import read_log
from postgrasp.plants import TablePlant

IDS = [1, 2, 3, 4, 5]
#: ``python -c LAUNCH HUP LIMIT ARGS...`` is ``postgrasp ARGS...`` with the stop signals as in a foreground
#: terminal (whatever the test runner ignores; SIGHUP ignored with HUP = "ignore") and the file-size limit
#: LIMIT ("-": none): set in the child itself, not by a preexec_fn in this threaded process.
LAUNCH = """
import resource, runpy, signal, sys
hup, limit = sys.argv[1:3]
for s in (signal.SIGTERM, signal.SIGQUIT):
    signal.signal(s, signal.SIG_DFL)
signal.signal(signal.SIGINT, signal.default_int_handler)
signal.signal(signal.SIGHUP, signal.SIG_IGN if hup == "ignore" else signal.SIG_DFL)
if limit != "-":
    resource.setrlimit(resource.RLIMIT_FSIZE, (int(limit), int(limit)))
sys.argv = ["postgrasp", *sys.argv[3:]]
runpy.run_module("postgrasp", run_name="__main__", alter_sys=True)
"""
#: A far target at a fixed 60 ms period: an episode of a couple of seconds, stopped long before its end.
SLOW = {"wait": "period", "period_ms": 60.0, "target": [20.0, 0.0]}


class Hand:
    """The emulated servos and the twin's pose stream in this process, and a hand config file for them."""

    def __init__(self, tmp_path, **sections):
        self.udp = free_udp_port()
        self.emu = ServoEmulator(IDS)
        self.data = example_hand_dict(self.emu.port, self.udp, **sections)
        self.hand = hand_config_from_dict(self.data)
        self.emu.place(start_positions(self.hand))
        self.emu.start()
        self.rig = Rig(self.hand, self.emu, TablePlant(self.hand.planner, seed=2), self.udp).start()
        self.path = tmp_path / "hand.toml"
        self.path.write_text(toml_dumps(self.data))

    def run(self, *args, hup: str = "default", file_size: int | None = None, **kw) -> subprocess.Popen:
        """``postgrasp run --config hand.toml ARGS`` started through :data:`LAUNCH` (``hup = "ignore"``:
        as under nohup; ``file_size``: an ``RLIMIT_FSIZE`` in bytes)."""
        kw.setdefault("stdout", subprocess.PIPE)
        kw.setdefault("stderr", subprocess.PIPE)
        limit = "-" if file_size is None else str(file_size)
        return subprocess.Popen([sys.executable, "-c", LAUNCH, hup, limit, "run", "--config", str(self.path), *args],
                                text=True, **kw)

    def held(self, refs) -> dict[int, int]:
        return {s.id: t for s, t in zip(self.hand.servos, self.hand.refs_to_ticks(refs))}

    def close(self):
        self.rig.stop()
        self.emu.stop()


@pytest.fixture
def twin(tmp_path):
    made = []

    def make(**sections):
        h = Hand(tmp_path, **sections)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


def _wait_for_steps(log, n, proc, timeout=30.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, f"run ended early: {proc.communicate()}"
        try:
            if len(read_log(log).observations) >= n:
                return
        except Exception:  # noqa: BLE001 - not there yet
            pass
        time.sleep(0.02)
    raise AssertionError("no progress")


def _finish(proc, timeout=20):
    try:
        return proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


# ----------------------------------------------------------------------------- signals


@pytest.mark.parametrize("sig, reason", [(signal.SIGINT, "interrupted"), (signal.SIGTERM, "terminated"),
                                         (signal.SIGHUP, "hangup"), (signal.SIGQUIT, "quit")])
def test_each_stop_signal_ends_the_run_cleanly(twin, tmp_path, sig, reason):
    h = twin(runtime=SLOW, safety={"torque_on_exit": "off"})
    log = tmp_path / "sig.mcap"
    proc = h.run("--log", str(log))
    _wait_for_steps(log, 2, proc)
    proc.send_signal(sig)
    _out, err = _finish(proc)
    assert proc.returncode == 128 + sig, err
    assert f"postgrasp run: {reason}: {signal.Signals(sig).name} received" in err and "Traceback" not in err
    L = read_log(log)
    assert L.complete and L.stop["reason"] == reason and L.stop["steps"] >= 1
    assert L.stop["torque_on_exit"] is False  # the policy: torque_on_exit = "off"
    assert not any(h.emu.torques().values())  # and so it is on the servos
    assert h.emu.goals() == h.held(L.stop["held"])  # the last safe references were the last goals


def test_sighup_when_the_terminal_is_gone_still_stops_cleanly(twin, tmp_path):
    """An SSH session that drops: the terminal closes (every write to it fails), then SIGHUP."""
    h = twin(runtime=SLOW, safety={"torque_on_exit": "off"})
    log = tmp_path / "hup.mcap"
    master, slave = os.openpty()
    proc = h.run("--log", str(log), stdout=slave, stderr=slave)
    os.close(slave)
    try:
        _wait_for_steps(log, 2, proc)
    finally:
        os.close(master)  # the terminal is gone: the run's next line on it fails with EIO
    time.sleep(0.15)  # a step or two printed into the void
    proc.send_signal(signal.SIGHUP)
    _finish(proc)
    assert proc.returncode == 129
    L = read_log(log)
    assert L.complete and L.stop["reason"] == "hangup" and L.stop["torque_on_exit"] is False
    assert not any(h.emu.torques().values())


def test_under_nohup_a_hangup_does_not_stop_the_run(twin, tmp_path):
    h = twin(runtime=SLOW)
    log = tmp_path / "nohup.mcap"
    proc = h.run("--log", str(log), hup="ignore")
    _wait_for_steps(log, 2, proc)
    proc.send_signal(signal.SIGHUP)
    n = len(read_log(log).observations)
    _wait_for_steps(log, n + 2, proc)  # still stepping
    proc.send_signal(signal.SIGTERM)
    _out, err = _finish(proc)
    assert proc.returncode == 143, err
    assert read_log(log).stop["reason"] == "terminated"


# ----------------------------------------------------------------------------- a full disk


def _header_bytes(h, tmp_path) -> int:
    """The size of a run log's header for this hand (a log with no step), written in this process."""
    from postgrasp.io.mcap import EpisodeLogger

    lg = EpisodeLogger(tmp_path / "header.mcap", h.hand.planner, [0.0, 0.0], source="run", hand=h.hand.raw)
    size = lg._fh.size
    lg.close()
    return size


def test_a_log_that_cannot_grow_mid_run_stops_the_run_with_log_error(twin, tmp_path):
    h = twin(safety={"torque_on_exit": "off"})
    log = tmp_path / "full.mcap"
    limit = _header_bytes(h, tmp_path) + 5000  # room for the header and a few steps
    proc = h.run("--log", str(log), "--target", "20", "0", file_size=limit)
    _out, err = _finish(proc)
    assert proc.returncode == 3, err
    assert "Traceback" not in err
    line = err.strip().splitlines()[-1]
    assert line.startswith("postgrasp run: log_error: the log cannot be written: ") and "File too large" in line
    assert "holding" in line
    assert log.stat().st_size <= limit
    L = read_log(log)  # cut back to its last whole record: readable, its steps contiguous from 0
    ks = [o["k"] for o in L.observations]
    assert ks == list(range(len(ks))) and len(ks) >= 1 and L.truncated  # no summary section
    if L.stop is not None:  # the stop record fitted where the step did not
        assert L.stop["reason"] == "log_error" and "File too large" in L.stop["message"]
        assert L.stop["torque_on_exit"] is False
    assert not any(h.emu.torques().values())  # torque_on_exit = "off", applied
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []  # no temporary left


def test_a_log_whose_header_cannot_be_written_is_exit_2_and_writes_nothing(twin, tmp_path):
    h = twin()
    log = tmp_path / "old.mcap"
    log.write_bytes(b"an earlier log, kept as it is")
    rx = h.emu.counts["rx"]
    proc = h.run("--log", str(log), file_size=2000)
    _out, err = _finish(proc)
    assert proc.returncode == 2, err
    assert err.strip().splitlines() == [f"postgrasp run: error: --log = '{log}': cannot be written (File too large)"]
    assert log.read_bytes() == b"an earlier log, kept as it is"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hand.toml", "old.mcap"]
    assert h.emu.counts["rx"] == rx and h.emu.torque_log == []  # nothing on the bus


# ----------------------------------------------------------------------------- two runs, refusals


def test_a_second_run_on_the_same_port_is_refused_without_touching_the_bus(twin, tmp_path):
    h = twin(runtime={"target": [20.0, 0.0], "settle_timeout_ms": 20000.0})
    log = tmp_path / "first.mcap"
    first = h.run("--log", str(log))
    try:
        _wait_for_steps(log, 2, first)
        with h.emu.lock:  # the next motion takes minutes: the first run waits for it, reading the bus
            for s in h.emu.servos.values():
                s.speed = 0.5
        pings = h.emu.instructions[INST_PING]  # the first run's, at its start
        second = h.run("--log", str(log))  # the same hand, the same log
        _out, err = _finish(second)
        assert second.returncode == 2, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and f"{h.emu.port} is in use by PID {first.pid} (" in lines[0], lines
        # hand check on the same bus (another pose port, so that only the serial port is shared)
        other = dict(h.data, pose_source={**h.data["pose_source"], "port": free_udp_port()})
        path = tmp_path / "other.toml"
        path.write_text(toml_dumps(other))
        r = subprocess.run([sys.executable, "-m", "postgrasp", "hand", "check", "--config", str(path)],
                           capture_output=True, text=True, timeout=60, check=False)
        assert r.returncode == 2 and f"is in use by PID {first.pid}" in r.stderr, r.stdout + r.stderr
        r = subprocess.run([sys.executable, "-m", "postgrasp", "hand", "calibrate", "--config", str(path),
                            "--starts", "1", "--out", str(tmp_path / "table.toml")],
                           capture_output=True, text=True, timeout=60, check=False)
        assert r.returncode == 2 and f"is in use by PID {first.pid}" in r.stderr, r.stdout + r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "table.toml").exists()
        assert h.emu.instructions[INST_PING] == pings  # none of them pinged the bus
    finally:
        first.send_signal(signal.SIGTERM)
        _out, err1 = _finish(first)
    assert first.returncode == 143, err1
    L = read_log(log)  # the first run's log, whole: neither replaced nor written by the second
    assert L.complete and L.stop["reason"] == "terminated"
    assert [o["k"] for o in L.observations] == list(range(len(L.observations)))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["first.mcap", "hand.toml", "other.toml"]  # nothing else


def test_a_refused_run_leaves_an_existing_log_byte_identical(twin, tmp_path):
    h = twin()
    log = tmp_path / "run.mcap"
    ok = h.run("--log", str(log), "--quiet")
    _finish(ok)
    assert ok.returncode == 0
    before = log.read_bytes()
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", h.udp))  # the pose port, taken by another program
    rx = h.emu.counts["rx"]
    try:
        proc = h.run("--log", str(log))
        _out, err = _finish(proc)
    finally:
        taken.close()
    assert proc.returncode == 2 and "pose_source.port" in err and len(err.strip().splitlines()) == 1, err
    assert log.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hand.toml", "run.mcap"]
    assert h.emu.counts["rx"] == rx  # nothing on the bus


def test_port_locks_of_one_process_share_the_device_lock():
    """Two backends of one process on one port (a backend never closed) do not lock each other out;
    the device's lock is held until the last releases (read back from /proc/locks)."""
    from postgrasp.locks import PortLock, holder

    master, slave = os.openpty()
    port = os.ttyname(slave)
    try:
        a, b = PortLock(port), PortLock(port)
        a.acquire()
        b.acquire()
        assert holder(port) == os.getpid()
        a.release()
        assert b.held and holder(port) == os.getpid()
        b.release()
        assert holder(port) is None
    finally:
        os.close(master)
        os.close(slave)


def test_a_log_another_logger_is_writing_is_refused(tmp_path):
    from postgrasp.errors import InputError
    from postgrasp.io.mcap import EpisodeLogger
    from postgrasp.presets import preset

    cfg = preset("paper-2d")
    path = tmp_path / "ep.mcap"
    first = EpisodeLogger(path, cfg, [1.0, 1.0])
    try:
        with pytest.raises(InputError, match=f"is being written by PID {os.getpid()}: choose another log"):
            EpisodeLogger(path, cfg, [2.0, 2.0])
        assert sorted(p.name for p in tmp_path.iterdir()) == ["ep.mcap"]
    finally:
        first.finish("success", "done")
    second = EpisodeLogger(path, cfg, [2.0, 2.0])  # once it is closed, the path is free again
    second.finish("max_steps", "done")
    assert read_log(path).meta["target"] == [2.0, 2.0]


# ----------------------------------------------------------------------------- the bus unplugged


def test_an_unplugged_bus_with_torque_off_on_exit_says_torque_unknown(twin, tmp_path):
    """The USB adapter pulled mid-run: the pty vanishes, the torque-off write cannot reach the servos,
    which still hold; the log and the stop line say torque unknown, not off."""
    h = twin(runtime=SLOW, safety={"torque_on_exit": "off", "watchdog_ms": 150.0})
    log = tmp_path / "unplug.mcap"
    proc = h.run("--log", str(log))
    _wait_for_steps(log, 3, proc)
    h.emu.stop()  # the device is gone (reads and writes on it fail, it cannot be reopened)
    _out, err = _finish(proc)
    assert proc.returncode == 3, err
    assert "torque off not acknowledged by thumb, index, middle, ring, pinky" in err and "torque unknown" in err
    assert "Traceback" not in err
    L = read_log(log)
    assert L.complete and L.stop["reason"] in ("watchdog_servo", "watchdog_pose")
    assert L.stop["torque_on_exit"] is None and "torque unknown" in L.stop["message"]
    assert all(h.emu.torques().values())  # the truth: they still hold
