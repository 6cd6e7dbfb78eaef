"""Online learners (postgrasp.adapt): the model's arithmetic, seeding, the loop hook, configs and errors."""

from __future__ import annotations

import numpy as np
import pytest

import postgrasp as pg
from postgrasp.adapt import (JointGaussian, OnlineEffectTable, OnlineSpec, StructuredMixture, learner_seed,
                             make_learner)
from postgrasp.errors import ConfigError
from postgrasp.io.config import config_to_dict, dump_config, load_config, loads_config

CFG = pg.paper_config("2d")
MU, SIGMA = CFG.effects.mu, CFG.actions.sigma
MIRROR = MU * np.array([1.0, -1.0])  # the rotation axis mirrored: a camera mounted the other way round


def test_kalman_updates_equal_the_batch_gaussian_posterior():
    """Sequential updates give the closed-form posterior of vec(μ) ~ N(μ₀, P₀ ⊗ I) given y = μ_a + ε."""
    spec = OnlineSpec(method="bayes", surprise=1e9)
    model = JointGaussian(MU, SIGMA, spec, thompson=False)
    rng = np.random.default_rng(3)
    acts = rng.integers(1, 11, size=12)
    ys = MIRROR[acts] + rng.normal(0, 0.1, size=(12, 2))
    for a, y in zip(acts, ys):
        model.observe(int(a), np.full(5, 45.0), y)
    P0, r = model.P0, spec.noise_sd**2
    H = np.zeros((12, 11))
    H[np.arange(12), acts] = 1.0
    S = H @ P0 @ H.T + r * np.eye(12)
    K = P0 @ H.T @ np.linalg.inv(S)
    np.testing.assert_allclose(model.mean(), MU + K @ (ys - H @ MU), atol=1e-10)
    np.testing.assert_allclose(model.P, P0 - K @ H @ P0, atol=1e-10)


def test_one_observation_informs_other_actions_and_the_zero_action_stays_zero():
    model = JointGaussian(MU, SIGMA, OnlineSpec(method="bayes"), thompson=False)
    model.observe(2, np.full(5, 45.0), MIRROR[2])
    m = model.mean()
    assert np.all(m[0] == 0.0) and np.all(model.sd()[0] == 0.0)
    # The exact opposite of the observed action moved the opposite way (shared structure).
    assert np.sign(m[5, 1] - MU[5, 1]) == -np.sign(m[2, 1] - MU[2, 1])
    assert abs(m[9, 1] - MU[9, 1]) > 0.05  # an action that also moves the index finger learned too


def test_thompson_samples_follow_the_seeding_contract():
    model = JointGaussian(MU, SIGMA, OnlineSpec(method="thompson"))
    model.reset(seed=7)
    a = [model.table() for _ in range(3)]
    model.reset(seed=7)
    b = [model.table() for _ in range(3)]
    model.reset()
    c = model.table()
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], a[1]) and not np.array_equal(c, a[0])
    assert np.all(a[0][0] == 0.0)


def test_learner_seed_is_a_separate_stream_and_leaves_the_seed_alone():
    ss = np.random.SeedSequence(5, spawn_key=(1, 2))
    child = learner_seed(ss)
    assert ss.n_children_spawned == 0
    assert child.spawn_key == (1, 2, 0x1EA5) and child.entropy == 5
    assert learner_seed(None) is None
    assert learner_seed(5).spawn_key == (0x1EA5,)


def test_off_is_bit_identical_to_no_learning_and_median_matches_the_old_learner():
    plant = pg.TablePlant(CFG, effects=MIRROR)
    a = pg.run_episode(pg.Planner(CFG), plant, [5.0, -5.0], seed=1)
    b = pg.run_episode(pg.Planner(CFG), plant, [5.0, -5.0], seed=1, online="off")
    np.testing.assert_array_equal(a.poses, b.poses)
    c = pg.run_episode(pg.Planner(CFG), plant, [5.0, -5.0], seed=1, online="median")
    d = pg.run_episode(pg.Planner(CFG), plant, [5.0, -5.0], seed=1, online=OnlineEffectTable(MU))
    np.testing.assert_array_equal(c.poses, d.poses)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_thompson_recovers_a_mirrored_axis_where_the_fixed_table_fails(seed):
    plant = pg.TablePlant(CFG, effects=MIRROR)
    fixed = pg.run_episode(pg.Planner(CFG), plant, [6.0, 6.0], seed=seed)
    learned = pg.run_episode(pg.Planner(CFG), plant, [6.0, 6.0], seed=seed, online="thompson")
    assert not fixed.success and learned.success


