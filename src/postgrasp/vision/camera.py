"""Camera intrinsics (TOML), the ChArUco board spec, and camera calibration from board images.

An intrinsics file::

    [camera]
    width = 640
    height = 480
    matrix = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]   # pixels; OpenCV's convention
    distortion = [k1, k2, p1, p2, k3]                           # 4, 5, 8, 12 or 14 OpenCV coefficients

    [calibration]            # optional: how it was measured (written by `postgrasp camera calibrate`)
    reprojection_error_px = 0.08
    views = 15
    board = "charuco:7x5:0.03:0.022"

A board spec is ``charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICTIONARY]`` (squares across and down, the
square's and the tag's side in metres, an ArUco dictionary, default ``DICT_5X5_100``: distinct from the
hand's ``DICT_4X4_50`` tags).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .markers import DICTIONARIES, dictionary, need_cv2

__all__ = ["Intrinsics", "BoardSpec", "Calibration", "calibrate_camera"]

_DIST_SIZES = (4, 5, 8, 12, 14)


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera with OpenCV's distortion model.

    Attributes
    ----------
    width, height : int
        Image size the intrinsics belong to (pixels).
    matrix : list of 3 lists of 3 floats
        The camera matrix K.
    distortion : list of float
        OpenCV's coefficients (k1, k2, p1, p2[, k3[, ...]]).
    info : dict
        The optional ``[calibration]`` table (kept as read; not used for tracking).
    """

    width: int
    height: int
    matrix: list
    distortion: list
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 100000:
                raise ConfigError(f"camera.{name}", v, "must be a positive number of pixels")
        try:
            K = np.array(self.matrix, dtype=float)
            d = np.array(self.distortion, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError("camera.matrix", self.matrix, "matrix and distortion must be numbers") from None
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise ConfigError("camera.matrix", self.matrix, "must be a 3x3 matrix of finite numbers")
        if not (K[0, 0] > 0 and K[1, 1] > 0 and np.allclose(K[2], [0, 0, 1]) and K[1, 0] == 0):
            raise ConfigError("camera.matrix", self.matrix, "must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
        if d.ndim != 1 or d.size not in _DIST_SIZES or not np.all(np.isfinite(d)):
            raise ConfigError("camera.distortion", self.distortion,
                              f"must be a list of {', '.join(map(str, _DIST_SIZES))} finite numbers")

    @property
    def K(self) -> np.ndarray:
        return np.array(self.matrix, dtype=float)

    @property
    def dist(self) -> np.ndarray:
        return np.array(self.distortion, dtype=float)

    @property
    def fx(self) -> float:
        return float(self.matrix[0][0])

    @property
    def fy(self) -> float:
        return float(self.matrix[1][1])

    # ------------------------------------------------------------------ TOML

    @classmethod
    def load(cls, path: str | Path, field: str = "--intrinsics") -> "Intrinsics":
        """Read an intrinsics file (see the module docstring); errors name the field."""
        from ..io.config import read_text

        try:
            data = tomllib.loads(read_text(path, field))
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(field, str(path), f"is not TOML ({exc})") from None
        unknown = set(data) - {"camera", "calibration"}
        if unknown or not isinstance(data.get("camera"), dict):
            raise ConfigError(field, str(path), "needs a [camera] table (and optionally [calibration]), nothing else")
        cam = data["camera"]
        keys = {"width", "height", "matrix", "distortion"}
        if set(cam) != keys:
            bad = sorted(set(cam) ^ keys)[0]
            raise ConfigError(f"camera.{bad}", cam.get(bad), "camera needs exactly width, height, matrix, distortion")
        return cls(cam["width"], cam["height"], cam["matrix"], cam["distortion"], dict(data.get("calibration", {})))

    def dumps(self) -> str:
        from ..io.config import _toml

        K = [[float(v) for v in row] for row in self.K]
        lines = ["[camera]", f"width = {self.width}", f"height = {self.height}",
                 f"matrix = [{', '.join(_toml(row) for row in K)}]",
                 f"distortion = {_toml([float(v) for v in self.dist])}"]
        if self.info:
            lines += ["", "[calibration]"] + [f"{k} = {_toml(v)}" for k, v in self.info.items()]
        return "\n".join(lines) + "\n"

    def check_frame(self, shape, field: str = "--camera") -> None:
        """Refuse a frame whose size is not the one the intrinsics were measured at."""
        h, w = int(shape[0]), int(shape[1])
        if (w, h) != (self.width, self.height):
            raise ConfigError(field, f"{w}x{h}", f"frames must be {self.width}x{self.height} as the intrinsics say")


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board: ``cols`` x ``rows`` squares of side ``square`` (m), tags of side ``marker`` (m)."""

    cols: int
    rows: int
    square: float
    marker: float
    dictionary: str = "DICT_5X5_100"

    @classmethod
    def parse(cls, text: str, field: str = "--board") -> "BoardSpec":
        """``charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICTIONARY]``, checked."""
        form = "must be charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICTIONARY], e.g. charuco:7x5:0.03:0.022"
        parts = str(text).split(":")
        if len(parts) not in (4, 5) or parts[0] != "charuco":
            raise ConfigError(field, text, form)
        try:
            cols, rows = (int(v) for v in parts[1].lower().split("x"))
            square, marker = float(parts[2]), float(parts[3])
        except ValueError:
            raise ConfigError(field, text, form) from None
        dic = parts[4] if len(parts) == 5 else "DICT_5X5_100"
        if not (2 <= cols <= 64 and 2 <= rows <= 64):
            raise ConfigError(field, text, "needs 2..64 squares across and down")
        if not (math.isfinite(square) and math.isfinite(marker) and 0 < marker < square <= 1.0):
            raise ConfigError(field, text, "needs 0 < MARKER_M < SQUARE_M <= 1 (metres)")
        if dic not in DICTIONARIES:
            raise ConfigError(field, text, f"dictionary must be one of {', '.join(sorted(DICTIONARIES))}")
        if DICTIONARIES[dic] < cols * rows // 2:
            raise ConfigError(field, text, f"{cols}x{rows} needs {cols * rows // 2} tags, {dic} has {DICTIONARIES[dic]}")
        return cls(cols, rows, square, marker, dic)

    def __str__(self) -> str:
        return f"charuco:{self.cols}x{self.rows}:{self.square:g}:{self.marker:g}:{self.dictionary}"

    def cv_board(self):
        cv2 = need_cv2("--board")
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square, self.marker, dictionary(self.dictionary, "--board"))

    def image(self, px_per_square: int = 100, margin_squares: float = 0.5) -> np.ndarray:
        """The board as a grey image (uint8) with a white margin of ``margin_squares`` squares."""
        m = int(round(margin_squares * px_per_square))
        size = (self.cols * px_per_square + 2 * m, self.rows * px_per_square + 2 * m)
        return self.cv_board().generateImage(size, marginSize=m, borderBits=1)

    def size_m(self, margin_squares: float = 0.5) -> tuple[float, float]:
        """Width and height of :meth:`image` in metres."""
        return ((self.cols + 2 * margin_squares) * self.square, (self.rows + 2 * margin_squares) * self.square)


@dataclass
class Calibration:
    """The result of :func:`calibrate_camera`: intrinsics, the RMS reprojection error (px), the views
    used and the per-view RMS, and the images left out with why."""

    intrinsics: Intrinsics
    rms: float
    used: list[str]
    view_errors: list[float]
    skipped: list[tuple[str, str]]


def calibrate_camera(images, board: BoardSpec, fix_k3: bool = True, zero_tangent: bool = True,
                     min_corners: int = 8) -> Calibration:
    """Calibrate from ChArUco images.

    Parameters
    ----------
    images : iterable of (name, image)
        Grey or BGR images, all the same size.
    board : BoardSpec
    fix_k3, zero_tangent : bool
        Keep k3 and the tangential terms at zero (default): with both free, the fit takes spurious
        distortion on a nearly ideal camera.
    min_corners : int
        Views with fewer ChArUco corners are skipped.

    Raises
    ------
    ConfigError
        ``--images`` for images of different sizes or fewer than 3 usable views.
    """
    cv2 = need_cv2("--board")
    cvb = board.cv_board()
    det = cv2.aruco.CharucoDetector(cvb)
    obj_pts, img_pts, used, skipped = [], [], [], []
    size = None
    for name, img in images:
        grey = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        if size is None:
            size = grey.shape[::-1]
        elif grey.shape[::-1] != size:
            raise ConfigError("--images", name, f"is {grey.shape[1]}x{grey.shape[0]}, the first image is {size[0]}x{size[1]}")
        corners, ids, _, _ = det.detectBoard(grey)
        n = 0 if ids is None else len(ids)
        if n < min_corners:
            skipped.append((name, f"{n} board corners found (need {min_corners})"))
            continue
        op, ip = cvb.matchImagePoints(corners, ids)
        obj_pts.append(op.astype(np.float32))
        img_pts.append(ip.astype(np.float32))
        used.append(name)
    if len(used) < 3:
        raise ConfigError("--images", f"{len(used)} usable views",
                          f"needs at least 3 images showing the board {board} ({len(skipped)} skipped)")
    flags = (cv2.CALIB_FIX_K3 if fix_k3 else 0) | (cv2.CALIB_ZERO_TANGENT_DIST if zero_tangent else 0)
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj_pts, img_pts, size, None, None, flags=flags)
    errs = []
    for op, ip, rv, tv in zip(obj_pts, img_pts, rvecs, tvecs):
        proj, _ = cv2.projectPoints(op, rv, tv, K, dist)
        errs.append(float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - ip.reshape(-1, 2)) ** 2, axis=1)))))
    info = {"reprojection_error_px": round(float(rms), 5), "views": len(used), "board": str(board),
            "fix_k3": fix_k3, "zero_tangent": zero_tangent}
    intr = Intrinsics(int(size[0]), int(size[1]), K.tolist(), dist.ravel().tolist(), info)
    return Calibration(intr, float(rms), used, errs, skipped)
