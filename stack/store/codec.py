"""Encoding of arrays and JSON values in the behaviour store (see ``docs/store.md``).

Arrays are stored as raw C-order little-endian bytes, one row per array, with the dtype and the
shape in their own columns and a CRC-32 of the bytes: readable from any SQLite client without
numpy's ``.npy`` header parser and never via pickle. Three dtypes exist:

=========  ============  ====================================================
``<f8``    float64       all floating input (float16/32/64); must be finite
``<i8``    int64         all integer input that fits in int64
``|b1``    bool          booleans (bytes 0 or 1 only)
=========  ============  ====================================================

JSON values (goal, per-behaviour metadata) are stored canonically: sorted keys, no spaces,
finite numbers only, string keys only, so that two equal values have equal text.
"""

from __future__ import annotations

import json
import math
import re
import zlib
from typing import Any, Mapping

import numpy as np

from stack.store.errors import StoreError, StoreFormatError

__all__ = [
    "ARRAY_DTYPES",
    "MAX_NDIM",
    "ARRAY_NAME_PATTERN",
    "normalize_array",
    "encode_array",
    "decode_array",
    "canonical_json",
    "encode_vectors",
    "decode_vectors",
]

ARRAY_DTYPES: dict[str, np.dtype] = {
    "<f8": np.dtype("<f8"),
    "<i8": np.dtype("<i8"),
    "|b1": np.dtype("|b1"),
}
MAX_NDIM = 8
ARRAY_NAME_PATTERN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,63}$")
_I8 = np.iinfo(np.int64)


def normalize_array(value: Any, field: str, *, source: str = "") -> np.ndarray:
    """Validate ``value`` and return it as a C-contiguous little-endian array of a stored dtype.

    Raises :class:`StoreError` naming ``field`` (and the first offending index for NaN/inf).
    """
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError) as exc:  # ragged nested lists, ...
        raise StoreError(field, f"is not an array ({' '.join(str(exc).split())})", source=source) from None
    kind = arr.dtype.kind
    if kind == "f":
        if arr.dtype.itemsize > 8:
            raise StoreError(field, f"dtype {arr.dtype} would lose precision as float64", source=source)
        arr = arr.astype("<f8", copy=False)
        if arr.size and not np.isfinite(arr).all():
            bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
            raise StoreError(
                f"{field}{list(bad) if bad else ''}", "must be finite", arr[bad].item(), source=source
            )
    elif kind in "iu":
        if arr.size and (int(arr.min()) < _I8.min or int(arr.max()) > _I8.max):
            raise StoreError(field, "integers must fit in int64", source=source)
        arr = arr.astype("<i8", copy=False)
    elif kind == "b":
        arr = arr.astype("|b1", copy=False)
    else:
        raise StoreError(field, f"dtype {arr.dtype} is not stored (use float, int or bool arrays)", source=source)
    if arr.ndim > MAX_NDIM:
        raise StoreError(field, f"has {arr.ndim} dimensions (at most {MAX_NDIM})", source=source)
    return arr if arr.flags.c_contiguous else arr.copy(order="C")  # (ascontiguousarray makes 0-d 1-d)


def encode_array(arr: np.ndarray) -> tuple[str, str, bytes, int]:
    """``(dtype, shape_json, data, crc32)`` of an array returned by :func:`normalize_array`."""
    data = arr.tobytes(order="C")
    return arr.dtype.str, json.dumps(list(arr.shape)), data, zlib.crc32(data)


