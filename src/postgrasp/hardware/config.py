"""The hand config: which motors, which pose source, the transmission, limits and rates.

A hand config is a TOML file with the sections ``[hand]``, ``[planner]``,
``[motors]`` with one ``[[motors.servo]]`` per planner motor, ``[pose_source]``,
``[safety]`` and ``[runtime]``.  Unknown sections and keys are errors; every
error is a :class:`~postgrasp.errors.ConfigError` naming the field, raised
before any port is opened (so a bad config never enables a motor).
``docs/hardware.md`` is the reference; ``examples/hand-emulated.toml`` a
complete example.

Transmission of servo ``i``: ``ticks = zero_ticks + direction * degrees / deg_per_tick``
(rounded), so ``zero_ticks`` is the position of reference 0°.  Degrees are the
planner's motor references; ticks exist only inside the motor back-end.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..problem import Config

__all__ = [
    "ServoSpec",
    "MotorsSpec",
    "PoseSourceSpec",
    "SafetySpec",
    "RuntimeSpec",
    "HandConfig",
    "load_hand_config",
    "loads_hand_config",
    "hand_config_from_dict",
    "BACKENDS",
    "POSE_SOURCES",
]

BACKENDS = ("dynamixel", "plant")
POSE_SOURCES = ("udp", "plant")
OPERATING_MODES = {"current_position": 5, "position": 3}
#: Position range of X-series servos in (single-turn) position and current-based position modes.
SERVO_TICK_RANGE = (0, 4095)

_SCHEMA: dict[str, tuple[str, ...]] = {
    "hand": ("name",),
    "planner": ("preset", "file", "config", "horizon", "search"),
    "motors": (
        "backend", "port", "baudrate", "protocol", "operating_mode", "current_limit_ma", "current_unit_ma",
        "retries", "reconnect_attempts", "reconnect_delay_ms", "latency_timer_ms", "servo",
    ),
    "servo": ("name", "id", "direction", "zero_ticks", "deg_per_tick", "min_ticks", "max_ticks"),
    "pose_source": ("kind", "host", "port", "max_age_ms", "max_jump_deg", "max_abs_deg"),
    "safety": (
        "watchdog_ms", "decision_deadline_ms", "max_deadline_misses", "torque_on_exit",
        "settle_tolerance_deg", "max_goal_resends",
    ),
    "runtime": ("wait", "period_ms", "settle_timeout_ms", "poll_ms", "target", "seed", "max_steps"),
}
_REQUIRED_SECTIONS = ("planner", "motors", "pose_source")


# ----------------------------------------------------------------------------- value checks


def _num(name: str, value: Any, *, positive=False, nonneg=False, integer=False, lo=None, hi=None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(name, value, "must be an integer" if integer else "must be a number")
    if integer and not isinstance(value, int):
        raise ConfigError(name, value, "must be an integer")
    if not math.isfinite(value):
        raise ConfigError(name, value, "must be finite")
    if positive and value <= 0:
        raise ConfigError(name, value, "must be > 0")
    if nonneg and value < 0:
        raise ConfigError(name, value, "must be >= 0")
    if lo is not None and value < lo:
        raise ConfigError(name, value, f"must be >= {lo}")
    if hi is not None and value > hi:
        raise ConfigError(name, value, f"must be <= {hi}")
    return value


def _str(name: str, value: Any, choices: tuple[str, ...] | None = None) -> str:
    if not isinstance(value, str):
        raise ConfigError(name, value, "must be a string")
    if choices is not None and value not in choices:
        raise ConfigError(name, value, f"unknown value (known: {', '.join(choices)})")
    return value


def _table(data: dict, name: str, dotted: str | None = None) -> dict:
    sec = data.get(name, {})
    dotted = dotted or name
    if not isinstance(sec, dict):
        raise ConfigError(dotted, sec, f"must be a table ([{dotted}])")
    known = _SCHEMA[name]
    for key in sec:
        if key not in known:
            raise ConfigError(f"{dotted}.{key}", sec[key], f"unknown key (known: {', '.join(known)})")
    return sec


# ----------------------------------------------------------------------------- the nouns


@dataclass(frozen=True)
class ServoSpec:
    """One servo and its transmission to a planner motor.

    Attributes
    ----------
    name : str
        The planner motor it drives (one of ``actions.motors``).
    id : int
        Bus ID, 0..252.
    direction : int
        +1 or -1: the sign of ticks per degree of motor reference.
    zero_ticks : float
        Servo position (ticks) of motor reference 0°.
    deg_per_tick : float
        Degrees of motor reference per tick (0.087890625 = 360/4096 for a direct drive).
    min_ticks, max_ticks : int
        The hand's allowed servo range, inside the servo's own range 0..4095;
        written to the servo's position limits, and every goal is clamped to it.
    """

    name: str
    id: int
    direction: int = 1
    zero_ticks: float = 0.0
    deg_per_tick: float = 360.0 / 4096
    min_ticks: int = SERVO_TICK_RANGE[0]
    max_ticks: int = SERVO_TICK_RANGE[1]

    def deg_to_ticks(self, deg: float) -> int:
        """Goal ticks of a reference in degrees, rounded and clamped to ``[min_ticks, max_ticks]``.

        Raises ValueError for a non-finite reference (there is no safe goal for it).
        """
        x = self.zero_ticks + self.direction * float(deg) / self.deg_per_tick
        if not math.isfinite(x):
            raise ValueError(f"reference {deg!r}° of servo {self.name!r} is not finite")
        x = min(max(x, self.min_ticks), self.max_ticks)
        t = int(round(x))
        return min(max(t, self.min_ticks), self.max_ticks)

    def ticks_to_deg(self, ticks: float) -> float:
        """Motor reference in degrees of a servo position in ticks."""
        return self.direction * (float(ticks) - self.zero_ticks) * self.deg_per_tick


@dataclass(frozen=True)
class MotorsSpec:
    """The motor backend and the bus.

    ``backend``: ``"dynamixel"`` (a real or emulated bus, pip extra ``dynamixel``)
    or ``"plant"`` (the planner config's simulated plant).  ``current_limit_ma``
    caps the current in current-based position mode; ``retries`` is the number
    of repeated transactions after a failed one, ``reconnect_attempts`` the
    number of port re-openings after the retries are spent.  ``latency_timer_ms``
    is the USB adapter's latency timer (FTDI default 16 ms; 1 ms after
    ``echo 1 > /sys/bus/usb-serial/devices/ttyUSB0/latency_timer``): the SDK's
    reply timeout is twice this plus 2 ms.
    """

    backend: str
    port: str = "/dev/ttyUSB0"
    baudrate: int = 1_000_000
    protocol: float = 2.0
    operating_mode: str = "current_position"
    current_limit_ma: float = 300.0
    current_unit_ma: float = 2.69
    retries: int = 2
    reconnect_attempts: int = 2
    reconnect_delay_ms: float = 50.0
    latency_timer_ms: float = 16.0
    servos: tuple[ServoSpec, ...] = ()


@dataclass(frozen=True)
class PoseSourceSpec:
    """Where poses come from and how they are checked.

    ``kind``: ``"udp"`` (JSON datagrams ``{"pose": [...], "stamp": unix_seconds}``
    on ``host:port``) or ``"plant"`` (the simulated plant, with ``backend = "plant"``).
    A reading older than ``max_age_ms`` or farther than ``max_jump_deg`` (any axis)
    from the last accepted one is rejected, as is any non-finite value and any
    angle beyond ``max_abs_deg``.
    """

    kind: str
    host: str = "127.0.0.1"
    port: int = 9870
    max_age_ms: float = 250.0
    max_jump_deg: float = 10.0
    max_abs_deg: float = 180.0


@dataclass(frozen=True)
class SafetySpec:
    """Safety limits; none of them can be switched off.

    ``watchdog_ms``: stop when no valid pose or no servo status arrived for this
    long.  ``decision_deadline_ms``: a plan that takes longer is not executed;
    ``max_deadline_misses`` consecutive misses stop the loop.  ``torque_on_exit``:
    ``"hold"`` (keep torque on, holding the last safe references) or ``"off"``.
    ``settle_tolerance_deg``: the motion is settled when every servo is this close
    to its goal.  ``max_goal_resends``: goals not seen on the servo are sent again
    this many times per step.
    """

    watchdog_ms: float = 500.0
    decision_deadline_ms: float = 200.0
    max_deadline_misses: int = 3
    torque_on_exit: str = "hold"
    settle_tolerance_deg: float = 1.0
    max_goal_resends: int = 3


@dataclass(frozen=True)
class RuntimeSpec:
    """Rates of the loop.

    ``wait``: ``"settle"`` (after a command, poll the servos until settled or
    ``settle_timeout_ms``) or ``"period"`` (a fixed ``period_ms`` per step).
    ``poll_ms``: the polling period while waiting.  ``target`` (pose, degrees),
    ``max_steps`` and ``seed`` (of a simulated plant) are optional.
    """

    wait: str = "settle"
    period_ms: float = 100.0
    settle_timeout_ms: float = 1000.0
    poll_ms: float = 5.0
    target: tuple[float, ...] | None = None
    seed: int = 0
    max_steps: int | None = None


@dataclass(frozen=True)
class HandConfig:
    """A complete, validated hand config.

    Attributes
    ----------
    name : str
    planner : Config
        The planning problem (preset, file or inline).
    motors : MotorsSpec
    pose_source : PoseSourceSpec
    safety : SafetySpec
    runtime : RuntimeSpec
    source : str
        Where the config came from.
    """

    name: str
    planner: Config
    motors: MotorsSpec
    pose_source: PoseSourceSpec
    safety: SafetySpec = field(default_factory=SafetySpec)
    runtime: RuntimeSpec = field(default_factory=RuntimeSpec)
    source: str = "<dict>"
    raw: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def servos(self) -> tuple[ServoSpec, ...]:
        """Servos in planner motor order."""
        return self.motors.servos

    def refs_to_ticks(self, refs) -> list[int]:
        """Goal ticks of motor references (degrees), in planner motor order."""
        return [s.deg_to_ticks(r) for s, r in zip(self.servos, np.asarray(refs, dtype=float))]

    def ticks_to_refs(self, ticks) -> np.ndarray:
        """Motor references (degrees) of servo positions (ticks)."""
        return np.array([s.ticks_to_deg(t) for s, t in zip(self.servos, ticks)], dtype=float)


# ----------------------------------------------------------------------------- loading


def load_hand_config(path: str | Path) -> HandConfig:
    """Read and validate a hand config file (see the module docstring)."""
    from ..io.config import read_text

    p = Path(path)
    return loads_hand_config(read_text(p), source=str(p), base=p.parent)


def loads_hand_config(text: str, source: str = "<string>", base: str | Path = ".") -> HandConfig:
    """Parse and validate a hand config from TOML text; ``base`` resolves ``planner.file``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("config", source, f"is not valid TOML ({exc})") from None
    return hand_config_from_dict(data, source=source, base=base)


