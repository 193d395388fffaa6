"""A simple feedback policy that follows the position-only goal path (a baseline, not the thesis'
method): it steers the marble's velocity towards the downhill direction of the grid distance field
to the goal (thesis §2.3.1 / §3.3.1 use the same position-only search for features and heuristics).

Used by the demo to show a closed-loop roll-out of the simulator before the trajectory-library
policy exists, and as a sanity baseline for plants.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners.grid_search import distance_field
from stack.maze.geometry import MazeGeometry
from stack.maze.layout import Maze
from stack.maze.plant import MazeObservation

__all__ = ["PathFollowerConfig", "PathFollower"]


@dataclass(frozen=True, kw_only=True)
class PathFollowerConfig:
    """Attributes:
    resolution_m: grid resolution of the distance field [m].
    hole_margin_m: extra clearance kept from holes in the grid [m].
    speed_m_s: desired speed along the path [m/s].
    gain_n_per_m_s: velocity-error gain [N/(m/s)].
    max_force_n: per-axis force limit [N] (thesis §3.3.1: 0.007 N).
    """

    resolution_m: float = 0.002
    hole_margin_m: float = 0.003
    speed_m_s: float = 0.05
    gain_n_per_m_s: float = 0.15
    max_force_n: float = 0.007


class PathFollower:
    """Policy ``observation -> force``: track ``speed_m_s`` along the distance field's descent."""

    def __init__(self, maze: Maze, config: PathFollowerConfig | None = None) -> None:
        self.maze = maze
        self.config = config if config is not None else PathFollowerConfig()
        geometry = MazeGeometry(maze)
        self.grid = geometry.occupancy_grid(
            resolution_m=self.config.resolution_m, hole_margin_m=self.config.hole_margin_m
        )
        res = self.grid.resolution_m
        xs = np.arange(self.grid.free.shape[0]) * res
        ys = np.arange(self.grid.free.shape[1]) * res
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        goal = maze.goal_array
        goal_cells = self.grid.free & ((X - goal[0]) ** 2 + (Y - goal[1]) ** 2 <= goal[2] ** 2)
        field = distance_field(self.grid.free, goal_cells, resolution_m=res)
        finite = np.isfinite(field)
        self._field = np.where(finite, field, np.nan)
        # Descent direction per cell: towards the lowest neighbour (8-connected).
        nx, ny = field.shape
        padded = np.pad(np.where(finite, field, np.inf), 1, constant_values=np.inf)
        best = np.full(field.shape, np.inf)
        direction = np.zeros((nx, ny, 2))
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                if di == 0 and dj == 0:
                    continue
                neighbour = padded[1 + di : 1 + di + nx, 1 + dj : 1 + dj + ny]
                better = neighbour < best
                best = np.where(better, neighbour, best)
                unit = np.array([di, dj], dtype=float) / np.hypot(di, dj)
                direction[better] = unit
        direction[~finite] = 0.0
        self._direction = direction

    def direction_at(self, position_m: np.ndarray) -> np.ndarray:
        """Unit descent direction of the goal path at a position (zero when unknown)."""
        return self._direction[self.grid.cell_of(position_m)]

    def __call__(self, observation: MazeObservation) -> np.ndarray:
        cfg = self.config
        position = observation.state[0:2]
        velocity = observation.state[2:4]
        desired = cfg.speed_m_s * self.direction_at(position)
        force = cfg.gain_n_per_m_s * (desired - velocity)
        return np.clip(force, -cfg.max_force_n, cfg.max_force_n)
