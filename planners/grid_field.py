"""A scalar field sampled on a regular 2-D grid over positions, looked up by nearest cell.

Used for the A* heuristic (goal distance) and the hole-proximity cost (thesis §3.3.1): building
the field once and indexing it is much cheaper than geometric queries inside the search.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

__all__ = ["GridField", "fill_blocked_from_nearest"]


@dataclass(frozen=True)
class GridField:
    """``values[i, j]`` at position ``origin + (i, j) * resolution`` [m]; lookup by nearest cell,
    positions outside the grid are clamped to its border. Callable on states ``(N, >=2)``."""

    values: np.ndarray
    resolution_m: float
    origin_m: tuple[float, float] = (0.0, 0.0)

    def __call__(self, states: np.ndarray) -> np.ndarray:
        states = np.asarray(states, dtype=np.float64)
        nx, ny = self.values.shape
        # Clamp in floating point first (ufuncs: much cheaper than np.clip on small arrays).
        fi = np.minimum(np.maximum(np.rint((states[:, 0] - self.origin_m[0]) / self.resolution_m), 0.0), nx - 1)
        fj = np.minimum(np.maximum(np.rint((states[:, 1] - self.origin_m[1]) / self.resolution_m), 0.0), ny - 1)
        return self.values[fi.astype(np.int64), fj.astype(np.int64)]


def fill_blocked_from_nearest(values: np.ndarray, valid: np.ndarray, resolution_m: float) -> np.ndarray:
    """Replace invalid cells by the value of the nearest valid cell plus the distance to it [m]
    (so a position just inside an inflated obstacle still gets a finite, sensible value)."""
    if valid.all():
        return values.copy()
    if not valid.any():
        return np.full(values.shape, np.inf)
    distance, (ii, jj) = ndimage.distance_transform_edt(~valid, return_indices=True)
    return np.where(valid, values, values[ii, jj] + distance * resolution_m)
