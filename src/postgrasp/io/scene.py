"""The 3D scene of a run, for Foxglove's 3D panel: one definition, used by the MCAP log and the live view.

Two channels, JSON-encoded with the JSON schemas of Foxglove's well-known types (the panel
recognises them by schema name):

======================= ================================================================
``/postgrasp/tf``       ``foxglove.FrameTransform`` palm → object, per observation: the
                        observed pose as a rotation vector in the palm frame (tilt about
                        palm x, twist about palm y, rotation about palm z, degrees, the
                        MuJoCo hand's convention), the object held 70 mm above the palm
``/postgrasp/scene``    ``foxglove.SceneUpdate`` once: the palm (frame ``palm``) and the
                        box (frame ``object``), frame-locked, with no lifetime (they stay
                        until replaced)
======================= ================================================================

:func:`frame_transform` and :func:`scene_update` build the messages as JSON-ready dicts;
:data:`FRAME_TRANSFORM_SCHEMA` and :data:`SCENE_UPDATE_SCHEMA` are their JSON schemas, generated
from :data:`FOXGLOVE_TYPES`, a transcription of Foxglove's message definitions (the fields of
``foxglove-sdk``'s own definitions, in the layout of Foxglove's published JSON schemas: times as
``{sec, nsec}``, enums as ``oneOf`` constants, bytes as base64 strings, every field required).
:mod:`postgrasp.io.ros2` uses the same pose convention (:func:`rotation_vector`, :func:`quaternion`,
:data:`OBJECT_HEIGHT`).  Nothing here imports an optional extra.
"""

from __future__ import annotations

import math

__all__ = ["FOXGLOVE_TYPES", "FRAME_TRANSFORM_SCHEMA", "OBJECT_HEIGHT", "OBJECT_SIZE", "PALM_SIZE", "POSE_AXES",
           "SCENE_UPDATE_SCHEMA", "foxglove_schema", "frame_transform", "quaternion", "rotation_vector",
           "scene_update", "time_msg"]

#: Palm and object of the scene (m): the MuJoCo hand's defaults (docs/mujoco.md).
PALM_SIZE = (0.11, 0.18, 0.02)
#: The object's box (m), as :data:`PALM_SIZE`.
OBJECT_SIZE = (0.08, 0.05, 0.04)
#: How far the object sits above the palm (m).
OBJECT_HEIGHT = 0.07
#: Pose axis -> palm axis (0 x, 1 y, 2 z) it turns about.
POSE_AXES = {"tilt": 0, "twist": 1, "rotation": 2}
_PALM_RGBA = (0.55, 0.55, 0.6, 1.0)
_OBJECT_RGBA = (0.9, 0.5, 0.1, 0.9)

