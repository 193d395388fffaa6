"""Build planning problems for a maze (thesis §3.3.1): the bridge from the maze domain to the
generic planners in ``planners/``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners.astar import AStarConfig, AStarPlanner
from planners.grid_field import GridField, fill_blocked_from_nearest
from planners.grid_search import distance_field
from planners.problem import PlanningProblem
from stack.maze.geometry import MazeGeometry
from stack.maze.layout import Maze
from stack.maze.model_plant import validate_state
from stack.maze.physics import MazeModel, MazePhysicsConfig

__all__ = [
    "MazePlanningConfig",
    "maze_problem",
    "MazeAStarConfig",
    "maze_astar",
    "goal_distance_field",
    "hole_cost_field",
    "MAX_FORCE_N",
    "FORCE_RESOLUTION_N",
]

MAX_FORCE_N = 0.007  # [N] thesis §3.3.1: "physically obtainable forces of up to +-0.007 N"
FORCE_RESOLUTION_N = 0.0035  # [N] thesis §3.3.1: 25 discrete actions


@dataclass(frozen=True, kw_only=True)
class MazePlanningConfig:
    """Attributes:
    control_period_s: action duration [s] (1/30 s, the camera rate of §3.3).
    max_force_n: per-axis action bound [N].
    max_speed_m_s: per-axis velocity bound of the state box [m/s] (sampling planners sample in it).
    physics: the model's parameters (noise-free for planning).
    """

    control_period_s: float = 1.0 / 30.0
    max_force_n: float = MAX_FORCE_N
    max_speed_m_s: float = 1.0
    physics: MazePhysicsConfig = MazePhysicsConfig()


def maze_problem(
    maze: Maze, *, start: np.ndarray | None = None, config: MazePlanningConfig | None = None,
    model: MazeModel | None = None,
) -> PlanningProblem:
    """The planning query from ``start`` (default: the maze start at rest) to the maze's goal."""
    cfg = config if config is not None else MazePlanningConfig()
    state = validate_state(maze, start, field_name="start")
    r = maze.ball.radius_m
    v = cfg.max_speed_m_s
    return PlanningProblem(
        model=model if model is not None else MazeModel(maze, cfg.physics),
        start=state,
        goal_center=np.array(maze.goal.center_m),
        goal_radius=maze.goal.radius_m,
        state_low=np.array([r, r, -v, -v]),
        state_high=np.array([maze.width_m - r, maze.height_m - r, v, v]),
        action_low=np.full(2, -cfg.max_force_n),
        action_high=np.full(2, cfg.max_force_n),
        control_period_s=cfg.control_period_s,
    )


@dataclass(frozen=True, kw_only=True)
class MazeAStarConfig:
    """The maze's A* (thesis §3.3.1): search parameters plus the fields it is built from.

    Attributes:
        search: the generic A* parameters (25 actions, bins 3 mm / 12.5 mm/s, multiplier, ...).
        grid_resolution_m: resolution of the position-only goal-distance grid (2 mm, thesis).
        hole_margin_m: holes are inflated by this beyond their radius in that grid [m].
        hole_cost_weight_m2: extra cost per step ``w / d^2`` with ``d`` the distance from the ball
            centre to the closest hole rim [m]; 1e-4 m^2 = one extra step at 10 mm, four at 5 mm.
        hole_cost_min_distance_m: ``d`` is clamped to at least this [m].
        field_resolution_m: resolution of the precomputed hole-cost grid [m].
        hole_keep_out_m: states whose ball centre comes within this of a hole rim are forbidden
            (0 = none) [m].
    """

    search: AStarConfig = AStarConfig()
    grid_resolution_m: float = 0.002
    hole_margin_m: float = 0.002
    hole_cost_weight_m2: float = 1e-4
    hole_cost_min_distance_m: float = 0.001
    field_resolution_m: float = 0.001
    hole_keep_out_m: float = 0.0


def goal_distance_field(maze: Maze, *, resolution_m: float = 0.002, hole_margin_m: float = 0.002) -> GridField:
    """Position-only grid distance [m] to the goal disc (walls inflated by the ball radius, holes
    by their radius plus ``hole_margin_m``); blocked cells take their nearest free neighbour's value
    plus the distance to it, cells that cannot reach the goal are ``inf`` (thesis §3.3.1)."""
    geometry = MazeGeometry(maze)
    grid = geometry.occupancy_grid(resolution_m=resolution_m, hole_margin_m=hole_margin_m)
    nx, ny = grid.free.shape
    xs = np.arange(nx) * resolution_m
    ys = np.arange(ny) * resolution_m
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    g = maze.goal_array
    goal_cells = grid.free & ((X - g[0]) ** 2 + (Y - g[1]) ** 2 <= g[2] ** 2)
    if not goal_cells.any():  # a goal smaller than a cell: take the cell of its centre
        goal_cells[grid.cell_of(g[0:2])] = grid.free[grid.cell_of(g[0:2])]
    field = distance_field(grid.free, goal_cells, resolution_m=resolution_m)
    values = fill_blocked_from_nearest(field, grid.free, resolution_m)
    # Cells in components that cannot reach the goal stay inf only if no reachable cell is nearer.
    return GridField(values=values, resolution_m=resolution_m)


def hole_cost_field(maze: Maze, *, weight_m2: float, min_distance_m: float, resolution_m: float,
                    keep_out_m: float = 0.0) -> GridField:
    """Extra step cost ``weight / d^2`` with ``d`` the distance from a ball centre to the closest
    hole rim, clamped at ``min_distance_m`` (thesis §3.3.1: "a cost inversely proportional to the
    squared distance to the closest hole")."""
    nx = int(np.floor(maze.width_m / resolution_m)) + 1
    ny = int(np.floor(maze.height_m / resolution_m)) + 1
    if not maze.holes:
        return GridField(values=np.zeros((nx, ny)), resolution_m=resolution_m)
    xs = np.arange(nx) * resolution_m
    ys = np.arange(ny) * resolution_m
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    pts = np.stack([X.ravel(), Y.ravel()], axis=1)
    rim, _, _ = MazeGeometry(maze).closest_hole(pts)
    d = np.maximum(rim, min_distance_m)
    cost = weight_m2 / d**2
    if keep_out_m > 0:
        cost = np.where(rim < keep_out_m, np.inf, cost)
    return GridField(values=cost.reshape(nx, ny), resolution_m=resolution_m)


def maze_astar(maze: Maze, config: MazeAStarConfig | None = None) -> AStarPlanner:
    """The A* planner of thesis §3.3.1 for ``maze``."""
    cfg = config if config is not None else MazeAStarConfig()
    goal = goal_distance_field(maze, resolution_m=cfg.grid_resolution_m, hole_margin_m=cfg.hole_margin_m)
    cost = hole_cost_field(
        maze, weight_m2=cfg.hole_cost_weight_m2, min_distance_m=cfg.hole_cost_min_distance_m,
        resolution_m=cfg.field_resolution_m, keep_out_m=cfg.hole_keep_out_m,
    )
    return AStarPlanner(cfg.search, goal_distance=goal, extra_cost=cost)
