import numpy as np
import pytest

import postgrasp as pg
from postgrasp.io import dump_config, load_config, loads_config


@pytest.mark.parametrize("name", ["paper-2d", "paper-tilt"])
def test_round_trip(name):
    cfg = pg.preset(name)
    text = dump_config(cfg)
    back = loads_config(text)
    assert dump_config(back) == text
    np.testing.assert_array_equal(back.effects.mu, cfg.effects.mu)
    assert back.grasp.support == (3, 4)


def test_minimal_config_gets_defaults():
    cfg = loads_config("[actions]\nsigma = [[1.0], [-1.0], [0.0]]\n[effects]\nmu = [[0.5], [-0.5], [0.0]]\n")
    assert cfg.horizon == 3 and cfg.motors.initial.tolist() == [45.0]
    assert cfg.task.threshold == 1.0 and cfg.weights == pg.CostWeights()


def edit(text, old, new):
    assert old in text
    return text.replace(old, new, 1)


PAPER = dump_config(pg.paper_config("2d"))


@pytest.mark.parametrize(
    "text, field",
    [
        (edit(PAPER, "[weights]\n", "[weights]\nposee = 1.0\n"), "weights.posee"),
        (edit(PAPER, "[plant]", "[plants]"), "plants"),
        (edit(PAPER, "    [0.0, 0.0, 0.0, 0.0, 0.0],\n", "    [0.0, 0.0, 0.0, 0.0],\n"), "actions.sigma"),
        (edit(PAPER, "    [0.4, -0.8],\n", ""), "effects.mu"),
        (edit(PAPER, "    [0.4, -0.8],\n", "    [nan, -0.8],\n"), "effects.mu"),
        (edit(PAPER, "step = 3.0", "step = inf"), "actions.step"),
        (edit(PAPER, "lower = 0.0\nupper = 90.0", "lower = 90.0\nupper = 0.0"), "motors.upper"),
        (edit(PAPER, "initial = [45.0, 45.0", "initial = [95.0, 45.0"), "motors.initial[0]"),
        (edit(PAPER, "horizon = 3", "horizon = 0"), "planner.horizon"),
        (edit(PAPER, "switching = 0.1", "switching = -0.1"), "weights.switching"),
        (edit(PAPER, "max_steps = 50", "max_steps = 50\ntarget = [1.0]"), "task.target"),
        (edit(PAPER, 'support = ["ring", "pinky"]', 'support = ["ring", "toe"]'), "grasp.support"),
        (edit(PAPER, "pose = 1.0", 'pose = "one"'), "weights.pose"),
        ("this is [not toml", "config"),
    ],
)
def test_bad_configs_name_the_field(text, field):
    with pytest.raises(pg.ConfigError) as err:
        loads_config(text)
    assert err.value.field == field
    assert "\n" not in str(err.value)


def test_missing_file(tmp_path):
    with pytest.raises(pg.ConfigError, match="no such file"):
        load_config(tmp_path / "nope.toml")


def test_a_minimal_config_has_every_dataclass_default():
    """A config file's defaults are the dataclass field defaults (written once, in problem.py)."""
    cfg = loads_config("[actions]\nsigma = [[1.0, 0.0], [-1.0, 0.0]]\n[effects]\nmu = [[0.5, 1.0], [-0.5, 0.0]]\n")
    assert cfg.actions.step == pg.ActionSet.step
    ref = pg.MotorRange(initial=pg.MotorRange.default_initial(2))
    assert (cfg.motors.lower, cfg.motors.upper, cfg.motors.margin) == (ref.lower, ref.upper, ref.margin)
    assert cfg.motors.initial.tolist() == ref.initial.tolist() == [45.0, 45.0]
    assert cfg.weights == pg.CostWeights() and cfg.plant == pg.PlantSpec() and cfg.grasp.support == ()
    assert cfg.task.threshold == pg.Task.default_threshold(2) == 1.5 and cfg.task.max_steps == pg.Task.max_steps
    assert cfg.horizon == pg.Config.horizon and cfg.search == pg.Config.search and cfg.name == pg.Config.name


def test_known_keys_are_the_dataclass_fields():
    from dataclasses import fields

    for section, cls in [("motors", pg.MotorRange), ("task", pg.Task), ("plant", pg.PlantSpec)]:
        with pytest.raises(pg.ConfigError) as err:
            loads_config(edit(PAPER, f"[{section}]\n", f"[{section}]\nbogus = 1\n"))
        assert err.value.reason == f"unknown key (known: {', '.join(f.name for f in fields(cls))})"


def test_dump_writes_every_field_it_reads():
    from postgrasp.io.config import SECTIONS, config_to_dict

    cfg = loads_config(edit(PAPER, "max_steps = 50", "max_steps = 50\ntarget = [1.0, 2.0]"))
    data = config_to_dict(cfg)
    assert list(data) == ["name", *SECTIONS] and data["task"]["target"] == [1.0, 2.0]
    assert loads_config(dump_config(cfg)).task.target.tolist() == [1.0, 2.0]
