"""Plants behind one protocol: the paper's table plant; optional back-ends in submodules."""

from __future__ import annotations

from ..errors import ConfigError
from ..problem import Config
from ..validation import register_choices
from .base import INFO_KEYS, Observation, Plant, SeedLike, StatefulPlant, make_rng
from .table import TablePlant

__all__ = [
    "INFO_KEYS", "Observation", "Plant", "PLANT_KINDS", "StatefulPlant", "TablePlant", "make_rng", "make_plant",
    "check_plant_options",
]

#: The values of ``plant.kind``, one per branch of :func:`make_plant`.
PLANT_KINDS = register_choices("plant.kind", ("table", "mujoco"))


def make_plant(cfg: Config, seed: SeedLike = None) -> Plant:
    """The plant ``cfg.plant.kind`` for a config.

    ``"table"`` is the paper's plant (eq. 3; ``[plant.options] effects`` sets
    its true table when it must differ from the planner's, ``drift_effects``
    and ``drift_step`` change it mid-episode); ``"mujoco"`` the MuJoCo
    tendon-driven hand (pip extra ``mujoco``), imported only here.
    """
    kind = cfg.plant.kind
    if kind == "table":
        return TablePlant.from_config(cfg, seed=seed)
    if kind == "mujoco":
        try:
            from .mujoco import MujocoPlant
        except ModuleNotFoundError as exc:
            raise ConfigError("plant.kind", kind, f"needs the mujoco extra: pip install 'postgrasp[mujoco]' ({exc.name})") from None
        return MujocoPlant.from_config(cfg, seed=seed)
    raise ConfigError("plant.kind", kind, "unknown plant kind")


def check_plant_options(cfg: Config) -> None:
    """Validate ``cfg.plant.options`` for its kind without building the plant (a ConfigError names the field).

    Needs no optional back-end: the MuJoCo hand's parameters are pure Python.
    """
    if cfg.plant.kind == "table":
        TablePlant.from_config(cfg)
    elif cfg.plant.kind == "mujoco":
        from .mujoco.model import HandParams

        HandParams.from_options(cfg.plant.options)
