"""Camera tracking of the object relative to the palm (pip extra ``vision``: OpenCV's ArUco/ChArUco).

- :mod:`.markers`: the marker layout (which ArUco ids sit where on the object and on the palm);
- :mod:`.camera`: camera intrinsics (TOML), the ChArUco board spec, camera calibration, frame sources;
- :mod:`.tracker`: :class:`MarkerTracker`, one frame to a pose (tilt, rotation) or a reason.

OpenCV (``cv2``) is imported only inside these modules' functions, through :func:`.markers.need_cv2`,
so that ``import postgrasp.vision`` works without the extra.  A hardware pose source on the tracker is
:class:`postgrasp.hardware.camera_source.CameraPoseSource`.
"""

from __future__ import annotations

from .markers import DEFAULT_LAYOUT, Marker, MarkerLayout, need_cv2

__all__ = ["Marker", "MarkerLayout", "DEFAULT_LAYOUT", "need_cv2", "MarkerTracker", "TrackResult", "Intrinsics",
           "BoardSpec"]


def __getattr__(name):
    if name in ("MarkerTracker", "TrackResult"):
        from . import tracker

        return getattr(tracker, name)
    if name in ("Intrinsics", "BoardSpec"):
        from . import camera

        return getattr(camera, name)
    raise AttributeError(name)
