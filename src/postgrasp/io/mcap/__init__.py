"""Episode logs as MCAP files with JSON-schema channels (Foxglove, ``mcap`` CLI, ROS 2 bag tools).

Pip extra ``mcap`` (imported by the writer and the reader only).

- :mod:`.schema`: the channels and their JSON schemas (:data:`TOPICS`);
- :mod:`.writer`: :class:`EpisodeLogger`, which writes :class:`~postgrasp.loop.Step` records, flushed per step;
- :mod:`.reader`: :func:`read_log` (also a log cut short), :func:`log_steps`, :func:`log_episode`;
- :mod:`.export`: :func:`summary_text`, :func:`export_csv`.
"""

from __future__ import annotations

from ...errors import LogError
from .export import export_csv, summary_text
from .reader import RunLog, log_episode, log_steps, read_log
from .schema import TOPICS
from .writer import EpisodeLogger

__all__ = ["EpisodeLogger", "RunLog", "read_log", "log_steps", "log_episode", "summary_text", "export_csv", "TOPICS",
           "LogError"]
