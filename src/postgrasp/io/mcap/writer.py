"""Writing an episode log: :class:`EpisodeLogger`, flushed step by step.

Pip extra ``mcap``; the ``mcap`` package is imported only here and in
:mod:`.reader`.  Messages are written unchunked and the file is flushed after
every step, so a process killed at any moment leaves a log readable up to its
last completed step (:func:`~.reader.read_log` reads such a log; it only
lacks the summary section).

The log is a new file: the header is written to a hidden temporary file next to ``path``
(created exclusively), which then replaces ``path`` by a rename, so an existing file is never
opened for writing, and a header that cannot be written (disk full, file-size limit) leaves
``path`` as it was.  The file is locked (``flock``) while it is written: a second logger refuses a
``path`` another process is writing.  A write that fails later (:class:`LogWriteError`) cuts the file
back to its last flushed record: it stays readable to the last complete step.

Besides postgrasp's own records the log carries the scene for Foxglove's 3D panel
(:mod:`postgrasp.io.scene`): ``/postgrasp/scene`` once, after the meta record, and
``/postgrasp/tf`` with each observation, stamped with the observation's log time.

The runtime records each :class:`~postgrasp.loop.Step` with :meth:`EpisodeLogger.step`;
wire ``simulate`` to it with :meth:`EpisodeLogger.on_step`::

    with EpisodeLogger("run.mcap", cfg, target, source="simulate", seed=seed) as log:
        ep = run_episode(planner, plant, target, seed=seed, on_step=log.on_step)
        log.finish_episode(ep)
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from ...costs import TERM_NAMES
from ...errors import InputError, PostgraspError
from ...locks import holder, try_lock
from ...trials import source_hash
from ..scene import frame_transform, scene_update
from .schema import TOPICS, num_list, plain

__all__ = ["EpisodeLogger", "LogWriteError"]

_SCENE_TOPICS = ("/postgrasp/tf", "/postgrasp/scene")


class LogWriteError(PostgraspError):
    """The log could not be written (disk full, file-size limit, I/O error); it is kept up to its last
    complete record and nothing more is written to it."""


class _Output:
    """The log file as the MCAP writer's stream: records collect in memory and reach the file on
    :meth:`flush`, whole; a failed write cuts the file back to the end of the last flushed record."""

    def __init__(self, fd: int, fsync: bool):
        self.fd, self.fsync = fd, fsync
        self.buf = bytearray()
        self.size = 0  # bytes in the file, all of them whole records

    def write(self, data) -> int:
        self.buf += data
        return len(data)

    def tell(self) -> int:
        return self.size + len(self.buf)

    def flush(self) -> None:
        data, done = bytes(self.buf), 0
        self.buf.clear()
        try:
            while done < len(data):
                done += os.write(self.fd, data[done:])
            if self.fsync:
                os.fsync(self.fd)
        except OSError:
            try:
                os.ftruncate(self.fd, self.size)
                os.lseek(self.fd, self.size, os.SEEK_SET)
            except OSError:
                pass
            raise
        self.size += done

    def close(self) -> None:
        os.close(self.fd)


def _create(path: Path) -> tuple[Path, int]:
    """A new, locked temporary file next to ``path`` (never an existing file): (its path, its descriptor)."""
    for i in range(100):
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{i}.tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
        except FileExistsError:
            continue
        try_lock(fd)  # a file nobody else can know yet
        return tmp, fd
    raise FileExistsError(f"no free temporary name next to {path}")


def _check_free(path: Path) -> None:
    """Refuse ``path`` when another logger is writing it (its lock is held)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return  # no such file (or not readable: the rename will tell)
    try:
        if not try_lock(fd):
            pid = holder(path)
            raise InputError("log", str(path), "is being written by " + (f"PID {pid}" if pid else "another process")
                             + ": choose another log")
    finally:
        os.close(fd)  # closing drops the lock just taken


