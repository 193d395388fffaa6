"""The store of stored behaviours: one SQLite file = one trajectory library (thesis ch. 3, 4).

A library is bound at creation to a domain (``"maze"``, ``"dog"``), a layout (maze or terrain
name and content hash) and a goal. It holds

* **behaviours** — planned maze trajectories (§3.3.1) or quadruped steps (§3.4.2, §4.3), each
  with its arrays (``name -> array``), planner name, origin and small JSON metadata;
* **discounts** — per-segment penalties learned from experience (§3.3.1 "discount parameter to
  each trajectory segment", §3.4.2 step penalties), accumulated by cheap upserts;
* **triplets** — observed (state, action, state change) samples for the model update of §3.3.2.

Crash safety: rollback journal (``journal_mode=DELETE``) with ``synchronous=FULL``; every
``add_*`` call is one ``BEGIN IMMEDIATE ... COMMIT`` transaction, so a process killed at any
moment leaves a file holding exactly the transactions committed before (an interrupted one is
rolled back from the journal by the next writable open). Concurrent writers wait for each other
(busy timeout). See ``docs/store.md``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import secrets
import sqlite3
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Iterator, Mapping, Sequence

import numpy as np

from stack.store.codec import (
    ARRAY_NAME_PATTERN,
    canonical_json,
    decode_array,
    decode_vectors,
    encode_array,
    encode_vectors,
    normalize_array,
)
from stack.store.domains import DomainSpec, domain_spec
from stack.store.errors import StoreBindingError, StoreBusyError, StoreError, StoreFormatError
from stack.store.schema import (
    ARRAY_ENCODING,
    FORMAT_NAME,
    FORMAT_NOTES,
    META_KEYS,
    REQUIRED_TABLES,
    SCHEMA_SQL,
    SCHEMA_VERSION,
    read_header,
)

if TYPE_CHECKING:  # only for the annotation of maze_binding; the store imports no domain code
    from stack.maze.layout import Maze

__all__ = [
    "DEFAULT_BUSY_TIMEOUT_S",
    "StoreBinding",
    "StoredBehavior",
    "Triplets",
    "BehaviorStore",
    "library_info",
    "format_info",
    "maze_binding",
]

DEFAULT_BUSY_TIMEOUT_S = 30.0  # [s] how long a writer waits for another process's lock
_MIN_SQLITE = (3, 24, 0)  # UPSERT (INSERT ... ON CONFLICT DO UPDATE)
_CHUNK = 64  # behaviours read per read transaction by behaviors()
_ORIGIN = re.compile(r"^[a-z][a-z0-9_]{0,63}$")
_RUN = re.compile(r"^[^\x00-\x1f\x7f]{1,200}$")
_LAYOUT_WORD = {"maze": "maze", "dog": "terrain"}


# --------------------------------------------------------------------------- value types


@dataclass(frozen=True)
class StoreBinding:
    """What a library was built for: domain, layout (name + content hash) and goal (JSON)."""

    domain: str
    layout_name: str
    layout_hash: str
    goal_json: str  # canonical JSON text

    @property
    def goal(self) -> dict[str, Any]:
        return json.loads(self.goal_json)

    def describe_layout(self) -> str:
        word = _LAYOUT_WORD.get(self.domain, "layout")
        return f"{word} '{self.layout_name}' (hash {_short_hash(self.layout_hash)})"


@dataclass(frozen=True)
class StoredBehavior:
    """One stored trajectory (maze) or step (dog). Arrays are read-only and bit-exact."""

    id: int
    kind: str
    planner: str
    origin: str
    created_at: str  # ISO 8601 UTC
    arrays: Mapping[str, np.ndarray]
    meta: Mapping[str, Any]
    n_states: int
    n_segments: int


@dataclass(frozen=True)
class Triplets:
    """Observed model-update samples (§3.3.2), in insertion order.

    ``prev_actions`` rows are NaN where a sample was stored without a previous action.
    """

    ids: np.ndarray  # (N,) int64
    states: np.ndarray  # (N, state_dim)
    actions: np.ndarray  # (N, action_dim)
    deltas: np.ndarray  # (N, state_dim): state change over one control period
    prev_actions: np.ndarray  # (N, action_dim)
    runs: tuple[str | None, ...] = field(default=())
    created_at: tuple[str, ...] = field(default=())

    def __len__(self) -> int:
        return int(self.ids.shape[0])


# --------------------------------------------------------------------------- the store


class BehaviorStore:
    """A library of stored behaviours in one SQLite file. Build with :meth:`create` or :meth:`open`."""

    def __init__(
        self, conn: sqlite3.Connection, path: Path, binding: StoreBinding, meta: Mapping[str, str], *, readonly: bool
    ) -> None:
        self._conn: sqlite3.Connection | None = conn
        self._path = path
        self._src = str(path)
        self._binding = binding
        self._meta = dict(meta)
        self._spec = domain_spec(binding.domain, source=self._src)
        self._readonly = readonly

    # ------------------------------------------------------------------ creation / opening

    @classmethod
    def create(
        cls,
        path: str | os.PathLike[str],
        *,
        domain: str,
        layout_name: str,
        layout_hash: str,
        goal: Mapping[str, Any],
        overwrite: bool = False,
        notes: str = "",
        busy_timeout_s: float = DEFAULT_BUSY_TIMEOUT_S,
    ) -> "BehaviorStore":
        """Create an empty library bound to ``domain``, layout and ``goal``, and open it for writing.

        The file is built under a temporary name and moved into place atomically, so a crash
        during creation never leaves a half-made library at ``path``. Without ``overwrite`` an
        existing ``path`` is refused.
        """
        _check_sqlite_version()
        path = Path(path)
        src = str(path)
        binding = _make_binding(domain, layout_name, layout_hash, goal, source=src)
        if not isinstance(notes, str):
            raise StoreError("notes", "must be a string", notes, source=src)
        _check_timeout(busy_timeout_s, src)
        if path.exists() and not path.is_file():
            raise StoreError("library", "exists and is not a regular file", source=src)
        if path.exists() and not overwrite:
            raise StoreError("library", "already exists (pass overwrite=True to replace it)", source=src)
        for suffix in ("-journal", "-wal"):
            side = Path(src + suffix)
            if side.exists():
                raise StoreError(
                    "library",
                    f"{side.name} exists next to it (an interrupted writer?); open the old library once to "
                    "recover it, or remove that file, before creating a new one",
                    source=src,
                )
        if not path.parent.is_dir():
            raise StoreError("library", "its directory does not exist", source=src)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.creating")
        try:
            conn = sqlite3.connect(tmp, isolation_level=None)
            try:
                conn.execute("PRAGMA journal_mode=DELETE")
                conn.execute("PRAGMA synchronous=FULL")
                conn.executescript(SCHEMA_SQL)
                meta = {
                    "format": FORMAT_NAME,
                    "schema_version": str(SCHEMA_VERSION),
                    "domain": binding.domain,
                    "layout_name": binding.layout_name,
                    "layout_hash": binding.layout_hash,
                    "goal": binding.goal_json,
                    "created_at": _utc_now(),
                    "array_encoding": ARRAY_ENCODING,
                    "notes": notes or FORMAT_NOTES,
                }
                conn.execute("BEGIN IMMEDIATE")
                conn.executemany("INSERT INTO meta (key, value) VALUES (?, ?)", sorted(meta.items()))
                conn.execute("COMMIT")
            finally:
                conn.close()
            if overwrite:
                os.replace(tmp, path)
            else:
                _link_no_clobber(tmp, path, src)
            _fsync_dir(path.parent)
        except OSError as exc:
            raise StoreError("library", f"cannot create it ({exc.strerror or exc})", source=src) from None
        except sqlite3.Error as exc:
            raise StoreError("library", f"cannot create it (SQLite: {exc})", source=src) from None
        finally:
            for leftover in (tmp, Path(str(tmp) + "-journal")):
                with contextlib.suppress(FileNotFoundError):
                    leftover.unlink()
        return cls.open(
            path,
            domain=binding.domain,
            layout_name=binding.layout_name,
            layout_hash=binding.layout_hash,
            goal=binding.goal,
            busy_timeout_s=busy_timeout_s,
        )

    @classmethod
    def open(
        cls,
        path: str | os.PathLike[str],
        *,
        domain: str | None = None,
        layout_name: str | None = None,
        layout_hash: str | None = None,
        goal: Mapping[str, Any] | None = None,
        readonly: bool = False,
        verify: bool = True,
        busy_timeout_s: float = DEFAULT_BUSY_TIMEOUT_S,
    ) -> "BehaviorStore":
        """Open an existing library, refusing it if it was built for another domain/layout/goal.

        The file is checked before anything can write to it: its SQLite header (store tag and
        schema version) is read as plain bytes, then SQLite opens it read-only for the tables,
        the ``meta`` rows, the binding and (``verify``) ``PRAGMA quick_check``. Only then, unless
        ``readonly``, is it reopened for writing. A refused file is never modified. The one
        exception is crash recovery: a library left with a hot journal by a killed writer is
        rolled back to its last commit (as any SQLite writer would) before it is checked.
        """
        _check_sqlite_version()
        path = Path(path)
        src = str(path)
        _check_timeout(busy_timeout_s, src)
        header = read_header(path, source=src)
        journal = Path(src + "-journal")
        if header.n_pages is not None and not journal.exists():
            expected = header.n_pages * header.page_size
            if header.size_bytes < expected:
                raise StoreFormatError(
                    "library",
                    f"damaged: truncated ({header.size_bytes} bytes, its header says {expected})",
                    source=src,
                )
        wanted = (domain, layout_name, layout_hash, goal)
        conn = _connect_readonly(path, busy_timeout_s)
        try:
            try:
                binding, meta = _check_store(conn, src, verify=verify)
            except _HotJournal:
                conn.close()
                _recover_hot_journal(path, busy_timeout_s, src)
                conn = _connect_readonly(path, busy_timeout_s)
                try:
                    binding, meta = _check_store(conn, src, verify=verify)
                except _HotJournal:
                    raise StoreFormatError(
                        "library", "an interrupted transaction could not be rolled back", source=src
                    ) from None
            _check_binding(binding, *wanted, source=src)
            if readonly:
                with _db_errors(src):
                    conn.execute("PRAGMA query_only=ON")
                return cls(conn, path, binding, meta, readonly=True)
        except BaseException:
            conn.close()
            raise
        conn.close()
        conn = _connect_writable(path, busy_timeout_s, src)
        try:
            again, meta = _check_store(conn, src, verify=False)
            if again != binding:
                raise StoreFormatError("library", "the file changed while it was being opened", source=src)
        except BaseException:
            conn.close()
            raise
        return cls(conn, path, binding, meta, readonly=False)

    @classmethod
    def open_or_create(
        cls,
        path: str | os.PathLike[str],
        *,
        domain: str,
        layout_name: str,
        layout_hash: str,
        goal: Mapping[str, Any],
        busy_timeout_s: float = DEFAULT_BUSY_TIMEOUT_S,
    ) -> "BehaviorStore":
        """Open ``path`` (checking the binding) if it exists, else create it."""
        binding = dict(domain=domain, layout_name=layout_name, layout_hash=layout_hash, goal=goal)
        if not Path(path).exists():
            try:
                return cls.create(path, **binding, busy_timeout_s=busy_timeout_s)
            except StoreError as exc:
                # "already exists": another process created it meanwhile; open the winner's file
                if not (exc.field == "library" and "already exists" in exc.reason):
                    raise
        return cls.open(path, **binding, busy_timeout_s=busy_timeout_s)

    # ------------------------------------------------------------------ properties

    @property
    def path(self) -> Path:
        return self._path

    @property
    def binding(self) -> StoreBinding:
        return self._binding

    @property
    def domain(self) -> str:
        return self._binding.domain

    @property
    def layout_name(self) -> str:
        return self._binding.layout_name

    @property
    def layout_hash(self) -> str:
        return self._binding.layout_hash

    @property
    def goal(self) -> dict[str, Any]:
        return self._binding.goal

    @property
    def created_at(self) -> str:
        return self._meta["created_at"]

    @property
    def readonly(self) -> bool:
        return self._readonly

    @property
    def schema_version(self) -> int:
        return SCHEMA_VERSION

    @property
    def closed(self) -> bool:
        return self._conn is None

    def __repr__(self) -> str:
        state = "closed" if self.closed else ("read-only" if self._readonly else "writable")
        return f"BehaviorStore({self._src!r}, {self._binding.domain}, {self._binding.describe_layout()}, {state})"

    def __enter__(self) -> "BehaviorStore":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the file (idempotent). Everything added is already committed."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    # ------------------------------------------------------------------ behaviours

    def add_behavior(
        self,
        *,
        kind: str,
        planner: str,
        origin: str,
        arrays: Mapping[str, Any],
        meta: Mapping[str, Any] | None = None,
    ) -> int:
        """Validate and store one behaviour in its own transaction; return its id.

        ``arrays`` maps names to arrays (maze trajectories need ``states (T+1, 4)``,
        ``actions (T, 2)``, ``times (T+1,)``; extra arrays are kept). Any invalid argument raises
        :class:`StoreError` naming the field, before anything is written.
        """
        return self.add_behaviors([dict(kind=kind, planner=planner, origin=origin, arrays=arrays, meta=meta)])[0]

    def add_behaviors(self, items: Sequence[Mapping[str, Any]]) -> list[int]:
        """Store several behaviours in **one** transaction (all or none); return their ids.

        Each item has the keyword arguments of :meth:`add_behavior` (``kind``, ``planner``,
        ``origin``, ``arrays``, optional ``meta``). Every item is validated before anything is
        written, so an invalid one (the error names it: ``items[3].arrays.stance``) stores none.
        The quadruped library appends a whole plan's steps this way (thesis §3.4.2).
        """
        src = self._src
        prepared = []
        for k, item in enumerate(items):
            if not isinstance(item, Mapping):
                raise StoreError(f"items[{k}]", "must be a mapping of add_behavior's arguments", type(item).__name__, source=src)
            unknown = set(item) - {"kind", "planner", "origin", "arrays", "meta"}
            if unknown or not {"kind", "planner", "origin", "arrays"} <= set(item):
                raise StoreError(f"items[{k}]", "needs kind, planner, origin, arrays (and optional meta)", sorted(item), source=src)
            try:
                prepared.append(self._prepare_behavior(**item))
            except StoreError as exc:
                if len(items) == 1:
                    raise
                raise StoreError(f"items[{k}].{exc.field}", exc.reason, exc.value, source=src) from None
        ids: list[int] = []
        with self._write() as conn:
            for kind, planner, origin, n_states, n_segments, meta_json, rows in prepared:
                cur = conn.execute(
                    "INSERT INTO behaviors (kind, planner, origin, created_at, n_states, n_segments, meta)"
                    " VALUES (?, ?, ?, ?, ?, ?, ?)",
                    (kind, planner, origin, _utc_now(), n_states, n_segments, meta_json),
                )
                behavior_id = int(cur.lastrowid)
                conn.executemany(
                    "INSERT INTO behavior_arrays (behavior_id, name, dtype, shape, data, crc32) VALUES (?, ?, ?, ?, ?, ?)",
                    [(behavior_id, *row) for row in rows],
                )
                ids.append(behavior_id)
        return ids

    def _prepare_behavior(self, *, kind: str, planner: str, origin: str, arrays: Mapping[str, Any],
                          meta: Mapping[str, Any] | None = None) -> tuple:
        src = self._src
        spec = self._spec
        if kind not in spec.kinds:
            kinds = ", ".join(repr(k) for k in spec.kinds)
            raise StoreError("kind", f"{spec.name} libraries store {kinds}", kind, source=src)
        _check_label(planner, "planner", src)
        if not isinstance(origin, str) or not _ORIGIN.match(origin):
            reason = "must be a lower-case identifier such as 'initial' or 'after_failure'"
            raise StoreError("origin", reason, origin, source=src)
        if not isinstance(arrays, Mapping):
            raise StoreError("arrays", "must be a mapping of names to arrays", type(arrays).__name__, source=src)
        normalized = _normalize_arrays(arrays, spec, src)
        spec.validate(normalized, source=src)
        meta_json = canonical_json({} if meta is None else meta, "meta", source=src)
        rows = [(name, *encode_array(arr)) for name, arr in sorted(normalized.items())]
        return kind, planner, origin, spec.n_states(normalized), spec.n_segments(normalized), meta_json, rows

    def behaviors(
        self, kind: str | None = None, *, origin: str | None = None, names: Sequence[str] | None = None
    ) -> Iterator[StoredBehavior]:
        """Iterate over stored behaviours in id order (optionally one ``kind``/``origin``).

        ``names`` restricts the arrays loaded (e.g. only the dog's ``stance`` for a lookup).
        Rows are read in short read transactions of a few dozen behaviours, so a slow consumer
        never blocks another process's writes; behaviours committed meanwhile with a larger id
        are included.
        """
        last_id = 0
        while True:
            chunk = self._read_chunk(last_id, kind=kind, origin=origin, names=names, ids=None)
            if not chunk:
                return
            yield from chunk
            last_id = chunk[-1].id

    def get(self, behavior_id: int, *, names: Sequence[str] | None = None) -> StoredBehavior:
        """The behaviour with id ``behavior_id``; :class:`StoreError` if there is none."""
        _check_int(behavior_id, "behavior_id", self._src)
        found = self._read_chunk(0, kind=None, origin=None, names=names, ids=[behavior_id])
        if not found:
            raise _no_such_behavior(behavior_id, self._src)
        return found[0]

    def ids(self, kind: str | None = None) -> list[int]:
        """Ids of the stored behaviours (optionally of one kind), ascending."""
        sql, params = "SELECT id FROM behaviors", ()
        if kind is not None:
            sql, params = sql + " WHERE kind = ?", (kind,)
        with _db_errors(self._src):
            return [int(r[0]) for r in self._connection().execute(sql + " ORDER BY id", params)]

    def count(self, kind: str | None = None) -> int:
        """Number of stored behaviours (optionally of one kind)."""
        sql, params = "SELECT COUNT(*) FROM behaviors", ()
        if kind is not None:
            sql, params = sql + " WHERE kind = ?", (kind,)
        with _db_errors(self._src):
            return int(self._connection().execute(sql, params).fetchone()[0])

    def __len__(self) -> int:
        return self.count()

    # ------------------------------------------------------------------ discounts

    def add_discount(self, behavior_id: int, segment: int, amount: float) -> float:
        """Add ``amount`` (>= 0) to the discount of one segment (one upsert); return the new value.

        Segment ``k`` of a maze trajectory is its state-action pair ``k``; a dog step has one
        segment (0).
        """
        amount_f = _check_amount(amount, "amount", self._src)
        with self._write() as conn:
            self._check_segments(conn, [(behavior_id, segment)])
            _upsert_discounts(conn, [(behavior_id, segment, amount_f)], accumulate=True)
            return float(
                conn.execute(
                    "SELECT discount FROM discounts WHERE behavior_id = ? AND segment = ?", (behavior_id, segment)
                ).fetchone()[0]
            )

    def add_discounts(self, segments: Iterable[tuple[int, int]], amount: float) -> int:
        """Add ``amount`` to every ``(behavior_id, segment)`` listed, in one transaction.

        This is the end-of-trial update of §3.3.1 (discount the segments used before a failure).
        A segment listed twice is discounted twice. Returns the number of updates; if any pair is
        invalid nothing is written.
        """
        amount_f = _check_amount(amount, "amount", self._src)
        pairs = _check_pairs(segments, self._src)
        if not pairs:
            return 0
        with self._write() as conn:
            self._check_segments(conn, pairs)
            _upsert_discounts(conn, [(b, s, amount_f) for b, s in pairs], accumulate=True)
        return len(pairs)

    def set_discount(self, behavior_id: int, segment: int, value: float) -> None:
        """Set the discount of one segment to ``value`` (>= 0; 0 keeps a row with value 0)."""
        value_f = _check_amount(value, "value", self._src)
        with self._write() as conn:
            self._check_segments(conn, [(behavior_id, segment)])
            _upsert_discounts(conn, [(behavior_id, segment, value_f)], accumulate=False)

    def discounts(self, behavior_id: int | None = None) -> dict[tuple[int, int], float]:
        """All stored discounts as ``{(behavior_id, segment): discount}`` (optionally of one behaviour)."""
        sql, params = "SELECT behavior_id, segment, discount FROM discounts", ()
        if behavior_id is not None:
            _check_int(behavior_id, "behavior_id", self._src)
            sql, params = sql + " WHERE behavior_id = ?", (behavior_id,)
        with _db_errors(self._src):
            rows = self._connection().execute(sql + " ORDER BY behavior_id, segment", params).fetchall()
        return {(int(b), int(s)): float(d) for b, s, d in rows}

    def discount_array(self, behavior_id: int) -> np.ndarray:
        """Per-segment discounts of one behaviour, ``(n_segments,)``, zero where none was stored."""
        _check_int(behavior_id, "behavior_id", self._src)
        with _db_errors(self._src):
            conn = self._connection()
            row = conn.execute("SELECT n_segments FROM behaviors WHERE id = ?", (behavior_id,)).fetchone()
            if row is None:
                raise _no_such_behavior(behavior_id, self._src)
            out = np.zeros(int(row[0]))
            for segment, discount in conn.execute(
                "SELECT segment, discount FROM discounts WHERE behavior_id = ?", (behavior_id,)
            ):
                if 0 <= segment < out.shape[0]:
                    out[segment] = discount
        return out

    # ------------------------------------------------------------------ triplets

    def add_triplets(
        self,
        states: Any,
        actions: Any,
        deltas: Any,
        prev_actions: Any | None = None,
        *,
        run: str | None = None,
    ) -> int:
        """Store observed ``(state, action, state change)`` samples (§3.3.2) in one transaction.

        ``states`` and ``deltas`` are ``(N, state_dim)``, ``actions`` and ``prev_actions``
        ``(N, action_dim)`` (a single sample may be given as 1-D vectors). ``run`` labels the
        trial they came from. Returns ``N``.
        """
        src = self._src
        s = _vectors(states, "states", src)
        a = _vectors(actions, "actions", src)
        d = _vectors(deltas, "deltas", src)
        p = None if prev_actions is None else _vectors(prev_actions, "prev_actions", src)
        n = s.shape[0]
        for name, arr in (("actions", a), ("deltas", d), ("prev_actions", p)):
            if arr is not None and arr.shape[0] != n:
                raise StoreError(name, f"has {arr.shape[0]} rows but states has {n}", source=src)
        if d.shape[1] != s.shape[1]:
            raise StoreError("deltas", f"must have the state dimension {s.shape[1]}, got {d.shape[1]}", source=src)
        if p is not None and p.shape[1] != a.shape[1]:
            reason = f"must have the action dimension {a.shape[1]}, got {p.shape[1]}"
            raise StoreError("prev_actions", reason, source=src)
        if run is not None and (not isinstance(run, str) or not _RUN.match(run)):
            raise StoreError("run", "must be a short one-line string", run, source=src)
        state_dim, action_dim = self._triplet_dims()
        if state_dim is not None and s.shape[1] != state_dim:
            raise StoreError("states", f"must have {state_dim} columns in this library, got {s.shape[1]}", source=src)
        if action_dim is not None and a.shape[1] != action_dim:
            raise StoreError("actions", f"must have {action_dim} columns in this library, got {a.shape[1]}", source=src)
        if n == 0:
            return 0
        now = _utc_now()
        prev_blobs: list[bytes | None] = [None] * n if p is None else list(encode_vectors(p))
        rows = list(zip([now] * n, [run] * n, encode_vectors(s), encode_vectors(a), encode_vectors(d), prev_blobs))
        with self._write() as conn:
            if state_dim is None or action_dim is None:
                dims = self._triplet_dims(conn)  # re-read inside the lock (another process may have set them)
                if dims == (None, None):
                    conn.executemany(
                        "INSERT INTO meta (key, value) VALUES (?, ?)",
                        [("triplet_state_dim", str(s.shape[1])), ("triplet_action_dim", str(a.shape[1]))],
                    )
                elif dims != (s.shape[1], a.shape[1]):
                    raise StoreError("states", f"this library's triplets have dimensions {dims}", source=src)
            conn.executemany(
                "INSERT INTO triplets (created_at, run, state, action, delta, prev_action) VALUES (?, ?, ?, ?, ?, ?)",
                rows,
            )
        return n

    def triplets(self, run: str | None = None) -> Triplets:
        """All stored triplets (optionally of one ``run``), validated, in insertion order."""
        sql, params = "SELECT id, created_at, run, state, action, delta, prev_action FROM triplets", ()
        if run is not None:
            sql, params = sql + " WHERE run = ?", (run,)
        with _db_errors(self._src):
            conn = self._connection()
            rows = conn.execute(sql + " ORDER BY id", params).fetchall()
            state_dim, action_dim = self._triplet_dims(conn)
        if state_dim is None or action_dim is None:
            if rows:
                raise StoreFormatError("triplets", "stored without their dimensions in meta", source=self._src)
            state_dim = action_dim = 0
        src = self._src
        states = decode_vectors([r[3] for r in rows], state_dim, "triplets.state", source=src)
        actions = decode_vectors([r[4] for r in rows], action_dim, "triplets.action", source=src)
        deltas = decode_vectors([r[5] for r in rows], state_dim, "triplets.delta", source=src)
        nan_row = np.full(action_dim, np.nan).tobytes()
        prev = _decode_prev_actions([nan_row if r[6] is None else r[6] for r in rows], action_dim, src)
        return Triplets(
            ids=np.array([r[0] for r in rows], dtype=np.int64),
            states=states,
            actions=actions,
            deltas=deltas,
            prev_actions=prev,
            runs=tuple(r[2] for r in rows),
            created_at=tuple(r[1] for r in rows),
        )

    # ------------------------------------------------------------------ summary

    def info(self) -> dict[str, Any]:
        """A summary: binding, counts (behaviours, states, pairs, triplets, discounted segments),
        planners and origins used, creation time, file size and schema version."""
        with _db_errors(self._src):
            conn = self._connection()
            n, states, pairs = conn.execute(
                "SELECT COUNT(*), COALESCE(SUM(n_states), 0), COALESCE(SUM(n_segments), 0) FROM behaviors"
            ).fetchone()
            by_kind = dict(conn.execute("SELECT kind, COUNT(*) FROM behaviors GROUP BY kind ORDER BY kind"))
            by_origin = dict(conn.execute("SELECT origin, COUNT(*) FROM behaviors GROUP BY origin ORDER BY origin"))
            planners = dict(conn.execute("SELECT planner, COUNT(*) FROM behaviors GROUP BY planner ORDER BY planner"))
            n_disc, disc_total, disc_max = conn.execute(
                "SELECT COUNT(*), COALESCE(SUM(discount), 0.0), COALESCE(MAX(discount), 0.0) FROM discounts"
                " WHERE discount != 0"
            ).fetchone()
            n_trip = conn.execute("SELECT COUNT(*) FROM triplets").fetchone()[0]
            runs = conn.execute("SELECT COUNT(DISTINCT run) FROM triplets").fetchone()[0]
        try:
            size = os.path.getsize(self._path)
        except OSError:
            size = -1
        return {
            "path": self._src,
            "format": FORMAT_NAME,
            "schema_version": SCHEMA_VERSION,
            "domain": self.domain,
            "layout_name": self.layout_name,
            "layout_hash": self.layout_hash,
            "goal": self.goal,
            "created_at": self.created_at,
            "file_size_bytes": size,
            "behaviors": int(n),
            "behaviors_by_kind": {str(k): int(v) for k, v in by_kind.items()},
            "behaviors_by_origin": {str(k): int(v) for k, v in by_origin.items()},
            "planners": {str(k): int(v) for k, v in planners.items()},
            "states": int(states),
            "pairs": int(pairs),
            "discounted_segments": int(n_disc),
            "discount_total": float(disc_total),
            "discount_max": float(disc_max),
            "triplets": int(n_trip),
            "triplet_runs": int(runs),
            "readonly": self._readonly,
        }

    def integrity_check(self) -> list[str]:
        """The full ``PRAGMA integrity_check`` result (``["ok"]`` for a sound file)."""
        with _db_errors(self._src):
            return [str(r[0]) for r in self._connection().execute("PRAGMA integrity_check")]

    # ------------------------------------------------------------------ internals

    def _connection(self) -> sqlite3.Connection:
        if self._conn is None:
            raise StoreError("library", "the store is closed", source=self._src)
        return self._conn

    @contextlib.contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        """One write transaction: ``BEGIN IMMEDIATE`` (take the write lock first, waiting up to
        the busy timeout), commit on success, roll back on any error."""
        conn = self._connection()
        if self._readonly:
            raise StoreError("library", "opened read-only", source=self._src)
        with _db_errors(self._src):
            conn.execute("BEGIN IMMEDIATE")
            try:
                yield conn
                conn.execute("COMMIT")
            except BaseException:
                if conn.in_transaction:
                    conn.execute("ROLLBACK")
                raise

    def _triplet_dims(self, conn: sqlite3.Connection | None = None) -> tuple[int | None, int | None]:
        spec = self._spec
        if spec.triplet_state_dim is not None and spec.triplet_action_dim is not None:
            return spec.triplet_state_dim, spec.triplet_action_dim
        conn = conn or self._connection()
        with _db_errors(self._src):
            found = dict(
                conn.execute("SELECT key, value FROM meta WHERE key IN ('triplet_state_dim', 'triplet_action_dim')")
            )
        try:
            state = int(found["triplet_state_dim"]) if "triplet_state_dim" in found else spec.triplet_state_dim
            action = int(found["triplet_action_dim"]) if "triplet_action_dim" in found else spec.triplet_action_dim
        except ValueError:
            raise StoreFormatError("meta", "triplet dimensions are not integers", found, source=self._src) from None
        return state, action

    def _check_segments(self, conn: sqlite3.Connection, pairs: Sequence[tuple[int, int]]) -> None:
        """Inside a write transaction: every behaviour exists and every segment is in range."""
        checked: dict[int, int] = {}
        for behavior_id, segment in pairs:
            _check_int(behavior_id, "behavior_id", self._src)
            _check_int(segment, "segment", self._src)
            if behavior_id not in checked:
                row = conn.execute("SELECT n_segments FROM behaviors WHERE id = ?", (behavior_id,)).fetchone()
                if row is None:
                    raise _no_such_behavior(behavior_id, self._src)
                checked[behavior_id] = int(row[0])
            if not 0 <= segment < checked[behavior_id]:
                raise StoreError(
                    "segment",
                    f"behaviour {behavior_id} has segments 0..{checked[behavior_id] - 1}",
                    segment,
                    source=self._src,
                )

    def _read_chunk(
        self,
        after_id: int,
        *,
        kind: str | None,
        origin: str | None,
        names: Sequence[str] | None,
        ids: Sequence[int] | None,
    ) -> list[StoredBehavior]:
        src = self._src
        where, params = ["id > ?"], [after_id]
        if kind is not None:
            where.append("kind = ?")
            params.append(kind)
        if origin is not None:
            where.append("origin = ?")
            params.append(origin)
        if ids is not None:
            where.append(f"id IN ({','.join('?' * len(ids))})")
            params.extend(ids)
        if names is not None:
            names = list(names)
            for name in names:
                if not isinstance(name, str):
                    raise StoreError("names", "must be array names (strings)", name, source=src)
        conn = self._connection()
        with _db_errors(src):
            conn.execute("BEGIN")  # one consistent snapshot for the behaviour rows and their arrays
            try:
                rows = conn.execute(
                    "SELECT id, kind, planner, origin, created_at, n_states, n_segments, meta FROM behaviors"
                    f" WHERE {' AND '.join(where)} ORDER BY id LIMIT {_CHUNK}",
                    params,
                ).fetchall()
                arrays_sql = (
                    "SELECT behavior_id, name, dtype, shape, data, crc32 FROM behavior_arrays"
                    f" WHERE behavior_id IN ({','.join('?' * len(rows))})"
                )
                arrays_params: list[Any] = [r[0] for r in rows]
                if names is not None:
                    arrays_sql += f" AND name IN ({','.join('?' * len(names))})"
                    arrays_params += names
                array_rows = conn.execute(arrays_sql, arrays_params).fetchall() if rows else []
            finally:
                if conn.in_transaction:
                    conn.execute("COMMIT")
        by_id: dict[int, dict[str, np.ndarray]] = {int(r[0]): {} for r in rows}
        for behavior_id, name, dtype, shape, data, crc in array_rows:
            field_name = f"behaviors[{behavior_id}].arrays.{name}"
            by_id[int(behavior_id)][str(name)] = decode_array(dtype, shape, data, crc, field_name, source=src)
        out = []
        for behavior_id, kind_, planner, origin_, created_at, n_states, n_segments, meta_json in rows:
            arrays = by_id[int(behavior_id)]
            prefix = f"behaviors[{behavior_id}]"
            if kind_ not in self._spec.kinds:
                raise StoreFormatError(f"{prefix}.kind", f"not a {self._spec.name} behaviour kind", kind_, source=src)
            if names is None:
                try:
                    self._spec.validate(arrays, field_prefix=f"{prefix}.arrays", source=src)
                except StoreError as exc:
                    reason = f"stored behaviour is invalid: {exc.reason}"
                    raise StoreFormatError(exc.field, reason, source=src) from None
                if (self._spec.n_states(arrays), self._spec.n_segments(arrays)) != (n_states, n_segments):
                    raise StoreFormatError(prefix, "stored state/segment counts disagree with its arrays", source=src)
            else:
                missing = [n for n in names if n not in arrays]
                if missing:
                    raise StoreError("names", f"behaviour {behavior_id} has no array {missing[0]!r}", source=src)
            try:
                meta = json.loads(meta_json)
            except (TypeError, ValueError):
                raise StoreFormatError(f"{prefix}.meta", "stored metadata is not JSON", source=src) from None
            out.append(
                StoredBehavior(
                    id=int(behavior_id),
                    kind=str(kind_),
                    planner=str(planner),
                    origin=str(origin_),
                    created_at=str(created_at),
                    arrays=arrays,
                    meta=meta,
                    n_states=int(n_states),
                    n_segments=int(n_segments),
                )
            )
        return out


# --------------------------------------------------------------------------- module functions


def library_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """:meth:`BehaviorStore.info` of the library at ``path``, opened read-only (for ``stack maze library info``)."""
    with BehaviorStore.open(path, readonly=True) as store:
        return store.info()


def format_info(info: Mapping[str, Any]) -> str:
    """A short human summary of :func:`library_info`'s dict (several lines, no trailing newline)."""
    word = _LAYOUT_WORD.get(str(info.get("domain")), "layout")
    goal = json.dumps(info.get("goal"), sort_keys=True, separators=(", ", ": "))
    kinds = ", ".join(f"{n} {_plural(k, n)}" for k, n in info.get("behaviors_by_kind", {}).items())
    origins = ", ".join(f"{k} {n}" for k, n in info.get("behaviors_by_origin", {}).items())
    planners = ", ".join(f"{k} ({n})" for k, n in info.get("planners", {}).items()) or "-"
    runs = int(info.get("triplet_runs", 0))
    lines = [
        f"library    {info.get('path')}",
        f"format     {info.get('format')} schema {info.get('schema_version')}, "
        f"{_human_size(int(info.get('file_size_bytes', -1)))}, created {info.get('created_at')}",
        f"domain     {info.get('domain')}",
        f"{word:<10} {info.get('layout_name')} (hash {_short_hash(str(info.get('layout_hash')))})",
        f"goal       {goal}",
        f"behaviors  {info.get('behaviors')}" + (f": {kinds}" if kinds else "") + (f" ({origins})" if origins else ""),
        f"states     {info.get('states')} ({info.get('pairs')} state-action pairs)",
        f"planners   {planners}",
        f"discounts  {info.get('discounted_segments')} segments"
        + (
            f", total {info.get('discount_total'):.6g}, max {info.get('discount_max'):.6g}"
            if info.get("discounted_segments")
            else ""
        ),
        f"triplets   {info.get('triplets')}"
        + (f" from {runs} labelled {_plural('run', runs)}" if runs else ""),
    ]
    return "\n".join(lines)


def maze_binding(maze: "Maze") -> dict[str, Any]:
    """The binding keywords of a maze library: ``create(path, **maze_binding(maze))``.

    The goal is the maze's goal disc (``center_m``, ``radius_m``); the hash is
    :meth:`Maze.content_hash`.
    """
    return {
        "domain": "maze",
        "layout_name": maze.name,
        "layout_hash": maze.content_hash(),
        "goal": {"center_m": [float(c) for c in maze.goal.center_m], "radius_m": float(maze.goal.radius_m)},
    }


# --------------------------------------------------------------------------- helpers


class _HotJournal(Exception):
    """A read-only connection met a hot journal (SQLITE_READONLY_ROLLBACK)."""


@contextlib.contextmanager
def _db_errors(src: str) -> Iterator[None]:
    """Turn SQLite exceptions into one-line store errors."""
    try:
        yield
    except sqlite3.Error as exc:
        raise _translate(exc, src) from None


def _translate(exc: sqlite3.Error, src: str) -> StoreError:
    name = getattr(exc, "sqlite_errorname", "") or ""
    text = " ".join(str(exc).split())
    if name.startswith(("SQLITE_BUSY", "SQLITE_LOCKED")) or "locked" in text:
        return StoreBusyError("library", f"locked by another process beyond the busy timeout ({text})", source=src)
    if name.startswith(("SQLITE_CORRUPT", "SQLITE_NOTADB")) or "malformed" in text or "not a database" in text:
        return StoreFormatError("library", f"damaged: {text}", source=src)
    if name.startswith("SQLITE_READONLY"):
        return StoreError("library", f"cannot write it ({text})", source=src)
    return StoreError("library", f"SQLite error: {text}", source=src)


def _is_hot_journal_error(exc: sqlite3.Error, src: str) -> bool:
    name = getattr(exc, "sqlite_errorname", None)  # Python >= 3.11
    if name is not None:
        return name == "SQLITE_READONLY_ROLLBACK"
    return "readonly database" in str(exc) and Path(src + "-journal").exists()


def _check_sqlite_version() -> None:
    if sqlite3.sqlite_version_info < _MIN_SQLITE:
        raise StoreError(
            "sqlite3",
            f"SQLite {sqlite3.sqlite_version} is too old (need >= {'.'.join(map(str, _MIN_SQLITE))})",
        )


def _connect_readonly(path: Path, busy_timeout_s: float) -> sqlite3.Connection:
    uri = path.absolute().as_uri() + "?mode=ro"
    try:
        return sqlite3.connect(uri, uri=True, timeout=busy_timeout_s, isolation_level=None)
    except sqlite3.Error as exc:
        raise _translate(exc, str(path)) from None


def _connect_writable(path: Path, busy_timeout_s: float, src: str) -> sqlite3.Connection:
    """A read-write connection: rollback journal, synchronous=FULL, foreign keys on."""
    uri = path.absolute().as_uri() + "?mode=rw"
    try:
        conn = sqlite3.connect(uri, uri=True, timeout=busy_timeout_s, isolation_level=None)
    except sqlite3.Error as exc:
        raise _translate(exc, src) from None
    try:
        with _db_errors(src):
            mode = conn.execute("PRAGMA journal_mode=DELETE").fetchone()[0]
            if str(mode).lower() != "delete":
                raise StoreError("library", f"cannot use the rollback journal (journal_mode is {mode})", source=src)
            conn.execute("PRAGMA synchronous=FULL")
            conn.execute("PRAGMA foreign_keys=ON")
            conn.execute("PRAGMA trusted_schema=OFF")
    except BaseException:
        conn.close()
        raise
    return conn


def _recover_hot_journal(path: Path, busy_timeout_s: float, src: str) -> None:
    """Roll an interrupted transaction back from its hot journal (needs write access)."""
    if not os.access(path, os.W_OK) or not os.access(path.parent, os.W_OK):
        raise StoreFormatError(
            "library",
            "a writer was interrupted (hot journal present) and recovering needs write access"
            " to the file and its directory",
            source=src,
        )
    conn = _connect_writable(path, busy_timeout_s, src)
    try:
        with _db_errors(src):
            conn.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()  # reading rolls the journal back
    finally:
        conn.close()


def _check_store(conn: sqlite3.Connection, src: str, *, verify: bool) -> tuple[StoreBinding, dict[str, str]]:
    """Tables, meta rows and (optionally) quick_check of an open library; return its binding."""

    def refuse(reason: str, field_name: str = "library") -> StoreFormatError:
        return StoreFormatError(field_name, reason, source=src)

    try:
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if verify:
            problems = [str(r[0]) for r in conn.execute("PRAGMA quick_check")]
            if problems != ["ok"]:
                raise refuse(f"damaged: {problems[0]} (PRAGMA quick_check found {len(problems)} problems)")
        missing = [t for t in REQUIRED_TABLES if t not in tables]
        if missing:
            raise refuse(f"not a behaviour store: table {missing[0]!r} is missing")
        meta = {str(k): str(v) for k, v in conn.execute("SELECT key, value FROM meta")}
    except sqlite3.Error as exc:
        if _is_hot_journal_error(exc, src):
            raise _HotJournal() from None
        raise _translate(exc, src) from None
    absent = [k for k in META_KEYS if k not in meta]
    if absent:
        raise refuse(f"not a behaviour store: meta.{absent[0]} is missing")
    if meta["format"] != FORMAT_NAME:
        raise refuse(f"not a behaviour store: meta.format is {meta['format']!r}")
    if meta["schema_version"] != str(SCHEMA_VERSION):
        raise refuse(
            f"meta.schema_version is {meta['schema_version']!r}, this code reads version {SCHEMA_VERSION} only"
        )
    try:
        goal = json.loads(meta["goal"])
        binding = _make_binding(meta["domain"], meta["layout_name"], meta["layout_hash"], goal, source=src)
    except (ValueError, StoreError) as exc:
        reason = exc.one_line() if isinstance(exc, StoreError) else "meta.goal is not JSON"
        raise refuse(f"damaged metadata: {reason}") from None
    return binding, meta


def _make_binding(domain: Any, layout_name: Any, layout_hash: Any, goal: Any, *, source: str) -> StoreBinding:
    domain_spec(domain, source=source)
    _check_label(layout_name, "layout_name", source)
    if not isinstance(layout_hash, str) or not re.fullmatch(r"[0-9A-Za-z_:.+/=-]{1,256}", layout_hash):
        reason = "must be a non-empty hash string (e.g. a SHA-256 hex digest)"
        raise StoreError("layout_hash", reason, layout_hash, source=source)
    goal_json = canonical_json(goal, "goal", source=source)
    return StoreBinding(domain, layout_name, layout_hash, goal_json)


def _check_binding(
    binding: StoreBinding,
    domain: str | None,
    layout_name: str | None,
    layout_hash: str | None,
    goal: Mapping[str, Any] | None,
    *,
    source: str,
) -> None:
    """Refuse a library built for another domain/layout/goal, naming every difference."""
    diffs: list[tuple[str, str]] = []
    if domain is not None and domain != binding.domain:
        diffs.append(("domain", f"for domain '{binding.domain}', not '{domain}'"))
    name_differs = layout_name is not None and layout_name != binding.layout_name
    hash_differs = layout_hash is not None and layout_hash != binding.layout_hash
    if name_differs or hash_differs:
        if layout_name == binding.layout_name:
            asked = "this version of it"  # same name, other content: the layout was edited
        else:
            asked = f"'{layout_name}'" if layout_name is not None else "this layout"
        if layout_hash is not None:
            asked += f" (hash {_short_hash(layout_hash)})"
        diffs.append(
            ("layout_hash" if hash_differs else "layout_name", f"for {binding.describe_layout()}, not {asked}")
        )
    if goal is not None:
        goal_json = canonical_json(goal, "goal", source=source)
        if goal_json != binding.goal_json:
            diffs.append(("goal", f"for goal {binding.goal_json}, not {goal_json}"))
    if diffs:
        raise StoreBindingError(
            diffs[0][0], "library was built " + "; ".join(reason for _, reason in diffs), source=source
        )


def _normalize_arrays(arrays: Any, spec: DomainSpec, src: str) -> dict[str, np.ndarray]:
    if not isinstance(arrays, Mapping):
        raise StoreError("arrays", f"must be a mapping name -> array, not {type(arrays).__name__}", source=src)
    if not arrays:
        raise StoreError("arrays", "must hold at least one array", source=src)
    float_names = {s.name for s in (*spec.required, *spec.known) if s.kind == "float"}
    out: dict[str, np.ndarray] = {}
    for name, value in arrays.items():
        if not isinstance(name, str) or not ARRAY_NAME_PATTERN.match(name):
            raise StoreError("arrays", "array names must be identifiers of at most 64 characters", name, source=src)
        arr = normalize_array(value, f"arrays.{name}", source=src)
        if name in float_names and arr.dtype.kind == "i":
            arr = arr.astype("<f8")
        out[name] = arr
    return out


def _vectors(value: Any, name: str, src: str) -> np.ndarray:
    arr = normalize_array(value, name, source=src)
    if arr.dtype.kind == "b":
        raise StoreError(name, "must be numbers, not booleans", source=src)
    arr = arr.astype("<f8", copy=False)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] == 0:
        raise StoreError(name, f"must have shape (N, dim) with dim >= 1, got {tuple(np.shape(value))}", source=src)
    return np.ascontiguousarray(arr)


