"""The hand's parameters and its MJCF (pure Python: no MuJoCo import here).

Frame: the palm is fixed, palm up; world z is the palm normal (gravity −z),
x runs along the row of fingers (index at −x, pinky at +x), y runs from the
thumb (−y) to the fingers (+y).  The object is pinched above the palm between
the tip of a strong, curled thumb (pressing the −y face on a slant: it tilts
the object) and, opposite it at x = 0, the tip of the middle finger,
curled like the thumb over the +y face (pulling it flexes the +y side down:
thumb and middle are an antagonistic pair for the tilt).  Index, ring and
pinky are leaning "paddles" pressing the +y face with a pre-stretched tendon
(with almost no torsional friction the object turns in the palm plane about
the thumb-middle pair, and the index turns it).  The first hand (v1: four
upright paddles, one thumb) is examples/mujoco-hand-v1.toml.  docs/mujoco.md
explains the design study and what did not work.

Units: SI (metres, kilograms, newtons, seconds) for lengths, masses and
stiffnesses, which are physical constants of the model; **degrees** for every
angle (joint rest angles, joint ranges, motor references).  Stiffnesses of
joints are in N·m/rad and damping in N·m·s/rad, as in MuJoCo.

The transmission of eq. (1) for finger i,

    l_i = r_i θ_i − A_i · q_i − l0_i,

is a MuJoCo fixed tendon of length A_i · q_i (q_i = flexion joints MCP, PIP,
DIP) driven by a unilateral elastic actuator whose force (the tendon tension)
is T_i = k_i · max(0, l_i): the motor spool (radius r_i) reels in r_i θ_i,
the joints' flexion pays out A_i · q_i, and only a stretched tendon pulls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ...errors import ConfigError

__all__ = ["HandParams", "FINGERS", "build_mjcf"]

FINGERS = ("thumb", "index", "middle", "ring", "pinky")


def _f5(*v: float) -> tuple[float, ...]:
    return tuple(float(x) for x in v)


@dataclass(frozen=True)
class HandParams:
    """Every parameter of the hand, the object, the contacts and the solver.

    Per-finger entries are in the order thumb, index, middle, ring, pinky.
    Per-joint entries are (MCP, PIP, DIP).  Each field can be set in a
    config file's ``[plant.options]`` table under its own name.
    """

    # --- palm (fixed, palm up); full sizes x, y, z in m
    palm_size: tuple[float, ...] = (0.11, 0.18, 0.02)
    # --- finger bases on the palm's top face: x and y of each base (m)
    base_x: tuple[float, ...] = _f5(0.0, -0.033, 0.010, 0.021, 0.038)  # v3: middle at x = +10 mm (v2: 0)
    base_y: tuple[float, ...] = _f5(-0.078, 0.062, 0.078, 0.062, 0.062)
    # --- links: lengths (proximal, middle, distal) per finger (m), radius, mass of each link
    link_lengths: tuple[tuple[float, ...], ...] = (
        (0.040, 0.030, 0.018),
        (0.035, 0.025, 0.015),
        (0.040, 0.030, 0.018),
        (0.035, 0.025, 0.015),
        (0.035, 0.025, 0.015),
    )
    link_radius: tuple[float, ...] = _f5(0.011, 0.008, 0.011, 0.008, 0.008)
    link_mass: float = 0.012
    # --- flexion joints: spring stiffness (N·m/rad), rest angle (deg), damping, range (deg)
    flex_stiffness: tuple[tuple[float, ...], ...] = ((0.02, 0.3, 0.3), (0.05, 0.3, 0.3), (0.02, 0.3, 0.3),
                                                     (0.05, 0.3, 0.3), (0.05, 0.3, 0.3))
    flex_rest: tuple[tuple[float, ...], ...] = ((-5.0, 35.0, 25.0), (-8.0, 0.0, 0.0), (-5.0, 35.0, 25.0),
                                                (-8.0, 0.0, 0.0), (-8.0, 0.0, 0.0))
    flex_damping: float = 0.004
    flex_range: tuple[float, ...] = (-20.0, 100.0)
    # --- passive abduction joint at each finger base: stiffness (N·m/rad), damping, range (deg)
    abduction_stiffness: tuple[float, ...] = _f5(0.3, 0.05, 0.3, 0.05, 0.05)
    abduction_damping: float = 0.004
    abduction_range: float = 20.0
    # --- transmission, eq. (1): spool radius r_i (m), coupling A_i (m, per joint), offset l0_i (m),
    #     tendon stiffness k_i (N/m)
    spool_radius: tuple[float, ...] = _f5(0.005, 0.005, 0.005, 0.005, 0.005)
    coupling: tuple[tuple[float, ...], ...] = (
        (0.012, 0.006, 0.003),
        (0.012, 0.006, 0.003),
        (0.012, 0.006, 0.003),
        (0.012, 0.006, 0.003),
        (0.012, 0.006, 0.003),
    )
    # optional tendon moment arm at the abduction joint (m; sign = direction; 0 = not routed there):
    # pulling the tendon then also turns the finger about its base's y axis
    abduction_coupling: tuple[float, ...] = _f5(0.0, 0.0, 0.0, 0.0, 0.0)
    # v3: softer index, ring and pinky tendons with more pre-stretch (the same force at the grasp, 2.5x the
    # travel; v2: 1000 N/m, -5 mm)
    tendon_offset: tuple[float, ...] = _f5(-0.0078, -0.0088, -0.0078, -0.0088, -0.0088)
    tendon_stiffness: tuple[float, ...] = _f5(1200.0, 400.0, 1200.0, 400.0, 400.0)
    # --- object: "box" (full sizes x, y, z) or "cylinder" (diameter, -, height; axis z), mass (kg),
    #     initial centre (m)
    object_shape: str = "box"
    object_size: tuple[float, ...] = (0.08, 0.05, 0.04)
    object_mass: float = 0.04
    object_pos: tuple[float, ...] = (0.0, 0.0, 0.07)
    # --- contacts and solver
    friction: tuple[float, ...] = (1.0, 0.0005, 0.0001)
    condim: int = 4
    cone: str = "elliptic"
    noslip_iterations: int = 60
    impratio: float = 10.0
    noslip_tolerance: float = 1e-8
    solver_iterations: int = 50
    timestep: float = 0.001
    solref: tuple[float, ...] = (0.004, 1.0)
    solimp: tuple[float, ...] = (0.95, 0.99, 0.001)
    gravity: float = 9.81
    # --- motor references (deg): the closing reference at reset (the planner's m0 overrides it)
    close_time: float = 0.3
    # --- action execution: ramp time, settle windows and test (s, s, deg), minimum and maximum settle (s)
    ramp_time: float = 0.08
    settle_window: float = 0.04
    settle_tol: float = 0.002
    settle_min: float = 0.04
    settle_max: float = 1.0
    # --- how many consecutive windows must each change by less than settle_tol (1: the first quiet window
    #     ends the settle; more: a slow oscillation turning inside one window is not taken for rest)
    settle_windows: int = 3  # v3 (v1, v2: 1)
    # --- whether links of different fingers collide with each other (the first hand's did; they never
    #     touched in its workspace, but the opposed-middle hand's ring and middle would)
    finger_collisions: bool = False
    # --- grasp loss: the object is dropped when it moves this far from its reference (m)
    drop_distance: float = 0.02

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_options(cls, options: dict[str, Any]) -> "HandParams":
        """Parameters from a ``[plant.options]`` table; every key is checked.

        Raises
        ------
        ConfigError
            ``plant.options.<key>`` for an unknown key or a bad value.
        """
        known = {f.name: f for f in fields(cls)}
        base = cls()
        changes: dict[str, Any] = {}
        for key, value in options.items():
            if key not in known:
                raise ConfigError(f"plant.options.{key}", value, "unknown MuJoCo hand option (see docs/mujoco.md)")
            changes[key] = _coerce(key, value, getattr(base, key))
        out = cls(**{**{f: getattr(base, f) for f in known}, **changes})
        out.validate()
        return out

    def validate(self) -> None:
        """Check shapes and signs; raise ConfigError naming ``plant.options.<field>``."""
        def bad(name: str, reason: str) -> None:
            raise ConfigError(f"plant.options.{name}", _plain(getattr(self, name)), reason)

        shapes = {
            "palm_size": (3,), "base_x": (5,), "base_y": (5,), "link_lengths": (5, 3), "link_radius": (5,),
            "flex_stiffness": (5, 3), "flex_rest": (5, 3), "flex_range": (2,), "abduction_stiffness": (5,),
            "spool_radius": (5,), "coupling": (5, 3), "abduction_coupling": (5,), "tendon_offset": (5,), "tendon_stiffness": (5,),
            "object_size": (3,), "object_pos": (3,), "friction": (3,), "solref": (2,), "solimp": (3,),
        }
        for name, shape in shapes.items():
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != shape:
                bad(name, f"must have shape {shape} (got {arr.shape})")
            if not np.all(np.isfinite(arr)):
                bad(name, "must be finite")
        positive = ("palm_size", "link_lengths", "link_radius", "link_mass", "spool_radius", "tendon_stiffness",
                    "object_size", "object_mass", "timestep", "ramp_time", "settle_window", "settle_max",
                    "close_time", "drop_distance", "settle_tol", "impratio", "noslip_tolerance")
        for name in positive:
            if np.any(np.asarray(getattr(self, name), dtype=float) <= 0):
                bad(name, "must be > 0")
        nonneg = ("flex_stiffness", "flex_damping", "abduction_stiffness", "abduction_damping", "coupling",
                  "friction", "gravity", "settle_min", "abduction_range")
        for name in nonneg:
            if np.any(np.asarray(getattr(self, name), dtype=float) < 0):
                bad(name, "must be >= 0")
        if self.object_shape not in ("box", "cylinder"):
            bad("object_shape", 'must be "box" or "cylinder"')
        if self.condim not in (1, 3, 4, 6):
            bad("condim", "must be 1, 3, 4 or 6")
        if self.cone not in ("elliptic", "pyramidal"):
            bad("cone", 'must be "elliptic" or "pyramidal"')
        if self.noslip_iterations < 0:
            bad("noslip_iterations", "must be >= 0")
        if self.solver_iterations < 1:
            bad("solver_iterations", "must be >= 1")
        if not self.flex_range[0] < self.flex_range[1]:
            bad("flex_range", "must be (lower, upper) with lower < upper")
        if self.settle_windows < 1:
            bad("settle_windows", "must be >= 1")
        if self.settle_min > self.settle_max:
            bad("settle_min", "must be <= settle_max")

    def replace(self, **changes: Any) -> "HandParams":
        """A copy with some fields changed (validated)."""
        from dataclasses import replace

        out = replace(self, **changes)
        out.validate()
        return out

    def as_options(self) -> dict[str, Any]:
        """Every field as plain TOML-ready data (the inverse of :meth:`from_options`)."""
        return {f.name: _plain(getattr(self, f.name)) for f in fields(self)}


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def _coerce(key: str, value: Any, default: Any) -> Any:
    name = f"plant.options.{key}"
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(name, value, "must be a string")
        return value
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(name, value, "must be true or false")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(name, value, "must be an integer")
        return int(value)
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(name, value, "must be a number")
        return float(value)
    # tuples (possibly nested)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(name, value, "must be a list of numbers") from None
    ref = np.asarray(default, dtype=float)
    if isinstance(value, (str, bool)) or arr.shape != ref.shape:
        raise ConfigError(name, value, f"must be a list of shape {ref.shape}")
    if arr.ndim == 1:
        return tuple(float(v) for v in arr)
    return tuple(tuple(float(v) for v in row) for row in arr)


# ---------------------------------------------------------------------------------- MJCF


def _v(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def build_mjcf(p: HandParams, initial_refs_deg=None, key_qpos=None) -> str:
    """The hand, the object and the tendons as an MJCF document (a string).

    Parameters
    ----------
    p : HandParams
    initial_refs_deg : array_like, shape (5,), optional
        Motor references (degrees) written as the actuators' initial control
        in the keyframe ``grasp`` (default 45° each), so that the file opened
        in MuJoCo's viewer shows the hand closing on the object.
    """
    refs = np.full(5, 45.0) if initial_refs_deg is None else np.asarray(initial_refs_deg, dtype=float)
    px, py, pz = (s / 2 for s in p.palm_size)
    fr = _v(p.friction)
    lines: list[str] = []
    add = lines.append
    add('<mujoco model="postgrasp tendon hand">')
    add('  <compiler angle="degree" autolimits="true"/>')
    add(
        f'  <option timestep="{p.timestep:g}" gravity="0 0 {-p.gravity:g}" cone="{p.cone}" '
        f'noslip_iterations="{p.noslip_iterations}" noslip_tolerance="{p.noslip_tolerance:g}" iterations="{p.solver_iterations}" '
        f'integrator="implicitfast" impratio="{p.impratio:g}"/>'
    )
    add('  <visual><global offwidth="960" offheight="720"/><quality shadowsize="2048"/></visual>')
    add("  <default>")
    add(f'    <geom condim="{p.condim}" friction="{fr}" solref="{_v(p.solref)}" solimp="{_v(p.solimp)}"/>')
    add(f'    <joint damping="{p.flex_damping:g}" armature="0.00002"/>')
    add("  </default>")
    add("  <asset>")
    add('    <texture name="grid" type="2d" builtin="checker" rgb1=".92 .92 .92" rgb2=".82 .82 .84" width="256" height="256"/>')
    add('    <material name="floor" texture="grid" texrepeat="8 8"/>')
    add('    <material name="palm" rgba=".25 .28 .33 1"/>')
    add('    <material name="link" rgba=".75 .62 .45 1"/>')
    add('    <material name="thumb" rgba=".80 .45 .35 1"/>')
    add('    <material name="support" rgba=".60 .60 .62 1"/>')
    add('    <material name="object" rgba=".20 .55 .85 1"/>')
    add("  </asset>")
    add("  <worldbody>")
    add('    <light pos="0.15 -0.25 0.45" dir="-0.3 0.5 -0.8" diffuse=".8 .8 .8"/>')
    add('    <light pos="-0.2 0.2 0.5" dir="0.3 -0.3 -0.8" diffuse=".4 .4 .4" castshadow="false"/>')
    add(f'    <geom name="floor" type="plane" size="0.3 0.3 0.01" pos="0 0 {-2 * pz - 0.04:g}" material="floor" contype="0" conaffinity="0"/>')
    add('    <camera name="front" pos="0.02 -0.30 0.20" xyaxes="1 0 0 0 0.45 0.89" fovy="40"/>')
    add('    <camera name="side" pos="0.30 0.0 0.12" xyaxes="0 1 0 -0.3 0 0.95" fovy="40"/>')
    add(f'    <body name="palm" pos="0 0 {-pz:g}">')
    add(f'      <geom name="palm" type="box" size="{px:g} {py:g} {pz:g}" material="palm"/>')
    add("    </body>")
    for i, finger in enumerate(FINGERS):
        L = p.link_lengths[i]
        rad = p.link_radius[i]
        # Thumb at -y bends toward +y: its frame is turned 180 deg about z.
        yaw = 180 if p.base_y[i] < 0 else 0
        mat = "thumb" if i == 0 else ("support" if i >= 3 else "link")
        lo, hi = p.flex_range
        ab = p.abduction_range
        add(f'    <body name="{finger}_base" pos="{p.base_x[i]:g} {p.base_y[i]:g} {rad:g}" euler="0 0 {yaw}">')
        add(
            f'      <joint name="{finger}_abd" type="hinge" axis="0 1 0" range="{-ab:g} {ab:g}" '
            f'stiffness="{p.abduction_stiffness[i]:g}" springref="0" damping="{p.abduction_damping:g}"/>'
        )
        add(f'      <geom name="{finger}_knuckle" type="sphere" size="{rad * 1.1:g}" material="{mat}" contype="0" conaffinity="0"/>')
        depth = 3
        names = ("mcp", "pip", "dip")
        for j in range(3):
            pos = "0 0 0" if j == 0 else f"0 0 {L[j - 1]:g}"
            add("      " + "  " * j + f'<body name="{finger}_{names[j]}_link" pos="{pos}">')
            add(
                "        " + "  " * j + f'<joint name="{finger}_{names[j]}" type="hinge" axis="1 0 0" '
                f'range="{lo:g} {hi:g}" stiffness="{p.flex_stiffness[i][j]:g}" springref="{p.flex_rest[i][j]:g}"/>'
            )
            r_j = rad * (1.0 - 0.06 * j)
            add(
                "        " + "  " * j + f'<geom name="{finger}_{names[j]}" type="capsule" fromto="0 0 0 0 0 {L[j]:g}" '
                f'size="{r_j:g}" mass="{p.link_mass:g}" material="{mat}"/>'
            )
        for j in reversed(range(depth)):
            add("      " + "  " * j + "</body>")
        add("    </body>")
    # object
    ox, oy, oz = p.object_pos
    add(f'    <body name="object" pos="{ox:g} {oy:g} {oz:g}">')
    add('      <freejoint name="object"/>')
    if p.object_shape == "box":
        sx, sy, sz = (s / 2 for s in p.object_size)
        add(f'      <geom name="object" type="box" size="{sx:g} {sy:g} {sz:g}" mass="{p.object_mass:g}" material="object"/>')
    else:
        add(f'      <geom name="object" type="cylinder" size="{p.object_size[0] / 2:g} {p.object_size[2] / 2:g}" mass="{p.object_mass:g}" material="object"/>')
    add('      <site name="object" size="0.003" rgba="1 1 1 1"/>')
    add("    </body>")
    add("  </worldbody>")
    # fingers do not collide with each other or the palm (only with the object)
    add("  <contact>")
    links = ("mcp", "pip", "dip")
    for i, finger in enumerate(FINGERS):
        for j in links:
            add(f'    <exclude body1="palm" body2="{finger}_{j}_link"/>')
    if not p.finger_collisions:
        for i, f1 in enumerate(FINGERS):
            for f2 in FINGERS[i + 1:]:
                for j1 in links:
                    for j2 in links:
                        add(f'    <exclude body1="{f1}_{j1}_link" body2="{f2}_{j2}_link"/>')
    add("  </contact>")
    add("  <tendon>")
    for i, finger in enumerate(FINGERS):
        A = p.coupling[i]
        add(f'    <fixed name="{finger}">')
        if p.abduction_coupling[i] != 0:
            add(f'      <joint joint="{finger}_abd" coef="{p.abduction_coupling[i]:g}"/>')
        for j, n in enumerate(("mcp", "pip", "dip")):
            # MuJoCo fixed-tendon length is sum(coef * q) with q in radians.
            add(f'      <joint joint="{finger}_{n}" coef="{A[j]:g}"/>')
        add("    </fixed>")
    add("  </tendon>")
    add("  <actuator>")
    for i, finger in enumerate(FINGERS):
        k = p.tendon_stiffness[i]
        # force = k * (ctrl - length), clamped to >= 0: a tendon only pulls.
        # ctrl = r * theta - l0 (m), set by the plant from the reference theta.
        add(
            f'    <general name="{finger}" tendon="{finger}" gaintype="fixed" gainprm="{k:g}" biastype="affine" '
            f'biasprm="0 {-k:g} 0" ctrlrange="-1 1" forcerange="0 1000"/>'
        )
    add("  </actuator>")
    add("  <sensor>")
    add('    <framepos name="object_pos" objtype="body" objname="object"/>')
    add('    <framequat name="object_quat" objtype="body" objname="object"/>')
    add("  </sensor>")
    ctrl = [p.spool_radius[i] * math.radians(refs[i]) - p.tendon_offset[i] for i in range(5)]
    add("  <keyframe>")
    qpos = "" if key_qpos is None else f' qpos="{_v(key_qpos)}"'
    add(f'    <key name="grasp"{qpos} ctrl="{_v(ctrl)}"/>')
    add("  </keyframe>")
    add("</mujoco>")
    return "\n".join(lines) + "\n"
