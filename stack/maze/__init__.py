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
]
