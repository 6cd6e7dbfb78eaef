"""``postgrasp simulate``: one closed-loop episode on a simulated plant, printed step by step."""

from __future__ import annotations

import json
import sys

import numpy as np

from ..cliutil import (
    Outputs,
    load_config_args,
    plural,
    provenance,
    require_extra,
    search_help,
    unreachable_warning,
)
from ..errors import ConfigError

EXAMPLES = """examples:
  postgrasp simulate --preset paper-2d --target 15 -8
  postgrasp simulate --preset paper-tilt --target 20 --seed 3 --plot tilt20.png
  postgrasp config show paper-2d > my.toml   # edit, then:
  postgrasp simulate --config my.toml --target 10 5 --out episode.json
"""


def register(sub, parser_class, formatter_class) -> None:
    """Add ``simulate`` to the CLI."""
    s = sub.add_parser(
        "simulate",
        help="run one closed-loop episode on a simulated plant and print its steps",
        description="Run one episode from a config file or a preset on a simulated plant (the config's "
        "[plant] kind: the paper's stochastic table plant of eq. 3 by default, or the MuJoCo hand with "
        "--plant mujoco) and print each step.",
        epilog=EXAMPLES,
        formatter_class=formatter_class,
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
    s.add_argument("--online", nargs="?", const="optimistic", metavar="METHOD",
                   help="learn the effect table online: optimistic (default; the Gaussian model, "
                        "the joint model mixed with [online] structures, exploring towards the target), thompson (exploring by posterior samples), bayes "
                        "(its mean), median (per action) or off; default: the config's [online] method")
    s.add_argument("--save-model", metavar="TOML",
                   help="write the learned table (and its covariance) as a config, to start the next run warm")
    s.add_argument("--out", metavar="JSON", help="write the episode as JSON (with each step's cost terms and plan), and as a table "
                   "next to it, one row per step (the same name, .csv)")
    s.add_argument("--log", metavar="MCAP", help="write every step to an MCAP log as it goes (pip extra mcap)")
    s.add_argument("--ros2", metavar="DIR", help="also record the episode as a ROS 2 bag in this new or empty "
                   "folder (from its MCAP log, as log export --ros2 writes it; pip extras mcap and ros2)")
    from .liveopts import add_live_args

    add_live_args(s)
    s.set_defaults(func=cmd_simulate)


def cmd_simulate(args) -> int:
    from ..adapt import make_learner
    from ..episode import run_episode
    from ..metrics import episode_metrics
    from ..planner import Planner
    from ..plants import make_plant
    from ..plots import figure_png
    from ..problem import check_pose

    outputs = Outputs()
    plot = outputs.file("--plot", args.plot, ".png")
    outp = outputs.file("--out", args.out, ".json")
    table = None if outp is None else outputs.file("--out", str(outp.with_suffix(".csv")), ".csv")
    logp = outputs.file("--log", args.log, ".mcap")
    if logp is not None:
        require_extra("--log", args.log, "mcap")  # before the episode runs and prints
    bag = outputs.folder("--ros2", args.ros2, empty=True)
    if bag is not None:
        from ..io.ros2 import check_rosbags

        require_extra("--ros2", args.ros2, "mcap")  # the bag is made from the episode's MCAP log
        check_rosbags("--ros2", args.ros2)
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
    from .liveopts import start_live, stop_live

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
    scratch = None  # --ros2 without --log: the log the bag is made from, in a temporary folder
    if bag is not None and logp is None:
        import tempfile
        from pathlib import Path

        scratch = tempfile.TemporaryDirectory(prefix="postgrasp-ros2-")
        logp = Path(scratch.name) / "episode.mcap"
    if logp is not None or live is not None:
        from ..io.mcap import EpisodeLogger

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
        # A plant that fails (the MuJoCo hand losing its grasp) ends the episode: an outcome, written like any other.
        ep = run_episode(planner, plant, target, seed=args.seed, on_step=step, online=learner or "off",
                         stop_on_plant_error=True)
    except BaseException as exc:
        if logger is not None:
            logger.finish("error", f"{exc.__class__.__name__}: {exc}")
        stop_live(live)
        raise
    if logger is not None:
        logger.finish_episode(ep)
    stop_live(live)
    m = episode_metrics(ep)
    ending = "success" if m.success else f"FAILED ({ep.reason.replace('_', ' ')}{': ' + ep.message if ep.message else ''})"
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
            "stop": {"reason": ep.reason, "message": ep.message},
            "poses": ep.poses.tolist(),
            "motors": ep.motors.tolist(),
            "actions": ep.actions.tolist(),
            "action_names": [names[a] for a in ep.actions],
            "costs": ep.costs.tolist(),
            "plans": plans,
            "provenance": provenance(args, cfg),
        }
        outputs.add(outp, json.dumps(doc, indent=2) + "\n")
        from ..io.results import csv_text, episode_rows

        outputs.add(table, csv_text(episode_rows(ep, cfg, args.seed, plans)))  # one row per step (docs/results.md)
    if plot is not None:
        outputs.add(plot, figure_png(ep, cfg, f"{cfg.name}, target {list(map(float, target))}"))
    if modelp is not None:
        from ..io.config import dump_config

        learned = learner.learned_config(cfg).replace(name=f"{cfg.name}-learned")
        outputs.add(modelp, f"# Effect table learned online ({learner.name}) by: postgrasp {' '.join(sys.argv[1:])}\n"
                    + dump_config(learned))
    outputs.commit()
    if bag is not None:
        from ..io.mcap import read_log
        from ..io.ros2 import export_ros2

        print("# wrote ROS 2 bag " + export_ros2(read_log(logp), bag).text())
        if scratch is not None:
            scratch.cleanup()
    return 0 if m.success else 1
