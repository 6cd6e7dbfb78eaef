"""``postgrasp twin``: a hand in software (emulated servos on a pty driving a plant, its pose on UDP)."""

from __future__ import annotations

from ..errors import ConfigError

EXAMPLES = """examples:
  postgrasp twin --hand hand.toml                      # the table plant of the hand's planner config
  postgrasp twin --hand hand.toml --config truth.toml  # the plant of another config (e.g. its own true table)
  postgrasp twin --hand hand.toml --plant mujoco --camera --seed 1

The first line on stdout is {"port": "/dev/pts/N", "pose_port": P}: put the port into the hand
config as motors.port (P is the config's pose_source.port), then run postgrasp hand check, hand
calibrate, run ... against it as against the real hand. It serves until SIGINT (Ctrl-C) or SIGTERM.
"""


def register(sub, parser_class, formatter_class) -> None:
    """Add ``twin`` to the CLI."""
    t = sub.add_parser(
        "twin",
        help="run a twin of a hand: emulated Dynamixel servos on a pty driving a plant, its pose on UDP",
        description="Emulate the hand config's Dynamixel servos (Protocol 2.0) on a pseudo-terminal; their goal "
        "positions, through the config's transmission, drive a plant (the table plant or the MuJoCo hand), whose "
        "pose is streamed to the config's pose_source host and port as the UDP pose source expects. With "
        "--camera, frames of the MuJoCo hand with its markers are rendered from a fixed camera and tracked, and "
        "the stream carries the camera's estimate instead of the true pose.",
        epilog=EXAMPLES,
        formatter_class=formatter_class,
    )
    t.add_argument("--hand", required=True, metavar="TOML", help="the hand config (servos, transmission, pose port)")
    t.add_argument("--plant", choices=("table", "mujoco"), help="plant kind (default: the planner config's)")
    t.add_argument("--config", metavar="TOML",
                   help="the plant's planner config (default: the hand's); [plant.options] effects sets the table "
                   "plant's true table")
    t.add_argument("--seed", type=int, default=0, metavar="S", help="plant seed (default 0)")
    t.add_argument("--camera", action="store_true",
                   help="stream the marker tracker's estimate on rendered frames (MuJoCo plant, extra vision)")
    t.set_defaults(func=cmd_twin)


def cmd_twin(args) -> int:
    from ..hardware.config import load_hand_config
    from ..io.config import load_config
    from ..twin import plant_config, serve

    if args.seed < 0:
        raise ConfigError("--seed", args.seed, "must be >= 0")
    hand = load_hand_config(args.hand)
    cfg = plant_config(hand, load_config(args.config) if args.config else None, args.plant)
    return serve(hand, cfg, seed=args.seed, camera=args.camera)
