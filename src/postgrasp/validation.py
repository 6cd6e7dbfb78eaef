"""The validators shared by the problem model, the config files and the hand config.

Every check raises an error naming the field and the offending value
(:class:`~postgrasp.errors.ConfigError` by default; pass
``error=InputError`` for a bad call argument), one line, no partial result.

It also derives the TOML schema of a config section from the dataclass that
section builds (:func:`keys`, :func:`defaults`), so that a default or a key is
written once: as the dataclass field.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Iterable
from typing import Any

import numpy as np

from .errors import ConfigError

__all__ = [
    "MAX_ABS",
    "MAX_HORIZON",
    "MAX_STEPS",
    "number",
    "array",
    "names",
    "pose",
    "numbers",
    "string",
    "register_choices",
    "choices",
    "choice",
    "document",
    "section",
    "parse_toml",
    "keys",
    "defaults",
    "tolist",
    "is_numeric",
    "bounded",
]

_REAL = (int, float, np.integer, np.floating)
_INT = (int, np.integer)

#: The largest magnitude a real-valued config field may have (degrees, weights, scales alike).  A
#: finite 1e308 passes ``isfinite`` but overflows the first product a search or a sampler forms.
MAX_ABS = 1e9
_TOO_BIG = f"must be within ±{MAX_ABS:.0e}"

#: The longest horizon a config may ask for (a plan at H = 100 takes seconds; beyond, a decision
#: would not finish in any useful time) and the most steps an episode may take.
MAX_HORIZON = 100
MAX_STEPS = 1_000_000


# ----------------------------------------------------------------------------- values


def number(
    name: str,
    value: object,
    *,
    integer: bool = False,
    positive: bool = False,
    nonneg: bool = False,
    lo: float | None = None,
    hi: float | None = None,
    error: type[ConfigError] = ConfigError,
) -> Any:
    """A finite number (``float``), or with ``integer`` an ``int``, within the given bounds.

    Booleans are not numbers.  Bounds: ``positive`` (> 0), ``nonneg`` (>= 0),
    ``lo`` and ``hi`` (inclusive), checked in that order.
    """
    if isinstance(value, bool) or not isinstance(value, _INT if integer else _REAL):
        raise error(name, value, "must be an integer" if integer else "must be a number")
    out = int(value) if integer else float(value)  # type: ignore[arg-type]
    if not integer and not math.isfinite(out):
        raise error(name, value, "must be finite")
    if not integer and abs(out) > MAX_ABS:
        raise error(name, value, _TOO_BIG)
    if not integer:
        out += 0.0  # -0.0 is 0.0 (numpy's samplers take a negative zero scale for a negative one)
    if positive and out <= 0:
        raise error(name, value, "must be > 0")
    if nonneg and out < 0:
        raise error(name, value, "must be >= 0")
    if lo is not None and out < lo:
        raise error(name, value, f"must be >= {lo}")
    if hi is not None and out > hi:
        raise error(name, value, f"must be <= {hi}")
    return out


def array(name: str, value: object, ndim: int, error: type[ConfigError] = ConfigError) -> np.ndarray:
    """A non-empty, finite, read-only float64 array of ``ndim`` dimensions (rows of equal length)."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise error(name, value, f"must be a {ndim}-D array of numbers") from None
    if arr.ndim != ndim or arr.size == 0:
        shape = "a non-empty list" if ndim == 1 else "a non-empty list of equal-length rows"
        raise error(name, value, f"must be {shape} (got shape {arr.shape})")
    if not np.all(np.isfinite(arr)):
        raise error(name, value, "must contain only finite numbers")
    if np.any(np.abs(arr) > MAX_ABS):
        raise error(name, value, _TOO_BIG)
    arr.setflags(write=False)
    return arr


def names(name: str, value: object, count: int, default_prefix: str) -> tuple[str, ...]:
    """``count`` distinct strings; None gives ``{default_prefix}0 ..``."""
    if value is None:
        return tuple(f"{default_prefix}{i}" for i in range(count))
    if isinstance(value, str) or not isinstance(value, Iterable) or not all(isinstance(v, str) for v in value):
        raise ConfigError(name, value, "must be a list of strings")
    out = tuple(value)  # type: ignore[arg-type]
    if len(out) != count:
        raise ConfigError(name, value, f"must have {count} entries (got {len(out)})")
    if len(set(out)) != len(out):
        raise ConfigError(name, value, "must not repeat a name")
    return out


