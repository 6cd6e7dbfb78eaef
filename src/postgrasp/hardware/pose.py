"""Pose sources: the protocol, a UDP/JSON stream, a plant-backed source, and reading validation.

The UDP source listens for datagrams holding one JSON object each::

    {"pose": [tilt_deg, rotation_deg], "stamp": 1765617000.123}

``pose`` has one value per planner pose axis, in degrees; ``stamp`` is the
time of the measurement in seconds since the Unix epoch (the sender's clock,
which must be synchronised with this machine's, e.g. by NTP or chrony; on
one machine it is the same clock).  :class:`UdpPoseSender` is a reference
sender.  Every reading goes through :class:`PoseValidator`: a malformed
message, a non-finite value, an angle beyond ``max_abs_deg``, a stamp older than ``max_age_ms`` (or that far in
the future), or a jump larger than ``max_jump_deg`` on any axis from the last
accepted reading is rejected, counted and remembered with its reason.
Rejected readings never reach the planner.
"""

from __future__ import annotations

import collections
import json
import math
import socket
import threading
import time
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from . import PoseRejected

__all__ = ["PoseReading", "PoseValidator", "PoseSource", "UdpPoseSource", "UdpPoseSender", "PlantPoseSource"]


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
    """

    def __init__(self, dim: int, max_age_s: float, max_jump_deg: float, clock=time.time, max_abs_deg: float = 180.0):
        self.dim = dim
        self.max_abs_deg = max_abs_deg
        self.max_age_s = max_age_s
        self.max_jump_deg = max_jump_deg
        self.clock = clock
        self.last: np.ndarray | None = None
        self.accepted = 0
        self.rejected: collections.Counter = collections.Counter()

    def check(self, pose, stamp) -> np.ndarray:
        """Return the pose as float64, or raise :class:`~postgrasp.hardware.PoseRejected`."""
        try:
            if isinstance(pose, (str, bytes)) or isinstance(stamp, bool):
                raise TypeError
            arr = np.array([float(v) for v in pose], dtype=float)
            stamp = float(stamp)
        except (TypeError, ValueError):
            self._reject("malformed", f"pose {pose!r}, stamp {stamp!r} must be a list of numbers and a number")
        if arr.shape != (self.dim,):
            self._reject("malformed", f"pose has {arr.size} values, expected {self.dim}")
        if not np.all(np.isfinite(arr)) or not math.isfinite(stamp):
            self._reject("non_finite", f"pose {arr.tolist()} at stamp {stamp!r} is not finite")
        if np.max(np.abs(arr)) > self.max_abs_deg:
            self._reject("out_of_range", f"pose {arr.tolist()} exceeds ±{self.max_abs_deg:g}°")
        age = self.clock() - stamp
        if abs(age) > self.max_age_s:
            what = "old" if age > 0 else "in the future"
            self._reject("stale", f"stamp is {abs(age) * 1000:.0f} ms {what} (limit {self.max_age_s * 1000:.0f} ms)")
        if self.last is not None:
            jump = float(np.max(np.abs(arr - self.last)))
            if jump > self.max_jump_deg:
                self._reject("jump", f"pose {np.round(arr, 3).tolist()} is {jump:.2f}° from the last accepted "
                                     f"{np.round(self.last, 3).tolist()} (limit {self.max_jump_deg:g}°)")
        self.last = arr
        self.accepted += 1
        return arr

    def _reject(self, reason: str, detail: str):
        self.rejected[reason] += 1
        raise PoseRejected(reason, detail)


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

    A background thread receives, parses and validates; the runtime waits for
    fresh readings with :meth:`wait`.  ``port = 0`` picks a free port
    (see :attr:`address` after :meth:`open`).
    """

    def __init__(self, host: str, port: int, validator: PoseValidator):
        self.host = host
        self.port = port
        self.validator = validator
        self.sock: socket.socket | None = None
        self.address: tuple[str, int] | None = None
        self._latest: PoseReading | None = None
        self._cond = threading.Condition()
        self._rejections: collections.deque = collections.deque(maxlen=256)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.received = 0

    def open(self) -> None:
        from ..errors import ConfigError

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
                data, _ = self.sock.recvfrom(65536)
            except socket.timeout:
                continue
            except OSError:
                return
            self.received += 1
            try:
                try:
                    msg = json.loads(data)
                except (ValueError, UnicodeDecodeError):
                    self.validator._reject("malformed", f"not JSON: {data[:60]!r}")
                if not isinstance(msg, dict) or "pose" not in msg or "stamp" not in msg:
                    self.validator._reject("malformed", f"needs keys pose and stamp: {str(msg)[:80]}")
                pose = self.validator.check(msg["pose"], msg["stamp"])
            except PoseRejected as exc:
                with self._cond:
                    self._rejections.append(exc)
                continue
            reading = PoseReading(pose, float(msg["stamp"]), time.monotonic())
            with self._cond:
                self._latest = reading
                self._cond.notify_all()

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
    """Send poses the way :class:`UdpPoseSource` expects (a reference for tracker integrations)."""

    def __init__(self, host: str, port: int):
        self.addr = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(self, pose, stamp: float | None = None) -> None:
        msg = {"pose": [float(v) for v in pose], "stamp": time.time() if stamp is None else stamp}
        try:
            self.sock.sendto(json.dumps(msg).encode(), self.addr)
        except OSError:
            pass  # nobody listening yet: datagrams are fire-and-forget

    def send_raw(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.addr)
        except OSError:
            pass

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
        stamp = time.time()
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
