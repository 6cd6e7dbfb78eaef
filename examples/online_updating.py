"""Online updating of the effect table against a mismatched plant (docs/method.md).

The planner starts from the paper's Table 1; the table plant's true table is the MuJoCo hand's
calibrated one (examples/mujoco-2d-calibrated.toml). Compares the fixed Table 1, Table 1 with
online updating, and the oracle (the true table), 10 seeds per target.

    python examples/online_updating.py
"""

from pathlib import Path

import numpy as np

import postgrasp as pg
from postgrasp.adapt import OnlineEffectTable
from postgrasp.io import load_config

TARGETS = [(4, 8), (5, -8), (-5, 8), (6, 0), (0, 12), (-12, 0), (10, 5), (-10, -8)]


def main() -> None:
    cfg = pg.paper_config("2d")
    true = load_config(Path(__file__).with_name("mujoco-2d-calibrated.toml")).effects.mu
    oracle = cfg.replace(effects=pg.EffectTable(true))
    print("| planner | " + " | ".join(str(list(t)) for t in TARGETS) + " | converged |")
    print("|---|" + "---|" * (len(TARGETS) + 1))
    for name, c, online in (("Table 1", cfg, False), ("Table 1 + online", cfg, True), ("oracle", oracle, False)):
        cells, total = [], 0
        for tgt in TARGETS:
            ok = 0
            for seed in range(10):
                learner = OnlineEffectTable(c.effects.mu) if online else None
                ep = pg.run_episode(pg.Planner(c), pg.TablePlant(cfg, effects=true), tgt, seed=seed, online=learner)
                ok += ep.success
            cells.append(f"{ok}/10")
            total += ok
        print(f"| {name} | " + " | ".join(cells) + f" | {total}/{10 * len(TARGETS)} |")


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
