"""The plant protocol: ``reset``, ``observe``, ``apply``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Observation", "Plant", "SeedLike", "make_rng"]

SeedLike = int | np.random.SeedSequence | np.random.Generator | None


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
        Plant-specific extras (tendon tensions, contact forces, flags, ...).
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


def make_rng(seed: SeedLike) -> np.random.Generator:
    """A ``numpy.random.Generator`` from an int, a SeedSequence, a Generator or None."""
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(seed)
