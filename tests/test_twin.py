"""``postgrasp twin``: a hand in software, as a user starts it (its own process, a pty, real UDP, signals).

Also the camera as a hand-config pose source (``[pose_source] kind = "camera"``) on rendered frames.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("dynamixel_sdk")

from extras import needs  # noqa: E402
from servo_emulator import TwinProcess, example_hand_dict, free_udp_port, hang_guard, toml_dumps  # noqa: E402,F401

from postgrasp.cli import main  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "postgrasp", *args], capture_output=True, text=True, timeout=timeout)


def test_the_twin_serves_until_a_signal_not_until_stdin_closes(tmp_path):
    udp = free_udp_port()
    twin = TwinProcess(tmp_path, example_hand_dict("/dev/null", udp))  # stdin is /dev/null: closed at once
    try:
        assert twin.info == {"port": twin.port, "pose_port": udp} and re.fullmatch(r"/dev/pts/\d+", twin.port)
        time.sleep(1.0)
        assert twin.proc.poll() is None
        r = cli("hand", "check", "--config", twin.hand_path)
        assert r.returncode == 0 and "postgrasp hand check: ok" in r.stdout, r.stdout + r.stderr
        assert "thumb      1       45.00" in r.stdout
        r = cli("run", "--config", twin.hand_path, "--target", "15", "-8", "--quiet")
        assert r.returncode == 0 and "success" in r.stdout, r.stderr
    finally:
        code = twin.stop(signal.SIGINT)
    assert code == 0
    assert "SIGINT received; stopped" in twin.proc.stderr.read()


def test_sigterm_stops_it_too(tmp_path):
    twin = TwinProcess(tmp_path, example_hand_dict("/dev/null", free_udp_port()), "--seed", "3")
    t0 = time.monotonic()
    assert twin.stop(signal.SIGTERM) == 0 and time.monotonic() - t0 < 5


@pytest.mark.parametrize("change, args, needle", [
    ({}, ["--camera"], "--camera = 'table': renders the MuJoCo hand: needs --plant mujoco"),
    ({"motors": {"backend": "plant"}, "pose_source": {"kind": "plant"}}, [], "the twin emulates Dynamixel servos"),
    ({}, ["--config", str(ROOT / "examples" / "mujoco-v2-tilt.toml")], "--config = 'mujoco-tilt': has pose axes"),
    ({}, ["--seed", "-1"], "--seed = -1: must be >= 0"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, change, args, needle):
    data = example_hand_dict("/dev/null", free_udp_port())
    data.update(change)
    path = tmp_path / "hand.toml"
    path.write_text(toml_dumps(data))
    assert main(["twin", "--hand", str(path), *args]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and len(cap.err.strip().splitlines()) == 1 and needle in cap.err, cap.err


def test_an_unreadable_hand_config_is_refused(tmp_path, capsys):
    assert main(["twin", "--hand", str(tmp_path / "missing.toml")]) == 2
    assert "missing.toml" in capsys.readouterr().err


def test_the_table_twin_takes_its_true_table_from_plant_options(tmp_path):
    """The truth config's [plant.options] effects drive the plant: a1 moves the pose as the truth says."""
    import numpy as np

    from postgrasp.hardware.config import load_hand_config
    from postgrasp.hardware.runtime import Runtime, make_io
    from postgrasp.io.config import load_config
    from postgrasp.loop import ScriptedPolicy, StopRules

    truth = load_config(ROOT / "examples" / "twin-table-truth.toml")
    with TwinProcess(tmp_path, example_hand_dict("/dev/null", free_udp_port()), "--config",
                     str(ROOT / "examples" / "twin-table-truth.toml")) as twin:
        hand = load_hand_config(twin.hand_path)
        backend, source, _ = make_io(hand)
        res = Runtime(hand, backend, source, target=[0.0, 0.0], signals=False, policy=ScriptedPolicy([1] * 6),
                      rules=StopRules(None, 6)).run()
    assert res.steps == 6
    moved = res.records[-1].pose - res.records[0].pose
    np.testing.assert_allclose(moved, 6 * np.array(truth.plant.options["effects"][1]), atol=1.2)
    assert abs(moved[1] - 6 * truth.effects.mu[1, 1]) > 1.0  # not the planner's table


@pytest.mark.slow
@needs.mujoco
def test_the_camera_twin_streams_the_trackers_estimate_and_run_converges(tmp_path):
    pytest.importorskip("cv2")
    data = example_hand_dict("/dev/null", free_udp_port(), safety={"watchdog_ms": 2000.0},
                             runtime={"settle_timeout_ms": 5000.0})
    data["planner"] = {"file": str(ROOT / "examples" / "mujoco-v2-2d-calibrated.toml")}
    with TwinProcess(tmp_path, data, "--camera") as twin:
        r = cli("hand", "check", "--config", twin.hand_path, "--listen", "2")
        assert r.returncode == 0 and "last [0.0, 0.0]°" in r.stdout, r.stdout + r.stderr  # pose zero: the grasp
        r = cli("run", "--config", twin.hand_path, "--target", "4", "8", "--quiet", "--log", str(tmp_path / "r.mcap"))
        assert r.returncode == 0 and "success" in r.stdout, r.stdout + r.stderr
        assert "camera estimate" in twin.proc.stderr.readline()


@needs.mujoco
@pytest.mark.slow
def test_a_camera_pose_source_in_the_hand_config(tmp_path, capsys):
    pytest.importorskip("cv2")
    frames = tmp_path / "frames"
    r = cli("render", "--markers", "--poses", "3", "--out", str(frames))  # own process: its own GL back-end
    assert r.returncode == 0, r.stderr
    truth = [json.loads(line)["pose"] for line in (frames / "truth.jsonl").read_text().splitlines()]
    data = example_hand_dict("/dev/null", 0)
    data["motors"] = {"backend": "plant"}
    data["pose_source"] = {"kind": "camera", "camera": "frames", "intrinsics": "frames/intrinsics.toml",
                           "max_age_ms": 5000.0}  # a loaded machine may take long per frame (5 s: the bound)
    path = tmp_path / "hand.toml"
    path.write_text(toml_dumps(data))
    capsys.readouterr()
    assert main(["hand", "check", "--config", str(path), "--listen", "6"]) == 0
    out = capsys.readouterr().out
    m = re.search(r"pose source camera: 3 valid poses in 6 s, last \[(.*)\]°", out)
    assert m, out
    last = [float(v) for v in m.group(1).split(",")]
    assert max(abs(a - b) for a, b in zip(last, truth[-1])) < 0.3
    data["pose_source"]["intrinsics"] = "missing.toml"
    path.write_text(toml_dumps(data))
    assert main(["hand", "check", "--config", str(path)]) == 2
    assert "pose_source.intrinsics" in capsys.readouterr().err
