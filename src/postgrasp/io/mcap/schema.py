"""The channels of a postgrasp MCAP log and their JSON schemas (message encoding ``json``).

========================== ================================================================
``/postgrasp/meta``        once: planner config, hand config, target, names, σ, version, source hash
``/postgrasp/observation`` per step k = 0..K: pose, target, error, references m_k,
                           present positions, currents, servo error bits
``/postgrasp/plan``        per decision: sequence, first action, cost J and cost per term,
                           predicted poses
``/postgrasp/command``     per decision: m_{k+1}, goal ticks, clamped, executed, dry run
``/postgrasp/timing``      per step: read, pose_wait, plan, command, sleep, log, step, overhead (ms)
``/postgrasp/fault``       when one happens: kind and message
``/postgrasp/log``         faults and the stop as ``foxglove.Log`` messages (Foxglove's Log panel)
``/postgrasp/probe``       hand calibrate, per probe: start, action, poses before/after/restored, kept or why not
``/postgrasp/stop``        once: reason, message, metrics, held references, torque on exit
``/postgrasp/tf``          per observation: ``foxglove.FrameTransform`` palm → object (:mod:`postgrasp.io.scene`)
``/postgrasp/scene``       once: ``foxglove.SceneUpdate``, the palm and the object (Foxglove's 3D panel)
========================== ================================================================

The per-term names come from :data:`postgrasp.costs.TERM_NAMES`, the timing
names from :data:`postgrasp.loop.TIMING_KEYS`: one definition each, shared
with :class:`~postgrasp.loop.Step` and :class:`~postgrasp.episode.Episode`.
"""

from __future__ import annotations

import numpy as np

from ...costs import TERM_NAMES
from ...loop import TIMING_KEYS
from ..scene import FRAME_TRANSFORM_SCHEMA, SCENE_UPDATE_SCHEMA

__all__ = ["TOPICS", "plain", "num_list"]

_NUM = {"type": "number"}
_NUMS = {"type": "array", "items": {"type": ["number", "null"]}}
_NULLABLE_NUMS = {"type": ["array", "null"], "items": {"type": ["number", "null"]}}

