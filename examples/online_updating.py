"""Online updating of the effect table against a mismatched plant (docs/method.md).

The planner starts from the paper's Table 1; the table plant's true table is the first MuJoCo hand's
calibrated one, rounded to 0.01° (``postgrasp.adapt_study.MUJOCO_V1_TABLE``). Compares the fixed Table 1, the per-action
median, the joint Gaussian model on its mean (bayes), with Thompson sampling and with goal-aimed optimism,
and the oracle (the true table), 10 seeds per target; prints a Markdown table (converged trials, mean
steps, and mean steps relative to the oracle's).

    python examples/online_updating.py
"""

import numpy as np

import postgrasp as pg
from postgrasp.adapt_study import MUJOCO_V1_TABLE, TARGETS


def main() -> None:
    cfg = pg.paper_config("2d")
    true = np.array(MUJOCO_V1_TABLE)
    oracle = cfg.replace(effects=pg.EffectTable(true))
    print("| planner | " + " | ".join(str([int(v) for v in t]) for t in TARGETS)
          + " | converged | mean steps | × oracle |")
    print("|---|" + "---|" * (len(TARGETS) + 3))
    rows = []
    for name, c, online in (("Table 1", cfg, "off"), ("Table 1 + median", cfg, "median"),
                            ("Table 1 + bayes", cfg, "bayes"), ("Table 1 + thompson", cfg, "thompson"),
                            ("Table 1 + optimistic", cfg, "optimistic"),
                            ("oracle", oracle, "off")):
        cells, total, steps = [], 0, []
        for tgt in TARGETS:
            ok = 0
            for seed in range(10):
                ep = pg.run_episode(pg.Planner(c), pg.TablePlant(cfg, effects=true), tgt, seed=seed, online=online)
                ok += ep.success
                steps.append(ep.steps)
            cells.append(f"{ok}/10")
            total += ok
        rows.append((name, cells, total, float(np.mean(steps))))
    best = rows[-1][3]  # the oracle's mean steps
    for name, cells, total, mean in rows:
        print(f"| {name} | " + " | ".join(cells) + f" | {total}/{10 * len(TARGETS)} | {mean:.2f} | {mean / best:.2f} |")

if __name__ == "__main__":
    main()
