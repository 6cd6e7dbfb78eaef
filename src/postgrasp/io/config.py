"""TOML config files: read, validate, write.

A config file has the sections ``[actions]``, ``[effects]`` (both required),
``[motors]``, ``[grasp]``, ``[weights]``, ``[task]``, ``[planner]`` and
``[plant]`` (optional; defaults are the paper's values).  Unknown sections or
keys are errors, so a typo never passes silently.  ``postgrasp config show
paper-2d`` prints a complete example.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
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

__all__ = ["load_config", "loads_config", "config_from_dict", "config_to_dict", "dump_config"]

_SCHEMA: dict[str, tuple[str, ...]] = {
    "actions": ("sigma", "step", "names", "motors"),
    "effects": ("mu", "axes", "jacobian", "reference"),
    "motors": ("lower", "upper", "initial", "margin"),
    "grasp": ("support", "floor", "margin_effect", "margin_min", "margin_scale", "margin_key"),
    "weights": ("pose", "magnitude", "limit", "stability", "switching"),
    "task": ("initial_pose", "threshold", "max_steps", "Q", "target"),
    "planner": ("horizon", "search"),
    "plant": ("kind", "effect_error", "noise_sd", "options"),
}
_TOP = ("name",)
_REQUIRED = {"actions": ("sigma",), "effects": ("mu",)}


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
    """Parse and validate a config from TOML text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("config", source, f"is not valid TOML ({exc})") from None
    return config_from_dict(data)


def _section(data: dict, name: str) -> dict:
    sec = data.get(name, {})
    if not isinstance(sec, dict):
        raise ConfigError(name, sec, "must be a table ([" + name + "])")
    for key in sec:
        if key not in _SCHEMA[name]:
            raise ConfigError(f"{name}.{key}", sec[key], f"unknown key (known: {', '.join(_SCHEMA[name])})")
    for key in _REQUIRED.get(name, ()):
        if key not in sec:
            raise ConfigError(f"{name}.{key}", None, "is required")
    return sec


def config_from_dict(data: dict[str, Any]) -> Config:
    """Build a validated :class:`Config` from a parsed TOML document."""
    if not isinstance(data, dict):
        raise ConfigError("config", data, "must be a table")
    for key in data:
        if key not in _SCHEMA and key not in _TOP:
            raise ConfigError(key, data[key], f"unknown section (known: {', '.join(_SCHEMA)})")
    s = {name: _section(data, name) for name in _SCHEMA}
    name = data.get("name", "custom")
    if not isinstance(name, str):
        raise ConfigError("name", name, "must be a string")

    a = s["actions"]
    actions = ActionSet(a["sigma"], step=a.get("step", 3.0), names=a.get("names"), motors=a.get("motors"))
    e = s["effects"]
    m = s["motors"]
    M = actions.n_motors
    reference = e.get("reference", m.get("initial", [45.0] * M) if "jacobian" in e else None)
    effects = EffectTable(e["mu"], axes=e.get("axes"), jacobian=e.get("jacobian"), reference=reference)
    motors = MotorRange(
        lower=m.get("lower", 0.0),
        upper=m.get("upper", 90.0),
        initial=m.get("initial", [45.0] * M),
        margin=m.get("margin", 3.0),
    )
    g = s["grasp"]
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
    floor = g.get("floor", [])
    _numbers(floor, "grasp.floor")
    grasp = GraspFloor(
        support=tuple(support),
        floor=np.array(floor, dtype=float),
        margin_effect=g.get("margin_effect"),
        margin_min=g.get("margin_min"),
        margin_scale=g.get("margin_scale"),
        margin_key=g.get("margin_key", "margin"),
    )
    w = s["weights"]
    weights = CostWeights(**{k: w[k] for k in w})
    t = s["task"]
    D = effects.n_axes
    task = Task(
        initial_pose=t.get("initial_pose", [0.0] * D),
        threshold=t.get("threshold", 1.0 if D == 1 else 1.5),
        max_steps=t.get("max_steps", 50),
        Q=t.get("Q"),
        target=t.get("target"),
    )
    pl = s["planner"]
    pt = s["plant"]
    plant = PlantSpec(**{k: pt[k] for k in pt})
    return Config(
        actions=actions,
        effects=effects,
        motors=motors,
        weights=weights,
        task=task,
        grasp=grasp,
        horizon=pl.get("horizon", 3),
        search=pl.get("search", "auto"),
        plant=plant,
        name=name,
    )


