"""Reading an episode log back: :func:`read_log` (complete or cut short), :func:`log_steps`, :func:`log_episode`."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...costs import TERM_NAMES
from ...errors import ConfigError, LogError
from ...loop import Step

__all__ = ["RunLog", "read_log", "log_steps", "log_episode"]

_UNREAD = frozenset({"/postgrasp/tf", "/postgrasp/scene"})


@dataclass
class RunLog:
    """A log read back.

    ``observations``, ``plans``, ``commands``, ``timings`` are lists of the JSON
    messages in file order (the last message wins for a repeated k);
    ``stop`` is None for a log cut short (killed process), then ``complete`` is False.
    ``logs`` are the ``foxglove.Log`` messages of ``/postgrasp/log``, ``probes`` the
    ``/postgrasp/probe`` messages of a hand calibration.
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
    probes: list[dict] = field(default_factory=list)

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
             "/postgrasp/timing": [], "/postgrasp/fault": [], "/postgrasp/log": [], "/postgrasp/probe": []}
    meta = None
    stop = None
    truncated = False
    with open(p, "rb") as fh:
        reader = NonSeekingReader(fh)
        try:
            for _schema, channel, message in reader.iter_messages(log_time_order=False):
                if channel.topic in _UNREAD:
                    continue  # Foxglove's scene (io/scene.py): nothing the episode needs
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
                  lists["/postgrasp/log"], lists["/postgrasp/probe"])


def log_steps(log: RunLog) -> list[Step]:
    """The log's steps s_0..s_K as :class:`~postgrasp.loop.Step` records (the loop's own record).

    Step k < K carries its decision (action, cost, per-term cost, decision time,
    command, timings) and the faults logged at k; s_K is the last contiguous
    observation (a log cut short gives the steps up to it).
    """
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
    n = next((k for k in range(K) if k not in plans or k not in cmds), K)  # cut at a hole (should not happen)
    faults: dict[int, list] = {}
    for f in log.faults:
        faults.setdefault(int(f["k"]), []).append((f["kind"], f["message"]))
    steps = []
    for k in range(n + 1):
        o = obs[k]
        pose = np.array([np.nan if v is None else v for v in o["pose"]], dtype=float)
        s = Step(k, pose, np.array(o["refs"], dtype=float), float(o["error"]), float(o["stamp"]),
                 faults=faults.get(k, ()))
        if k < n:
            p, c, t = plans[k], cmds[k], timings.get(k, {})
            s.action, s.cost = int(p["first"]), float(p["cost"])
            s.terms = tuple(float(p["terms"][name]) for name in TERM_NAMES)
            s.latency = t.get("plan", np.nan) / 1000
            s.command = np.array(c["refs"], dtype=float)
            s.ticks, s.clamped, s.executed = c.get("ticks"), bool(c["clamped"]), bool(c["executed"])
            s.timings = {name: v for name, v in t.items() if name != "k"}
        steps.append(s)
    return steps


def log_episode(log: RunLog):
    """The log as ``(Episode, Config)``: poses s_0..s_K, references, executed actions and their plans.

    A log cut short gives the episode up to its last observed step.
    """
    from ...episode import Episode
    from ..config import config_from_dict

    cfg = config_from_dict(log.meta["config"])
    reason = (log.stop or {}).get("reason", "incomplete")
    target = np.array(log.meta["target"], dtype=float)
    return Episode.from_steps(log_steps(log), target, reason, float(log.meta["threshold"]), cfg.actions.sigma), cfg
