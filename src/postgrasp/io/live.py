"""The live view: a Foxglove WebSocket server streaming the loop as it runs (pip extra ``live``).

:class:`LiveView` serves, with the official ``foxglove-sdk`` (imported here
only), every channel of the MCAP log (:data:`postgrasp.io.mcap.TOPICS`, the
same JSON messages: :class:`~postgrasp.io.mcap.EpisodeLogger` hands each one
to the view as it writes it) plus what Foxglove's panels understand:

======================= ================================================================
``/postgrasp/tf``       ``foxglove.FrameTransform`` palm → object: the observed pose as a
                        rotation (tilt about palm x, rotation about palm z, twist about
                        palm y, degrees, the MuJoCo hand's convention) of the object held
                        70 mm above the palm
``/postgrasp/scene``    ``foxglove.SceneUpdate``: the palm and the box, for the 3D panel (sent
                        when a viewer subscribes: the entities are frame-locked and
                        live until replaced)
``/postgrasp/log``      (a log channel already) ``foxglove.Log``: faults and the stop
======================= ================================================================

Viewers never slow the loop: :meth:`LiveView.publish` only appends the
message to a bounded queue (the oldest is dropped when it is full) that a
background thread hands to the SDK every few milliseconds; the SDK queues at
most ``backlog`` messages per client and drops the oldest when a client
falls behind.  A slow, stalled or disconnected viewer loses messages; the
loop never waits for it.
``benchmarks/bench_live.py`` measures the loop's overhead with and without
a client attached.
"""

from __future__ import annotations

import collections
import ipaddress
import json
import math
import threading
import time

from ..errors import InputError
from .mcap.schema import TOPICS

__all__ = ["LiveView", "parse_address", "LIVE_TOPICS", "DEFAULT_PORT"]

DEFAULT_PORT = 8765
#: Seconds between the background thread's hand-overs to the SDK.
POLL = 0.005
#: The channels only the live view has (besides the log's).
LIVE_TOPICS = ("/postgrasp/tf", "/postgrasp/scene")
#: Palm and object of the scene (m): the MuJoCo hand's defaults (docs/mujoco.md).
PALM_SIZE = (0.11, 0.18, 0.02)
OBJECT_SIZE = (0.08, 0.05, 0.04)
OBJECT_HEIGHT = 0.07
_AXES = {"tilt": 0, "twist": 1, "rotation": 2}  # pose axis -> palm axis (x, y, z)


def parse_address(value: str, any_host: bool = False, field: str = "live") -> tuple[str, int]:
    """``[HOST:]PORT`` → (host, port); the host must be loopback unless ``any_host``.

    The live view carries the robot's state: serving it beyond this machine
    is an explicit choice (``--live-any-host``).
    """
    text = str(value).strip()
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = "127.0.0.1", text
    host = host.strip("[]") or "127.0.0.1"
    try:
        port = int(port_text)
    except ValueError:
        raise InputError(field, value, "must be [HOST:]PORT with an integer port") from None
    if not 0 <= port <= 65535:
        raise InputError(field, value, "the port must be in 0..65535")
    if not any_host and not _loopback(host):
        raise InputError(field, value, f"host {host} is not a loopback address; the live view carries the robot's "
                                       "state: allow other hosts explicitly with --live-any-host")
    return host, port


