"""``postgrasp run`` and ``postgrasp log`` as a user runs them: a real subprocess, real signals.

The emulator and the closed-loop rig run in this test process; ``postgrasp
run`` opens the emulator's pseudo-terminal through the real dynamixel-sdk and
listens for the rig's UDP poses on 127.0.0.1.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("dynamixel_sdk")
pytest.importorskip("mcap")

from servo_emulator import (  # noqa: E402
    hang_guard,  # noqa: F401 (autouse)
    Rig,
    ServoEmulator,
    example_hand_dict,
    free_udp_port,
    start_positions,
    toml_dumps,
)

from postgrasp.hardware.config import hand_config_from_dict  # noqa: E402
from postgrasp.io.mcap import read_log  # noqa: E402
from postgrasp.plants import TablePlant  # noqa: E402

IDS = [1, 2, 3, 4, 5]


def cli(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "postgrasp", *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def rig(tmp_path):
    """Start an emulator and a rig; yield a function writing a hand config for them."""
    udp = free_udp_port()
    emu = ServoEmulator(IDS)
    state = {}

    def make(**sections):
        data = example_hand_dict(emu.port, udp, **sections)
        hand = hand_config_from_dict(data)
        emu.place(start_positions(hand))
        if not emu._thread.is_alive():
            emu.start()
        state["rig"] = Rig(hand, emu, TablePlant(hand.planner, seed=2), udp).start()
        path = tmp_path / "hand.toml"
        path.write_text(toml_dumps(data))
        return path, emu, hand

    yield make
    if "rig" in state:
        state["rig"].stop()
    emu.stop()


def _wait_for_steps(log, n, proc, timeout=30.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise AssertionError(f"run ended early: {proc.communicate()}")
        if log.exists():
            try:
                if len(read_log(log).observations) >= n:
                    return
            except Exception:
                pass
        time.sleep(0.02)
    raise AssertionError("no progress")


def test_run_reaches_target_and_log_commands_work(rig, tmp_path):
    cfg, emu, hand = rig()
    log = tmp_path / "run.mcap"
    p = cli("run", "--config", str(cfg), "--log", str(log))
    assert p.returncode == 0, p.stderr
    assert "postgrasp run: success: pose error" in p.stdout
    L = read_log(log)
    assert L.complete and L.stop["reason"] == "success"
    s = cli("log", "summary", str(log))
    assert s.returncode == 0, s.stderr
    assert "stop: success" in s.stdout and "steps" in s.stdout and "loop overhead median" in s.stdout
    out = tmp_path / "csv"
    e = cli("log", "export", str(log), "--csv", str(out))
    assert e.returncode == 0, e.stderr
    lines = (out / "steps.csv").read_text().splitlines()
    assert len(lines) == 1 + len(L.observations) and lines[0].startswith("k,stamp,pose_tilt,pose_rotation,error")
    png = tmp_path / "run.png"
    f = cli("log", "plot", str(log), "--out", str(png))
    assert f.returncode == 0, f.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from postgrasp.commands.hardware import servo_series

    servos = servo_series(L)  # the figure's (E) and (F) panels: commanded vs measured positions, currents
    assert servos is not None and servos["measured"].shape == servos["commanded"].shape == (len(L.observations), 5)
    assert abs(servos["measured"] - servos["commanded"]).max() < 1.0 and servos["currents"] is not None


def test_dry_run_commands_nothing(rig, tmp_path):
    cfg, emu, hand = rig(runtime={"wait": "period", "period_ms": 5.0, "max_steps": 3})
    p = cli("run", "--config", str(cfg), "--dry-run", "--log", str(tmp_path / "d.mcap"))
    assert p.returncode == 1, p.stderr  # max_steps
    assert emu.torque_log == [] and emu.goal_log == []


def test_dry_run_shows_the_predicted_episode_and_exits_0(rig, tmp_path):
    cfg, emu, hand = rig()
    log = tmp_path / "d.mcap"
    p = cli("run", "--config", str(cfg), "--dry-run", "--log", str(log))
    assert p.returncode == 0, p.stderr
    assert "dry run, the table's predicted episode (nothing moved): success: pose error" in p.stdout
    assert emu.torque_log == [] and emu.goal_log == []
    L = read_log(log)
    assert L.stop["reason"] == "success" and all(not c["executed"] for c in L.commands)
    poses = [o["pose"] for o in sorted(L.observations, key=lambda o: o["k"])]
    mu = hand.planner.effects.mu
    for k, plan in enumerate(sorted(L.plans, key=lambda q: q["k"])):  # every next pose is the table's prediction
        assert max(abs(poses[k + 1][i] - poses[k][i] - mu[plan["first"]][i]) for i in range(2)) < 1e-9
    s = cli("log", "summary", str(log))
    assert "predicted episode (dry run: nothing moved)" in s.stdout and "action energy 0 (" in s.stdout
    assert "stop: success: pose error" in s.stdout


def _slow(rig):
    # A far target and a fixed 80 ms period: the episode lasts ~2 s.
    return rig(runtime={"wait": "period", "period_ms": 80.0, "target": [20.0, 0.0]})


@pytest.mark.slow
@pytest.mark.parametrize("sig,reason,code", [(signal.SIGINT, "interrupted", 130), (signal.SIGTERM, "terminated", 143)])
def test_signal_mid_episode_holds_and_exits_cleanly(rig, tmp_path, sig, reason, code):
    cfg, emu, hand = _slow(rig)
    log = tmp_path / "sig.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "postgrasp", "run", "--config", str(cfg), "--log", str(log)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_steps(log, 4, proc)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, err
    assert f"postgrasp run: {reason}: " in err and "holding" in err
    assert "Traceback" not in err
    L = read_log(log)
    assert L.complete and L.stop["reason"] == reason
    held = L.stop["held"]
    want = {s.id: t for s, t in zip(hand.servos, hand.refs_to_ticks(held))}
    assert emu.goals() == want  # the references in force were held
    assert all(emu.torques().values())  # torque_on_exit = "hold"
    assert L.stop["steps"] >= 3


@pytest.mark.slow
def test_sigkill_mid_episode_leaves_a_readable_log(rig, tmp_path):
    cfg, emu, hand = _slow(rig)
    log = tmp_path / "kill.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "postgrasp", "run", "--config", str(cfg), "--log", str(log)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_steps(log, 5, proc)
        time.sleep(0.13)  # somewhere inside a step
        proc.kill()
        proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    L = read_log(log)
    assert L.stop is None and not L.complete
    ks = [o["k"] for o in L.observations]
    assert ks == list(range(len(ks))) and len(ks) >= 5
    # Every completed step is whole: its plan and command are there for each observation but the last.
    assert [p["k"] for p in L.plans][: len(ks) - 1] == list(range(len(ks) - 1))
    s = cli("log", "summary", str(log))
    assert s.returncode == 0 and "cut short" in s.stdout


# ----------------------------------------------------------------------------- bad configs


@pytest.mark.parametrize(
    "change,field",
    [
        (lambda d: d["motors"].update(backend="canbus"), "motors.backend"),
        (lambda d: d["motors"]["servo"][3].update(id=2), "motors.servo[3].id"),
        (lambda d: d.pop("pose_source"), "pose_source"),
        (lambda d: d["motors"]["servo"][0].update(max_ticks=5000), "motors.servo[0].max_ticks"),
        (lambda d: d["motors"]["servo"][2].update(zero_ticks=1200), "planner.motors.upper"),
        (lambda d: d["safety"].update(torque_on_exit="maybe"), "safety.torque_on_exit"),
    ],
    ids=["unknown-backend", "duplicate-id", "missing-pose-source", "limit-outside-servo", "range-outside-servo",
         "bad-torque-on-exit"],
)
def test_bad_hand_config_is_one_line_exit_2_and_enables_nothing(tmp_path, change, field):
    udp = free_udp_port()
    with ServoEmulator(IDS) as emu:
        data = example_hand_dict(emu.port, udp)
        change(data)
        path = tmp_path / "bad.toml"
        path.write_text(toml_dumps(data))
        p = cli("run", "--config", str(path), "--log", str(tmp_path / "x.mcap"))
        assert p.returncode == 2
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"postgrasp run: error: {field}"), p.stderr
        assert emu.torque_log == [] and emu.goal_log == [] and emu.counts["rx"] == 0
        assert not (tmp_path / "x.mcap").exists()


def test_log_errors_are_one_line(tmp_path):
    bad = tmp_path / "no.mcap"
    bad.write_bytes(b"not an mcap file at all")
    p = cli("log", "summary", str(bad))
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    p = cli("log", "summary", str(tmp_path / "missing.mcap"))
    assert p.returncode == 2 and "no such file" in p.stderr
    p = cli("log")
    assert p.returncode == 2


def test_run_on_the_simulated_plant(tmp_path):
    data = example_hand_dict("/dev/null", 0)
    data["motors"] = {"backend": "plant"}
    data["pose_source"] = {"kind": "plant"}
    path = tmp_path / "sim-hand.toml"
    path.write_text(toml_dumps(data))
    log = tmp_path / "sim.mcap"
    p = cli("run", "--config", str(path), "--target", "10", "5", "--log", str(log), "--quiet")
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith("postgrasp run: success")
    assert read_log(log).stop["reason"] == "success"


def test_pose_port_in_use_is_exit_2_before_the_bus_is_touched(tmp_path):
    import socket

    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    try:
        with ServoEmulator(IDS) as emu:
            data = example_hand_dict(emu.port, busy.getsockname()[1])
            path = tmp_path / "hand.toml"
            path.write_text(toml_dumps(data))
            p = cli("run", "--config", str(path))
            assert p.returncode == 2 and p.stderr.startswith("postgrasp run: error: pose_source.port"), p.stderr
            assert emu.counts["rx"] == 0
    finally:
        busy.close()


def test_hand_check_reads_everything_and_moves_nothing(rig):
    cfg, emu, hand = rig()
    p = cli("hand", "check", "--config", str(cfg), "--listen", "0.3")
    assert p.returncode == 0, p.stderr
    assert "thumb      1       45.00" in p.stdout and "index      2       45.00" in p.stdout
    assert "valid poses in 0.3 s, last [0.0, 0.0]°" in p.stdout and p.stdout.rstrip().endswith("ok")
    assert emu.goal_log == [] and emu.torque_log == []
    assert all(s.get(11, 1) == 3 for s in emu.servos.values())  # not configured


def test_hand_check_reports_problems(rig):
    cfg, emu, hand = rig()
    emu.inject_hardware_error(4, 0x04)
    with emu.lock:
        emu.servos[1].position = 1024 - 50  # thumb below 0°
        emu.servos[1]._sync_present()
    p = cli("hand", "check", "--config", str(cfg), "--listen", "0.2")
    assert p.returncode == 3
    assert "ring: hardware error 0x04 (overheating)" in p.stderr and "thumb: outside the motor range" in p.stderr
