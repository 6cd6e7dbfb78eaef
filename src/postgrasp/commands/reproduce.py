"""``postgrasp reproduce``: the paper's protocol, its tables and figures (library: :mod:`postgrasp.experiments`)."""

from __future__ import annotations

import sys
import time
from dataclasses import replace

from ..cliutil import (
    check_counts,
    Outputs,
    Progress,
    add_executor_args,
    check_executor_args,
    extra_message,
    interrupted_message,
    load_config_args,
    plural,
    provenance,
    reuse_message,
    search_help,
)
from ..errors import ConfigError

EXAMPLES = """examples:
  postgrasp reproduce                      # one run of the paper's protocol, to results/
  postgrasp reproduce --repeats 20 --seed 7 --out runs/r20
  postgrasp reproduce --repeats 20 --workers 2           # local process pool
  postgrasp reproduce --repeats 20 --executor ray --workers 2
  postgrasp reproduce --plant mujoco --calibrate --workers 2 --out runs/mujoco   # on the MuJoCo hand
  postgrasp reproduce --plant mujoco --config runs/mujoco/calibrated.toml --trials 5

Finished trials are saved in DIR/trials.jsonl as they finish; after Ctrl-C,
rerunning the same command resumes (--fresh starts over).
"""


def register(sub, parser_class, formatter_class) -> None:
    """Add ``reproduce`` to the CLI."""
    r = sub.add_parser(
        "reproduce",
        help="run the paper's protocol; write Tables 2 and 3, the horizon comparison and Figs. 1-2",
        description="Run the paper's protocol R times (6 tilt targets and 5 2-D targets, 20 trials each, "
        "H = 3, and the 2-D task with H = 1), print the tables next to the paper's values and "
        "write results.json (and its rows as results.csv), trials.csv (one row per trial), table2.md, table3.md, horizon.md, fig1.png and "
        "fig2.png to DIR.",
        epilog=EXAMPLES,
        formatter_class=formatter_class,
    )
    r.add_argument("--repeats", type=int, default=1, metavar="R", help="independent runs of the protocol (default 1)")
    r.add_argument("--seed", type=int, default=0, metavar="S", help="root seed (default 0)")
    r.add_argument("--out", default="results", metavar="DIR", help="output folder (default results/)")
    r.add_argument("--trials", type=int, default=20, metavar="N", help="trials per target (default 20, as the paper)")
    r.add_argument("--search", default="auto", metavar="METHOD", help=search_help("auto"))
    r.add_argument("--plant", default="table", metavar="KIND",
                   help="table (the paper's plant of eq. 3, default) or mujoco (the default MuJoCo hand, pip extra "
                        "mujoco; needs --calibrate or --config)")
    r.add_argument("--calibrate", action="store_true",
                   help="--plant mujoco: first identify the planner's table on the hand, as 'postgrasp calibrate "
                        "--plant mujoco' does (writes DIR/calibrated.toml)")
    r.add_argument("--starts", type=int, default=20, metavar="N", help="--calibrate: start states (default 20)")
    r.add_argument("--config", metavar="FILE",
                   help="--plant mujoco: a 2-D config calibrated on the hand (e.g. DIR/calibrated.toml of an "
                        "earlier run); Table 2 uses its tilt column")
    r.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_executor_args(r)
    r.set_defaults(func=cmd_reproduce)


