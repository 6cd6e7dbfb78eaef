"""postgrasp: post-grasp pose adjustment for tendon-driven underactuated hands.

Finite-action-set receding-horizon planning of motor references (Hu & Li).
"""

from .costs import TERM_NAMES
from .episode import Episode, run_episode, run_episodes
from .errors import ConfigError, DeadlineError, InfeasibleError, InputError, PlantError, PostgraspError, SearchError
from .metrics import Metrics, episode_metrics
from .planner import Plan, Planner
from .plants import Observation, Plant, TablePlant
from .presets import paper_config, preset
from .problem import ActionSet, Config, CostWeights, EffectTable, GraspFloor, MotorRange, PlantSpec, Task

#: The version, in this one place (pyproject.toml reads it from here).
__version__ = "0.1.0"


def __getattr__(name: str):
    # ``pg.policies`` (policies over the loop and the Gymnasium environments) on first use.
    if name == "policies":
        import importlib

        return importlib.import_module(f"{__name__}.policies")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


from ._gymhook import install as _install_gym  # noqa: E402  (registers the environments when Gymnasium is imported)

_install_gym()

__all__ = [
    "ActionSet",
    "Config",
    "ConfigError",
    "CostWeights",
    "EffectTable",
    "Episode",
    "GraspFloor",
    "InfeasibleError",
    "InputError",
    "Metrics",
    "MotorRange",
    "Observation",
    "Plan",
    "Planner",
    "Plant",
    "PlantError",
    "PlantSpec",
    "PostgraspError",
    "SearchError",
    "DeadlineError",
    "TERM_NAMES",
    "TablePlant",
    "Task",
    "episode_metrics",
    "paper_config",
    "preset",
    "run_episode",
    "run_episodes",
]
