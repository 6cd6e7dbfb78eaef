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

One file (over 400 lines) because it is one thing: the hand config's specs and
their loader, each key's default read from its spec's field.
"""

from __future__ import annotations

import math
import socket
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, InputError
from ..problem import Config
from ..io.config import PLANNER_KEYS, config_from_dict, load_config, read_text
from ..io.config import check_kind  # a planner config given as a hand config: one line, not "unknown section"
from ..presets import preset
from .pose import default_senders, load_key, parse_sender
from ..validation import MAX_STEPS, defaults, document, keys, number, parse_toml, pose, section, string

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
    "BAUD_RATES",
    "SAFETY_BOUNDS",
]

BACKENDS = ("dynamixel", "plant")
POSE_SOURCES = ("udp", "plant", "camera")
OPERATING_MODES = {"current_position": 5, "position": 3}
#: Position range of X-series servos in (single-turn) position and current-based position modes.
SERVO_TICK_RANGE = (0, 4095)

_REQUIRED_SECTIONS = ("planner", "motors", "pose_source")

#: Baud rates of X-series servos (Protocol 2.0, Baud Rate (8) = 0..7) that dynamixel-sdk's PortHandler can open;
#: 4.5M (value 7) and 10.5M (value 8 on some models) are servo rates the SDK refuses (a custom rate).
BAUD_RATES = (9600, 57600, 115200, 1_000_000, 2_000_000, 3_000_000, 4_000_000)
SDK_REFUSED_BAUD_RATES = (4_500_000, 10_500_000)


@dataclass(frozen=True)
class Bound:
    """The documented maximum (inclusive) of a safety knob, and why it is there."""

    hi: float
    why: str


#: Every safety knob's maximum, in one place: the loader checks each one (:class:`_Section`), and
#: ``docs/hardware.md`` ("Hand config reference") quotes them.  Beyond it a check would be off in effect.
SAFETY_BOUNDS: dict[str, Bound] = {
    "motors.current_limit_ma": Bound(3209.0, "the XM430-W350's Current Limit (38) maximum, 1193 x 2.69 mA"),
    "pose_source.max_age_ms": Bound(5000.0, "a pose older than the longest watchdog does not describe the hand now"),
    "pose_source.max_jump_deg": Bound(45.0, "one step moves the pose a few degrees; a wider check passes any jump"),
    "pose_source.max_abs_deg": Bound(360.0, "an angle beyond a full turn is no pose"),
    "safety.watchdog_ms": Bound(5000.0, "a hand unwatched for more than 5 s is not watched"),
    "safety.decision_deadline_ms": Bound(10_000.0, "a plan later than 10 s is for a state long gone"),
    "safety.max_deadline_misses": Bound(100, "more consecutive misses is a planner that cannot keep up"),
    "safety.settle_tolerance_deg": Bound(10.0, "wider, the settle and start-range checks pass motions barely begun"),
    "safety.max_goal_resends": Bound(20, "a goal lost more often is a bus to stop on"),
    "runtime.settle_timeout_ms": Bound(30_000.0, "a motion not settled in 30 s is stuck"),
    "runtime.period_ms": Bound(10_000.0, "a loop slower than one step per 10 s leaves the hand unattended"),
    "runtime.poll_ms": Bound(1000.0, "servos polled less often than once a second are not watched"),
}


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

        Raises InputError (a ValueError) for a non-finite reference (there is no safe goal for it).
        """
        x = self.zero_ticks + self.direction * float(deg) / self.deg_per_tick
        if not math.isfinite(x):
            raise InputError("deg", deg, f"reference of servo {self.name!r} is not finite")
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
    servos: tuple[ServoSpec, ...] = field(default=(), metadata={"key": "servo"})


@dataclass(frozen=True)
class PoseSourceSpec:
    """Where poses come from and how they are checked.

    ``kind``: ``"udp"`` (JSON datagrams ``{"pose": [...], "stamp": unix_seconds}``
    on ``host:port``), ``"plant"`` (the simulated plant, with ``backend = "plant"``) or
    ``"camera"`` (frames of ``camera``: a camera index, a video file or a folder of images,
    through the marker tracker with the ``intrinsics`` file, the marker ``layout`` file (empty:
    the default layout) and the bound ``max_reprojection_px``; paths relative to the hand config;
    pip extra ``vision``).  A reading older than ``max_age_ms`` or farther than ``max_jump_deg``
    (any axis) from the last accepted one is rejected, as is any non-finite value, any
    angle beyond ``max_abs_deg`` and any stamp not later than the last accepted one; a reading
    older than ``max_age_ms`` is not planned on either.  UDP only: ``senders`` are the allowed
    senders, ``"host"`` or ``"host:port"`` (empty: the listening ``host``, loopback when it is
    ``0.0.0.0``); ``key_file`` (relative to the hand config) holds a shared key, and then every
    datagram must carry its HMAC-SHA256 (:mod:`~postgrasp.hardware.pose`).
    """

    kind: str
    host: str = "127.0.0.1"
    port: int = 9870
    senders: tuple[str, ...] = ()
    key_file: str = ""
    max_age_ms: float = 250.0
    max_jump_deg: float = 10.0
    max_abs_deg: float = 180.0
    camera: str = "0"
    intrinsics: str = ""
    layout: str = ""
    max_reprojection_px: float = 1.0
    confirm_frames: int = 3  # camera: consistent frames in a row that confirm a jump (issue #19; 0 = never)

    @property
    def allowed_senders(self) -> tuple[str, ...]:
        """``senders``, or the default: the listening host (loopback when it is a wildcard)."""
        return self.senders or default_senders(self.host)