def pose(name: str, value: object, dim: int, error: type[ConfigError] = ConfigError) -> np.ndarray:
    """A pose-like vector of ``dim`` finite numbers, as float64."""
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise error(name, value, "must be a list of numbers") from None
    if arr.shape != (dim,):
        raise error(name, tolist(value), f"must have {dim} entries, one per pose axis (got {arr.size})")
    if not np.all(np.isfinite(arr)):
        raise error(name, tolist(value), "must contain only finite numbers")
    if np.any(np.abs(arr) > MAX_ABS):
        raise error(name, tolist(value), _TOO_BIG)
    return arr


def numbers(name: str, value: object) -> list:
    """A (TOML) list of plain numbers, unchanged."""
    if not isinstance(value, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise ConfigError(name, value, "must be a list of numbers")
    return value


def string(name: str, value: object, known: tuple[str, ...] | None = None) -> str:
    """A string, and with ``known`` one of those (else "unknown value (known: ...)")."""
    if not isinstance(value, str):
        raise ConfigError(name, value, "must be a string")
    if known is not None and value not in known:
        raise ConfigError(name, value, f"unknown value (known: {', '.join(known)})")
    return value


# ----------------------------------------------------------------------------- named choices

_CHOICES: dict[str, tuple[str, ...]] = {}


def register_choices(name: str, values: tuple[str, ...]) -> tuple[str, ...]:
    """Declare the values the string field ``name`` may take; returns ``values``.

    The module that owns the values registers them on import (the search
    registry ``planner.search``, the plant factory ``plant.kind``), so that the
    problem model can check a name without importing (and depending on) them.
    """
    _CHOICES[name] = tuple(values)
    return _CHOICES[name]


def choices(name: str) -> tuple[str, ...]:
    """The registered values of the field ``name``."""
    return _CHOICES[name]


def choice(name: str, value: object) -> str:
    """``value`` if it is one of the registered values of ``name`` (else "must be one of ...")."""
    known = _CHOICES[name]
    if not isinstance(value, str) or value not in known:
        raise ConfigError(name, value, f"must be one of {', '.join(known)}")
    return value


# ----------------------------------------------------------------------------- TOML documents


def parse_toml(text: str, source: str) -> dict:
    """A parsed TOML document, or a ConfigError naming ``config`` and the source."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("config", source, f"is not valid TOML ({exc})") from None


def document(data: object, known: tuple[str, ...], top: tuple[str, ...] = ()) -> dict:
    """A parsed document whose keys are all known sections (or ``top``-level keys)."""
    if not isinstance(data, dict):
        raise ConfigError("config", data, "must be a table")
    for key in data:
        if key not in known and key not in top:
            raise ConfigError(key, data[key], f"unknown section (known: {', '.join(known)})")
    return data


def section(data: dict, name: str, known: tuple[str, ...], *, dotted: str | None = None,
            required: tuple[str, ...] = ()) -> dict:
    """The table ``data[name]`` (empty if absent), with only ``known`` keys and every ``required`` one."""
    dotted = dotted or name
    sec = data.get(name, {})
    if not isinstance(sec, dict):
        raise ConfigError(dotted, sec, f"must be a table ([{dotted}])")
    for key in sec:
        if key not in known:
            raise ConfigError(f"{dotted}.{key}", sec[key], f"unknown key (known: {', '.join(known)})")
    for key in required:
        if key not in sec:
            raise ConfigError(f"{dotted}.{key}", None, "is required")
    return sec


def keys(cls: type) -> tuple[str, ...]:
    """The TOML keys of a section that builds the dataclass ``cls``: its fields, in order.

    A field's ``metadata["key"]`` renames it in the file (e.g. ``servos`` is
    written ``servo``); ``metadata["key"] = None`` keeps it out of the file.
    """
    out = []
    for f in dataclasses.fields(cls):
        key = f.metadata.get("key", f.name)
        if key is not None:
            out.append(key)
    return tuple(out)


def defaults(cls: type) -> dict[str, Any]:
    """The default of every field of the dataclass ``cls`` that has one, by field name."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return out


def required(cls: type) -> tuple[str, ...]:
    """The fields of the dataclass ``cls`` without a default."""
    return tuple(
        f.name for f in dataclasses.fields(cls)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    )


# ----------------------------------------------------------------------------- small helpers


def bounded(arr) -> bool:
    """True when every entry of ``arr`` is finite and within ``±MAX_ABS``."""
    a = np.asarray(arr, dtype=float)
    return bool(np.all(np.isfinite(a)) and np.all(np.abs(a) <= MAX_ABS))


def is_numeric(value: object) -> bool:
    """True when ``value`` converts to a float array."""
    try:
        np.array(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return True


def tolist(value: object) -> object:
    """A numpy array as a (nested) list, for an error message; anything else unchanged."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value
