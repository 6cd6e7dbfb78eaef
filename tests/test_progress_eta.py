"""Every long command shows a progress bar with an ETA on a terminal: each command runs as a real
subprocess with its stderr on a pseudo-terminal (80 columns), and its bar must end at N/N with the
elapsed<remaining times and a rate; piped, the same commands print no bar (tests/test_cli.py)."""

from __future__ import annotations

import fcntl
import os
import re
import struct
import subprocess
import sys
import termios
from pathlib import Path

import pytest

import postgrasp

SRC = str(Path(postgrasp.__file__).resolve().parent.parent)


def on_a_terminal(args: list[str], cwd: Path, timeout: float = 180.0, stdout: bool = False) -> tuple[int, str]:
    """Run ``postgrasp ARGS`` with stderr (and ``stdout``: stdout too) on a pty; its exit code and all it drew."""
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    proc = subprocess.Popen([sys.executable, "-m", "postgrasp", *args], cwd=cwd, stdin=subprocess.DEVNULL,
                            stdout=slave if stdout else subprocess.DEVNULL, stderr=slave, env={**os.environ, "PYTHONPATH": SRC})
    os.close(slave)
    chunks = []
    try:
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: the terminal closed with the process
                break
            if not data:
                break
            chunks.append(data)
    finally:
        os.close(master)
    return proc.wait(timeout=timeout), b"".join(chunks).decode("utf-8", "replace")


def bar_done(label: str, unit: str, n: int) -> re.Pattern:
    """tqdm's finished bar: ``LABEL: 100%|████| N/N [00:01<00:00, 12.3unit/s]`` (or ``s/unit``)."""
    rate = rf"(?:[\d.]+{unit}/s|[\d.]+s/{unit})"
    return re.compile(rf"{re.escape(label)}: +100%\|[^|]*\| {n}/{n} \[\d\d:\d\d<\d\d:\d\d, +{rate}\]")


def bar_started(label: str, unit: str, n: int) -> re.Pattern:
    """The bar drawn before the first item is done: ``LABEL:   0%|   | 0/N [00:00<?, ?unit/s]``."""
    return re.compile(rf"{re.escape(label)}: +0%\|[^|]*\| 0/{n} \[00:00<\?, \?{unit}/s\]")


@pytest.mark.slow  # four commands in their own processes: 10-25 s on 2 shared cores
@pytest.mark.parametrize(
    ("args", "label", "unit", "n"),
    [
        (["reach", "--preset", "paper-2d", "--target", "4", "-1", "--target", "-4", "1", "--trials", "15"],
         "reach", "trial", 30),
        (["calibrate", "--plant", "table", "--starts", "3", "--out", "t.toml"], "calibrate", "start", 3),
        (["study", "horizon", "--horizons", "1", "2", "--trials", "1", "--out", "h"], "study horizon", "trial", 22),
        (["reproduce", "--trials", "1", "--out", "r"], "reproduce", "trial", 16),
    ],
    ids=["reach", "calibrate", "study", "reproduce"],
)
def test_a_long_command_shows_its_bar_from_the_start_to_the_end(tmp_path, args, label, unit, n):
    rc, text = on_a_terminal(args, tmp_path)
    assert rc == 0, text[-2000:]
    assert bar_started(label, unit, n).search(text), text[-2000:]
    assert bar_done(label, unit, n).search(text), text[-2000:]


@pytest.mark.slow  # renders with MuJoCo on the CPU: 3-8 s
def test_render_board_frames_show_a_bar(tmp_path):
    pytest.importorskip("cv2")
    pytest.importorskip("mujoco")
    rc, text = on_a_terminal(["render", "--board", "charuco:7x5:0.03:0.022", "--poses", "2", "--out", "b"], tmp_path)
    assert rc == 0, text[-2000:]
    assert bar_started("render", "frame", 2).search(text) and bar_done("render", "frame", 2).search(text), text


@pytest.mark.slow  # a twin in its own process and 11 probes through the runtime: 5-15 s
def test_hand_calibrate_shows_a_bar_under_its_probe_lines(tmp_path):
    pytest.importorskip("dynamixel_sdk")
    pytest.importorskip("mcap")
    sys.path.insert(0, str(Path(__file__).parent))
    from servo_emulator import TwinProcess, example_hand_dict, free_udp_port

    truth = Path(__file__).resolve().parents[1] / "examples" / "twin-table-truth.toml"
    with TwinProcess(tmp_path, example_hand_dict("/dev/null", free_udp_port()), "--config", str(truth)) as twin:
        rc, text = on_a_terminal(["hand", "calibrate", "--config", twin.hand_path, "--starts", "1",
                                  "--out", "t.toml"], tmp_path, stdout=True)
    assert rc == 0, text[-2000:]
    # the probe lines are written above the bar, whole (the bar is cleared first and drawn again below them)
    lines = re.findall(r"(?:^|[\r\n])(start +0 +a\d+: change [^\r\n]*)", text)
    assert len(lines) == 11 and all("restored within" in line for line in lines), text[-3000:]
    assert bar_started("hand calibrate", "probe", 11).search(text), text[-2000:]
    assert bar_done("hand calibrate", "probe", 11).search(text), text[-2000:]