def cmd_reproduce(args) -> int:
    from ..experiments import aggregate, paper_protocol, run_trial, run_trials
    from ..io.results import (
        csv_text,
        horizon_markdown,
        summary_rows,
        table2_markdown,
        table3_markdown,
        to_json,
        trials_csv,
    )
    from ..plots import figure_png

    check_counts(args, positive=("repeats", "trials"), search=True)
    _check_reproduce_plant(args)
    outputs = Outputs()
    out = outputs.folder("--out", args.out)
    check_executor_args(args)
    physics = args.plant != "table"
    cfg2d = _reproduce_config(args) if (physics and args.config) else None
    from ..executors import TrialStore

    t0 = time.perf_counter()
    calibration = None
    if physics and args.calibrate:
        cfg2d, calibration = _reproduce_calibration(args, outputs, out)
    from ..experiments import protocol_configs

    configs = protocol_configs(cfg2d)
    specs = paper_protocol(args.repeats, args.seed, args.trials, args.search, configs)
    # On a physics plant the table plant runs the same protocol next to it (it takes a second).
    table_specs = paper_protocol(args.repeats, args.seed, args.trials, args.search) if physics else []
    everything = specs + table_specs
    store = TrialStore(out / "trials.jsonl", everything, fresh=args.fresh)
    if store.restarted or (not args.quiet and store.done):
        print(reuse_message("reproduce", store), file=sys.stderr)
    reused = len(store.done)
    progress = Progress("reproduce", not args.quiet)
    progress(reused, store.total)  # the bar and its ETA from the start, not from the first saved chunk
    try:
        results = run_trials(
            everything,
            progress=progress,
            workers=args.workers,
            executor=args.executor,
            address=args.address,
            store=store,
        )
    except KeyboardInterrupt:
        print(interrupted_message("reproduce", store), file=sys.stderr)
        return 130
    trial_seconds = time.perf_counter() - t0 - (calibration["seconds"] if calibration else 0.0)
    doc = aggregate(results[: len(specs)], args.repeats, args.seed, args.trials)
    doc["search"] = args.search
    tilt_cfg = specs[0].config
    two_cfg = _first(specs, "two_dim", (15.0, -8.0)).config
    if physics:
        doc["plant"] = args.plant
        doc["plant_note"] = ("the table calibrated on the hand by --calibrate" if args.calibrate
                             else f"the table of {args.config}")
        doc["config_source"] = "--calibrate" if args.calibrate else args.config
        if calibration is not None:
            doc["calibration"] = calibration
        doc["table_plant"] = aggregate(results[len(specs):], args.repeats, args.seed, args.trials)
        doc["seconds"] = {"trials": trial_seconds, "workers": args.workers, "executor": args.executor,
                          "reused_trials": reused}
    # Provenance is an addition at the end: without it the document is the one of earlier versions.
    doc["provenance"] = provenance(args, {"tilt": tilt_cfg, "2d": two_cfg})
    text = {"table2.md": table2_markdown(doc), "table3.md": table3_markdown(doc), "horizon.md": horizon_markdown(doc)}
    outputs.add(out / "results.json", to_json(doc))
    for name, data in text.items():
        outputs.add(out / name, data)
    outputs.add(out / "results.csv", csv_text(summary_rows("reproduce", doc)))  # the tables' rows (docs/results.md)
    outputs.add(out / "trials.csv", trials_csv(results))  # one row per trial
    # Representative episodes: trial 0 of repeat 0 for the 20° and [15, -8] targets.
    fig1 = run_trial(replace(_first(specs, "single_axis", (20.0,)), keep_episode=True))
    fig2 = run_trial(replace(_first(specs, "two_dim", (15.0, -8.0)), keep_episode=True))
    on = f" ({args.plant} plant)" if physics else ""
    outputs.add(out / "fig1.png", figure_png(fig1.episode, tilt_cfg, f"Fig. 1 — single-axis adjustment, target 20°{on}"))
    outputs.add(out / "fig2.png", figure_png(fig2.episode, two_cfg, f"Fig. 2 — 2-D adjustment, target [15°, −8°]{on}"))
    names = outputs.names + ["trials.jsonl"]
    outputs.commit()
    for data in text.values():
        print(data)
    ok = "all trials reached the threshold" if doc["all_trials_succeeded"] else "SOME TRIALS FAILED"
    lo, hi = doc["motor_range_seen"]
    again = f" ({reused} of them reused from {store.path})" if reused else ""
    where = f" on the {args.plant} plant (and {len(table_specs)} on the table plant)" if physics else ""
    print(f"{plural(doc['total_trials'], 'trial')}{where}{again}, {ok}; motor references seen in [{lo:g}, {hi:g}]°; "
          f"{time.perf_counter() - t0:.1f} s; wrote {', '.join(names)} to {out}/")
    return 0 if doc["all_trials_succeeded"] else 1


