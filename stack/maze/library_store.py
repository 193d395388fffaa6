"""A maze trajectory library backed by the store of stored behaviours (thesis §3.3.1).

:class:`StoreSink` mirrors every trajectory and discount of a :class:`LibraryLearner` into a
:class:`~stack.store.BehaviorStore` (one transaction each, so a killed run keeps all it had
committed); :func:`load_library` rebuilds the in-memory library, penalties included, from a file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stack.library.policy import LibraryConfig, TrajectoryLibrary
from stack.maze.layout import Maze
from stack.store import BehaviorStore, maze_binding

__all__ = ["StoreSink", "open_maze_store", "load_library"]


def open_maze_store(path: str | Path, maze: Maze, *, create: bool = True) -> BehaviorStore:
    """Open the library file of ``maze`` (created when missing and ``create``); a file built for
    another maze or goal is refused with a :class:`~stack.store.StoreBindingError`."""
    path = Path(path)
    binding = maze_binding(maze)
    if path.exists() or not create:
        return BehaviorStore.open(path, **binding)
    return BehaviorStore.create(path, **binding)


def load_library(store: BehaviorStore, *, config: LibraryConfig | None = None) -> tuple[TrajectoryLibrary, dict[int, int]]:
    """The library held in ``store`` and the map library trajectory id -> store behaviour id."""
    library = TrajectoryLibrary(config=config)
    ids: dict[int, int] = {}
    for behavior in store.behaviors(kind="trajectory"):
        a = behavior.arrays
        gains = np.array(a["gains"]) if "gains" in a else None
        tid = library.add_trajectory(np.array(a["states"]), np.array(a["actions"]), times=np.array(a["times"]),
                                     label=behavior.origin, gains=gains)
        ids[tid] = behavior.id
    by_store = {sid: tid for tid, sid in ids.items()}
    discounts = store.discounts()
    if discounts:
        pairs, values = [], []
        for (sid, segment), value in discounts.items():
            if sid in by_store:
                pairs.append(library.pair_of(by_store[sid], segment))
                values.append(value)
        if pairs:
            library.set_penalties(np.array(pairs), np.array(values))
    return library, ids


class StoreSink:
    """Writes a learner's additions and discounts through to ``store``."""

    def __init__(self, store: BehaviorStore, ids: dict[int, int] | None = None) -> None:
        self.store = store
        self.ids = dict(ids or {})

    def trajectory_added(self, *, trajectory_id: int, states: np.ndarray, actions: np.ndarray,
                         times: np.ndarray, origin: str, planner: str, gains: np.ndarray | None = None) -> None:
        arrays = {"states": states, "actions": actions, "times": times}
        if gains is not None:
            arrays["gains"] = gains
        self.ids[trajectory_id] = self.store.add_behavior(
            kind="trajectory", planner=planner, origin=origin,
            arrays=arrays,
            meta={"library_trajectory_id": int(trajectory_id)},
        )

    def segments_discounted(self, *, trajectory_ids: np.ndarray, segments: np.ndarray, amount: float) -> None:
        keys = [(self.ids[int(t)], int(s)) for t, s in zip(trajectory_ids, segments)]
        self.store.add_discounts(keys, amount)
