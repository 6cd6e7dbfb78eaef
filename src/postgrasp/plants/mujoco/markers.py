"""The MuJoCo hand with fiducial markers and a fixed tracking camera, rendered offscreen.

:func:`marker_mjcf` adds to the hand's MJCF (:func:`~.model.build_mjcf`): one thin textured box per
tag of a :class:`~postgrasp.vision.markers.MarkerLayout` (the tag with a white margin of one
module), visual only (``contype = conaffinity = 0``, ``mass = 0``), the object's tags in the object's
body after its geom, the palm's in a static body appended after every other body; and the tracking
camera ``tracker``.  Every existing body, geom and joint keeps its index, and the physics is not
changed.  :class:`MarkerScene` keeps that model beside a plant and renders the plant's state from the
tracking camera (copying the plant's ``qpos``): the plant itself is the unchanged default hand.

:class:`BoardScene` renders a ChArUco board (:class:`~postgrasp.vision.camera.BoardSpec`) at a pose
in front of the same camera, for camera calibration against the true intrinsics.

MuJoCo and OpenCV (for the tag and board images) are imported inside the functions.  Call
:func:`~postgrasp.plants.mujoco.render.choose_gl` before MuJoCo is first imported.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from ...errors import ConfigError, PlantError

__all__ = ["TrackingCamera", "marker_mjcf", "MarkerScene", "BoardScene", "tag_png"]

#: Pixels per tag module in the textures.
_PX = 24


@dataclass(frozen=True)
class TrackingCamera:
    """A fixed camera looking at ``target`` from ``distance`` (m) at ``elevation`` above the palm plane
    and ``azimuth`` about the palm normal (degrees; 0 = from -x, positive toward -y); ``fovy`` (deg)."""

    target: tuple[float, float, float] = (0.0, 0.0, 0.05)
    distance: float = 0.30
    elevation: float = 40.0
    azimuth: float = 30.0
    fovy: float = 40.0
    width: int = 640
    height: int = 480

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Position and MuJoCo camera frame (columns x right, y up, z backwards) in the world."""
        el, az = math.radians(self.elevation), math.radians(self.azimuth)
        back = np.array([-math.cos(el) * math.cos(az), -math.cos(el) * math.sin(az), math.sin(el)])
        pos = np.asarray(self.target, dtype=float) + self.distance * back
        right = np.cross([0.0, 0.0, 1.0], back)
        right /= np.linalg.norm(right)
        up = np.cross(back, right)
        return pos, np.column_stack([right, up, back])

    def mjcf(self, name: str = "tracker") -> str:
        pos, R = self.pose()
        xy = " ".join(f"{v:.9g}" for v in np.concatenate([R[:, 0], R[:, 1]]))
        return f'<camera name="{name}" pos="{" ".join(f"{v:.9g}" for v in pos)}" xyaxes="{xy}" fovy="{self.fovy:g}"/>'

    def intrinsics(self):
        """The camera's true intrinsics (square pixels, principal point at the image centre, no distortion)."""
        from ...vision.camera import Intrinsics

        f = (self.height / 2) / math.tan(math.radians(self.fovy) / 2)
        K = [[f, 0.0, (self.width - 1) / 2], [0.0, f, (self.height - 1) / 2], [0.0, 0.0, 1.0]]
        return Intrinsics(self.width, self.height, K, [0.0] * 5)


def tag_png(dictionary_name: str, tag_id: int, margin_modules: float = 1.0) -> tuple[bytes, float]:
    """A tag's image as PNG bytes with a white margin, and the ratio (image side / tag side)."""
    from ...vision.markers import dictionary, need_cv2

    cv2 = need_cv2()
    d = dictionary(dictionary_name)
    modules = d.markerSize + 2
    img = cv2.aruco.generateImageMarker(d, tag_id, modules * _PX, borderBits=1)
    pad = int(round(margin_modules * _PX))
    img = cv2.copyMakeBorder(img, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_GRAY2RGB))
    if not ok:  # pragma: no cover - OpenCV always encodes PNG
        raise PlantError("could not encode a marker texture")
    return buf.tobytes(), img.shape[0] / (modules * _PX)


def _quat(R: np.ndarray) -> str:
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return " ".join(f"{v:.12g}" for v in q)


