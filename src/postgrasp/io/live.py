"""The live view: a Foxglove WebSocket server streaming the loop as it runs (pip extra ``live``).

:class:`LiveView` serves, with the official ``foxglove-sdk`` (imported here
only), every channel of the MCAP log (:data:`postgrasp.io.mcap.TOPICS`, the
same JSON messages: :class:`~postgrasp.io.mcap.EpisodeLogger` hands each one
to the view as it writes it), among them those Foxglove's panels understand
(:data:`LIVE_TOPICS`, built by :mod:`postgrasp.io.scene`, the same in a file):

======================= ================================================================
``/postgrasp/tf``       ``foxglove.FrameTransform`` palm → object at each observation
``/postgrasp/scene``    ``foxglove.SceneUpdate``: the palm and the box, for the 3D panel
                        (written once per log; the view sends it again to each viewer
                        that subscribes later: the entities are frame-locked and live
                        until replaced)
``/postgrasp/log``      ``foxglove.Log``: faults and the stop
======================= ================================================================

The protocol: foxglove-sdk (0.30) speaks the subprotocol ``foxglove.sdk.v1``, the renamed
``foxglove.websocket.v1`` (the same messages).  A client that offers only the old name (older
Foxglove and Lichtblick versions, ``foxglove-websocket`` clients) is served too: the gate offers
both names to the SDK and answers with the old one when the SDK chose the new one
(:data:`SUBPROTOCOLS`).  A client that offers neither gets HTTP 400 and a one-line body naming
them (counted as ``subprotocol``).

Viewers never slow the loop: :meth:`LiveView.publish` only appends the
message to a bounded queue (the oldest is dropped when it is full) that a
background thread hands to the SDK every few milliseconds; the SDK queues at
most ``backlog`` messages per client and drops the oldest when a client
falls behind.  A slow, stalled or disconnected viewer loses messages; the
loop never waits for it.
``benchmarks/bench_live.py`` measures the loop's overhead with and without
a client attached.

The SDK's server neither checks a browser's ``Origin`` (any web page the
operator opens could read the stream) nor lets go of a connection that never
completes its handshake (one idle TCP connection blocks its ``stop()``).  So
clients reach it through :class:`OriginGate`, a small relay of ours on the
public port: it reads each request's head within :data:`HANDSHAKE_TIMEOUT`
seconds (at most :data:`MAX_HEAD` bytes), answers ``403`` to an origin that is
not allowed (:func:`origin_allowed`: loopback origins, and those given;
a request without ``Origin`` is a non-browser client and is let through),
relays the rest byte for byte to the SDK on a private loopback port with
bounded buffers (:data:`RELAY_BUFFER` per direction: a client that stops
reading stops the relay from reading for it, and the SDK drops that client's
oldest messages), and on :meth:`LiveView.close` closes every client socket
before the SDK's server is stopped.
"""

from __future__ import annotations

import collections
import errno
import ipaddress
import json
import os
import select
import socket
import struct
import threading
import time
from urllib.parse import urlsplit

from ..errors import InputError
from .mcap.schema import TOPICS

__all__ = ["DEFAULT_PORT", "LIVE_TOPICS", "SUBPROTOCOLS", "LiveView", "OriginGate", "host_port", "origin_allowed",
           "parse_address", "parse_origin", "ws_url"]

DEFAULT_PORT = 8765
#: Seconds a new connection has to send its whole WebSocket handshake request.
HANDSHAKE_TIMEOUT = 2.0
#: Largest handshake request head (bytes).
MAX_HEAD = 16384
#: Bytes the gate buffers per client and direction before it stops reading the other side.
RELAY_BUFFER = 1 << 20
#: Seconds the gate relays the SDK's answer to a close before it closes the sockets anyway.
CLOSE_GRACE = 0.5
#: Seconds between the background thread's hand-overs to the SDK.
POLL = 0.005
#: The channels for Foxglove's 3D panel (:mod:`postgrasp.io.scene`; in the log too, since issue 23).
LIVE_TOPICS = ("/postgrasp/tf", "/postgrasp/scene")
_SCENE = "/postgrasp/scene"
#: The WebSocket subprotocols a client may offer: the SDK's, and its former name (same messages).
SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")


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


def ws_url(host: str, port: int) -> str:
    """The ``ws://`` URL of ``host:port``; an IPv6 address in brackets (``ws://[::1]:8765``)."""
    host = str(host).strip("[]")
    return f"ws://[{host}]:{int(port)}" if ":" in host else f"ws://{host}:{int(port)}"


