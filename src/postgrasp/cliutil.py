"""Helpers shared by the CLI commands: the config source, output checks and atomic writes, extras, progress."""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from .errors import ConfigError, extra_message

__all__ = [
    "add_source_args",
    "load_config_args",
    "write_atomic",
    "check_output_path",
    "check_output_folder",
    "Outputs",
    "EXTRAS",
    "missing_extra",
    "extra_message",
    "require_extra",
    "command_line",
    "provenance",
    "plural",
    "Progress",
]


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


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _temp_file(path: Path, raw: bytes) -> str:
    """``raw`` in a new temporary file next to ``path``, with the mode a plain ``open`` would give (the umask)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
    except BaseException:
        os.unlink(tmp)
        raise
    return tmp


def _made_dirs(folder: Path) -> list[Path]:
    """Create ``folder`` and its missing parents; return the ones created, outermost first."""
    missing = []
    p = folder
    while not p.exists():
        missing.append(p)
        p = p.parent
    folder.mkdir(parents=True, exist_ok=True)
    return missing[::-1]


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write ``data`` to ``path`` all at once (temp file + rename): no partial file, ever.

    The file gets the mode the umask gives (0644 under the usual 022), as a plain ``open`` would.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_file(path, data.encode("utf-8") if isinstance(data, str) else data)
    try:
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def _check_writable_parent(field: str, path: Path) -> None:
    """The nearest existing folder above ``path`` must be a folder we can create files in."""
    anc = path.absolute().parent
    while not anc.exists():
        anc = anc.parent
    if not anc.is_dir():
        raise ConfigError(field, str(path), f"cannot be created: {anc} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".postgrasp-probe.", dir=anc)
    except OSError as exc:
        raise ConfigError(field, str(path), f"cannot be written: no file can be created in {anc} ({exc.strerror})") from None
    os.close(fd)
    os.unlink(probe)


def check_output_path(field: str, path: str | None, suffix: str | None = None) -> Path | None:
    """Validate an output file given on the command line before any work starts.

    Not a folder, the right suffix, and a folder above it that exists (or can be created) and is
    writable.  Nothing is left behind by the check.
    """
    if path is None:
        return None
    p = Path(path)
    if p.is_dir():
        raise ConfigError(field, path, "is a folder, not a file")
    if suffix and p.suffix.lower() != suffix:
        raise ConfigError(field, path, f"must end in {suffix}")
    _check_writable_parent(field, p)
    return p


def check_output_folder(field: str, path: str | None, empty: bool = False) -> Path | None:
    """Validate an output folder before any work starts: a folder (``empty``: new or empty) or creatable."""
    if path is None:
        return None
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(field, path, "exists and is not a folder")
    if empty and p.is_dir() and any(p.iterdir()):
        raise ConfigError(field, path, "must be a new or empty folder")
    if p.is_dir():
        _check_writable_parent(field, p / "x")
    else:
        _check_writable_parent(field, p)
    return p


class Outputs:
    """The outputs of one command: every path checked before any work, every file written at the end, all or none.

    ``file`` and ``folder`` check a path given by a flag (one line, exit 2, nothing written, when it cannot
    be written) and remember it; ``add`` stages a file's content; ``commit`` writes every staged file to a
    temporary file next to it, then renames them all into place.  A failure before the renames leaves
    nothing behind (no file, no created folder).  Outputs written as they go (a trial store, an MCAP log)
    are checked here too but written by their owners.
    """

    def __init__(self) -> None:
        self._flags: dict[Path, str] = {}
        self._staged: dict[Path, bytes] = {}

    def _claim(self, field: str, path: Path) -> None:
        key = path.absolute()
        if key in self._flags:
            raise ConfigError(field, str(path), f"is also the output of {self._flags[key]}")
        self._flags[key] = field

    def file(self, field: str, path: str | None, suffix: str | None = None) -> Path | None:
        """Check an output file (see :func:`check_output_path`); None passes through."""
        p = check_output_path(field, path, suffix)
        if p is not None:
            self._claim(field, p)
        return p

    def folder(self, field: str, path: str | None, empty: bool = False) -> Path | None:
        """Check an output folder (see :func:`check_output_folder`); None passes through."""
        p = check_output_folder(field, path, empty)
        if p is not None:
            self._claim(field, p)
        return p

    def add(self, path: Path, data: bytes | str) -> None:
        """Stage ``data`` for ``path`` (written by :meth:`commit`)."""
        self._staged[Path(path)] = data.encode("utf-8") if isinstance(data, str) else bytes(data)

    @property
    def names(self) -> list[str]:
        """The staged files' names, in staging order."""
        return [p.name for p in self._staged]

    def commit(self) -> list[Path]:
        """Write every staged file, all or none; returns their paths."""
        made: list[Path] = []
        temps: list[tuple[str, Path]] = []
        try:
            for path, raw in self._staged.items():
                made += _made_dirs(path.parent)
                temps.append((_temp_file(path, raw), path))
            for tmp, path in temps:
                os.replace(tmp, path)
        except BaseException:
            for tmp, _ in temps:
                if os.path.exists(tmp):
                    os.unlink(tmp)
            for d in reversed(made):
                try:
                    d.rmdir()
                except OSError:
                    pass
            raise
        written = list(self._staged)
        self._staged = {}
        return written


