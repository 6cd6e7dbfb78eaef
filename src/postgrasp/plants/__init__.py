"""Plants behind one protocol: the paper's table plant; optional back-ends in submodules."""

from __future__ import annotations

from ..errors import ConfigError
from ..problem import Config
from .base import Observation, Plant, SeedLike, make_rng
from .table import TablePlant

__all__ = ["Observation", "Plant", "TablePlant", "make_rng", "make_plant"]


def make_plant(cfg: Config, seed: SeedLike = None) -> Plant:
    """The plant ``cfg.plant.kind`` for a config.

    ``"table"`` is the paper's plant (eq. 3); ``"mujoco"`` the MuJoCo
    tendon-driven hand (pip extra ``mujoco``), imported only here.
    """
    kind = cfg.plant.kind
    if kind == "table":
        if cfg.plant.options:
            key = next(iter(cfg.plant.options))
            raise ConfigError(f"plant.options.{key}", cfg.plant.options[key], "the table plant takes no options")
        return TablePlant(cfg, seed=seed)
    if kind == "mujoco":
        try:
            from .mujoco import MujocoPlant
        except ModuleNotFoundError as exc:
            raise ConfigError("plant.kind", kind, f"needs the mujoco extra: pip install 'postgrasp[mujoco]' ({exc.name})") from None
        return MujocoPlant.from_config(cfg, seed=seed)
    raise ConfigError("plant.kind", kind, "unknown plant kind")
