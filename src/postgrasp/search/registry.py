"""Choosing a search method by name."""

from __future__ import annotations

from ..errors import ConfigError
from .base import Model, SearchMethod
from .exhaustive import Exhaustive

METHODS: dict[str, type[SearchMethod]] = {"exhaustive": Exhaustive}


def make(model: Model, method: str) -> SearchMethod:
    if method == "auto":
        return Exhaustive(model)
    try:
        cls = METHODS[method]
    except KeyError:
        raise ConfigError("planner.search", method, f"must be one of auto, {', '.join(METHODS)}") from None
    return cls(model)