def _ns(stamp: float) -> int:
    """Unix seconds as integer ns, the seconds exact (``int(stamp * 1e9)`` is off by up to 256 ns)."""
    sec = int(stamp // 1)
    return sec * 1_000_000_000 + min(round((stamp - sec) * 1e9), 999_999_999)


def _mcap():
    try:
        from mcap.writer import CompressionType, Writer
    except ModuleNotFoundError as exc:
        raise InputError("log", "mcap",
                         f"needs the mcap extra: pip install 'postgrasp[mcap]' ({exc.name})") from None
    return Writer, CompressionType


class EpisodeLogger:
    """Write one episode to an MCAP file, flushed step by step.

    Parameters
    ----------
    path : str or Path, or None
        The ``.mcap`` file (created or replaced); None writes no file (a live view only).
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
    live : LiveView, optional
        Also hand every message to this :class:`~postgrasp.io.live.LiveView` as it is written.
    **meta
        More fields for ``/postgrasp/meta`` (``seed``, ``dry_run``, ...).
    """

    def __init__(self, path, cfg, target, source: str = "simulate", hand: dict | None = None, fsync: bool = False,
                 max_steps: int | None = None, live=None, **meta):
        from ... import __version__
        from ..config import config_to_dict

        self.path = None if path is None else Path(path)
        self.cfg = cfg
        self.target = np.asarray(target, dtype=float)
        self.axes = tuple(cfg.effects.axes)
        self.fsync = fsync
        self.live = live
        self._w = self._fh = None
        self._ch: dict[str, int] = {}
        self.failed: LogWriteError | None = None
        self._cut = False  # a write failed once: the summary section is never written
        self._seq = 0
        self._t_last = time.perf_counter()
        self._logged_obs = -1
        self.closed = False
        doc = {
            "version": __version__, "source_hash": source_hash(),
            "source": source,
            "name": cfg.name,
            "config": config_to_dict(cfg),
            "hand": hand,
            "target": num_list(self.target),
            "threshold": cfg.task.threshold,
            "max_steps": cfg.task.max_steps if max_steps is None else max_steps,
            "axes": list(cfg.effects.axes),
            "motors": list(cfg.actions.motors),
            "actions": list(cfg.actions.names),
            "dry_run": False,
            "started": time.time(),
        }
        doc.update(meta)
        if self.path is None:
            self._header(plain(doc))
        else:
            self._start(plain(doc), f"{__version__} source {doc['source_hash']}")

    def _header(self, meta: dict) -> None:
        """The records every log starts with: postgrasp's channels, the meta record, then Foxglove's scene
        channels (their schemas are large: a file cut short in them still has its meta) and the scene."""
        self._register([t for t in TOPICS if t not in _SCENE_TOPICS])
        t = time.time_ns()
        self._emit("/postgrasp/meta", meta, t)
        self._register(_SCENE_TOPICS)
        self._emit("/postgrasp/scene", scene_update(t), t)

    def _register(self, topics) -> None:
        if self._w is not None:
            for topic in topics:
                schema = TOPICS[topic]
                sid = self._w.register_schema(schema["title"], "jsonschema", json.dumps(schema).encode())
                self._ch[topic] = self._w.register_channel(topic, "json", sid)

    def _start(self, meta: dict, version: str) -> None:
        """Write the header to a new temporary file, then rename it to :attr:`path` (see the module docstring)."""
        Writer, CompressionType = _mcap()
        tmp = fd = None
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            _check_free(self.path)
            tmp, fd = _create(self.path)
            self._fh = _Output(fd, self.fsync)
            self._w = Writer(self._fh, use_chunking=False, compression=CompressionType.NONE)
            self._w.start(profile="", library=f"postgrasp {version}")
            self._header(meta)
            self._fh.flush()
            os.replace(tmp, self.path)
        except BaseException as exc:
            if self._fh is not None:
                self._fh.close()
            elif fd is not None:
                os.close(fd)
            if tmp is not None:
                tmp.unlink(missing_ok=True)
            self._w = self._fh = None
            self.closed = True
            if isinstance(exc, OSError):
                raise InputError("log", str(self.path), f"cannot be written ({exc.strerror or exc})") from None
            raise

    # ------------------------------------------------------------------ low level

    def write(self, topic: str, payload: dict, stamp: float | None = None) -> None:
        """Append one message (not yet flushed), logged at ``stamp`` (Unix s; default now)."""
        self._emit(topic, payload, time.time_ns() if stamp is None else _ns(stamp))

    def _emit(self, topic: str, payload: dict, t: int) -> None:
        self._seq += 1
        data = json.dumps(payload, allow_nan=False).encode()
        if self._w is not None and self.failed is None:
            self._w.add_message(self._ch[topic], log_time=t, publish_time=t, sequence=self._seq, data=data)
        if self.live is not None:
            self.live.publish(topic, data, t)

    def flush(self) -> None:
        """Push everything written so far to the OS (and to disk with ``fsync``).

        Raises
        ------
        LogWriteError
            The file could not take it (it is cut back to its last flushed record; later writes
            go nowhere, a live view still gets them).
        """
        if self._w is None or self.failed is not None:
            return
        try:
            self._fh.flush()
        except OSError as exc:
            self._cut = True
            self.failed = LogWriteError(f"{self.path}: {exc.strerror or exc} (errno {exc.errno}); "
                                        f"kept up to its last complete record, {self._fh.size} bytes")
            raise self.failed from None

    # ------------------------------------------------------------------ records

    def observation(self, k: int, pose, refs, present=None, currents=None, servo_errors=None, stamp=None) -> None:
        """Observation k, and its palm → object transform on ``/postgrasp/tf`` (at the same log time)."""
        stamp = time.time() if stamp is None else float(stamp)
        t = _ns(stamp)
        pose = np.asarray(pose, dtype=float)
        values = num_list(pose)
        self._emit("/postgrasp/observation", {
            "k": int(k), "stamp": stamp, "pose": values,
            "target": num_list(self.target), "error": float(np.linalg.norm(self.target - pose)), "refs": num_list(refs),
            "present": num_list(present), "currents": num_list(currents),
            "servo_errors": None if servo_errors is None else [int(e) for e in servo_errors],
        }, t)
        tf = frame_transform(self.axes, values, t)
        if tf is not None:
            self._emit("/postgrasp/tf", tf, t)
        self._logged_obs = max(self._logged_obs, int(k))

    def plan(self, k: int, plan, terms=None) -> None:
        """A decision; ``terms`` (in :data:`~postgrasp.costs.TERM_NAMES` order) default to the plan's."""
        values = [plan.terms[n] for n in TERM_NAMES] if terms is None else terms
        self.write("/postgrasp/plan", {
            "k": int(k), "actions": [int(a) for a in plan.actions], "first": int(plan.first),
            "first_name": self.cfg.actions.names[plan.first], "cost": float(plan.cost),
            "terms": {n: float(v) for n, v in zip(TERM_NAMES, values)},
            "predicted_poses": [num_list(p) for p in plan.poses], "method": plan.method, "nodes": int(plan.nodes),
        })

    def command(self, k: int, refs, ticks=None, clamped=False, executed=True, dry_run=False) -> None:
        self.write("/postgrasp/command", {
            "k": int(k), "refs": num_list(refs), "ticks": None if ticks is None else [int(t) for t in ticks],
            "clamped": bool(clamped), "executed": bool(executed), "dry_run": bool(dry_run),
        })

    def timing(self, k: int, timings: dict) -> None:
        self.write("/postgrasp/timing", {"k": int(k), **{n: float(v) for n, v in timings.items()}})

    def model(self, k: int, state: dict) -> None:
        """The online learner's state after the update from step k (:meth:`postgrasp.adapt.EffectModel.state`)."""
        self.write("/postgrasp/model", {"k": int(k), **plain(state)})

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
        """Everything of one :class:`~postgrasp.loop.Step` (observation, plan, command, timing), then flush.

        The runtime's record hook; ``cfg`` is accepted for compatibility and unused.
        """
        st = rec.status
        self.observation(rec.k, rec.pose, rec.refs,
                         present=None if st is None else st.positions,
                         currents=None if st is None else st.currents,
                         servo_errors=None if st is None else st.errors, stamp=rec.stamp)
        if rec.plan is not None:
            self.plan(rec.k, rec.plan, rec.terms)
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
        """Write ``/postgrasp/stop`` (with the metrics of ``episode``) and close the file.

        After a failed write (:attr:`failed`) the stop record is tried once more (it is small: it may
        fit where a step did not; the file is cut back again if not), then the file is closed without
        its summary section.
        """
        if self.closed:
            return
        self.failed = None  # a last try (the file is whole to its last record; _cut remembers the failure)
        metrics = None
        steps = 0
        if episode is not None:
            from ...metrics import episode_metrics

            if self._logged_obs < 0 and episode.poses.shape[0]:
                self.observation(0, episode.poses[0], episode.motors[0])
            metrics = episode_metrics(episode).as_dict()
            steps = episode.steps
        doc = {"reason": reason, "message": message, "steps": int(steps), "metrics": metrics,
               "held": None, "torque_on_exit": None, "dry_run": False}
        doc.update(extra or {})
        self.write("/postgrasp/stop", plain(doc))
        self.log_line(2 if reason in ("success", "max_steps") else 4, f"stop: {reason}: {message}")
        try:
            self.flush()  # the stop record is in the file before the summary is tried
        finally:
            self.close()

    def finish_episode(self, episode) -> None:
        """:meth:`finish` for a simulated episode."""
        m = f"{episode.reason} after {episode.steps} steps, final error {float(episode.errors[-1]):.3f}°"
        if getattr(episode, "message", ""):
            m += f": {episode.message}"
        self.finish(episode.reason, m, episode)

    def close(self) -> None:
        """Write the summary section and close the file (a log that could not be written is only closed:
        without its summary, :func:`~.reader.read_log` reads it as a log cut short)."""
        if self.closed:
            return
        self.closed = True
        if self._w is None:
            return
        try:
            if not self._cut:
                self._w.finish()
                self._fh.flush()
        except OSError:
            pass  # the summary is an index: the records are all in the file already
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
