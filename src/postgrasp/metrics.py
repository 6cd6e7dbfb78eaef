"""Per-trial metrics of an episode (DESIGN.md, "The method, exactly")."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .episode import Episode

__all__ = ["Metrics", "METRIC_NAMES", "episode_metrics"]

METRIC_NAMES = ("final_error", "average_error", "steps", "action_energy", "switches", "success")


@dataclass(frozen=True)
class Metrics:
    """The metrics of one trial.

    Attributes
    ----------
    final_error : float
        ‖s_d − s_K‖₂, degrees.
    average_error : float
        Mean of ‖s_d − s_k‖₂ over k = 0..K (the initial error included).
    steps : int
        K, executed actions.
    action_energy : float
        Σ_k ‖σ_{a_k}‖².
    switches : int
        #{k ≥ 1 : a_k ≠ a_{k−1}}.
    success : bool
    """

    final_error: float
    average_error: float
    steps: int
    action_energy: float
    switches: int
    success: bool

    def as_dict(self) -> dict:
        return asdict(self)


def episode_metrics(ep: Episode) -> Metrics:
    """Compute :class:`Metrics` of one episode."""
    err = ep.errors
    sig = ep.sigma[ep.actions] if ep.steps else np.zeros((0, ep.sigma.shape[1]))
    return Metrics(
        final_error=float(err[-1]),
        average_error=float(err.mean()),
        steps=ep.steps,
        action_energy=float(np.einsum("km,km->", sig, sig)),
        switches=int(np.count_nonzero(ep.actions[1:] != ep.actions[:-1])),
        success=bool(ep.success),
    )