def _check_reproduce_plant(args) -> None:
    """--plant, --calibrate, --config and --starts of reproduce, before any work."""
    from ..plants import PLANT_KINDS

    if args.plant not in PLANT_KINDS:
        raise ConfigError("--plant", args.plant, f"must be one of {', '.join(PLANT_KINDS)}")
    if args.plant == "table":
        if args.calibrate:
            raise ConfigError("--calibrate", True, "is for --plant mujoco (the table plant runs the paper's Table 1)")
        if args.config is not None:
            raise ConfigError("--config", args.config, "is for --plant mujoco (the table plant runs the paper's presets)")
    else:
        if args.calibrate and args.config is not None:
            raise ConfigError("--config", args.config, "cannot be combined with --calibrate (the table comes from one "
                              "or the other)")
        if not args.calibrate and args.config is None:
            raise ConfigError("--plant", args.plant, "needs --calibrate (identify the table on the hand first) or "
                              "--config FILE (a config calibrated on the hand)")
        import importlib.util

        if importlib.util.find_spec(args.plant) is None:
            raise ConfigError("--plant", args.plant, extra_message(args.plant))
    if args.starts < 1:
        raise ConfigError("--starts", args.starts, "must be >= 1")
    if args.starts != 20 and not args.calibrate:
        raise ConfigError("--starts", args.starts, "is for --calibrate")


def _reproduce_config(args):
    """The calibrated 2-D config of ``--config`` for ``--plant``: a config of that plant, with tilt and rotation."""
    from ..experiments import tilt_config
    from ..io.config import load_config
    from ..plants import check_plant_options

    cfg = load_config(args.config)  # as it is: no --plant override (the table must be the hand's)
    if cfg.plant.kind != args.plant:
        raise ConfigError("--config", args.config, f"is a config of the {cfg.plant.kind} plant; --plant {args.plant} "
                          f"needs a config calibrated on it (plant.kind = \"{args.plant}\")")
    if cfg.effects.axes != ("tilt", "rotation"):
        raise ConfigError("--config", args.config, f"has pose axes {list(cfg.effects.axes)}; the protocol needs the "
                          "2-D task's [\"tilt\", \"rotation\"] (Table 2 uses its tilt column)")
    check_plant_options(cfg)
    tilt_config(cfg)
    return cfg


def _reproduce_calibration(args, outputs, out):
    """``postgrasp calibrate --plant KIND --starts N --seed S`` on the hand; the config and a summary for results.json."""
    from .. import __version__
    from ..calibration import calibrate_config
    from ..calibration_config import config_text

    base = load_config_args(args, kind=args.plant)  # the paper's 2-D preset on the plant, as calibrate builds it
    progress = Progress("reproduce: calibrate", not args.quiet, unit="start")
    progress(0, args.starts)  # the bar from the start: the first start's time counts towards the ETA
    res, cfg = calibrate_config(base, starts=args.starts, walk=4, seed=args.seed, progress=progress)
    line = f"postgrasp calibrate --plant {args.plant} --starts {args.starts} --walk 4 --seed {args.seed}"
    prov = provenance(args)
    outputs.add(out / "calibrated.toml", config_text(res, cfg, f"{line} (postgrasp {__version__}, source "
                                                                 f"{prov['source']}, in: {prov['command']})"))
    from ..presets import PAPER_MU

    outputs.add(out / "calibration.md", f"Calibration on the {args.plant} hand: {line}\n\n" + res.markdown(PAPER_MU))
    summary = {"command": line, "starts": args.starts, "walk": 4, "seed": args.seed, "seconds": res.seconds,
               "probes": int(res.probes.sum()), "kept": int(res.kept.sum()),
               "settle_timeouts": int(res.timeouts.sum()), "mu": res.mu.tolist(), "spread": res.spread.tolist()}
    if not args.quiet:
        print(f"postgrasp reproduce: calibrated the {args.plant} hand: {summary['probes']} probes "
              f"({summary['kept']} kept) in {res.seconds:.1f} s", file=sys.stderr)
    return cfg, summary


def _first(specs, group, target):
    return next(s for s in specs if s.group == group and s.target == target)