def host_port(peer) -> str:
    """A socket address ``(host, port, ...)`` as text: ``127.0.0.1:50312``, ``[::1]:50312``."""
    if isinstance(peer, tuple) and len(peer) >= 2:
        host = str(peer[0])
        return f"[{host}]:{peer[1]}" if ":" in host else f"{host}:{peer[1]}"
    return str(peer)


def _loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def parse_origin(value: str, field: str = "--live-origin") -> str:
    """An origin to allow, ``scheme://host[:port]`` (http or https), normalised; InputError otherwise."""
    text = str(value).strip().rstrip("/")
    try:
        u = urlsplit(text)
        port = u.port
    except ValueError:
        u, port = None, None
    if u is None or u.scheme not in ("http", "https") or not u.hostname or u.path or u.query or u.fragment \
            or u.username is not None:
        raise InputError(field, value, "must be an origin scheme://host[:port] with scheme http or https, "
                                       "e.g. https://app.foxglove.dev")
    host = f"[{u.hostname}]" if ":" in u.hostname else u.hostname
    return f"{u.scheme}://{host}" + (f":{port}" if port is not None else "")


def origin_allowed(origin: str | None, allowed=()) -> bool:
    """Whether a WebSocket handshake's ``Origin`` may connect.

    No header (None): a non-browser client (a browser always sends one), allowed.  An http(s) origin
    whose host is loopback (``localhost``, ``127.0.0.0/8``, ``[::1]``; any port) is allowed, as is one
    of ``allowed`` (origins as :func:`parse_origin` normalises them); anything else (``null``, other
    hosts or schemes) is refused.
    """
    if origin is None:
        return True
    try:
        norm = parse_origin(origin, "Origin")
    except InputError:
        return False
    if norm in allowed:
        return True
    host = urlsplit(norm).hostname or ""
    return _loopback(host)


