"""``postgrasp study horizon`` (the paper's horizon comparison, extended to any horizons) and
``postgrasp study baselines`` (the planner against what a user would otherwise pick)."""

from __future__ import annotations

import json
import sys
import time

from ..cliutil import (
    check_counts,
    Outputs,
    Progress,
    add_executor_args,
    check_executor_args,
    interrupted_message,
    provenance,
    require_extra,
    reuse_message,
    search_help,
)
from ..errors import ConfigError

EXAMPLES = """examples:
  postgrasp study horizon                                  # H = 1 2 3 4 6 8 10, one repeat
  postgrasp study horizon --horizons 1 3 6 --repeats 17 --workers 2 --out runs/h
  postgrasp study horizon --executor ray --address auto    # on an existing Ray cluster

Writes DIR/horizon_study.json, .csv, .md, .png and trials.csv (one row per trial); finished
trials are saved in DIR/trials.jsonl as they finish, and rerunning the same command resumes.
"""


EXAMPLES_BASELINES = """examples:
  postgrasp study baselines --out runs/b                                  # table plant, paper's 2-D targets
  postgrasp study baselines --plant mujoco --config examples/mujoco-2d-calibrated.toml --workers 2

Writes DIR/baselines.json, .csv, .md, .png and trials.csv; finished trials are saved in DIR/trials.jsonl
as they finish, and rerunning the same command resumes.
"""


def register(sub, parser_class, formatter_class) -> None:
    st = sub.add_parser(
        "study",
        help="studies beyond the paper (the horizon study, the adaptation study)",
        description="Studies beyond the paper's protocol.",
        epilog=EXAMPLES,
        formatter_class=formatter_class,
    )
    ssub = st.add_subparsers(dest="study", metavar="STUDY", parser_class=parser_class)
    h = ssub.add_parser(
        "horizon",
        help="switches, steps, energy, errors, success and decision latency per horizon, both tasks",
        description="Run the paper's protocol (both tasks, all targets, 20 trials each) at every horizon "
        "and report per horizon: switches, steps, action energy, final and average error, success rate "
        "and decision latency (median and p99, one decision at a time on one core).",
        epilog=EXAMPLES,
        formatter_class=formatter_class,
    )
    h.add_argument("--horizons", type=int, nargs="+", default=[1, 2, 3, 4, 6, 8, 10], metavar="H",
                   help="prediction horizons to compare (default 1 2 3 4 6 8 10)")
    h.add_argument("--repeats", type=int, default=1, metavar="R", help="independent runs of the protocol (default 1)")
    h.add_argument("--trials", type=int, default=20, metavar="N", help="trials per target (default 20)")
    h.add_argument("--seed", type=int, default=0, metavar="S", help="root seed (default 0)")
    h.add_argument("--search", default="auto", metavar="METHOD", help=search_help("auto"))
    h.add_argument("--out", default="results/horizon", metavar="DIR", help="output folder (default results/horizon)")
    h.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_executor_args(h)
    h.set_defaults(func=cmd_study_horizon)
    a = ssub.add_parser(
        "adapt",
        help="online learners against plants whose true table differs from the planner's",
        description="Start the planner from the paper's Table 1 on plants whose truth differs (mirrored, rotated "
        "and scaled, a finger flipped, a drift, the first MuJoCo hand's table, or the MuJoCo hand itself) and "
        "compare the learners (off, median, bayes, thompson, optimistic) with the true-table oracle: success, steps, "
        "action energy and final error, overall and per target.",
        epilog=EXAMPLES_ADAPT,
        formatter_class=formatter_class,
    )
    a.add_argument("--plant", choices=("table", "mujoco"), default="table",
                   help="table: every mismatch of the table plant (default); mujoco: the MuJoCo hand itself")
    a.add_argument("--mismatches", nargs="+", metavar="NAME",
                   help="table-plant mismatches to run (default: all; listed in docs/method.md)")
    a.add_argument("--learners", nargs="+", metavar="NAME", default=None,
                   help="default: off median bayes thompson optimistic oracle (on the MuJoCo hand the oracle plans on its calibrated table)")
    a.add_argument("--targets", choices=("reach", "paper"), default="reach",
                   help="reach: targets in reach of every table-plant mismatch (default); paper: Table 3's targets")
    a.add_argument("--repeats", type=int, default=1, metavar="R", help="independent repeats (default 1)")
    a.add_argument("--trials", type=int, default=10, metavar="N", help="trials per target (default 10)")
    a.add_argument("--seed", type=int, default=0, metavar="S", help="root seed (default 0)")
    a.add_argument("--out", default="results/adapt", metavar="DIR", help="output folder (default results/adapt)")
    a.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_executor_args(a)
    a.set_defaults(func=cmd_study_adapt)
    b = ssub.add_parser(
        "baselines",
        help="the planner against random, greedy, resolved-rate and nearest-action baselines",
        description="Run the baselines on the same targets and plant noise (the paper's targets on the table "
        "plant, the reachable ones on the MuJoCo hand) and report per baseline, per target and overall: "
        "success, steps, final and average error, action energy and switches (mean ± sd across repeats).",
        epilog=EXAMPLES_BASELINES,
        formatter_class=formatter_class,
    )
    b.add_argument("--plant", default="table", metavar="KIND", help="table (default) or mujoco")
    b.add_argument("--config", metavar="FILE", help="a TOML config (default: the paper's 2-D preset)")
    b.add_argument("--repeats", type=int, metavar="R", help="repeats (default 5 on the table plant, 2 on mujoco)")
    b.add_argument("--trials", type=int, metavar="N", help="trials per target (default 20 table, 3 mujoco)")
    b.add_argument("--seed", type=int, default=0, metavar="S", help="root seed (default 0)")
    b.add_argument("--best-horizon", type=int, default=None, metavar="H",
                   help="the planner's best horizon from the horizon study (default 4)")
    b.add_argument("--out", default="results/baselines", metavar="DIR", help="output folder (default results/baselines)")
    b.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_executor_args(b)
    b.set_defaults(func=cmd_study_baselines)
    st.set_defaults(func=lambda args: _need_study(st))


