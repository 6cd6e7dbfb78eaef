"""The rehearsal on the table twin works as written: docs/hardware.md's block (the README's workflow), run by bash.

The block is taken from docs/hardware.md ("The rehearsal, step by step") and run as it is in a fresh
folder with the repository's ``examples/``, ``postgrasp`` and ``python`` of this interpreter on PATH; the
one change is the pose port (a free one instead of 9870, which another process on the machine may use).
It must reach the target of step 5 after the calibration of step 3, which it does only because the
block grasps again (restarts the twin) in between: without that, ``run`` starts 33° from the target.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from extras import needs
from servo_emulator import free_udp_port

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "hardware.md"


def rehearsal_block() -> str:
    """The bash block under "The rehearsal, step by step" in docs/hardware.md."""
    text = DOC.read_text(encoding="utf-8")
    start = text.index("**The rehearsal, step by step**")
    m = re.compile(r"```bash\n(.*?)```", re.DOTALL).search(text, start)
    assert m is not None
    return m.group(1)


def _bin(tmp_path: Path) -> Path:
    """A PATH folder whose ``postgrasp`` and ``python`` are this interpreter (with this tree's source)."""
    b = tmp_path / "bin"
    b.mkdir()
    (b / "postgrasp").write_text(f'#!/bin/sh\nexec "{sys.executable}" -m postgrasp "$@"\n')
    (b / "postgrasp").chmod(0o755)
    (b / "python").symlink_to(sys.executable)
    return b


def _run(tmp_path: Path, block: str, timeout: float = 600):
    work = tmp_path / "repo"
    work.mkdir()
    (work / "examples").symlink_to(ROOT / "examples")
    udp = free_udp_port()
    script = block.replace("cp examples/hand-emulated.toml hand.toml\n",
                           f"cp examples/hand-emulated.toml hand.toml\nsed -i 's/^port = 9870/port = {udp}/' hand.toml\n")
    assert f"port = {udp}" in script
    env = dict(os.environ, PATH=f"{_bin(tmp_path)}{os.pathsep}{os.environ['PATH']}",
               PYTHONPATH=str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    log_out, log_err = tmp_path / "stdout", tmp_path / "stderr"
    with open(log_out, "w") as fo, open(log_err, "w") as fe:  # files, not pipes: a twin left running holds a pipe
        p = subprocess.Popen(["bash", "-e", "-c", "set -o pipefail\n" + script], cwd=work, env=env, text=True,
                             stdout=fo, stderr=fe, start_new_session=True)
        try:
            p.wait(timeout=timeout)
        finally:
            try:
                os.killpg(p.pid, signal.SIGTERM)  # a twin the block left running (it failed before its kill)
            except ProcessLookupError:
                pass
            if p.poll() is None:
                p.wait()
    out, err = log_out.read_text(), log_err.read_text()
    return p.returncode, out, err, work


@pytest.mark.slow
@needs.dynamixel
@needs.mcap
@needs.mujoco
@needs.vision
def test_the_rehearsal_reaches_the_target_as_written(tmp_path):
    if shutil.which("bash") is None:
        pytest.skip("needs bash")
    code, out, err, work = _run(tmp_path, rehearsal_block())
    assert code == 0, out[-3000:] + err[-3000:]
    assert "postgrasp hand check: ok" in out
    assert "grasp it again before postgrasp run (the table twin: restart it" in out  # step 3 says so
    assert re.search(r"^stop: success", out, re.MULTILINE), out[-2000:]  # step 6: log summary of step 5
    assert (work / "run.png").stat().st_size > 0 and (work / "table.toml").exists()


@pytest.mark.slow
@needs.dynamixel
@needs.mcap
def test_without_the_restart_the_run_misses_the_target(tmp_path):
    """The same steps 1, 3 and 5 without grasping again: the run ends at the step limit (the issue's report)."""
    block = rehearsal_block()
    keep = []
    skip = False
    for line in block.splitlines():
        if line.startswith("kill %1; wait %1"):
            skip = True  # the restart: up to step 4
        if line.startswith("# 5."):
            skip = False
        if line.startswith(("postgrasp render", "postgrasp camera", "postgrasp track", "postgrasp log plot")):
            continue
        if not skip:
            keep.append(line)
    keep[-1:] = ["echo rc=$?", "kill %1"]  # run's exit code 1 (not reached) ends a -e script otherwise
    script = "\n".join(keep).replace("postgrasp run --config hand.toml --target 15 -8 --log run.mcap",
                                     "postgrasp run --config hand.toml --target 15 -8 --log run.mcap || true")
    code, out, err, _ = _run(tmp_path, script + "\n")
    assert code == 0, out[-3000:] + err[-3000:]
    assert "stop: max_steps: 50 steps without reaching the threshold" in out, out[-2000:]
