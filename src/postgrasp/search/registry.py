"""Choosing a search method by name; ``"auto"`` picks the fastest exact one."""

from __future__ import annotations

from ..validation import choice, register_choices
from .base import Model, SearchMethod
from .bnb import BranchAndBound
from .dfs import DepthFirst
from .dp import DynamicProgramming
from .exhaustive import Exhaustive, LevelExhaustive
from .hybrid import Hybrid

#: The search methods by name (``"auto"`` is not one: :func:`choose` picks one of these).
METHODS: dict[str, type[SearchMethod]] = {
    "exhaustive": Exhaustive,
    "branch_and_bound": BranchAndBound,
    "dp": DynamicProgramming,
    "depth_first": DepthFirst,
    "hybrid": Hybrid,
}

#: The values of ``planner.search``: ``"auto"`` and every method of :data:`METHODS`.
SEARCH_METHODS = register_choices("planner.search", ("auto", *METHODS))

#: Up to this many sequences, the precomputed exhaustive search is the fastest (benchmarks/bench_planner.py).
AUTO_EXHAUSTIVE_MAX = 20_000


def choose(model: Model) -> type[SearchMethod]:
    """The method ``"auto"`` uses for a model."""
    if model.n_actions**model.horizon <= AUTO_EXHAUSTIVE_MAX:
        return Exhaustive if model.constant_table else LevelExhaustive
    return Hybrid


def make(model: Model, method: str) -> SearchMethod:
    if method == "auto":
        return choose(model)(model)
    if method == "exhaustive" and not model.constant_table:
        return LevelExhaustive(model)
    return METHODS[choice("planner.search", method)](model)
