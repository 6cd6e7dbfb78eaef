"""The ``postgrasp`` command: a thin layer over the library.

Every command parses its arguments, checks every output path (:class:`~postgrasp.cliutil.Outputs`),
calls the library, prints, and returns an exit code (:data:`EXIT_CODES`).  Any
:class:`~postgrasp.errors.PostgraspError`, any bad argument and any missing extra becomes one line on
stderr and exit code 2; output files are written only once everything they hold has been computed, all
of one command's at once.  The deliberate exceptions are written as they go: an MCAP log (``--log``),
so that a crash or a kill leaves a log readable up to the last completed step, and the trial store
(``DIR/trials.jsonl``), so that an interrupted study resumes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from typing import Sequence

import numpy as np

from .cliutil import (
    Outputs,
    Progress,
    add_executor_args,
    check_executor_args,
    extra_message,
    interrupted_message,
    load_config_args,
    missing_extra,
    plural,
    provenance,
    reuse_message,
    search_help,
    unreachable_warning,
)
from .errors import ConfigError, InputError, PostgraspError

#: The exit codes of every command (``postgrasp --help`` and the README show this table).
EXIT_CODES = """exit codes (every command):
  0    done: the command ran and, where it has one, reached its goal
  1    ran, but did not reach the goal: simulate or run stopped without reaching the
       threshold (step limit, plant failure); reproduce: a trial missed the threshold
  2    bad input, nothing run or written: a bad argument, config value or output path,
       a missing file, or a missing extra (the line names the pip install)
  3    run: a safety stop (watchdog, servo error, deadline); hand check: a problem found
  130  interrupted (Ctrl-C); 143 terminated (SIGTERM)
"""

EXAMPLES = {
    "reproduce": """examples:
  postgrasp reproduce                      # one run of the paper's protocol, to results/
  postgrasp reproduce --repeats 20 --seed 7 --out runs/r20
  postgrasp reproduce --repeats 20 --workers 2           # local process pool
  postgrasp reproduce --repeats 20 --executor ray --workers 2
  postgrasp reproduce --plant mujoco --calibrate --workers 2 --out runs/mujoco   # on the MuJoCo hand
  postgrasp reproduce --plant mujoco --config runs/mujoco/calibrated.toml --trials 5

Finished trials are saved in DIR/trials.jsonl as they finish; after Ctrl-C,
rerunning the same command resumes (--fresh starts over).
""",
    "simulate": """examples:
  postgrasp simulate --preset paper-2d --target 15 -8
  postgrasp simulate --preset paper-tilt --target 20 --seed 3 --plot tilt20.png
  postgrasp config show paper-2d > my.toml   # edit, then:
  postgrasp simulate --config my.toml --target 10 5 --out episode.json
""",
    "config": """examples:
  postgrasp config show paper-2d > my.toml
  postgrasp config check my.toml
