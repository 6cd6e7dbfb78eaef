"""Pose sources: the protocol, a UDP/JSON stream, a plant-backed source, and reading validation.

The UDP source listens for datagrams holding one JSON object each::

    {"pose": [tilt_deg, rotation_deg], "stamp": 1765617000.123}

``pose`` has one JSON number per planner pose axis, in degrees; ``stamp`` is the
time of the measurement in seconds since the Unix epoch (the sender's clock,
which must be synchronised with this machine's, e.g. by NTP or chrony; on
one machine it is the same clock).  With a shared key the datagram is that JSON
text, a newline and the 64 lowercase hex digits of its HMAC-SHA256 under the key.
:class:`UdpPoseSender` is a reference sender.

Only the allowed senders count (an address, or an address and port); the first of
them heard is *the* stream, and datagrams from another address:port are a second
stream: from then on no pose of either is used (reason ``second_stream``), the
runtime stops the run (``pose_conflict``) and ``hand check`` fails.  Every reading
goes through :class:`PoseValidator`: a malformed message (not exactly
``{"pose": [numbers], "stamp": number}``, more than :data:`MAX_DATAGRAM` bytes,
nested deeper), a non-finite value, an angle beyond ``max_abs_deg``, a stamp
more than ``max_age_ms`` old (or in the future), a stamp not later than the last
accepted one (``replay``), or a jump larger than ``max_jump_deg`` on any axis from
the last accepted reading is rejected, counted and remembered with its reason.
Rejected readings never reach the planner.
"""

from __future__ import annotations

import collections
import hashlib
import hmac
import ipaddress
import json
import math
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import ConfigError
from . import PoseRejected

__all__ = ["PoseReading", "PoseValidator", "PoseSource", "UdpPoseSource", "UdpPoseSender", "PlantPoseSource",
           "MAX_DATAGRAM", "STREAM_REASONS", "parse_sender", "default_senders", "load_key", "sign"]

#: Largest datagram accepted, bytes (a pose message is well under 200).
MAX_DATAGRAM = 4096
#: Rejections that mean the datagram is not the configured stream's (``hand check`` fails on them).
STREAM_REASONS = ("sender", "auth", "second_stream")
#: Shortest shared key, bytes.
MIN_KEY_BYTES = 16
_WILDCARDS = ("", "0.0.0.0")
_REAL = (int, float, np.integer, np.floating)


def parse_sender(text: object, field: str = "pose_source.senders") -> str:
    """An allowed sender, ``"host"`` or ``"host:port"``, as ``"ip"`` or ``"ip:port"`` (IPv4; a name is resolved).

    Raises
    ------
    ConfigError
        Not a string, a bad port, or a name that does not resolve.
    """
    if not isinstance(text, str) or not text.strip():
        raise ConfigError(field, text, 'must be "host" or "host:port"')
    host, sep, port = text.strip().rpartition(":")
    if not sep:
        host, port = port, ""
    if sep and not (port.isdigit() and 1 <= int(port) <= 65535):
        raise ConfigError(field, text, "has no valid port (1..65535) after the colon")
    try:
        ip = str(ipaddress.IPv4Address(host))
    except ValueError:
        try:
            ip = socket.gethostbyname(host)
        except (OSError, UnicodeError):
            raise ConfigError(field, text, f"host {host!r} does not resolve to an IPv4 address") from None
    return f"{ip}:{int(port)}" if port else ip


def default_senders(host: str) -> tuple[str, ...]:
    """The senders allowed when none are configured: the listening host, loopback when it is a wildcard."""
    return (parse_sender("127.0.0.1" if host in _WILDCARDS else host, "pose_source.host"),)


def load_key(path: str | Path, field: str = "pose_source.key_file") -> bytes:
    """The shared key in ``path``: its bytes, surrounding whitespace stripped (at least 16 bytes)."""
    try:
        key = Path(path).read_bytes().strip()
    except OSError as exc:
        raise ConfigError(field, str(path), f"cannot be read ({exc.strerror})") from None
    if len(key) < MIN_KEY_BYTES:
        raise ConfigError(field, str(path), f"holds {len(key)} bytes; a key needs at least {MIN_KEY_BYTES} "
                                            "(e.g. head -c 32 /dev/urandom | base64 > pose.key)")
    return key


