"""The state-dependent learned model (``[online] model = "motor_linear"``) against the constant one.

Three measurements, printed as Markdown (docs/results/state_dependent_learning.md holds a run):

1. **Prediction.** On a table plant whose truth is motor-linear (the MuJoCo v3 hand's calibrated
   ``--jacobian`` fit, examples/mujoco-2d-spread-jacobian.toml, its slopes times ``--gain``), a random
   walk of 200 feasible actions from the grasp; each learner starts from the truth's μ with no slopes and
   predicts each step before it sees it: the mean prediction error per block of 40 steps.
2. **Closed loop on that truth.** The planner (H = 3) starts from the same constant table: fixed,
   ``optimistic`` learning a constant table, ``optimistic`` and ``bayes`` learning the motor-linear one
   (slopes from 0), and the oracle planning on the truth; 8 targets x ``--trials``.
3. **The MuJoCo v3 hand** (``--mujoco``): the calibrated motor-linear table fixed and learned, the
   calibrated constant table (examples/mujoco-2d-spread-calibrated.toml) fixed and learned, from the
   structured prior and from the calibration's own (``--online-prior``,
   examples/mujoco-2d-spread-calibrated-prior.toml); the 8 targets
   of ``postgrasp study adapt --plant mujoco`` x ``--trials``.

    python examples/state_dependent_learning.py [--trials 5] [--gain 1] [--mujoco] [--mujoco-trials 3]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import postgrasp as pg
from postgrasp.adapt import OnlineSpec, make_learner
from postgrasp.adapt_study import MUJOCO_TARGETS
from postgrasp.io.config import load_config
from postgrasp.plants import make_plant
from postgrasp.problem import EffectTable, PlantSpec

HERE = Path(__file__).resolve().parent
TARGETS = ((20, 0), (-20, 0), (0, 20), (0, -20), (15, -10), (-15, 10), (10, 10), (-10, -10))


def synthetic(gain: float):
    """(truth config: the motor-linear table plant, prior config: its μ as a constant table)."""
    base = load_config(HERE / "mujoco-2d-spread-jacobian.toml")
    e = base.effects
    truth = base.replace(effects=EffectTable(e.mu, axes=e.axes, jacobian=gain * e.jacobian, reference=e.reference),
                         plant=PlantSpec(kind="table", noise_sd=0.1))
    return truth, truth.replace(effects=EffectTable(e.mu, axes=e.axes))


def random_walk(cfg, steps: int, seed: int = 0, noise: float = 0.1) -> list:
    """(action, references, observed change) of a random walk of feasible actions on ``cfg``'s table."""
    rng = np.random.default_rng(seed)
    eff, incr, lo, hi = cfg.effects, cfg.actions.increments, cfg.motors.lower, cfg.motors.upper
    out, m = [], np.array(cfg.motors.initial, dtype=float)
    for _ in range(steps):
        ok = np.flatnonzero(np.all((m + incr >= lo) & (m + incr <= hi), axis=1))
        a = int(rng.choice(ok))
        out.append((a, m.copy(), eff.delta(m[None], np.array([a]))[0] + noise * rng.standard_normal(eff.mu.shape[1])))
        m = m + incr[a]
    return out


def prediction(truth, prior, steps: int = 200, block: int = 40, seed: int = 0) -> dict:
    """Mean prediction error (degrees) per block of steps of a random walk, per learner."""
    learners = {"constant table (bayes)": make_learner(prior.replace(online=OnlineSpec(method="bayes"))),
                "motor-linear (bayes)": make_learner(prior.replace(online=OnlineSpec(method="bayes",
                                                                                     model="motor_linear")))}
    eff = truth.effects
    walk = random_walk(truth, steps, seed, truth.plant.noise_sd)
    out = {}
    for name, model in learners.items():
        model.reset(seed=seed)
        err = []
        for a, m, y in walk:
            tab = model.table()
            pred = tab.delta(m[None], np.array([a]))[0] if isinstance(tab, EffectTable) else tab[a]
            err.append(float(np.linalg.norm(pred - eff.delta(m[None], np.array([a]))[0])))
            model.observe(a, m, y)
        out[name] = [float(np.mean(err[i:i + block])) for i in range(0, steps, block)]
    return out


