"""The project's one exception hierarchy.

Every error a user can cause carries structured fields (``field``, ``value``, ``reason``)
so that the CLI prints one line and exits with code 2, and callers can react programmatically.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "StackError",
    "InvalidInputError",
    "MazeFormatError",
    "NoSolutionError",
    "PlantError",
]


class StackError(Exception):
    """Base class of every error raised on purpose by this project."""

    exit_code: int = 1

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message

    def one_line(self) -> str:
        """The message on a single line, for the CLI."""
        return " ".join(str(self.message).split())


class InvalidInputError(StackError, ValueError):
    """A value supplied by the user (file, argument, array) is wrong.

    Attributes:
        field: dotted path of the offending field, e.g. ``walls[2].thickness``.
        value: the offending value (may be ``None`` when the field is missing).
        reason: what is wrong with it.
    """

    exit_code = 2

    def __init__(self, field: str, reason: str, value: Any = None, *, source: str = "") -> None:
        self.field = field
        self.reason = reason
        self.value = value
        self.source = source
        prefix = f"{source}: " if source else ""
        shown = "" if value is None else f" (got {_short_repr(value)})"
        super().__init__(f"{prefix}{field}: {reason}{shown}")


class MazeFormatError(InvalidInputError):
    """A maze document (``stack-maze/1``) is invalid."""


class NoSolutionError(StackError):
    """A planner or solver finished its budget without a solution (CLI exit code 3)."""

    exit_code = 3


class PlantError(StackError):
    """A plant (simulated or real) cannot do what was asked (e.g. stepping after the episode ended)."""


def _short_repr(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