class OriginGate:
    """The relay in front of the SDK's server (see the module docstring).

    Parameters
    ----------
    host, port : str, int
        Where clients connect (port 0: any free port; :attr:`port` tells which).
    upstream_port : int
        The SDK's server on 127.0.0.1.
    allowed : sequence of str
        Origins allowed besides loopback ones (normalised by :func:`parse_origin`).
    on_refused : callable, optional
        ``on_refused(reason, value, peer)`` for each refused connection (from the gate's thread);
        ``value`` is the header refused: the ``Origin`` for ``origin``, the offered subprotocols
        (``Sec-WebSocket-Protocol``, None without one) for ``subprotocol``, else None.

    Attributes
    ----------
    refused : collections.Counter
        Refused connections by reason: ``origin`` (HTTP 403), ``subprotocol`` (none of
        :data:`SUBPROTOCOLS` offered, HTTP 400), ``handshake_timeout`` (no complete request within
        :data:`HANDSHAKE_TIMEOUT`), ``oversize`` (a head over :data:`MAX_HEAD`, HTTP 431).
    relayed : int
        Connections handed to the SDK.
    renamed : int
        Of those, connections that offered only ``foxglove.websocket.v1`` and were answered with it.

    Raises
    ------
    OSError
        The address cannot be bound.
    """

    def __init__(self, host: str, port: int, upstream_port: int, allowed=(), on_refused=None):
        family, kind, proto, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM,
                                                          flags=socket.AI_PASSIVE)[0]
        self._sock = socket.socket(family, kind, proto)
        try:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._sock.bind(addr)
            self._sock.listen(64)
        except OSError:
            self._sock.close()
            raise
        self._sock.setblocking(False)
        self.port = int(self._sock.getsockname()[1])
        self.upstream_port = int(upstream_port)
        self.allowed = tuple(allowed)
        self.on_refused = on_refused
        self.refused: collections.Counter = collections.Counter()
        self.relayed = 0
        self.renamed = 0
        self._conns: list[_Conn] = []
        self._wake_r, self._wake_w = socket.socketpair()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="postgrasp-live-gate", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop accepting and close every client's socket (and its relay to the SDK).

        Connections still in their handshake are closed at once; relayed ones get a WebSocket close
        (code 1001, going away) sent to the SDK, whose answer is relayed for up to
        :data:`CLOSE_GRACE` seconds, so that both ends see a clean close; then every socket is closed.
        """
        if not self._stop.is_set():
            self._stop.set()
            try:
                self._wake_w.send(b"x")
            except OSError:
                pass
            self._thread.join()
            self._wake_w.close()

    def _serve(self) -> None:
        try:
            while not self._stop.is_set():
                self._once()
            self._sock.close()
            for c in self._conns:
                if c.upstream is None:
                    c.close()
                else:
                    c.to_upstream += _close_frame()
            end = time.monotonic() + CLOSE_GRACE
            while time.monotonic() < end and any(not c.closed for c in self._conns):
                self._once(accept=False)
        finally:
            for c in self._conns:
                c.close()
            self._conns.clear()
            self._sock.close()
            self._wake_r.close()

    def _once(self, accept: bool = True) -> None:
        """One select round: accept, read handshakes, relay, expire handshakes that take too long."""
        rl, wl, owner = ([self._sock] if accept else []) + [self._wake_r], [], {}
        for c in self._conns:
            for sock, read, write in c.interest():
                owner[sock] = c
                if read:
                    rl.append(sock)
                if write:
                    wl.append(sock)
        r, w, _ = select.select(rl, wl, [], 0.05)
        if self._wake_r in r:
            self._wake_r.recv(64)
        if accept and self._sock in r:
            self._accept()
        for sock in w:
            owner[sock].flush(sock)
        relayed = False
        for sock in r:
            c = owner.get(sock)
            if c is not None and not c.closed:
                if c.upstream is None:
                    self._handshake(c)
                else:
                    c.pump(sock)
                    relayed = True
        now = time.monotonic()
        for c in self._conns:
            if c.upstream is None and not c.closed and now - c.since > HANDSHAKE_TIMEOUT:
                self._refuse(c, "handshake_timeout", None, b"")
        self._conns = [c for c in self._conns if not c.closed]
        if relayed and accept:
            self._stop.wait(POLL)  # batch what arrives meanwhile: a few rounds per step of the loop, not one per message

    def _accept(self) -> None:
        try:
            client, peer = self._sock.accept()
        except (BlockingIOError, InterruptedError, ConnectionAbortedError):
            return
        client.setblocking(False)
        self._conns.append(_Conn(client, peer))

    def _handshake(self, c: _Conn) -> None:
        data = _recv(c.client, 4096)
        if data is None:
            return
        if not data:
            c.close()
            return
        c.head += data
        end = c.head.find(b"\r\n\r\n")
        if end < 0:
            if len(c.head) > MAX_HEAD:
                self._refuse(c, "oversize", None, b"HTTP/1.1 431 Request Header Fields Too Large\r\n")
            return
        head = bytes(c.head[:end])
        origin = _header(head, b"origin")
        if not origin_allowed(origin, self.allowed):
            self._refuse(c, "origin", origin, b"HTTP/1.1 403 Forbidden\r\n")
            return
        offered = _protocols(head)
        if not set(offered) & set(SUBPROTOCOLS):
            text = ", ".join(offered) if offered else None
            body = (f"postgrasp live view: offer the WebSocket subprotocol {SUBPROTOCOLS[0]} (or {SUBPROTOCOLS[1]}); "
                    f"offered: {text or 'none'}\n").encode()
            self._refuse(c, "subprotocol", text, b"HTTP/1.1 400 Bad Request\r\n", body)
            return
        try:
            up = socket.create_connection(("127.0.0.1", self.upstream_port), timeout=1.0)
        except OSError:
            c.close()
            return
        up.setblocking(False)
        if SUBPROTOCOLS[0] not in offered:  # only the old name: offer both, answer with the old one
            c.rename = True
            self.renamed += 1
            c.head[:end] = _with_protocols(head, SUBPROTOCOLS)
        c.upstream, c.to_upstream = up, bytearray(c.head)
        self.relayed += 1

    def _refuse(self, c: _Conn, reason: str, value, status: bytes, body: bytes = b"") -> None:
        self.refused[reason] += 1
        if self.on_refused is not None:
            self.on_refused(reason, value, c.peer)
        if status:
            kind = b"Content-Type: text/plain; charset=utf-8\r\n" if body else b""
            try:
                c.client.send(status + kind + b"Content-Length: %d\r\nConnection: close\r\n\r\n" % len(body) + body)
            except OSError:
                pass
        c.close()


def _close_frame() -> bytes:
    """A client's WebSocket close frame (masked, as clients must), code 1001 "going away"."""
    mask = os.urandom(4)
    payload = struct.pack("!H", 1001)
    return b"\x88\x82" + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload))


def _protocols(head: bytes) -> list[str]:
    """The subprotocols a request head offers (every ``Sec-WebSocket-Protocol`` header, comma-separated)."""
    names = []
    for line in head.split(b"\r\n")[1:]:
        key, sep, value = line.partition(b":")
        if sep and key.strip().lower() == b"sec-websocket-protocol":
            names += [p.strip() for p in value.decode("latin-1").split(",") if p.strip()]
    return names