def decode_array(dtype: Any, shape_json: Any, data: Any, crc: Any, field: str, *, source: str = "") -> np.ndarray:
    """Decode and validate one stored array; the result is read-only.

    Checks the dtype tag, the shape, the byte count, the CRC-32 and (floats) finiteness; any
    mismatch raises :class:`StoreFormatError` naming ``field``.
    """

    def bad(reason: str) -> StoreFormatError:
        return StoreFormatError(field, f"stored array is damaged: {reason}", source=source)

    if dtype not in ARRAY_DTYPES:
        raise bad(f"unknown dtype tag {dtype!r}")
    try:
        shape = json.loads(shape_json)
    except (TypeError, ValueError):
        raise bad(f"shape {shape_json!r} is not JSON") from None
    if (
        not isinstance(shape, list)
        or len(shape) > MAX_NDIM
        or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape)
    ):
        raise bad(f"shape {shape_json!r} is not a list of non-negative integers")
    if not isinstance(data, bytes):
        raise bad(f"data is {type(data).__name__}, not a blob")
    dt = ARRAY_DTYPES[dtype]
    expected = math.prod(shape) * dt.itemsize
    if len(data) != expected:
        raise bad(f"{len(data)} bytes for shape {tuple(shape)} of {dtype} (expected {expected})")
    if not isinstance(crc, int) or zlib.crc32(data) != crc:
        raise bad("CRC-32 mismatch")
    arr = np.frombuffer(data, dtype=dt).reshape(tuple(shape))
    if dt.kind == "f" and arr.size and not np.isfinite(arr).all():
        raise bad("non-finite values")
    if dt.kind == "b" and arr.size and not np.isin(np.frombuffer(data, dtype=np.uint8), (0, 1)).all():
        raise bad("bool bytes other than 0 and 1")
    return arr  # np.frombuffer over bytes: read-only


def encode_vectors(arr: np.ndarray) -> list[bytes]:
    """Rows of a validated 2-D float64 array as raw little-endian blobs (triplets)."""
    return [row.tobytes() for row in np.ascontiguousarray(arr, dtype="<f8")]


def decode_vectors(blobs: list[Any], dim: int, field: str, *, source: str = "") -> np.ndarray:
    """Stack raw float64 blobs of ``dim`` values each into an ``(N, dim)`` read-only array."""
    width = 8 * dim
    for i, blob in enumerate(blobs):
        if not isinstance(blob, bytes) or len(blob) != width:
            size = len(blob) if isinstance(blob, bytes) else type(blob).__name__
            raise StoreFormatError(
                f"{field}[{i}]", f"stored vector is damaged: {size} bytes, expected {width}", source=source
            )
    arr = np.frombuffer(b"".join(blobs), dtype="<f8").reshape(len(blobs), dim)
    if arr.size and not np.isfinite(arr).all():
        row = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise StoreFormatError(f"{field}[{row}]", "stored vector is damaged: non-finite values", source=source)
    return arr


def canonical_json(value: Any, field: str, *, source: str = "", require_object: bool = True) -> str:
    """Canonical JSON text of ``value`` (sorted keys, compact, finite numbers, string keys).

    numpy scalars and arrays are converted to plain numbers and lists; tuples become lists.
    """
    plain = _plain(value, field, source)
    if require_object and not isinstance(plain, dict):
        raise StoreError(field, f"must be a JSON object (a mapping), not {type(value).__name__}", source=source)
    return json.dumps(plain, sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=False)


def _plain(value: Any, field: str, source: str) -> Any:
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)) and not isinstance(value, np.bool_):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, (float, np.floating)):
        number = float(value)
        if not math.isfinite(number):
            raise StoreError(field, "JSON numbers must be finite", value, source=source)
        return number
    if isinstance(value, np.ndarray):
        return [_plain(v, f"{field}[{i}]", source) for i, v in enumerate(value.tolist())]
    if isinstance(value, Mapping):
        out: dict[str, Any] = {}
        for key, item in value.items():
            if not isinstance(key, str):
                reason = f"JSON object keys must be strings, not {type(key).__name__}"
                raise StoreError(field, reason, key, source=source)
            out[key] = _plain(item, f"{field}.{key}", source)
        return out
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{field}[{i}]", source) for i, v in enumerate(value)]
    raise StoreError(field, f"{type(value).__name__} is not JSON-serialisable", source=source)
