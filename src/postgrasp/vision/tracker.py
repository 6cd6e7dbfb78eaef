"""One camera frame to the object's pose relative to the palm: :class:`MarkerTracker`.

Per frame: detect the layout's ArUco tags (AprilTag corner refinement: sub-pixel corners that stay
right on steeply inclined tags); solve the palm's pose from all its tags' corners jointly and the
object's from all of its own (a perspective-n-point fit, refined by Levenberg-Marquardt; for coplanar
tags both IPPE solutions are kept); take the object's rotation in the palm's frame,
``R_po = R_cp^T R_co`` (so the camera may move), choosing among the candidate solutions the one
nearest the last accepted rotation; and report, relative to the zero rotation ``R_0`` (the first
accepted frame, or a saved zero), the rotation vector of ``R_po R_0^T`` in the palm frame, in degrees:
tilt about palm x, rotation about palm z, twist about palm y -- the MuJoCo plant's angles and the
runtime's axes (docs/hardware.md, "Camera tracking").

A frame is rejected, with a reason counted in :attr:`MarkerTracker.rejected`, when: it cannot be read
or has the wrong size (``unreadable``); no configured tag of the object or of the palm is found
(``marker_missing``); the RMS reprojection error of the chosen solution exceeds the bound
(``reprojection``); or the pose moved more than ``max_jump_deg`` on an axis from the last accepted
one (``jump``).  Tags of the dictionary that the layout does not configure are ignored and counted in
:attr:`MarkerTracker.unknown_ids`.

Re-acquisition: a jump is real (a re-grasp, a slip, the next of unrelated frames) when
``confirm_frames`` (K, default :data:`CONFIRM_FRAMES`) solved frames in a row agree with each other
within ``max_jump_deg`` while all of them are a jump from the last accepted pose.  The first K - 1
are rejected as ``jump``; the K-th is accepted as the new pose with ``event = "reacquired"``, counted
in :attr:`MarkerTracker.reacquired`.  A frame near the last accepted pose again ends the run (it was a
glitch); frames that give no pose neither count nor end it; a frame that disagrees with the run
starts a new one.  K = 0 never re-acquires (every later frame is a ``jump``), K = 1 accepts a jump at
once.  With ``independent = True`` (unrelated stills) there is no jump check at all: each frame's pose
is solved on its own (among the candidate solutions the one of least reprojection error).
"""

from __future__ import annotations

import collections
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .markers import DEFAULT_LAYOUT, MarkerLayout, dictionary, need_cv2

__all__ = ["AXES3", "CONFIRM_FRAMES", "EVENTS", "REASONS", "JumpConfirmation", "MarkerTracker", "TrackResult"]

#: The angles the tracker measures, in the order of :attr:`TrackResult.angles`.
AXES3 = ("tilt", "rotation", "twist")
_AXIS = {"tilt": 0, "rotation": 2, "twist": 1}  # palm-frame component of each angle
#: Why a frame is rejected (:attr:`TrackResult.reason`).
REASONS = ("unreadable", "marker_missing", "reprojection", "jump")
#: Events of an accepted frame (:attr:`TrackResult.event`).
EVENTS = ("reacquired",)
#: Default K: consistent frames in a row that confirm a jump (see the module docstring).
CONFIRM_FRAMES = 3
#: Largest K accepted.
MAX_CONFIRM_FRAMES = 1000
#: Subtracted from both coordinates of AprilTag-refined corners (see MarkerTracker).
APRILTAG_SHIFT = 0.5