EXAMPLES_ADAPT = """examples:
  postgrasp study adapt --workers 2 --out runs/adapt                 # every table-plant mismatch
  postgrasp study adapt --mismatches mirror drift --learners off thompson oracle
  postgrasp study adapt --plant mujoco --trials 5 --out runs/adapt-mujoco

Writes DIR/adapt_study.json, .csv, .md, .png and trials.csv; finished trials are saved in
DIR/trials.jsonl as they finish, and rerunning the same command resumes.
"""

def cmd_study_adapt(args) -> int:
    from ..adapt_study import MISMATCHES, MUJOCO_TARGETS, STUDY_LEARNERS, TARGETS, adapt_specs, adapt_summary
    from ..io.results import adapt_study_markdown
    from ..plots import adapt_study_png
    from ..presets import TWO_DIM_TARGETS, paper_config

    check_counts(args, positive=("repeats", "trials"))
    if args.plant == "mujoco":
        if args.mismatches:
            raise ConfigError("--mismatches", args.mismatches, "are table-plant mismatches (not with --plant mujoco)")
        mismatches, targets = ["mujoco"], MUJOCO_TARGETS
        learners = args.learners or list(STUDY_LEARNERS)
    else:
        mismatches = args.mismatches or list(MISMATCHES)
        targets = TARGETS if args.targets == "reach" else TWO_DIM_TARGETS
        learners = args.learners or list(STUDY_LEARNERS)
        for m in mismatches:
            if m not in MISMATCHES:
                raise ConfigError("--mismatches", m, f"must be one of {', '.join(MISMATCHES)}")
    for n in learners:
        if n not in STUDY_LEARNERS:
            raise ConfigError("--learners", n, f"must be one of {', '.join(STUDY_LEARNERS)}")
    if args.plant == "mujoco":
        require_extra("--plant", "mujoco", "mujoco")  # before the trial store is written
    check_executor_args(args)
    outputs = Outputs()
    out = outputs.folder("--out", args.out)
    t0 = time.perf_counter()
    specs = adapt_specs(paper_config("2d"), mismatches, learners, targets, args.trials, args.seed, args.repeats)
    results = _run_study("adapt", specs, args, out)
    if results is None:
        return 130
    doc = adapt_summary(results, args.repeats)
    doc.update(plant=args.plant, trials=args.trials, seed=args.seed, targets=[list(t) for t in targets],
               provenance=provenance(args, paper_config("2d")))
    md = adapt_study_markdown(doc)
    return _write_study(outputs, out, "adapt_study", doc, md, adapt_study_png(doc), results, t0)


def _run_study(name: str, specs, args, out):
    """Run a study's specs on the executor its flags choose, resuming from ``out/trials.jsonl``.

    Returns the results, or None after Ctrl-C (the finished trials are kept for the rerun).
    """
    from ..executors import TrialStore, run_specs

    store = TrialStore(out / "trials.jsonl", specs, fresh=args.fresh)
    if store.restarted or (not args.quiet and store.done):
        print(reuse_message(f"study {name}", store), file=sys.stderr)
    progress = Progress(f"study {name}", not args.quiet)
    progress(len(store.done), store.total)  # the bar and its ETA from the start, not from the first saved chunk
    try:
        return run_specs(specs, workers=args.workers, executor=args.executor, address=args.address, store=store,
                         progress=progress)
    except KeyboardInterrupt:
        print(interrupted_message(f"study {name}", store), file=sys.stderr)
        return None


