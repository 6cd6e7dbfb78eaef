"""TOML config files: read, validate, write.

A config file has the sections ``[actions]``, ``[effects]`` (both required),
``[motors]``, ``[grasp]``, ``[weights]``, ``[task]``, ``[planner]`` and
``[plant]`` (optional; defaults are the paper's values).  Unknown sections or
keys are errors, so a typo never passes silently.  ``postgrasp config show
paper-2d`` prints a complete example.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..adapt import OnlineSpec
from ..errors import ConfigError, InputError
from ..problem import (
    ActionSet,
    Config,
    CostWeights,
    EffectTable,
    GraspFloor,
    MotorRange,
    PlantSpec,
    Task,
)
from ..validation import defaults, document, keys, numbers, parse_toml, required, section

__all__ = ["load_config", "loads_config", "config_from_dict", "config_to_dict", "dump_config", "check_kind"]

#: The sections of a config file, in file order, and the dataclass each one holds.  ``[planner]``
#: holds the Config's own fields (all but the sections and the top-level ``name``).
SECTIONS: dict[str, type] = {
    "actions": ActionSet,
    "effects": EffectTable,
    "motors": MotorRange,
    "grasp": GraspFloor,
    "weights": CostWeights,
    "task": Task,
    "planner": Config,
    "plant": PlantSpec,
    "online": OnlineSpec,
}
_TOP = ("name",)
#: Defaults that depend on the problem's size (or on another section), filled in by config_from_dict.
_SIZED = {"motors": ("initial",), "effects": ("reference",), "task": ("initial_pose", "threshold")}
PLANNER_KEYS = tuple(k for k in keys(Config) if k not in SECTIONS and k not in _TOP)
_SCHEMA: dict[str, tuple[str, ...]] = {
    name: PLANNER_KEYS if cls is Config else keys(cls) for name, cls in SECTIONS.items()
}
_REQUIRED = {
    name: tuple(k for k in required(cls) if k not in _SIZED.get(name, ()))
    for name, cls in SECTIONS.items() if cls is not Config
}


#: Sections only a hand config has (:mod:`postgrasp.hardware.config`), and only a planner config has.
HAND_ONLY = ("pose_source", "hand", "safety", "runtime")
PLANNER_ONLY = ("actions", "effects", "grasp", "weights", "task", "plant", "online")
_KINDS = {  # kind: (its own sections, what it is, what it is for)
    "planner": (PLANNER_ONLY, "a planner config ([actions], [effects])",
                "for simulate, study, calibrate, ... and a hand config's [planner] file"),
    "hand": (HAND_ONLY, "a hand config ([motors] with its servos, [pose_source])",
             "for run, hand check, hand calibrate and twin --hand (docs/hardware.md)"),
}


def check_kind(data: object, want: str, source: str) -> None:
    """Refuse a hand config where a planner config is wanted (``want="planner"``), and the reverse.

    A document with a section only the other kind has, and none only ``want`` has, is the other kind.

    Raises
    ------
    ConfigError
        ``config = SOURCE: is a hand config (it has [pose_source]), not a planner config ...``: one line.
    """
    if not isinstance(data, dict):
        return
    other = "hand" if want == "planner" else "planner"
    theirs = [k for k in _KINDS[other][0] if k in data]
    if theirs and not any(k in data for k in _KINDS[want][0]):
        raise ConfigError("config", source, f"is {_KINDS[other][1].split(' (')[0]} (it has [{theirs[0]}]), not "
                          f"{_KINDS[want][1]}; {_KINDS[other][1].split(' (')[0]} is {_KINDS[other][2]}")


def load_config(path: str | Path) -> Config:
    """Read and validate a TOML config file.

    Raises
    ------
    postgrasp.errors.ConfigError
        The file is missing, is not TOML, or a field is invalid.
    """
    return loads_config(read_text(path), source=str(path))


def read_text(path: str | Path, field: str = "config") -> str:
    """A text file's content, or a :class:`ConfigError` naming ``field`` and the path."""
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(field, str(p), "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(field, str(p), f"cannot be read ({exc.__class__.__name__})") from None


def loads_config(text: str, source: str = "<string>") -> Config:
    """Parse and validate a config from TOML text (a hand config is refused as one: :func:`check_kind`)."""
    data = parse_toml(text, source)
    check_kind(data, "planner", source)
    return config_from_dict(data)


def config_from_dict(data: dict[str, Any]) -> Config:
    """Build a validated :class:`Config` from a parsed TOML document.

    A missing key takes its dataclass field's default; the size-dependent ones
    are :meth:`MotorRange.default_initial` (and ``effects.reference`` is
    ``motors.initial``), :meth:`Task.default_initial_pose` and
    :meth:`Task.default_threshold`.
    """
    document(data, tuple(SECTIONS), _TOP)
    s = {name: section(data, name, _SCHEMA[name], required=_REQUIRED.get(name, ())) for name in SECTIONS}
    name = data.get("name", defaults(Config)["name"])
    if not isinstance(name, str):
        raise ConfigError("name", name, "must be a string")

    actions = ActionSet(**s["actions"])
    M = actions.n_motors
    e, m = s["effects"], s["motors"]
    initial = m.get("initial", MotorRange.default_initial(M))
    reference = e.get("reference", initial if "jacobian" in e else None)
    effects = EffectTable(**{**e, "reference": reference})
    motors = MotorRange(**{**m, "initial": initial})
    g = dict(s["grasp"])
    support_raw = g.get("support", [])
    if isinstance(support_raw, str) or not isinstance(support_raw, list):
        raise ConfigError("grasp.support", support_raw, "must be a list of motor names or indices")
    support = []
    for item in support_raw:
        if isinstance(item, str):
            if item not in actions.motors:
                raise ConfigError("grasp.support", support_raw, f"{item!r} is not in actions.motors")
            support.append(actions.motors.index(item))
        else:
            support.append(item)
    g["support"] = tuple(support)
    if "floor" in g:
        g["floor"] = np.array(numbers("grasp.floor", g["floor"]), dtype=float)
    grasp = GraspFloor(**g)
    weights = CostWeights(**s["weights"])
    t = s["task"]
    D = effects.n_axes
    task = Task(**{"initial_pose": Task.default_initial_pose(D), "threshold": Task.default_threshold(D), **t})
    plant = PlantSpec(**s["plant"])
    online = OnlineSpec(**s["online"])
    return Config(
        actions=actions,
        effects=effects,
        motors=motors,
        weights=weights,
        task=task,
        grasp=grasp,
        plant=plant,
        online=online,
        name=name,
        **s["planner"],
    )


#: How a field is written when it is not simply its plain value; None leaves it out of the file.
_WRITE = {
    ("grasp", "support"): lambda cfg, v: [cfg.actions.motors[j] for j in v],
    ("grasp", "margin_effect"): lambda cfg, v: v[:, 0].tolist() if v.shape[1] == 1 else v.tolist(),
    ("grasp", "margin_key"): lambda cfg, v: v if cfg.grasp.predictive else None,
}


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    if isinstance(value, dict):
        return dict(value) or None
    return value


def config_to_dict(cfg: Config) -> dict[str, Any]:
    """The config as plain TOML-ready data (the inverse of :func:`config_from_dict`).

    Every field of every section, in field order with matrices last; unset
    optional fields (None, an empty table) are left out.
    """
    out: dict[str, Any] = {"name": cfg.name}
    for name, cls in SECTIONS.items():
        obj = cfg if cls is Config else getattr(cfg, name)
        flat, matrices = {}, {}
        for key in _SCHEMA[name]:
            value = getattr(obj, key)
            write = _WRITE.get((name, key))
            value = _plain(value if write is None or value is None else write(cfg, value))
            if value is None:
                continue
            is_matrix = isinstance(value, list) and value and isinstance(value[0], list)
            (matrices if is_matrix else flat)[key] = value
        out[name] = {**flat, **matrices}
    return out


_COMMENTS = {
    "actions": "Finite action set: increment of action a = step * sigma[a] (degrees); one row per action, one column per motor.",
    "effects": "Action-effect table: predicted pose change of each action (degrees); one row per action, one column per axis.",
    "motors": "Motor-reference range, initial references and the margin c of the motor-limit penalty (degrees).",
    "grasp": "Grasp-margin penalty: closure floor (degrees) of each support motor; optionally a predictive margin (margin_effect per action, margin_min, margin_scale), state-dependent with margin_anchors, margin_anchor_effect and margin_bandwidth.",
    "weights": "Cost weights of eq. (4): pose error, action magnitude, motor limits, grasp margin, switching.",
    "task": "Start pose, stop threshold (degrees), step limit and pose-error weight Q.",
    "planner": "Prediction horizon H and search method (auto, exhaustive, branch_and_bound, dp, depth_first, hybrid).",
    "plant": "Simulated plant of eq. (3): kind, max proportional effect error, pose noise s.d. (degrees).",
    "online": "Online learning of the effect table: method off, median, bayes, thompson or optimistic; the joint model's prior scales, noise, forgetting, surprise, exploration (thompson) and optimism (optimistic), the structural hypotheses mixed with it and their residual sd; model: table, motor_linear (μ and the motor slopes, gradient_sd their prior scale) or auto (docs/method.md).",
}


def dump_config(cfg: Config) -> str:
    """The config as TOML text, with a comment per section."""
    data = config_to_dict(cfg)
    lines = ["# postgrasp config. Edit and run: postgrasp simulate --config FILE --target ...", ""]
    lines.append(f"name = {_toml(data.pop('name'))}")
    for name, values in data.items():
        lines.append("")
        lines.append(f"# {_COMMENTS[name]}")
        lines.append(f"[{name}]")
        subtables = {k: v for k, v in values.items() if isinstance(v, dict)}
        for key, value in values.items():
            if isinstance(value, dict):
                continue
            if isinstance(value, list) and value and isinstance(value[0], list):
                rows = ",\n".join(f"    {_toml(r)}" for r in value)
                lines.append(f"{key} = [\n{rows},\n]")
            else:
                lines.append(f"{key} = {_toml(value)}")
        for key, table in subtables.items():
            lines.append("")
            lines.append(f"[{name}.{key}]")
            for k, v in table.items():
                lines.append(f"{k} = {_toml(v)}")
    return "\n".join(lines) + "\n"


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        text = repr(value)
        return text if ("." in text or "e" in text) else text + ".0"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    raise InputError("value", value, "cannot be written as TOML")
