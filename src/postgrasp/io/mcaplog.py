"""Deprecated: use :mod:`postgrasp.io.mcap` (the log's schema, writer, reader and export).

This module re-exports the old names and will be removed.
"""

from __future__ import annotations

import warnings

from ..errors import LogError
from .mcap import TOPICS, EpisodeLogger, RunLog, export_csv, log_episode, read_log, summary_text

__all__ = ["EpisodeLogger", "RunLog", "read_log", "log_episode", "summary_text", "export_csv", "TOPICS", "LogError"]

warnings.warn("postgrasp.io.mcaplog is deprecated; import from postgrasp.io.mcap", DeprecationWarning, stacklevel=2)
