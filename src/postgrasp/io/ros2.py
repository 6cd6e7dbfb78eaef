"""A postgrasp MCAP log as a ROS 2 bag with standard messages (pip extra ``ros2``: ``rosbags``).

:func:`export_ros2` writes a rosbag2 folder (``metadata.yaml`` and one ``.mcap`` or ``.db3`` file) that
``ros2 bag``, RViz, Foxglove, PlotJuggler and rosbags' ``AnyReader`` read without postgrasp.  It is made
with `rosbags <https://gitlab.com/ternaris/rosbags>`_ (pure Python, no ROS install), imported here only,
and the message definitions of its ROS 2 Humble typestore (the same for these types in later distros).

=============================== ================================== ===============================================
topic                           type                               what
=============================== ================================== ===============================================
``/postgrasp/joint_reference``  ``sensor_msgs/msg/JointState``     each observation k: the references m_k (rad)
``/postgrasp/joint_command``    ``sensor_msgs/msg/JointState``     each decision: the commanded m_{k+1} (rad)
``/joint_states``               ``sensor_msgs/msg/JointState``     each observation with servo data: the present
                                                                   positions (rad) and, in ``effort``, the present
                                                                   currents (A, not a torque)
``/tf``                         ``tf2_msgs/msg/TFMessage``         each observation with a pose: palm → object
``/postgrasp/object_pose``      ``geometry_msgs/msg/PoseStamped``  the same pose, in frame ``palm``
``/postgrasp/target_pose``      ``geometry_msgs/msg/PoseStamped``  once: the target s_d, in frame ``palm``
``/rosout``                     ``rcl_interfaces/msg/Log``         the log lines (faults as WARN, the stop)
``/postgrasp/plan``             ``std_msgs/msg/String``            each decision: the plan record (JSON)
``/postgrasp/fault``            ``std_msgs/msg/String``            each fault: k, kind, message (JSON)
``/postgrasp/stop``             ``std_msgs/msg/String``            once: the stop record (JSON)
``/postgrasp/meta``             ``std_msgs/msg/String``            once: the run's meta record (JSON)
=============================== ================================== ===============================================

Joint names are the planner's motors; postgrasp's references and present positions are degrees and
are converted to radians (ROS's unit for a revolute joint).  The pose (degrees) is a rotation vector
in the palm frame, the live view's convention (:mod:`postgrasp.io.live`): tilt about palm x, twist
about palm y, rotation about palm z, turned into a quaternion; the object sits 70 mm above the palm.
Each message's bag time is its MCAP log time (the log's clock, Unix ns); a header stamp is the
observation's own stamp.  The JSON strings are the log's records as written.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError, LogError, extra_message
from .scene import OBJECT_HEIGHT  # the pose convention (io/scene.py), one definition
from .scene import quaternion as _quaternion
from .scene import rotation_vector as _rotvec

__all__ = ["ROS2_TOPICS", "STORAGES", "BagSummary", "check_rosbags", "export_ros2"]

#: The storages a bag can be written with (``mcap``: ROS 2 Iron's default; ``sqlite3``: Humble's).
STORAGES = ("mcap", "sqlite3")

#: Topic -> message type of the bag (see the module docstring).
ROS2_TOPICS = {
    "/postgrasp/joint_reference": "sensor_msgs/msg/JointState",
    "/postgrasp/joint_command": "sensor_msgs/msg/JointState",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/postgrasp/object_pose": "geometry_msgs/msg/PoseStamped",
    "/postgrasp/target_pose": "geometry_msgs/msg/PoseStamped",
    "/rosout": "rcl_interfaces/msg/Log",
    "/postgrasp/plan": "std_msgs/msg/String",
    "/postgrasp/fault": "std_msgs/msg/String",
    "/postgrasp/stop": "std_msgs/msg/String",
    "/postgrasp/meta": "std_msgs/msg/String",
}

#: The MCAP log's topics whose message times the bag keeps.
_TIMED = ("/postgrasp/meta", "/postgrasp/observation", "/postgrasp/plan", "/postgrasp/command",
          "/postgrasp/fault", "/postgrasp/log", "/postgrasp/stop")


@dataclass
class BagSummary:
    """What :func:`export_ros2` wrote: the bag folder, its storage and the message count per topic."""

    path: Path
    storage: str
    counts: dict[str, int] = field(default_factory=dict)

    def text(self) -> str:
        """``BAG (mcap): 12 /tf, ...``: one line."""
        return f"{self.path} ({self.storage}): " + ", ".join(f"{n} {t}" for t, n in self.counts.items())


def check_rosbags(field_name: str = "ros2", value: object = None) -> None:
    """Raise :class:`~postgrasp.errors.InputError` (the missing-extra line) when ``rosbags`` is not installed."""
    import importlib.util

    if importlib.util.find_spec("rosbags") is None:
        raise InputError(field_name, value, extra_message("ros2"))


def _log_times(path) -> dict[str, list[int]]:
    """The MCAP log times (ns) of each timed topic's messages, in file order (as :func:`read_log` keeps them)."""
    from mcap.reader import NonSeekingReader

    times: dict[str, list[int]] = {t: [] for t in _TIMED}
    with open(path, "rb") as fh:
        try:
            for _schema, channel, message in NonSeekingReader(fh).iter_messages(log_time_order=False):
                if channel.topic in times:
                    try:
                        json.loads(message.data)
                    except ValueError:
                        continue  # read_log skips it too
                    times[channel.topic].append(int(message.log_time))
        except Exception:  # noqa: BLE001 (a log cut short: read_log kept the messages up to here, so do we)
            return times
    return times


