"""A missing extra is one line naming the pip install, exit 2, for every command that needs one.

The first test runs only where the extra is absent: in the core-only venv of ``.ci/run`` (``pip install -e
".[test]"``), where every case runs.  The second runs every case everywhere, the extra's module made
unimportable in the subprocess (``sys.modules[name] = None``: ``import`` raises ModuleNotFoundError and
``importlib.util.find_spec`` finds nothing, as in a core-only install), and checks that the refusal comes
before any work: nothing on stdout, nothing written.  Each case drives the real CLI in a subprocess.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from extras import MODULES, missing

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
    ("mujoco", ["study", "baselines", "--plant", "mujoco", "--trials", "1", "--repeats", "1", "--out", "{d}/b"]),
    ("mujoco", ["study", "adapt", "--plant", "mujoco", "--trials", "1", "--out", "{d}/a"]),
    ("ray", ["reproduce", "--trials", "1", "--executor", "ray", "--out", "{d}/r"]),
    ("ray", ["study", "horizon", "--horizons", "1", "--trials", "1", "--executor", "ray", "--out", "{d}/h"]),
    ("mcap", [*SIM, "--log", "{d}/e.mcap"]),
    ("mcap", [*SIM, "--ros2", "{d}/bag"]),
    ("mcap", ["hand", "calibrate", "--config", HAND, "--out", "{d}/t.toml", "--log", "{d}/c.mcap"]),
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


#: Run the CLI with a module made unimportable: ``python -c BLOCKED MODULE ARGS...``.
BLOCKED = ("import sys; sys.modules[sys.argv[1]] = None; from postgrasp.cli import main; "
           "sys.exit(main(sys.argv[2:]))")


@pytest.mark.parametrize("extra, args", [pytest.param(e, a, id=f"{e}:{' '.join(a[:2])}") for e, a in CASES])
def test_without_the_extra_the_refusal_comes_first_nothing_printed_nothing_written(tmp_path, extra, args):
    argv = [a.replace("{d}", str(tmp_path)) for a in args]
    p = subprocess.run([sys.executable, "-c", BLOCKED, MODULES[extra], *argv], capture_output=True, text=True,
                       timeout=120, cwd=tmp_path)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert f"needs the {extra} extra: pip install 'postgrasp[{extra}]'" in lines[0], lines[0]
    assert p.stdout == ""  # refused before the work: simulate --log printed the episode's start
    assert list(tmp_path.iterdir()) == []  # nothing written: study baselines --plant mujoco wrote trials.jsonl
