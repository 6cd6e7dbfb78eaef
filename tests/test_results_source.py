"""Result stores and provenance are keyed by the package's source: an edit of the code is never reused.

The source hash is a function of a package root (:func:`postgrasp.trials.source_hash`), tested on a copy
of this package with one file edited; and ``reproduce`` runs from such a copy in a subprocess (its
``PYTHONPATH``), so the rerun after the edit is the user's: it says it starts over, and why.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import postgrasp
from postgrasp.trials import source_hash

PACKAGE = Path(postgrasp.__file__).resolve().parent


def _copy(tmp_path: Path) -> Path:
    root = tmp_path / "src" / "postgrasp"
    shutil.copytree(PACKAGE, root, ignore=shutil.ignore_patterns("__pycache__"))
    return root


def test_the_hash_is_the_packages_and_changes_with_one_edited_file(tmp_path):
    root = _copy(tmp_path)
    assert source_hash(root) == source_hash() and len(source_hash()) == 16
    planner = root / "planner.py"
    text = planner.read_text()
    planner.write_text(text + "\n# an edit\n")
    edited = source_hash(root)
    assert edited != source_hash()
    planner.write_text(text)
    assert source_hash(root) == source_hash()  # the content, not the file's time
    (root / "planner.py").rename(root / "planner2.py")
    assert source_hash(root) not in (source_hash(), edited)  # a renamed file too
    (root / "planner2.py").rename(root / "planner.py")
    (root / "extra.py").write_text("")
    assert source_hash(root) != source_hash()  # and a new, even empty, file


def _reproduce(src: Path, out: Path):
    env = dict(os.environ, PYTHONPATH=str(src))
    p = subprocess.run([sys.executable, "-m", "postgrasp", "reproduce", "--trials", "1", "--out", str(out)],
                       capture_output=True, text=True, timeout=120, env=env, cwd=src.parent, check=False)
    assert p.returncode == 0, p.stderr
    return p


@pytest.mark.slow
def test_a_rerun_after_editing_the_planner_starts_over_and_says_why(tmp_path):
    root = _copy(tmp_path)
    out = tmp_path / "r"
    first = _reproduce(root.parent, out)
    assert "reusing" not in first.stderr
    doc = json.loads((out / "results.json").read_text())
    assert doc["provenance"]["source"] == source_hash(root) and doc["provenance"]["version"] == postgrasp.__version__
    tables = (out / "table3.md").read_text()
    again = _reproduce(root.parent, out)
    assert "reusing 16 of 16 trials" in again.stderr  # the same code: reused
    (root / "planner.py").write_text((root / "planner.py").read_text() + "\n# an edit of the planner\n")
    new = source_hash(root)
    edited = _reproduce(root.parent, out)
    line = [ln for ln in edited.stderr.splitlines() if "starting over" in ln]
    assert line == [(f"postgrasp reproduce: {out / 'trials.jsonl'} holds trials of these settings from other code "
                     f"(source {source_hash()}, now {new}): starting over")], edited.stderr
    assert "reusing" not in edited.stderr
    assert json.loads((out / "trials.jsonl").read_text().splitlines()[0])["source"] == new
    assert json.loads((out / "results.json").read_text())["provenance"]["source"] == new
    assert (out / "table3.md").read_text() == tables  # a comment: the numbers are the same, recomputed