class _Messages:
    """Builds the typestore's messages (one place for the rosbags classes)."""

    def __init__(self, typestore) -> None:
        self.ts = typestore
        self.T = typestore.types

    def time(self, seconds: float):
        ns = round(float(seconds) * 1e9)
        return self.T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def header(self, seconds: float, frame: str = ""):
        return self.T["std_msgs/msg/Header"](stamp=self.time(seconds), frame_id=frame)

    def joints(self, stamp: float, names, degrees=None, currents_ma=None):
        import numpy as np

        pos = np.radians(np.asarray([np.nan if v is None else v for v in degrees], dtype=np.float64)) \
            if degrees is not None else np.zeros(0, dtype=np.float64)
        eff = np.asarray([np.nan if v is None else v for v in currents_ma], dtype=np.float64) / 1000.0 \
            if currents_ma is not None else np.zeros(0, dtype=np.float64)
        return self.T["sensor_msgs/msg/JointState"](header=self.header(stamp), name=list(names), position=pos,
                                                    velocity=np.zeros(0, dtype=np.float64), effort=eff)

    def pose(self, rv):
        x, y, z, w = _quaternion(rv)
        G = "geometry_msgs/msg/"
        return (self.T[G + "Point"](x=0.0, y=0.0, z=OBJECT_HEIGHT), self.T[G + "Quaternion"](x=x, y=y, z=z, w=w))

    def pose_stamped(self, stamp: float, rv):
        p, q = self.pose(rv)
        G = "geometry_msgs/msg/"
        return self.T[G + "PoseStamped"](header=self.header(stamp, "palm"), pose=self.T[G + "Pose"](position=p,
                                                                                                     orientation=q))

    def tf(self, stamp: float, rv):
        p, q = self.pose(rv)
        G = "geometry_msgs/msg/"
        t = self.T[G + "Transform"](translation=self.T[G + "Vector3"](x=p.x, y=p.y, z=p.z), rotation=q)
        ts = self.T[G + "TransformStamped"](header=self.header(stamp, "palm"), child_frame_id="object", transform=t)
        return self.T["tf2_msgs/msg/TFMessage"](transforms=[ts])

    def string(self, doc) -> object:
        return self.T["std_msgs/msg/String"](data=json.dumps(doc))

    def log(self, doc: dict, seconds: float):
        ts = doc.get("timestamp") or {}
        stamp = self.T["builtin_interfaces/msg/Time"](sec=int(ts.get("sec", 0)), nanosec=int(ts.get("nsec", 0))) \
            if ts else self.time(seconds)
        level = min(max(int(doc.get("level", 2)), 1), 5) * 10  # foxglove.Log 1..5 -> rcl_interfaces/Log 10..50
        return self.T["rcl_interfaces/msg/Log"](stamp=stamp, level=level, name=str(doc.get("name", "postgrasp")),
                                                msg=str(doc.get("message", "")), file=str(doc.get("file", "")),
                                                function="", line=int(doc.get("line", 0)))


