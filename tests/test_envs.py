"""The Gymnasium environments (postgrasp.envs) and the receding-horizon policy over them (postgrasp.policies)."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

from extras import require

require("gym")

import gymnasium as gym  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import postgrasp as pg  # noqa: E402
from postgrasp.costs import build_terms, evaluate_sequence  # noqa: E402
from postgrasp.errors import ConfigError, InputError  # noqa: E402
from postgrasp.presets import TILT_TARGETS, TWO_DIM_TARGETS  # noqa: E402
from postgrasp.problem import MotorRange, PlantSpec  # noqa: E402

TABLE = "postgrasp/PoseAdjust-v0"
MUJOCO = "postgrasp/PoseAdjustMujoco-v0"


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


def _check_quietly(env):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=False)
    assert [str(w.message) for w in caught] == []


def test_check_env_table():
    _check_quietly(gym.make(TABLE))
    _check_quietly(gym.make(TABLE, task="tilt", render_mode="rgb_array"))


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
    env = gym.make(TABLE, config=cfg, target=[10.0, 5.0])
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


def test_action_mask_and_an_infeasible_action_is_refused_never_executed():
    cfg = pg.paper_config("2d").replace(motors=MotorRange(initial=np.array([0.0, 45, 45, 45, 45])))
    env = gym.make(TABLE, config=cfg, target=[10.0, 5.0])
    obs, info = env.reset(seed=0)
    mask = info["action_mask"]
    assert mask.dtype == np.int8 and mask.shape == (11,)
    # a4 (thumb −) and a8 (thumb −, index +) would take the thumb below 0°.
    assert [a for a in range(11) if not mask[a]] == [4, 8]
    np.testing.assert_array_equal(env.unwrapped.action_masks(), mask.astype(bool))
    with pytest.raises(InputError, match=r"action = 4: would move the motor references"):
        env.step(4)
    np.testing.assert_array_equal(env.unwrapped.motors, obs["motors"])
    assert env.unwrapped.k == 0
    with pytest.raises(InputError, match="action index in 0..10"):
        env.step(11)
    rng = np.random.default_rng(0)
    for _ in range(30):  # the masked-action convention keeps a random policy feasible
        a = env.action_space.sample(mask=info["action_mask"])
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            obs, info = env.reset(seed=int(rng.integers(100)))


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
    custom = gym.make(TABLE, target=lambda rng: rng.uniform(-5, 5, size=2))
    o1, _ = custom.reset(seed=2)
    o2, _ = custom.reset(seed=2)
    np.testing.assert_array_equal(o1["target"], o2["target"])


def test_vector_envs_and_a_batched_policy():
    targets = [(10.0, 5.0), (15.0, -8.0), (-10.0, 8.0)]
    fns = [lambda t=t: gym.make(TABLE, target=t) for t in targets]
    venv = gym.vector.SyncVectorEnv(fns)
    cfg = pg.paper_config("2d")
    policy = pg.policies.RecedingHorizon(cfg)
    obs, info = venv.reset(seed=[0, 1, 2])
    first = []
    for _ in range(5):
        a = policy(obs, info)
        first.append(a.copy())
        obs, r, term, trunc, info = venv.step(a)
    eps = [pg.run_episode(pg.Planner(cfg), pg.TablePlant(cfg), t, seed=s) for s, t in enumerate(targets)]
    got = np.array(first)
    for b, ep in enumerate(eps):
        np.testing.assert_array_equal(got[:, b], ep.actions[:5])
    venv.close()
    avenv = gym.vector.AsyncVectorEnv([lambda: gym.make(TABLE)] * 2)
    obs, info = avenv.reset(seed=3)
    for _ in range(3):
        obs, r, term, trunc, info = avenv.step(policy(obs, info))
    assert obs["pose"].shape == (2, 2) and r.shape == (2,) and np.all(r < 0)
    avenv.close()


def test_render_rgb_array():
    env = gym.make(TABLE, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(9)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 10  # a drawn figure, not a blank canvas


def test_render_mujoco_frame():
    require("mujoco")
    code = ("import gymnasium as gym, postgrasp\n"
            "env = gym.make('postgrasp/PoseAdjustMujoco-v0', render_mode='rgb_array')\n"
            "env.reset(seed=0)\nf = env.render()\nprint(f.shape, f.dtype, f.std() > 5)")
    assert _run(code) == "(240, 640, 3) uint8 True"
