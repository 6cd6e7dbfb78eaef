"""The exception family of postgrasp.

Every error the library raises on purpose derives from :class:`PostgraspError`.
The CLI turns each into one line on stderr and exit code 2.

:class:`ConfigError` is a bad value in a config (a file, a preset, a problem
noun); :class:`InputError` a bad argument of a library call.  Both name the
field (a config field's dotted name, or the call's parameter name) and the
value.  Library errors never name a command-line flag: the CLI maps parameter
names to its flags (``postgrasp.cli.FLAGS``).
"""

from __future__ import annotations

__all__ = [
    "extra_message",
    "PostgraspError",
    "ConfigError",
    "InputError",
    "InfeasibleError",
    "SearchError",
    "DeadlineError",
    "PlantError",
    "LogError",
]


class PostgraspError(Exception):
    """Base class of every error postgrasp raises on purpose."""


class ConfigError(PostgraspError, ValueError):
    """A configuration value is invalid.

    Parameters
    ----------
    field : str
        Dotted name of the offending field, e.g. ``"weights.pose"``.
    value : object
        The offending value, as given.
    reason : str
        What is wrong with it.
    """

    def __init__(self, field: str, value: object, reason: str):
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f"{field} = {_short(value)}: {reason}")


class InputError(ConfigError):
    """An argument of a library call is invalid (a bad call, not a bad config file).

    Same parameters as :class:`ConfigError`, with ``field`` the parameter's
    name (e.g. ``"workers"``).  It derives from :class:`ConfigError` so that
    code catching ``ConfigError`` for bad call arguments keeps working.
    """


class InfeasibleError(PostgraspError):
    """No action sequence keeps the motor references inside their range."""


class SearchError(PostgraspError, ValueError):
    """A search method was asked for a problem on which it is not exact."""


class DeadlineError(SearchError):
    """The decision deadline passed before the search found any feasible sequence."""


class PlantError(PostgraspError):
    """A plant could not carry out a request (lost grasp, bad action, ...)."""


class LogError(PostgraspError):
    """A log file cannot be read (not a postgrasp log, or no observation in it)."""


def extra_message(extra: str) -> str:
    """The one line for a missing pip extra (every command and library module says it the same way)."""
    return f"needs the {extra} extra: pip install 'postgrasp[{extra}]'"


def _short(value: object, limit: int = 80) -> str:
    text = repr(value)
    if len(text) > limit:
        text = text[: limit - 3] + "..."
    return text