def closed_loop(cells, plant_cfg, targets, trials: int, seed: int) -> list:
    """Per cell: (name, converged, trials, mean steps, mean steps of the converged)."""
    rows = []
    for name, cfg, online in cells:
        planner = pg.Planner(cfg)
        res = []
        for t in targets:
            for s in range(trials):
                plant = make_plant(plant_cfg, seed=seed + s)
                ep = pg.run_episode(planner, plant, np.array(t, dtype=float), seed=seed + s, online=online,
                                    stop_on_plant_error=True)
                res.append((bool(ep.success), len(ep.actions)))
        conv = [n for ok, n in res if ok]
        rows.append((name, len(conv), len(res), float(np.mean([n for _, n in res])),
                     float(np.mean(conv)) if conv else float("nan")))
    return rows


def table(rows) -> str:
    lines = ["| planner | converged | mean steps | steps of the converged |", "|---|---|---|---|"]
    lines += [f"| {n} | {c}/{t} | {s:.1f} | {sc:.1f} |" for n, c, t, s, sc in rows]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--gain", type=float, default=1.0, help="the truth's slopes: the calibrated ones times this")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--mujoco", action="store_true", help="also the MuJoCo v3 hand (pip extra 'mujoco')")
    ap.add_argument("--mujoco-trials", type=int, default=3)
    args = ap.parse_args()
    t0 = time.time()
    truth, prior = synthetic(args.gain)
    ml = OnlineSpec(model="motor_linear")
    print(f"# The state-dependent learned model\n\n`python examples/state_dependent_learning.py --trials {args.trials} "
          f"--gain {args.gain:g}{' --mujoco --mujoco-trials ' + str(args.mujoco_trials) if args.mujoco else ''}`\n")
    print(f"## 1. Prediction error on a random walk (truth: the v3 hand's motor-linear fit, slopes x {args.gain:g})\n")
    print("| learner | " + " | ".join(f"steps {i + 1}-{i + 40}" for i in range(0, 200, 40)) + " |")
    print("|---|" + "---|" * 5)
    for name, errs in prediction(truth, prior).items():
        print(f"| {name} | " + " | ".join(f"{e:.3f}" for e in errs) + " |")
    print(f"\n## 2. Closed loop on that truth (H = 3, {len(TARGETS)} targets x {args.trials} trials)\n")
    cells = [("oracle (the truth)", truth, None), ("fixed constant table", prior, None),
             ("optimistic, constant table", prior, "optimistic"),
             ("optimistic, motor-linear", prior.replace(online=ml), "optimistic"),
             ("bayes, motor-linear", prior.replace(online=ml), "bayes")]
    print(table(closed_loop(cells, truth, TARGETS, args.trials, args.seed)))
    if args.mujoco:
        jac = load_config(HERE / "mujoco-2d-spread-jacobian.toml")
        con = load_config(HERE / "mujoco-2d-spread-calibrated.toml")
        pri = load_config(HERE / "mujoco-2d-spread-calibrated-prior.toml")  # the same table, --online-prior
        print(f"\n## 3. The MuJoCo v3 hand ({len(MUJOCO_TARGETS)} targets x {args.mujoco_trials} trials)\n")
        cells = [("fixed motor-linear (calibrated --jacobian)", jac, None),
                 ("optimistic, motor-linear", jac, "optimistic"), ("bayes, motor-linear", jac, "bayes"),
                 ("fixed constant (calibrated)", con, None), ("optimistic, constant table", con, "optimistic"),
                 ("optimistic, constant table, the calibration's prior", pri, "optimistic"),
                 ("bayes, constant table, the calibration's prior", pri, "bayes")]
        print(table(closed_loop(cells, jac, MUJOCO_TARGETS, args.mujoco_trials, 1000)))
    print(f"\n({time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