def _with_protocols(head: bytes, names) -> bytes:
    """``head`` with its ``Sec-WebSocket-Protocol`` headers replaced by one offering ``names``."""
    lines = [line for line in head.split(b"\r\n")
             if line.partition(b":")[0].strip().lower() != b"sec-websocket-protocol"]
    return b"\r\n".join([*lines, b"Sec-WebSocket-Protocol: " + ", ".join(names).encode()])


def _renamed_answer(head: bytes) -> bytes:
    """The SDK's handshake answer with the subprotocol it chose, ``foxglove.sdk.v1``, named by its old name."""
    lines = head.split(b"\r\n")
    for i, line in enumerate(lines):
        key, sep, value = line.partition(b":")
        if sep and key.strip().lower() == b"sec-websocket-protocol" and value.strip() == SUBPROTOCOLS[0].encode():
            lines[i] = key + b": " + SUBPROTOCOLS[1].encode()
    return b"\r\n".join(lines)


def _header(head: bytes, name: bytes) -> str | None:
    """The value of header ``name`` (lower case) in a request head, or None."""
    for line in head.split(b"\r\n")[1:]:
        key, sep, value = line.partition(b":")
        if sep and key.strip().lower() == name:
            return value.strip().decode("latin-1")
    return None


def _recv(sock: socket.socket, n: int) -> bytes | None:
    """What a non-blocking socket has (at most ``n`` bytes): None when nothing yet, ``b""`` when it is closed
    or failed."""
    try:
        return sock.recv(n)
    except (BlockingIOError, InterruptedError):
        return None
    except OSError:
        return b""


class _Conn:
    """One client of the gate: its socket, its relay to the SDK once admitted, and bounded buffers."""

    def __init__(self, client: socket.socket, peer):
        self.client = client
        self.peer = peer
        self.since = time.monotonic()
        self.head = bytearray()
        self.upstream: socket.socket | None = None
        self.to_upstream = bytearray()
        self.to_client = bytearray()
        self.rename = False  # the SDK's answer still to be renamed (the client offered only the old subprotocol)
        self.answer = bytearray()  # the SDK's answer head so far, while it is to be renamed
        self.closed = False

    def interest(self):
        """(socket, read?, write?) for select: read only while the other side's buffer has room."""
        if self.closed:
            return []
        if self.upstream is None:
            return [(self.client, True, False)]
        return [(self.client, len(self.to_upstream) < RELAY_BUFFER, bool(self.to_client)),
                (self.upstream, len(self.to_client) < RELAY_BUFFER, bool(self.to_upstream))]

    def pump(self, sock: socket.socket) -> None:
        """Read what ``sock`` has into the other side's buffer (EOF or an error closes both)."""
        data = _recv(sock, 65536)
        if data is None:
            return
        if not data:
            self.close()
        elif sock is self.client:
            self.to_upstream += data
        elif self.rename:
            self._rename(data)
        else:
            self.to_client += data

    def _rename(self, data: bytes) -> None:
        """Collect the SDK's answer head, rename its subprotocol, then relay as usual (frames untouched)."""
        self.answer += data
        end = self.answer.find(b"\r\n\r\n")
        if end < 0 and len(self.answer) <= MAX_HEAD:
            return
        if end >= 0:
            self.to_client += _renamed_answer(bytes(self.answer[:end])) + self.answer[end:]
        else:  # not an HTTP answer: relay it unchanged
            self.to_client += self.answer
        self.answer.clear()
        self.rename = False

    def flush(self, sock: socket.socket) -> None:
        """Send what can be sent now to ``sock`` without blocking."""
        if self.closed:
            return
        buf = self.to_client if sock is self.client else self.to_upstream
        try:
            n = sock.send(buf)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self.close()
            return
        del buf[:n]

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            if self.to_client:  # best effort: what the SDK sent last (its close frame) without blocking
                try:
                    self.client.send(self.to_client)
                except OSError:
                    pass
            for sock in (self.client, self.upstream):
                if sock is not None:
                    try:
                        sock.close()
                    except OSError:
                        pass


