"""``postgrasp reproduce --plant mujoco``: bad input, a tiny real run, the worker count, the calibration path."""

import json

import numpy as np
import pytest
from extras import needs

from postgrasp.cli import main

CALIBRATED = "examples/mujoco-v2-2d-calibrated.toml"
#: What the table-plant reproduce writes; the MuJoCo run writes the same (and, with --calibrate, more).
TABLE_FILES = {"results.json", "table2.md", "table3.md", "horizon.md", "fig1.png", "fig2.png", "trials.jsonl",
             "trials.csv", "results.csv"}


def _error(capsys, args, tmp_path):
    out = tmp_path / "never"
    rc = main(["reproduce", *args, "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("postgrasp reproduce: error: ")
    assert not out.exists()
    return err


@pytest.mark.parametrize(
    "args, starts",
    [
        (["--plant", "kuka"], "--plant = 'kuka': must be one of table, mujoco"),
        (["--plant", "mujoco", "--calibrate", "--config", CALIBRATED], f"--config = '{CALIBRATED}': cannot be combined"),
        (["--plant", "mujoco"], "--plant = 'mujoco': needs --calibrate"),
        (["--calibrate"], "--calibrate = True: is for --plant mujoco"),
        (["--config", CALIBRATED], f"--config = '{CALIBRATED}': is for --plant mujoco"),
        # checked once the mujoco extra is found (without it, that is the error: test_newcomer_extras)
        pytest.param(["--plant", "mujoco", "--calibrate", "--starts", "0"], "--starts = 0: must be >= 1",
                     marks=needs.mujoco),
        pytest.param(["--plant", "mujoco", "--config", CALIBRATED, "--starts", "5"], "--starts = 5: is for --calibrate",
                     marks=needs.mujoco),
        pytest.param(["--plant", "mujoco", "--config", "examples/mujoco-v2-tilt-calibrated.toml"], "has pose axes ['tilt']",
                     marks=needs.mujoco),
        pytest.param(["--plant", "mujoco", "--config", "no/such.toml"], "no/such.toml",
                     marks=needs.mujoco),
        pytest.param(["--plant", "mujoco", "--config", CALIBRATED, "--workers", "0"], "--workers = 0",
                     marks=needs.mujoco),
    ],
)
def test_bad_input_is_one_line_exit_2_nothing_written(capsys, tmp_path, args, starts):
    assert starts in _error(capsys, args, tmp_path)


@needs.mujoco
def test_a_table_plant_config_is_refused(capsys, tmp_path):
    cfg = tmp_path / "table.toml"
    assert main(["config", "show", "paper-2d", "--out", str(cfg)]) == 0
    capsys.readouterr()
    err = _error(capsys, ["--plant", "mujoco", "--config", str(cfg)], tmp_path)
    assert f"--config = '{cfg}': is a config of the table plant" in err


def test_tilt_config_is_the_shipped_single_axis_table():
    from postgrasp.experiments import tilt_config
    from postgrasp.io.config import load_config

    two, tilt = load_config(CALIBRATED), load_config("examples/mujoco-v2-tilt-calibrated.toml")
    derived = tilt_config(two)
    np.testing.assert_array_equal(derived.effects.mu, tilt.effects.mu)
    assert derived.effects.axes == ("tilt",) and derived.task.threshold == tilt.task.threshold == 1.0
    np.testing.assert_array_equal(derived.task.Q, tilt.task.Q)
    assert derived.plant == two.plant and derived.task.max_steps == two.task.max_steps


def test_a_reused_grasp_gives_the_same_trial_to_the_bit():
    pytest.importorskip("mujoco")
    import postgrasp.plants.mujoco.plant as plant
    from postgrasp.io.config import load_config
    from postgrasp.trials import TrialSpec, run_trial

    spec = TrialSpec.of(load_config(CALIBRATED), (-10.0, 8.0), 0, (0, 1, 2, 0), "two_dim", keep_episode=True)
    plant._GRASPS.clear()
    fresh = run_trial(spec).episode  # closes the hand
    reused = run_trial(spec).episode  # restores the grasp of this process
    assert plant._GRASPS
    np.testing.assert_array_equal(fresh.poses, reused.poses)
    np.testing.assert_array_equal(fresh.actions, reused.actions)


def _doc(folder):
    doc = json.loads((folder / "results.json").read_text())
    doc.pop("provenance")
    doc.pop("seconds")
    doc.pop("calibration", None)
    doc.pop("config_source")
    doc.pop("plant_note")
    return doc


@pytest.mark.slow
def test_a_tiny_run_writes_the_table_reproduce_files_and_any_worker_count_gives_the_same(tmp_path, capsys):
    pytest.importorskip("mujoco")
    runs = {}
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        rc = main(["reproduce", "--plant", "mujoco", "--config", CALIBRATED, "--trials", "1", "--quiet",
                   "--workers", str(workers), "--out", str(out)])
        assert rc == 1  # on v2 (CALIBRATED) [20, 0] is out of reach and [-15, -10] slips: reported, not dropped
        assert {p.name for p in out.iterdir()} == TABLE_FILES
        runs[workers] = _doc(out)
    assert runs[1] == runs[2]
    doc = runs[1]
    assert doc["plant"] == "mujoco" and doc["total_trials"] == 16
    # the same schema as the table reproduce, plus the table plant's document next to it
    assert set(doc["table_plant"]) <= set(doc) and doc["table_plant"]["total_trials"] == 16
    rows = {tuple(r["target"]): r for r in doc["two_dim"]}
    assert len(rows) == 5 and sum(rows[(20.0, 0.0)]["outcomes"].values()) == 1
    assert rows[(20.0, 0.0)]["outcomes"]["success"] == 0
    text = capsys.readouterr().out
    assert "Table 2. Single-axis pose adjustment, mujoco plant" in text and "table 100 %" in text


@pytest.mark.slow
def test_calibrate_then_config_of_its_output_is_the_same_run(tmp_path):
    pytest.importorskip("mujoco")
    a, b = tmp_path / "cal", tmp_path / "cfg"
    base = ["reproduce", "--plant", "mujoco", "--trials", "1", "--quiet"]
    assert main([*base, "--calibrate", "--starts", "3", "--out", str(a)]) in (0, 1)
    assert {p.name for p in a.iterdir()} == TABLE_FILES | {"calibrated.toml", "calibration.md"}
    cal = json.loads((a / "results.json").read_text())["calibration"]
    assert cal["starts"] == 3 and cal["probes"] == 33 and cal["command"].startswith("postgrasp calibrate --plant mujoco")
    assert main([*base, "--config", str(a / "calibrated.toml"), "--out", str(b)]) in (0, 1)
    assert _doc(a) == _doc(b)