_V3, _Q, _COLOR, _POSE = "foxglove.Vector3", "foxglove.Quaternion", "foxglove.Color", "foxglove.Pose"
_POINT = "foxglove.Point3"
#: Foxglove's message types used by the scene: name -> ((field, kind), ...); a kind is ``number``,
#: ``integer`` (unsigned), ``boolean``, ``string``, ``bytes``, ``time``, ``duration``, an enum
#: (a tuple of its value names, numbered from 0) or a type's name; ``[]`` after it: a list.
FOXGLOVE_TYPES: dict[str, tuple] = {
    _V3: (("x", "number"), ("y", "number"), ("z", "number")),
    _POINT: (("x", "number"), ("y", "number"), ("z", "number")),
    _Q: (("x", "number"), ("y", "number"), ("z", "number"), ("w", "number")),
    _COLOR: (("r", "number"), ("g", "number"), ("b", "number"), ("a", "number")),
    _POSE: (("position", _V3), ("orientation", _Q)),
    "foxglove.KeyValuePair": (("key", "string"), ("value", "string")),
    "foxglove.FrameTransform": (("timestamp", "time"), ("parent_frame_id", "string"), ("child_frame_id", "string"),
                                ("translation", _V3), ("rotation", _Q)),
    "foxglove.ArrowPrimitive": (("pose", _POSE), ("shaft_length", "number"), ("shaft_diameter", "number"),
                                ("head_length", "number"), ("head_diameter", "number"), ("color", _COLOR)),
    "foxglove.CubePrimitive": (("pose", _POSE), ("size", _V3), ("color", _COLOR)),
    "foxglove.SpherePrimitive": (("pose", _POSE), ("size", _V3), ("color", _COLOR)),
    "foxglove.CylinderPrimitive": (("pose", _POSE), ("size", _V3), ("bottom_scale", "number"),
                                   ("top_scale", "number"), ("color", _COLOR)),
    "foxglove.LinePrimitive": (("type", ("LINE_STRIP", "LINE_LOOP", "LINE_LIST")), ("pose", _POSE),
                               ("thickness", "number"), ("scale_invariant", "boolean"), ("points", _POINT + "[]"),
                               ("color", _COLOR), ("colors", _COLOR + "[]"), ("indices", "integer[]")),
    "foxglove.TriangleListPrimitive": (("pose", _POSE), ("points", _POINT + "[]"), ("color", _COLOR),
                                       ("colors", _COLOR + "[]"), ("indices", "integer[]")),
    "foxglove.TextPrimitive": (("pose", _POSE), ("billboard", "boolean"), ("font_size", "number"),
                               ("scale_invariant", "boolean"), ("color", _COLOR), ("text", "string")),
    "foxglove.ModelPrimitive": (("pose", _POSE), ("scale", _V3), ("color", _COLOR), ("override_color", "boolean"),
                                ("url", "string"), ("media_type", "string"), ("data", "bytes")),
    "foxglove.SceneEntity": (("timestamp", "time"), ("frame_id", "string"), ("id", "string"),
                             ("lifetime", "duration"), ("frame_locked", "boolean"),
                             ("metadata", "foxglove.KeyValuePair[]"), ("arrows", "foxglove.ArrowPrimitive[]"),
                             ("cubes", "foxglove.CubePrimitive[]"), ("spheres", "foxglove.SpherePrimitive[]"),
                             ("cylinders", "foxglove.CylinderPrimitive[]"), ("lines", "foxglove.LinePrimitive[]"),
                             ("triangles", "foxglove.TriangleListPrimitive[]"), ("texts", "foxglove.TextPrimitive[]"),
                             ("models", "foxglove.ModelPrimitive[]")),
    "foxglove.SceneEntityDeletion": (("timestamp", "time"), ("type", ("MATCHING_ID", "ALL")), ("id", "string")),
    "foxglove.SceneUpdate": (("deletions", "foxglove.SceneEntityDeletion[]"), ("entities", "foxglove.SceneEntity[]")),
}

_NSEC = {"type": "integer", "minimum": 0, "maximum": 999_999_999}
_KINDS = {
    "number": {"type": "number"}, "integer": {"type": "integer", "minimum": 0}, "boolean": {"type": "boolean"},
    "string": {"type": "string"}, "bytes": {"type": "string", "contentEncoding": "base64"},
    "time": {"type": "object", "title": "time", "properties": {"sec": {"type": "integer", "minimum": 0},
                                                                "nsec": _NSEC}},
    "duration": {"type": "object", "title": "duration", "properties": {"sec": {"type": "integer"}, "nsec": _NSEC}},
}


def _kind_schema(kind, owner: str, name: str) -> dict:
    if isinstance(kind, tuple):
        return {"title": f"{owner}{name.capitalize()}",
                "oneOf": [{"title": v, "const": i} for i, v in enumerate(kind)]}
    if kind.endswith("[]"):
        return {"type": "array", "items": _kind_schema(kind[:-2], owner, name)}
    if kind in _KINDS:
        return dict(_KINDS[kind])
    return foxglove_schema(kind)


