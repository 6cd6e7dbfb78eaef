"""Where the fiducial markers sit: ArUco ids on the object's faces and on the palm.

A marker is a square ArUco tag of side ``size`` (metres, the black square without the white margin)
fixed to a *body* (``"object"`` or ``"palm"``).  Its pose on the body is its centre and two unit
vectors in the body's frame: ``right`` (the tag image's left-to-right direction) and ``up`` (its
bottom-to-top direction); the tag faces ``right x up`` (out of the surface).  The palm frame is the
runtime's frame (docs/hardware.md, "Camera tracking"): x along the row of fingers (index to pinky),
y from the thumb to the fingers, z out of the palm.  The object frame is any frame fixed to the
object: only rotations relative to the grasp at zero are reported.

A layout is read from TOML::

    [markers]
    dictionary = "DICT_4X4_50"
    size_m = 0.03

    [[markers.marker]]
    id = 0
    body = "object"
    center = [0.0, 0.0, 0.02]
    right = [1.0, 0.0, 0.0]
    up = [0.0, 1.0, 0.0]

This module does not import OpenCV; :func:`need_cv2` does, with the one-line error of a missing extra.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError

__all__ = ["Marker", "MarkerLayout", "DEFAULT_LAYOUT", "need_cv2", "DICTIONARIES"]

#: ArUco dictionaries a layout or a board may name, with their number of ids.
DICTIONARIES = {
    f"DICT_{b}X{b}_{n}": n for b in (4, 5, 6, 7) for n in (50, 100, 250, 1000)
} | {"DICT_ARUCO_ORIGINAL": 1024, "DICT_APRILTAG_16h5": 30, "DICT_APRILTAG_25h9": 35,
     "DICT_APRILTAG_36h10": 2320, "DICT_APRILTAG_36h11": 587}

BODIES = ("object", "palm")


def need_cv2(field: str = "vision"):
    """Import and return ``cv2``, or raise the one-line error of the missing ``vision`` extra."""
    import os

    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")  # no warnings of OpenCV's back-ends on stderr
    try:
        import cv2
    except ImportError:
        raise ConfigError(field, "cv2", "needs the vision extra: pip install 'postgrasp[vision]'") from None
    if not hasattr(cv2, "aruco") or not hasattr(cv2.aruco, "ArucoDetector"):
        raise ConfigError(field, f"cv2 {cv2.__version__}",
                          "needs OpenCV 5 with ArUco (pip install 'postgrasp[vision]')")
    try:
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    except AttributeError:  # pragma: no cover - builds without the logging module
        pass
    return cv2


def dictionary(name: str, field: str = "markers.dictionary"):
    """The OpenCV ArUco dictionary called ``name`` (a :data:`DICTIONARIES` key)."""
    if name not in DICTIONARIES:
        raise ConfigError(field, name, f"must be one of {', '.join(sorted(DICTIONARIES))}")
    cv2 = need_cv2(field)
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


@dataclass(frozen=True)
class Marker:
    """One tag: its id, the body it is fixed to, its centre and in-plane axes in that body's frame (m)."""

    id: int
    body: str
    center: tuple[float, float, float]
    right: tuple[float, float, float]
    up: tuple[float, float, float]

    def corners(self, size: float) -> np.ndarray:
        """The tag's corners in its body's frame, shape (4, 3), in OpenCV's order (top-left, top-right,
        bottom-right, bottom-left of the tag image)."""
        c, r, u = (np.asarray(v, dtype=float) for v in (self.center, self.right, self.up))
        h = size / 2
        return np.array([c - h * r + h * u, c + h * r + h * u, c + h * r - h * u, c - h * r - h * u])

    @property
    def normal(self) -> np.ndarray:
        return np.cross(self.right, self.up)

    def rotation(self) -> np.ndarray:
        """Columns right, up, normal: the tag's frame in its body's frame."""
        return np.column_stack([self.right, self.up, self.normal]).astype(float)


