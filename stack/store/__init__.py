"""The store of stored behaviours: trajectory and step libraries in one SQLite file (thesis ch. 3, 4).

>>> store = BehaviorStore.create("maze_a.lib", **maze_binding(maze))     # doctest: +SKIP
>>> store.add_behavior(kind="trajectory", planner="astar", origin="initial",
...                    arrays={"states": S, "actions": A, "times": t})     # doctest: +SKIP

See ``docs/store.md`` for the schema, the blob encoding and the crash-safety design.
"""

from stack.store.codec import ARRAY_DTYPES, canonical_json
from stack.store.domains import DOMAINS, KNOWN_ORIGINS, ArraySpec, DomainSpec, domain_spec
from stack.store.errors import StoreBindingError, StoreBusyError, StoreError, StoreFormatError
from stack.store.schema import APPLICATION_ID, FORMAT_NAME, SCHEMA_VERSION
from stack.store.sqlite_store import (
    DEFAULT_BUSY_TIMEOUT_S,
    BehaviorStore,
    StoreBinding,
    StoredBehavior,
    Triplets,
    format_info,
    library_info,
    maze_binding,
)

__all__ = [
    "BehaviorStore",
    "StoredBehavior",
    "StoreBinding",
    "Triplets",
    "library_info",
    "format_info",
    "maze_binding",
    "StoreError",
    "StoreFormatError",
    "StoreBindingError",
    "StoreBusyError",
    "DOMAINS",
    "DomainSpec",
    "ArraySpec",
    "domain_spec",
    "KNOWN_ORIGINS",
    "ARRAY_DTYPES",
    "canonical_json",
    "SCHEMA_VERSION",
    "APPLICATION_ID",
    "FORMAT_NAME",
    "DEFAULT_BUSY_TIMEOUT_S",
]
