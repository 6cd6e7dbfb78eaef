"""Learning from a calibrated table: the structured prior against the calibration's own (``--online-prior``).

A table calibrated on the paper's table plant (40 start states, as ``postgrasp calibrate --plant table
--starts 40 --online-prior`` does) is the planner's table; its ``[online] prior_cov`` is the
calibration's spread (:func:`postgrasp.calibration_config.online_prior`, about the noise sd here). The
optimistic learner starts from it with the structured prior and with the calibration's, on every
mismatch of ``postgrasp study adapt`` (the truth is the calibrated table's: a correct table, then
mirrored, rotated, sign-flipped, drifting, or the first MuJoCo hand's), 8 targets x ``--trials``.
A tight prior must not cost the recovery from a table that turns out wrong: it is the joint
hypothesis's, the mixture's other hypotheses keep their structured priors (docs/method.md); the last
row is the joint Gaussian alone (``structures = ["joint"]``) on that prior.

    python examples/calibrated_prior.py [--trials 10] [--workers 2]
"""

import argparse
import time
from dataclasses import replace

import postgrasp as pg
from postgrasp.adapt_study import MISMATCHES, TARGETS, adapt_specs, adapt_summary
from postgrasp.calibration import calibrate_config
from postgrasp.executors import run_specs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10, help="trials per target (default 10)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    t0 = time.time()
    res, cal = calibrate_config(pg.paper_config("2d"), starts=40)
    prior = res.online_prior(cal)
    tight = replace(cal.online, prior_cov=prior)
    priors = {"structured prior": cal, "the calibration's prior": cal.replace(online=tight),
              "the calibration's prior, the joint Gaussian alone": cal.replace(online=replace(tight, structures=("joint",)))}
    mismatches = list(MISMATCHES)
    print(f"`python examples/calibrated_prior.py --trials {args.trials}`\n")
    print(f"The calibration's prior sd per action: {' '.join(f'{v:.3f}' for v in prior.diagonal() ** 0.5)}\n")
    print("| optimistic learner from | " + " | ".join(mismatches) + " |")
    print("|---|" + "---|" * len(mismatches))
    for name, cfg in priors.items():
        summary = adapt_summary(run_specs(adapt_specs(cfg, mismatches, ["optimistic"], TARGETS, args.trials),
                                          workers=args.workers), 1)
        cells = {r["mismatch"]: r for r in summary["rows"]}
        print(f"| {name} | " + " | ".join(
            f"{round(cells[m]['success']['mean'] * cells[m]['episodes'])}/{cells[m]['episodes']}, "
            f"{cells[m]['steps']['mean']:.2f} steps" for m in mismatches) + " |")
    print(f"\n({time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