#: Topic -> JSON schema of its messages.
TOPICS: dict[str, dict] = {
    "/postgrasp/meta": {
        "title": "postgrasp.Meta",
        "type": "object",
        "properties": {
            "version": {"type": "string"},
            "source_hash": {"type": "string", "description": "postgrasp.trials.source_hash() of the writing code"},
            "source": {"type": "string", "description": "run or simulate"},
            "name": {"type": "string"},
            "config": {"type": "object", "description": "the planner config (postgrasp.io.config format)"},
            "hand": {"type": ["object", "null"], "description": "the hand config as parsed TOML"},
            "target": _NUMS,
            "threshold": _NUM,
            "max_steps": {"type": "integer"},
            "axes": {"type": "array", "items": {"type": "string"}},
            "motors": {"type": "array", "items": {"type": "string"}},
            "actions": {"type": "array", "items": {"type": "string"}},
            "dry_run": {"type": "boolean"},
            "started": {"type": "number", "description": "Unix seconds"},
        },
    },
    "/postgrasp/observation": {
        "title": "postgrasp.Observation",
        "type": "object",
        "properties": {
            "k": {"type": "integer"},
            "stamp": {"type": "number", "description": "Unix seconds"},
            "pose": {**_NUMS, "description": "observed pose s_k, degrees"},
            "target": _NUMS,
            "error": {**_NUM, "description": "‖s_d − s_k‖, degrees"},
            "refs": {**_NUMS, "description": "motor references m_k, degrees"},
            "present": {**_NULLABLE_NUMS, "description": "present positions, degrees"},
            "currents": {**_NULLABLE_NUMS, "description": "present currents, mA"},
            "servo_errors": {"type": ["array", "null"], "items": {"type": "integer"}},
        },
    },
    "/postgrasp/plan": {
        "title": "postgrasp.Plan",
        "type": "object",
        "properties": {
            "k": {"type": "integer"},
            "actions": {"type": "array", "items": {"type": "integer"}},
            "first": {"type": "integer"},
            "first_name": {"type": "string"},
            "cost": _NUM,
            "terms": {"type": "object", "properties": {n: _NUM for n in TERM_NAMES}},
            "predicted_poses": {"type": "array", "items": _NUMS},
            "method": {"type": "string"},
            "nodes": {"type": "integer"},
        },
    },
    "/postgrasp/command": {
        "title": "postgrasp.Command",
        "type": "object",
        "properties": {
            "k": {"type": "integer"},
            "refs": {**_NUMS, "description": "commanded references m_{k+1}, degrees"},
            "ticks": {"type": ["array", "null"], "items": {"type": "integer"}},
            "clamped": {"type": "boolean"},
            "executed": {"type": "boolean"},
            "dry_run": {"type": "boolean"},
        },
    },
    "/postgrasp/timing": {
        "title": "postgrasp.Timing",
        "type": "object",
        "properties": {"k": {"type": "integer"},
                       **{n: {**_NUM, "description": "ms"} for n in TIMING_KEYS}},
    },
    "/postgrasp/model": {
        "title": "postgrasp.EffectModel",
        "description": "the online learner's table after the update from step k (postgrasp.adapt)",
        "type": "object",
        "properties": {
            "k": {"type": "integer"},
            "method": {"type": "string"},
            "mean": {"type": "array", "items": _NUMS, "description": "estimated table (A, D), degrees"},
            "sd": {"type": "array", "items": _NUMS, "description": "its sd per entry, degrees (null: none)"},
            "cov": {"type": "array", "items": _NUMS, "description": "the (A, A) covariance shared by the axes"},
            "surprises": {"type": "integer"},
            "weights": {"type": "object", "additionalProperties": _NUM,
                        "description": "the structural hypotheses' posterior weights (online.structures)"},
        },
        "required": ["k", "method", "mean", "sd"],
    },
    "/postgrasp/fault": {
        "title": "postgrasp.Fault",
        "type": "object",
        "properties": {"k": {"type": "integer"}, "kind": {"type": "string"}, "message": {"type": "string"}},
    },
    # Foxglove's Log panel shows this channel: its schema name must be exactly "foxglove.Log".
    "/postgrasp/log": {
        "title": "foxglove.Log",
        "description": "faults and the stop, as a Foxglove log",
        "type": "object",
        "properties": {
            "timestamp": {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0},
                                                           "nsec": {"type": "integer", "minimum": 0,
                                                                    "maximum": 999999999}}},
            "level": {"type": "integer", "minimum": 0, "maximum": 5,
                      "description": "0 unknown, 1 debug, 2 info, 3 warning, 4 error, 5 fatal"},
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer", "minimum": 0},
        },
        "required": ["timestamp", "level", "message", "name", "file", "line"],
    },
    "/postgrasp/probe": {
        "title": "postgrasp.Probe",
        "description": "hand calibrate: one action probed from one start state",
        "type": "object",
        "properties": {
            "start": {"type": "integer"}, "action": {"type": "integer"}, "k": {"type": "integer"},
            "before": _NUMS, "after": _NUMS, "restored": _NUMS,
            "change": {**_NUMS, "description": "after − before, degrees"},
            "hysteresis": {**_NUMS, "description": "restored − before, degrees"},
            "kept": {"type": "boolean"}, "reason": {"type": ["string", "null"]}, "detail": {"type": "string"},
            "restore_missed": {"type": "boolean", "description": "restored beyond the tolerance: start walked again"},
        },
    },
    "/postgrasp/stop": {
        "title": "postgrasp.Stop",
        "type": "object",
        "properties": {
            "reason": {"type": "string"},
            "message": {"type": "string"},
            "steps": {"type": "integer"},
            "metrics": {"type": ["object", "null"]},
            "held": _NULLABLE_NUMS,
            "torque_on_exit": {"type": ["boolean", "null"]},
            "dry_run": {"type": "boolean"},
        },
    },
    # Foxglove's 3D panel: schema names "foxglove.FrameTransform" and "foxglove.SceneUpdate" (io/scene.py).
    "/postgrasp/tf": FRAME_TRANSFORM_SCHEMA,
    "/postgrasp/scene": SCENE_UPDATE_SCHEMA,
}


def plain(x):
    """JSON-safe copy of parsed TOML or numpy data: non-finite floats become null, dates strings."""
    if isinstance(x, dict):
        return {str(k): plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return plain(x.tolist())
    if isinstance(x, (bool, str)) or x is None:
        return x
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    return str(x)


def num_list(a) -> list | None:
    """A flat list of floats, non-finite values as null (None stays None)."""
    if a is None:
        return None
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, dtype=float).reshape(-1)]
