"""Wall time of the MuJoCo hand: per action (ramp + settle), per calibration, raw physics rate.

Baseline measured in the same run: the raw ``mj_step`` rate of the same model
at constant references (so the per-action time can be read as "simulated
seconds per action" times the machine's physics speed).

    python benchmarks/bench_mujoco.py                  # 200 actions, a 20-start calibration
    python benchmarks/bench_mujoco.py --actions 100 --starts 10 --json out.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

import postgrasp as pg
from postgrasp.calibration import calibrate
from postgrasp.plants.mujoco.plant import MujocoPlant


def mujoco_config():
    cfg = pg.paper_config("2d")
    return cfg.replace(plant=pg.PlantSpec(kind="mujoco", effect_error=0.0, noise_sd=0.1))


def physics_rate(plant: MujocoPlant, seconds: float = 2.0) -> float:
    """mj_step calls per wall second at the reference grasp."""
    plant.reset()
    n = int(round(seconds / plant.params.timestep))
    t0 = time.perf_counter()
    plant._step(n)
    return n / (time.perf_counter() - t0)


def action_times(plant: MujocoPlant, n: int, seed: int = 0) -> dict:
    """Wall time of ``apply`` over a random walk of feasible actions (reset when near the limits)."""
    rng = np.random.default_rng(seed)
    incr = plant.increments
    obs = plant.reset()
    wall, settle, timeouts = [], [], 0
    while len(wall) < n:
        m = obs.motors
        ok = [a for a in range(1, incr.shape[0]) if np.all(m + incr[a] >= 6) and np.all(m + incr[a] <= 84)]
        a = int(rng.choice(ok))
        t0 = time.perf_counter()
        try:
            obs = plant.apply(a)
        except pg.PlantError:
            obs = plant.reset()
            continue
        wall.append(time.perf_counter() - t0)
        settle.append(obs.info["settle_time"])
        timeouts += int(obs.info["settle_timeout"])
    w = np.array(wall) * 1000
    return {
        "actions": n,
        "median_ms": float(np.median(w)),
        "p95_ms": float(np.percentile(w, 95)),
        "max_ms": float(w.max()),
        "mean_simulated_s": float(np.mean(settle) + plant.params.ramp_time),
        "settle_timeouts": timeouts,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--actions", type=int, default=200)
    ap.add_argument("--starts", type=int, default=20)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    cfg = mujoco_config()
    plant = MujocoPlant.from_config(cfg, seed=0)
    t0 = time.perf_counter()
    plant.reset()
    establish = time.perf_counter() - t0
    rate = physics_rate(plant)
    acts = action_times(plant, args.actions)
    t0 = time.perf_counter()
    res = calibrate(MujocoPlant.from_config(cfg, seed=0), cfg, starts=args.starts, walk=4, seed=0)
    cal = time.perf_counter() - t0
    doc = {
        "machine": platform.platform(),
        "python": platform.python_version(),
        "mujoco": __import__("mujoco").__version__,
        "timestep_s": plant.params.timestep,
        "physics_steps_per_s": rate,
        "establish_grasp_s": establish,
        "per_action": acts,
        "per_action_vs_physics": acts["median_ms"] / 1000 * rate,
        "calibration": {"starts": args.starts, "probes": int(res.probes.sum()), "seconds": cal,
                        "ms_per_probe": 1000 * cal / max(1, int(res.probes.sum()))},
    }
    print(f"physics: {rate:,.0f} mj_step/s at dt = {plant.params.timestep * 1000:g} ms; establishing the grasp {establish:.2f} s")
    print(f"per action: median {acts['median_ms']:.1f} ms, p95 {acts['p95_ms']:.1f} ms, max {acts['max_ms']:.1f} ms "
          f"over {acts['actions']} actions ({acts['mean_simulated_s']:.2f} s simulated on average, "
          f"{acts['settle_timeouts']} settle timeouts); = {doc['per_action_vs_physics']:.0f} physics steps of wall time")
    print(f"calibration: {args.starts} starts, {doc['calibration']['probes']} probes in {cal:.1f} s "
          f"({doc['calibration']['ms_per_probe']:.1f} ms per probe incl. walks)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(doc, fh, indent=2)


if __name__ == "__main__":
    main()