""",
}


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit code 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


class _Formatter(argparse.RawDescriptionHelpFormatter):
    pass


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="postgrasp",
        description="Post-grasp pose adjustment for tendon-driven underactuated hands: "
        "finite-action-set receding-horizon planning of motor references.",
        epilog="examples:\n  postgrasp reproduce\n  postgrasp simulate --preset paper-2d --target 15 -8\n"
        "  postgrasp config show paper-2d\n\n" + EXIT_CODES + "\nRun 'postgrasp COMMAND --help' for a command's options.",
        formatter_class=_Formatter,
    )
    from . import __version__

    p.add_argument("--version", action="version", version=f"postgrasp {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    r = sub.add_parser(
        "reproduce",
        help="run the paper's protocol; write Tables 2 and 3, the horizon comparison and Figs. 1-2",
        description="Run the paper's protocol R times (6 tilt targets and 5 2-D targets, 20 trials each, "
        "H = 3, and the 2-D task with H = 1), print the tables next to the paper's values and "
        "write results.json, table2.md, table3.md, horizon.md, fig1.png and fig2.png to DIR.",
        epilog=EXAMPLES["reproduce"],
        formatter_class=_Formatter,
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

    s = sub.add_parser(
        "simulate",
        help="run one closed-loop episode on a simulated plant and print its steps",
        description="Run one episode from a config file or a preset on a simulated plant (the config's "
        "[plant] kind: the paper's stochastic table plant of eq. 3 by default, or the MuJoCo hand with "
        "--plant mujoco) and print each step.",
        epilog=EXAMPLES["simulate"],
        formatter_class=_Formatter,
    )
    src = s.add_mutually_exclusive_group(required=True)
    src.add_argument("--config", metavar="FILE", help="a TOML config (see 'postgrasp config show')")
    src.add_argument("--preset", metavar="NAME", help="paper-2d (or 2d) or paper-tilt (or tilt)")
    s.add_argument("--target", type=float, nargs="+", metavar="DEG",
                   help="target pose, one value per axis (default: the config's task.target)")
    s.add_argument("--seed", type=int, default=0, metavar="S", help="plant seed (default 0)")
    s.add_argument("--horizon", type=int, metavar="H", help="override the config's horizon (default: the config's)")
    s.add_argument("--search", metavar="METHOD", help=search_help(None))
    s.add_argument("--plant", metavar="KIND", help="override the config's plant kind: table or mujoco (default: the config's)")
    s.add_argument("--plot", metavar="PNG", help="write the episode figure")
    s.add_argument("--online", nargs="?", const="thompson", metavar="METHOD",
                   help="learn the effect table online: thompson (default; the joint model, exploring), bayes "
                        "(its mean), median (per action) or off; default: the config's [online] method")
    s.add_argument("--save-model", metavar="TOML",
                   help="write the learned table (and its covariance) as a config, to start the next run warm")
    s.add_argument("--out", metavar="JSON", help="write the episode as JSON (with each step's cost terms and plan)")
    s.add_argument("--log", metavar="MCAP", help="write every step to an MCAP log as it goes (pip extra mcap)")
    from .commands.liveopts import add_live_args

    add_live_args(s)

    c = sub.add_parser(
        "config",
        help="show a preset as an editable TOML config, or check a config file",
        description="Print a preset as a TOML config to copy and edit, or validate a config file.",
        epilog=EXAMPLES["config"],
        formatter_class=_Formatter,
    )
    csub = c.add_subparsers(dest="action", metavar="ACTION", parser_class=_Parser)
    cs = csub.add_parser("show", help="print a preset as TOML", epilog=EXAMPLES["config"], formatter_class=_Formatter)
    cs.add_argument("name", help="paper-2d (or 2d) or paper-tilt (or tilt)")
    cs.add_argument("--out", metavar="TOML", help="write the config to this file instead of stdout")
    cc = csub.add_parser("check", help="validate a config file", epilog=EXAMPLES["config"], formatter_class=_Formatter)
    cc.add_argument("file", help="the planner config (TOML) to validate; a hand config: postgrasp hand check")

    # Commands of optional back-ends live in postgrasp.commands.<name>, each with
    # ``register(sub, parser_class, formatter_class)`` adding subparsers that set ``func``.
    import importlib

    for mod in COMMAND_MODULES:
        try:
            module = importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name == mod:
                continue
            raise
        module.register(sub, _Parser, _Formatter)
    _add_exit_codes(sub)
    return p


def _add_exit_codes(sub) -> None:
    """Every command's --help ends with the exit-code table."""
    for parser in set(sub.choices.values()):
        parser.epilog = (parser.epilog or "").rstrip("\n") + "\n\n" + EXIT_CODES
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                _add_exit_codes(action)


#: Modules that add subcommands (see ``build_parser``); they import their back-ends lazily.
COMMAND_MODULES = (
    "postgrasp.commands.study",
    "postgrasp.commands.model",
    "postgrasp.commands.calibrate",
    "postgrasp.commands.render",
    "postgrasp.commands.reach",
    "postgrasp.commands.hardware",
    "postgrasp.commands.vision",
    "postgrasp.commands.twin",
)


# ----------------------------------------------------------------------------- commands


