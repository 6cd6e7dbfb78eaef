"""Helpers shared by the CLI commands: the config source, atomic writes, output checks, progress."""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

from .errors import ConfigError

__all__ = ["add_source_args", "load_config_args", "write_atomic", "check_output_path", "Progress"]


def add_source_args(parser, required: bool = False) -> None:
    """``--config FILE`` or ``--preset NAME`` (one of them; without either, ``paper-2d``)."""
    g = parser.add_mutually_exclusive_group(required=required)
    g.add_argument("--config", metavar="FILE", help="a TOML config")
    g.add_argument("--preset", metavar="NAME", help="paper-2d or paper-tilt (default paper-2d)")


def load_config_args(args, kind: str | None = None):
    """The config a command's arguments name, with their overrides applied.

    From ``--config`` or ``--preset`` (``paper-2d`` without either), then
    ``--horizon``, ``--search`` and the plant kind (``kind``, else ``--plant``)
    where the command has them.  A new plant kind starts without the old
    kind's options.  Errors name the flag.
    """
    from .io.config import load_config
    from .presets import preset
    from .problem import PlantSpec

    cfg = load_config(args.config) if getattr(args, "config", None) else preset(getattr(args, "preset", None) or "paper-2d")
    changes = {}
    for name in ("horizon", "search"):
        if getattr(args, name, None) is not None:
            changes[name] = getattr(args, name)
    kind = kind or getattr(args, "plant", None)
    if kind is not None and kind != cfg.plant.kind:
        try:
            changes["plant"] = PlantSpec(kind=kind, effect_error=cfg.plant.effect_error, noise_sd=cfg.plant.noise_sd)
        except ConfigError as exc:
            raise ConfigError("--plant", exc.value, exc.reason) from None
    if changes:
        try:
            cfg = cfg.replace(**changes)
        except ConfigError as exc:
            flag = {"planner.horizon": "--horizon", "planner.search": "--search"}.get(exc.field, exc.field)
            raise ConfigError(flag, exc.value, exc.reason) from None
    return cfg


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write ``data`` to ``path`` all at once (temp file + rename): no partial file, ever."""
    path.parent.mkdir(parents=True, exist_ok=True)
    raw = data.encode("utf-8") if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def check_output_path(field: str, path: str | None, suffix: str | None = None) -> Path | None:
    """Validate an output path given on the command line before any work starts."""
    if path is None:
        return None
    p = Path(path)
    if p.exists() and p.is_dir():
        raise ConfigError(field, path, "is a folder, not a file")
    if suffix and p.suffix.lower() != suffix:
        raise ConfigError(field, path, f"must end in {suffix}")
    return p


class Progress:
    """Progress on stderr: a rewritten line on a terminal, a few lines otherwise."""

    def __init__(self, label: str, enabled: bool = True):
        self.label = label
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self.t0 = time.perf_counter()
        self.last = -1

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        pct = int(100 * done / max(total, 1))
        if self.tty:
            sys.stderr.write(f"\r{self.label}: {done}/{total} trials ({pct} %), {time.perf_counter() - self.t0:.1f} s")
            if done == total:
                sys.stderr.write("\n")
            sys.stderr.flush()
        elif pct // 10 != self.last // 10 or done == total:
            self.last = pct
            print(f"{self.label}: {done}/{total} trials ({pct} %)", file=sys.stderr, flush=True)


def add_executor_args(parser) -> None:
    """--workers, --executor, --address and --fresh, shared by the commands that run many trials."""
    parser.add_argument("--workers", type=int, default=1, metavar="N", help="parallel workers (default 1: serial)")
    parser.add_argument(
        "--executor", default="local", metavar="NAME", help="local (process pool, default) or ray (pip extra 'ray')"
    )
    parser.add_argument("--address", metavar="ADDR", help="Ray cluster address (default: start a local Ray instance)")
    parser.add_argument(
        "--fresh", action="store_true", help="ignore trials saved by an earlier run in the output folder; start over"
    )


def check_executor_args(args) -> None:
    """Validate the executor arguments before any work starts."""
    from .executors import EXECUTORS

    if args.workers < 1:
        raise ConfigError("--workers", args.workers, "must be >= 1")
    if args.executor not in EXECUTORS:
        raise ConfigError("--executor", args.executor, f"must be one of {', '.join(EXECUTORS)}")
    if args.address and args.executor != "ray":
        raise ConfigError("--address", args.address, "is for --executor ray")


def interrupted_message(command: str, store) -> str:
    """What to tell a user whose run was interrupted."""
    return (
        f"postgrasp {command}: interrupted; {len(store.done)} of {store.total} trials are saved in {store.path}; "
        "rerun the same command to resume"
    )
