"""Gymnasium environment steps/s against the plant's own step time, both environments, in one run.

For each id (``postgrasp/PoseAdjust-v0``; ``postgrasp/PoseAdjustMujoco-v0`` when MuJoCo is installed) it
records a trajectory of a random feasible policy (actions drawn with ``info["action_mask"]``, episodes
reset with seeds 0, 1, ...), then replays it ``--rounds`` times, alternately (a) through
``gymnasium.make(id)`` (every wrapper a user gets: the passive checker, order enforcing, ``TimeLimit``)
and (b) on a bare plant of the same config (``plant.apply``, ``plant.reset``).  Each step is timed on
its own; the table reports medians over all steps of all rounds, the ratio env / plant and the
difference, plus the table frame's render time (``render_mode="rgb_array"``) and, for the table
environment, where the env's own time goes (the reward's stage cost, the observation, the info).

    nice python benchmarks/bench_env.py                          # ~1 min on 2 cores
    nice python benchmarks/bench_env.py --table-steps 500 --mujoco-steps 10 --rounds 2
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

TABLE, MUJOCO = "postgrasp/PoseAdjust-v0", "postgrasp/PoseAdjustMujoco-v0"


def record(gym, env_id: str, steps: int) -> list:
    """A random feasible policy's actions, ``("reset", seed)`` where an episode starts."""
    env = gym.make(env_id)
    rng = np.random.default_rng(0)
    seed = 0
    script = [("reset", seed)]
    _, info = env.reset(seed=seed)
    for _ in range(steps):
        a = int(rng.choice(np.flatnonzero(info["action_mask"])))
        script.append(("step", a))
        _, _, terminated, truncated, info = env.step(a)
        if terminated or truncated:
            seed += 1
            script.append(("reset", seed))
            _, info = env.reset(seed=seed)
    env.close()
    return script


def replay_env(env, script) -> list[float]:
    times = []
    for kind, value in script:
        if kind == "reset":
            env.reset(seed=value)
            continue
        t = time.perf_counter()
        env.step(value)
        times.append(time.perf_counter() - t)
    return times


def replay_plant(plant, script, plant_error) -> list[float]:
    times = []
    for kind, value in script:
        if kind == "reset":
            plant.reset(seed=value)
            continue
        t = time.perf_counter()
        try:
            plant.apply(value)
        except plant_error:  # a grasp the env's run kept can slip here (other noise): start over
            plant.reset(seed=value)
        times.append(time.perf_counter() - t)
    return times


def render_ms(gym, env_id: str, frames: int) -> float:
    env = gym.make(env_id, render_mode="rgb_array")
    _, info = env.reset(seed=0)
    rng = np.random.default_rng(1)
    times = []
    for _ in range(frames):
        _, _, terminated, truncated, info = env.step(int(rng.choice(np.flatnonzero(info["action_mask"]))))
        if terminated or truncated:
            _, info = env.reset()
        t = time.perf_counter()
        env.render()
        times.append(time.perf_counter() - t)
    env.close()
    return 1e3 * float(np.median(times))


def parts_us(env_id: str, gym, n: int = 500) -> dict:
    """Medians (µs) of the table env's own parts of a step, at its current state."""
    from postgrasp.envs import stage_cost

    u = gym.make(env_id).unwrapped
    u.reset(seed=0)
    calls = {
        "stage cost": lambda: stage_cost(u.cfg, u.terms, u.target, u.pose, u.motors, 1, None, u.margin),
        "observation": u._obs,
        "info": lambda: u._info({}),
    }
    out = {}
    for name, fn in calls.items():
        ts = []
        for _ in range(n):
            t = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t)
        out[name] = 1e6 * float(np.median(ts))
    return out


def bench(gym, env_id: str, steps: int, rounds: int, frames: int) -> dict:
    from postgrasp.errors import PlantError
    from postgrasp.plants import make_plant

    script = record(gym, env_id, steps)
    env = gym.make(env_id)
    plant = make_plant(env.unwrapped.cfg)
    env_t, plant_t = [], []
    for _ in range(rounds):
        plant_t += replay_plant(plant, script, PlantError)
        env_t += replay_env(env, script)
    env.close()
    e, p = float(np.median(env_t)), float(np.median(plant_t))
    return {"id": env_id, "steps": len(env_t), "plant_ms": 1e3 * p, "env_ms": 1e3 * e, "ratio": e / p,
            "added_ms": 1e3 * (e - p), "env_steps_s": 1.0 / e, "render_ms": render_ms(gym, env_id, frames)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table-steps", type=int, default=2000, help="steps recorded on the table env (default 2000)")
    ap.add_argument("--mujoco-steps", type=int, default=30, help="steps recorded on the MuJoCo env (default 30)")
    ap.add_argument("--rounds", type=int, default=3, help="replays of each, env and plant alternately (default 3)")
    ap.add_argument("--frames", type=int, default=30, help="frames rendered per env (default 30)")
    args = ap.parse_args()
    import importlib.util

    import gymnasium as gym

    import postgrasp  # noqa: F401  (registers the ids)

    ids = [(TABLE, args.table_steps)]
    if importlib.util.find_spec("mujoco") is not None:
        from postgrasp.plants.mujoco.render import choose_gl

        choose_gl()
        ids.append((MUJOCO, args.mujoco_steps))
    print(f"`python benchmarks/bench_env.py --table-steps {args.table_steps} --mujoco-steps {args.mujoco_steps} "
          f"--rounds {args.rounds} --frames {args.frames}` ({platform.processor() or platform.machine()}, "
          f"Python {platform.python_version()})\n")
    print("| env | steps timed | plant step (median) | env step (median) | env / plant | added | env steps/s "
          "| render frame (median) |")
    print("|---|---|---|---|---|---|---|---|")
    for env_id, steps in ids:
        r = bench(gym, env_id, steps, args.rounds, args.frames)
        print(f"| `{r['id']}` | {r['steps']} | {r['plant_ms']:.3f} ms | {r['env_ms']:.3f} ms | {r['ratio']:.2f} "
              f"| {r['added_ms']:.3f} ms | {r['env_steps_s']:.0f} | {r['render_ms']:.1f} ms |")
    parts = parts_us(TABLE, gym)
    print("\nThe table env's own parts of a step (median µs): "
          + ", ".join(f"{k} {v:.0f}" for k, v in parts.items()))


if __name__ == "__main__":
    main()