#: The module each pip extra provides, by its import name.
EXTRAS = {"mujoco": "mujoco", "ray": "ray", "dynamixel_sdk": "dynamixel", "mcap": "mcap", "cv2": "vision"}


def missing_extra(exc: BaseException) -> str | None:
    """The pip extra whose missing module ``exc`` (a ModuleNotFoundError) is, else None."""
    if not isinstance(exc, ModuleNotFoundError) or not exc.name:
        return None
    return EXTRAS.get(exc.name.split(".")[0])


def require_extra(flag: str, value, extra: str) -> None:
    """Refuse ``flag`` (given ``value``) before any work or output when ``extra`` is not installed.

    Raises
    ------
    ConfigError
        ``FLAG = VALUE: needs the EXTRA extra: pip install 'postgrasp[EXTRA]'``.
    """
    import importlib.util

    module = next(m for m, e in EXTRAS.items() if e == extra)
    if importlib.util.find_spec(module) is None:
        raise ConfigError(flag, value, extra_message(extra))


def command_line(args) -> str:
    """The command line that ran (``postgrasp ...``), quoted for a shell."""
    import shlex

    return "postgrasp " + shlex.join(getattr(args, "argv", None) or [])


def provenance(args, config=None) -> dict:
    """What a result file records so that it can be traced and rerun: version, source hash, command line, config.

    ``source`` is :func:`postgrasp.trials.source_hash`: the digest of the package's code that made the file.

    ``config`` is a :class:`~postgrasp.problem.Config`, a dict of them (by name), or None.
    """
    from . import __version__
    from .io.config import config_to_dict
    from .trials import source_hash

    doc: dict = {"version": __version__, "source": source_hash(), "command": command_line(args)}
    if isinstance(config, dict):
        doc["config"] = {name: config_to_dict(c) for name, c in config.items()}
    elif config is not None:
        doc["config"] = config_to_dict(config)
    return doc


def plural(n: int, word: str, many: str | None = None) -> str:
    """``1 trial``, ``2 trials``."""
    return f"{n} {word if n == 1 else (many or word + 's')}"


