"""The errors cfest raises: one root, one subclass per kind of problem.

The command line catches `CfestError` only, prints its message as a single
``error: ...`` line and exits with the error's `exit_code`: 2 for usage and
configuration mistakes, 1 for problems in the data.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Sequence


class CfestError(Exception):
    """Root of every error cfest reports to a user."""

    exit_code: int = 1


class UsageError(CfestError):
    """A command was called with arguments that cannot work together."""

    exit_code = 2


class ConfigError(CfestError):
    """A robot config is malformed: unknown key, wrong type, missing value."""

    exit_code = 2


class LogFormatError(CfestError):
    """A log file cannot be read: truncated, empty, corrupt or of unknown format."""


class TopicNotFound(CfestError):
    """A topic the config maps is absent from the log."""


class ModelMismatch(CfestError):
    """The log, the config and the URDF disagree (joints, frames, base)."""


class DataError(CfestError):
    """The data cannot be used as it is: NaN, stamps out of order, too short."""


class OutputError(CfestError):
    """An output path cannot be written."""

    exit_code = 2


# Topics share long parts: '/contact/left_foot' is 0.51 alike '/ground_truth/force/left_foot',
# which is no typo of it; '/imu/dta' is 0.94 alike '/imu/data'.
TOPIC_CUTOFF = 0.8


def close_match(word: str, choices: Iterable[str], cutoff: float = 0.5) -> str | None:
    """The choice most like `word`, if one is at least `cutoff` alike (difflib's ratio)."""
    match = difflib.get_close_matches(word, list(choices), n=1, cutoff=cutoff)
    return match[0] if match else None


def closest(word: str, choices: Iterable[str], cutoff: float = 0.5) -> str:
    """A ``"; did you mean 'x'?"`` suffix naming the closest choice, or ``""``."""
    match = close_match(word, choices, cutoff)
    return f"; did you mean '{match}'?" if match else ""


def closest_each(words: Sequence[str], choices: Iterable[str], cutoff: float = 0.5) -> str:
    """`closest` for several words: ``"; did you mean 'b' for 'a'?"``, or ``""``."""
    if len(words) == 1:
        return closest(words[0], choices, cutoff)
    choices = list(choices)
    pairs = [(word, close_match(word, choices, cutoff)) for word in words]
    found = [f"'{match}' for '{word}'" for word, match in pairs if match]
    return f"; did you mean {', '.join(found)}?" if found else ""


def check_choice(name: str, value: object, choices: Iterable[str]) -> None:
    """Refuse a `value` of option `name` that is none of `choices`, naming the closest.

    Raises:
        UsageError: `value` is not one of `choices`.
    """
    choices = tuple(choices)
    if value not in choices:
        hint = closest(value, choices) if isinstance(value, str) else ""
        raise UsageError(f"{name} must be one of {', '.join(choices)}, found {value!r}{hint}")
