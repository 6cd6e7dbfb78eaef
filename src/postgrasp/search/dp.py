"""Dynamic programming over merged states: prefixes with equal net action counts and last action."""

from __future__ import annotations

import numpy as np

from ..errors import SearchError
from .base import Model, SearchMethod
from .frontier import level_search


def action_codes(model: Model) -> tuple[np.ndarray, int]:
    """Integer codes whose sums identify the state reached by a prefix.

    Actions are grouped into classes with identical (σ, μ) rows; an action
    whose (σ, μ) is the exact negative of a class joins it with sign −1 (an
    exact opposite), and the zero action has code 0.  A prefix's net count
    vector n (one integer per class, ``|n_p| ≤ H``) determines its predicted state
    exactly under a constant table: ŝ = s + Σ_p n_p μ_p, m̂ = m + δ Σ_p n_p σ_p.
    The code of n is Σ_p n_p (2H+1)^p, which is unique.

    Returns
    -------
    codes : ndarray of int64, shape (A,)
    classes : int
        The number of classes P (the dimension of the count lattice).
    """
    parts = [model.sigma, model.mu] + ([] if model.nu is None else [model.nu])
    rows = np.concatenate(parts, axis=1)  # a prefix's state: Σσ, Σμ (and Σν with a margin model)
    reps: list[np.ndarray] = []
    signs = []
    for a, row in enumerate(rows):
        if not np.any(row):
            signs.append((None, 0))
            continue
        for p, rep in enumerate(reps):
            if np.array_equal(row, rep):
                signs.append((p, 1))
                break
            if np.array_equal(row, -rep):
                signs.append((p, -1))
                break
        else:
            reps.append(row)
            signs.append((len(reps) - 1, 1))
    P = len(reps)
    base = 2 * model.horizon + 1
    if P and (P * np.log2(base) + np.log2(model.n_actions + 1)) > 62:
        raise SearchError(
            f"dp: {P} action classes at H = {model.horizon} overflow the 64-bit state key; "
            'use search = "branch_and_bound"'
        )
    codes = np.zeros(model.n_actions, dtype=np.int64)
    for a, (p, sign) in enumerate(signs):
        if p is not None:
            codes[a] = sign * base**p
    return codes, P


class DynamicProgramming(SearchMethod):
    """Exact search that merges prefixes reaching the same state.

    Under a constant effect table the state after a prefix (predicted pose
    and motors) depends only on its net action counts, and its future cost only
    on that state and the last action (through the switching term).  Of the
    prefixes reaching the same (counts, last action), only the cheapest can be
    part of an optimal sequence; ties keep the lexicographically smallest.  With
    exact opposites (as in the paper's Table 1) the number of states at depth h
    grows polynomially (the integer points of an L1 ball of radius h), not as
    A^h.  States are also pruned with the bounds of branch-and-bound.

    Raises
    ------
    postgrasp.errors.SearchError
        When the effect model is not a constant table (merging would not be exact).
    """

    name = "dp"

    def __init__(self, model: Model):
        super().__init__(model)
        if not model.constant_table:
            raise SearchError(
                "dp needs a constant effect table (a state-dependent effect model makes merging inexact); "
                'use search = "branch_and_bound" or "exhaustive"'
            )
        self.codes, self.classes = action_codes(model)

    def solve(self, pose, motors, target, previous, margin=None, *, deadline=None, warm=None):
        return level_search(self.model, pose, motors, target, previous, margin, codes=self.codes, deadline=deadline, warm=warm)
