"""Plants behind one protocol: the paper's table plant; optional back-ends in submodules."""

from .base import Observation, Plant, make_rng
from .table import TablePlant

__all__ = ["Observation", "Plant", "TablePlant", "make_rng"]
