"""``postgrasp render``: a PNG of the MuJoCo hand's grasp, rendered offscreen (EGL, else OSMesa).

MuJoCo is imported only inside the command function, after the GL back-end is chosen.
"""

from __future__ import annotations

import os

import numpy as np

from ..cliutil import Outputs, add_source_args, load_config_args
from ..errors import ConfigError

EXAMPLES = """examples:
  postgrasp render --out grasp.png
  postgrasp render --config examples/mujoco-2d.toml --actions a1 a1 a7 --out after.png
  postgrasp render --markers --poses 200 --out frames/        # tracking-camera frames, truth.jsonl, intrinsics.toml
  postgrasp render --board charuco:7x5:0.03:0.022 --poses 15 --out board/
"""


def register(sub, parser_class, formatter_class) -> None:
    """Add ``render`` to the CLI."""
    r = sub.add_parser(
        "render",
        help="write a PNG of the MuJoCo hand's grasp (offscreen)",
        description="Render the grasp offscreen (MUJOCO_GL=egl, falling back to osmesa) after optional actions.",
        epilog=EXAMPLES,
        formatter_class=formatter_class,
    )
    add_source_args(r)
    r.add_argument("--out", required=True, metavar="PNG", help="output .png (a folder with --markers or --board)")
    r.add_argument("--actions", nargs="*", default=[], metavar="A", help="action names or indices to apply first")
    r.add_argument("--camera", default="both", choices=("front", "side", "both"), help="camera (default both)")
    r.add_argument("--size", type=int, nargs=2, default=(480, 640), metavar=("H", "W"), help="image size per camera (default 480 640)")
    from .vision import add_render_args

    add_render_args(r)
    r.set_defaults(func=cmd_render)


def _action_index(cfg, token: str) -> int:
    names = cfg.actions.names
    if token in names:
        return names.index(token)
    try:
        a = int(token)
    except ValueError:
        raise ConfigError("--actions", token, f"is not an action name ({', '.join(names)}) or index") from None
    if not 0 <= a < cfg.actions.n_actions:
        raise ConfigError("--actions", token, f"must be in 0..{cfg.actions.n_actions - 1}")
    return a


def cmd_render(args) -> int:
    if args.markers or args.board is not None:
        from .vision import render_frames

        return render_frames(args)
    outputs = Outputs()
    out = outputs.file("--out", args.out, ".png")
    if min(args.size) < 16 or max(args.size) > 2048:
        raise ConfigError("--size", list(args.size), "must be between 16 and 2048 pixels")
    from ..plants.mujoco.render import choose_gl, render_png

    choose_gl()  # before MuJoCo is imported
    from ..plants.mujoco.plant import MujocoPlant

    cfg = load_config_args(args, kind="mujoco")
    actions = [_action_index(cfg, t) for t in args.actions]
    plant = MujocoPlant.from_config(cfg, seed=0)
    # the offscreen buffer must hold the image
    plant.model.vis.global_.offwidth = max(plant.model.vis.global_.offwidth, args.size[1])
    plant.model.vis.global_.offheight = max(plant.model.vis.global_.offheight, args.size[0])
    obs = plant.reset()
    for a in actions:
        obs = plant.apply(a)
    cams = ("front", "side") if args.camera == "both" else (args.camera,)
    outputs.add(out, render_png(plant, cams, args.size))
    outputs.commit()
    ang = obs.info["angles"]
    print(f"wrote {out}: after {len(actions)} actions, tilt {ang[0]:+.2f}°, rotation {ang[1]:+.2f}°, twist {ang[2]:+.2f}°, "
          f"finger forces {np.round(obs.info['normal_force'], 2).tolist()} N, MUJOCO_GL={os.environ.get('MUJOCO_GL')}")
    return 0

