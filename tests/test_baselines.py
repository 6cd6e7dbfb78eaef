"""The baselines (postgrasp.policies' loop policies, postgrasp.baselines, ``postgrasp study baselines``)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import postgrasp as pg
from extras import require
from postgrasp.baselines import baseline_specs, baselines
from postgrasp.errors import ConfigError, PlantError
from postgrasp.executors import run_specs
from postgrasp.plants import TablePlant
from postgrasp.plants.base import motor_jacobian
from postgrasp.policies import ResolvedRate, make_policy
from postgrasp.problem import EffectTable, PlantSpec
from postgrasp.trials import TrialSpec, config_trials, run_chunk, run_trial


@pytest.mark.parametrize("horizon", [1, 3])
def test_planner_policy_trials_are_the_planner_trials(horizon):
    cfg = pg.paper_config("2d", horizon=horizon)
    specs = config_trials(cfg, [(15.0, -8.0), (-15.0, -10.0)], 4, seed=3)
    ours = [TrialSpec.of(s.config, s.target, s.seed, s.key, policy="planner") for s in specs]
    assert run_chunk(ours) == run_chunk(specs)
    assert run_trial(ours[0]).metrics == run_trial(specs[0]).metrics


def test_specs_are_paired_and_runs_reproducible_on_any_executor():
    cfg = pg.paper_config("2d")
    contenders = baselines(4, online=False)
    assert [b.name for b in contenders] == ["random", "greedy", "planner", "planner_best", "resolved_rate",
                                            "nearest_rate"]
    specs = baseline_specs(cfg, contenders, [(10.0, 5.0), (20.0, 0.0)], trials=2, repeats=2, seed=1)
    keys = {b.name: [(s.target, s.key) for s in specs if s.group == b.name] for b in contenders}
    assert all(k == keys["random"] for k in keys.values())
    serial = run_specs(specs)
    pooled = run_specs(specs, workers=2)
    assert [r.metrics for r in serial] == [r.metrics for r in pooled]


def test_random_feasible_stays_feasible_and_draws_apart_from_the_plant():
    cfg = pg.paper_config("2d").replace(task=pg.Task(threshold=1.5, max_steps=400, initial_pose=np.zeros(2)))
    spec = TrialSpec.of(cfg, (60.0, 60.0), 0, (0, 0, 0, 0), policy="random", keep_episode=True)
    ep = run_trial(spec).episode
    assert ep.steps == 400 and ep.motors.min() >= 0 and ep.motors.max() <= 90
    assert ep.motors.min() <= 9 or ep.motors.max() >= 81  # it did wander near a limit and stayed inside
    # same plant stream, other policy stream: the first plant noise is the same for every policy
    a = run_trial(TrialSpec.of(cfg, (60.0, 60.0), 0, (0, 0, 0, 0), policy="planner", keep_episode=True)).episode
    plant = TablePlant(cfg)
    plant.reset(seed=np.random.SeedSequence(0, spawn_key=(0, 0, 0, 0)))
    np.testing.assert_array_equal(plant.apply(int(ep.actions[0])).pose, ep.poses[1])
    assert a.poses.shape[0] > 1


def test_motor_jacobian_is_the_least_squares_fit():
    cfg = pg.paper_config("2d")
    X, Y = cfg.actions.increments, cfg.effects.mu
    J = motor_jacobian(X, Y)
    # normal equations on the moved motors (thumb, index, middle); the unmoved ones get zero columns
    cols = [0, 1, 2]
    Xs = X[:, cols]
    want = np.linalg.solve(Xs.T @ Xs, Xs.T @ Y).T
    np.testing.assert_allclose(J[:, cols], want, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(J[:, 3:], 0.0)


def test_resolved_rate_increment_and_nearest_action():
    cfg = pg.paper_config("2d")
    rr = ResolvedRate(cfg)
    pose, refs, target = np.zeros(2), np.full(5, 45.0), np.array([0.3, -0.2])
    dm = rr.increment(pose, refs, target)
    np.testing.assert_allclose(rr.jacobian @ dm, target, atol=1e-12)  # small error: exact in the linear model
    big = rr.increment(pose, refs, np.array([20.0, 0.0]))
    assert np.max(np.abs(big)) == pytest.approx(3.0)
    raw = np.linalg.pinv(rr.jacobian) @ np.array([20.0, 0.0])
    np.testing.assert_allclose(big / np.linalg.norm(big), raw / np.linalg.norm(raw))  # direction kept
    near = ResolvedRate(cfg, nearest=True)
    from postgrasp.loop import Step, Track

    tr = Track(np.array([20.0, 0.0]), [Step(0, pose, refs, 20.0)])
    (a, _), = near.decide([tr])
    d = [np.sum((cfg.actions.increments[b] - big) ** 2) for b in range(11)]
    assert a == int(np.argmin(d))


def test_table_apply_increment_follows_the_linear_extension():
    # A table that is exactly linear in the increments: the continuous path reproduces apply(a) for δσ_a.
    cfg0 = pg.paper_config("2d")
    J = np.array([[0.2, 0.3, 0.1, 0.0, 0.0], [-0.25, 0.15, -0.1, 0.0, 0.0]])
    mu = cfg0.actions.increments @ J.T
    cfg = cfg0.replace(effects=EffectTable(mu, axes=("tilt", "rotation")))
    a, b = TablePlant(cfg), TablePlant(cfg)
    a.reset(seed=4), b.reset(seed=4)
    for act in (1, 7, 9, 2):
        oa, ob = a.apply(act), b.apply_increment(cfg.actions.increments[act])
        np.testing.assert_allclose(ob.pose, oa.pose, atol=1e-12)
        np.testing.assert_array_equal(ob.motors, oa.motors)
    with pytest.raises(PlantError, match="outside"):
        b.apply_increment([60.0, 0, 0, 0, 0])
    with pytest.raises(PlantError, match="5 finite"):
        b.apply_increment([1.0, 0])


def test_mujoco_apply_increment_is_apply_for_an_action_increment():
    require("mujoco")
    from postgrasp.plants import make_plant
    from postgrasp.plants.mujoco.render import choose_gl

    choose_gl()  # before MuJoCo is first imported in this process: later tests render offscreen
    cfg = pg.paper_config("2d").replace(plant=PlantSpec(kind="mujoco"))
    p = make_plant(cfg)
    p.reset(seed=0)
    s0 = p.save_state()
    o1 = p.apply(2)
    p.restore_state(s0)
    o2 = p.apply_increment(cfg.actions.increments[2])
    np.testing.assert_array_equal(o1.info["angles"], o2.info["angles"])  # the physics (noise is drawn anew)
    np.testing.assert_array_equal(o1.motors, o2.motors)


def test_continuous_episode_metrics():
    cfg = pg.paper_config("2d")
    ep = run_trial(TrialSpec.of(cfg, (10.0, 5.0), 0, (0, 0, 0, 0), policy="resolved_rate", keep_episode=True)).episode
    inc = np.diff(ep.motors, axis=0) / cfg.actions.step
    m = pg.episode_metrics(ep)
    assert m.action_energy == pytest.approx(float((inc ** 2).sum()), rel=1e-12)
    changes = int(np.count_nonzero(np.any(inc[1:] != inc[:-1], axis=1)))
    assert m.switches == changes and m.success


def test_online_baseline_is_run_episode_with_the_learner():
    cfg = pg.paper_config("2d")
    spec = TrialSpec.of(cfg, (15.0, -8.0), 2, (0, 0, 1, 3), policy="planner+online:thompson", keep_episode=True)
    ep = run_trial(spec).episode
    want = pg.run_episode(pg.Planner(cfg), TablePlant(cfg), spec.target,
                          seed=np.random.SeedSequence(2, spawn_key=(0, 0, 1, 3)), online="thompson")
    np.testing.assert_array_equal(ep.actions, want.actions)
    np.testing.assert_array_equal(ep.poses, want.poses)
    with pytest.raises(ConfigError, match="online.method"):
        make_policy("planner+online:kalman", cfg)
    with pytest.raises(ConfigError, match="policy"):
        make_policy("pid", pg.paper_config("2d"))


def test_study_baselines_cli(tmp_path):
    out = tmp_path / "b"
    cmd = [sys.executable, "-m", "postgrasp", "study", "baselines", "--trials", "2", "--repeats", "2", "--out",
           str(out), "--workers", "2", "--quiet"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    doc = json.loads((out / "baselines.json").read_text())
    names = [r["name"] for r in doc["rows"]]
    assert names[:6] == ["random", "greedy", "planner", "planner_best", "resolved_rate", "nearest_rate"]
    assert doc["episodes"] == 2 * 2 * 5 * len(names) and len(doc["targets"]) == 5
    planner = doc["rows"][2]
    assert planner["overall"]["success_rate"]["mean"] == 1.0 and len(planner["per_target"]) == 5
    assert "| planner (H = 3, the paper) |" in (out / "baselines.md").read_text()
    assert (out / "baselines.png").read_bytes()[:4] == b"\x89PNG"
    q = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert q.returncode == 0 and json.loads((out / "baselines.json").read_text()) == doc


@pytest.mark.parametrize("args,needle", [(["--plant", "pendulum"], "--plant"), (["--repeats", "0"], "--repeats"),
                                         (["--best-horizon", "0"], "--best-horizon"), (["--workers", "0"], "--workers")])
def test_study_baselines_bad_input(tmp_path, args, needle):
    p = subprocess.run([sys.executable, "-m", "postgrasp", "study", "baselines", *args, "--out", str(tmp_path / "x")],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and needle in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()
