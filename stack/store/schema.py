"""The behaviour store's SQLite schema, version and file-header checks (see ``docs/store.md``).

The file header of an SQLite database carries two 32-bit integers that this store uses as its
identity: ``application_id`` (offset 68) is :data:`APPLICATION_ID` and ``user_version``
(offset 60) is :data:`SCHEMA_VERSION`. Both are read straight from the first 100 bytes before
SQLite ever opens the file, so a foreign file is refused without being touched.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

from stack.store.errors import StoreFormatError

__all__ = [
    "FORMAT_NAME",
    "SCHEMA_VERSION",
    "APPLICATION_ID",
    "ARRAY_ENCODING",
    "SCHEMA_SQL",
    "REQUIRED_TABLES",
    "META_KEYS",
    "Header",
    "read_header",
]

FORMAT_NAME = "stack-behavior-store"
SCHEMA_VERSION = 1
APPLICATION_ID = 0x5354424C  # "STBL": STack Behaviour Library
ARRAY_ENCODING = "raw-le/1: C-order little-endian bytes; dtype <f8|<i8|b1, shape JSON and CRC-32 in columns"
FORMAT_NOTES = (
    "Behaviour library of the stack (Stolle 2008). Arrays in behavior_arrays: raw C-order "
    "little-endian bytes with dtype, JSON shape and zlib CRC-32 columns. Triplet vectors: raw "
    "little-endian float64. JSON is canonical (sorted keys). See docs/store.md."
)

SCHEMA_SQL = f"""
PRAGMA application_id = {APPLICATION_ID};
PRAGMA user_version = {SCHEMA_VERSION};
CREATE TABLE meta (
    key   TEXT PRIMARY KEY NOT NULL,
    value TEXT NOT NULL
) WITHOUT ROWID;
CREATE TABLE behaviors (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    kind        TEXT    NOT NULL,
    planner     TEXT    NOT NULL,
    origin      TEXT    NOT NULL,
    created_at  TEXT    NOT NULL,
    n_states    INTEGER NOT NULL CHECK (n_states >= 0),
    n_segments  INTEGER NOT NULL CHECK (n_segments >= 0),
    meta        TEXT    NOT NULL DEFAULT '{{}}'
);
CREATE INDEX behaviors_by_kind ON behaviors (kind, id);
CREATE TABLE behavior_arrays (
    behavior_id INTEGER NOT NULL REFERENCES behaviors (id) ON DELETE CASCADE,
    name        TEXT    NOT NULL,
    dtype       TEXT    NOT NULL CHECK (dtype IN ('<f8', '<i8', '|b1')),
    shape       TEXT    NOT NULL,
    data        BLOB    NOT NULL,
    crc32       INTEGER NOT NULL,
    PRIMARY KEY (behavior_id, name)
);
CREATE TABLE discounts (
    behavior_id INTEGER NOT NULL REFERENCES behaviors (id) ON DELETE CASCADE,
    segment     INTEGER NOT NULL CHECK (segment >= 0),
    discount    REAL    NOT NULL,
    n_updates   INTEGER NOT NULL DEFAULT 1,
    updated_at  TEXT    NOT NULL,
    PRIMARY KEY (behavior_id, segment)
) WITHOUT ROWID;
CREATE TABLE triplets (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    created_at  TEXT NOT NULL,
    run         TEXT,
    state       BLOB NOT NULL,
    action      BLOB NOT NULL,
    delta       BLOB NOT NULL,
    prev_action BLOB
);
"""

REQUIRED_TABLES = ("meta", "behaviors", "behavior_arrays", "discounts", "triplets")
META_KEYS = (
    "format",
    "schema_version",
    "domain",
    "layout_name",
    "layout_hash",
    "goal",
    "created_at",
    "array_encoding",
    "notes",
)

_MAGIC = b"SQLite format 3\x00"


@dataclass(frozen=True)
class Header:
    """The fields of the 100-byte SQLite header that the store checks."""

    size_bytes: int
    page_size: int
    n_pages: int | None  # None when the in-header size is not valid (old writers)
    user_version: int
    application_id: int


def read_header(path: Path, *, source: str) -> Header:
    """Read and check the SQLite header of ``path`` without opening it with SQLite.

    Refuses (:class:`StoreFormatError`, field ``library``): a missing path, a directory, an empty
    or short file, a file that is not SQLite, an SQLite database of another application, a
    store of another schema version.
    """

    def refuse(reason: str) -> StoreFormatError:
        return StoreFormatError("library", reason, source=source)

    if not path.exists():
        raise refuse("no such file")
    if not path.is_file():
        raise refuse("not a regular file")
    try:
        with open(path, "rb") as handle:
            head = handle.read(100)
            size = os.fstat(handle.fileno()).st_size
    except OSError as exc:
        raise refuse(f"cannot read it ({exc.strerror or exc})") from None
    if size == 0:
        raise refuse("not a behaviour store: the file is empty")
    if not head.startswith(_MAGIC):
        raise refuse("not a behaviour store: not an SQLite database")
    if len(head) < 100:
        raise refuse(f"not a behaviour store: truncated SQLite header ({size} bytes)")
    (page_size_raw,) = struct.unpack(">H", head[16:18])
    page_size = 65536 if page_size_raw == 1 else page_size_raw
    change_counter, n_pages_raw = struct.unpack(">II", head[24:32])
    (user_version,) = struct.unpack(">i", head[60:64])
    (application_id,) = struct.unpack(">i", head[68:72])
    (valid_for,) = struct.unpack(">I", head[92:96])
    if page_size < 512 or page_size & (page_size - 1):
        raise refuse(f"damaged SQLite header (page size {page_size_raw})")
    if application_id & 0xFFFFFFFF != APPLICATION_ID:
        raise refuse(
            "not a behaviour store: an SQLite database of another application"
            f" (application_id {application_id & 0xFFFFFFFF:#010x}, expected {APPLICATION_ID:#010x})"
        )
    if user_version != SCHEMA_VERSION:
        raise refuse(
            f"behaviour store of schema version {user_version}; this code reads version {SCHEMA_VERSION}"
            " only (no automatic migration, see docs/store.md)"
        )
    n_pages = n_pages_raw if (n_pages_raw and change_counter == valid_for) else None
    return Header(size, page_size, n_pages, user_version, application_id & 0xFFFFFFFF)
