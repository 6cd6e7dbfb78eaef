"""A :class:`~.pose.PoseSource` on a camera: frames through a :class:`~postgrasp.vision.MarkerTracker`.

A background thread pulls frames (any iterable of :class:`~postgrasp.vision.frames.Frame`, e.g. a
:class:`~postgrasp.vision.frames.FrameSource`, or rendered frames of a twin), tracks each, and passes
every pose through the runtime's :class:`~.pose.PoseValidator` with the frame's capture stamp.  A
frame the tracker rejects becomes a :class:`~postgrasp.hardware.PoseRejected` with the tracker's
reason (``marker_missing``, ``reprojection``, ``jump``, ``unreadable``), logged by the runtime as a
``pose_<reason>`` fault like the UDP source's rejections.

A jump the tracker confirmed (``confirm_frames`` consistent frames in a row, ``[pose_source]
confirm_frames``) is its new pose (``event = "reacquired"``, counted in :attr:`CameraPoseSource.reacquired`):
the validator's own jump check then starts from it (its last pose is cleared), so that the runtime
re-acquires with the tracker instead of rejecting every later frame as a ``jump``.
"""

from __future__ import annotations

import collections
import threading
import time

from . import PoseRejected
from .pose import PoseReading, PoseValidator, UdpPoseSource

__all__ = ["CameraPoseSource"]


class CameraPoseSource:
    """Poses from frames and a tracker.

    Parameters
    ----------
    frames : iterable of Frame, or a callable returning one
        A callable is called by :meth:`open` (a camera opened with the source; its errors are
        raised there).
    tracker : MarkerTracker
    validator : PoseValidator
    """

    def __init__(self, frames, tracker, validator: PoseValidator):
        self.frames = frames
        self.tracker = tracker
        self.validator = validator
        self._latest: PoseReading | None = None
        self._cond = threading.Condition()
        self._rejections: collections.deque = collections.deque(maxlen=256)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.processed = 0
        self.reacquired = 0

    def open(self) -> None:
        if callable(self.frames):
            self.frames = self.frames()
        self._thread = threading.Thread(target=self._serve, name="pose-camera", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        for fr in self.frames:
            if self._stop.is_set():
                return
            res = self.tracker.estimate(fr.image)
            self.processed += 1
            try:
                if not res.ok:
                    self.validator.rejected[res.reason] += 1
                    raise PoseRejected(res.reason, f"frame {fr.name}: {res.detail}")
                if res.event == "reacquired":
                    self.reacquired += 1
                    self.validator.last = None  # the tracker confirmed the jump: the new pose is the reference
                pose = self.validator.check(res.pose, fr.stamp)
            except PoseRejected as exc:
                with self._cond:
                    self._rejections.append(exc)
                continue
            with self._cond:
                self._latest = PoseReading(pose, float(fr.stamp), time.monotonic())
                self._cond.notify_all()

    # the same waiting and hand-over as the UDP source (they share _cond, _latest and _rejections)
    latest = UdpPoseSource.latest
    wait = UdpPoseSource.wait
    rejections = UdpPoseSource.rejections

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        close = getattr(self.frames, "close", None)
        if close is not None:
            close()
