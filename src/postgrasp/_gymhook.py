"""Register the Gymnasium environments without importing Gymnasium (``import postgrasp`` stays light).

The registration itself is Gymnasium's idiom: importing :mod:`postgrasp.envs`
registers :data:`postgrasp.envs.ENV_IDS` (so ``gymnasium.make("postgrasp.envs:postgrasp/PoseAdjust-v0")``
works in any process).  Gymnasium 1.x has no plugin entry points, so that a plain
``import postgrasp`` is enough too, :func:`install` imports :mod:`postgrasp.envs` at once if
Gymnasium is already imported, and otherwise puts a finder on ``sys.meta_path`` that imports it
right after Gymnasium's own package has been imported (removing itself when Gymnasium is imported).
Nothing happens when Gymnasium is not installed.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys

__all__ = ["install"]


def _register() -> None:
    # postgrasp.envs registers at its import; when it is the module importing Gymnasium
    # (``from postgrasp.envs import ...`` first), it is half-initialised here and registers at its end.
    if "postgrasp.envs" not in sys.modules:
        importlib.import_module("postgrasp.envs")


class _Loader(importlib.abc.Loader):
    """Gymnasium's own loader, then the registration."""

    def __init__(self, inner):
        self.inner = inner

    def create_module(self, spec):
        return self.inner.create_module(spec)

    def exec_module(self, module) -> None:
        _remove()
        self.inner.exec_module(module)
        _register()


class _Finder(importlib.abc.MetaPathFinder):
    """Finds ``gymnasium`` the usual way and wraps its loader.

    It stays on ``sys.meta_path`` until Gymnasium is actually imported: a
    mere ``importlib.util.find_spec("gymnasium")`` (a probe for the extra)
    must not use it up.
    """

    busy = False

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium" or self.busy:
            return None
        self.busy = True
        try:
            spec = importlib.util.find_spec(name)
        finally:
            self.busy = False
        if spec is not None and spec.loader is not None:
            spec.loader = _Loader(spec.loader)
        return spec


_FINDER = _Finder()


def _remove() -> None:
    if _FINDER in sys.meta_path:
        sys.meta_path.remove(_FINDER)


def install() -> None:
    """Register now if Gymnasium is imported, else when it is (no-op if it is not installed)."""
    if "gymnasium" in sys.modules:
        _register()
    elif _FINDER not in sys.meta_path and importlib.util.find_spec("gymnasium") is not None:
        sys.meta_path.insert(0, _FINDER)