def foxglove_schema(name: str) -> dict:
    """The JSON schema of Foxglove's type ``name`` (e.g. ``"foxglove.FrameTransform"``), from :data:`FOXGLOVE_TYPES`.

    Its ``title`` is the type's name, which is how Foxglove's panels recognise a channel.
    """
    fields = FOXGLOVE_TYPES[name]
    return {"title": name, "type": "object",
            "properties": {f: _kind_schema(kind, name, f) for f, kind in fields},
            "required": [f for f, _ in fields]}


#: The JSON schema of ``foxglove.FrameTransform`` (the ``/postgrasp/tf`` channel).
FRAME_TRANSFORM_SCHEMA = foxglove_schema("foxglove.FrameTransform")
#: The JSON schema of ``foxglove.SceneUpdate`` (the ``/postgrasp/scene`` channel).
SCENE_UPDATE_SCHEMA = foxglove_schema("foxglove.SceneUpdate")


def quaternion(rotvec_deg) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the rotation vector ``rotvec_deg`` (degrees)."""
    v = [math.radians(float(c)) for c in rotvec_deg]
    angle = math.sqrt(sum(c * c for c in v))
    if angle < 1e-12:
        return 0.0, 0.0, 0.0, 1.0
    s = math.sin(angle / 2) / angle
    return v[0] * s, v[1] * s, v[2] * s, math.cos(angle / 2)


def rotation_vector(axes, pose) -> list[float] | None:
    """The pose as a rotation vector about palm (x, y, z), degrees (see :data:`POSE_AXES`).

    None when a component is missing (None or not finite): no transform is drawn for it.
    Axes of other names are left out (no rotation about their palm axis).
    """
    if pose is None or any(v is None or not math.isfinite(float(v)) for v in pose):
        return None
    rv = [0.0, 0.0, 0.0]
    for name, value in zip(axes, pose):
        if name in POSE_AXES:
            rv[POSE_AXES[name]] = float(value)
    return rv


def time_msg(t_ns: int) -> dict:
    """A Foxglove time ``{sec, nsec}`` of ``t_ns`` (Unix ns)."""
    t_ns = int(t_ns)
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def frame_transform(axes, pose, t_ns: int) -> dict | None:
    """The ``foxglove.FrameTransform`` palm → object of ``pose`` at ``t_ns`` (Unix ns); None without a pose.

    Parameters
    ----------
    axes : sequence of str
        The pose's axis names (:data:`POSE_AXES`).
    pose : sequence of float or None
        The observed pose, degrees.
    t_ns : int
        Its time: the message's log time.
    """
    rv = rotation_vector(axes, pose)
    if rv is None:
        return None
    x, y, z, w = quaternion(rv)
    return {"timestamp": time_msg(t_ns), "parent_frame_id": "palm", "child_frame_id": "object",
            "translation": {"x": 0.0, "y": 0.0, "z": OBJECT_HEIGHT}, "rotation": {"x": x, "y": y, "z": z, "w": w}}


def _box(frame: str, size, z: float, rgba, t_ns: int) -> dict:
    """A frame-locked entity of one cube, centred ``z`` above the origin of ``frame``."""
    cube = {"pose": {"position": {"x": 0.0, "y": 0.0, "z": z}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "size": {"x": size[0], "y": size[1], "z": size[2]},
            "color": {"r": rgba[0], "g": rgba[1], "b": rgba[2], "a": rgba[3]}}
    empty = {f: [] for f, kind in FOXGLOVE_TYPES["foxglove.SceneEntity"] if kind.endswith("[]")}
    return {"timestamp": time_msg(t_ns), "frame_id": frame, "id": frame, "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": True, **empty, "cubes": [cube]}


def scene_update(t_ns: int) -> dict:
    """The ``foxglove.SceneUpdate`` of the palm and the object (the box), stamped ``t_ns`` (Unix ns)."""
    return {"deletions": [],
            "entities": [_box("palm", PALM_SIZE, -PALM_SIZE[2] / 2, _PALM_RGBA, t_ns),
                         _box("object", OBJECT_SIZE, 0.0, _OBJECT_RGBA, t_ns)]}
