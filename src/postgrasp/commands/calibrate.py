"""``postgrasp calibrate``: identify the action-effect table from any plant and write a config."""

from __future__ import annotations

import json

from ..cliutil import Outputs, Progress, add_source_args, check_counts, command_line, load_config_args, provenance
from ..errors import ConfigError

EXAMPLES = """examples:
  postgrasp calibrate --plant mujoco --starts 20 --out table.toml
  postgrasp calibrate --config examples/mujoco-2d.toml --starts 20 --out examples/mujoco-2d-calibrated.toml
  postgrasp calibrate --plant table --preset paper-2d --starts 50 --out table-plant.toml
"""


def register(sub, parser_class, formatter_class) -> None:
    """Add ``calibrate`` to the CLI."""
    c = sub.add_parser(
        "calibrate",
        help="identify the action-effect table from a plant and write a config",
        description="Probe each action from N start states of the plant (random walks from the reset grasp), "
        "fit the effect table with the per-action median, print it with its spread and grasp-kept counts, "
        "and write the config with the identified table.",
        epilog=EXAMPLES,
        formatter_class=formatter_class,
    )
    add_source_args(c)
    c.add_argument("--plant", metavar="KIND", help="plant kind (table, mujoco); overrides the config's")
    c.add_argument("--starts", type=int, default=20, metavar="N", help="start states (default 20)")
    c.add_argument("--walk", type=int, default=4, metavar="W", help="random-walk length to each start (default 4)")
    c.add_argument("--spread", type=float, metavar="R",
                   help="walk towards a random goal within ±R degrees of the grasp on each moving motor (at most W "
                   "steps) instead of at random: start states over the workspace (for --margin-bandwidth)")
    c.add_argument("--seed", type=int, default=0, metavar="S", help="seed (default 0)")
    c.add_argument("--out", metavar="TOML", help="write the calibrated config")
    c.add_argument("--grasp-floor", type=float, metavar="G",
                   help="also write [grasp] closure floors from the identified grasp-margin effects so that "
                   "P_stab keeps the predicted margin above G (plants that report a margin)")
    c.add_argument("--floor-relative", type=float, default=0.2, metavar="R",
                   help="floor only the motors whose margin sensitivity is at least R times the largest (default 0.2)")
    c.add_argument("--margin-min", type=float, nargs="+", metavar="G",
                   help="also write a predictive grasp margin ([grasp] margin_effect = the identified per-action "
                   "margin changes) so that P_stab keeps the predicted margin above G (plants that report a margin); "
                   "one G for every margin quantity or one per quantity (e.g. per finger with normal_force)")
    c.add_argument("--margin-key", default="margin", metavar="KEY",
                   help="the observation entry holding the margin(s), e.g. normal_force for per-finger forces "
                   "(default margin)")
    c.add_argument("--margin-scale", type=float, default=0.25, metavar="S",
                   help="margin shortfall that costs as much as one step below a closure floor (default 0.25)")
    c.add_argument("--margin-bandwidth", type=float, metavar="B",
                   help="with --margin-min: a state-dependent margin model, every start state an anchor with the "
                   "changes observed there, averaged by a Gaussian kernel of width B degrees of motor reference "
                   "at each decision ([grasp] margin_anchors)")
    c.add_argument("--jacobian", type=float, nargs="?", const=1.0, metavar="RIDGE",
                   help="write a state-dependent table: each action's effect linear in the motor references, "
                   "fitted to the probes of the start states ([effects] jacobian; ridge RIDGE, default 1); "
                   "use with --walk/--spread so that the starts span the workspace")
    add_online_prior_arg(c)
    c.add_argument("--json", metavar="JSON", help="write the calibration statistics, and a table next to them, one row per "
                   "action (the same name, .csv)")
    c.add_argument("--quiet", action="store_true", help="no progress on stderr")
    c.set_defaults(func=cmd_calibrate)


def add_online_prior_arg(parser) -> None:
    """``--online-prior`` of ``calibrate`` and ``hand calibrate``."""
    parser.add_argument("--online-prior", action="store_true",
                        help="also write the online learners' prior from the calibration ([online] prior_cov: each "
                        "action's spread across the start states and its median's variance), so that learning from "
                        "this table trusts it as far as the calibration measured")


def with_online_prior(args, res, new):
    """``new`` with ``[online] prior_cov`` from the calibration ``res`` when ``--online-prior`` is given (and a
    line saying so); otherwise ``new``."""
    if not args.online_prior:
        return new
    from dataclasses import replace

    import numpy as np

    new = new.replace(online=replace(new.online, prior_cov=res.online_prior(new)))
    sd = np.sqrt(np.diag(new.online.prior_cov))
    print("# [online] prior_cov from the spread of each action's effect and of its median (sd "
          + ", ".join(f"{n} {v:.3f}" for n, v in zip(new.actions.names, sd)) + ")")
    return new