def _records(log, times, msgs: _Messages):
    """(topic, bag time ns, message) of every record of ``log``, in no particular order."""
    meta = log.meta
    axes, motors = meta.get("axes") or [], meta.get("motors") or []

    def at(topic: str, i: int, fallback: float) -> int:
        t = times.get(topic, [])
        return t[i] if i < len(t) else round(fallback * 1e9)

    first = float(log.observations[0]["stamp"])
    out = [("/postgrasp/meta", at("/postgrasp/meta", 0, first), msgs.string(meta))]
    target = _rotvec(axes, meta.get("target"))
    if target is not None:
        out.append(("/postgrasp/target_pose", out[0][1], msgs.pose_stamped(first, target)))
    for i, o in enumerate(log.observations):
        stamp = float(o["stamp"])
        t = at("/postgrasp/observation", i, stamp)
        out.append(("/postgrasp/joint_reference", t, msgs.joints(stamp, motors, o["refs"])))
        if o.get("present") is not None or o.get("currents") is not None:
            out.append(("/joint_states", t, msgs.joints(stamp, motors, o.get("present"), o.get("currents"))))
        rv = _rotvec(axes, o.get("pose"))
        if rv is not None:
            out += [("/tf", t, msgs.tf(stamp, rv)), ("/postgrasp/object_pose", t, msgs.pose_stamped(stamp, rv))]
    for i, c in enumerate(log.commands):
        t = at("/postgrasp/command", i, first)
        out.append(("/postgrasp/joint_command", t, msgs.joints(t / 1e9, motors, c["refs"])))
    for topic, docs in (("/postgrasp/plan", log.plans), ("/postgrasp/fault", log.faults)):
        out += [(topic, at(topic, i, first), msgs.string(d)) for i, d in enumerate(docs)]
    for i, d in enumerate(log.logs):
        t = at("/postgrasp/log", i, first)
        out.append(("/rosout", t, msgs.log(d, t / 1e9)))
    if log.stop is not None:
        out.append(("/postgrasp/stop", at("/postgrasp/stop", 0, first), msgs.string(log.stop)))
    return out


def _check_folder(folder) -> Path:
    out = Path(folder)
    if out.exists() and not out.is_dir():
        raise InputError("ros2", str(folder), "exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        raise InputError("ros2", str(folder), "must be a new or empty folder (a bag is written whole)")
    return out


def _made_parents(out: Path) -> list[Path]:
    """Create the missing folders above ``out``; return them, outermost first."""
    missing, p = [], out.absolute().parent
    while not p.exists():
        missing.append(p)
        p = p.parent
    try:
        out.absolute().parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError("ros2", str(out), f"cannot be created ({exc.strerror})") from None
    return missing[::-1]


def export_ros2(log, folder, storage: str = "mcap") -> BagSummary:
    """Write ``log`` as a ROS 2 bag in ``folder`` (new or empty), all or nothing.

    Parameters
    ----------
    log : RunLog
        A log read by :func:`postgrasp.io.mcap.read_log` (complete or cut short).
    folder : str or Path
        The bag folder; created with its parents.  The bag is written in a temporary folder next to
        it and renamed into place, so a failure leaves nothing.
    storage : str
        ``"mcap"`` (default) or ``"sqlite3"`` (for ROS 2 Humble without ``rosbag2_storage_mcap``).

    Returns
    -------
    BagSummary
        The folder, the storage and the message count per topic.

    Raises
    ------
    InputError
        ``rosbags`` missing (the ``ros2`` extra), a bad storage, a folder that exists and is not empty
        or cannot be created.
    LogError
        A log without observations (no joint states, no pose: nothing a bag is for).
    """
    check_rosbags("ros2", str(folder))
    if storage not in STORAGES:
        raise InputError("storage", storage, f"must be one of {', '.join(STORAGES)}")
    out = _check_folder(folder)
    if not log.observations:
        raise LogError(f"{log.path}: no /postgrasp/observation message: a ROS 2 bag needs at least one")
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    msgs = _Messages(get_typestore(Stores.ROS2_HUMBLE))
    records = sorted(_records(log, _log_times(log.path), msgs), key=lambda r: r[1])  # stable: ties keep order
    made = _made_parents(out)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.absolute().parent))
    except OSError as exc:
        _remove(made)
        raise InputError("ros2", str(folder), f"cannot be written ({exc.strerror})") from None
    counts: dict[str, int] = {}
    try:
        bag = tmp / out.name  # the storage file is named after the folder: name it as it will be
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        with Writer(bag, version=8, storage_plugin=plugin) as w:
            conns = {}
            for topic, t, msg in records:
                kind = ROS2_TOPICS[topic]
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, kind, typestore=msgs.ts)
                w.write(conns[topic], t, msgs.ts.serialize_cdr(msg, kind))
                counts[topic] = counts.get(topic, 0) + 1
        os.replace(bag, out)  # onto a missing or empty folder
    except BaseException:
        _remove(made)
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return BagSummary(out, storage, {t: counts[t] for t in ROS2_TOPICS if t in counts})


def _remove(made: list[Path]) -> None:
    for d in reversed(made):
        try:
            d.rmdir()
        except OSError:
            pass