def _tag_geom(parent: ET.Element, name: str, R: np.ndarray, center, half: float, material: str) -> None:
    # the tag's image lies on the box's +z face: box x = tag right, box y = tag up, z = normal;
    # the box sits on the surface, its top face 0.2 mm above it
    c = np.asarray(center, dtype=float) + 1e-4 * R[:, 2]
    ET.SubElement(parent, "geom", {
        "name": name, "type": "box", "size": f"{half:.9g} {half:.9g} 0.0001",
        "pos": " ".join(f"{v:.9g}" for v in c), "quat": _quat(R), "material": material,
        "contype": "0", "conaffinity": "0", "mass": "0", "group": "1",
    })


def marker_mjcf(xml: str, layout, camera: TrackingCamera) -> tuple[str, dict[str, bytes]]:
    """The hand's MJCF with the layout's tags and the tracking camera, and the texture assets it needs."""
    root = ET.fromstring(xml)
    asset = root.find("asset")
    world = root.find("worldbody")
    obj = world.find("body[@name='object']") if world is not None else None
    if asset is None or world is None or obj is None:
        raise PlantError("the hand's MJCF has no asset, worldbody or object body")
    assets: dict[str, bytes] = {}
    palm = ET.Element("body", {"name": "palm_markers", "pos": "0 0 0"})
    for m in layout.markers:
        png, ratio = tag_png(layout.dictionary, m.id)
        tex = f"tag{m.id}.png"
        assets[tex] = png
        ET.SubElement(asset, "texture", {"name": f"tag{m.id}", "type": "2d", "file": tex})
        ET.SubElement(asset, "material", {"name": f"tag{m.id}", "texture": f"tag{m.id}", "specular": "0.1"})
        parent = obj if m.body == "object" else palm
        _tag_geom(parent, f"tag{m.id}", m.rotation(), m.center, layout.size * ratio / 2, f"tag{m.id}")
    world.append(palm)
    world.append(ET.fromstring(camera.mjcf()))
    root.find("visual/global").set("offwidth", str(max(960, camera.width)))
    root.find("visual/global").set("offheight", str(max(720, camera.height)))
    return ET.tostring(root, encoding="unicode"), assets


class _Offscreen:
    """A model, its data and an offscreen renderer for the tracking camera."""

    def __init__(self, xml: str, assets: dict[str, bytes], camera: TrackingCamera):
        import os

        import mujoco

        self.mj = mujoco
        self.camera = camera
        try:
            self.model = mujoco.MjModel.from_xml_string(xml, assets)
        except ValueError as exc:
            raise PlantError(f"the marker scene does not compile: {exc}") from None
        self.data = mujoco.MjData(self.model)
        try:
            self.renderer = mujoco.Renderer(self.model, camera.height, camera.width)
        except Exception as exc:  # no usable GL context
            raise PlantError(f"offscreen rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')}: {exc}") from None

    def _render(self) -> np.ndarray:
        self.mj.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, camera="tracker")
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()


class MarkerScene(_Offscreen):
    """The plant's hand with markers, seen by the tracking camera.

    Parameters
    ----------
    plant : MujocoPlant
        Its state is rendered (its own model is not changed).
    layout : MarkerLayout
    camera : TrackingCamera
    """

    def __init__(self, plant, layout, camera: TrackingCamera | None = None):
        from .model import build_mjcf

        self.plant = plant
        self.layout = layout
        camera = camera or TrackingCamera()
        xml, assets = marker_mjcf(build_mjcf(plant.params, plant.refs0), layout, camera)
        super().__init__(xml, assets, camera)
        if self.model.nq != plant.model.nq:  # pragma: no cover - marker_mjcf adds no joint
            raise PlantError("the marker scene's joints differ from the plant's")

    def render(self) -> np.ndarray:
        """An RGB image (H, W, 3) of the plant's current state from the tracking camera."""
        self.data.qpos[:] = self.plant.data.qpos
        return self._render()


