"""``postgrasp model export|check``: the MuJoCo hand's MJCF, and a check of its grasp.

MuJoCo is imported only inside the command functions.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..cliutil import Outputs, Progress, add_source_args, load_config_args, plural
from ..errors import ConfigError, PlantError

EXAMPLES = """examples:
  postgrasp model export hand.xml                       # default hand, settled grasp as keyframe
  postgrasp model export hand.xml --config examples/mujoco-2d.toml
  python -m mujoco.viewer --mjcf=hand.xml               # then load keyframe 'grasp'
  postgrasp model check                                 # drift at constant references, payload held
"""


def register(sub, parser_class, formatter_class) -> None:
    """Add ``model`` (``export``, ``check``) to the CLI."""
    m = sub.add_parser(
        "model",
        help="the MuJoCo hand model: export its MJCF, or check its grasp",
        description="Write the MuJoCo hand (from a config's [plant.options], or the defaults) as MJCF, or "
        "measure its grasp: forces, drift at constant references, payload margin.",
        epilog=EXAMPLES,
        formatter_class=formatter_class,
    )
    msub = m.add_subparsers(dest="model_action", metavar="ACTION", parser_class=parser_class)
    me = msub.add_parser("export", help="write the MJCF file", epilog=EXAMPLES, formatter_class=formatter_class)
    me.add_argument("file", help="the MJCF file to write (.xml)")
    add_source_args(me)
    me.add_argument("--no-keyframe", action="store_true", help="do not settle the grasp to store it as keyframe 'grasp'")
    me.set_defaults(func=cmd_model_export)
    mc = msub.add_parser("check", help="measure the grasp: forces, drift at constant references, payload margin",
                         epilog=EXAMPLES, formatter_class=formatter_class)
    add_source_args(mc)
    mc.add_argument("--seconds", type=float, default=2.0, metavar="S", help="hold time for the drift (default 2)")
    mc.add_argument("--payload", type=float, default=1.25, metavar="X", help="payload factor for the hold test (default 1.25)")
    mc.add_argument("--quiet", action="store_true", help="no progress on stderr")
    mc.set_defaults(func=cmd_model_check)
    m.set_defaults(func=cmd_model_export)


def _hand_params(cfg):
    from ..plants.mujoco.model import HandParams

    if cfg.plant.kind != "mujoco":
        return HandParams()
    return HandParams.from_options(cfg.plant.options)


# ----------------------------------------------------------------------------- model export


def cmd_model_export(args) -> int:
    if getattr(args, "model_action", None) != "export":
        raise ConfigError("model", getattr(args, "model_action", None), "needs an action: export or check")
    outputs = Outputs()
    out = outputs.file("file", args.file, ".xml")
    cfg = load_config_args(args, kind="mujoco")
    params = _hand_params(cfg)
    from ..plants.mujoco.model import build_mjcf

    refs = cfg.motors.initial
    if args.no_keyframe:
        xml = build_mjcf(params, refs)
    else:
        from ..plants.mujoco.plant import MujocoPlant

        plant = MujocoPlant.from_config(cfg, seed=0)
        plant.reset()
        xml = build_mjcf(params, refs, key_qpos=plant.grasp_qpos())
    import mujoco  # check that it loads

    mujoco.MjModel.from_xml_string(xml)
    outputs.add(out, xml)
    outputs.commit()
    print(f"wrote {out} ({len(xml.splitlines())} lines); view: python -m mujoco.viewer --mjcf={out}")
    return 0


#: Action sequences (indices into the paper's action set) to states away from the reference grasp.
CHECK_STATES = ((), (1, 1, 7), (2, 2, 2), (5, 5, 5), (9, 9), (4, 4, 4, 4))
#: Payload factors tried for the largest payload held.
PAYLOADS = (1.25, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0)


def cmd_model_check(args) -> int:
    from ..plants.mujoco import plant as mj

    if getattr(args, "model_action", None) != "check":
        raise ConfigError("model", getattr(args, "model_action", None), "needs an action: export or check")
    if not 0 < args.seconds <= 60:
        raise ConfigError("--seconds", args.seconds, "must be in (0, 60]")
    if not args.payload > 0:
        raise ConfigError("--payload", args.payload, "must be > 0")
    cfg = load_config_args(args, kind="mujoco")
    plant = mj.MujocoPlant.from_config(cfg.replace(plant=replace(cfg.plant, noise_sd=0.0)), seed=0)
    obs = plant.reset()
    i = obs.info
    names = cfg.actions.names
    print(f"# grasp at references {obs.motors.tolist()}: finger normal forces {np.round(i['normal_force'], 3).tolist()} N, "
          f"tensions {np.round(i['tension'], 2).tolist()} N, margin {i['margin']:.2f}, palm contact {i['palm_contact']}")
    print(f"| state (actions from the grasp) | pose (tilt, rotation, twist) | drift in {args.seconds:g} s | "
          f"drift in {args.seconds:g} s at {args.payload:g}x payload | sag at {args.payload:g}x | largest payload held |")
    print("|---|---|---|---|---|---|")
    worst = 0.0
    diverged: list[str] = []
    progress = Progress("model check", not getattr(args, "quiet", False), unit="state")
    progress(0, len(CHECK_STATES))
    for n, seq in enumerate(CHECK_STATES, 1):
        obs = plant.reset()
        for a in seq:
            obs = plant.apply(a)
        start = plant.save_state()
        a0 = obs.info["angles"]
        drift = float(np.max(np.abs(plant.hold(args.seconds).info["angles"] - a0)))
        plant.restore_state(start)
        plant.set_payload(args.payload)
        sagged = plant.hold(1.0).info["angles"]
        pdrift = float(np.max(np.abs(plant.hold(args.seconds).info["angles"] - sagged)))
        held = 1.0
        for x in PAYLOADS:
            plant.restore_state(start)
            plant.set_payload(x)
            warned = len(mj.WARNINGS)
            try:
                plant.hold(0.5)
                o = plant.apply(0)
                if o.info["palm_contact"]:
                    break
            except PlantError:
                break
            finally:
                if len(mj.WARNINGS) > warned:
                    diverged.append(f"{x:g}x")
            held = x
        plant.set_payload(1.0)
        worst = max(worst, drift)
        label = " ".join(names[a] for a in seq) or "reference grasp"
        print(f"| {label} | {np.round(a0, 2).tolist()} | {drift:.4f}° | {pdrift:.4f}° | "
              f"{float(np.max(np.abs(sagged - a0))):.2f}° | {held:g}x |")
        progress(n, len(CHECK_STATES))
    if diverged:
        print(f"# MuJoCo warned of an unstable simulation ({mj.WARNINGS[-1].split('.')[0]}) under "
              f"{plural(len(diverged), 'payload')} too heavy to hold ({', '.join(diverged)}) in the largest-payload search; "
              "each counts as not held (the table's numbers are not affected)")
    print(f"# largest drift at constant references over {args.seconds:g} s: {worst:.4f}°")
    return 0