def cmd_reproduce(args) -> int:
    from .experiments import aggregate, paper_protocol, run_trial, run_trials
    from .io.results import horizon_markdown, table2_markdown, table3_markdown, to_json
    from .plots import figure_png

    if args.repeats < 1:
        raise ConfigError("--repeats", args.repeats, "must be >= 1")
    if args.trials < 1:
        raise ConfigError("--trials", args.trials, "must be >= 1")
    if args.seed < 0:
        raise ConfigError("--seed", args.seed, "must be >= 0")
    from .search import SEARCH_METHODS

    if args.search not in SEARCH_METHODS:
        raise ConfigError("--search", args.search, f"must be one of {', '.join(SEARCH_METHODS)}")
    _check_reproduce_plant(args)
    outputs = Outputs()
    out = outputs.folder("--out", args.out)
    check_executor_args(args)
    physics = args.plant != "table"
    cfg2d = _reproduce_config(args) if (physics and args.config) else None
    from .executors import TrialStore

    t0 = time.perf_counter()
    calibration = None
    if physics and args.calibrate:
        cfg2d, calibration = _reproduce_calibration(args, outputs, out)
    from .experiments import protocol_configs

    configs = protocol_configs(cfg2d)
    specs = paper_protocol(args.repeats, args.seed, args.trials, args.search, configs)
    # On a physics plant the table plant runs the same protocol next to it (it takes a second).
    table_specs = paper_protocol(args.repeats, args.seed, args.trials, args.search) if physics else []
    everything = specs + table_specs
    store = TrialStore(out / "trials.jsonl", everything, fresh=args.fresh)
    if not args.quiet and store.done:
        print(reuse_message("reproduce", store), file=sys.stderr)
    reused = len(store.done)
    try:
        results = run_trials(
            everything,
            progress=Progress("reproduce", not args.quiet),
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
    from .plants import PLANT_KINDS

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
    from .experiments import tilt_config
    from .io.config import load_config
    from .plants import check_plant_options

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
    from . import __version__
    from .calibration import calibrate_config
    from .calibration_config import config_text

    base = load_config_args(args, kind=args.plant)  # the paper's 2-D preset on the plant, as calibrate builds it
    res, cfg = calibrate_config(base, starts=args.starts, walk=4, seed=args.seed,
                                progress=Progress("reproduce: calibrate", not args.quiet, unit="start"))
    line = f"postgrasp calibrate --plant {args.plant} --starts {args.starts} --walk 4 --seed {args.seed}"
    outputs.add(out / "calibrated.toml", config_text(res, cfg, f"{line} (postgrasp {__version__}, in: "
                                                                 f"{provenance(args)['command']})"))
    from .presets import PAPER_MU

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


def cmd_simulate(args) -> int:
    from .adapt import make_learner
    from .episode import run_episode
    from .metrics import episode_metrics
    from .planner import Planner
    from .plants import make_plant
    from .plots import figure_png
    from .problem import check_pose

    outputs = Outputs()
    plot = outputs.file("--plot", args.plot, ".png")
    outp = outputs.file("--out", args.out, ".json")
    logp = outputs.file("--log", args.log, ".mcap")
    cfg = load_config_args(args)
    modelp = outputs.file("--save-model", args.save_model, ".toml")
    learner = make_learner(cfg, args.online)
    if modelp is not None and learner is None:
        raise ConfigError("--save-model", args.save_model, "needs online learning (--online or [online] method)")
    if args.target is None:
        if cfg.task.target is None:
            raise ConfigError("--target", None, "is required (the config has no task.target)")
        target = cfg.task.target
    else:
        target = check_pose("--target", args.target, cfg.n_axes)
    if args.seed < 0:
        raise ConfigError("--seed", args.seed, "must be >= 0")
    planner = Planner(cfg)
    plant = make_plant(cfg, seed=args.seed)
    names = cfg.actions.names
    axes = cfg.effects.axes
    from .commands.liveopts import start_live, stop_live

    live = start_live(args, axes, f"postgrasp simulate {cfg.name}")  # before any output: a bad --live starts nothing
    # The plant defines the start (a physics plant settles its grasp): reset(seed) here and again in
    # run_episode gives the same start, by the seeding contract.
    s0 = np.asarray(plant.reset(seed=args.seed).pose, dtype=float)
    warning = unreachable_warning(cfg, s0, target)
    if warning:
        print(f"postgrasp simulate: warning: {warning}", file=sys.stderr)
    print(f"# {cfg.name}: H = {planner.horizon}, search = {planner.search.name}, target = {list(map(float, target))}")
    print("  k  " + "  ".join(f"{a:>9}" for a in axes) + "   error  action        cost  motors      plan")

    def show(k, plan, obs):
        pose = obs.pose
        err = float(np.linalg.norm(target - pose))
        print(f"{k + 1:3d}  " + "  ".join(f"{v:9.3f}" for v in pose) + f"  {err:6.3f}  {names[plan.first]:>6}"
              f"  {plan.cost:10.3f}  " + " ".join(f"{m:g}" for m in obs.motors)
              + "  " + " ".join(names[a] for a in plan.actions))

    print(f"{0:3d}  " + "  ".join(f"{v:9.3f}" for v in s0) + f"  {float(np.linalg.norm(target - s0)):6.3f}")
    logger = None
    if logp is not None or live is not None:
        from .io.mcap import EpisodeLogger

        logger = EpisodeLogger(logp, cfg, target, source="simulate", seed=args.seed, horizon=planner.horizon,
                               command=provenance(args)["command"], live=live)
    plans = []

    def step(k, plan, obs):
        plans.append({"sequence": [names[a] for a in plan.actions], "cost": float(plan.cost),
                      "terms": {t: float(v) for t, v in plan.terms.items()}})
        show(k, plan, obs)
        if logger is not None:
            logger.on_step(k, plan, obs)
            if learner is not None:
                logger.model(k, learner.state())

    try:
        ep = run_episode(planner, plant, target, seed=args.seed, on_step=step, online=learner or "off")
    except BaseException as exc:
        if logger is not None:
            logger.finish("error", f"{exc.__class__.__name__}: {exc}")
        stop_live(live)
        raise
    if logger is not None:
        logger.finish_episode(ep)
    stop_live(live)
    m = episode_metrics(ep)
    ending = "success" if m.success else f"FAILED ({ep.reason.replace('_', ' ')})"
    print(f"# {ending}: {plural(m.steps, 'step')}, final error {m.final_error:.3f}°, "
          f"average error {m.average_error:.3f}°, action energy {m.action_energy:g}, "
          f"{plural(m.switches, 'switch', 'switches')}")
    if outp is not None:
        doc = {
            "config": cfg.name,
            "horizon": planner.horizon,
            "seed": args.seed,
            "target": list(map(float, target)),
            "metrics": m.as_dict(),
            "poses": ep.poses.tolist(),
            "motors": ep.motors.tolist(),
            "actions": ep.actions.tolist(),
            "action_names": [names[a] for a in ep.actions],
            "costs": ep.costs.tolist(),
            "plans": plans,
            "provenance": provenance(args, cfg),
        }
        outputs.add(outp, json.dumps(doc, indent=2) + "\n")
    if plot is not None:
        outputs.add(plot, figure_png(ep, cfg, f"{cfg.name}, target {list(map(float, target))}"))
    if modelp is not None:
        from .io.config import dump_config

        learned = learner.learned_config(cfg).replace(name=f"{cfg.name}-learned")
        outputs.add(modelp, f"# Effect table learned online ({learner.name}) by: postgrasp {' '.join(sys.argv[1:])}\n"
                    + dump_config(learned))
    outputs.commit()
    return 0 if m.success else 1


def cmd_config(args) -> int:
    from .io.config import dump_config, load_config, read_text
    from .presets import preset

    if args.action == "show":
        outputs = Outputs()
        out = outputs.file("--out", args.out, ".toml")
        text = dump_config(preset(args.name))
        if out is None:
            sys.stdout.write(text)
            return 0
        outputs.add(out, text)
        outputs.commit()
        print(f"wrote {out}")
        return 0
    if args.action == "check":
        from .plants import check_plant_options

        _not_a_hand_config(args.file, read_text(args.file))
        cfg = load_config(args.file)
        check_plant_options(cfg)
        print(f"{args.file}: ok ({plural(cfg.actions.n_actions, 'action')}, {plural(cfg.actions.n_motors, 'motor')}, "
              f"{plural(cfg.n_axes, 'pose axis', 'pose axes')}, H = {cfg.horizon})")
        return 0
    raise ConfigError("config", args.action, "needs an action: show or check")


#: Sections only a hand config has (``postgrasp hand check`` validates those).
HAND_SECTIONS = ("hand", "pose_source", "safety", "runtime")


def _not_a_hand_config(path: str, text: str) -> None:
    """A hand config given to ``config check`` is pointed to ``hand check``."""
    import tomllib

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return  # load_config reports it
    found = [k for k in HAND_SECTIONS if k in data]
    if found:
        raise ConfigError("config", path, f"is a hand config (it has [{found[0]}]): check it with "
                          f"postgrasp hand check --config {path}")


COMMANDS = {"reproduce": cmd_reproduce, "simulate": cmd_simulate, "config": cmd_config}


#: Library call parameters that commands pass on from a flag: an InputError naming one is
#: reported with the flag (library errors never name flags).
FLAGS = {"store": "--out", "executor": "--executor", "workers": "--workers", "log": "--log", "csv": "--csv"}
#: Phrases of library messages that refer to a call parameter, and the flag to say instead.
PHRASES = {"another folder, or fresh=True": "another --out, or --fresh", "the target argument": "--target",
           "another log, or fresh=True": "another --log, or --fresh"}


def as_flags(exc: PostgraspError) -> str:
    """The one-line message of ``exc``, with call parameters named by their flags."""
    text = str(exc)
    if isinstance(exc, InputError) and exc.field in FLAGS:
        text = str(ConfigError(FLAGS[exc.field], exc.value, exc.reason))
    for phrase, flag in PHRASES.items():
        text = text.replace(phrase, flag)
    return text


#: The attribute that holds each command's action (``config check``, ``log plot``, ...).
ACTIONS = ("action", "model_action", "log_action", "hand_action", "camera_action", "study")


def command_name(args) -> str:
    """``postgrasp config check``: the command and its action, as the error lines name them."""
    words = [args.command] + [str(getattr(args, a)) for a in ACTIONS if getattr(args, a, None)]
    return "postgrasp " + " ".join(words)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    args.argv = argv
    func = COMMANDS.get(args.command) or getattr(args, "func", None)
    try:
        return func(args)
    except PostgraspError as exc:
        print(f"{command_name(args)}: error: {as_flags(exc)}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        extra = missing_extra(exc)
        if extra is None:
            raise
        print(f"{command_name(args)}: error: {extra_message(extra)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{command_name(args)}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