class Progress:
    """Progress with an ETA on stderr (tqdm), shown on a terminal only; ``progress(done, total)``.

    Off with ``enabled=False`` (``--quiet``) and when stderr is not a terminal; ``file`` forces a stream.
    """

    def __init__(self, label: str, enabled: bool = True, unit: str = "trial", file=None):
        self.label = label
        self.unit = unit
        self.file = file if file is not None else sys.stderr
        self.enabled = enabled and (file is not None or self.file.isatty())
        self.bar = None

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            from tqdm import tqdm

            # initial=done: trials reused from a store do not count towards the rate (the ETA).
            self.bar = tqdm(total=total, initial=done, desc=self.label, unit=self.unit, file=self.file,
                            dynamic_ncols=True, leave=True)
        elif done > self.bar.n:
            self.bar.update(done - self.bar.n)
        if done >= total:
            self.close()

    def write(self, line: str, file=None) -> None:
        """Print ``line`` to ``file`` (default stdout) above the bar, which is drawn again below it."""
        file = file if file is not None else sys.stdout
        if self.bar is None:
            print(line, file=file, flush=True)
        else:
            self.bar.write(line, file=file)
            file.flush()

    def close(self) -> None:
        """End the bar (on its own line)."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None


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


def check_counts(args, positive: Sequence[str] = (), nonneg: Sequence[str] = ("seed",), search: bool = False) -> None:
    """A command's counts (>= 1), its seed and other non-negative numbers (>= 0) and its ``--search``.

    ``positive`` and ``nonneg`` name attributes of ``args`` (``"best_horizon"`` is ``--best-horizon``);
    None (an unset option) is skipped.  The first bad one is the error, before any work.
    """
    for names, lo in ((positive, 1), (nonneg, 0)):
        for name in names:
            value = getattr(args, name)
            if value is not None and value < lo:
                raise ConfigError(f"--{name.replace('_', '-')}", value, f"must be >= {lo}")
    if search:
        from .search import SEARCH_METHODS

        if args.search not in SEARCH_METHODS:
            raise ConfigError("--search", args.search, f"must be one of {', '.join(SEARCH_METHODS)}")


def check_executor_args(args) -> None:
    """Validate the executor arguments before any work starts."""
    from .executors import EXECUTORS

    if args.workers < 1:
        raise ConfigError("--workers", args.workers, "must be >= 1")
    if args.executor not in EXECUTORS:
        raise ConfigError("--executor", args.executor, f"must be one of {', '.join(EXECUTORS)}")
    if args.address and args.executor != "ray":
        raise ConfigError("--address", args.address, "is for --executor ray")
    if args.executor == "ray":
        require_extra("--executor", "ray", "ray")  # before the trial store is created


def interrupted_message(command: str, store) -> str:
    """What to tell a user whose run was interrupted."""
    return (
        f"postgrasp {command}: interrupted; {len(store.done)} of {store.total} trials are saved in {store.path}; "
        "rerun the same command to resume"
    )


def reuse_message(command: str, store) -> str:
    """What a rerun reuses from its trial store (so that a repeated run is never silently reused), or why it
    starts over (a store of the same settings from other code: ``store.restarted``)."""
    if getattr(store, "restarted", None):
        return f"postgrasp {command}: {store.restarted}"
    return (
        f"postgrasp {command}: reusing {len(store.done)} of {store.total} trials from {store.path} "
        "(--fresh starts over)"
    )


def search_help(default: str | None) -> str:
    """The help of a ``--search`` flag: every method, and the default."""
    from .search import SEARCH_METHODS

    tail = f"(default {default})" if default else "(default: the config's planner.search)"
    return f"search method: {', '.join(SEARCH_METHODS)} {tail}"


def unreachable_warning(cfg, start, target) -> str | None:
    """Why ``target`` is out of reach of the effect table in ``task.max_steps`` steps, else None.

    A necessary condition only: per pose axis, K actions move the predicted pose by at most K times
    the table's largest effect on that axis, each way.  A target outside that box (widened by the
    threshold) cannot be reached, whatever the plan.
    """
    import numpy as np

    mu = np.asarray(cfg.effects.mu, dtype=float)
    K = cfg.task.max_steps
    start = np.asarray(start, dtype=float)
    target = np.asarray(target, dtype=float)
    lo = start + K * np.minimum(mu.min(axis=0), 0.0) - cfg.task.threshold
    hi = start + K * np.maximum(mu.max(axis=0), 0.0) + cfg.task.threshold
    out = [i for i in range(target.size) if not lo[i] <= target[i] <= hi[i]]
    if not out:
        return None
    i = out[0]
    name = cfg.effects.axes[i]
    return (f"target {name} {target[i]:g}° is out of reach: in {plural(K, 'step')} (task.max_steps) the effect table "
            f"moves {name} to [{lo[i]:g}, {hi[i]:g}]° at most (threshold included); the episode will stop at the "
            "step limit")
