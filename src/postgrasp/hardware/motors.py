"""The motor backend protocol, and a backend on a simulated plant.

A :class:`MotorBackend` takes motor references in degrees and reports
:class:`MotorStatus` in degrees; ticks, IDs and bus details stay inside it.
:class:`ReferenceFollower` turns a plant (which executes action indices) into
something driven by references, so the same runtime drives simulated plants:
``backend = "plant"`` uses it directly, and the emulator test bench drives it
from the emulated servos' goal positions.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import PlantError
from ..problem import Config

__all__ = [
    "MotorStatus",
    "MotorBackend",
    "ReferenceFollower",
    "PlantMotorBackend",
    "HARDWARE_ERROR_BITS",
    "describe_error_bits",
]

#: Hardware Error Status bits of X-series servos (address 70).
HARDWARE_ERROR_BITS = {
    0x01: "input voltage error",
    0x04: "overheating",
    0x08: "motor encoder error",
    0x10: "electrical shock",
    0x20: "overload",
}


def describe_error_bits(bits: int) -> str:
    """Human-readable names of hardware error bits, e.g. ``"overload"``."""
    names = [name for bit, name in HARDWARE_ERROR_BITS.items() if bits & bit]
    rest = bits & ~sum(HARDWARE_ERROR_BITS)
    if rest:
        names.append(f"unknown bits 0x{rest:02x}")
    return ", ".join(names) or "none"


@dataclass(frozen=True)
class MotorStatus:
    """One reading of all servos, in planner motor order.

    Attributes
    ----------
    positions : ndarray, shape (M,)
        Present positions as motor references, degrees.
    goals : ndarray, shape (M,)
        Goal positions the servos hold, degrees.
    currents : ndarray, shape (M,)
        Present currents, mA.
    errors : tuple of int
        Hardware error bits per motor (0 = healthy).
    stamp : float
        ``time.monotonic()`` of the reading.
    retries : int
        Transactions repeated (or reconnections) to obtain it.
    goal_ticks : tuple of int
        Raw goal positions (for verifying a command reached the servos).
    """

    positions: np.ndarray
    goals: np.ndarray
    currents: np.ndarray
    errors: tuple[int, ...]
    stamp: float
    retries: int = 0
    goal_ticks: tuple[int, ...] = ()


@runtime_checkable
class MotorBackend(Protocol):
    """What the runtime needs from the motors.

    Degrees in, degrees out.  Every method raises
    :class:`~postgrasp.hardware.MotorCommError` when the bus fails after the
    configured retries and reconnections.
    """

    names: tuple[str, ...]

    def open(self, configure: bool = True) -> MotorStatus:
        """Connect and (unless ``configure`` is False: a dry run) configure operating mode and limits.

        Torque stays as it is.  Returns a first status.
        """
        ...

    def read(self, deadline: float | None = None) -> MotorStatus:
        """Present positions, goals, currents and hardware errors of every servo.

        Retries stop at ``deadline`` (``time.monotonic()``) if given.
        """
        ...

    def enable(self, refs: np.ndarray) -> None:
        """Set the goals to ``refs`` (degrees), then enable torque."""
        ...

    def command(self, refs: np.ndarray) -> list[int]:
        """Write goal positions (degrees) to every servo in one transaction; return the raw goals."""
        ...

    def close(self, torque: bool | None) -> Sequence[str] | None:
        """Leave torque on (``True``, holding the goals), off (``False``) or untouched (``None``); release the bus.

        Returns the motors whose torque could not be set (the bus did not answer), or None/empty.
        """
        ...


class ReferenceFollower:
    """A plant driven by motor references instead of action indices.

    ``set_references(refs)`` executes the action whose increment ``δσ_a`` equals
    ``refs − current`` (within a quarter step, to absorb tick rounding); equal
    references do nothing.  Thread-safe: an emulator thread may call it while
    a pose stream reads :attr:`pose`.

    Parameters
    ----------
    plant : Plant
        Any :class:`~postgrasp.plants.Plant`; it is reset here (``seed``).
    cfg : Config
        Supplies the action increments.
    """

    def __init__(self, plant, cfg: Config, seed=None):
        self.plant = plant
        self.incr = cfg.actions.increments
        self.tol = 0.25 * cfg.actions.step
        self.lock = threading.Lock()
        obs = plant.reset(seed=seed)
        self._pose = np.asarray(obs.pose, dtype=float)
        self.refs = np.asarray(obs.motors, dtype=float)
        self.actions: list[int] = []

    @property
    def pose(self) -> list[float]:
        with self.lock:
            return [float(v) for v in self._pose]

    def action_for(self, refs) -> int | None:
        """The action that moves from the current references to ``refs`` (None: no change).

        Raises
        ------
        PlantError
            The change is not one action's increment (nothing is moved).
        """
        delta = np.asarray(refs, dtype=float) - self.refs
        if np.max(np.abs(delta)) < self.tol:
            return None
        dev = np.max(np.abs(self.incr - delta), axis=1)
        a = int(np.argmin(dev))
        if dev[a] > self.tol or not np.any(self.incr[a]):
            raise PlantError(f"reference change {np.round(delta, 3).tolist()} is not one action's increment")
        return a

    def set_references(self, refs) -> int | None:
        """Move to ``refs`` (degrees); return the executed action, or None if nothing moved."""
        with self.lock:
            a = self.action_for(refs)
            if a is None:
                return None
            obs = self.plant.apply(a)
            self._pose = np.asarray(obs.pose, dtype=float)
            self.refs = np.asarray(obs.motors, dtype=float)
            self.actions.append(a)
            return a


class PlantMotorBackend:
    """``backend = "plant"``: the planner config's simulated plant behind the motor protocol.

    Motion settles instantly; currents are zero; there are never errors.
    """

    def __init__(self, follower: ReferenceFollower, names: tuple[str, ...]):
        self.follower = follower
        self.names = tuple(names)
        self.enabled = False
        self.commands = 0

    def open(self, configure: bool = True) -> MotorStatus:
        return self.read()

    def read(self, deadline: float | None = None) -> MotorStatus:
        with self.follower.lock:
            refs = self.follower.refs.copy()
        return MotorStatus(refs, refs.copy(), np.zeros_like(refs), (0,) * refs.size, time.monotonic())

    def enable(self, refs) -> None:
        self.enabled = True

    def command(self, refs) -> list[int]:
        self.follower.set_references(refs)
        self.commands += 1
        return []

    def close(self, torque: bool | None) -> None:
        if torque is not None:
            self.enabled = bool(torque)
