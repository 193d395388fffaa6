"""The marble-maze domain (thesis §1.2.1): layouts, geometry, physics, plants, generator."""

from stack.maze.geometry import MazeGeometry, OccupancyGrid
from stack.maze.layout import FORMAT_TAG, Ball, Goal, Hole, Maze, Wall, load_maze, parse_maze, save_maze
from stack.maze.plant import MazeObservation, MazePlant, Outcome

__all__ = [
    "FORMAT_TAG",
    "Ball",
    "Goal",
    "Hole",
    "Maze",
    "Wall",
    "load_maze",
    "parse_maze",
    "save_maze",
    "MazeGeometry",
    "OccupancyGrid",
    "MazeObservation",
    "MazePlant",
    "Outcome",
    "ProtocolConfig",
    "ProtocolResult",
    "ViSolution",
    "run_protocol",
    "solve_value_iteration",
]

# Imported on first use (the DP kernels load in ~0.5 s): ``stack.maze.run_protocol`` etc.
_LAZY_DP_PROTOCOL = ("ProtocolConfig", "ProtocolResult", "ViSolution", "run_protocol", "solve_value_iteration")


def __getattr__(name: str):
    if name in _LAZY_DP_PROTOCOL:
        from stack.maze import dp_protocol

        return getattr(dp_protocol, name)
    raise AttributeError(f"module 'stack.maze' has no attribute {name!r}")