def _numbers(value: object, field: str) -> None:
    if not isinstance(value, list) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
    ):
        raise ConfigError(field, value, "must be a list of numbers")


def config_to_dict(cfg: Config) -> dict[str, Any]:
    """The config as plain TOML-ready data (the inverse of :func:`config_from_dict`)."""
    out: dict[str, Any] = {"name": cfg.name}
    out["actions"] = {
        "step": cfg.actions.step,
        "motors": list(cfg.actions.motors),
        "names": list(cfg.actions.names),
        "sigma": cfg.actions.sigma.tolist(),
    }
    out["effects"] = {"axes": list(cfg.effects.axes), "mu": cfg.effects.mu.tolist()}
    if cfg.effects.jacobian is not None:
        out["effects"]["jacobian"] = cfg.effects.jacobian.tolist()
        out["effects"]["reference"] = cfg.effects.reference.tolist()
    out["motors"] = {
        "lower": cfg.motors.lower,
        "upper": cfg.motors.upper,
        "initial": cfg.motors.initial.tolist(),
        "margin": cfg.motors.margin,
    }
    out["grasp"] = {
        "support": [cfg.actions.motors[j] for j in cfg.grasp.support],
        "floor": cfg.grasp.floor.tolist(),
    }
    if cfg.grasp.predictive:
        eff = cfg.grasp.margin_effect
        out["grasp"]["margin_effect"] = eff[:, 0].tolist() if eff.shape[1] == 1 else eff.tolist()
        out["grasp"]["margin_min"] = cfg.grasp.margin_min.tolist()
        out["grasp"]["margin_scale"] = cfg.grasp.margin_scale.tolist()
        out["grasp"]["margin_key"] = cfg.grasp.margin_key
    w = cfg.weights
    out["weights"] = {
        "pose": w.pose,
        "magnitude": w.magnitude,
        "limit": w.limit,
        "stability": w.stability,
        "switching": w.switching,
    }
    task: dict[str, Any] = {
        "initial_pose": cfg.task.initial_pose.tolist(),
        "threshold": cfg.task.threshold,
        "max_steps": cfg.task.max_steps,
        "Q": cfg.task.Q.tolist(),
    }
    if cfg.task.target is not None:
        task["target"] = cfg.task.target.tolist()
    out["task"] = task
    out["planner"] = {"horizon": cfg.horizon, "search": cfg.search}
    out["plant"] = {"kind": cfg.plant.kind, "effect_error": cfg.plant.effect_error, "noise_sd": cfg.plant.noise_sd}
    if cfg.plant.options:
        out["plant"]["options"] = dict(cfg.plant.options)
    return out


_COMMENTS = {
    "actions": "Finite action set: increment of action a = step * sigma[a] (degrees); one row per action, one column per motor.",
    "effects": "Action-effect table: predicted pose change of each action (degrees); one row per action, one column per axis.",
    "motors": "Motor-reference range, initial references and the margin c of the motor-limit penalty (degrees).",
    "grasp": "Grasp-margin penalty: closure floor (degrees) of each support motor; optionally a predictive margin (margin_effect per action, margin_min, margin_scale).",
    "weights": "Cost weights of eq. (4): pose error, action magnitude, motor limits, grasp margin, switching.",
    "task": "Start pose, stop threshold (degrees), step limit and pose-error weight Q.",
    "planner": "Prediction horizon H and search method (auto, exhaustive, branch_and_bound, dp).",
    "plant": "Simulated plant of eq. (3): kind, max proportional effect error, pose noise s.d. (degrees).",
}


def dump_config(cfg: Config) -> str:
    """The config as TOML text, with a comment per section."""
    data = config_to_dict(cfg)
    lines = [f"# postgrasp config. Edit and run: postgrasp simulate --config FILE --target ...", ""]
    lines.append(f"name = {_toml(data.pop('name'))}")
    for section, values in data.items():
        lines.append("")
        lines.append(f"# {_COMMENTS[section]}")
        lines.append(f"[{section}]")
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
            lines.append(f"[{section}.{key}]")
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
    raise TypeError(f"cannot write {value!r} as TOML")
