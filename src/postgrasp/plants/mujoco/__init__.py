"""The MuJoCo tendon-driven underactuated hand (pip extra ``mujoco``).

:mod:`.model` (parameters and MJCF) is pure Python; :mod:`.plant` imports
MuJoCo.  ``MujocoPlant`` is loaded lazily so that the model can be inspected
and exported without importing MuJoCo.
"""

from .model import FINGERS, HandParams, build_mjcf

__all__ = ["FINGERS", "HandParams", "MujocoPlant", "PlantState", "build_mjcf"]


def __getattr__(name):
    if name in ("MujocoPlant", "PlantState", "AXES3"):
        from . import plant

        return getattr(plant, name)
    raise AttributeError(name)
