"""Episode logs as MCAP files with JSON-schema channels (Foxglove, ``mcap`` CLI, ROS 2 bag tools).

Pip extra ``mcap``; the ``mcap`` package is imported here only.

Channels (message encoding ``json``, schema encoding ``jsonschema``):

======================== ================================================================
``/postgrasp/meta``      once: planner config, hand config, target, names, σ, version
``/postgrasp/observation`` per step k = 0..K: pose, target, error, references m_k,
                         present positions, currents, servo error bits
``/postgrasp/plan``      per decision: sequence, first action, cost J and cost per term,
                         predicted poses
``/postgrasp/command``   per decision: m_{k+1}, goal ticks, clamped, executed, dry run
``/postgrasp/timing``    per step: read, pose_wait, plan, command, sleep, log, step, overhead (ms)
``/postgrasp/fault``     when one happens: kind and message
``/postgrasp/log``       faults and the stop as ``foxglove.Log`` messages (Foxglove's Log panel)
``/postgrasp/stop``      once: reason, message, metrics, held references, torque on exit
======================== ================================================================

Messages are written unchunked and the file is flushed after every step, so a
process killed at any moment leaves a log readable up to its last completed
step (:func:`read_log` reads such a log; it only lacks the summary section).

Wire ``simulate`` to it with :meth:`EpisodeLogger.on_step`::

    with EpisodeLogger("run.mcap", cfg, target, source="simulate", seed=seed) as log:
        ep = run_episode(planner, plant, target, seed=seed, on_step=log.on_step)
        log.finish_episode(ep)
"""

from __future__ import annotations

import csv
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..costs import TERM_NAMES
from ..errors import ConfigError, InputError, PostgraspError

__all__ = ["EpisodeLogger", "RunLog", "read_log", "log_episode", "summary_text", "export_csv", "TOPICS", "LogError"]


class LogError(PostgraspError):
    """A log file cannot be read."""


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
                       **{n: {**_NUM, "description": "ms"} for n in
                          ("read", "pose_wait", "plan", "command", "sleep", "log", "step", "overhead")}},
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
}


def _mcap():
    try:
        from mcap.writer import CompressionType, Writer
    except ModuleNotFoundError as exc:
        raise InputError("log", "mcap",
                          f"needs the mcap extra: pip install 'postgrasp[mcap]' ({exc.name})") from None
    return Writer, CompressionType