def _write_study(outputs, out, stem: str, doc: dict, md: str, png: bytes, results, t0: float) -> int:
    """Write a study's JSON, trial table, Markdown and figure all at once; print the Markdown and a summary line."""
    from ..io.results import csv_text, summary_rows, trials_csv

    episodes = len(results)
    outputs.add(out / f"{stem}.json", json.dumps(doc, indent=2) + "\n")
    kind = {"horizon_study": "horizon", "adapt_study": "adapt"}.get(stem, stem)
    outputs.add(out / f"{stem}.csv", csv_text(summary_rows(kind, doc)))  # the document's rows (docs/results.md)
    outputs.add(out / "trials.csv", trials_csv(results))  # one row per trial (docs/results.md)
    outputs.add(out / f"{stem}.md", md)
    outputs.add(out / f"{stem}.png", png)
    names = outputs.names
    outputs.commit()
    print(md)
    print(f"{episodes} episodes in {time.perf_counter() - t0:.1f} s; wrote {', '.join(names)} and trials.jsonl to {out}/")
    return 0


def _need_study(parser) -> int:
    parser.print_help(sys.stderr)
    return 2


def cmd_study_horizon(args) -> int:
    from ..io.results import horizon_study_markdown
    from ..plots import horizon_study_png
    from ..studies import horizon_specs, horizon_summary, measure_latency
    from ..trials import paper_trial_config, planner_for

    for h in args.horizons:
        if h < 1:
            raise ConfigError("--horizons", h, "every horizon must be >= 1")
    if len(set(args.horizons)) != len(args.horizons):
        raise ConfigError("--horizons", args.horizons, "must not repeat a horizon")
    check_counts(args, positive=("repeats", "trials"), search=True)
    check_executor_args(args)
    outputs = Outputs()
    out = outputs.folder("--out", args.out)
    horizons = sorted(args.horizons)
    # Fail early (before any trial) if a method cannot run at some horizon.
    for H in horizons:
        planner_for(paper_trial_config("2d", H, args.search))

    t0 = time.perf_counter()
    specs = horizon_specs(horizons, args.repeats, args.seed, args.trials, args.search)
    results = _run_study("horizon", specs, args, out)
    if results is None:
        return 130
    if not args.quiet:
        print("study horizon: measuring decision latency, one decision at a time", file=sys.stderr)
    latencies = {(task, H): measure_latency(task, H, args.search, args.seed) for task in ("tilt", "2d") for H in horizons}
    doc = horizon_summary(results, horizons, args.repeats, args.seed, args.trials, latencies)
    doc["search"] = args.search
    doc["provenance"] = provenance(args, {"tilt": paper_trial_config("tilt", horizons[0], args.search),
                                          "2d": paper_trial_config("2d", horizons[0], args.search)})
    md = horizon_study_markdown(doc)
    return _write_study(outputs, out, "horizon_study", doc, md, horizon_study_png(doc), results, t0)


def cmd_study_baselines(args) -> int:
    from ..baselines import BEST_HORIZON, baseline_specs, baseline_summary, baselines, baselines_markdown
    from ..baselines import baselines_png, study_targets
    from ..cliutil import load_config_args
    from ..plants import PLANT_KINDS

    if args.plant not in PLANT_KINDS:
        raise ConfigError("--plant", args.plant, f"must be one of {', '.join(PLANT_KINDS)}")
    mujoco = args.plant == "mujoco"
    repeats = args.repeats if args.repeats is not None else (2 if mujoco else 5)
    trials = args.trials if args.trials is not None else (3 if mujoco else 20)
    best = BEST_HORIZON if args.best_horizon is None else args.best_horizon
    check_counts(args, positive=("repeats", "trials", "best_horizon"))
    if mujoco:
        require_extra("--plant", "mujoco", "mujoco")  # before the trial store is written
    check_executor_args(args)
    outputs = Outputs()
    out = outputs.folder("--out", args.out)
    cfg = load_config_args(args)
    targets = study_targets(cfg)
    contenders = baselines(best)
    t0 = time.perf_counter()
    specs = baseline_specs(cfg, contenders, targets, trials, repeats, args.seed)
    results = _run_study("baselines", specs, args, out)
    if results is None:
        return 130
    doc = baseline_summary(results, contenders, targets, repeats, args.seed, trials, cfg)
    doc["provenance"] = provenance(args, cfg)
    md = baselines_markdown(doc)
    return _write_study(outputs, out, "baselines", doc, md, baselines_png(doc), results, t0)
