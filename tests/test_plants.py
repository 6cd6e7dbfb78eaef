import numpy as np
import pytest

import postgrasp as pg
from postgrasp import PlantSpec, paper_config
from postgrasp.errors import ConfigError
from postgrasp.plants import make_plant


def test_table_plant_follows_eq3():
    cfg = pg.paper_config("2d")
    plant = pg.TablePlant(cfg)
    plant.reset(seed=5)
    obs = plant.apply(9)
    rng = np.random.default_rng(5)
    rho = rng.uniform(-0.1, 0.1)
    xi = rng.normal(0, 0.1, 2)
    np.testing.assert_array_equal(obs.pose, (1 + rho) * cfg.effects.mu[9] + xi)
    np.testing.assert_array_equal(obs.motors, [45, 48, 42, 45, 45])


def test_noise_free_plant_is_the_table():
    cfg = pg.paper_config("2d").replace(plant=pg.PlantSpec(effect_error=0.0, noise_sd=0.0))
    plant = pg.TablePlant(cfg, seed=0)
    plant.reset()
    for a in (1, 2, 3, 9):
        obs = plant.apply(a)
    np.testing.assert_allclose(obs.pose, cfg.effects.mu[[1, 2, 3, 9]].sum(0))


def test_seeding_contract():
    cfg = pg.paper_config("tilt")
    p = pg.TablePlant(cfg)
    a = [p.reset(seed=3).pose] + [p.apply(2).pose for _ in range(3)]
    b = [p.reset(seed=3).pose] + [p.apply(2).pose for _ in range(3)]
    np.testing.assert_array_equal(np.array(a), np.array(b))
    c = [p.reset().pose] + [p.apply(2).pose for _ in range(3)]  # continues the stream: different noise
    assert not np.array_equal(np.array(a), np.array(c))
    assert isinstance(p, pg.Plant)


def test_plant_refuses_bad_actions():
    cfg = pg.paper_config("tilt")
    p = pg.TablePlant(cfg, seed=0)
    p.reset()
    with pytest.raises(pg.PlantError, match="action = 11"):
        p.apply(11)
    for _ in range(15):
        p.apply(1)  # thumb to 90
    with pytest.raises(pg.PlantError, match="outside"):
        p.apply(1)


def test_table_plant_true_table_and_drift_from_plant_options():
    cfg = paper_config("2d")
    truth = -cfg.effects.mu
    opts = {"effects": truth.tolist(), "drift_effects": cfg.effects.mu.tolist(), "drift_step": 2}
    plant = make_plant(cfg.replace(plant=PlantSpec(effect_error=0.0, noise_sd=0.0, options=opts)), seed=0)
    plant.reset(seed=0)
    changes = []
    for _ in range(4):
        before = plant.observe().pose
        changes.append(plant.apply(2).pose - before)
    np.testing.assert_allclose(changes[0], truth[2])
    np.testing.assert_allclose(changes[1], truth[2])
    np.testing.assert_allclose(changes[2], cfg.effects.mu[2])  # the truth drifted after 2 steps
    plant.reset()
    before = plant.observe().pose
    np.testing.assert_allclose(plant.apply(2).pose - before, truth[2])  # a new episode starts before the drift


@pytest.mark.parametrize(
    "opts, field",
    [
        ({"effects": [[1.0, 2.0]]}, "plant.options.effects"),
        ({"effects": "x"}, "plant.options.effects"),
        ({"effekts": 1}, "plant.options.effekts"),
        ({"drift_effects": [[0.0, 0.0]] * 11}, "plant.options.drift_step"),
        ({"drift_effects": [[0.0, 0.0]] * 11, "drift_step": -1}, "plant.options.drift_step"),
    ],
)
def test_table_plant_bad_options_name_the_field(opts, field):
    cfg = paper_config("2d")
    with pytest.raises(ConfigError) as err:
        make_plant(cfg.replace(plant=PlantSpec(options=opts)))
    assert err.value.field == field