def _plain(x):
    """JSON-safe copy of parsed TOML or numpy data: non-finite floats become null, dates strings."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (bool, str)) or x is None:
        return x
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    return str(x)


def _list(a) -> list | None:
    if a is None:
        return None
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, dtype=float).reshape(-1)]


class EpisodeLogger:
    """Write one episode to an MCAP file, flushed step by step.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file (created or replaced).
    cfg : Config
        The planner config (stored, so the log alone rebuilds the episode and its figure).
    target : array_like
        s_d.
    source : str
        ``"run"`` or ``"simulate"``.
    hand : dict, optional
        The hand config as parsed TOML.
    fsync : bool
        Also ``os.fsync`` after each step (survives power loss, not only a killed process).
    **meta
        More fields for ``/postgrasp/meta`` (``seed``, ``dry_run``, ...).
    """

    def __init__(self, path, cfg, target, source: str = "simulate", hand: dict | None = None, fsync: bool = False,
                 max_steps: int | None = None, **meta):
        from .. import __version__
        from .config import config_to_dict

        Writer, CompressionType = _mcap()
        self.path = Path(path)
        self.cfg = cfg
        self.target = np.asarray(target, dtype=float)
        self.fsync = fsync
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.path, "wb")
        except OSError as exc:
            raise InputError("log", str(path), f"cannot be written ({exc.strerror})") from None
        self._w = Writer(self._fh, use_chunking=False, compression=CompressionType.NONE)
        self._w.start(profile="", library=f"postgrasp {__version__}")
        self._ch: dict[str, int] = {}
        for topic, schema in TOPICS.items():
            sid = self._w.register_schema(schema["title"], "jsonschema", json.dumps(schema).encode())
            self._ch[topic] = self._w.register_channel(topic, "json", sid)
        self._seq = 0
        self._t_last = time.perf_counter()
        self._logged_obs = -1
        self.closed = False
        doc = {
            "version": __version__,
            "source": source,
            "name": cfg.name,
            "config": config_to_dict(cfg),
            "hand": hand,
            "target": _list(self.target),
            "threshold": cfg.task.threshold,
            "max_steps": cfg.task.max_steps if max_steps is None else max_steps,
            "axes": list(cfg.effects.axes),
            "motors": list(cfg.actions.motors),
            "actions": list(cfg.actions.names),
            "dry_run": False,
            "started": time.time(),
        }
        doc.update(meta)
        self.write("/postgrasp/meta", _plain(doc))
        self.flush()

    # ------------------------------------------------------------------ low level

    def write(self, topic: str, payload: dict, stamp: float | None = None) -> None:
        """Append one message (not yet flushed)."""
        t = int((time.time() if stamp is None else stamp) * 1e9)
        self._seq += 1
        self._w.add_message(self._ch[topic], log_time=t, publish_time=t, sequence=self._seq,
                            data=json.dumps(payload, allow_nan=False).encode())

    def flush(self) -> None:
        """Push everything written so far to the OS (and to disk with ``fsync``)."""
        if hasattr(self._w, "flush"):  # mcap >= 1.2; unchunked records are already in the stream otherwise
            self._w.flush()
        self._fh.flush()
        if self.fsync:
            os.fsync(self._fh.fileno())

    # ------------------------------------------------------------------ records

    def observation(self, k: int, pose, refs, present=None, currents=None, servo_errors=None, stamp=None) -> None:
        pose = np.asarray(pose, dtype=float)
        self.write("/postgrasp/observation", {
            "k": int(k), "stamp": time.time() if stamp is None else float(stamp), "pose": _list(pose),
            "target": _list(self.target), "error": float(np.linalg.norm(self.target - pose)), "refs": _list(refs),
            "present": _list(present), "currents": _list(currents),
            "servo_errors": None if servo_errors is None else [int(e) for e in servo_errors],
        }, stamp)
        self._logged_obs = max(self._logged_obs, int(k))

    def plan(self, k: int, plan) -> None:
        self.write("/postgrasp/plan", {
            "k": int(k), "actions": [int(a) for a in plan.actions], "first": int(plan.first),
            "first_name": self.cfg.actions.names[plan.first], "cost": float(plan.cost),
            "terms": {n: float(plan.terms[n]) for n in TERM_NAMES},
            "predicted_poses": [_list(p) for p in plan.poses], "method": plan.method, "nodes": int(plan.nodes),
        })

    def command(self, k: int, refs, ticks=None, clamped=False, executed=True, dry_run=False) -> None:
        self.write("/postgrasp/command", {
            "k": int(k), "refs": _list(refs), "ticks": None if ticks is None else [int(t) for t in ticks],
            "clamped": bool(clamped), "executed": bool(executed), "dry_run": bool(dry_run),
        })

    def timing(self, k: int, timings: dict) -> None:
        self.write("/postgrasp/timing", {"k": int(k), **{n: float(v) for n, v in timings.items()}})

    def fault(self, k: int, kind: str, message: str) -> None:
        self.write("/postgrasp/fault", {"k": int(k), "kind": kind, "message": message})
        self.log_line(3, f"step {k}: {kind}: {message}")

    def log_line(self, level: int, message: str) -> None:
        """A ``foxglove.Log`` message on ``/postgrasp/log`` (2 info, 3 warning, 4 error)."""
        now = time.time()
        sec = int(now)
        self.write("/postgrasp/log", {"timestamp": {"sec": sec, "nsec": min(int((now - sec) * 1e9), 999999999)},
                                      "level": int(level), "message": message, "name": "postgrasp", "file": "",
                                      "line": 0}, now)

    def step(self, rec, cfg=None) -> None:
        """Everything of one :class:`~postgrasp.hardware.runtime.StepRecord`, then flush."""
        st = rec.status
        self.observation(rec.k, rec.pose, rec.refs,
                         present=None if st is None else st.positions,
                         currents=None if st is None else st.currents,
                         servo_errors=None if st is None else st.errors, stamp=rec.stamp)
        if rec.plan is not None:
            self.plan(rec.k, rec.plan)
            if rec.command is not None:
                self.command(rec.k, rec.command, rec.ticks, rec.clamped, rec.executed, dry_run=not rec.executed)
        if rec.timings:
            self.timing(rec.k, rec.timings)
        self.flush()

    def on_step(self, k: int, plan, obs) -> None:
        """A ``run_episode(on_step=...)`` callback: logs observation k (from the plan), the decision and
        observation k+1, then flushes."""
        now = time.perf_counter()
        if self._logged_obs < k:
            self.observation(k, plan.poses[0], plan.motors[0])
        self.plan(k, plan)
        self.command(k, obs.motors)
        self.timing(k, {"step": (now - self._t_last) * 1000})
        self._t_last = now
        self.observation(k + 1, obs.pose, obs.motors)
        self.flush()

    def finish(self, reason: str, message: str = "", episode=None, extra: dict | None = None) -> None:
        """Write ``/postgrasp/stop`` (with the metrics of ``episode``) and close the file."""
        if self.closed:
            return
        metrics = None
        steps = 0
        if episode is not None:
            from ..metrics import episode_metrics

            if self._logged_obs < 0 and episode.poses.shape[0]:
                self.observation(0, episode.poses[0], episode.motors[0])
            metrics = episode_metrics(episode).as_dict()
            steps = episode.steps
        doc = {"reason": reason, "message": message, "steps": int(steps), "metrics": metrics,
               "held": None, "torque_on_exit": None, "dry_run": False}
        doc.update(extra or {})
        self.write("/postgrasp/stop", _plain(doc))
        self.log_line(2 if reason in ("success", "max_steps") else 4, f"stop: {reason}: {message}")
        self.close()

    def finish_episode(self, episode) -> None:
        """:meth:`finish` for a simulated episode."""
        m = f"{episode.reason} after {episode.steps} steps, final error {float(episode.errors[-1]):.3f}°"
        self.finish(episode.reason, m, episode)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self._w.finish()
        finally:
            self._fh.close()

    def __enter__(self) -> "EpisodeLogger":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self.closed:
            if exc_type is not None:
                self.finish("error", f"{exc_type.__name__}: {exc}")
            else:
                self.close()


# ----------------------------------------------------------------------------- reading


@dataclass
class RunLog:
    """A log read back.

    ``observations``, ``plans``, ``commands``, ``timings`` are lists of the JSON
    messages in file order (the last message wins for a repeated k);
    ``stop`` is None for a log cut short (killed process), then ``complete`` is False.
    ``logs`` are the ``foxglove.Log`` messages of ``/postgrasp/log``.
    """

    path: str
    meta: dict
    observations: list[dict] = field(default_factory=list)
    plans: list[dict] = field(default_factory=list)
    commands: list[dict] = field(default_factory=list)
    timings: list[dict] = field(default_factory=list)
    faults: list[dict] = field(default_factory=list)
    stop: dict | None = None
    truncated: bool = False
    logs: list[dict] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return self.stop is not None and not self.truncated

    def by_k(self, items: list[dict]) -> dict[int, dict]:
        return {int(m["k"]): m for m in items}


def read_log(path) -> RunLog:
    """Read a postgrasp MCAP log, complete or cut short by a killed process."""
    try:
        from mcap.exceptions import McapError
        from mcap.reader import NonSeekingReader
    except ModuleNotFoundError as exc:
        raise ConfigError("log", str(path),
                          f"needs the mcap extra: pip install 'postgrasp[mcap]' ({exc.name})") from None
    p = Path(path)
    if not p.is_file():
        raise ConfigError("log", str(p), "no such file")
    lists = {"/postgrasp/observation": [], "/postgrasp/plan": [], "/postgrasp/command": [],
             "/postgrasp/timing": [], "/postgrasp/fault": [], "/postgrasp/log": []}
    meta = None
    stop = None
    truncated = False
    with open(p, "rb") as fh:
        reader = NonSeekingReader(fh)
        try:
            for _schema, channel, message in reader.iter_messages(log_time_order=False):
                try:
                    doc = json.loads(message.data)
                except ValueError:
                    continue
                if channel.topic == "/postgrasp/meta":
                    meta = doc
                elif channel.topic == "/postgrasp/stop":
                    stop = doc
                elif channel.topic in lists:
                    lists[channel.topic].append(doc)
        except (McapError, EOFError, ValueError, OSError, AssertionError, KeyError, IndexError) as exc:
            # A killed writer leaves a record cut short and no footer: keep what is complete.
            truncated = True
            if meta is None:
                raise LogError(f"{p}: not a readable postgrasp log ({exc.__class__.__name__}: {exc})") from None
        except Exception as exc:  # struct.error and friends from a torn final record
            truncated = True
            if meta is None:
                raise LogError(f"{p}: not a readable postgrasp log ({exc.__class__.__name__}: {exc})") from None
    if meta is None:
        raise LogError(f"{p}: no /postgrasp/meta message: not a postgrasp log")
    return RunLog(str(p), meta, lists["/postgrasp/observation"], lists["/postgrasp/plan"],
                  lists["/postgrasp/command"], lists["/postgrasp/timing"], lists["/postgrasp/fault"], stop, truncated,
                  lists["/postgrasp/log"])


def log_episode(log: RunLog):
    """The log as ``(Episode, Config)``: poses s_0..s_K, references, executed actions and their plans.

    A log cut short gives the episode up to its last observed step.
    """
    from ..episode import Episode
    from .config import config_from_dict

    cfg = config_from_dict(log.meta["config"])
    obs = log.by_k(log.observations)
    plans = log.by_k(log.plans)
    cmds = log.by_k(log.commands)
    timings = log.by_k(log.timings)
    K = 0
    while K in obs:
        K += 1
    K -= 1  # last contiguous observation
    if K < 0:
        raise LogError(f"{log.path}: no observation")
    steps = [k for k in range(K) if k in plans and k in cmds]
    n = len(steps)
    if n != K:  # a hole (should not happen): cut at the first step without a decision
        K = n = next((k for k in range(K) if k not in plans or k not in cmds), K)
    poses = np.array([[np.nan if v is None else v for v in obs[k]["pose"]] for k in range(K + 1)], dtype=float)
    motors = np.array([obs[k]["refs"] for k in range(K + 1)], dtype=float)
    stop = log.stop or {}
    reason = stop.get("reason", "incomplete")
    target = np.array(log.meta["target"], dtype=float)
    return Episode(
        target=target,
        poses=poses,
        motors=motors,
        actions=np.array([plans[k]["first"] for k in range(n)], dtype=int),
        costs=np.array([plans[k]["cost"] for k in range(n)], dtype=float),
        terms=np.array([[plans[k]["terms"][t] for t in TERM_NAMES] for k in range(n)],
                       dtype=float).reshape(-1, len(TERM_NAMES)),
        latencies=np.array([timings.get(k, {}).get("plan", np.nan) / 1000 for k in range(n)], dtype=float),
        success=reason == "success",
        reason=reason,
        threshold=float(log.meta["threshold"]),
        sigma=cfg.actions.sigma,
    ), cfg


def summary_text(log: RunLog) -> str:
    """A few lines: what ran, how it ended, the metrics, faults and timing."""
    from ..metrics import episode_metrics

    m = log.meta
    lines = [f"{log.path}: {m.get('source', '?')} of {m.get('name', '?')}, target {m.get('target')}"
             + (" (dry run)" if m.get("dry_run") else "")]
    if log.stop is not None:
        lines.append(f"stop: {log.stop['reason']}: {log.stop.get('message', '')}")
    else:
        lines.append("stop: none (the log was cut short: the process was killed or crashed)")
    try:
        ep, _cfg = log_episode(log)
    except LogError as exc:
        lines.append(str(exc))
        return "\n".join(lines) + "\n"
    mt = episode_metrics(ep)
    lines.append(f"steps {mt.steps}, final error {mt.final_error:.3f}°, average error {mt.average_error:.3f}°, "
                 f"action energy {mt.action_energy:g}, switches {mt.switches}, success {mt.success}")
    if log.faults:
        kinds: dict[str, int] = {}
        for f in log.faults:
            kinds[f["kind"]] = kinds.get(f["kind"], 0) + 1
        lines.append("faults: " + ", ".join(f"{k} x{n}" for k, n in sorted(kinds.items())))
        lines.append(f"last fault (step {log.faults[-1]['k']}): {log.faults[-1]['kind']}: {log.faults[-1]['message']}")
    else:
        lines.append("faults: none")
    over = [t["overhead"] for t in log.timings if "overhead" in t]
    plan = [t["plan"] for t in log.timings if "plan" in t]
    if over:
        lines.append(f"timing per step: plan median {np.median(plan):.2f} ms, loop overhead median "
                     f"{np.median(over):.2f} ms, p99 {np.percentile(over, 99):.2f} ms")
    return "\n".join(lines) + "\n"


def export_csv(log: RunLog, folder) -> list[Path]:
    """Write ``steps.csv`` (one row per observation, with its decision and timing) and ``faults.csv``."""
    out = Path(folder)
    if out.exists() and not out.is_dir():
        raise InputError("csv", str(folder), "exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    axes, motors, names = log.meta["axes"], log.meta["motors"], log.meta["actions"]
    obs, plans = log.by_k(log.observations), log.by_k(log.plans)
    cmds, tim = log.by_k(log.commands), log.by_k(log.timings)
    tkeys = ("read", "pose_wait", "plan", "command", "sleep", "log", "step", "overhead")
    header = (["k", "stamp"] + [f"pose_{a}" for a in axes] + ["error"] + [f"ref_{m}" for m in motors]
              + [f"present_{m}" for m in motors] + [f"current_{m}_ma" for m in motors]
              + ["action", "action_name", "cost"] + [f"cost_{t}" for t in TERM_NAMES]
              + [f"cmd_{m}" for m in motors] + ["clamped", "executed"] + [f"{t}_ms" for t in tkeys])
    rows = []
    for k in sorted(obs):
        o, p, c, t = obs[k], plans.get(k), cmds.get(k), tim.get(k, {})
        M = len(motors)
        rows.append([k, o["stamp"], *o["pose"], o["error"], *o["refs"], *(o.get("present") or [""] * M),
                     *(o.get("currents") or [""] * M),
                     *([p["first"], names[p["first"]], p["cost"], *[p["terms"][n] for n in TERM_NAMES]]
                       if p else [""] * (3 + len(TERM_NAMES))),
                     *((c["refs"] + [c["clamped"], c["executed"]]) if c else [""] * (M + 2)),
                     *[t.get(n, "") for n in tkeys]])
    files = []
    fault_rows = [[f["k"], f["kind"], f["message"]] for f in log.faults]
    for name, head, body in (("steps.csv", header, rows), ("faults.csv", ["k", "kind", "message"], fault_rows)):
        path = out / name
        tmp = path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(head)
            w.writerows(body)
        os.replace(tmp, path)
        files.append(path)
    return files