class LiveView:
    """A Foxglove WebSocket server for one run.

    Parameters
    ----------
    host, port : str, int
        Where to listen (port 0: any free port; :attr:`port` tells which).
    axes : sequence of str
        The pose axis names.  Not needed any more (the transforms are the logger's, from its
        config's axes, :mod:`postgrasp.io.scene`); accepted so that callers keep working.
    name : str
        The server's name shown in Foxglove.
    backlog : int
        Messages queued per client before the oldest are dropped.
    origins : sequence of str
        Browser origins allowed besides loopback ones (:func:`parse_origin`).
    on_refused : callable, optional
        ``on_refused(reason, origin, peer)`` for each connection the gate refuses (:class:`OriginGate`).

    Raises
    ------
    InputError
        The ``live`` extra is missing, an origin is not one, or the port cannot be bound (in use).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, axes=("tilt", "rotation"),
                 name: str = "postgrasp", backlog: int = 1024, origins=(), on_refused=None):
        try:
            import foxglove
        except ModuleNotFoundError as exc:
            raise InputError("live", f"{host}:{port}", f"needs the live extra: pip install 'postgrasp[live]' "
                                                       f"({exc.name})") from None
        self.origins = tuple(parse_origin(o) for o in origins)
        self.axes = tuple(axes)
        self._subscribed = threading.Event()
        self.context = foxglove.Context()
        self._channels = {}
        for topic, schema in TOPICS.items():
            sch = foxglove.Schema(name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode())
            self._channels[topic] = foxglove.Channel(topic, schema=sch, message_encoding="json", context=self.context)
        self._scene: bytes | None = None  # the scene written last, for viewers that subscribe later
        listener = _Listener(self._subscribed)
        self.publish_ns = 0  # time spent in publish(), for benchmarks/bench_live.py
        try:
            self.gate = OriginGate(host, int(port), 0, self.origins, on_refused)
        except OSError as exc:
            raise InputError("live", f"{host}:{port}", f"cannot serve there ({_reason(exc)})") from None
        try:  # the SDK's server, reached only through the gate
            self.server = foxglove.start_server(name=name, host="127.0.0.1", port=0, context=self.context,
                                                server_listener=listener, message_backlog_size=int(backlog))
        except RuntimeError as exc:
            self.gate.close()
            raise InputError("live", f"{host}:{port}", f"cannot serve there ({_reason(exc)})") from None
        self.gate.upstream_port = int(self.server.port)
        self._listener = listener
        self.host = host
        self.port = self.gate.port
        self.closed = False
        self.dropped = 0
        self._queue: collections.deque = collections.deque(maxlen=int(backlog))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._drain, name="postgrasp-live", daemon=True)
        self._thread.start()

    @property
    def topics(self) -> tuple[str, ...]:
        """Every channel served (the log's, :data:`LIVE_TOPICS` among them)."""
        return tuple(TOPICS)

    @property
    def url(self) -> str:
        """Where viewers connect, e.g. ``ws://127.0.0.1:8765`` or ``ws://[::1]:8765``."""
        return ws_url(self.host, self.port)

    def wait_for_client(self, timeout: float) -> bool:
        """Block until a client subscribes to a channel (True) or ``timeout`` seconds pass (False)."""
        return self._subscribed.wait(max(0.0, float(timeout)))

    def publish(self, topic: str, data: bytes, log_time: int) -> None:
        """Queue one log message (its JSON ``data``, its log time in Unix ns).

        Never blocks: when the queue is full the oldest message is dropped
        (counted in :attr:`dropped`).  Nothing is encoded for a channel nobody
        subscribes to; the SDK drops the oldest queued messages of a client
        that falls behind.
        """
        t0 = time.perf_counter_ns()
        q = self._queue
        if len(q) == q.maxlen:
            self.dropped += 1
        q.append((topic, data, log_time))
        self.publish_ns += time.perf_counter_ns() - t0

    def _drain(self) -> None:
        """The background thread: hand queued messages to the SDK (only to channels someone subscribes to),
        and the scene again to a viewer that subscribed after it was written."""
        q = self._queue
        scene = self._channels[_SCENE]
        while True:
            stopping = self._stop.wait(POLL)
            if self._listener.scene_due and self._scene is not None and scene.has_sinks():
                self._listener.scene_due = False  # before what is queued: the entities, then their transforms
                scene.base.log(self._scene, time.time_ns())
            while q:
                topic, data, log_time = q.popleft()
                ch = self._channels.get(topic)
                if topic == _SCENE:
                    self._scene = data
                    self._listener.scene_due = False
                if ch is not None and ch.has_sinks():
                    ch.base.log(data, log_time)
            if stopping:
                return

    @property
    def refused(self) -> collections.Counter:
        """Connections refused by the gate, by reason (:class:`OriginGate`)."""
        return self.gate.refused

    def close(self) -> None:
        """Stop the server: every client socket is closed first, so no client can hold the stop up."""
        if not self.closed:
            self.closed = True
            self._stop.set()
            self._thread.join()  # hands what is queued to the SDK first
            self.gate.close()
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
        if getattr(channel, "topic", _SCENE) == _SCENE:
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
    if "in use" in text.lower() or getattr(exc, "errno", None) == errno.EADDRINUSE:
        return "the port is in use"
    return text.replace("FoxgloveError: ", "")
