"""``postgrasp config``: show a preset as an editable TOML config, or check a config file."""

from __future__ import annotations

import sys

from ..cliutil import Outputs, plural
from ..errors import ConfigError

EXAMPLES = """examples:
  postgrasp config show paper-2d > my.toml
  postgrasp config check my.toml
"""


def register(sub, parser_class, formatter_class) -> None:
    """Add ``config`` to the CLI."""
    c = sub.add_parser(
        "config",
        help="show a preset as an editable TOML config, or check a config file",
        description="Print a preset as a TOML config to copy and edit, or validate a config file.",
        epilog=EXAMPLES,
        formatter_class=formatter_class,
    )
    csub = c.add_subparsers(dest="action", metavar="ACTION", parser_class=parser_class)
    cs = csub.add_parser("show", help="print a preset as TOML", epilog=EXAMPLES, formatter_class=formatter_class)
    cs.add_argument("name", help="paper-2d (or 2d) or paper-tilt (or tilt)")
    cs.add_argument("--out", metavar="TOML", help="write the config to this file instead of stdout")
    cc = csub.add_parser("check", help="validate a config file", epilog=EXAMPLES, formatter_class=formatter_class)
    cc.add_argument("file", help="the planner config (TOML) to validate; a hand config: postgrasp hand check")
    c.set_defaults(func=cmd_config)


def cmd_config(args) -> int:
    from ..io.config import dump_config, load_config, read_text
    from ..presets import preset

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
        from ..plants import check_plant_options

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