def _loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _quaternion(rotvec_deg) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the rotation vector ``rotvec_deg`` (degrees)."""
    v = [math.radians(float(c)) for c in rotvec_deg]
    angle = math.sqrt(sum(c * c for c in v))
    if angle < 1e-12:
        return 0.0, 0.0, 0.0, 1.0
    s = math.sin(angle / 2) / angle
    return v[0] * s, v[1] * s, v[2] * s, math.cos(angle / 2)


class LiveView:
    """A Foxglove WebSocket server for one run.

    Parameters
    ----------
    host, port : str, int
        Where to listen (port 0: any free port; :attr:`port` tells which).
    axes : sequence of str
        The pose axis names (which palm axis each angle turns about).
    name : str
        The server's name shown in Foxglove.
    backlog : int
        Messages queued per client before the oldest are dropped.

    Raises
    ------
    InputError
        The ``live`` extra is missing, or the port cannot be bound (in use).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, axes=("tilt", "rotation"),
                 name: str = "postgrasp", backlog: int = 1024):
        try:
            import foxglove
            from foxglove.channels import FrameTransformChannel, SceneUpdateChannel
        except ModuleNotFoundError as exc:
            raise InputError("live", f"{host}:{port}", f"needs the live extra: pip install 'postgrasp[live]' "
                                                       f"({exc.name})") from None
        self._fx = foxglove
        self.axes = tuple(axes)
        self._subscribed = threading.Event()
        self.context = foxglove.Context()
        self._channels = {}
        for topic, schema in TOPICS.items():
            sch = foxglove.Schema(name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode())
            self._channels[topic] = foxglove.Channel(topic, schema=sch, message_encoding="json", context=self.context)
        self._tf = FrameTransformChannel("/postgrasp/tf", context=self.context)
        self._scene = SceneUpdateChannel("/postgrasp/scene", context=self.context)
        listener = _Listener(self._subscribed)
        self.publish_ns = 0  # time spent in publish(), for benchmarks/bench_live.py
        try:
            self.server = foxglove.start_server(name=name, host=host, port=int(port), context=self.context,
                                                server_listener=listener, message_backlog_size=int(backlog))
        except RuntimeError as exc:
            raise InputError("live", f"{host}:{port}", f"cannot serve there ({_reason(exc)})") from None
        self._listener = listener
        self.host = host
        self.port = int(self.server.port)
        self.closed = False
        self.dropped = 0
        self._queue: collections.deque = collections.deque(maxlen=int(backlog))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._drain, name="postgrasp-live", daemon=True)
        self._thread.start()

    @property
    def topics(self) -> tuple[str, ...]:
        """Every channel served."""
        return (*TOPICS, *LIVE_TOPICS)

    def wait_for_client(self, timeout: float) -> bool:
        """Block until a client subscribes to a channel (True) or ``timeout`` seconds pass (False)."""
        return self._subscribed.wait(max(0.0, float(timeout)))

    def publish(self, topic: str, data: bytes, log_time: int, payload: dict | None = None) -> None:
        """Queue one log message (its JSON ``data``); an observation also updates the transform and the scene.

        Never blocks: when the queue is full the oldest message is dropped
        (counted in :attr:`dropped`).  Nothing is encoded for a channel nobody
        subscribes to; the SDK drops the oldest queued messages of a client
        that falls behind.
        """
        t0 = time.perf_counter_ns()
        q = self._queue
        if len(q) == q.maxlen:
            self.dropped += 1
        q.append((topic, data, log_time, payload))
        self.publish_ns += time.perf_counter_ns() - t0

    def _drain(self) -> None:
        """The background thread: hand queued messages to the SDK (only to channels someone subscribes to)."""
        q = self._queue
        while True:
            stopping = self._stop.wait(POLL)
            while q:
                topic, data, log_time, payload = q.popleft()
                ch = self._channels.get(topic)
                if ch is not None and ch.has_sinks():
                    ch.base.log(data, log_time)
                if topic == "/postgrasp/observation" and payload is not None:
                    self._pose(payload.get("pose"), log_time)
            if stopping:
                return

    def _pose(self, pose, log_time: int) -> None:
        if pose is None:
            return
        m = self._fx.messages
        stamp = m.Timestamp(sec=log_time // 1_000_000_000, nsec=log_time % 1_000_000_000)
        if self._tf.has_sinks():
            rv = [0.0, 0.0, 0.0]
            for name, value in zip(self.axes, pose):
                if name in _AXES and value is not None:
                    rv[_AXES[name]] = float(value)
            x, y, z, w = _quaternion(rv)
            self._tf.log(m.FrameTransform(timestamp=stamp, parent_frame_id="palm", child_frame_id="object",
                                          translation=m.Vector3(x=0.0, y=0.0, z=OBJECT_HEIGHT),
                                          rotation=m.Quaternion(x=x, y=y, z=z, w=w)), log_time=log_time)
        if self._listener.scene_due and self._scene.has_sinks():
            self._listener.scene_due = False
            self._scene.log(self._scene_update(stamp), log_time=log_time)

    def _scene_update(self, stamp):
        m = self._fx.messages
        ident = m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)

        def box(frame, ident_name, size, z, rgba):
            cube = m.CubePrimitive(pose=m.Pose(position=m.Vector3(x=0.0, y=0.0, z=z), orientation=ident),
                                   size=m.Vector3(x=size[0], y=size[1], z=size[2]),
                                   color=m.Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]))
            return m.SceneEntity(timestamp=stamp, frame_id=frame, id=ident_name, frame_locked=True, cubes=[cube])

        return m.SceneUpdate(entities=[box("palm", "palm", PALM_SIZE, -PALM_SIZE[2] / 2, (0.55, 0.55, 0.6, 1.0)),
                                       box("object", "object", OBJECT_SIZE, 0.0, (0.9, 0.5, 0.1, 0.9))])

    def close(self) -> None:
        """Stop the server (clients are disconnected)."""
        if not self.closed:
            self.closed = True
            self._stop.set()
            self._thread.join()  # hands what is queued to the SDK first
            self.server.stop()

    def __enter__(self) -> "LiveView":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _Listener:
    """Tells when a client subscribes (``--live-wait``), and when the scene is to be sent again."""

    def __init__(self, event: threading.Event):
        self.event = event
        self.scene_due = False

    def on_subscribe(self, client, channel) -> None:
        if getattr(channel, "topic", "/postgrasp/scene") == "/postgrasp/scene":
            self.scene_due = True
        self.event.set()

    def on_unsubscribe(self, client, channel) -> None:
        return None

    def on_client_advertise(self, client, channel) -> None:
        return None

    def on_client_unadvertise(self, client, client_channel_id) -> None:
        return None


def _reason(exc: Exception) -> str:
    text = str(exc)
    if "in use" in text.lower():
        return "the port is in use"
    return text.replace("FoxgloveError: ", "")