class JumpConfirmation:
    """The jump check with re-acquisition, on poses alone (see the module docstring).

    Parameters
    ----------
    max_jump_deg : float
        Largest change on any axis from the last accepted pose; also the agreement within a run.
    confirm_frames : int
        K: jumped poses in a row, each within ``max_jump_deg`` of the one before, that make a jump
        the new pose (0: never; 1: at once).

    Attributes
    ----------
    last : ndarray or None
        The last accepted pose.
    reacquired : int
        Jumps confirmed.
    detail : str
        Why the last ``"jump"`` verdict was given.
    """

    def __init__(self, max_jump_deg: float, confirm_frames: int = CONFIRM_FRAMES):
        if isinstance(confirm_frames, bool) or not isinstance(confirm_frames, (int, np.integer)) \
                or not 0 <= confirm_frames <= MAX_CONFIRM_FRAMES:
            raise ConfigError("confirm_frames", confirm_frames, f"must be an integer in 0..{MAX_CONFIRM_FRAMES}")
        if not max_jump_deg > 0:
            raise ConfigError("max_jump_deg", max_jump_deg, "must be > 0")
        self.max_jump_deg = float(max_jump_deg)
        self.confirm_frames = int(confirm_frames)
        self.last: np.ndarray | None = None
        self.reacquired = 0
        self.detail = ""
        self._run: list[tuple[np.ndarray, object]] = []  # (pose, reference) of the jumped poses in a row

    def reference(self):
        """The reference (``ref`` of :meth:`judge`) of the latest pose of the pending run, or None."""
        return self._run[-1][1] if self._run else None

    def judge(self, pose, ref=None) -> str:
        """``"accept"``, ``"reacquired"`` (accepted: the K-th of a run) or ``"jump"`` (rejected) for ``pose``.

        ``ref`` is kept with a jumped pose (the tracker's rotation, to choose the next frame's solution).
        """
        pose = np.asarray(pose, dtype=float)
        if self.last is not None:
            jump = float(np.max(np.abs(pose - self.last)))
            if jump > self.max_jump_deg:
                if not self._extend(pose, ref):
                    self.detail = (f"pose {np.round(pose, 2).tolist()} is {jump:.1f}° from the last accepted "
                                   f"{np.round(self.last, 2).tolist()} (limit {self.max_jump_deg:g}°; "
                                   + ("re-acquisition off)" if self.confirm_frames == 0 else
                                      f"{len(self._run)} of {self.confirm_frames} consistent frames to re-acquire)"))
                    return "jump"
                self.last = pose
                return "reacquired"
            self._run.clear()  # back near the last pose: the run was a glitch
        self.last = pose
        return "accept"

    def _extend(self, pose: np.ndarray, ref) -> bool:
        """Add a jumped pose to the run; True when it completes K (the jump is real)."""
        if self.confirm_frames == 0:
            return False
        if self._run and float(np.max(np.abs(pose - self._run[-1][0]))) > self.max_jump_deg:
            self._run.clear()  # disagrees with the run: a new one starts here
        self._run.append((pose, ref))
        if len(self._run) < self.confirm_frames:
            return False
        self._run.clear()
        self.reacquired += 1
        return True


@dataclass(frozen=True)
class TrackResult:
    """The outcome of one frame.

    Attributes
    ----------
    pose : ndarray or None
        The tracker's axes (degrees), None if rejected.
    reason, detail : str or None
        Why it was rejected (one of :data:`REASONS`) and a sentence; None if accepted.
    angles : ndarray or None
        Tilt, rotation, twist (degrees) when a pose was solved (also for a ``jump``).
    reprojection_px : float or None
        RMS reprojection error of the chosen solution over every corner used.
    ids : tuple of int
        The configured tags found.
    event : str or None
        ``"reacquired"`` when this frame confirmed a jump and became the new pose; None otherwise.
    """

    pose: np.ndarray | None
    reason: str | None
    detail: str | None
    angles: np.ndarray | None = None
    reprojection_px: float | None = None
    ids: tuple[int, ...] = ()
    event: str | None = None

    @property
    def ok(self) -> bool:
        return self.pose is not None