@dataclass(frozen=True)
class MarkerLayout:
    """The markers of a hand: dictionary, tag size and every tag's place (see the module docstring)."""

    dictionary: str
    size: float
    markers: tuple[Marker, ...]

    def __post_init__(self):
        if self.dictionary not in DICTIONARIES:
            raise ConfigError("markers.dictionary", self.dictionary, f"must be one of {', '.join(sorted(DICTIONARIES))}")
        if not (isinstance(self.size, (int, float)) and 0.001 <= self.size <= 1.0):
            raise ConfigError("markers.size_m", self.size, "must be a tag side in metres in [0.001, 1]")
        seen = set()
        n_ids = DICTIONARIES[self.dictionary]
        for i, m in enumerate(self.markers):
            f = f"markers.marker[{i}]"
            if isinstance(m.id, bool) or not isinstance(m.id, int) or not 0 <= m.id < n_ids:
                raise ConfigError(f"{f}.id", m.id, f"is not an id of {self.dictionary} (0..{n_ids - 1})")
            if m.id in seen:
                raise ConfigError(f"{f}.id", m.id, "is configured twice")
            seen.add(m.id)
            if m.body not in BODIES:
                raise ConfigError(f"{f}.body", m.body, 'must be "object" or "palm"')
            for key in ("center", "right", "up"):
                v = np.asarray(getattr(m, key), dtype=float)
                if v.shape != (3,) or not np.all(np.isfinite(v)):
                    raise ConfigError(f"{f}.{key}", getattr(m, key), "must be 3 finite numbers")
            r, u = np.asarray(m.right, dtype=float), np.asarray(m.up, dtype=float)
            if abs(np.linalg.norm(r) - 1) > 1e-6 or abs(np.linalg.norm(u) - 1) > 1e-6 or abs(r @ u) > 1e-6:
                raise ConfigError(f"{f}.up", m.up, f"right {m.right} and up must be orthogonal unit vectors")
        for body in BODIES:
            if not any(m.body == body for m in self.markers):
                raise ConfigError("markers.marker", [m.id for m in self.markers], f"needs at least one marker on the {body}")

    # ------------------------------------------------------------------ access

    def on(self, body: str) -> tuple[Marker, ...]:
        return tuple(m for m in self.markers if m.body == body)

    def by_id(self) -> dict[int, Marker]:
        return {m.id: m for m in self.markers}

    # ------------------------------------------------------------------ TOML

    @classmethod
    def load(cls, path: str | Path) -> "MarkerLayout":
        """Read a layout file (see the module docstring); every error names its field."""
        from ..io.config import read_text

        try:
            data = tomllib.loads(read_text(path, "--layout"))
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError("--layout", str(path), f"is not TOML ({exc})") from None
        return cls.from_dict(data)

    @classmethod
    def from_dict(cls, data: dict) -> "MarkerLayout":
        sec = data.get("markers")
        if not isinstance(sec, dict) or set(data) != {"markers"}:
            raise ConfigError("markers", sorted(data), "a layout file has one [markers] table")
        unknown = set(sec) - {"dictionary", "size_m", "marker"}
        if unknown:
            raise ConfigError(f"markers.{sorted(unknown)[0]}", sec[sorted(unknown)[0]], "unknown key")
        items = sec.get("marker")
        if not isinstance(items, list) or not items:
            raise ConfigError("markers.marker", items, "needs [[markers.marker]] entries")
        out = []
        for i, it in enumerate(items):
            if not isinstance(it, dict) or set(it) != {"id", "body", "center", "right", "up"}:
                raise ConfigError(f"markers.marker[{i}]", it, "needs exactly id, body, center, right, up")
            try:
                vecs = [tuple(float(v) for v in it[k]) for k in ("center", "right", "up")]
            except (TypeError, ValueError):
                raise ConfigError(f"markers.marker[{i}].center", it["center"], "center, right, up must be lists of numbers") from None
            out.append(Marker(it["id"], it["body"], *vecs))
        size = sec.get("size_m", DEFAULT_LAYOUT.size)
        if isinstance(size, bool) or not isinstance(size, (int, float)):
            raise ConfigError("markers.size_m", size, "must be a number")
        return cls(str(sec.get("dictionary", DEFAULT_LAYOUT.dictionary)), float(size), tuple(out))

    def dumps(self) -> str:
        """The layout as TOML (the inverse of :meth:`from_dict`)."""
        from ..io.config import _toml

        lines = ["[markers]", f"dictionary = {_toml(self.dictionary)}", f"size_m = {_toml(float(self.size))}"]
        for m in self.markers:
            lines += ["", "[[markers.marker]]", f"id = {m.id}", f"body = {_toml(m.body)}"]
            lines += [f"{k} = {_toml([float(v) for v in getattr(m, k)])}" for k in ("center", "right", "up")]
        return "\n".join(lines) + "\n"


#: The layout of the MuJoCo hand's twin (docs/hardware.md, "Camera tracking"): 30 mm DICT_4X4_50 tags,
#: id 0 on the object's top face, id 1 on its -x end face; id 10 on the palm between the thumb and the
#: object, id 11 beyond the index finger (128 mm apart).  Object coordinates are about the object's centre.
DEFAULT_LAYOUT = MarkerLayout(
    dictionary="DICT_4X4_50",
    size=0.03,
    markers=(
        Marker(0, "object", (0.0, 0.0, 0.02), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
        Marker(1, "object", (-0.04, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
        Marker(10, "palm", (-0.034, -0.058, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
        Marker(11, "palm", (-0.035, 0.07, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    ),
)