def cmd_calibrate(args) -> int:
    import numpy as np

    from ..calibration import calibrate_config
    from ..calibration_config import config_text

    outputs = Outputs()
    out = outputs.file("--out", args.out, ".toml")
    js = outputs.file("--json", args.json, ".json")
    table = None if js is None else outputs.file("--json", str(js.with_suffix(".csv")), ".csv")
    check_counts(args, positive=("starts",), nonneg=("walk", "seed"))
    if args.margin_scale <= 0:
        raise ConfigError("--margin-scale", args.margin_scale, "must be > 0")
    if args.jacobian is not None and not (args.jacobian >= 0 and np.isfinite(args.jacobian)):
        raise ConfigError("--jacobian", args.jacobian, "the ridge must be a number >= 0")
    if args.spread is not None and not (args.spread > 0 and np.isfinite(args.spread)):
        raise ConfigError("--spread", args.spread, "must be a number > 0 (degrees)")
    if args.margin_bandwidth is not None:
        if args.margin_min is None:
            raise ConfigError("--margin-bandwidth", args.margin_bandwidth, "needs --margin-min")
        if not (args.margin_bandwidth > 0 and np.isfinite(args.margin_bandwidth)):
            raise ConfigError("--margin-bandwidth", args.margin_bandwidth, "must be a number > 0 (degrees)")
    cfg = load_config_args(args)
    progress = Progress("calibrate", not args.quiet, unit="start")
    progress(0, args.starts)  # the bar from the start: the first start's time counts towards the ETA
    try:
        res, new = calibrate_config(cfg, starts=args.starts, walk=args.walk, seed=args.seed, spread=args.spread,
                                    progress=progress,
                                    margin_key=args.margin_key, margin_min=args.margin_min)
    except ConfigError as exc:
        if exc.field != "margin_min":
            raise
        raise ConfigError("--margin-min", args.margin_min, exc.reason) from None
    if args.jacobian is not None:
        from ..calibration_config import motor_linear_table

        try:
            new = new.replace(effects=motor_linear_table(res, cfg, args.jacobian), name=f"{new.name}-jacobian")
        except ConfigError as exc:
            raise ConfigError("--jacobian", args.jacobian, exc.reason) from None
    if args.grasp_floor is not None:
        try:
            floor = res.grasp_floor(cfg, args.grasp_floor, relative=args.floor_relative)
        except ConfigError as exc:
            raise ConfigError("--grasp-floor", args.grasp_floor, exc.reason) from None
        new = new.replace(grasp=floor, name=f"{new.name}-floor")
        sens = res.margin_sensitivity(cfg)
        print(f"# margin at the grasp {res.margin_start[0]:.3f}; per-motor margin change per step "
              + ", ".join(f"{n} {v:+.3f}" for n, v in zip(cfg.actions.motors, sens))
              + "; floors " + ", ".join(f"{cfg.actions.motors[j]} {f:.1f}°" for j, f in zip(floor.support, floor.floor)))
    if args.margin_min is not None:
        try:
            grasp = res.margin_model(new, args.margin_min[0] if len(args.margin_min) == 1 else args.margin_min,
                                     args.margin_scale, key=args.margin_key,
                                     bandwidth=args.margin_bandwidth)
        except ConfigError as exc:
            raise ConfigError("--margin-min", args.margin_min, exc.reason) from None
        new = new.replace(grasp=grasp, name=f"{new.name}-margin")
        print(f"# {args.margin_key} at the grasp (first entry) {res.margin_start[0]:.3f}; predictive P_stab keeps "
              f"the predicted {args.margin_key} above {' '.join(f'{g:g}' for g in args.margin_min)} "
              f"(scale {args.margin_scale:g})")
    new = with_online_prior(args, res, new)
    walks = f"walks of {args.walk}" + ("" if args.spread is None else f" towards goals within ±{args.spread:g}°")
    print(f"# {cfg.plant.kind} plant, {args.starts} start states ({walks}), seed {args.seed}: "
          f"{int(res.probes.sum())} probes in {res.seconds:.1f} s")
    print(res.markdown(cfg.effects.mu, reference_name="config"))
    lost = int(res.probes.sum() - res.kept.sum())
    print(f"# grasp kept in {int(res.kept.sum())}/{int(res.probes.sum())} probes ({lost} lost); "
          f"settle timeouts {int(res.timeouts.sum())}")
    warn = res.warning(np.any(cfg.actions.increments != 0, axis=1))
    if warn is not None:
        print(f"# {warn}")
    if out is not None:
        from .. import __version__

        outputs.add(out, config_text(res, new, f"postgrasp {__version__} on the {cfg.plant.kind} plant: "
                                                f"{command_line(args)}"))
    if js is not None:
        from ..io.results import calibration_rows, csv_text

        doc = res.as_dict()
        outputs.add(js, json.dumps({**doc, "provenance": provenance(args, cfg)}, indent=2) + "\n")
        outputs.add(table, csv_text(calibration_rows(doc)))  # one row per action (docs/results.md)
    for path in outputs.commit():
        print(f"wrote {path}")
    return 0