def test_the_config_method_runs_everywhere_the_episode_runs_and_batches_match_single_runs():
    cfg = CFG.replace(online=OnlineSpec(method="thompson"))
    plants = [pg.TablePlant(cfg, effects=MIRROR) for _ in range(3)]
    targets = [[6.0, 6.0], [-5.0, 4.0], [3.0, -7.0]]
    seeds = [np.random.SeedSequence(0, spawn_key=(i,)) for i in range(3)]
    batch = pg.run_episodes(pg.Planner(cfg), plants, targets, seeds)
    for ep, plant, t, s in zip(batch, plants, targets, seeds):
        one = pg.run_episode(pg.Planner(cfg), plant, t, seed=s)
        np.testing.assert_array_equal(ep.poses, one.poses)
        assert ep.success


def test_online_section_round_trips_with_a_learned_covariance():
    model = JointGaussian(MU, SIGMA, OnlineSpec(method="thompson"))
    for a in (1, 2, 9, 2):
        model.observe(a, np.full(5, 45.0), MIRROR[a])
    learned = model.learned_config(CFG)
    back = loads_config(dump_config(learned))
    np.testing.assert_allclose(back.effects.mu, model.mean())
    np.testing.assert_allclose(back.online.prior_cov, model.P)
    assert back.online.method == "thompson"
    warm = make_learner(back)
    np.testing.assert_allclose(warm.P0, model.P)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"method": "kalman"}, "online.method"),
        ({"method": "bayes", "noise_sd": 0.0}, "online.noise_sd"),
        ({"method": "bayes", "explore": -1.0}, "online.explore"),
        ({"method": "median", "window": 2, "min_samples": 3}, "online.min_samples"),
        ({"method": "bayes", "prior_cov": [[1.0, 2.0], [2.0, 1.0]]}, "online.prior_cov"),  # not positive definite
        ({"method": "bayes", "prior_cov": [[1.0, 0.5], [0.4, 1.0]]}, "online.prior_cov"),  # not symmetric
        ({"method": "bayes", "prior_cov": [1.0, 2.0]}, "online.prior_cov"),
        ({"method": "bayes", "structures": ["joint", "camera"]}, "online.structures"),
        ({"method": "bayes", "structures": ["transform", "linear"]}, "online.structures"),  # no "joint"
        ({"method": "bayes", "structures": ["joint", "joint"]}, "online.structures"),
        ({"method": "bayes", "structures": "joint"}, "online.structures"),
        ({"method": "bayes", "structure_sd": 0.0}, "online.structure_sd"),
    ],
)
def test_bad_online_settings_name_the_field(kwargs, field):
    with pytest.raises(ConfigError) as err:
        OnlineSpec(**kwargs)
    assert err.value.field == field


def test_a_prior_covariance_of_the_wrong_size_names_the_field():
    with pytest.raises(ConfigError) as err:
        CFG.replace(online=OnlineSpec(method="bayes", prior_cov=np.eye(3)))
    assert err.value.field == "online.prior_cov"


def test_cli_online_save_model_then_warm_start(tmp_path):
    from postgrasp.cli import main

    learned = tmp_path / "learned.toml"
    assert main(["simulate", "--preset", "paper-2d", "--target", "6", "4", "--online", "--save-model",
                 str(learned)]) == 0
    cfg = load_config(learned)
    assert cfg.online.method == "optimistic" and cfg.online.prior_cov is not None
    assert main(["simulate", "--config", str(learned), "--target", "6", "4"]) == 0


