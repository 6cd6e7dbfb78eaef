"""Skips per optional extra: a test that needs an extra says so, and only that test is skipped without it.

Use the mark on a test (``@needs.dynamixel``) or, in a fixture, :func:`require`
(``require("dynamixel")``) so that every test using the fixture is skipped.
"""

from __future__ import annotations

import importlib.util
from types import SimpleNamespace

import pytest

#: The module each pip extra provides.
MODULES = {"dynamixel": "dynamixel_sdk", "mcap": "mcap", "mujoco": "mujoco", "ray": "ray"}


def missing(extra: str) -> bool:
    """True when the extra's module cannot be imported here."""
    return importlib.util.find_spec(MODULES[extra]) is None


def _reason(extra: str) -> str:
    return f"needs the {extra} extra (pip install 'postgrasp[{extra}]')"


def require(extra: str) -> None:
    """Skip the calling test (or fixture's test) when ``extra`` is missing."""
    if missing(extra):
        pytest.skip(_reason(extra))


#: ``needs.<extra>``: a skip mark for tests that need that extra.
needs = SimpleNamespace(**{e: pytest.mark.skipif(missing(e), reason=_reason(e)) for e in MODULES})
