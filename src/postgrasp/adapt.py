"""Online learning of the action-effect table from the steps observed in closed loop.

:class:`OnlineEffectTable` keeps, per action, a sliding window of observed pose
changes; the closed loop (``run_episode(..., online=...)``) feeds it and
rebuilds its planner whenever the table changes.  Offline identification from
probes is :mod:`postgrasp.calibration`.
"""

from __future__ import annotations

import numpy as np

from .errors import ConfigError

__all__ = ["OnlineEffectTable"]


class OnlineEffectTable:
    """An effect table updated from the steps observed in closed loop.

    Each action keeps the last ``window`` observed pose changes; its row is
    their median once at least ``min_samples`` are in, and the prior row
    before that.  Use ``table()`` to rebuild a planner's config.

    Parameters
    ----------
    prior : array_like, shape (A, D)
        The starting table (e.g. a calibrated one).
    window : int
    min_samples : int
    """

    def __init__(self, prior, window: int = 9, min_samples: int = 3):
        self.prior = np.array(prior, dtype=float)
        if self.prior.ndim != 2:
            raise ConfigError("prior", self.prior.tolist(), "must be an (A, D) table")
        if window < 1:
            raise ConfigError("window", window, "must be >= 1")
        if not 1 <= min_samples <= window:
            raise ConfigError("min_samples", min_samples, f"must be in 1..{window}")
        self.window, self.min_samples = int(window), int(min_samples)
        self._buf: list[list[np.ndarray]] = [[] for _ in range(self.prior.shape[0])]

    def update(self, action: int, change) -> None:
        """Record one observed pose change of ``action``."""
        buf = self._buf[int(action)]
        buf.append(np.asarray(change, dtype=float).reshape(self.prior.shape[1]))
        if len(buf) > self.window:
            buf.pop(0)

    @property
    def mu(self) -> np.ndarray:
        """The current table, shape (A, D)."""
        out = self.prior.copy()
        for a, buf in enumerate(self._buf):
            if len(buf) >= self.min_samples:
                out[a] = np.median(np.array(buf), axis=0)
        return out

    def counts(self) -> np.ndarray:
        """Samples held per action."""
        return np.array([len(b) for b in self._buf])