def test_cli_bad_online_is_one_line_exit_2(tmp_path, capsys):
    from postgrasp.cli import main

    assert main(["simulate", "--preset", "paper-2d", "--target", "6", "4", "--online", "kalman"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "online.method = 'kalman'" in err[0]
    out = tmp_path / "m.toml"
    assert main(["simulate", "--preset", "paper-2d", "--target", "6", "4", "--save-model", str(out)]) == 2
    assert not out.exists()


def test_hardware_runtime_learns_from_the_hand_config_and_logs_the_model(tmp_path):
    pytest.importorskip("mcap")
    from servo_emulator import example_hand_dict

    from postgrasp.hardware.config import hand_config_from_dict
    from postgrasp.hardware.runtime import Runtime, make_io
    from postgrasp.io.mcap import EpisodeLogger

    data = example_hand_dict("/dev/null", 0)
    data["motors"] = {"backend": "plant"}
    data["pose_source"] = {"kind": "plant"}
    data["planner"] = {"config": {**config_to_dict(CFG), "plant": {"kind": "table", "options": {
        "effects": MIRROR.tolist()}}}, "online": "thompson"}
    hand = hand_config_from_dict(data)
    backend, source, _ = make_io(hand)
    log = tmp_path / "run.mcap"
    rt = Runtime(hand, backend, source, target=[6.0, 6.0])
    rt.logger = EpisodeLogger(log, hand.planner, rt.target, source="run")
    res = rt.run()
    assert res.reason == "success" and rt.model is not None
    from mcap.reader import make_reader

    with open(log, "rb") as f:
        n = sum(1 for _ in make_reader(f).iter_messages(topics=["/postgrasp/model"]))
    assert n == res.episode.steps


@pytest.mark.parametrize("search", [None, "exhaustive", "dp", "depth_first", "hybrid"])
def test_a_planner_with_a_learned_table_equals_one_built_from_scratch(search):
    """``Planner.with_effects`` shares the cost terms and the validated config: same plans as a new planner."""
    rng = np.random.default_rng(11)
    base = pg.Planner(CFG, search=search)
    for _ in range(25):
        mu = MU + rng.normal(0.0, 0.4, MU.shape)
        mu[0] = 0.0
        fast = base.with_effects(mu)
        fresh = pg.Planner(CFG.replace(effects=pg.EffectTable(mu, axes=CFG.effects.axes)), search=fast.search.name)
        assert fast.cfg.effects is not CFG.effects and np.array_equal(fast.cfg.effects.mu, mu)
        assert fast.cfg.weights is CFG.weights  # the rest is shared, not re-validated
        pose, motors, target = rng.uniform(-10, 10, 2), rng.uniform(20, 70, 5), rng.uniform(-15, 15, 2)
        prev = int(rng.integers(0, 11))
        a, b = fast.plan(pose, motors, target, prev), fresh.plan(pose, motors, target, prev)
        assert (a.actions, a.cost) == (b.actions, b.cost)
        base = fast  # a chain of updates, as in an episode


def test_a_learned_table_of_the_wrong_shape_is_a_config_error():
    with pytest.raises(ConfigError, match="effects.mu"):
        pg.Planner(CFG).with_effects(MU[:5])
    with pytest.raises(ConfigError, match="within"):
        pg.Planner(CFG).with_effects(MU * 1e12)


def test_the_mujoco_oracle_table_is_the_committed_calibration():
    """The MuJoCo cell's oracle is examples/mujoco-2d-calibrated.toml's table (the default v3 hand) (rounded to 0.001°)."""
    from pathlib import Path

    from postgrasp.adapt_study import MUJOCO_TABLE

    cal = load_config(Path(__file__).parent.parent / "examples" / "mujoco-2d-calibrated.toml")
    assert np.abs(np.array(MUJOCO_TABLE) - cal.effects.mu).max() <= 5e-4


def test_the_optimistic_table_leans_each_action_towards_the_target_by_its_sd_once_the_mean_misses():
    spec = OnlineSpec(method="optimistic", optimism=0.6)
    model = make_learner(CFG.replace(online=spec))
    model.reset(seed=0)
    error = np.array([3.0, 4.0])
    assert np.array_equal(model.table(error=error), MU)  # no observation yet: the prior mean
    model.observe(1, np.full(5, 45.0), MU[1] + 0.01)  # the mean was right: no optimism
    assert model.missed == 0 and np.array_equal(model.table(error=error), model.mean())
    model.observe(2, np.full(5, 45.0), MIRROR[2])  # missed by far more than the noise: optimism on
    assert model.missed == 1
    sd = np.sqrt(np.diag(model.P))
    want = model.mean() + 0.6 * np.outer(sd, error / 5.0)
    np.testing.assert_allclose(model.table(error=error), want, rtol=0, atol=1e-12)
    assert np.array_equal(model.table(error=error)[0], [0.0, 0.0])  # the zero action has no effect, ever
    assert np.array_equal(model.table(), model.mean())  # without the error: the mean
    with pytest.raises(ConfigError, match="online.method"):
        JointGaussian(MU, SIGMA, spec, thompson=True, optimistic=True)


def test_the_optimistic_learner_fixes_a_mirrored_table_and_leaves_a_correct_one_alone():
    """On a mirrored truth it converges; on the true table it plans exactly as the fixed planner."""
    cfg = CFG.replace(online=OnlineSpec(method="optimistic"))
    for seed in range(3):
        ep = pg.run_episode(pg.Planner(cfg), pg.TablePlant(CFG, effects=MIRROR), (6.0, 4.0), seed=seed)
        assert ep.success
    fixed = pg.run_episode(pg.Planner(CFG), pg.TablePlant(CFG), (10.0, 5.0), seed=1)
    opt = pg.run_episode(pg.Planner(cfg), pg.TablePlant(CFG), (10.0, 5.0), seed=1)
    assert opt.success and opt.steps <= fixed.steps + 1


# ----------------------------------------------------------------------------- the hypotheses' mixture

LINEAR = SIGMA @ np.array([[0.9, -0.4, -0.4, 0.0, 0.0], [0.0, 1.1, 0.35, 0.0, 0.0]]).T  # μ = σJ: motor-linear


def _observe(model, truth, acts, seed=0, sd=0.1):
    rng = np.random.default_rng(seed)
    for a in acts:
        model.observe(int(a), np.full(5, 45.0), truth[a] + rng.normal(0.0, sd, 2))


def test_the_default_gaussian_learners_are_the_mixture_a_prior_cov_is_its_joint_hypothesiss_and_joint_alone_is_one():
    for method in ("bayes", "thompson", "optimistic"):
        model = make_learner(CFG.replace(online=OnlineSpec(method=method)))
        assert isinstance(model, StructuredMixture) and model.name == method
        assert [type(p) for p in model.parts] == [JointGaussian] * 3
    alone = make_learner(CFG.replace(online=OnlineSpec(method="bayes", structures=("joint",))))
    assert type(alone) is JointGaussian
    default = make_learner(CFG.replace(online=OnlineSpec(method="bayes")))
    warm = make_learner(CFG.replace(online=OnlineSpec(method="bayes", prior_cov=np.eye(11))))
    assert type(warm) is StructuredMixture and warm.joint is warm.parts[0]
    np.testing.assert_array_equal(warm.P0, np.eye(11))  # the joint hypothesis's prior
    for p, q in zip(warm.parts[1:], default.parts[1:]):  # the other hypotheses keep their structured priors
        np.testing.assert_array_equal(p.P0, q.P0)


def test_a_tightly_trusted_table_still_recovers_when_it_is_mirrored():
    """A calibration's tight prior (calibrate --online-prior) is the joint hypothesis's: the transform one explains a
    mirror, where the tight joint Gaussian alone would take many steps to unlearn the table."""
    tight = np.diag(np.r_[0.0, np.full(10, 0.15**2)])
    spec = OnlineSpec(method="bayes", prior_cov=tight)
    mix = make_learner(CFG.replace(online=spec))
    one = JointGaussian(MU, SIGMA, spec, thompson=False)
    acts = (9, 8, 3, 2)
    untried = [a for a in range(1, 11) if a not in acts]
    _observe(mix, MIRROR, acts)
    _observe(one, MIRROR, acts)
    assert dict(zip(spec.structures, mix.weights))["transform"] > 0.9
    err = lambda m: np.abs(m.mean()[untried] - MIRROR[untried]).max()  # noqa: E731
    assert err(mix) < 0.25 and err(one) > 4 * err(mix)


def test_the_mixture_is_the_joint_model_until_the_table_misses():
    """Steps the prior table predicts leave the mixture exactly the joint Gaussian (no harm with a right table)."""
    for method in ("bayes", "thompson", "optimistic"):
        spec = OnlineSpec(method=method)
        mix = make_learner(CFG.replace(online=spec), seed=4)
        one = JointGaussian(MU, SIGMA, spec, thompson=method == "thompson", optimistic=method == "optimistic", seed=4)
        error = np.array([3.0, 4.0])
        for a in (1, 2, 9, 7):
            mix.observe(a, np.full(5, 45.0), MU[a] + 0.05)
            one.observe(a, np.full(5, 45.0), MU[a] + 0.05)
            assert mix.missed == 0 and not mix.mixed
            np.testing.assert_array_equal(mix.mean(), one.mean())
            np.testing.assert_array_equal(mix.P, one.P)
            np.testing.assert_array_equal(mix.table(error=error), one.table(error=error))
        mix.observe(2, np.full(5, 45.0), MIRROR[2])  # a miss: the mixture from now on
        assert mix.mixed and not np.array_equal(mix.mean(), one.mean())


@pytest.mark.parametrize("truth, winner", [(MIRROR, "transform"), (LINEAR, "linear")])
def test_the_hypothesis_that_explains_the_steps_takes_the_weight_and_corrects_untried_actions(truth, winner):
    spec = OnlineSpec(method="bayes")
    mix = make_learner(CFG.replace(online=spec))
    one = JointGaussian(MU, SIGMA, spec, thompson=False)
    acts = (9, 8, 3, 2)  # the three motors, and one more step
    untried = [a for a in range(1, 11) if a not in acts]
    err = lambda m: np.abs(m.mean()[untried] - truth[untried]).max()  # noqa: E731
    for seed in range(3):
        mix.reset()
        one.reset()
        _observe(mix, truth, acts, seed=seed)
        _observe(one, truth, acts, seed=seed)
        w = dict(zip(spec.structures, mix.weights))
        assert w[winner] > 0.9, w
        assert err(mix) < 0.75 * err(one)  # the untried actions are predicted better
    assert np.all(mix.mean()[0] == 0.0) and np.all(mix.table(error=np.ones(2))[0] == 0.0)


def test_the_mixture_covariance_is_its_second_moment_and_the_optimism_uses_its_sd():
    spec = OnlineSpec(method="optimistic")
    mix = make_learner(CFG.replace(online=spec))
    _observe(mix, MIRROR, (2, 9))
    w, D = mix.weights, 2
    m = sum(wk * p.m for wk, p in zip(w, mix.parts))
    P = sum(wk * (p.P + (p.m - m) @ (p.m - m).T / D) for wk, p in zip(w, mix.parts))
    np.testing.assert_allclose(mix.mean(), m, atol=1e-12)
    np.testing.assert_allclose(mix.P, P, atol=1e-12)
    error = np.array([3.0, 4.0])
    np.testing.assert_allclose(mix.table(error=error), m + 0.6 * np.outer(np.sqrt(np.diag(P)), error / 5.0), atol=1e-12)
    np.testing.assert_allclose(mix.sd()[:, 0], np.sqrt(np.diag(P)), atol=1e-12)
    state = mix.state()
    assert set(state["weights"]) == set(spec.structures) and state["cov"].shape == (11, 11)


def test_the_mixture_thompson_samples_follow_the_seeding_contract_and_save_model_round_trips():
    model = make_learner(CFG.replace(online=OnlineSpec(method="thompson")))
    draws = []
    for _ in range(2):
        model.reset(seed=5)
        _observe(model, MIRROR, (2, 9, 1))
        assert model.mixed
        draws.append([model.table() for _ in range(4)])
    for x, y in zip(*draws):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(draws[0][0], draws[0][1])
    back = loads_config(dump_config(model.learned_config(CFG)))
    np.testing.assert_allclose(back.online.prior_cov, model.P, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(back.effects.mu, model.mean(), rtol=1e-12, atol=1e-12)
    assert back.online.structures == CFG.online.structures
    warm = make_learner(back)  # a warm start: the posterior as the joint hypothesis's prior
    assert type(warm) is StructuredMixture
    np.testing.assert_allclose(warm.P0, model.P, rtol=1e-12, atol=1e-12)


def test_structures_round_trip_through_a_config_file():
    cfg = CFG.replace(online=OnlineSpec(method="bayes", structures=("joint", "linear"), structure_sd=0.2))
    back = loads_config(dump_config(cfg))
    assert back.online.structures == ("joint", "linear") and back.online.structure_sd == 0.2
    assert [p.name for p in make_learner(back).parts] == ["bayes", "bayes"]
