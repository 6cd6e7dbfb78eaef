"""Wall time of the MuJoCo hand: per action (ramp + settle), per calibration, raw physics rate, and
``reproduce --plant mujoco`` (the paper's protocol on the hand) with 2 workers against 1.

Baselines measured in the same run: the raw ``mj_step`` rate of the same model at constant references
(so the per-action time can be read as "simulated seconds per action" times the machine's physics
speed), the protocol with 1 worker and the calibration with its walks and probes one by one (the speed-ups are
against them; the results are checked to be identical).

    python benchmarks/bench_mujoco.py                  # 200 actions, a 20-start calibration, the protocol
    python benchmarks/bench_mujoco.py --actions 100 --starts 10 --trials 1 --rounds 3 --json out.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

import postgrasp as pg
from postgrasp.calibration import calibrate
from postgrasp.executors import run_specs
from postgrasp.experiments import paper_protocol, protocol_configs
from postgrasp.plants.mujoco.plant import MujocoPlant


class OneByOne(MujocoPlant):
    """The hand without its batch walks and probes: calibrate walks and probes one at a time (the baseline)."""

    probe = property(lambda self: (_ for _ in ()).throw(AttributeError("probe")))
    walk_physics = property(lambda self: (_ for _ in ()).throw(AttributeError("walk_physics")))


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


def reproduce_speedup(cfg2d, trials: int, rounds: int, workers: int = 2) -> dict:
    """The protocol of ``reproduce --plant mujoco`` (11 targets, H = 3 and the H = 1 runs) on ``cfg2d``'s
    table, ``trials`` per target: wall time with 1 and ``workers`` workers, alternated, ``rounds`` times."""
    specs = paper_protocol(1, 0, trials, "auto", protocol_configs(cfg2d))
    times: dict[int, list[float]] = {1: [], workers: []}
    metrics: dict[int, list] = {}
    for _ in range(rounds):
        for w in (1, workers):
            t0 = time.perf_counter()
            res = run_specs(specs, workers=w)
            times[w].append(time.perf_counter() - t0)
            metrics.setdefault(w, [r.metrics for r in res])
    one, many = float(np.median(times[1])), float(np.median(times[workers]))
    return {"trials_per_target": trials, "episodes": len(specs), "rounds": rounds, "workers": workers,
            "seconds_1_worker": times[1], f"seconds_{workers}_workers": times[workers],
            "median_1_worker_s": one, f"median_{workers}_workers_s": many, "speedup": one / many,
            "identical": metrics[1] == metrics[workers],
            "per_episode_s_1_worker": one / len(specs),
            "projected_full_s": many / len(specs) * len(paper_protocol(1, 0, 20, "auto", protocol_configs(cfg2d)))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--actions", type=int, default=200)
    ap.add_argument("--starts", type=int, default=20)
    ap.add_argument("--trials", type=int, default=2, metavar="N", help="protocol trials per target (default 2)")
    ap.add_argument("--rounds", type=int, default=3, metavar="R", help="rounds of 1 vs 2 workers (medians; default 3)")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    cfg = mujoco_config()
    plant = MujocoPlant.from_config(cfg, seed=0)
    t0 = time.perf_counter()
    plant.reset()
    establish = time.perf_counter() - t0
    rate = physics_rate(plant)
    acts = action_times(plant, args.actions)
    cal_times, serial_times, identical = [], [], True
    for _ in range(args.rounds):  # alternating: threaded probes (the default), then one by one (the baseline)
        t0 = time.perf_counter()
        res = calibrate(MujocoPlant.from_config(cfg, seed=0), cfg, starts=args.starts, walk=4, seed=0)
        cal_times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        one = calibrate(OneByOne.from_config(cfg, seed=0), cfg, starts=args.starts, walk=4, seed=0)
        serial_times.append(time.perf_counter() - t0)
        identical &= bool(np.array_equal(res.samples, one.samples, equal_nan=True))
    cal, cal_serial = float(np.median(cal_times)), float(np.median(serial_times))
    repro = reproduce_speedup(res.to_config(cfg), args.trials, args.rounds)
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
                        "ms_per_probe": 1000 * cal / max(1, int(res.probes.sum())), "rounds": cal_times,
                        "one_by_one_seconds": cal_serial, "one_by_one_rounds": serial_times,
                        "speedup": cal_serial / cal, "identical": identical,
                        "note": "the walks (two start states at a time, MujocoPlant.walk_physics) and the probes of each "
                                "start state (MujocoPlant.probe) on 2 threads, against one by one"},
        "reproduce": repro,
    }
    print(f"physics: {rate:,.0f} mj_step/s at dt = {plant.params.timestep * 1000:g} ms; establishing the grasp {establish:.2f} s")
    print(f"per action: median {acts['median_ms']:.1f} ms, p95 {acts['p95_ms']:.1f} ms, max {acts['max_ms']:.1f} ms "
          f"over {acts['actions']} actions ({acts['mean_simulated_s']:.2f} s simulated on average, "
          f"{acts['settle_timeouts']} settle timeouts); = {doc['per_action_vs_physics']:.0f} physics steps of wall time")
    print(f"calibration: {args.starts} starts, {doc['calibration']['probes']} probes in {cal:.2f} s with the walks and "
          f"probes on 2 threads, {cal_serial:.2f} s one by one (medians of {args.rounds}): speed-up {cal_serial / cal:.2f}x, "
          f"tables identical: {identical}")
    print(f"reproduce --plant mujoco protocol, {repro['trials_per_target']} trial(s) per target ({repro['episodes']} "
          f"episodes): 1 worker {repro['median_1_worker_s']:.1f} s, 2 workers {repro['median_2_workers_s']:.1f} s "
          f"(medians of {args.rounds}): speed-up {repro['speedup']:.2f}x, results identical: {repro['identical']}; "
          f"projected for 20 trials per target with 2 workers: {repro['projected_full_s']:.0f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(doc, fh, indent=2)


if __name__ == "__main__":
    main()