def _planner(sec: dict, base: Path) -> Config:
    from ..io.config import config_from_dict, load_config
    from ..presets import preset

    given = [k for k in ("preset", "file", "config") if k in sec]
    if len(given) != 1:
        raise ConfigError("planner", sorted(sec), "needs exactly one of preset, file or config")
    key = given[0]
    if key == "preset":
        try:
            cfg = preset(_str("planner.preset", sec["preset"]))
        except ConfigError as exc:
            raise ConfigError("planner.preset", exc.value, exc.reason) from None
    elif key == "file":
        path = Path(_str("planner.file", sec["file"]))
        path = path if path.is_absolute() else base / path
        try:
            cfg = load_config(path)
        except ConfigError as exc:
            raise ConfigError(f"planner.file: {exc.field}", exc.value, exc.reason) from None
    else:
        if not isinstance(sec["config"], dict):
            raise ConfigError("planner.config", sec["config"], "must be a table ([planner.config])")
        try:
            cfg = config_from_dict(sec["config"])
        except ConfigError as exc:
            raise ConfigError(f"planner.config.{exc.field}", exc.value, exc.reason) from None
    changes = {}
    if "horizon" in sec:
        changes["horizon"] = sec["horizon"]
    if "search" in sec:
        changes["search"] = sec["search"]
    if changes:
        try:
            cfg = cfg.replace(**changes)
        except ConfigError as exc:
            raise ConfigError(exc.field, exc.value, exc.reason) from None
    return cfg