def _decode_prev_actions(blobs: list[Any], dim: int, src: str) -> np.ndarray:
    """Previous actions: like :func:`decode_vectors`, but NaN rows mark 'not stored'."""
    width = 8 * dim
    for i, blob in enumerate(blobs):
        if not isinstance(blob, bytes) or len(blob) != width:
            raise StoreFormatError(f"triplets.prev_action[{i}]", "stored vector is damaged", source=src)
    arr = np.frombuffer(b"".join(blobs), dtype="<f8").reshape(len(blobs), dim)
    partial = np.isnan(arr).any(axis=1) & ~np.isnan(arr).all(axis=1)
    if arr.size and (np.isinf(arr).any() or partial.any()):
        raise StoreFormatError("triplets.prev_action", "stored vector is damaged: non-finite values", source=src)
    return arr


def _upsert_discounts(conn: sqlite3.Connection, rows: list[tuple[int, int, float]], *, accumulate: bool) -> None:
    update = "discount + excluded.discount" if accumulate else "excluded.discount"
    now = _utc_now()
    conn.executemany(
        "INSERT INTO discounts (behavior_id, segment, discount, n_updates, updated_at) VALUES (?, ?, ?, 1, ?)"
        f" ON CONFLICT (behavior_id, segment) DO UPDATE SET discount = {update},"
        " n_updates = n_updates + 1, updated_at = excluded.updated_at",
        [(b, s, v, now) for b, s, v in rows],
    )


