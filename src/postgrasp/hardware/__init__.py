"""Running postgrasp on a real (or emulated) hand.

- :mod:`.config`: the hand config (TOML): motor backend, transmission, pose source, safety, runtime;
- :mod:`.motors`: the :class:`~.motors.MotorBackend` protocol and a plant-backed backend;
- :mod:`.dynamixel`: the Dynamixel backend on the official ``dynamixel-sdk`` (pip extra ``dynamixel``);
- :mod:`.pose`: the :class:`~.pose.PoseSource` protocol, a UDP/JSON source, a plant-backed source,
  and the validation every reading goes through;
- :mod:`.runtime`: the real-time loop, with its deadline, watchdog, clamping, signals and stop reasons.

Nothing here is imported by ``import postgrasp``; ``dynamixel_sdk`` is imported
only by :mod:`.dynamixel`.
"""

from __future__ import annotations

from ..errors import PostgraspError

__all__ = ["HardwareError", "MotorCommError", "ServoFault", "PoseRejected"]


class HardwareError(PostgraspError):
    """A hardware back-end failed (port, bus, servo, pose stream)."""


class MotorCommError(HardwareError):
    """The servo bus did not answer correctly after the configured retries and reconnections."""


class ServoFault(HardwareError):
    """A servo reported a hardware error (overload, overheating, ...)."""

    def __init__(self, message: str, motor: str = "", bits: int = 0):
        super().__init__(message)
        self.motor = motor
        self.bits = bits


class PoseRejected(HardwareError):
    """A pose reading failed validation (non-finite, stale, impossible jump, malformed)."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"pose rejected ({reason}): {detail}")
        self.reason = reason
        self.detail = detail
