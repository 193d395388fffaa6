"""A scalar field sampled on a regular 2-D grid over positions, looked up by nearest cell.

Used for the A* heuristic (goal distance) and the hole-proximity cost (thesis §3.3.1): building
the field once and indexing it is much cheaper than geometric queries inside the search. The
lookup is a compiled (numba) kernel; :func:`field_value` is the scalar form that other compiled
code (the A* expansion kernel) calls directly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy import ndimage

__all__ = ["GridField", "fill_blocked_from_nearest", "field_value"]


@nb.njit(cache=True)
def field_value(values, resolution_m, origin_x, origin_y, x, y):
    """``values`` at the cell nearest to position ``(x, y)``, clamped to the grid (the scalar form
    of :meth:`GridField.__call__`, bit-identical to it: round half to even, clamp, truncate)."""
    fi = np.rint((x - origin_x) / resolution_m)
    fj = np.rint((y - origin_y) / resolution_m)
    if fi < 0.0:
        fi = 0.0
    if fi > values.shape[0] - 1:
        fi = values.shape[0] - 1
    if fj < 0.0:
        fj = 0.0
    if fj > values.shape[1] - 1:
        fj = values.shape[1] - 1
    return values[int(fi), int(fj)]


@nb.njit(cache=True)
def _field_values(values, resolution_m, origin_x, origin_y, states):
    n = states.shape[0]
    out = np.empty(n, dtype=values.dtype)
    for i in range(n):
        out[i] = field_value(values, resolution_m, origin_x, origin_y, states[i, 0], states[i, 1])
    return out


@dataclass(frozen=True)
class GridField:
    """``values[i, j]`` at position ``origin + (i, j) * resolution`` [m]; lookup by nearest cell,
    positions outside the grid are clamped to its border. Callable on states ``(N, >=2)``."""

    values: np.ndarray
    resolution_m: float
    origin_m: tuple[float, float] = (0.0, 0.0)

    def __call__(self, states: np.ndarray) -> np.ndarray:
        states = np.asarray(states, dtype=np.float64)
        if states.ndim != 2 or states.shape[1] < 2:
            raise ValueError("states must have shape (N, >=2)")
        return _field_values(self.values, float(self.resolution_m), float(self.origin_m[0]),
                             float(self.origin_m[1]), states)

    def lookup_numpy(self, states: np.ndarray) -> np.ndarray:
        """The same lookup in plain numpy (the reference the compiled kernel is tested against)."""
        states = np.asarray(states, dtype=np.float64)
        nx, ny = self.values.shape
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
