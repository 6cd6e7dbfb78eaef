"""The plant protocol: ``reset``, ``observe``, ``apply``; what a plant may report and offer beyond it.

A plant declares its extras instead of being probed for them:

* ``info_keys`` (class attribute, a frozenset): the keys its observations put in
  :attr:`Observation.info`, each one of :data:`INFO_KEYS`;
* :class:`StatefulPlant`: a plant that can snapshot and restore its whole state
  (``save_state`` / ``restore_state``), e.g. for calibration from many start states;
* :class:`ContinuousPlant`: a plant that also accepts a continuous reference
  increment (``apply_increment``), e.g. for a resolved-rate baseline.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["INFO_KEYS", "Observation", "Plant", "StatefulPlant", "ContinuousPlant", "SeedLike", "make_rng",
           "motor_jacobian"]

SeedLike = int | np.random.SeedSequence | np.random.Generator | None

#: Every key a plant may put in ``Observation.info``, with its meaning.  The library reads
#: ``margin`` (or the key ``grasp.margin_key`` names) and ``settle_timeout``; the rest is for
#: reports, logs and tests.  A new key is declared here and in the plant's ``info_keys``.
INFO_KEYS: dict[str, str] = {
    "step": "int, actions executed since reset",
    "margin": "float, grasp margin: fraction by which the payload could grow before the grasp slips; -1 without a grasp",
    "normal_force": "(F,) floats, normal force of each finger on the object, N (a per-finger margin)",
    "in_contact": "(F,) bools, finger touches the object",
    "fingers_in_contact": "int, number of fingers touching the object",
    "palm_contact": "bool, the object touches the palm",
    "angles": "(3,) floats, true object angles (tilt, rotation, twist), degrees",
    "angles_observed": "(3,) floats, the angles with observation noise, degrees",
    "axes3": "(3,) str, names of the three angles",
    "tension": "(M,) floats, actuator (tendon) forces, N",
    "displacement_mm": "(3,) floats, object displacement since the grasp, mm",
    "displacement": "float, its norm, mm",
    "friction_use": "(F,) floats, tangential / (friction x normal) force of each finger",
    "settle_time": "float, simulated seconds the last action took to settle",
    "settle_timeout": "bool, the last action did not settle in time (calibration drops its sample)",
    "sim_time": "float, simulated time, s",
    "servo_status": "MotorStatus, the servo reading of a hardware observation (the runtime's; becomes Step.status)",
}


@dataclass(frozen=True)
class Observation:
    """What a plant reports after reset and after each action.

    Attributes
    ----------
    pose : ndarray, shape (D,)
        Observed object pose s_k, degrees.
    motors : ndarray, shape (M,)
        Motor references m_k, degrees.
    info : dict
        Plant-specific extras (tendon tensions, contact forces, flags, ...):
        keys of :data:`INFO_KEYS`, those the plant declares in ``info_keys``.
    """

    pose: np.ndarray
    motors: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Plant(Protocol):
    """Anything the episode runner can close the loop on.

    Seeding contract (as Gymnasium's): ``reset(seed=s)`` re-seeds the plant's
    generator from ``s``; ``reset()`` keeps the current generator, so a plant
    seeded once gives a reproducible series of episodes.
    """

    def reset(self, seed: SeedLike = None) -> Observation:
        """Start an episode; return the first observation."""
        ...

    def observe(self) -> Observation:
        """The current observation, without acting."""
        ...

    def apply(self, action: int) -> Observation:
        """Execute one action (index into the action set); return the new observation."""
        ...


@runtime_checkable
class StatefulPlant(Plant, Protocol):
    """A plant whose whole state can be saved and restored exactly."""

    def save_state(self) -> Any:
        """A snapshot of the plant's state."""
        ...

    def restore_state(self, state: Any) -> None:
        """Return exactly to a snapshot taken by :meth:`save_state`."""
        ...


@runtime_checkable
class ContinuousPlant(Plant, Protocol):
    """A plant that also takes any reference increment, not only the action set's."""

    def apply_increment(self, delta) -> Observation:
        """Move the motor references by ``delta`` (M,), degrees; return the new observation.

        Raises :class:`~postgrasp.errors.PlantError` when the references would leave their range.
        """
        ...


def motor_jacobian(increments: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """The least-squares motor Jacobian J (D, M) of an effect table: μ_a ≈ J (δσ_a) over all actions.

    ``increments`` (A, M) = δσ, ``mu`` (A, D).  Motors that no action moves get a zero column
    (the minimum-norm solution).
    """
    jt, *_ = np.linalg.lstsq(np.asarray(increments, dtype=float), np.asarray(mu, dtype=float), rcond=None)
    return jt.T


def make_rng(seed: SeedLike) -> np.random.Generator:
    """A ``numpy.random.Generator`` from an int, a SeedSequence, a Generator or None."""
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(seed)
