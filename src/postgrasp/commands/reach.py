"""``postgrasp reach``: closed-loop trials over targets on a plant, the reach map (library: :mod:`postgrasp.reach`)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from ..cliutil import (
    Outputs,
    Progress,
    add_executor_args,
    add_source_args,
    check_counts,
    check_executor_args,
    interrupted_message,
    load_config_args,
    provenance,
    require_extra,
    reuse_message,
)
from ..errors import ConfigError, InputError

EXAMPLES = """examples:
  postgrasp reach --config examples/mujoco-2d-calibrated.toml --target 4 -1 --target -4 1 --trials 10
  postgrasp reach --config examples/mujoco-tilt-calibrated.toml --grid -12 12 2 --trials 1 --out reach.json
  postgrasp reach --config examples/mujoco-2d-calibrated.toml --grid -20 20 5 --trials 4 --workers 2 --store runs/r

Finished trials are saved as they finish in --store DIR (DIR/trials.jsonl; by default next to
--out: reach.json keeps them in reach.trials.jsonl), and rerunning the same command resumes
(--fresh starts over). The records are the same for any --executor and --workers.
"""


def register(sub, parser_class, formatter_class) -> None:
    """Add ``reach`` to the CLI."""
    s = sub.add_parser(
        "reach",
        help="closed-loop study over targets on a plant (the reach map)",
        description="Run the planner in closed loop on the config's plant for each target, several trials "
        "each (observation noise from the config), and classify each failure: out of reach, slip "
        "(grasp lost or palm contact), limit cycle.",
        epilog=EXAMPLES,
        formatter_class=formatter_class,
    )
    add_source_args(s)
    s.add_argument("--target", type=float, nargs="+", action="append", metavar="DEG", help="a target (repeatable)")
    s.add_argument("--grid", type=float, nargs=3, metavar=("LO", "HI", "STEP"), help="targets on a grid (each axis)")
    s.add_argument("--trials", type=int, default=10, metavar="N", help="trials per target (default 10)")
    s.add_argument("--seed", type=int, default=0, metavar="S", help="root seed (default 0)")
    s.add_argument("--plant", metavar="KIND", help="override the config's plant kind: table or mujoco (default: the config's)")
    s.add_argument("--out", metavar="JSON", help="write the results, and a table next to them, one row per "
                   "trial (the same name, .csv)")
    s.add_argument("--plot", metavar="PNG", help="write the reach map (targets coloured by outcome)")
    s.add_argument("--load", metavar="JSON", help="summarise (and --plot) a results file of an earlier run instead of running")
    s.add_argument("--store", metavar="DIR",
                   help="save finished trials in DIR/trials.jsonl as they finish; rerun to resume "
                   "(default: next to --out, OUT.trials.jsonl; none without --out)")
    s.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_executor_args(s)
    s.set_defaults(func=cmd_reach)


def cmd_reach(args) -> int:
    from ..executors import TrialStore
    from ..reach import reach_png, reach_specs, run_reach, summarize

    outputs = Outputs()
    out = outputs.file("--out", args.out, ".json")
    table = None if out is None else outputs.file("--out", str(out.with_suffix(".csv")), ".csv")
    plot = outputs.file("--plot", args.plot, ".png")
    check_counts(args, positive=("trials",))
    check_executor_args(args)
    if args.load is not None:
        if args.store is not None:
            raise ConfigError("--store", args.store, "is for a run, not with --load")
        try:
            doc = json.loads(Path(args.load).read_text())
            recs = doc["records"]
        except (OSError, ValueError, KeyError) as exc:
            raise ConfigError("--load", args.load, f"is not a results file of postgrasp reach ({exc.__class__.__name__})") from None
        _print_reach(doc, summarize(recs))
        if plot is not None:
            outputs.add(plot, reach_png(doc, f"{doc['config']} on the {doc['plant']} plant, H = {doc['horizon']}"))
        outputs.commit()
        return 0
    if not (getattr(args, "config", None) or getattr(args, "preset", None)):
        raise ConfigError("--config", None, "is required (or --load a results file)")
    cfg = load_config_args(args)
    targets = _targets(args, cfg.n_axes)
    if cfg.plant.kind == "mujoco":
        require_extra("--plant", "mujoco", "mujoco")  # before the trial store is written
    specs = reach_specs(cfg, targets, args.trials, args.seed)
    store = _store(args, outputs, out, specs)
    t0 = time.perf_counter()
    try:
        recs = run_reach(cfg, targets, args.trials, args.seed, progress=Progress("reach", not args.quiet),
                         workers=args.workers, executor=args.executor, address=args.address, store=store)
    except KeyboardInterrupt:
        if store is not None:  # what is on disk (a Ctrl-C in the middle of a save may leave it ahead of store.done)
            store = TrialStore(store.path, specs)
        print(interrupted_message("reach", store) if store is not None else
              "postgrasp reach: interrupted; no trial was saved (--store DIR or --out FILE keeps them)",
              file=sys.stderr)
        return 130
    rows = summarize(recs)
    doc = {"config": cfg.name, "plant": cfg.plant.kind, "horizon": cfg.horizon, "threshold": cfg.task.threshold,
           "noise_sd": cfg.plant.noise_sd, "axes": list(cfg.effects.axes), "trials": args.trials, "seed": args.seed,
           "seconds": round(time.perf_counter() - t0, 1), "summary": rows, "records": recs,
           "provenance": provenance(args, cfg)}
    _print_reach(doc, rows)
    if out is not None:
        _write_reach(outputs, out, table, doc, cfg)
    if plot is not None:
        outputs.add(plot, reach_png(doc, f"{cfg.name} on the {cfg.plant.kind} plant, H = {cfg.horizon}"))
    outputs.commit()
    return 0


def _write_reach(outputs, out: Path, table: Path, doc: dict, cfg) -> None:
    """Stage ``--out``: the JSON document and its table, one row per trial (the same name, .csv)."""
    from ..io.results import csv_text, reach_rows
    from ..trials import config_digest

    outputs.add(out, json.dumps(doc, indent=1) + "\n")
    outputs.add(table, csv_text(reach_rows(doc, config_digest(cfg))))


def _targets(args, D: int) -> list:
    """The targets of ``--target`` (each checked) and ``--grid`` (every grid point but the origin)."""
    from ..problem import check_pose

    targets = [check_pose("--target", t, D) for t in (args.target or [])]
    if args.grid is not None:
        lo, hi, st = args.grid
        if not st > 0 or hi < lo:
            raise ConfigError("--grid", list(args.grid), "must be LO HI STEP with LO <= HI and STEP > 0")
        axis = np.arange(lo, hi + st / 2, st)
        mesh = np.meshgrid(*([axis] * D), indexing="ij")
        targets += [np.array(p) for p in np.stack([m.ravel() for m in mesh], axis=1) if np.linalg.norm(p) > 0]
    if not targets:
        raise ConfigError("--target", None, "give at least one --target or a --grid")
    return targets


def _store(args, outputs, out, specs):
    """The trial store of a run: ``--store DIR``, else next to ``--out`` (None without either).

    Checked as an output (one line, exit 2, nothing written) before it is opened.  A ``--store`` of
    other settings is refused the same way (``--fresh`` starts over); the default store of other
    settings holds the trials of the ``--out`` being replaced, and is replaced with it.
    """
    from ..executors import TrialStore

    if args.store is not None:
        flag, path = "--store", outputs.folder("--store", args.store) / "trials.jsonl"
    elif out is not None:
        flag, path = "--out", out.with_name(out.stem + ".trials.jsonl")
        outputs.file("--out", str(path))
    else:
        return None
    try:
        store = TrialStore(path, specs, fresh=args.fresh)
    except InputError as exc:
        if flag == "--store" or "different run" not in exc.reason:
            raise ConfigError(flag, exc.value, exc.reason.replace("fresh=True", "--fresh")) from None
        # the trials of the run whose --out this run replaces: replaced with it
        print(f"postgrasp reach: {path} holds the trials of another run (of the {out.name} being replaced): "
              "starting over", file=sys.stderr)
        store = TrialStore(path, specs, fresh=True)
    if store.restarted or (not args.quiet and store.done):
        print(reuse_message("reach", store), file=sys.stderr)
    return store


def _print_reach(doc: dict, rows: list[dict]) -> None:
    axes = doc.get("axes") or (["tilt", "rotation"] if len(rows[0]["target"]) == 2 else ["tilt"])
    print(f"# {doc['config']} on the {doc['plant']} plant: H = {doc['horizon']}, threshold {doc['threshold']:g}°, "
          f"noise {doc['noise_sd']:g}°, {doc['trials']} trials per target, seed {doc['seed']}")
    print("| target (" + ", ".join(axes) + ") | success | mean steps | mean final error | outcomes |")
    print("|---|---|---|---|---|")
    for r in rows:
        steps = "—" if r["mean_steps"] is None else f"{r['mean_steps']:.1f}"
        err = "—" if r["mean_final_error"] is None else f"{r['mean_final_error']:.2f}"
        oc = ", ".join(f"{k} {v}" for k, v in sorted(r["outcomes"].items()))
        print(f"| {[float(v) for v in r['target']]} | {100 * r['success_rate']:.0f} % | {steps} | {err} | {oc} |")
    recs = doc["records"]
    n_ok = sum(r["success"] for r in recs)
    extra = f"; {doc['seconds']} s" if "seconds" in doc else ""
    print(f"# {n_ok}/{len(recs)} trials converged ({100 * n_ok / max(1, len(recs)):.1f} %){extra}")
