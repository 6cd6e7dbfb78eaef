import numpy as np
import pytest

import postgrasp as pg


def test_paper_config_shapes():
    cfg = pg.paper_config("2d")
    assert cfg.actions.sigma.shape == (11, 5) and cfg.effects.mu.shape == (11, 2)
    assert pg.paper_config("tilt").effects.mu.shape == (11, 1)
    assert cfg.horizon == 3 and pg.paper_config("2d", horizon=1).horizon == 1
    assert cfg.task.threshold == 1.5 and pg.paper_config("tilt").task.threshold == 1.0
    # every action has an exact opposite in sigma (DESIGN.md, "Known facts")
    assert cfg.actions.opposites().tolist() == [0, 4, 5, 6, 1, 2, 3, 8, 7, 10, 9]


def test_arrays_are_read_only():
    cfg = pg.paper_config("2d")
    with pytest.raises(ValueError):
        cfg.effects.mu[0, 0] = 1.0


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: pg.ActionSet([[1, 0], [0]]), "actions.sigma"),
        (lambda: pg.ActionSet([[1, np.nan]]), "actions.sigma"),
        (lambda: pg.ActionSet([[1.0]], step=0), "actions.step"),
        (lambda: pg.ActionSet([[1.0]], names=["a", "b"]), "actions.names"),
        (lambda: pg.EffectTable([[np.inf]]), "effects.mu"),
        (lambda: pg.MotorRange(90, 0, [45.0]), "motors.upper"),
        (lambda: pg.MotorRange(0, 90, [95.0]), "motors.initial[0]"),
        (lambda: pg.MotorRange(0, 90, [45.0], margin=-1), "motors.margin"),
        (lambda: pg.CostWeights(pose=-1), "weights.pose"),
        (lambda: pg.CostWeights(switching=float("nan")), "weights.switching"),
        (lambda: pg.Task([0.0], threshold=0), "task.threshold"),
        (lambda: pg.Task([0.0, 0.0], Q=[[1, 2], [0, 1]]), "task.Q"),
        (lambda: pg.Task([0.0, 0.0], Q=[[1, 0], [0, -1]]), "task.Q"),
        (lambda: pg.paper_config("2d").replace(horizon=0), "planner.horizon"),
        (lambda: pg.paper_config("2d").replace(search="fast"), "planner.search"),
        (lambda: pg.paper_config("2d").replace(effects=pg.EffectTable(np.zeros((10, 2)))), "effects.mu"),
        (lambda: pg.paper_config("2d").replace(task=pg.Task([0.0])), "task.initial_pose"),
        (lambda: pg.PlantSpec(kind="robot"), "plant.kind"),
        (lambda: pg.paper_config("3d"), "task"),
        (lambda: pg.EffectTable([[1.0]], jacobian=[[[0.1, 0.2]]]), "effects.reference"),
        (lambda: pg.EffectTable([[1.0]], jacobian=[[[0.1], [0.2]]], reference=[0.0]), "effects.jacobian"),
        (lambda: pg.EffectTable([[1.0]], reference=[0.0]), "effects.reference"),
        (lambda: pg.paper_config("tilt").replace(
            effects=pg.EffectTable(np.zeros((11, 1)), jacobian=np.zeros((11, 1, 4)), reference=np.zeros(4))),
         "effects.jacobian"),
    ],
)
def test_validation_names_the_field(make, field):
    with pytest.raises(pg.ConfigError) as err:
        make()
    assert err.value.field == field
    assert str(err.value).startswith(field + " = ")
    assert "\n" not in str(err.value)


def test_opposites_absent():
    assert pg.ActionSet([[1.0], [2.0]]).opposites() is None


def test_one_number_validator_names_field_and_value():
    from postgrasp.validation import number

    assert number("x", 3) == 3.0 and isinstance(number("x", 3), float)
    assert number("n", np.int64(4), integer=True) == 4
    for value, rule, reason in [
        (True, {}, "must be a number"), ("1", {}, "must be a number"), (float("nan"), {}, "must be finite"),
        (0.0, {"positive": True}, "must be > 0"), (-1, {"nonneg": True}, "must be >= 0"),
        (1.5, {"integer": True}, "must be an integer"), (0, {"integer": True, "lo": 1}, "must be >= 1"),
        (21, {"integer": True, "hi": 20}, "must be <= 20"),
    ]:
        with pytest.raises(pg.ConfigError) as err:
            number("a.b", value, **rule)
        assert (err.value.field, err.value.reason) == ("a.b", reason)
        assert str(err.value) == f"a.b = {value!r}: {reason}"


def test_input_error_is_a_config_error_for_a_bad_call_argument():
    with pytest.raises(pg.InputError) as err:
        pg.paper_config("3d")
    assert isinstance(err.value, pg.ConfigError) and err.value.field == "task"


def test_size_dependent_defaults():
    assert pg.MotorRange.default_initial(3).tolist() == [45.0] * 3
    assert pg.MotorRange().initial.tolist() == pg.MotorRange.default_initial(5).tolist()
    assert [pg.Task.default_threshold(d) for d in (1, 2, 3)] == [1.0, 1.5, 1.5]
    assert pg.Task.default_threshold(1) == pg.Task(initial_pose=[0.0]).threshold
