import numpy as np
import pytest

import postgrasp as pg
from postgrasp.calibration import OnlineEffectTable, calibrate
from postgrasp.cli import main
from postgrasp.io.config import dump_config, load_config, loads_config


def _true_table(seed=3):
    """A made-up true table with exact opposites (not the paper's values)."""
    rng = np.random.default_rng(seed)
    mu = np.zeros((11, 2))
    mu[1:4] = rng.uniform(-1.5, 1.5, size=(3, 2))
    mu[4:7] = -mu[1:4]
    mu[7] = rng.uniform(-1.5, 1.5, 2)
    mu[8] = -mu[7]
    mu[9] = rng.uniform(-1.5, 1.5, 2)
    mu[10] = -mu[9]
    return mu


def test_noise_free_table_plant_is_recovered_exactly():
    cfg = pg.paper_config("2d").replace(plant=pg.PlantSpec(effect_error=0.0, noise_sd=0.0))
    true = _true_table()
    res = calibrate(pg.TablePlant(cfg, effects=true, seed=0), cfg, starts=3, walk=3, seed=1)
    np.testing.assert_allclose(res.mu, true, atol=1e-12)
    assert res.spread.max() < 1e-12
    assert res.kept.tolist() == [3] * 11 and res.probes.tolist() == [3] * 11


def test_noisy_table_plant_is_recovered_by_the_median():
    cfg = pg.paper_config("2d")  # rho ~ U(-0.1, 0.1), noise 0.1 deg
    true = _true_table(7)
    res = calibrate(pg.TablePlant(cfg, effects=true, seed=4), cfg, starts=60, walk=4, seed=2)
    assert np.max(np.abs(res.mu - true)) < 0.08
    # the spread estimates the per-step scatter (noise 0.1 plus up to 10 % of the effect)
    assert np.all(res.spread > 0.05) and np.all(res.spread < 0.3)
    assert np.isnan(res.margin_effect).all()  # the table plant reports no margin


def test_calibration_is_reproducible_from_its_seed():
    cfg = pg.paper_config("tilt")
    a = calibrate(pg.TablePlant(cfg), cfg, starts=5, seed=9).mu
    b = calibrate(pg.TablePlant(cfg), cfg, starts=5, seed=9).mu
    np.testing.assert_array_equal(a, b)


def test_to_config_round_trips_through_toml():
    cfg = pg.paper_config("2d").replace(plant=pg.PlantSpec(effect_error=0.0, noise_sd=0.0))
    true = _true_table(1)
    res = calibrate(pg.TablePlant(cfg, effects=true), cfg, starts=2, seed=0)
    new = res.to_config(cfg)
    back = loads_config(dump_config(new))
    np.testing.assert_allclose(back.effects.mu, true)
    assert back.effects.axes == ("tilt", "rotation")
    assert "| a9 |" in res.markdown(cfg.effects.mu)


def test_bad_arguments_are_config_errors():
    cfg = pg.paper_config("tilt")
    with pytest.raises(pg.ConfigError, match="starts"):
        calibrate(pg.TablePlant(cfg), cfg, starts=0)
    with pytest.raises(pg.ConfigError, match="walk"):
        calibrate(pg.TablePlant(cfg), cfg, starts=1, walk=-1)


def test_online_table_uses_the_median_of_a_window():
    online = OnlineEffectTable(np.zeros((3, 2)), window=3, min_samples=2)
    online.update(1, [1.0, 0.0])
    np.testing.assert_array_equal(online.mu[1], [0.0, 0.0])  # prior until min_samples
    for v in (2.0, 100.0, 3.0):
        online.update(1, [v, -v])
    np.testing.assert_array_equal(online.mu[1], [3.0, -3.0])  # window (2, 100, 3): median 3
    assert online.counts().tolist() == [0, 3, 0]


