"""The paper's settings (Table 1 and Section 2.3) as ready configs, and its reference results (Tables 2, 3).

The problem's dataclass defaults are the paper's values (step δ, motor range
and margin, weights λ, thresholds, step limit, plant noise; see
:mod:`postgrasp.problem`); what is specific to the paper's hand is here: σ, μ,
the motor names and the support motors with their closure floors.
"""

from __future__ import annotations

import numpy as np

from .errors import ConfigError, InputError
from .problem import ActionSet, Config, CostWeights, EffectTable, GraspFloor, MotorRange, PlantSpec, Task

__all__ = [
    "paper_config",
    "PRESETS",
    "preset",
    "PAPER_SIGMA",
    "PAPER_MU",
    "PAPER_TABLE2",
    "PAPER_TABLE3",
    "PAPER_SWITCHES",
    "TILT_TARGETS",
    "TWO_DIM_TARGETS",
    "MUJOCO_TILT_TARGETS",
    "MUJOCO_2D_TARGETS",
    "default_targets",
]

MOTORS = ("thumb", "index", "middle", "ring", "pinky")

#: Table 1, σ over (thumb, index, middle, ring, pinky).
PAPER_SIGMA = np.array(
    [
        [0, 0, 0, 0, 0],
        [1, 0, 0, 0, 0],
        [0, 1, 0, 0, 0],
        [0, 0, 1, 0, 0],
        [-1, 0, 0, 0, 0],
        [0, -1, 0, 0, 0],
        [0, 0, -1, 0, 0],
        [1, -1, 0, 0, 0],
        [-1, 1, 0, 0, 0],
        [0, 1, -1, 0, 0],
        [0, -1, 1, 0, 0],
    ],
    dtype=float,
)

#: Table 1, nominal effects (tilt, rotation) in degrees per action.
PAPER_MU = np.array(
    [
        [0.0, 0.0],
        [0.4, -0.8],
        [0.9, 0.5],
        [0.7, -0.3],
        [-0.4, 0.8],
        [-0.9, -0.5],
        [-0.7, 0.3],
        [1.0, -1.2],
        [-1.0, 1.2],
        [1.3, 0.8],
        [-1.3, -0.8],
    ]
)

#: Paper targets, Section 3.
TILT_TARGETS = ((10.0,), (15.0,), (20.0,), (-10.0,), (-15.0,), (-20.0,))
TWO_DIM_TARGETS = ((10.0, 5.0), (15.0, -8.0), (-10.0, 8.0), (-15.0, -10.0), (20.0, 0.0))
#: The paper's targets inside the default MuJoCo hand's reach (v2, docs/mujoco.md, "Closed loop on the
#: paper's targets": every single-axis target and three of the five 2-D ones converged in 10 of 10 trials
#: with the calibrated tables of ``examples/mujoco-*-calibrated.toml``; [-15, -10] slips, [20, 0] is out of reach).
MUJOCO_TILT_TARGETS = TILT_TARGETS
#: The 2-D targets of the paper inside the default MuJoCo hand's reach (see above).
MUJOCO_2D_TARGETS = ((10.0, 5.0), (15.0, -8.0), (-10.0, 8.0))

#: Table 2: target -> (final error, average error, steps, action energy).
PAPER_TABLE2 = {
    (10.0,): (0.50, 5.24, 7.35, 14.60),
    (15.0,): (0.43, 7.69, 11.25, 22.30),
    (20.0,): (0.63, 10.03, 15.40, 30.80),
    (-10.0,): (0.48, 5.23, 7.45, 14.80),
    (-15.0,): (0.44, 7.71, 11.30, 22.60),
    (-20.0,): (0.57, 9.97, 15.45, 30.90),
}
#: Table 3: target -> (final error, average error, steps, action energy).
PAPER_TABLE3 = {
    (10.0, 5.0): (1.05, 5.94, 7.15, 14.15),
    (15.0, -8.0): (0.99, 8.68, 12.95, 25.80),
    (-10.0, 8.0): (1.16, 6.61, 8.65, 17.10),
    (-15.0, -10.0): (0.96, 9.43, 11.30, 22.55),
    (20.0, 0.0): (0.94, 10.28, 16.25, 32.40),
}
#: Section 3.2: mean action switches in the 2-D task per horizon.
PAPER_SWITCHES = {1: 3.70, 3: 3.13}


def paper_config(task: str = "2d", horizon: int = 3) -> Config:
    """The paper's problem.

    Parameters
    ----------
    task : {"2d", "tilt"}
        ``"2d"``: pose (tilt, rotation), threshold 1.5°; ``"tilt"``: pose (tilt,),
        threshold 1.0°, only the tilt column of Table 1.  The preset names
        ``"paper-2d"`` and ``"paper-tilt"`` are accepted too.
    horizon : int
        Prediction horizon H (the paper: 3; its comparison: 1).

    Returns
    -------
    Config
    """
    if isinstance(task, str) and task.startswith("paper-"):
        task = task[len("paper-"):]
    if task not in ("2d", "tilt"):
        raise InputError("task", task, 'must be "2d" or "tilt" (or "paper-2d", "paper-tilt")')
    two = task == "2d"
    mu = PAPER_MU if two else PAPER_MU[:, :1]
    axes = ("tilt", "rotation") if two else ("tilt",)
    return Config(
        actions=ActionSet(PAPER_SIGMA, motors=MOTORS),
        effects=EffectTable(mu, axes=axes),
        motors=MotorRange(initial=MotorRange.default_initial(len(MOTORS))),
        weights=CostWeights(),
        task=Task(initial_pose=Task.default_initial_pose(len(axes)), threshold=Task.default_threshold(len(axes))),
        grasp=GraspFloor(support=(3, 4), floor=np.array([45.0, 45.0])),
        horizon=horizon,
        plant=PlantSpec(),
        name=f"paper-{task}",
    )


def default_targets(n_axes: int, plant_kind: str = "table") -> tuple:
    """The targets of a task by default: the paper's (table plant) or the MuJoCo hand's reachable ones."""
    mujoco = plant_kind == "mujoco"
    if n_axes == 1:
        return MUJOCO_TILT_TARGETS if mujoco else TILT_TARGETS
    if n_axes == 2:
        return MUJOCO_2D_TARGETS if mujoco else TWO_DIM_TARGETS
    raise ConfigError("target", None, f"is required: no default targets for {n_axes} pose axes")


PRESETS = {"paper-2d": lambda: paper_config("2d"), "paper-tilt": lambda: paper_config("tilt")}


def preset(name: str) -> Config:
    """A named preset: ``paper-2d`` or ``paper-tilt`` (or ``2d``, ``tilt``, as :func:`paper_config` names them)."""
    key = f"paper-{name}" if isinstance(name, str) and f"paper-{name}" in PRESETS else name
    try:
        return PRESETS[key]()
    except (KeyError, TypeError):
        raise ConfigError("preset", name, f"must be one of {', '.join(PRESETS)} (or 2d, tilt)") from None
