"""Position-only grid search on an occupancy grid (thesis §2.3.1, §3.3.1).

Generic over a boolean ``free[nx, ny]`` grid: 8-connected, step cost = Euclidean distance between
cell centres, a diagonal move allowed only when both side cells are free (no corner cutting).
Used to check that a generated maze's goal is reachable, and (later) as the A* heuristic and the
goal direction of the local features.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

__all__ = ["GridPath", "distance_field", "shortest_grid_path"]

_MOVES = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))


def _graph(free: np.ndarray, resolution: float):
    nx, ny = free.shape
    index = np.arange(nx * ny).reshape(nx, ny)
    rows, cols, weights = [], [], []
    for di, dj in _MOVES:
        i0, i1 = max(0, -di), nx - max(0, di)
        j0, j1 = max(0, -dj), ny - max(0, dj)
        src = free[i0:i1, j0:j1]
        dst = free[i0 + di : i1 + di, j0 + dj : j1 + dj]
        ok = src & dst
        if di and dj:  # no corner cutting
            ok &= free[i0 + di : i1 + di, j0:j1] & free[i0:i1, j0 + dj : j1 + dj]
        a = index[i0:i1, j0:j1][ok]
        b = index[i0 + di : i1 + di, j0 + dj : j1 + dj][ok]
        rows.append(a)
        cols.append(b)
        weights.append(np.full(a.shape, resolution * float(np.hypot(di, dj))))
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    w = np.concatenate(weights)
    return coo_matrix((w, (r, c)), shape=(nx * ny, nx * ny)).tocsr()


def distance_field(free: np.ndarray, goal_cells: np.ndarray, *, resolution_m: float) -> np.ndarray:
    """Shortest 8-connected path length [m] from every cell to the nearest goal cell.

    ``goal_cells`` is a boolean mask like ``free`` (or an ``(M, 2)`` array of cell indices).
    Blocked or unreachable cells get ``inf``.
    """
    free = np.asarray(free, dtype=bool)
    nx, ny = free.shape
    goal_mask = np.zeros_like(free)
    goal_cells = np.asarray(goal_cells)
    if goal_cells.dtype == bool:
        goal_mask |= goal_cells
    else:
        goal_mask[goal_cells[:, 0], goal_cells[:, 1]] = True
    goal_mask &= free
    if not goal_mask.any():
        return np.full(free.shape, np.inf)
    graph = _graph(free, resolution_m)
    sources = np.flatnonzero(goal_mask.ravel())
    dist = dijkstra(graph, directed=True, indices=sources, min_only=True)
    dist = dist.reshape(nx, ny)
    dist[~free] = np.inf
    return dist


@dataclass(frozen=True)
class GridPath:
    """A grid path: cells ``(M, 2)`` from start to goal and its length [m]."""

    cells: np.ndarray
    length_m: float


def shortest_grid_path(
    free: np.ndarray, start: tuple[int, int], goal_cells: np.ndarray, *, resolution_m: float
) -> GridPath | None:
    """Shortest path from cell ``start`` to any goal cell, or ``None`` when unreachable."""
    free = np.asarray(free, dtype=bool)
    field = distance_field(free, goal_cells, resolution_m=resolution_m)
    i, j = start
    if not np.isfinite(field[i, j]):
        return None
    nx, ny = free.shape
    cells = [(i, j)]
    # Descend the distance field (ties broken by move order: deterministic).
    guard = nx * ny
    while field[i, j] > 0.0 and guard > 0:
        guard -= 1
        best = None
        best_value = field[i, j]
        for di, dj in _MOVES:
            a, b = i + di, j + dj
            if 0 <= a < nx and 0 <= b < ny and free[a, b]:
                if di and dj and not (free[i + di, j] and free[i, j + dj]):
                    continue
                value = field[a, b] + resolution_m * float(np.hypot(di, dj))
                if field[a, b] < best_value - 1e-12 and value <= field[i, j] + 1e-9:
                    best, best_value = (a, b), field[a, b]
        if best is None:
            break
        i, j = best
        cells.append(best)
    return GridPath(cells=np.array(cells, dtype=np.int64), length_m=float(field[start[0], start[1]]))