def test_cli_calibrate_table_plant(tmp_path, capsys):
    out = tmp_path / "cal.toml"
    rc = main(["calibrate", "--plant", "table", "--preset", "paper-2d", "--starts", "40", "--seed", "1",
               "--out", str(out), "--quiet"])
    assert rc == 0
    cal = load_config(out)
    np.testing.assert_allclose(cal.effects.mu, pg.paper_config("2d").effects.mu, atol=0.1)
    assert "grasp kept in 440/440" in capsys.readouterr().out


def test_cli_calibrate_bad_input_exits_2(tmp_path, capsys):
    assert main(["calibrate", "--plant", "table", "--starts", "0"]) == 2
    assert "--starts" in capsys.readouterr().err
    assert main(["calibrate", "--plant", "table", "--out", str(tmp_path / "x.txt")]) == 2


def test_cli_grasp_floor_needs_a_plant_margin(capsys):
    assert main(["calibrate", "--plant", "table", "--starts", "2", "--grasp-floor", "1.0", "--quiet"]) == 2
    assert "--grasp-floor" in capsys.readouterr().err


# ----------------------------------------------------------------------------- the shared statistics


def test_the_median_interval_is_the_order_statistic_interval_of_the_binomial():
    """Against an enumeration: the widest-coverage-first j with 1 - 2 P(B <= j-1) >= 95 %, B ~ Bin(n, 1/2)."""
    import itertools
    import math

    from postgrasp.calibration import median_interval

    for n in range(1, 26):
        x = np.arange(1.0, n + 1)
        # brute force: P(B <= j-1) by enumerating the 2^n sign patterns (n <= 14), else the binomial sum
        def tail(j):
            if n <= 14:
                return sum(sum(p) <= j - 1 for p in itertools.product((0, 1), repeat=n)) / 2 ** n
            return sum(math.comb(n, i) for i in range(j)) / 2 ** n
        ok = [j for j in range(1, n // 2 + 1) if tail(j) <= 0.025]
        lo, hi = median_interval(x)
        if not ok:
            assert (lo, hi) == (-np.inf, np.inf), n
        else:
            j = max(ok)
            assert (lo, hi) == (x[j - 1], x[n - j]), n
    assert median_interval([3.0, np.nan, 1.0, 2.0, 5.0, 4.0, 6.0]) == (1.0, 6.0)  # NaN ignored: n = 6


def test_effect_statistics_and_the_wide_interval_warning():
    from postgrasp.calibration import CalibrationResult

    rng = np.random.default_rng(0)
    samples = np.stack([np.array([[0.0, 0.0], [1.0, -1.0], [0.05, 2.0]]) + rng.normal(0, 0.1, (3, 2))
                        for _ in range(10)])
    samples[:7, 2, 1] = np.nan  # three samples only: no 95 % interval
    res = CalibrationResult.from_samples(samples, [10, 10, 10], [10, 10, 10], ("tilt", "rotation"), ("z", "a", "b"),
                                         10, 0.0)
    np.testing.assert_allclose(res.mu[1], np.median(samples[:, 1], axis=0))
    assert np.all(res.ci_low[:2] <= res.mu[:2]) and np.all(res.mu[:2] <= res.ci_high[:2])
    assert res.ci_low[2, 1] == -np.inf
    wide = res.wide(moving=[False, True, True])
    assert (2, 0) in wide and (2, 1) in wide and (1, 0) not in wide and all(a != 0 for a, _ in wide)
    warn = res.warning(moving=[False, True, True])
    assert warn.startswith("warning: 2 entries have a 95% confidence interval wider than the value") and "b rotation" in warn


def test_the_state_dependent_margin_model_counts_a_lost_probe_as_the_margin_falling_to_zero():
    from postgrasp.calibration import CalibrationResult

    cfg = pg.paper_config("tilt")
    A = cfg.actions.n_actions
    samples = np.zeros((3, A, 1))
    dm = np.full((3, A, 1), 0.1)
    dm[1, 4] = -0.7  # lost at start 1: the margin before was 0.7
    dm[2, 5] = np.nan  # not probed at start 2
    res = CalibrationResult.from_samples(samples, np.full(A, 3), np.full(A, 3), cfg.effects.axes, cfg.actions.names,
                                         3, 0.0, margin_effect=np.full(A, 0.1), margin_start=np.ones(3),
                                         start_motors=np.array([[45.0] * 5, [30.0] * 5, [60.0] * 5]),
                                         margin_samples=dm)
    g = res.margin_model(cfg, minimum=0.3, bandwidth=2.0)
    assert g.margin_anchor_effect[1, 4, 0] == -0.7 and g.margin_anchor_effect[2, 5, 0] == 0.1  # the median
    assert g.margin_at([30.0] * 5)[4, 0] == pytest.approx(-0.7)
    assert g.margin_at([45.0] * 5)[4, 0] == pytest.approx(0.1)
    # without per-start data (an older result) the state model is refused by name
    old = CalibrationResult.from_samples(samples, np.full(A, 3), np.full(A, 3), cfg.effects.axes, cfg.actions.names,
                                         3, 0.0, margin_effect=np.full(A, 0.1))
    with pytest.raises(pg.ConfigError) as e:
        old.margin_model(cfg, minimum=0.3, bandwidth=2.0)
    assert e.value.field == "margin_bandwidth"


def test_cli_margin_bandwidth_needs_margin_min(capsys):
    assert main(["calibrate", "--plant", "table", "--starts", "2", "--margin-bandwidth", "5", "--quiet"]) == 2
    assert "--margin-bandwidth" in capsys.readouterr().err
    assert main(["calibrate", "--plant", "table", "--starts", "2", "--margin-min", "1", "--margin-bandwidth", "-1",
                 "--quiet"]) == 2
    assert "--margin-bandwidth" in capsys.readouterr().err


def test_spread_walks_head_for_goals_across_the_workspace():
    from postgrasp.calibration import start_walks

    cfg = pg.paper_config("2d")
    m0 = np.asarray(cfg.motors.initial)
    incr = cfg.actions.increments

    def ends(walks):
        return np.array([m0 + sum((incr[a] for a in w), np.zeros_like(m0)) for w in walks[1:]])

    rand = ends(start_walks(cfg, m0, 40, 30, seed=3))
    far = ends(start_walks(cfg, m0, 40, 30, seed=3, spread=30.0))
    assert start_walks(cfg, m0, 40, 30, seed=3) == start_walks(cfg, m0, 40, 30, seed=3)  # seeded
    assert start_walks(cfg, m0, 40, 30, seed=3, spread=30.0) == start_walks(cfg, m0, 40, 30, seed=3, spread=30.0)
    assert np.all(np.abs(far - m0) <= 30.0 + cfg.actions.step)  # inside the goals' box (one step of slack)
    assert cfg.motors.contains(far).all()
    # the goals are spread uniformly: the ends cover the box, a random walk's stay nearer the grasp
    assert np.abs(far - m0).mean() > 1.5 * np.abs(rand - m0).mean()
    with pytest.raises(pg.InputError) as e:
        calibrate(pg.TablePlant(cfg), cfg, starts=2, spread=0.0)
    assert e.value.field == "spread"
    assert main(["calibrate", "--plant", "table", "--starts", "2", "--spread", "-3", "--quiet"]) == 2


def test_a_motor_linear_table_is_recovered_from_spread_starts(tmp_path):
    from postgrasp.calibration_config import motor_linear_table

    base = pg.paper_config("2d")
    rng = np.random.default_rng(4)
    J = np.zeros((11, 2, 5))
    J[1:, :, :3] = rng.normal(0, 0.01, (10, 2, 3))  # the three moving motors: 0.01° of effect per degree
    truth = base.replace(effects=pg.EffectTable(base.effects.mu, jacobian=J, reference=base.motors.initial),
                         plant=pg.PlantSpec(kind="table", effect_error=0.0, noise_sd=0.02))
    res = calibrate(pg.TablePlant(truth, seed=0), truth, starts=40, walk=20, seed=1, spread=25.0)
    fit = motor_linear_table(res, base, ridge=0.0)
    assert not fit.constant
    np.testing.assert_allclose(fit.reference, base.motors.initial)
    np.testing.assert_allclose(fit.mu, base.effects.mu, atol=0.03)
    np.testing.assert_allclose(fit.jacobian[:, :, :3], J[:, :, :3], atol=0.003)
    assert np.all(fit.jacobian[:, :, 3:] == 0)  # ring and pinky never move: no slope
    # through the CLI: the written config plans with the state-dependent table; a bad ridge is exit 2
    out = tmp_path / "jac.toml"
    assert main(["calibrate", "--plant", "table", "--preset", "paper-2d", "--starts", "12", "--walk", "12",
                 "--spread", "20", "--jacobian", "--out", str(out), "--quiet"]) == 0
    cal = load_config(out)
    assert cal.effects.jacobian.shape == (11, 2, 5) and cal.name.endswith("-jacobian")
    assert pg.Planner(cal).plan([0.0, 0.0], [45.0] * 5, [5.0, 3.0]).actions
    assert main(["calibrate", "--plant", "table", "--starts", "3", "--jacobian", "-1", "--quiet"]) == 2


def test_online_prior_is_the_spread_and_the_medians_variance_floored_at_the_noise():
    from postgrasp.calibration import CalibrationResult

    cfg = pg.paper_config("2d")
    A = cfg.actions.n_actions
    rng = np.random.default_rng(0)
    scale = np.linspace(0.0, 1.0, A)[:, None] * np.ones((1, 2))  # a0 (hold) 0, then rising
    samples = cfg.effects.mu + rng.standard_normal((30, A, 2)) * scale
    samples[:, 3] = np.nan  # an action that never kept the grasp
    kept = np.where(np.arange(A) == 3, 0, 30)
    res = CalibrationResult.from_samples(samples, kept, np.full(A, 30), cfg.effects.axes, cfg.actions.names, 30, 0.0)
    P = res.online_prior(cfg)
    raw = res.spread**2 * (1 + np.pi / 60)  # per entry: n = 30 kept probes
    var = raw.mean(axis=1)
    assert np.allclose(P, np.diag(np.diag(P)))  # diagonal
    assert P[0, 0] == 0.0  # the hold: no increment, no effect to learn
    big = [a for a in range(1, A) if a != 3 and var[a] > cfg.online.noise_sd**2]
    assert len(big) > 4 and np.allclose(np.diag(P)[big], var[big])
    assert np.diag(P)[1] == pytest.approx(cfg.online.noise_sd**2)  # a small spread: the noise floor
    assert P[3, 3] == pytest.approx(np.nanmax(raw))  # no kept probe: the largest variance of an entry
    gone = CalibrationResult.from_samples(np.full((3, A, 2), np.nan), np.zeros(A), np.full(A, 3), cfg.effects.axes,
                                          cfg.actions.names, 3, 0.0)
    with pytest.raises(pg.ConfigError) as e:
        gone.online_prior(cfg)
    assert e.value.field == "online_prior"


def test_cli_online_prior_writes_a_prior_the_learner_starts_from(tmp_path, capsys):
    from dataclasses import replace

    from postgrasp.adapt import make_learner

    out = tmp_path / "cal.toml"
    assert main(["calibrate", "--plant", "table", "--preset", "paper-2d", "--starts", "40", "--online-prior",
                 "--quiet", "--out", str(out)]) == 0
    assert "# [online] prior_cov from the spread" in capsys.readouterr().out
    cfg = load_config(out)
    P = cfg.online.prior_cov
    assert P.shape == (11, 11) and P[0, 0] == 0.0 and np.all(np.diag(P)[1:] >= cfg.online.noise_sd**2 - 1e-12)
    learner = make_learner(cfg.replace(online=replace(cfg.online, method="bayes")))
    assert np.array_equal(learner.P0, P)
    assert main(["simulate", "--config", str(out), "--target", "15", "-8", "--online", "optimistic"]) == 0