@dataclass(frozen=True)
class SafetySpec:
    """Safety limits; none of them can be switched off.

    ``watchdog_ms``: stop when no valid pose or no servo status arrived for this
    long.  ``decision_deadline_ms``: the planner's deadline; a search stopped by
    it returns its best sequence, which is executed (logged with its gap);
    ``max_deadline_misses`` consecutive misses (no feasible sequence in time,
    or a late plan from a search that cannot stop) stop the loop.  ``torque_on_exit``:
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

#: The sections of a hand config and their keys: the fields of the spec each one builds
#: (``[planner]``: where the planning problem comes from, and the planner config's own keys).
_SCHEMA: dict[str, tuple[str, ...]] = {
    "hand": ("name",),
    "planner": ("preset", "file", "config", "online", *PLANNER_KEYS),
    "motors": keys(MotorsSpec),
    "servo": keys(ServoSpec),
    "pose_source": keys(PoseSourceSpec),
    "safety": keys(SafetySpec),
    "runtime": keys(RuntimeSpec),
}
#: Keys a [[motors.servo]] table must give although its spec has a default (the calibration).
_SERVO_REQUIRED = ("name", "id", "zero_ticks")


def _table(data: dict, name: str, dotted: str | None = None) -> dict:
    return section(data, name, _SCHEMA[name], dotted=dotted)


class _Section:
    """A section's checked values: ``sec(key, ...)`` is the given value, else the spec's default, checked.

    A key with a maximum in :data:`SAFETY_BOUNDS` is checked against it too (the reason in the error).
    """

    def __init__(self, sec: dict, spec: type, dotted: str):
        self.sec = sec
        self.defaults = defaults(spec)
        self.dotted = dotted

    def value(self, key: str) -> Any:
        return self.sec[key] if key in self.sec else self.defaults[key]

    def __call__(self, key: str, **rule: Any) -> Any:
        """The value of ``key`` checked by :func:`~postgrasp.validation.number` with ``rule`` (and its bound)."""
        name = f"{self.dotted}.{key}"
        value = number(name, self.value(key), **rule)
        bound = SAFETY_BOUNDS.get(name)
        if bound is not None and value > bound.hi:
            raise ConfigError(name, value, f"must be <= {bound.hi:g} ({bound.why})")
        return value

    def string(self, key: str, known: tuple[str, ...] | None = None) -> str:
        return string(f"{self.dotted}.{key}", self.value(key), known)


def load_hand_config(path: str | Path) -> HandConfig:
    """Read and validate a hand config file (see the module docstring)."""
    p = Path(path)
    return loads_hand_config(read_text(p), source=str(p), base=p.parent)


def loads_hand_config(text: str, source: str = "<string>", base: str | Path = ".") -> HandConfig:
    """Parse and validate a hand config from TOML text; ``base`` resolves ``planner.file``."""
    data = parse_toml(text, source)
    check_kind(data, "hand", source)
    return hand_config_from_dict(data, source=source, base=base)


def _planner(sec: dict, base: Path) -> Config:
    given = [k for k in ("preset", "file", "config") if k in sec]
    if len(given) != 1:
        raise ConfigError("planner", sorted(sec), "needs exactly one of preset, file or config")
    key = given[0]
    if key == "preset":
        try:
            cfg = preset(string("planner.preset", sec["preset"]))
        except ConfigError as exc:
            raise ConfigError("planner.preset", exc.value, exc.reason) from None
    elif key == "file":
        path = Path(string("planner.file", sec["file"]))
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
    changes = {k: sec[k] for k in PLANNER_KEYS if k in sec}
    if "online" in sec:  # the learner's method; its parameters stay the planner config's [online]
        changes["online"] = _online(cfg, sec["online"])
    if changes:
        try:
            cfg = cfg.replace(**changes)
        except ConfigError as exc:
            raise ConfigError(exc.field, exc.value, exc.reason) from None
    return cfg


def _online(cfg: Config, method: Any):
    from dataclasses import replace

    try:
        return replace(cfg.online, method=method)
    except ConfigError as exc:
        raise ConfigError("planner.online", exc.value, exc.reason) from None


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
        sec = section({"servo": item}, "servo", _SCHEMA["servo"], dotted=f, required=_SERVO_REQUIRED)
        v = _Section(sec, ServoSpec, f)
        name = v.string("name")
        if name not in names:
            raise ConfigError(f"{f}.name", name, f"is not a planner motor (known: {', '.join(names)})")
        if name in by_name:
            raise ConfigError(f"{f}.name", name, "names a motor that already has a servo")
        sid = v("id", integer=True, lo=0, hi=252)
        if sid in ids:
            raise ConfigError(f"{f}.id", sid, f"duplicate motor ID (also motors.servo[{ids[sid]}].id)")
        ids[sid] = i
        direction = v.value("direction")
        if direction not in (1, -1) or isinstance(direction, bool):
            raise ConfigError(f"{f}.direction", direction, "must be 1 or -1")
        zero = v("zero_ticks")
        dpt = v("deg_per_tick", positive=True)
        mn = v("min_ticks", integer=True)
        mx = v("max_ticks", integer=True)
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


def _udp_keys(v: _Section, base: Path) -> dict:
    """``senders`` (each resolved to ``"ip"`` / ``"ip:port"``) and ``key_file`` (resolved against ``base``,
    read and checked now) of ``[pose_source]``."""
    senders = v.value("senders")
    if not isinstance(senders, (list, tuple)) or (not senders and "senders" in v.sec):
        raise ConfigError("pose_source.senders", senders, 'must be a non-empty list of "host" or "host:port"')
    key_file = v.string("key_file")
    if key_file:
        key_file = str(Path(key_file) if Path(key_file).is_absolute() else base / key_file)
        load_key(key_file)
    return {"senders": tuple(parse_sender(s) for s in senders), "key_file": key_file}


def _camera_keys(v: _Section, kind: str, base: Path) -> dict:
    """The camera keys of ``[pose_source]``, paths resolved against ``base``; the files read (and checked)
    now, before any port is opened, when ``kind = "camera"``."""
    out = {"camera": v.string("camera"), "intrinsics": v.string("intrinsics"), "layout": v.string("layout"),
           "max_reprojection_px": v("max_reprojection_px", positive=True),
           "confirm_frames": v("confirm_frames", integer=True, lo=0, hi=1000)}
    for key in ("intrinsics", "layout"):
        if out[key] and not Path(out[key]).is_absolute():
            out[key] = str(base / out[key])
    cam = out["camera"]
    if cam and not cam.isdigit() and not Path(cam).is_absolute():
        out["camera"] = str(base / cam)
    if kind == "camera":
        if not out["intrinsics"]:
            raise ConfigError("pose_source.intrinsics", None, 'is required with kind = "camera" (postgrasp camera calibrate)')
        from ..vision.camera import Intrinsics
        from ..vision.markers import MarkerLayout

        Intrinsics.load(out["intrinsics"], "pose_source.intrinsics")
        if out["layout"]:
            MarkerLayout.load(out["layout"])
    return out


def _port(port: str) -> str:
    if not port.strip():
        raise ConfigError("motors.port", port, "must name the serial port (e.g. /dev/ttyUSB0)")
    return port


def _baudrate(rate: int) -> int:
    if rate in SDK_REFUSED_BAUD_RATES:
        raise ConfigError("motors.baudrate", rate, "the servos support it, but dynamixel-sdk cannot open a port at "
                                                   f"it (a custom rate); use one of {_rates()}")
    if rate not in BAUD_RATES:
        raise ConfigError("motors.baudrate", rate, f"is not a baud rate of the servos (one of {_rates()})")
    return rate


#: Hosts that bind the pose port on every interface: accepted with a warning on stderr.
WILDCARD_HOSTS = ("0.0.0.0", "::", "")


def _host(host: str, kind: str) -> str:
    """``pose_source.host`` of a UDP source: it must resolve (now, before any port is opened); a wildcard warns."""
    if kind != "udp":
        return host
    if host in WILDCARD_HOSTS:
        print(f"postgrasp: warning: pose_source.host = {host!r} binds the pose port on every network interface "
              "(only pose_source.senders are heard, default loopback); bind the tracker's interface instead",
              file=sys.stderr)
        return host
    try:
        socket.getaddrinfo(host, None, type=socket.SOCK_DGRAM)
    except (OSError, UnicodeError) as exc:
        raise ConfigError("pose_source.host", host, f"does not resolve ({exc})") from None
    return host


def _rates() -> str:
    return ", ".join(f"{r:,}" for r in BAUD_RATES)


def hand_config_from_dict(data: dict, source: str = "<dict>", base: str | Path = ".") -> HandConfig:
    """Build a validated :class:`HandConfig` from a parsed TOML document.

    A missing key takes the default of its spec's dataclass field.
    """
    document(data, tuple(k for k in _SCHEMA if k != "servo"))
    for key in _REQUIRED_SECTIONS:
        if key not in data:
            raise ConfigError(key, None, f"is required (a [{key}] section)")
    base = Path(base)
    hand = _table(data, "hand")
    name = string("hand.name", hand.get("name", "hand"))
    cfg = _planner(_table(data, "planner"), base)

    m = _table(data, "motors")
    if "backend" not in m:
        raise ConfigError("motors.backend", None, f"is required (one of {', '.join(BACKENDS)})")
    backend = string("motors.backend", m["backend"], BACKENDS)
    servos = _servos(m.get("servo"), cfg) if backend == "dynamixel" else ()
    if backend == "plant" and "servo" in m:
        servos = _servos(m["servo"], cfg)
    v = _Section(m, MotorsSpec, "motors")
    protocol = v.value("protocol")
    if protocol != MotorsSpec.protocol or isinstance(protocol, bool):
        raise ConfigError("motors.protocol", protocol, "only Protocol 2.0 is supported")
    motors = MotorsSpec(
        backend=backend,
        port=_port(v.string("port")),
        baudrate=_baudrate(v("baudrate", integer=True, positive=True)),
        protocol=MotorsSpec.protocol,
        operating_mode=v.string("operating_mode", tuple(OPERATING_MODES)),
        current_limit_ma=v("current_limit_ma", positive=True),
        current_unit_ma=v("current_unit_ma", positive=True),
        retries=v("retries", integer=True, lo=0, hi=20),
        reconnect_attempts=v("reconnect_attempts", integer=True, lo=0, hi=20),
        reconnect_delay_ms=v("reconnect_delay_ms", nonneg=True),
        latency_timer_ms=v("latency_timer_ms", positive=True, hi=1000),
        servos=servos,
    )

    ps = _table(data, "pose_source")
    if "kind" not in ps:
        raise ConfigError("pose_source.kind", None, f"is required (one of {', '.join(POSE_SOURCES)})")
    v = _Section(ps, PoseSourceSpec, "pose_source")
    kind = v.string("kind", POSE_SOURCES)
    pose_source = PoseSourceSpec(
        kind=kind,
        host=_host(v.string("host"), kind),
        port=v("port", integer=True, lo=0, hi=65535),
        max_age_ms=v("max_age_ms", positive=True),
        max_jump_deg=v("max_jump_deg", positive=True),
        max_abs_deg=v("max_abs_deg", positive=True),
        **_udp_keys(v, base),
        **_camera_keys(v, kind, base),
    )
    if kind == "plant" and backend != "plant":
        raise ConfigError("pose_source.kind", kind, 'a plant pose source needs motors.backend = "plant"')

    v = _Section(_table(data, "safety"), SafetySpec, "safety")
    safety = SafetySpec(
        watchdog_ms=v("watchdog_ms", positive=True),
        decision_deadline_ms=v("decision_deadline_ms", positive=True),
        max_deadline_misses=v("max_deadline_misses", integer=True, lo=1),
        torque_on_exit=v.string("torque_on_exit", ("hold", "off")),
        settle_tolerance_deg=v("settle_tolerance_deg", positive=True),
        max_goal_resends=v("max_goal_resends", integer=True, lo=0),
    )

    r = _table(data, "runtime")
    v = _Section(r, RuntimeSpec, "runtime")
    target = r.get("target")
    if target is not None:
        target = tuple(float(x) for x in pose("runtime.target", target, cfg.n_axes))
    max_steps = r.get("max_steps")
    if max_steps is not None:
        max_steps = v("max_steps", integer=True, lo=0, hi=MAX_STEPS)
    runtime = RuntimeSpec(
        wait=v.string("wait", ("settle", "period")),
        period_ms=v("period_ms", positive=True),
        settle_timeout_ms=v("settle_timeout_ms", positive=True),
        poll_ms=v("poll_ms", positive=True),
        target=target,
        seed=v("seed", integer=True, lo=0),
        max_steps=max_steps,
    )
    if safety.watchdog_ms <= runtime.poll_ms:
        raise ConfigError("safety.watchdog_ms", safety.watchdog_ms,
                          f"must exceed runtime.poll_ms = {runtime.poll_ms:g}")
    return HandConfig(name, cfg, motors, pose_source, safety, runtime, source, raw=data)
