"""A config of the other kind is one line naming both kinds, exit 2, nothing written.

``run``, ``hand check``, ``hand calibrate`` and ``twin --hand`` take a hand config; ``simulate``, ``study``,
``calibrate``, ``reach`` and a hand config's ``[planner] file`` a planner config.  Given the other kind,
each says which kind it is and which the command needs, not "unknown section".
"""

from __future__ import annotations

from pathlib import Path

import pytest

from postgrasp.cli import main

ROOT = Path(__file__).resolve().parents[1]
HAND = ROOT / "examples" / "hand-emulated.toml"
PLANNER = ROOT / "examples" / "twin-table-truth.toml"

NEEDS_HAND = "is a planner config (it has [actions]), not a hand config ([motors] with its servos, [pose_source])"
NEEDS_PLANNER = "is a hand config (it has [pose_source]), not a planner config ([actions], [effects])"


@pytest.mark.parametrize("args, needle", [
    (["run", "--config", str(PLANNER), "--target", "15", "-8", "--log", "{d}/run.mcap"], NEEDS_HAND),
    (["run", "--config", str(PLANNER), "--dry-run", "--log", "{d}/dry.mcap"], NEEDS_HAND),
    (["hand", "check", "--config", str(PLANNER)], NEEDS_HAND),
    (["hand", "calibrate", "--config", str(PLANNER), "--out", "{d}/t.toml", "--log", "{d}/c.mcap"], NEEDS_HAND),
    (["twin", "--hand", str(PLANNER)], NEEDS_HAND),
    (["simulate", "--config", str(HAND), "--target", "2", "1", "--out", "{d}/e.json", "--log", "{d}/e.mcap"],
     NEEDS_PLANNER),
    (["study", "baselines", "--config", str(HAND), "--trials", "1", "--out", "{d}/b"], NEEDS_PLANNER),
    (["calibrate", "--config", str(HAND), "--out", "{d}/t.toml"], NEEDS_PLANNER),
    (["reach", "--config", str(HAND), "--target", "1", "1", "--out", "{d}/r.json"], NEEDS_PLANNER),
], ids=lambda v: " ".join(v[:2]) if isinstance(v, list) else None)
def test_the_other_kind_of_config_is_one_line_exit_2_nothing_written(tmp_path, capsys, args, needle):
    argv = [a.replace("{d}", str(tmp_path)) for a in args]
    assert main(argv) == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert cap.out == "" and len(lines) == 1, cap.err
    assert needle in lines[0] and "unknown section" not in lines[0], lines[0]
    assert list(tmp_path.iterdir()) == []


def test_a_hand_config_as_a_hand_configs_planner_file_is_named(tmp_path, capsys):
    hand = tmp_path / "hand.toml"
    hand.write_text(HAND.read_text().replace('preset = "paper-2d"', f'file = "{HAND}"'))
    assert main(["hand", "check", "--config", str(hand)]) == 2
    err = capsys.readouterr().err
    assert "planner.file: config" in err and NEEDS_PLANNER in err and len(err.strip().splitlines()) == 1, err


def test_each_kind_still_loads_as_itself():
    from postgrasp.hardware.config import load_hand_config
    from postgrasp.io.config import load_config

    assert load_hand_config(HAND).name == "emulated-hand"
    assert load_config(PLANNER).name == "twin-table-truth"
