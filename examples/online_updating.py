"""Online updating of the effect table against a mismatched plant (docs/method.md).

The planner starts from the paper's Table 1; the table plant's true table is the first MuJoCo hand's
calibrated one, rounded to 0.01° (``postgrasp.adapt_study.MUJOCO_V1_TABLE``). Compares the fixed Table 1, the per-action
median, the Gaussian learners (the mixture of structural hypotheses, ``[online] structures``) on their mean
(bayes), with Thompson sampling and with goal-aimed optimism, the optimistic learner on the joint hypothesis
alone (``structures = ["joint"]``), and the oracle (the true table), 10 seeds per target; prints a Markdown
table (converged trials, mean steps, and mean steps relative to the oracle's).

    python examples/online_updating.py                        # seeds 0-9 of each target
    python examples/online_updating.py --first 100 --seeds 20 # held-out seeds 100-119
"""

import argparse
from dataclasses import replace

import numpy as np

import postgrasp as pg
from postgrasp.adapt_study import MUJOCO_V1_TABLE, TARGETS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--first", type=int, default=0, help="first seed (default 0)")
    ap.add_argument("--seeds", type=int, default=10, help="seeds per target (default 10)")
    args = ap.parse_args()
    seeds = range(args.first, args.first + args.seeds)
    cfg = pg.paper_config("2d")
    joint = cfg.replace(online=replace(cfg.online, structures=("joint",)))
    true = np.array(MUJOCO_V1_TABLE)
    oracle = cfg.replace(effects=pg.EffectTable(true))
    print("| planner | " + " | ".join(str([int(v) for v in t]) for t in TARGETS)
          + " | converged | mean steps | × oracle |")
    print("|---|" + "---|" * (len(TARGETS) + 3))
    rows = []
    for name, c, online in (("Table 1", cfg, "off"), ("Table 1 + median", cfg, "median"),
                            ("Table 1 + bayes", cfg, "bayes"), ("Table 1 + thompson", cfg, "thompson"),
                            ("Table 1 + optimistic", cfg, "optimistic"),
                            ("Table 1 + optimistic, joint hypothesis alone", joint, "optimistic"),
                            ("oracle", oracle, "off")):
        cells, total, steps = [], 0, []
        for tgt in TARGETS:
            ok = 0
            for seed in seeds:
                ep = pg.run_episode(pg.Planner(c), pg.TablePlant(cfg, effects=true), tgt, seed=seed, online=online)
                ok += ep.success
                steps.append(ep.steps)
            cells.append(f"{ok}/{len(seeds)}")
            total += ok
        rows.append((name, cells, total, float(np.mean(steps))))
    best = rows[-1][3]  # the oracle's mean steps
    for name, cells, total, mean in rows:
        print(f"| {name} | " + " | ".join(cells)
              + f" | {total}/{len(seeds) * len(TARGETS)} | {mean:.2f} | {mean / best:.2f} |")


if __name__ == "__main__":
    main()