class MarkerTracker:
    """Frame -> pose (or a reason), see the module docstring.

    Parameters
    ----------
    intrinsics : Intrinsics
    layout : MarkerLayout
    axes : sequence of str
        The pose axes reported (the planner's, e.g. ``("tilt", "rotation")``).
    max_reprojection_px : float
        Bound on the RMS reprojection error of an accepted frame.
    max_jump_deg : float
        Largest change on any axis from the last accepted pose.
    zero : array_like (4,), optional
        A saved zero: the object-in-palm orientation (unit quaternion w, x, y, z) of pose zero; default:
        the first accepted frame.
    refinement : str
        ``"apriltag"`` (default), ``"subpix"``, ``"contour"`` or ``"none"`` corner refinement.
    confirm_frames : int
        K: consistent frames in a row that confirm a jump as the new pose (0: never; default 3).
    independent : bool
        Frames are unrelated stills: no jump check, each frame solved on its own.
    """

    def __init__(self, intrinsics, layout: MarkerLayout = DEFAULT_LAYOUT, axes=("tilt", "rotation"),
                 max_reprojection_px: float = 1.0, max_jump_deg: float = 10.0, zero=None, refinement: str = "apriltag",
                 confirm_frames: int = CONFIRM_FRAMES, independent: bool = False):
        cv2 = need_cv2()
        self.cv2 = cv2
        for a in axes:
            if a not in _AXIS:
                raise ConfigError("axes", list(axes), f"the tracker measures {', '.join(AXES3)}")
        if not max_reprojection_px > 0:
            raise ConfigError("max_reprojection_px", max_reprojection_px, "must be > 0")
        if not max_jump_deg > 0:
            raise ConfigError("max_jump_deg", max_jump_deg, "must be > 0")
        methods = {"apriltag": cv2.aruco.CORNER_REFINE_APRILTAG, "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
                   "contour": cv2.aruco.CORNER_REFINE_CONTOUR, "none": cv2.aruco.CORNER_REFINE_NONE}
        if refinement not in methods:
            raise ConfigError("refinement", refinement, f"must be one of {', '.join(methods)}")
        self.intrinsics = intrinsics
        self.layout = layout
        self.axes = tuple(axes)
        self._sel = [AXES3.index(a) for a in self.axes]
        self.max_reprojection_px = float(max_reprojection_px)
        self.max_jump_deg = float(max_jump_deg)
        self.confirm_frames = confirm_frames
        self.independent = bool(independent)
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = methods[refinement]
        self.detector = cv2.aruco.ArucoDetector(dictionary(layout.dictionary), params)
        # OpenCV's AprilTag refinement returns corners in a pixel-corner convention: (+0.41, +0.41) px
        # on average on rendered tags, std 0.1 px (docs/hardware.md); shift them to pixel centres.
        self._shift = APRILTAG_SHIFT if refinement == "apriltag" else 0.0
        self._K, self._dist = intrinsics.K, intrinsics.dist
        self._by_id = layout.by_id()
        self._corners = {m.id: m.corners(layout.size).astype(np.float64) for m in layout.markers}
        self.zero_rotation: np.ndarray | None = None if zero is None else _quat_to_mat(zero)
        self._last_rel: np.ndarray | None = self.zero_rotation
        self.jumps = JumpConfirmation(self.max_jump_deg, self.confirm_frames)
        self.accepted = 0
        self.rejected: collections.Counter = collections.Counter()
        self.unknown_ids: collections.Counter = collections.Counter()

    # ------------------------------------------------------------------ zero

    @property
    def zero(self) -> list[float] | None:
        """The zero as a unit quaternion (w, x, y, z), once set."""
        return None if self.zero_rotation is None else _mat_to_quat(self.zero_rotation).tolist()

    def zero_toml(self) -> str:
        """The zero as a file for ``postgrasp track --zero``."""
        q = ", ".join(repr(float(v)) for v in self.zero)
        return ("# pose zero of postgrasp track: the object's orientation in the palm frame (unit quaternion w, x, y, z)\n"
                f"[zero]\nquaternion = [{q}]\nlayout = \"{self.layout.dictionary}, {len(self.layout.markers)} tags\"\n")

    @staticmethod
    def load_zero(path: str | Path, field: str = "--zero") -> list[float]:
        """Read a zero file written by :meth:`zero_toml`."""
        from ..io.config import read_text

        try:
            data = tomllib.loads(read_text(path, field))
            q = [float(v) for v in data["zero"]["quaternion"]]
        except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError):
            raise ConfigError(field, str(path), "is not a zero file of postgrasp track ([zero] quaternion = [w, x, y, z])") from None
        if len(q) != 4 or not all(math.isfinite(v) for v in q) or abs(math.sqrt(sum(v * v for v in q)) - 1) > 1e-6:
            raise ConfigError(f"{field} zero.quaternion", q, "must be a unit quaternion of 4 numbers")
        return q

    # ------------------------------------------------------------------ tracking

    def estimate(self, image) -> TrackResult:
        """The pose in one frame (BGR or grey image), or a rejection with its reason."""
        cv2 = self.cv2
        if image is None or image.ndim not in (2, 3):
            return self._reject("unreadable", "the frame could not be read")
        if image.shape[:2] != (self.intrinsics.height, self.intrinsics.width):
            return self._reject("unreadable", f"frame is {image.shape[1]}x{image.shape[0]}, the intrinsics are "
                                              f"{self.intrinsics.width}x{self.intrinsics.height}")
        grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        corners, ids, _ = self.detector.detectMarkers(grey)
        found = {"object": [], "palm": []}
        for c, i in zip(corners, [] if ids is None else ids.ravel()):
            m = self._by_id.get(int(i))
            if m is None:
                self.unknown_ids[int(i)] += 1
                continue
            found[m.body].append((m.id, c.reshape(4, 2).astype(np.float64) - self._shift))
        seen = tuple(sorted(i for body in found.values() for i, _ in body))
        for body in ("object", "palm"):
            if not found[body]:
                return self._reject("marker_missing", f"no {body} tag in view (configured "
                                    f"{[m.id for m in self.layout.on(body)]}, found {seen or 'none'})", ids=seen)
        palm = self._candidates(found["palm"])
        obj = self._candidates(found["object"])
        refs = [] if self.independent else [r for r in (self._last_rel, self.jumps.reference()) if r is not None]
        best = None
        for Rp, tp, ep in palm:
            for Ro, to, eo in obj:
                rel = Rp.T @ Ro
                err = math.sqrt((ep ** 2 * 4 * len(found["palm"]) + eo ** 2 * 4 * len(found["object"]))
                                / (4 * len(seen)))
                near = min((_angle(rel, r) for r in refs), default=err)  # nearest the last pose (or the run's)
                key = (err > self.max_reprojection_px, near)
                if best is None or key < best[0]:
                    best = (key, rel, err)
        _, rel, err = best
        if err > self.max_reprojection_px:
            return self._reject("reprojection", f"RMS reprojection error {err:.2f} px over the bound "
                                f"{self.max_reprojection_px:g} px (tags {list(seen)})", err=err, ids=seen)
        zero = self.zero_rotation if self.zero_rotation is not None else rel
        v = np.degrees(_rotvec(rel @ zero.T))
        angles = np.array([v[0], v[2], v[1]])
        pose = angles[self._sel]
        event = None
        if not self.independent:
            verdict = self.jumps.judge(pose, rel)
            if verdict == "jump":
                return self._reject("jump", self.jumps.detail, angles=angles, err=err, ids=seen)
            event = verdict if verdict in EVENTS else None
        self.zero_rotation = zero
        self._last_rel = rel
        self.accepted += 1
        return TrackResult(pose, None, None, angles, err, seen, event)

    @property
    def reacquired(self) -> int:
        """Jumps confirmed and accepted as the new pose."""
        return self.jumps.reacquired

    def _candidates(self, tags) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """Pose candidates (R_c<-body, t, RMS px) of one body from its tags' corners."""
        cv2 = self.cv2
        P = np.concatenate([self._corners[i] for i, _ in tags])
        p = np.concatenate([c for _, c in tags])
        centred = P - P.mean(axis=0)
        planar = np.linalg.svd(centred, compute_uv=False)[-1] < 1e-6
        flag = cv2.SOLVEPNP_IPPE if planar else cv2.SOLVEPNP_SQPNP
        n, rvecs, tvecs, _ = cv2.solvePnPGeneric(P, p, self._K, self._dist, flags=flag)
        out = []
        for rv, tv in zip(rvecs[:n], tvecs[:n]):
            rv, tv = cv2.solvePnPRefineLM(P, p, self._K, self._dist, rv.copy(), tv.copy())
            proj, _ = cv2.projectPoints(P, rv, tv, self._K, self._dist)
            e = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - p) ** 2, axis=1))))
            out.append((cv2.Rodrigues(rv)[0], tv.ravel(), e))
        return out

    def _reject(self, reason: str, detail: str, angles=None, err=None, ids=()) -> TrackResult:
        self.rejected[reason] += 1
        return TrackResult(None, reason, detail, angles, err, ids)

    def stats(self) -> dict:
        """Counts: frames ``accepted``, ``rejected`` by reason, ``reacquired`` jumps, ``unknown_ids`` seen."""
        return {"accepted": self.accepted, "rejected": {r: self.rejected[r] for r in REASONS if self.rejected[r]},
                "reacquired": self.reacquired, "unknown_ids": {str(k): v for k, v in sorted(self.unknown_ids.items())}}

    def summary(self) -> str:
        """One line: frames accepted, rejected by reason, unknown tags seen."""
        rej = ", ".join(f"{r} {self.rejected[r]}" for r in REASONS if self.rejected[r]) or "none"
        if self.reacquired:
            rej += f"; re-acquired after a jump {self.reacquired}"
        unk = f"; unconfigured tags seen: {dict(sorted(self.unknown_ids.items()))}" if self.unknown_ids else ""
        return f"{self.accepted} frames accepted, rejected: {rej}{unk}"


# ----------------------------------------------------------------------------- rotations


def _rotvec(R: np.ndarray) -> np.ndarray:
    """Rotation vector (radians) of a rotation matrix (via its quaternion: exact near 0 and pi)."""
    q = _mat_to_quat(R)
    if q[0] < 0:
        q = -q
    s = np.linalg.norm(q[1:])
    if s < 1e-15:
        return 2.0 * q[1:]
    return q[1:] / s * 2.0 * math.atan2(s, q[0])


def _angle(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.linalg.norm(_rotvec(A @ B.T)))


def _mat_to_quat(R: np.ndarray) -> np.ndarray:
    m = np.asarray(R, dtype=float)
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0] * 4
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q)


def _quat_to_mat(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])
