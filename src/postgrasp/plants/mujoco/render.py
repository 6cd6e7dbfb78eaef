"""Offscreen rendering of the MuJoCo hand: the GL back-end choice and a PNG of a plant's state.

Call :func:`choose_gl` before MuJoCo is first imported in the process.
"""

from __future__ import annotations

import io
import os

import numpy as np

from ...errors import PlantError

__all__ = ["choose_gl", "render_png", "render_rgb"]


def choose_gl() -> str:
    """Pick MuJoCo's offscreen GL back-end before MuJoCo is imported: EGL if its library loads, else OSMesa.

    An explicit ``MUJOCO_GL`` in the environment is kept.
    """
    if "MUJOCO_GL" in os.environ:
        if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
            os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
        return os.environ["MUJOCO_GL"]
    import ctypes

    backend = None
    for name, libs in (("egl", ("libEGL.so.1", "libEGL.so")), ("osmesa", ("libOSMesa.so.8", "libOSMesa.so"))):
        for lib in libs:
            try:
                ctypes.CDLL(lib)
                backend = name
                break
            except OSError:
                continue
        if backend:
            break
    if backend is None:
        raise PlantError("offscreen rendering needs EGL or OSMesa: apt-get install libegl1 (or libosmesa6)")
    os.environ["MUJOCO_GL"] = backend
    os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    return backend


def render_rgb(plant, cameras=("front", "side"), size=(480, 640)) -> np.ndarray:
    """An RGB image (H, W·len(cameras), 3) uint8 of the plant's current state, one panel per camera, offscreen.

    Call :func:`choose_gl` before MuJoCo is first imported in the process.
    """
    import mujoco

    try:
        renderer = mujoco.Renderer(plant.model, int(size[0]), int(size[1]))
    except Exception as exc:  # no usable GL context
        raise PlantError(f"offscreen rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')}: {exc}") from None
    panels = []
    try:
        for cam in cameras:
            renderer.update_scene(plant.data, camera=cam)
            panels.append(renderer.render().copy())
    finally:
        renderer.close()
    return np.concatenate(panels, axis=1)


def render_png(plant, cameras=("front", "side"), size=(480, 640)) -> bytes:
    """A PNG (bytes) of :func:`render_rgb`.

    Call :func:`choose_gl` before MuJoCo is first imported in the process.
    """
    img = render_rgb(plant, cameras, size)
    from matplotlib.image import imsave  # no GUI back-end needed to encode a PNG

    buf = io.BytesIO()
    imsave(buf, img, format="png")
    return buf.getvalue()
