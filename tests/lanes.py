"""State counts of the exactness checks: a push size that always runs, the full count in the ``full`` lane."""

from __future__ import annotations

import pytest


def lane(push: int, full: int):
    """``push`` (always run) and ``full`` (the ``full`` lane) as parameters of a state count."""
    return [pytest.param(push, id=f"n{push}"), pytest.param(full, id=f"n{full}", marks=pytest.mark.full)]