def _servos(raw: Any, cfg: Config) -> tuple[ServoSpec, ...]:
    if not isinstance(raw, list) or not raw:
        raise ConfigError("motors.servo", raw, "needs one [[motors.servo]] table per planner motor")
    names = cfg.actions.motors
    by_name: dict[str, ServoSpec] = {}
    ids: dict[int, int] = {}
    lo_mod, hi_mod = SERVO_TICK_RANGE
    for i, item in enumerate(raw):
        f = f"motors.servo[{i}]"
        if not isinstance(item, dict):
            raise ConfigError(f, item, "must be a table")
        sec = _table({"servo": item}, "servo", f)
        for key in ("name", "id", "zero_ticks"):
            if key not in sec:
                raise ConfigError(f"{f}.{key}", None, "is required")
        name = _str(f"{f}.name", sec["name"])
        if name not in names:
            raise ConfigError(f"{f}.name", name, f"is not a planner motor (known: {', '.join(names)})")
        if name in by_name:
            raise ConfigError(f"{f}.name", name, "names a motor that already has a servo")
        sid = int(_num(f"{f}.id", sec["id"], integer=True, lo=0, hi=252))
        if sid in ids:
            raise ConfigError(f"{f}.id", sid, f"duplicate motor ID (also motors.servo[{ids[sid]}].id)")
        ids[sid] = i
        direction = sec.get("direction", 1)
        if direction not in (1, -1) or isinstance(direction, bool):
            raise ConfigError(f"{f}.direction", direction, "must be 1 or -1")
        zero = float(_num(f"{f}.zero_ticks", sec["zero_ticks"]))
        dpt = float(_num(f"{f}.deg_per_tick", sec.get("deg_per_tick", 360.0 / 4096), positive=True))
        mn = int(_num(f"{f}.min_ticks", sec.get("min_ticks", lo_mod), integer=True))
        mx = int(_num(f"{f}.max_ticks", sec.get("max_ticks", hi_mod), integer=True))
        if not lo_mod <= mn <= hi_mod:
            raise ConfigError(f"{f}.min_ticks", mn, f"is outside the servo's range {lo_mod}..{hi_mod}")
        if not lo_mod <= mx <= hi_mod:
            raise ConfigError(f"{f}.max_ticks", mx, f"is outside the servo's range {lo_mod}..{hi_mod}")
        if mn >= mx:
            raise ConfigError(f"{f}.max_ticks", mx, f"must be greater than min_ticks = {mn}")
        spec = ServoSpec(name, sid, int(direction), zero, dpt, mn, mx)
        # The planner's whole reference range must be reachable inside the allowed ticks.
        for end, deg in (("lower", cfg.motors.lower), ("upper", cfg.motors.upper)):
            t = zero + direction * deg / dpt
            if not mn - 0.5 <= t <= mx + 0.5:
                raise ConfigError(
                    f"planner.motors.{end}",
                    deg,
                    f"maps to {t:.0f} ticks on servo {name!r} (id {sid}), outside its range "
                    f"[{mn}, {mx}] (check {f}.zero_ticks, direction, deg_per_tick)",
                )
        by_name[name] = spec
    missing = [n for n in names if n not in by_name]
    if missing:
        raise ConfigError("motors.servo", [s.get("name") for s in raw if isinstance(s, dict)],
                          f"has no servo for motor(s) {', '.join(missing)}")
    return tuple(by_name[n] for n in names)