def _check_pairs(segments: Iterable[tuple[int, int]], src: str) -> list[tuple[int, int]]:
    try:
        pairs = [tuple(p) for p in segments]
    except TypeError:
        raise StoreError("segments", "must be an iterable of (behavior_id, segment) pairs", source=src) from None
    out = []
    for i, pair in enumerate(pairs):
        if len(pair) != 2:
            raise StoreError(f"segments[{i}]", "must be a (behavior_id, segment) pair", pair, source=src)
        _check_int(pair[0], f"segments[{i}].behavior_id", src)
        _check_int(pair[1], f"segments[{i}].segment", src)
        out.append((int(pair[0]), int(pair[1])))
    return out


def _no_such_behavior(behavior_id: int, src: str) -> StoreError:
    return StoreError("behavior_id", "no behaviour with this id in the library", behavior_id, source=src)


def _check_int(value: Any, name: str, src: str) -> None:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise StoreError(name, "must be an integer", value, source=src)


def _check_amount(value: Any, name: str, src: str) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise StoreError(name, "must be a number", value, source=src)
    number = float(value)
    if not math.isfinite(number) or number < 0:
        raise StoreError(name, "must be a finite number >= 0", value, source=src)
    return number


def _check_label(value: Any, name: str, src: str) -> None:
    if not isinstance(value, str) or not value.strip() or len(value) > 200 or not value.isprintable():
        raise StoreError(name, "must be a non-empty one-line string of at most 200 characters", value, source=src)


def _check_timeout(value: Any, src: str) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value >= 0):
        raise StoreError("busy_timeout_s", "must be a finite number of seconds >= 0", value, source=src)


def _link_no_clobber(tmp: Path, path: Path, src: str) -> None:
    """Move ``tmp`` to ``path`` atomically, failing if ``path`` appeared meanwhile."""
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise StoreError("library", "already exists (pass overwrite=True to replace it)", source=src) from None
    except OSError:  # file systems without hard links: best effort
        if path.exists():
            raise StoreError("library", "already exists (pass overwrite=True to replace it)", source=src) from None
        os.replace(tmp, path)


def _fsync_dir(directory: Path) -> None:
    """Make a rename or link durable (POSIX); a no-op where directories cannot be opened."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _utc_now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def _short_hash(value: str, n: int = 12) -> str:
    return value if len(value) <= n else value[:n] + "…"


def _plural(word: str, n: int) -> str:
    if n == 1:
        return word
    return word[:-1] + "ies" if word.endswith("y") else word + "s"


def _human_size(n_bytes: int) -> str:
    if n_bytes < 0:
        return "size unknown"
    size = float(n_bytes)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if size < 1024 or unit == "GiB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1024
    return f"{n_bytes} B"
