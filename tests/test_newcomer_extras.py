"""A missing extra is one line naming the pip install, exit 2, for every command that needs one.

These run only where the extra is absent: in the core-only venv of ``.ci/run`` (``pip install -e
".[test]"``), where every case runs.  Each case drives the real CLI in a subprocess.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from extras import missing

ROOT = Path(__file__).parents[1]
HAND = str(ROOT / "examples" / "hand-emulated.toml")
SIM = ["simulate", "--preset", "paper-2d", "--target", "2", "1"]

#: (extra, arguments): every command (and option) that needs an extra.  ``{d}`` is a fresh folder.
CASES = [
    ("mujoco", ["model", "check", "--seconds", "0.1"]),
    ("mujoco", ["model", "export", "{d}/hand.xml"]),
    ("mujoco", ["render", "--out", "{d}/grasp.png"]),
    ("mujoco", ["calibrate", "--plant", "mujoco", "--starts", "1", "--out", "{d}/t.toml"]),
    ("mujoco", [*SIM, "--plant", "mujoco", "--out", "{d}/e.json"]),
    ("mujoco", ["reach", "--preset", "paper-2d", "--plant", "mujoco", "--target", "1", "1", "--trials", "1"]),
    ("mujoco", ["reproduce", "--plant", "mujoco", "--calibrate", "--trials", "1", "--out", "{d}/r"]),
    ("ray", ["reproduce", "--trials", "1", "--executor", "ray", "--out", "{d}/r"]),
    ("ray", ["study", "horizon", "--horizons", "1", "--trials", "1", "--executor", "ray", "--out", "{d}/h"]),
    ("mcap", [*SIM, "--log", "{d}/e.mcap"]),
    ("mcap", ["log", "summary", "{d}/run.mcap"]),
    ("mcap", ["log", "plot", "{d}/run.mcap", "--out", "{d}/run.png"]),
    ("mcap", ["log", "export", "{d}/run.mcap", "--csv", "{d}/csv"]),
    ("ros2", ["log", "export", "{d}/run.mcap", "--ros2", "{d}/bag"]),
    ("dynamixel", ["hand", "check", "--config", HAND, "--listen", "0.1"]),
    ("dynamixel", ["run", "--config", HAND, "--dry-run", "--quiet"]),
    ("vision", ["track", "--camera", "0", "--intrinsics", "{d}/cam.toml", "--out", "{d}/p.jsonl"]),
    ("vision", ["camera", "board", "--out", "{d}/board.png"]),
    ("vision", ["camera", "calibrate", "--images", "{d}", "--board", "charuco:7x5:0.03:0.022", "--out", "{d}/c.toml"]),
    ("vision", ["render", "--markers", "--poses", "1", "--out", "{d}/frames"]),
]


@pytest.mark.parametrize("extra, args", [pytest.param(e, a, id=f"{e}:{' '.join(a[:2])}",
                                                      marks=pytest.mark.skipif(not missing(e),
                                                                               reason=f"the {e} extra is installed"))
                                         for e, a in CASES])
def test_a_missing_extra_is_one_line_exit_2(tmp_path, extra, args):
    argv = [a.replace("{d}", str(tmp_path)) for a in args]
    p = subprocess.run([sys.executable, "-m", "postgrasp", *argv], capture_output=True, text=True, timeout=120,
                       cwd=tmp_path)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert f"needs the {extra} extra: pip install 'postgrasp[{extra}]'" in lines[0], lines[0]
    assert list(tmp_path.iterdir()) == []  # nothing written