class BoardScene(_Offscreen):
    """A ChArUco board on a grey background in front of the tracking camera (camera calibration images)."""

    def __init__(self, board, camera: TrackingCamera | None = None):
        from ...vision.markers import need_cv2

        cv2 = need_cv2()
        camera = camera or TrackingCamera()
        self.board = board
        img = board.image(px_per_square=80, margin_squares=0.5)
        ok, png = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_GRAY2RGB))
        w, h = board.size_m(margin_squares=0.5)
        pos, R = camera.pose()
        self._cam_pos, self._cam_R = pos, R
        xml = f"""<mujoco model="charuco board">
  <visual><global offwidth="{max(960, camera.width)}" offheight="{max(720, camera.height)}"/><headlight ambient=".6 .6 .6" diffuse=".4 .4 .4"/></visual>
  <asset><texture name="board" type="2d" file="board.png"/><material name="board" texture="board" specular="0"/></asset>
  <worldbody>
    <geom type="plane" size="2 2 0.1" pos="0 0 -0.5" rgba=".45 .45 .45 1"/>
    <body name="board" mocap="true"><geom type="box" size="{w / 2:.9g} {h / 2:.9g} 0.001" material="board"/></body>
    {camera.mjcf()}
  </worldbody>
</mujoco>"""
        super().__init__(xml, {"board.png": png.tobytes()}, camera)

    def render(self, distance: float, tilt_deg: tuple[float, float, float], offset=(0.0, 0.0)) -> np.ndarray:
        """The board ``distance`` (m) in front of the camera, centred ``offset`` (m, camera x, y) off its
        axis, facing the camera turned by ``tilt_deg`` (rotation vector in the camera's frame)."""
        R = self._cam_R
        centre = self._cam_pos - distance * R[:, 2] + offset[0] * R[:, 0] + offset[1] * R[:, 1]
        rv = np.radians(np.asarray(tilt_deg, dtype=float))
        Q = np.zeros(9)
        q = np.zeros(4)
        self.mj.mju_axisAngle2Quat(q, rv / max(np.linalg.norm(rv), 1e-12), float(np.linalg.norm(rv)))
        self.mj.mju_quat2Mat(Q, q)
        # the board's +z faces the camera (its frame = the camera's x, y, back), then turned in the camera frame
        Rb = R @ Q.reshape(3, 3)
        qb = np.zeros(4)
        self.mj.mju_mat2Quat(qb, np.ascontiguousarray(Rb).ravel())
        self.data.mocap_pos[0] = centre
        self.data.mocap_quat[0] = qb
        return self._render()


def check_size(width: int, height: int) -> None:
    if not (16 <= width <= 4096 and 16 <= height <= 4096):
        raise ConfigError("--size", [height, width], "must be between 16 and 4096 pixels")


def reachable_states(plant, n: int, seed: int = 0, steps=(1, 3)):
    """Walk the plant from its reset grasp through ``n`` random reachable states, yielding after each.

    State 0 is the reset grasp (pose zero).  Each next state is 1..3 random actions on from the last
    (actions that would leave the motor range are skipped); a lost grasp or an unstable step returns
    to the reset grasp, as does, with probability 0.1, each state (so the walk does not stay near one
    corner of the reachable set).
    """
    rng = np.random.default_rng(seed)
    plant.reset()
    yield 0
    k = 1
    A = plant.increments.shape[0]
    while k < n:
        if rng.random() < 0.1:
            plant.reset()
        try:
            for _ in range(int(rng.integers(steps[0], steps[1] + 1))):
                a = int(rng.integers(A))
                new = plant.refs + plant.increments[a]
                if not plant.motor_range.contains(new):
                    continue
                plant.apply(a)
        except PlantError:
            plant.reset()
            continue
        yield k
        k += 1


def marker_frames(scene: MarkerScene, n: int, seed: int = 0):
    """``n`` frames of :func:`reachable_states` of the scene's plant: yields (name, BGR image, truth), the
    truth being the plant's noise-free angles on the tracker's axes (tilt, rotation)."""
    for k in reachable_states(scene.plant, n, seed):
        rgb = scene.render()
        yield f"{k:04d}.png", np.ascontiguousarray(rgb[:, :, ::-1]), scene.plant.angles()[:2]


def board_frames(scene: BoardScene, n: int, seed: int = 0):
    """``n`` views of the board at random poses (0.35-0.5 m away, turned up to 35° out of the image
    plane and 20° in it): yields (name, BGR image)."""
    rng = np.random.default_rng(seed)
    for k in range(n):
        out = rng.uniform(-35.0, 35.0, size=2)
        tilt = (out[0], out[1], rng.uniform(-20.0, 20.0))
        rgb = scene.render(rng.uniform(0.35, 0.5), tilt, offset=rng.uniform(-0.03, 0.03, size=2))
        yield f"board-{k:04d}.png", np.ascontiguousarray(rgb[:, :, ::-1])
