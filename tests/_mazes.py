"""Small synthetic mazes shared by the DP tests (imported as ``from _mazes import tiny_maze``)."""

from __future__ import annotations

from stack.maze.layout import Maze, parse_maze


def tiny_maze(*, goal=((0.05, 0.03), 0.008), holes=(((0.04, 0.01), 0.005),),
              walls=(((0.03, 0.0), (0.03, 0.018), 0.004),)) -> Maze:
    """A 60 x 40 mm board: one wall stub, one hole, the goal in the upper right, start lower left."""
    return parse_maze(
        {
            "format": "stack-maze/1",
            "name": "tiny",
            "board": {"width": 0.06, "height": 0.04},
            "ball": {"radius": 0.004, "mass": 0.0084},
            "walls": [{"from": list(a), "to": list(b), "thickness": t} for a, b, t in walls],
            "holes": [{"center": list(c), "radius": r} for c, r in holes],
            "start": [0.01, 0.01],
            "goal": {"center": list(goal[0]), "radius": goal[1]},
        }
    )
