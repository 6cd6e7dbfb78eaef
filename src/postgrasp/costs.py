"""The cost terms of eq. (4), one small class each.

A sequence's cost is a sum of *stage* costs, one per predicted step
h = 0..H−1: stage h sees the action a_h, the previous action a_{h−1} (the last
executed action for h = 0, or none) and the predicted state after the action,
ŝ_{h+1} and m̂_{h+1}.  Every term is written in this stage form, vectorised
over N candidates, so that every search method (exhaustive, branch-and-bound,
dynamic programming) evaluates exactly the same arithmetic.

All terms are non-negative, which makes branch-and-bound exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .problem import Config

__all__ = [
    "CostTerm",
    "PoseError",
    "ActionMagnitude",
    "MotorLimitMargin",
    "GraspMargin",
    "Switching",
    "TERM_NAMES",
    "build_terms",
]

#: Names of the terms, in the order of eq. (4).
TERM_NAMES = ("pose_error", "action_magnitude", "motor_limit", "grasp_margin", "switching")

NO_ACTION = -1  # marks "no previous action"


class CostTerm:
    """One weighted, non-negative term of the sequence cost.

    Subclasses implement :meth:`stage`.
    """

    name: str = ""

    def __init__(self, weight: float):
        self.weight = float(weight)

    def stage(
        self,
        target: np.ndarray,
        pose_next: np.ndarray,
        motors_next: np.ndarray,
        action: np.ndarray,
        previous: np.ndarray,
        margin_next: np.ndarray | None = None,
    ) -> np.ndarray:
        """Weighted stage cost of N candidates.

        Parameters
        ----------
        target : ndarray, shape (D,)
            s_d.
        pose_next : ndarray, shape (N, D)
            ŝ_{h+1}.
        motors_next : ndarray, shape (N, M)
            m̂_{h+1}.
        action : ndarray of int, shape (N,)
            a_h.
        previous : ndarray of int, shape (N,)
            a_{h−1}, or ``-1`` where there is none.
        margin_next : ndarray, shape (N, K), optional
            ĝ_{h+1}, the predicted grasp margins (only with a predictive margin model).

        Returns
        -------
        ndarray, shape (N,)
        """
        raise NotImplementedError


class PoseError(CostTerm):
    """λ_e ‖s_d − ŝ_{h+1}‖²_Q."""

    name = "pose_error"

    def __init__(self, weight: float, Q: np.ndarray):
        super().__init__(weight)
        self.Q = np.asarray(Q, dtype=float)
        self.identity = bool(np.array_equal(self.Q, np.eye(self.Q.shape[0])))

    def stage(self, target, pose_next, motors_next, action, previous, margin_next=None):
        err = target - pose_next
        if self.identity:
            q = np.einsum("nd,nd->n", err, err)
        else:
            q = np.einsum("nd,de,ne->n", err, self.Q, err)
        return self.weight * q


class ActionMagnitude(CostTerm):
    """λ_θ ‖σ_{a_h}‖² (eq. 2's ‖a‖²/‖δ‖²)."""

    name = "action_magnitude"

    def __init__(self, weight: float, sigma: np.ndarray):
        super().__init__(weight)
        self.per_action = self.weight * np.einsum("am,am->a", sigma, sigma)

    def stage(self, target, pose_next, motors_next, action, previous, margin_next=None):
        return self.per_action[action]


class MotorLimitMargin(CostTerm):
    """λ_l Σ_j [(max(0, lo + c − m̂_j)/c)² + (max(0, m̂_j − (hi − c))/c)²]."""

    name = "motor_limit"

    def __init__(self, weight: float, lower: float, upper: float, margin: float):
        super().__init__(weight)
        self.low = lower + margin
        self.high = upper - margin
        self.margin = margin

    def stage(self, target, pose_next, motors_next, action, previous, margin_next=None):
        under = np.maximum(0.0, self.low - motors_next) / self.margin
        over = np.maximum(0.0, motors_next - self.high) / self.margin
        return self.weight * (np.einsum("nm,nm->n", under, under) + np.einsum("nm,nm->n", over, over))


class GraspMargin(CostTerm):
    """λ_s Σ_{j ∈ support} (max(0, g_j − m̂_j)/δ)²: closure floors on support motors;
    plus, with a predictive margin model, λ_s Σ_k (max(0, g_min,k − ĝ_k)/scale_k)²."""

    name = "grasp_margin"

    def __init__(self, weight: float, support: tuple[int, ...], floor: np.ndarray, step: float,
                 margin_min: np.ndarray | None = None, margin_scale: np.ndarray | None = None):
        super().__init__(weight)
        self.support = np.asarray(support, dtype=int)
        self.floor = np.asarray(floor, dtype=float)
        self.step = float(step)
        self.margin_min = None if margin_min is None else np.asarray(margin_min, dtype=float)
        self.margin_scale = None if margin_scale is None else np.asarray(margin_scale, dtype=float)

    def floor_part(self, motors_next: np.ndarray) -> np.ndarray:
        short = np.maximum(0.0, self.floor - motors_next[:, self.support]) / self.step
        return self.weight * np.einsum("nm,nm->n", short, short)

    def margin_part(self, margin_next: np.ndarray) -> np.ndarray:
        short = np.maximum(0.0, self.margin_min - margin_next) / self.margin_scale
        return self.weight * np.einsum("nk,nk->n", short, short)

    def stage(self, target, pose_next, motors_next, action, previous, margin_next=None):
        out = np.zeros(motors_next.shape[0]) if self.support.size == 0 else self.floor_part(motors_next)
        if self.margin_min is not None and margin_next is not None:
            out = out + self.margin_part(margin_next)
        return out


class Switching(CostTerm):
    """λ_c ‖σ_{a_h} − σ_{a_{h−1}}‖², zero where there is no previous action."""

    name = "switching"

    def __init__(self, weight: float, sigma: np.ndarray):
        super().__init__(weight)
        diff = sigma[:, None, :] - sigma[None, :, :]
        A = sigma.shape[0]
        # Row ``A`` (index -1) is "no previous action": zero cost.
        table = np.zeros((A + 1, A))
        table[:A] = self.weight * np.einsum("bam,bam->ba", diff, diff)
        self.table = table  # table[previous, action]

    def stage(self, target, pose_next, motors_next, action, previous, margin_next=None):
        return self.table[previous, action]


def build_terms(cfg: Config) -> tuple[CostTerm, ...]:
    """The five terms of eq. (4) for a config, in :data:`TERM_NAMES` order."""
    w = cfg.weights
    sigma = cfg.actions.sigma
    return (
        PoseError(w.pose, cfg.task.Q),
        ActionMagnitude(w.magnitude, sigma),
        MotorLimitMargin(w.limit, cfg.motors.lower, cfg.motors.upper, cfg.motors.margin),
        GraspMargin(w.stability, cfg.grasp.support, cfg.grasp.floor, cfg.actions.step,
                    cfg.grasp.margin_min, cfg.grasp.margin_scale),
        Switching(w.switching, sigma),
    )


@dataclass(frozen=True)
class SequenceCost:
    """Cost of one sequence, evaluated stage by stage."""

    total: float
    terms: dict[str, float]
    poses: np.ndarray  # (H+1, D): ŝ_0..ŝ_H
    motors: np.ndarray  # (H+1, M)
    feasible: bool


def evaluate_sequence(
    cfg: Config,
    terms: tuple[CostTerm, ...],
    pose: np.ndarray,
    motors: np.ndarray,
    target: np.ndarray,
    sequence: tuple[int, ...],
    previous: int | None,
    margin: np.ndarray | None = None,
) -> SequenceCost:
    """Evaluate one sequence term by term (a plan's breakdown).

    The H stages are evaluated as H rows of one vectorised call per term.
    """
    seq = np.asarray(sequence, dtype=np.int64)
    poses = np.empty((seq.size + 1, pose.shape[0]))
    poses[0] = pose
    mots = np.empty((seq.size + 1, motors.shape[0]))
    mots[0] = motors
    effects = cfg.effects
    sigma = cfg.actions.sigma
    csum = np.zeros(motors.shape[0])
    for h, a in enumerate(sequence):
        poses[h + 1] = poses[h] + effects.delta(mots[h][None, :], np.array([a]))[0]
        csum = csum + sigma[a]
        mots[h + 1] = motors + cfg.actions.step * csum  # m̂_h = m_k + δ Σ_{j<h} σ_{a_j}
    prev = np.empty_like(seq)
    prev[0] = NO_ACTION if previous is None else int(previous)
    prev[1:] = seq[:-1]
    gnext = None
    if margin is not None and cfg.grasp.predictive:
        gnext = margin[None, :] + np.cumsum(cfg.grasp.margin_effect[seq], axis=0)
    per = {t.name: float(t.stage(target, poses[1:], mots[1:], seq, prev, gnext).sum()) for t in terms}
    total = float(sum(per.values()))
    feasible = bool(np.all((mots >= cfg.motors.lower) & (mots <= cfg.motors.upper)))
    return SequenceCost(total, per, poses, mots, feasible)
