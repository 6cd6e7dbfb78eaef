"""The state-dependent learner (``[online] model = "motor_linear"``, postgrasp.adapt.MotorLinearGaussian)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

import postgrasp as pg
from postgrasp.adapt import JointGaussian, MotorLinearGaussian, OnlineSpec, StructuredMixture, make_learner
from postgrasp.errors import ConfigError
from postgrasp.io.config import dump_config, load_config, loads_config
from postgrasp.problem import EffectTable, PlantSpec

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
_spec = importlib.util.spec_from_file_location("state_dependent_learning", EXAMPLES / "state_dependent_learning.py")
_EXAMPLE = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_EXAMPLE)
JAC = load_config(EXAMPLES / "mujoco-2d-spread-jacobian.toml")  # the v3 hand's calibrated motor-linear fit
E = JAC.effects
CONSTANT = JAC.replace(effects=EffectTable(E.mu, axes=E.axes))  # its μ, no slopes
TRUTH = JAC.replace(effects=EffectTable(E.mu, axes=E.axes, jacobian=3.0 * E.jacobian, reference=E.reference),
                    plant=PlantSpec(kind="table", noise_sd=0.1))


def _walk(cfg, steps, seed=0, noise=0.1):
    """(action, references, observed change) of a random walk of feasible actions (the example's)."""
    return _EXAMPLE.random_walk(cfg, steps, seed, noise)


def _predict(tab, a, m):
    return tab.delta(np.asarray(m, dtype=float)[None], np.array([a]))[0]


def test_kalman_updates_equal_the_batch_gaussian_posterior_of_mu_and_the_slopes():
    spec = OnlineSpec(method="bayes", model="motor_linear", surprise=1e9)
    model = MotorLinearGaussian(CONSTANT.effects, JAC.actions.sigma, JAC.motors.initial, spec, thompson=False)
    walk = _walk(TRUTH, 25, seed=4)
    for a, m, y in walk:
        model.observe(a, m, y)
    F = model.n_params
    Hm = np.zeros((len(walk), F))
    for t, (a, m, _) in enumerate(walk):
        Hm[t, model._index(a)] = model._features(m)
    Y = np.array([y for _, _, y in walk])
    S0, r = model.P0, spec.noise_sd**2
    K = S0 @ Hm.T @ np.linalg.inv(Hm @ S0 @ Hm.T + r * np.eye(len(walk)))
    np.testing.assert_allclose(model.m, model.prior + K @ (Y - Hm @ model.prior), atol=1e-9)
    np.testing.assert_allclose(model.P, S0 - K @ Hm @ S0, atol=1e-9)


def test_the_table_is_state_dependent_and_the_zero_action_has_no_slopes():
    model = make_learner(CONSTANT.replace(online=OnlineSpec(method="bayes", model="motor_linear")))
    assert isinstance(model, MotorLinearGaussian)
    for a, m, y in _walk(TRUTH, 60, seed=1):
        model.observe(a, m, y)
    tab = model.table()
    assert isinstance(tab, EffectTable) and not tab.constant
    np.testing.assert_array_equal(tab.reference, JAC.motors.initial)
    m0, m1 = np.array(JAC.motors.initial, float), np.array(JAC.motors.initial, float) + 20.0
    # The zero action moves no motor: it has no slopes to learn (its μ, the calibrated drift, may be learned).
    np.testing.assert_array_equal(_predict(tab, 0, m0), _predict(tab, 0, m1))
    assert np.all(tab.jacobian[0] == 0.0)
    assert not np.allclose(_predict(tab, 3, m0), _predict(tab, 3, m1))  # slopes were learned


def test_it_learns_the_slopes_the_constant_table_cannot_and_predicts_better():
    walk = _walk(TRUTH, 200, seed=2)
    models = {k: make_learner(CONSTANT.replace(online=OnlineSpec(method="bayes", model=k))) for k in ("table", "motor_linear")}
    assert isinstance(models["table"], (JointGaussian, StructuredMixture))
    late = {k: [] for k in models}
    for t, (a, m, y) in enumerate(walk):
        for k, model in models.items():
            tab = model.table()
            pred = _predict(tab, a, m) if isinstance(tab, EffectTable) else tab[a]
            if t >= 150:
                late[k].append(np.linalg.norm(pred - _predict(TRUTH.effects, a, m)))
            model.observe(a, m, y)
    assert np.mean(late["motor_linear"]) < 0.6 * np.mean(late["table"])
    assert np.mean(late["motor_linear"]) < 0.2


def test_auto_follows_the_config_table_and_a_constant_learner_on_a_motor_linear_table_is_refused():
    assert isinstance(make_learner(JAC.replace(online=OnlineSpec(method="bayes"))), MotorLinearGaussian)
    assert isinstance(make_learner(CONSTANT.replace(online=OnlineSpec(method="bayes"))), (JointGaussian, StructuredMixture))
    for method, model in (("median", "auto"), ("bayes", "table")):
        with pytest.raises(ConfigError) as e:
            make_learner(JAC.replace(online=OnlineSpec(method=method, model=model)))
        assert e.value.field == "online.method" and "motor_linear" in str(e.value)


def test_an_unknown_model_names_the_field():
    with pytest.raises(ConfigError) as e:
        OnlineSpec(method="bayes", model="linear")
    assert e.value.field == "online.model"
    with pytest.raises(ConfigError) as e:
        OnlineSpec(gradient_sd=-1.0)
    assert e.value.field == "online.gradient_sd"


def test_a_planner_given_an_effect_table_equals_one_built_from_scratch():
    model = make_learner(CONSTANT.replace(online=OnlineSpec(method="bayes", model="motor_linear")))
    for a, m, y in _walk(TRUTH, 30, seed=5):
        model.observe(a, m, y)
    eff = model.table()
    base = pg.Planner(CONSTANT)
    fast, fresh = base.with_effects(eff), pg.Planner(CONSTANT.replace(effects=eff))
    for a, m, y in _walk(TRUTH, 5, seed=7):
        model.observe(a, m, y)
    again = fast.with_effects(model.table())  # the same kind of table: the fast path (a rebind)
    assert not np.array_equal(again.cfg.effects.jacobian, fast.cfg.effects.jacobian)
    m0 = np.array(CONSTANT.motors.initial, dtype=float)
    for pose, motors, target in (([0.0, 0.0], m0, [10.0, -5.0]), ([3.0, 1.0], m0 + 15.0, [-15.0, 10.0])):
        p, q = (pl.plan(pose, motors, target) for pl in (fast, fresh))
        assert p.actions == q.actions and p.cost == q.cost
    p, q = again.plan([0.0, 0.0], m0, [10.0, -5.0]), pg.Planner(CONSTANT.replace(effects=again.cfg.effects)).plan(
        [0.0, 0.0], m0, [10.0, -5.0])
    assert p.actions == q.actions and p.cost == q.cost


def test_an_episode_learns_online_on_a_motor_linear_config_and_beats_a_wrong_prior():
    wrong = JAC.replace(effects=EffectTable(E.mu * np.array([1.0, -1.0]), axes=E.axes, jacobian=E.jacobian,
                                            reference=E.reference))
    plant_cfg = JAC.replace(plant=PlantSpec(kind="table", noise_sd=0.1))
    planner = pg.Planner(wrong)
    runs = {}
    for online in (None, "optimistic"):
        ok = 0
        for seed in range(4):
            ep = pg.run_episode(planner, pg.TablePlant(plant_cfg, seed=seed), np.array([0.0, 15.0]), seed=seed,
                                online=online, stop_on_plant_error=True)
            ok += bool(ep.success)
        runs[online] = ok
    assert runs["optimistic"] == 4 and runs[None] < 4


def test_the_learned_config_round_trips_with_its_slopes_and_covariance(tmp_path):
    model = make_learner(CONSTANT.replace(online=OnlineSpec(method="bayes", model="motor_linear")))
    for a, m, y in _walk(TRUTH, 40, seed=6):
        model.observe(a, m, y)
    path = tmp_path / "learned.toml"
    path.write_text(dump_config(model.learned_config(CONSTANT)))
    back = load_config(path)
    assert back.online.model == "motor_linear" and back.online.prior_cov.shape == (model.n_params,) * 2
    np.testing.assert_allclose(back.effects.mu, model.mean(), atol=1e-9)
    np.testing.assert_allclose(back.effects.jacobian, model.effects.jacobian, atol=1e-9)
    warm = make_learner(back)
    assert isinstance(warm, MotorLinearGaussian)
    np.testing.assert_allclose(warm.m, model.m, atol=1e-9)
    np.testing.assert_allclose(warm.P, model.P, atol=1e-9)


def test_a_prior_covariance_of_neither_size_names_the_field():
    A = JAC.actions.sigma.shape[0]
    with pytest.raises(ConfigError) as e:
        JAC.replace(online=OnlineSpec(method="bayes", prior_cov=np.eye(A + 1)))
    assert e.value.field == "online.prior_cov" and "motor-linear" in str(e.value)


def test_thompson_samples_follow_the_seeding_contract():
    cfg = CONSTANT.replace(online=OnlineSpec(method="thompson", model="motor_linear"))
    model = make_learner(cfg, seed=3)
    a = [model.table().jacobian for _ in range(2)]
    model.reset(seed=3)
    b = [model.table().jacobian for _ in range(2)]
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], a[1])


def test_the_config_file_names_a_bad_model():
    with pytest.raises(ConfigError) as e:
        loads_config(dump_config(JAC).replace('model = "auto"', 'model = "quadratic"'))
    assert e.value.field == "online.model" and "quadratic" in str(e.value)
