"""Frame sources: a camera index, a video file or a folder of images, opened and checked up front.

Each frame is stamped (Unix seconds, :func:`time.time`) right after it is grabbed, so the pose sent
for it carries the capture time.  A folder's images are read in name order; one that cannot be
decoded is yielded with ``image = None`` (a counted rejection, not a stop).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .markers import need_cv2

__all__ = ["Frame", "FrameSource", "IMAGE_SUFFIXES"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


@dataclass(frozen=True)
class Frame:
    """One frame: a name (file name, or ``frame-000123`` for a stream), the BGR image (or None if it
    could not be read) and its capture stamp."""

    name: str
    image: np.ndarray | None
    stamp: float


class FrameSource:
    """Frames from ``source``: a camera index (``0``), a video file, or a folder of images.

    Parameters
    ----------
    source : str
    field : str
        The option named in errors.

    Raises
    ------
    ConfigError
        The camera cannot be opened, the file is not a readable video, the folder has no images.
    """

    def __init__(self, source: str, field: str = "--camera"):
        self.cv2 = need_cv2(field)
        self.source = str(source)
        self.field = field
        self.files: list[Path] | None = None
        self.capture = None
        p = Path(self.source)
        if self.source.isdigit():
            cap = self.cv2.VideoCapture(int(self.source))
            if not cap.isOpened():
                cap.release()
                raise ConfigError(field, self.source, "camera index cannot be opened (no such camera, or it is busy)")
            self.capture = cap
        elif p.is_dir():
            try:
                files = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
            except OSError as exc:
                raise ConfigError(field, self.source, f"folder cannot be read ({exc.strerror})") from None
            if not files:
                raise ConfigError(field, self.source, f"folder holds no images ({', '.join(IMAGE_SUFFIXES)})")
            self.files = files
        elif p.is_file():
            cap = self.cv2.VideoCapture(self.source)
            if not cap.isOpened():
                cap.release()
                raise ConfigError(field, self.source, "is not a video file OpenCV can read")
            self.capture = cap
        else:
            raise ConfigError(field, self.source, "is not a camera index, a video file or a folder of images")

    def first(self) -> Frame:
        """The first frame (read again by iteration for a folder); refuses a source that gives none."""
        if self.files is not None:
            for f in self.files:
                fr = self._read_file(f)
                if fr.image is not None:
                    return fr
            raise ConfigError(self.field, self.source, "no image in the folder can be read")
        ok, img = self.capture.read()
        if not ok or img is None:
            raise ConfigError(self.field, self.source, "gives no frame")
        self._pending = Frame(self._stream_name(0), img, time.time())
        return self._pending

    def _read_file(self, f: Path) -> Frame:
        img = self.cv2.imread(str(f), self.cv2.IMREAD_COLOR)
        return Frame(f.name, img, time.time())

    @staticmethod
    def _stream_name(i: int) -> str:
        return f"frame-{i:06d}"

    def __iter__(self):
        if self.files is not None:
            for f in self.files:
                yield self._read_file(f)
            return
        i = 0
        pending = getattr(self, "_pending", None)
        if pending is not None:
            self._pending = None
            yield pending
            i = 1
        while True:
            if not self.capture.grab():
                return
            stamp = time.time()
            ok, img = self.capture.retrieve()
            yield Frame(self._stream_name(i), img if ok else None, stamp)
            i += 1

    def close(self) -> None:
        if self.capture is not None:
            self.capture.release()
            self.capture = None