def hand_config_from_dict(data: dict, source: str = "<dict>", base: str | Path = ".") -> HandConfig:
    """Build a validated :class:`HandConfig` from a parsed TOML document."""
    if not isinstance(data, dict):
        raise ConfigError("config", data, "must be a table")
    sections = tuple(k for k in _SCHEMA if k != "servo")
    for key in data:
        if key not in sections:
            raise ConfigError(key, data[key], f"unknown section (known: {', '.join(sections)})")
    for key in _REQUIRED_SECTIONS:
        if key not in data:
            raise ConfigError(key, None, f"is required (a [{key}] section)")
    base = Path(base)
    hand = _table(data, "hand")
    name = _str("hand.name", hand.get("name", "hand"))
    cfg = _planner(_table(data, "planner"), base)

    m = _table(data, "motors")
    if "backend" not in m:
        raise ConfigError("motors.backend", None, f"is required (one of {', '.join(BACKENDS)})")
    backend = _str("motors.backend", m["backend"], BACKENDS)
    servos = _servos(m.get("servo"), cfg) if backend == "dynamixel" else ()
    if backend == "plant" and "servo" in m:
        servos = _servos(m["servo"], cfg)
    protocol = m.get("protocol", 2.0)
    if protocol != 2.0 or isinstance(protocol, bool):
        raise ConfigError("motors.protocol", protocol, "only Protocol 2.0 is supported")
    motors = MotorsSpec(
        backend=backend,
        port=_str("motors.port", m.get("port", "/dev/ttyUSB0")),
        baudrate=int(_num("motors.baudrate", m.get("baudrate", 1_000_000), integer=True, positive=True)),
        protocol=2.0,
        operating_mode=_str("motors.operating_mode", m.get("operating_mode", "current_position"),
                            tuple(OPERATING_MODES)),
        current_limit_ma=float(_num("motors.current_limit_ma", m.get("current_limit_ma", 300.0), positive=True)),
        current_unit_ma=float(_num("motors.current_unit_ma", m.get("current_unit_ma", 2.69), positive=True)),
        retries=int(_num("motors.retries", m.get("retries", 2), integer=True, lo=0, hi=20)),
        reconnect_attempts=int(_num("motors.reconnect_attempts", m.get("reconnect_attempts", 2),
                                    integer=True, lo=0, hi=20)),
        reconnect_delay_ms=float(_num("motors.reconnect_delay_ms", m.get("reconnect_delay_ms", 50.0), nonneg=True)),
        latency_timer_ms=float(_num("motors.latency_timer_ms", m.get("latency_timer_ms", 16.0),
                                    positive=True, hi=1000)),
        servos=servos,
    )

    ps = _table(data, "pose_source")
    if "kind" not in ps:
        raise ConfigError("pose_source.kind", None, f"is required (one of {', '.join(POSE_SOURCES)})")
    kind = _str("pose_source.kind", ps["kind"], POSE_SOURCES)
    host = _str("pose_source.host", ps.get("host", "127.0.0.1"))
    pose_source = PoseSourceSpec(
        kind=kind,
        host=host,
        port=int(_num("pose_source.port", ps.get("port", 9870), integer=True, lo=0, hi=65535)),
        max_age_ms=float(_num("pose_source.max_age_ms", ps.get("max_age_ms", 250.0), positive=True)),
        max_jump_deg=float(_num("pose_source.max_jump_deg", ps.get("max_jump_deg", 10.0), positive=True)),
        max_abs_deg=float(_num("pose_source.max_abs_deg", ps.get("max_abs_deg", 180.0), positive=True)),
    )
    if kind == "plant" and backend != "plant":
        raise ConfigError("pose_source.kind", kind, 'a plant pose source needs motors.backend = "plant"')

    s = _table(data, "safety")
    safety = SafetySpec(
        watchdog_ms=float(_num("safety.watchdog_ms", s.get("watchdog_ms", 500.0), positive=True)),
        decision_deadline_ms=float(_num("safety.decision_deadline_ms", s.get("decision_deadline_ms", 200.0),
                                        positive=True)),
        max_deadline_misses=int(_num("safety.max_deadline_misses", s.get("max_deadline_misses", 3),
                                     integer=True, lo=1)),
        torque_on_exit=_str("safety.torque_on_exit", s.get("torque_on_exit", "hold"), ("hold", "off")),
        settle_tolerance_deg=float(_num("safety.settle_tolerance_deg", s.get("settle_tolerance_deg", 1.0),
                                        positive=True)),
        max_goal_resends=int(_num("safety.max_goal_resends", s.get("max_goal_resends", 3), integer=True, lo=0, hi=20)),
    )

    r = _table(data, "runtime")
    target = r.get("target")
    if target is not None:
        from ..problem import check_pose

        target = tuple(float(v) for v in check_pose("runtime.target", target, cfg.n_axes))
    max_steps = r.get("max_steps")
    if max_steps is not None:
        max_steps = int(_num("runtime.max_steps", max_steps, integer=True, lo=0))
    runtime = RuntimeSpec(
        wait=_str("runtime.wait", r.get("wait", "settle"), ("settle", "period")),
        period_ms=float(_num("runtime.period_ms", r.get("period_ms", 100.0), positive=True)),
        settle_timeout_ms=float(_num("runtime.settle_timeout_ms", r.get("settle_timeout_ms", 1000.0), positive=True)),
        poll_ms=float(_num("runtime.poll_ms", r.get("poll_ms", 5.0), positive=True)),
        target=target,
        seed=int(_num("runtime.seed", r.get("seed", 0), integer=True, lo=0)),
        max_steps=max_steps,
    )
    if safety.watchdog_ms <= runtime.poll_ms:
        raise ConfigError("safety.watchdog_ms", safety.watchdog_ms,
                          f"must exceed runtime.poll_ms = {runtime.poll_ms:g}")
    return HandConfig(name, cfg, motors, pose_source, safety, runtime, source, raw=data)
