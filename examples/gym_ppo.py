"""PPO (Stable-Baselines3) on ``postgrasp/PoseAdjust-v0`` against the receding-horizon planner.

Trains plain PPO (``MlpPolicy`` on the flat observation behind SB3's ``VecNormalize`` with its
defaults, no action masking: an infeasible action is held and charged, the environment's default
``infeasible="hold"``) for ``--timesteps`` steps on ``--n-envs`` environments, then runs both policies
through the same SB3 ``predict`` interface on the same ``--episodes`` evaluation episodes (the paper's targets, seeds 1000, 1001, ...) and prints one
table: success rate, mean steps, action switches, infeasible tries, return.  Needs the ``rl`` extra
(``pip install 'postgrasp[rl]'``: stable-baselines3, which needs torch).

    python examples/gym_ppo.py [--timesteps 100000] [--episodes 30] [--seed 0] [--task 2d] [--no-normalize]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def evaluate(policy, env, episodes: int) -> dict:
    """Success rate and means over ``episodes`` episodes (seeds 1000 + i) of ``policy.predict``."""
    rows = []
    for i in range(episodes):
        obs, info = env.reset(seed=1000 + i)
        steps = refused = 0
        ret = 0.0
        while True:
            action, _ = policy.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(int(action))
            steps, ret, refused = steps + 1, ret + reward, refused + int(info["infeasible"])
            if terminated or truncated:
                break
        actions = env.unwrapped.episode().actions
        rows.append((info["is_success"], steps, int(np.count_nonzero(np.diff(actions))), refused, ret))
    ok, steps, switches, refused, ret = (np.array(c, dtype=float) for c in zip(*rows))
    return {"success": ok.mean(), "steps": steps.mean(), "switches": switches.mean(),
            "infeasible": refused.mean(), "return": ret.mean()}


class Normalized:
    """A trained model behind its frozen ``VecNormalize`` statistics, for one raw observation."""

    def __init__(self, model, norm):
        self.model, self.norm = model, norm

    def predict(self, obs, deterministic: bool = True):
        return self.model.predict(self.norm.normalize_obs(obs), deterministic=deterministic)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timesteps", type=int, default=100_000, help="PPO training steps (default 100000)")
    ap.add_argument("--episodes", type=int, default=30, help="evaluation episodes per policy (default 30)")
    ap.add_argument("--n-envs", type=int, default=4, help="training environments (default 4)")
    ap.add_argument("--seed", type=int, default=0, help="PPO's seed (default 0)")
    ap.add_argument("--task", choices=("2d", "tilt"), default="2d")
    ap.add_argument("--no-normalize", action="store_true", help="train on the raw observations and rewards")
    args = ap.parse_args()
    try:
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import VecNormalize
    except ImportError as exc:
        print(f"examples/gym_ppo.py needs the rl extra (pip install 'postgrasp[rl]'): {exc}", file=sys.stderr)
        return 2
    import gymnasium as gym

    import postgrasp as pg

    torch.set_num_threads(1)  # a small MLP: one thread is the fastest
    env_id = "postgrasp/PoseAdjust-v0"
    t0 = time.perf_counter()
    venv = make_vec_env(env_id, n_envs=args.n_envs, seed=args.seed, env_kwargs={"task": args.task})
    if not args.no_normalize:
        venv = VecNormalize(venv)  # its defaults: the flat observation needs no norm_obs_keys
    model = PPO("MlpPolicy", venv, n_steps=256, batch_size=64, seed=args.seed, verbose=0)
    model.learn(total_timesteps=args.timesteps)
    venv.training = False  # freeze the statistics for the evaluation
    venv.close()
    trained = model if args.no_normalize else Normalized(model, venv)
    train = time.perf_counter() - t0
    env = gym.make(env_id, task=args.task)
    planner = pg.policies.RecedingHorizon(env.unwrapped.cfg)
    results = {f"planner (H = {planner.planner.horizon})": evaluate(planner, env, args.episodes),
               f"PPO, {args.timesteps} steps": evaluate(trained, env, args.episodes)}
    flag = " --no-normalize" if args.no_normalize else ""
    print(f"`python examples/gym_ppo.py --timesteps {args.timesteps} --episodes {args.episodes} "
          f"--n-envs {args.n_envs} --seed {args.seed} --task {args.task}{flag}` (training {train:.1f} s)\n")
    print("| policy | success | steps | switches | infeasible tries | return |")
    print("|---|---|---|---|---|---|")
    for name, r in results.items():
        print(f"| {name} | {100 * r['success']:.0f} % | {r['steps']:.1f} | {r['switches']:.1f} | "
              f"{r['infeasible']:.1f} | {r['return']:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
