"""Skips per optional extra: a test that needs an extra says so, and only that test is skipped without it.

Use the mark on a test (``@needs.dynamixel``) or, in a fixture, :func:`require`
(``require("dynamixel")``) so that every test using the fixture is skipped.
"""

from __future__ import annotations

import importlib.util
from types import SimpleNamespace

import pytest

#: The module each pip extra provides.
MODULES = {"dynamixel": "dynamixel_sdk", "mcap": "mcap", "mujoco": "mujoco", "ray": "ray", "vision": "cv2",
           "gym": "gymnasium", "live": "foxglove", "ros2": "rosbags"}


def missing(extra: str) -> bool:
    """True when the extra's module cannot be imported here."""
    return importlib.util.find_spec(MODULES[extra]) is None


def _reason(extra: str) -> str:
    return f"needs the {extra} extra (pip install 'postgrasp[{extra}]')"


def require(extra: str) -> None:
    """Skip the calling test (or fixture's test, or a whole module that needs nothing else) when ``extra`` is missing."""
    if missing(extra):
        pytest.skip(_reason(extra), allow_module_level=True)


#: ``needs.<extra>``: a skip mark for tests that need that extra.
needs = SimpleNamespace(**{e: pytest.mark.skipif(missing(e), reason=_reason(e)) for e in MODULES})


#: The Debian package that provides each offscreen GL back-end MuJoCo can render with.
GL_PACKAGES = {"egl": "libegl1", "osmesa": "libosmesa6"}


def gl_problem() -> str | None:
    """Why MuJoCo cannot render offscreen here (no GL back-end loads), else None; checked in a subprocess."""
    import subprocess
    import sys

    code = ("from postgrasp.plants.mujoco.render import choose_gl; choose_gl(); import mujoco; "
            "ctx = mujoco.GLContext(16, 16); ctx.make_current(); ctx.free()")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    if p.returncode == 0:
        return None
    import os

    chosen = os.environ.get("MUJOCO_GL")
    package = GL_PACKAGES.get(chosen, "libegl1")
    return (f"no offscreen GL back-end loads{f' (MUJOCO_GL={chosen})' if chosen else ''}: "
            f"apt-get install {package} (EGL: libegl1, OSMesa: libosmesa6) to run the rendering tests")


def require_gl() -> None:
    """Skip the calling test, with one line naming the apt package, when MuJoCo cannot render offscreen."""
    require("mujoco")
    global _GL
    if _GL is _UNKNOWN:
        _GL = gl_problem()
    if _GL is not None:
        pytest.skip(_GL)


_UNKNOWN = object()
_GL: object = _UNKNOWN