def sign(payload: bytes, key: bytes) -> bytes:
    """``payload``, a newline and the hex HMAC-SHA256 of ``payload`` under ``key`` (the signed wire format)."""
    return payload + b"\n" + hmac.new(key, payload, hashlib.sha256).hexdigest().encode()


@dataclass(frozen=True)
class PoseReading:
    """One accepted pose.

    Attributes
    ----------
    pose : ndarray, shape (D,)
        Degrees.
    stamp : float
        Measurement time, Unix seconds (sender's clock).
    received : float
        ``time.monotonic()`` when it was accepted.
    """

    pose: np.ndarray
    stamp: float
    received: float


def _number(v) -> float:
    """A real number (not a bool, not a string) as a float; TypeError/OverflowError otherwise."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, _REAL):
        raise TypeError(v)
    return float(v)


class PoseValidator:
    """The checks every pose reading passes before it is used.

    Parameters
    ----------
    dim : int
        Pose dimension D.
    max_age_s : float
        Readings older (or newer) than this relative to ``clock()`` are stale.
    max_jump_deg : float
        Largest physically possible change, on any axis, from the last accepted reading.
    clock : callable
        Unix time now (default :func:`time.time`).
    max_abs_deg : float
        Largest plausible magnitude of any pose angle.

    Stamps must increase: a stamp not later than the last accepted one is a ``replay``.
    """

    def __init__(self, dim: int, max_age_s: float, max_jump_deg: float, clock=time.time, max_abs_deg: float = 180.0):
        self.dim = dim
        self.max_abs_deg = max_abs_deg
        self.max_age_s = max_age_s
        self.max_jump_deg = max_jump_deg
        self.clock = clock
        self.last: np.ndarray | None = None
        self.last_stamp: float | None = None
        self.accepted = 0
        self.rejected: collections.Counter = collections.Counter()

    def check(self, pose, stamp) -> np.ndarray:
        """Return the pose as float64, or raise :class:`~postgrasp.hardware.PoseRejected`."""
        try:
            if not isinstance(pose, (list, tuple, np.ndarray)):
                raise TypeError(pose)
            values = pose.tolist() if isinstance(pose, np.ndarray) else pose
            if isinstance(pose, np.ndarray) and (pose.ndim != 1 or pose.dtype.kind not in "fiu"):
                raise TypeError(pose)
            arr = np.array([_number(v) for v in values], dtype=float)
            stamp = _number(stamp)
        except (TypeError, ValueError, OverflowError):
            self.reject("malformed", f"pose {_short(pose)}, stamp {_short(stamp)} must be a list of numbers and a "
                                     "number")
        if arr.shape != (self.dim,):
            self.reject("malformed", f"pose has {arr.size} values, expected {self.dim}")
        if not np.all(np.isfinite(arr)) or not math.isfinite(stamp):
            self.reject("non_finite", f"pose {arr.tolist()} at stamp {stamp!r} is not finite")
        if np.max(np.abs(arr)) > self.max_abs_deg:
            self.reject("out_of_range", f"pose {arr.tolist()} exceeds ±{self.max_abs_deg:g}°")
        age = self.clock() - stamp
        if abs(age) > self.max_age_s:
            what = "old" if age > 0 else "in the future"
            self.reject("stale", f"stamp is {abs(age) * 1000:.0f} ms {what} (limit {self.max_age_s * 1000:.0f} ms)")
        if self.last_stamp is not None and stamp <= self.last_stamp:
            self.reject("replay", f"stamp {stamp:.6f} is {(self.last_stamp - stamp) * 1000:.1f} ms before the last "
                                  f"accepted {self.last_stamp:.6f} (stamps must increase)")
        if self.last is not None:
            jump = float(np.max(np.abs(arr - self.last)))
            if jump > self.max_jump_deg:
                self.reject("jump", f"pose {np.round(arr, 3).tolist()} is {jump:.2f}° from the last accepted "
                                    f"{np.round(self.last, 3).tolist()} (limit {self.max_jump_deg:g}°)")
        self.last, self.last_stamp = arr, stamp
        self.accepted += 1
        return arr

    def reject(self, reason: str, detail: str):
        """Count a rejection and raise it as :class:`~postgrasp.hardware.PoseRejected`."""
        self.rejected[reason] += 1
        raise PoseRejected(reason, detail)


def _short(value, n: int = 60) -> str:
    try:
        text = repr(value)
    except ValueError:  # an int past Python's int-to-str digit limit
        return f"<{type(value).__name__} too long to show>"
    return text if len(text) <= n else text[:n] + "..."


@runtime_checkable
class PoseSource(Protocol):
    """Where the runtime gets object poses."""

    def open(self) -> None:
        """Start receiving."""
        ...

    def latest(self) -> PoseReading | None:
        """The last valid reading received, if any (without waiting)."""
        ...

    def wait(self, after: float, deadline: float) -> PoseReading | None:
        """The latest valid reading received after ``after`` (monotonic), waiting until ``deadline`` at most."""
        ...

    def rejections(self) -> list[PoseRejected]:
        """Rejections since the last call (and forget them)."""
        ...

    def close(self) -> None:
        """Stop receiving."""
        ...


class UdpPoseSource:
    """JSON pose datagrams on ``host:port`` (see the module docstring).

    A background thread receives, checks and validates; the runtime waits for
    fresh readings with :meth:`wait`.  ``port = 0`` picks a free port
    (see :attr:`address` after :meth:`open`).

    Parameters
    ----------
    host, port : str, int
        Where to listen.
    validator : PoseValidator
    senders : sequence of str, optional
        The allowed senders, ``"ip"`` or ``"ip:port"`` (:func:`parse_sender`); default
        :func:`default_senders` of ``host``.
    key : bytes, optional
        The shared key: every datagram must carry its HMAC (:func:`sign`).

    Attributes
    ----------
    stream : tuple of (str, int) or None
        The sender address:port that is the stream (the first allowed one heard).
    conflict : str or None
        Why no pose is used any more (a second stream was heard).
    """

    def __init__(self, host: str, port: int, validator: PoseValidator, senders=None, key: bytes | None = None):
        self.host = host
        self.port = port
        self.validator = validator
        self.senders = tuple(parse_sender(s) for s in senders) if senders else None
        self.key = key
        self.sock: socket.socket | None = None
        self.address: tuple[str, int] | None = None
        self.stream: tuple[str, int] | None = None
        self.conflict: str | None = None
        self._latest: PoseReading | None = None
        self._cond = threading.Condition()
        self._rejections: collections.deque = collections.deque(maxlen=256)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.received = 0

    def open(self) -> None:
        if self.senders is None:
            self.senders = default_senders(self.host)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((self.host, self.port))
        except OSError as exc:
            sock.close()
            raise ConfigError("pose_source.port", self.port,
                              f"cannot listen on {self.host}:{self.port} ({exc.strerror})") from None
        sock.settimeout(0.05)
        self.sock = sock
        self.address = sock.getsockname()
        self._thread = threading.Thread(target=self._serve, name="pose-udp", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        assert self.sock is not None
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM + 1)
            except socket.timeout:
                continue
            except OSError:
                return
            self.received += 1
            try:
                try:
                    reading = self._reading(data, addr)
                except PoseRejected:
                    raise
                except Exception as exc:  # noqa: BLE001 (whatever one datagram holds, the stream goes on)
                    self.validator.reject("malformed", f"{type(exc).__name__} on {_short(data[:60])}")
            except PoseRejected as exc:
                with self._cond:
                    self._rejections.append(exc)
                continue
            with self._cond:
                if self.conflict is None:
                    self._latest = reading
                    self._cond.notify_all()

    def _reading(self, data: bytes, addr: tuple[str, int]) -> PoseReading:
        """The checks of one datagram in order: sender, size, MAC, one stream, JSON, the validator."""
        v = self.validator
        ip, port = addr[0], int(addr[1])
        assert self.senders is not None
        if ip not in self.senders and f"{ip}:{port}" not in self.senders:
            v.reject("sender", f"datagram from {ip}:{port}, not an allowed sender ({', '.join(self.senders)})")
        if len(data) > MAX_DATAGRAM:
            v.reject("malformed", f"datagram from {ip}:{port} exceeds {MAX_DATAGRAM} bytes")
        if self.key is not None:
            data, sep, mac = data.rpartition(b"\n")
            good = hmac.new(self.key, data, hashlib.sha256).hexdigest().encode()
            if not sep or not hmac.compare_digest(mac, good):
                v.reject("auth", f"datagram from {ip}:{port} has {'a wrong' if sep else 'no'} HMAC-SHA256")
        self._claim((ip, port))
        if data.count(b"[") > 1 or data.count(b"{") > 1:
            v.reject("malformed", f'nested deeper than {{"pose": [...], "stamp": ...}}: {_short(data[:60])}')
        try:
            msg = json.loads(data)
        except (ValueError, UnicodeDecodeError, RecursionError):
            v.reject("malformed", f"not JSON: {_short(data[:60])}")
        if not isinstance(msg, dict) or set(msg) != {"pose", "stamp"}:
            v.reject("malformed", f"needs exactly the keys pose and stamp: {_short(msg, 80)}")
        pose = v.check(msg["pose"], msg["stamp"])
        return PoseReading(pose, float(msg["stamp"]), time.monotonic())

    def _claim(self, addr: tuple[str, int]) -> None:
        """The first allowed sender is the stream; another address:port ends the use of both."""
        if self.stream is None:
            self.stream = addr
        elif addr != self.stream and self.conflict is None:
            with self._cond:
                self.conflict = (f"a second stream from {addr[0]}:{addr[1]} besides {self.stream[0]}:"
                                 f"{self.stream[1]}; no pose from either is used (stop the other sender)")
                self._latest = None
        if self.conflict is not None:
            self.validator.reject("second_stream", self.conflict)

    def latest(self) -> PoseReading | None:
        with self._cond:
            return self._latest

    def wait(self, after: float, deadline: float) -> PoseReading | None:
        with self._cond:
            while True:
                r = self._latest
                if r is not None and r.received > after:
                    return r
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.05))

    def rejections(self) -> list[PoseRejected]:
        with self._cond:
            out = list(self._rejections)
            self._rejections.clear()
            return out

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self.sock is not None:
            self.sock.close()
            self.sock = None


class UdpPoseSender:
    """Send poses the way :class:`UdpPoseSource` expects (a reference for tracker integrations).

    Parameters
    ----------
    host, port : str, int
        The pose source's address.
    key : bytes, optional
        The shared key: every datagram is signed (:func:`sign`).
    bind : tuple of (str, int), optional
        The local address to send from (default: any, an ephemeral port).
    """

    def __init__(self, host: str, port: int, key: bytes | None = None, bind: tuple[str, int] | None = None):
        self.addr = (host, port)
        self.key = key
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if bind is not None:
            self.sock.bind(bind)

    def send(self, pose, stamp: float | None = None) -> None:
        msg = {"pose": [float(v) for v in pose], "stamp": time.time() if stamp is None else float(stamp)}
        self.send_raw(json.dumps(msg).encode())

    def send_raw(self, data: bytes) -> None:
        """Send ``data`` as it is (signed, with a key)."""
        try:
            self.sock.sendto(data if self.key is None else sign(data, self.key), self.addr)
        except OSError:
            pass  # nobody listening yet: datagrams are fire-and-forget

    def close(self) -> None:
        self.sock.close()


class PlantPoseSource:
    """``kind = "plant"``: the pose of the simulated plant behind a :class:`~.motors.ReferenceFollower`."""

    def __init__(self, follower, validator: PoseValidator):
        self.follower = follower
        self.validator = validator
        self._rejections: list[PoseRejected] = []
        self._last: PoseReading | None = None

    def open(self) -> None:
        pass

    def latest(self) -> PoseReading | None:
        return self._last

    def wait(self, after: float, deadline: float) -> PoseReading | None:
        stamp = time.time() if self._last is None else max(time.time(), self._last.stamp + 1e-6)  # increasing
        try:
            pose = self.validator.check(self.follower.pose, stamp)
        except PoseRejected as exc:
            self._rejections.append(exc)
            return None
        self._last = PoseReading(pose, stamp, max(time.monotonic(), after + 1e-9))
        return self._last

    def rejections(self) -> list[PoseRejected]:
        out, self._rejections = self._rejections, []
        return out

    def close(self) -> None:
        pass
