"""Vectorised geometric queries on a maze: clearances, closest wall and hole, occupancy grids.

All inputs and outputs are metres. "Clearance" is measured for the *ball centre*: a position is a
legal ball position when its clearance is >= 0 (at least one ball radius from every wall, board
edges included) and it is not inside a hole (thesis §1.2.1; ``docs/maze_format.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stack.maze.layout import Maze

__all__ = ["MazeGeometry", "OccupancyGrid", "segment_distance"]


def segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from ``points (N, 2)`` to each segment ``a (K, 2)``-``b (K, 2)``.

    Returns ``(distance (N, K), closest (N, K, 2))``.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    ab = b - a  # (K, 2)
    length_sq = np.einsum("kd,kd->k", ab, ab)
    safe = np.where(length_sq > 0.0, length_sq, 1.0)
    ap = points[:, None, :] - a[None, :, :]  # (N, K, 2)
    u = np.einsum("nkd,kd->nk", ap, ab) / safe
    u = np.where(length_sq > 0.0, np.clip(u, 0.0, 1.0), 0.0)
    closest = a[None, :, :] + u[:, :, None] * ab[None, :, :]
    distance = np.linalg.norm(points[:, None, :] - closest, axis=2)
    return distance, closest


@dataclass(frozen=True)
class OccupancyGrid:
    """A position-only grid of a maze: ``free[i, j]`` is cell centre ``(x0 + i*res, y0 + j*res)``."""

    free: np.ndarray  # (nx, ny) bool
    resolution_m: float  # [m]
    origin_m: tuple[float, float]  # [m] centre of cell (0, 0)

    def cell_of(self, position_m: np.ndarray) -> tuple[int, int]:
        i = int(round((float(position_m[0]) - self.origin_m[0]) / self.resolution_m))
        j = int(round((float(position_m[1]) - self.origin_m[1]) / self.resolution_m))
        return (min(max(i, 0), self.free.shape[0] - 1), min(max(j, 0), self.free.shape[1] - 1))

    def center_of(self, cell: tuple[int, int]) -> np.ndarray:
        return np.array(
            [self.origin_m[0] + cell[0] * self.resolution_m, self.origin_m[1] + cell[1] * self.resolution_m]
        )


class MazeGeometry:
    """Geometric queries for one maze (precomputes wall and hole arrays)."""

    def __init__(self, maze: Maze) -> None:
        self.maze = maze
        walls = maze.walls_array
        self._a = walls[:, 0:2].copy()
        self._b = walls[:, 2:4].copy()
        self._half = walls[:, 4].copy()
        self._holes = maze.holes_array
        self._r = maze.ball.radius_m

    # ------------------------------------------------------------- clearances
    def wall_clearance(self, points: np.ndarray) -> np.ndarray:
        """Clearance (N,) [m] of ball centres from walls and edges; < 0 means overlapping."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        distance, _ = self.closest_wall(points)
        return distance - self._r

    def closest_wall(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (N,) from each point to the nearest wall *surface* (edges included) and the
        vector (N, 2) from the point to that nearest surface point [m].

        Inside a wall the distance is negative and the vector points out of the wall surface's
        nearest point (towards the point itself is reversed). Board edges count as walls.
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        n = points.shape[0]
        W, H = self.maze.width_m, self.maze.height_m
        # Edges: distances to x=0, x=W, y=0, y=H (positive inside the board).
        edge_d = np.stack([points[:, 0], W - points[:, 0], points[:, 1], H - points[:, 1]], axis=1)
        edge_dirs = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
        best_d = edge_d.min(axis=1)
        k = edge_d.argmin(axis=1)
        best_v = edge_dirs[k] * best_d[:, None]
        if self._a.shape[0]:
            dist, closest = segment_distance(points, self._a, self._b)
            surf = dist - self._half[None, :]
            j = surf.argmin(axis=1)
            wall_d = surf[np.arange(n), j]
            centre_dist = dist[np.arange(n), j]
            to_core = closest[np.arange(n), j] - points  # towards the wall's core segment
            with np.errstate(invalid="ignore", divide="ignore"):
                unit = np.where(centre_dist[:, None] > 0, to_core / np.maximum(centre_dist[:, None], 1e-300), 0.0)
            wall_v = unit * wall_d[:, None]
            use = wall_d < best_d
            best_d = np.where(use, wall_d, best_d)
            best_v = np.where(use[:, None], wall_v, best_v)
        return best_d, best_v

    def closest_hole(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per point: centre distance to the closest hole's rim (negative inside), the vector to
        the hole centre, and the hole index (-1 and ``inf`` without holes)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if self._holes.shape[0] == 0:
            n = points.shape[0]
            return np.full(n, np.inf), np.zeros((n, 2)), np.full(n, -1)
        diff = self._holes[None, :, 0:2] - points[:, None, :]
        dist = np.linalg.norm(diff, axis=2) - self._holes[None, :, 2]
        j = dist.argmin(axis=1)
        idx = np.arange(points.shape[0])
        return dist[idx, j], diff[idx, j], j

    def hole_containing(self, points: np.ndarray) -> np.ndarray:
        """Index of a hole containing each ball centre (distance <= hole radius), else -1."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if self._holes.shape[0] == 0:
            return np.full(points.shape[0], -1)
        diff = self._holes[None, :, 0:2] - points[:, None, :]
        inside = np.einsum("nkd,nkd->nk", diff, diff) <= self._holes[None, :, 2] ** 2
        first = np.where(inside.any(axis=1), inside.argmax(axis=1), -1)
        return first

    def is_legal(self, points: np.ndarray) -> np.ndarray:
        """Legal ball centres: clearance >= 0 and not inside a hole."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        return (self.wall_clearance(points) >= 0.0) & (self.hole_containing(points) < 0)

    def in_goal(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        g = self.maze.goal_array
        return np.sum((points - g[None, 0:2]) ** 2, axis=1) <= g[2] ** 2

    # --------------------------------------------------------------- grids
    def occupancy_grid(
        self, *, resolution_m: float = 0.002, wall_margin_m: float = 0.0, hole_margin_m: float = 0.0
    ) -> OccupancyGrid:
        """Free cells for the ball centre: walls inflated by the ball radius plus ``wall_margin_m``,
        holes inflated by ``hole_margin_m`` (a position-only configuration space, thesis §3.3.1)."""
        if not resolution_m > 0:
            raise ValueError("resolution_m must be positive")
        W, H = self.maze.width_m, self.maze.height_m
        nx = int(np.floor(W / resolution_m)) + 1
        ny = int(np.floor(H / resolution_m)) + 1
        xs = np.arange(nx) * resolution_m
        ys = np.arange(ny) * resolution_m
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        pts = np.stack([X.ravel(), Y.ravel()], axis=1)
        free = np.ones(pts.shape[0], dtype=bool)
        chunk = 20000
        for s in range(0, pts.shape[0], chunk):
            p = pts[s : s + chunk]
            ok = self.wall_clearance(p) >= wall_margin_m
            if self._holes.shape[0]:
                diff = self._holes[None, :, 0:2] - p[:, None, :]
                d = np.sqrt(np.einsum("nkd,nkd->nk", diff, diff)) - self._holes[None, :, 2]
                ok &= d.min(axis=1) > hole_margin_m
            free[s : s + chunk] = ok
        return OccupancyGrid(free=free.reshape(nx, ny), resolution_m=resolution_m, origin_m=(0.0, 0.0))
