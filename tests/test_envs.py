"""The Gymnasium environments (postgrasp.envs) and the receding-horizon policy over them (postgrasp.policies)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from extras import require

require("gym")

import gymnasium as gym  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import postgrasp as pg  # noqa: E402
from postgrasp.costs import build_terms, evaluate_sequence  # noqa: E402
from postgrasp.envs import MAX_EPISODE_STEPS, PoseAdjustEnv, stage_cost  # noqa: E402
from postgrasp.errors import ConfigError, InputError  # noqa: E402
from postgrasp.presets import TILT_TARGETS, TWO_DIM_TARGETS  # noqa: E402
from postgrasp.problem import MotorRange, PlantSpec  # noqa: E402

TABLE = "postgrasp/PoseAdjust-v0"
MUJOCO = "postgrasp/PoseAdjustMujoco-v0"
ROOT = Path(__file__).resolve().parent.parent
#: Stable-Baselines3 (the ``rl`` extra): its checker, vector env and evaluate_policy.
_no_sb3 = pytest.mark.skipif(importlib.util.find_spec("stable_baselines3") is None,
                             reason="needs the rl extra (pip install torch 'postgrasp[rl]')")


def needs_sb3(test):
    """Skip without Stable-Baselines3, and mark ``rl``: the lane of .ci/run that installs it runs ``-m rl``."""
    return pytest.mark.rl(_no_sb3(test))


@pytest.fixture(scope="module")
def sb3():
    """Stable-Baselines3, imported once for the module (torch's import is most of a test's time)."""
    import stable_baselines3.common.env_checker
    import stable_baselines3.common.evaluation
    import stable_baselines3.common.monitor
    import stable_baselines3.common.vec_env

    return stable_baselines3.common


def _run(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.strip()


def test_import_postgrasp_does_not_import_gymnasium_but_registers_when_it_is():
    assert _run("import sys, postgrasp; print('gymnasium' in sys.modules)") == "False"
    after = "import postgrasp, gymnasium; print(sorted(i for i in gymnasium.registry if i.startswith('postgrasp/')))"
    before = "import gymnasium, postgrasp; print(sorted(i for i in gymnasium.registry if i.startswith('postgrasp/')))"
    expected = str(sorted([TABLE, MUJOCO]))
    assert _run(after) == expected
    assert _run(before) == expected
    probed = ("import importlib.util, postgrasp; importlib.util.find_spec('gymnasium'); import gymnasium; "
              "print(sorted(i for i in gymnasium.registry if i.startswith('postgrasp/')))")
    assert _run(probed) == expected  # probing for the extra does not use the hook up


def test_importing_postgrasp_envs_registers_gymnasiums_idiom():
    # The module that defines the environments registers them when imported, even as the first import.
    expected = str(sorted([TABLE, MUJOCO]))
    first = ("from postgrasp.envs import PoseAdjustEnv; import gymnasium; "
             "print(sorted(i for i in gymnasium.registry if i.startswith('postgrasp/')))")
    assert _run(first) == expected
    idiom = "import gymnasium as gym; print(gym.make('postgrasp.envs:postgrasp/PoseAdjust-v0').spec.max_episode_steps)"
    assert _run(idiom) == "50"


def _check_quietly(env):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=False)
    assert [str(w.message) for w in caught] == []


def test_check_env_table():
    _check_quietly(gym.make(TABLE))
    _check_quietly(gym.make(TABLE, observation="dict", infeasible="terminate"))
    _check_quietly(gym.make(TABLE, task="tilt", render_mode="rgb_array"))


@needs_sb3
def test_sb3_check_env_table(sb3):
    sb3_check_env = sb3.env_checker.check_env
    for kwargs in ({}, {"observation": "dict"}, {"task": "tilt", "infeasible": "terminate"}):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            sb3_check_env(gym.make(TABLE, **kwargs))
        assert [str(w.message) for w in caught] == [], kwargs


def test_check_env_mujoco():
    require("mujoco")
    # In a fresh process: the render check needs the GL back-end chosen before MuJoCo is first imported.
    code = (
        "import warnings, gymnasium as gym, postgrasp\n"
        "from gymnasium.utils.env_checker import check_env\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    check_env(gym.make('postgrasp/PoseAdjustMujoco-v0').unwrapped)\n"
        "print([str(x.message) for x in w])\n"
    )
    assert _run(code) == "[]"


@needs_sb3
@pytest.mark.slow
def test_sb3_check_env_mujoco():
    require("mujoco")
    code = (
        "import warnings, gymnasium as gym, postgrasp\n"
        "from stable_baselines3.common.env_checker import check_env\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    check_env(gym.make('postgrasp/PoseAdjustMujoco-v0'))\n"
        "print([str(x.message) for x in w])\n"
    )
    assert _run(code) == "[]"


def _rollout(env, policy, seed, target=None):
    obs, info = env.reset(seed=seed, options=None if target is None else {"target": target})
    actions, rewards = [], []
    while True:
        a = policy(obs, info)
        actions.append(int(a))
        obs, r, term, trunc, info = env.step(a)
        rewards.append(r)
        if term or trunc:
            return actions, rewards, term, trunc, info


@pytest.mark.parametrize("task,targets", [("2d", TWO_DIM_TARGETS), ("tilt", TILT_TARGETS)])
def test_receding_horizon_through_the_env_is_run_episode(task, targets):
    env = gym.make(TABLE, task=task)
    cfg = env.unwrapped.cfg
    policy = pg.policies.RecedingHorizon(cfg)
    planner = pg.Planner(cfg)
    for seed in (0, 1, 7):
        for target in targets:
            actions, _, term, trunc, _ = _rollout(env, policy, seed, target)
            ep = pg.run_episode(planner, pg.TablePlant(cfg), target, seed=seed)
            assert actions == ep.actions.tolist()
            assert term == ep.success and trunc == (not ep.success)
            np.testing.assert_array_equal(env.unwrapped.episode().poses, ep.poses)


def test_receding_horizon_mujoco_through_the_env_is_run_episode():
    require("mujoco")
    env = gym.make(MUJOCO, target=[4.0, 8.0])
    cfg = env.unwrapped.cfg
    actions, *_ = _rollout(env, pg.policies.RecedingHorizon(cfg), 3)
    from postgrasp.plants import make_plant

    ep = pg.run_episode(pg.Planner(cfg), make_plant(cfg), [4.0, 8.0], seed=3)
    assert actions == ep.actions.tolist()


def test_reward_is_minus_the_stage_cost_and_the_return_the_realised_objective():
    # Noise-free plant: the observed step is the predicted one, so the reward is evaluate_sequence of H = 1.
    cfg = pg.paper_config("2d").replace(plant=PlantSpec(effect_error=0.0, noise_sd=0.0))
    env = gym.make(TABLE, config=cfg, target=[10.0, 5.0], observation="dict")
    obs, info = env.reset(seed=0)
    terms = build_terms(cfg)
    policy = pg.policies.RecedingHorizon(cfg)
    total, prev = 0.0, None
    for _ in range(4):
        a = policy(obs, info)
        pose, motors = obs["pose"].copy(), obs["motors"].copy()
        obs, r, term, trunc, info = env.step(a)
        want = evaluate_sequence(cfg, terms, pose, motors, np.array([10.0, 5.0]), (a,), prev)
        assert r == pytest.approx(-want.total, rel=1e-12)
        assert sum(info["terms"].values()) == pytest.approx(want.total, rel=1e-12)
        assert info["terms"]["switching"] == (0.0 if prev is None or prev == a else pytest.approx(want.terms["switching"]))
        total += r
        prev = a
    assert total < 0


AT_LIMITS = {"lower": np.array([0.0, 0, 0, 45, 45]), "upper": np.array([90.0, 90, 90, 45, 45])}


def _env_at(limit: str, **kwargs):
    cfg = pg.paper_config("2d").replace(motors=MotorRange(initial=AT_LIMITS[limit]))
    return gym.make(TABLE, config=cfg, target=[10.0, 5.0], observation="dict", **kwargs)


@pytest.mark.parametrize("rule", ["hold", "terminate"])
@pytest.mark.parametrize("limit", ["lower", "upper"])
def test_every_action_is_accepted_at_the_motor_limits(rule, limit):
    env = _env_at(limit, infeasible=rule)
    u = env.unwrapped
    obs, info = env.reset(seed=0)
    mask = info["action_mask"]
    assert mask.dtype == np.int8 and mask.shape == (11,)
    np.testing.assert_array_equal(u.action_masks(), mask.astype(bool))
    refused = [a for a in range(11) if not mask[a]]
    # at the lower limit every "−" of motors 0–2 leaves the range, at the upper every "+"
    assert refused == ([4, 5, 6, 7, 8, 9, 10] if limit == "lower" else [1, 2, 3, 7, 8, 9, 10])
    for a in range(11):
        obs, info = env.reset(seed=0)
        if mask[a]:
            obs, r, term, trunc, info = env.step(a)
            assert not info["infeasible"] and u.k == 1 and obs["previous"] == a
            continue
        asked = obs["motors"] + u.cfg.actions.increments[a]
        cost = sum(stage_cost(u.cfg, u.terms, u.target, obs["pose"], asked, a, None).values())
        assert cost > u.cfg.weights.limit  # P_lim charges the overshoot beyond the limit
        before = obs
        obs, r, term, trunc, info = env.step(a)
        assert info["infeasible"] and not info["is_success"]
        for key in ("pose", "motors", "previous"):  # nothing executed: the state and previous are unchanged
            np.testing.assert_array_equal(obs[key], before[key])
        assert u.plant.steps == 0 and len(u.episode().actions) == 0 and u.k == 1
        if rule == "hold":
            assert (term, trunc) == (False, False) and r == pytest.approx(-cost)
            obs, r, term, trunc, info = env.step(0)  # the episode goes on
            assert info["terms"] and not info["infeasible"]
        else:  # terminate: charged as holding until the step limit
            assert term and not trunc and r == pytest.approx(-MAX_EPISODE_STEPS * cost)
            with pytest.raises(gym.error.ResetNeeded):
                env.step(0)


def test_random_actions_never_raise_and_holding_truncates_at_the_limit():
    # What crashed PPO: unmasked random actions.  Here 2,000 of them at the lower limits, under both rules.
    for rule in ("hold", "terminate"):
        env = _env_at("lower", infeasible=rule)
        env.action_space.seed(0)
        env.reset(seed=0)
        ends = 0
        for _ in range(2000):
            obs, r, term, trunc, info = env.step(env.action_space.sample())
            assert np.isfinite(r) and r <= 0
            if term or trunc:
                ends += 1
                env.reset()
        assert ends > 0
    env = _env_at("lower")
    env.reset(seed=0)
    for k in range(1, MAX_EPISODE_STEPS + 1):
        obs, r, term, trunc, info = env.step(4)  # always refused: held
        assert info["infeasible"] and not term and trunc == (k == MAX_EPISODE_STEPS)
    with pytest.raises(InputError, match=r"action = 11: must be an action index in 0..10"):
        env.unwrapped.step(11)  # outside the action space: still a bad input


def test_a_lost_grasp_ends_the_episode_never_raises():
    require("mujoco")
    # The real hand with a 0.2 mm drop distance: its first move "drops" the object (the plant raises PlantError).
    cfg = gym.make(MUJOCO).unwrapped.cfg
    cfg = cfg.replace(plant=PlantSpec(kind="mujoco", effect_error=cfg.plant.effect_error, noise_sd=cfg.plant.noise_sd,
                                      options={"drop_distance": 2e-4}))
    env = gym.make(MUJOCO, config=cfg, target=[4.0, 8.0], observation="dict")
    obs, info = env.reset(seed=0)
    u = env.unwrapped
    new, r, term, trunc, info = env.step(9)
    assert term and not trunc and not info["is_success"] and not info["infeasible"]
    assert info["plant_error"].startswith("grasp lost after action 9")
    cost = sum(stage_cost(u.cfg, u.terms, u.target, obs["pose"], obs["motors"] + u.cfg.actions.increments[9], 9,
                          None).values())
    assert r == pytest.approx(-MAX_EPISODE_STEPS * cost)  # charged as holding until the limit
    np.testing.assert_array_equal(new["pose"], obs["pose"])
    obs, info = env.reset(seed=1)  # the plant starts over
    assert info["k"] == 0


def test_is_success_and_success():
    env = gym.make(TABLE, target=[15.0, -8.0])
    policy = pg.policies.RecedingHorizon(env.unwrapped.cfg)
    *_, term, trunc, info = _rollout(env, policy, 0)
    assert term and info["is_success"] is True and info["success"] is True
    env = _env_at("lower")
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(0)
    assert info["is_success"] is False and info["success"] is False


def test_max_episode_steps_is_the_one_step_limit():
    assert gym.spec(TABLE).max_episode_steps == MAX_EPISODE_STEPS == 50
    assert gym.spec(MUJOCO).max_episode_steps == 50

    def length(env) -> int:
        env.reset(seed=0)
        for k in range(1, 1000):
            *_, term, trunc, _ = env.step(4)  # refused and held: never succeeds
            if term or trunc:
                assert trunc and not term
                return k
        raise AssertionError("no truncation")

    assert length(_env_at("lower")) == 50
    assert length(_env_at("lower", max_episode_steps=100)) == 100  # the env's own limit does not cut it at 50
    assert length(_env_at("lower", max_episode_steps=7)) == 7
    cfg = pg.paper_config("2d").replace(motors=MotorRange(initial=AT_LIMITS["lower"]))
    cfg = cfg.replace(task=pg.Task(initial_pose=cfg.task.initial_pose, threshold=1.5, max_steps=12))
    assert length(PoseAdjustEnv(config=cfg, target=[10.0, 5.0])) == 12  # made directly: the config's limit
    # feasible steps count the same: a random masked policy to an unreachable target, 100 steps
    env = gym.make(TABLE, target=[170.0, 170.0], max_episode_steps=100)
    obs, info = env.reset(seed=0)
    for k in range(1, 101):
        obs, r, term, trunc, info = env.step(env.action_space.sample(mask=info["action_mask"]))
        assert not term and trunc == (k == 100)


@pytest.mark.parametrize("kwargs,field", [
    ({"infeasible": "explode"}, "infeasible"),
    ({"observation": "image"}, "observation"),
    ({"max_steps": 10}, "max_steps"),
])
def test_bad_option_values_name_the_option(kwargs, field):
    with pytest.raises(ConfigError) as exc:
        gym.make(TABLE, **kwargs)
    assert exc.value.field == field and field in str(exc.value)


def test_flat_observation_is_gymnasiums_flattening_of_the_dict():
    flat, dict_ = gym.make(TABLE, target=[10.0, 5.0]), gym.make(TABLE, target=[10.0, 5.0], observation="dict")
    u = flat.unwrapped
    assert flat.observation_space == gym.spaces.flatten_space(u.dict_space)
    assert dict_.observation_space == u.dict_space
    o1, i1 = flat.reset(seed=4)
    o2, i2 = dict_.reset(seed=4)
    for a in (9, 9, 1, 0):
        np.testing.assert_array_equal(o1, gym.spaces.flatten(u.dict_space, o2))
        assert flat.unwrapped.observation_space.contains(o1)
        o1, *_ = flat.step(a)
        o2, *_ = dict_.step(a)


@pytest.mark.parametrize("kwargs,field", [
    ({"horizon": 3}, "horizon"),
    ({"target": [1.0, 2.0, 3.0]}, "target"),
    ({"task": "tilt", "target": [1.0, 2.0]}, "target"),
    ({"task": "3d"}, "task"),
    ({"config": 3}, "config"),
    ({"task": "2d", "config": pg.paper_config("2d")}, "task"),
    ({"plant": "pendulum"}, "plant"),
    ({"target": [500.0, 0.0]}, "target"),
])
def test_bad_options_are_config_errors(kwargs, field):
    with pytest.raises(ConfigError) as exc:
        gym.make(TABLE, **kwargs)
    assert exc.value.field == field


def test_bad_reset_and_step_use():
    env = gym.make(TABLE, disable_env_checker=True).unwrapped
    with pytest.raises(gym.error.ResetNeeded):
        env.step(0)
    with pytest.raises(ConfigError, match="options.speed"):
        env.reset(options={"speed": 2})
    with pytest.raises(ConfigError, match="options.target"):
        env.reset(options={"target": [1.0]})


def test_seeding_contract_and_target_sampler():
    env = gym.make(TABLE)
    policy = pg.policies.RecedingHorizon(env.unwrapped.cfg)
    a = _rollout(env, policy, 5)[:2]
    t5 = env.unwrapped.target.copy()
    b = _rollout(env, policy, 5)[:2]
    assert a == b and np.array_equal(t5, env.unwrapped.target)
    targets = set()
    env.reset(seed=11)
    for _ in range(40):
        env.reset()
        targets.add(tuple(env.unwrapped.target))
    assert targets == set(TWO_DIM_TARGETS)
    custom = gym.make(TABLE, target=lambda rng: rng.uniform(-5, 5, size=2), observation="dict")
    o1, _ = custom.reset(seed=2)
    o2, _ = custom.reset(seed=2)
    np.testing.assert_array_equal(o1["target"], o2["target"])


def test_vector_envs_and_a_batched_policy():
    targets = [(10.0, 5.0), (15.0, -8.0), (-10.0, 8.0)]
    cfg = pg.paper_config("2d")
    eps = [pg.run_episode(pg.Planner(cfg), pg.TablePlant(cfg), t, seed=s) for s, t in enumerate(targets)]
    policy = pg.policies.RecedingHorizon(cfg)
    for observation in ("flat", "dict"):
        fns = [lambda t=t, o=observation: gym.make(TABLE, target=t, observation=o) for t in targets]
        venv = gym.vector.SyncVectorEnv(fns)
        obs, info = venv.reset(seed=[0, 1, 2])
        first = []
        for _ in range(5):
            a, state = policy.predict(obs, state=None, episode_start=np.ones(3, bool), deterministic=True)
            assert a.shape == (3,) and a.dtype == np.int64 and state is None
            np.testing.assert_array_equal(a, policy(obs, info))
            first.append(a)
            obs, r, term, trunc, info = venv.step(a)
        got = np.array(first)
        for b, ep in enumerate(eps):
            np.testing.assert_array_equal(got[:, b], ep.actions[:5])
        venv.close()
    avenv = gym.vector.AsyncVectorEnv([lambda: gym.make(TABLE)] * 2)
    obs, info = avenv.reset(seed=3)
    for _ in range(3):
        obs, r, term, trunc, info = avenv.step(policy.predict(obs)[0])
    assert obs.shape == (2, 21) and r.shape == (2,) and np.all(r < 0)
    avenv.close()


def test_predict_on_one_env():
    env = gym.make(TABLE, target=[15.0, -8.0])
    policy = pg.policies.RecedingHorizon(env.unwrapped.cfg)
    obs, info = env.reset(seed=0)
    actions = []
    while True:
        a, state = policy.predict(obs)
        assert a.shape == () and state is None and env.action_space.contains(a)
        actions.append(int(a))
        obs, r, term, trunc, info = env.step(a)
        if term or trunc:
            break
    ep = pg.run_episode(pg.Planner(env.unwrapped.cfg), pg.TablePlant(env.unwrapped.cfg), [15.0, -8.0], seed=0)
    assert actions == ep.actions.tolist()
    with pytest.raises(InputError, match="obs"):
        policy.predict(np.zeros(5))


@needs_sb3
@pytest.mark.parametrize("observation", ["flat", "dict"])
def test_sb3_evaluate_policy_and_vecnormalize(sb3, observation):
    evaluate_policy, Monitor = sb3.evaluation.evaluate_policy, sb3.monitor.Monitor
    DummyVecEnv, VecNormalize = sb3.vec_env.DummyVecEnv, sb3.vec_env.VecNormalize

    targets = [(10.0, 5.0), (15.0, -8.0), (-10.0, 8.0)]
    venv = DummyVecEnv([lambda t=t: Monitor(gym.make(TABLE, target=t, observation=observation)) for t in targets])
    venv.seed(0)  # sub-environment i: seed i
    cfg = pg.paper_config("2d")
    policy = pg.policies.RecedingHorizon(cfg)
    returns, lengths = evaluate_policy(policy, venv, n_eval_episodes=3, return_episode_rewards=True)
    want = [len(pg.run_episode(pg.Planner(cfg), pg.TablePlant(cfg), t, seed=i).actions) for i, t in enumerate(targets)]
    assert sorted(lengths) == sorted(want) and all(r < 0 for r in returns)
    venv.reset()  # what sb3-contrib's MaskablePPO calls through the wrappers: env_method("action_masks")
    masks = venv.env_method("action_masks")
    assert len(masks) == 3 and all(m.dtype == bool and m.shape == (11,) and m.all() for m in masks)
    if observation == "flat":  # VecNormalize with its defaults: no norm_obs_keys
        norm = VecNormalize(DummyVecEnv([lambda: gym.make(TABLE)] * 2))
        obs = norm.reset()
        for _ in range(3):
            obs, r, done, infos = norm.step(np.array([1, 2]))
        assert obs.shape == (2, 21) and np.all(np.isfinite(obs)) and "is_success" in infos[0]


def test_render_rgb_array():
    for task in ("2d", "tilt"):
        env = gym.make(TABLE, task=task, render_mode="rgb_array")
        env.reset(seed=0)
        first = env.render()
        env.step(9)
        frame = env.render()
        assert frame.dtype == np.uint8 and frame.shape == (240, 480, 3)
        assert frame.std() > 10 and np.any(frame != first)  # a drawn frame, and it follows the episode


def test_render_mujoco_frame():
    require("mujoco")
    code = ("import gymnasium as gym, postgrasp\n"
            "env = gym.make('postgrasp/PoseAdjustMujoco-v0', render_mode='rgb_array')\n"
            "env.reset(seed=0)\nf = env.render()\nprint(f.shape, f.dtype, f.std() > 5)")
    assert _run(code) == "(240, 640, 3) uint8 True"


@needs_sb3
@pytest.mark.slow
def test_example_gym_ppo_runs_at_a_tiny_budget():
    t = time.perf_counter()
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "gym_ppo.py"), "--timesteps", "2000",
                          "--episodes", "2"], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.splitlines()
    assert "| policy | success | steps | switches | infeasible tries | return |" in lines
    assert any(x.startswith("| planner (H = 3) | ") for x in lines)
    assert any(x.startswith("| PPO, 2000 steps | ") for x in lines)
    print(f"examples/gym_ppo.py --timesteps 2000 --episodes 2: {time.perf_counter() - t:.1f} s")
