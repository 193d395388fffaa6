"""Errors of the behaviour store (``stack.store``).

All are :class:`stack.errors.InvalidInputError` subclasses, so the CLI prints one line and exits
with code 2. ``field`` names what is wrong (``arrays.states``, ``layout_hash``, ``library``, ...),
``source`` is the library path when known.
"""

from __future__ import annotations

from stack.errors import InvalidInputError

__all__ = ["StoreError", "StoreFormatError", "StoreBindingError", "StoreBusyError"]


class StoreError(InvalidInputError):
    """A behaviour-store operation was refused; nothing was written."""


class StoreFormatError(StoreError):
    """The file is not a behaviour store of this schema version, or it is damaged."""


class StoreBindingError(StoreError):
    """The library was built for another domain, layout or goal than the one asked for."""


class StoreBusyError(StoreError):
    """Another process held the library's lock for longer than the busy timeout."""
