"""Reading and validating JSON documents (the ``stack-maze/1`` and ``stack-terrain/1`` files):
one set of field checks whose errors name the field, for every format of the project."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping

from stack.errors import InvalidInputError

__all__ = ["DocumentContext", "canonical_sha256", "json_type", "read_json_file"]


def canonical_sha256(document: Any) -> str:
    """SHA-256 of a document's canonical JSON (sorted keys, no spaces): a content hash that does
    not depend on file formatting."""
    import hashlib

    canonical = json.dumps(document, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()


def json_type(value: Any) -> str:
    """How a decoded JSON value is called in error messages."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, Mapping):
        return "an object"
    return type(value).__name__


class DocumentContext:
    """Field checks for one document; every failure is an ``error_type`` naming the field and
    the document's ``source`` (usually its path)."""

    def __init__(self, error_type: type[InvalidInputError], source: str) -> None:
        self.error_type = error_type
        self.source = source

    def fail(self, field_name: str, reason: str, value: Any = None) -> InvalidInputError:
        return self.error_type(field_name, reason, value, source=self.source)

    def mapping(self, value: Any, name: str) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(name, f"must be an object, not {json_type(value)}", value)
        return value

    def keys(self, obj: Mapping[str, Any], name: str, required: tuple[str, ...], allowed: set[str]) -> None:
        """Unknown keys first (listing the allowed ones), then missing required keys."""
        for key in obj:
            if not isinstance(key, str) or key not in allowed:
                where = f"{name}.{key}" if name else str(key)
                listing = ", ".join(sorted(allowed)) if allowed else "none"
                raise self.fail(where, f"unknown key (allowed: {listing})")
        for key in required:
            if key not in obj:
                raise self.fail(f"{name}.{key}" if name else key, "required key is missing")

    def number(self, value: Any, name: str, **limits: Any) -> float:
        """A finite JSON number (booleans are not numbers); ``gt``, ``ge``, ``lt``, ``le`` bounds."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(name, f"must be a number, not {json_type(value)}", value)
        number = float(value)
        if not math.isfinite(number):
            raise self.fail(name, "must be a finite number", value)
        for key, op, text in (("gt", float.__gt__, ">"), ("ge", float.__ge__, ">="), ("lt", float.__lt__, "<"),
                              ("le", float.__le__, "<=")):
            if key in limits and not op(number, float(limits[key])):
                raise self.fail(name, f"must be {text} {limits[key]:g}", value)
        return number

    def pair(self, value: Any, name: str, what: str = "a list of two numbers", **limits: Any) -> tuple[float, float]:
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            raise self.fail(name, f"must be {what}", value)
        return (self.number(value[0], f"{name}[0]", **limits), self.number(value[1], f"{name}[1]", **limits))


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a valid JSON number")


def read_json_file(path: str | Path, error_type: type[InvalidInputError], what: str) -> tuple[Any, str]:
    """``(decoded document, source)`` of a JSON file; NaN / Infinity literals are rejected.

    Raises:
        error_type: (field ``file``) missing, a directory, unreadable, not UTF-8, invalid JSON.
    """
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error_type("file", "no such file", source=source) from None
    except IsADirectoryError:
        raise error_type("file", f"is a directory, not {what}", source=source) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error_type("file", f"cannot be read as UTF-8 text ({exc.__class__.__name__})", source=source) from None
    try:
        document = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise error_type("file", f"invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}", source=source) from None
    except (ValueError, RecursionError) as exc:
        raise error_type("file", f"invalid JSON: {exc}", source=source) from None
    return document, source
