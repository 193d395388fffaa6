"""Build planning problems for a maze (thesis §3.3.1): the bridge from the maze domain to the
generic planners in ``planners/``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners.problem import PlanningProblem
from stack.maze.layout import Maze
from stack.maze.model_plant import validate_state
from stack.maze.physics import MazeModel, MazePhysicsConfig

__all__ = ["MazePlanningConfig", "maze_problem", "MAX_FORCE_N", "FORCE_RESOLUTION_N"]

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
