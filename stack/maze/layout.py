"""Maze layouts and the ``stack-maze/1`` JSON format (thesis §1.2.1, §3.3.2).

Coordinates are metres, origin at the lower-left inner corner of the board, x right, y up.
The four board edges are implicit walls. A wall is a capsule: a segment whose ``thickness``
is its full width, with rounded ends. See ``docs/maze_format.md``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from stack._files import write_text_atomic
from stack._jsondoc import DocumentContext, canonical_sha256, json_type, read_json_file
from stack.errors import MazeFormatError

__all__ = [
    "FORMAT_TAG",
    "Ball",
    "Wall",
    "Hole",
    "Goal",
    "Maze",
    "parse_maze",
    "load_maze",
    "save_maze",
    "maze_to_dict",
]

FORMAT_TAG = "stack-maze/1"

DEFAULT_BALL_RADIUS_M = 0.0064  # [m] thesis-era marble, 12.8 mm diameter
DEFAULT_BALL_MASS_KG = 0.0084  # [kg] thesis §2.3


@dataclass(frozen=True)
class Ball:
    """The marble."""

    radius_m: float = DEFAULT_BALL_RADIUS_M  # [m]
    mass_kg: float = DEFAULT_BALL_MASS_KG  # [kg]


@dataclass(frozen=True)
class Wall:
    """A capsule wall: segment ``start_m``-``end_m`` of full width ``thickness_m``."""

    start_m: tuple[float, float]  # [m]
    end_m: tuple[float, float]  # [m]
    thickness_m: float  # [m] full width

    @property
    def half_thickness_m(self) -> float:
        return 0.5 * self.thickness_m


@dataclass(frozen=True)
class Hole:
    """A hole; the ball is lost when its centre comes within ``radius_m`` of ``center_m``."""

    center_m: tuple[float, float]  # [m]
    radius_m: float  # [m]


@dataclass(frozen=True)
class Goal:
    """The goal disc; reached when the ball centre is within ``radius_m`` of ``center_m``."""

    center_m: tuple[float, float]  # [m]
    radius_m: float  # [m]


@dataclass(frozen=True)
class Maze:
    """A validated maze layout. Build it with :func:`parse_maze` or :func:`load_maze`."""

    name: str
    width_m: float  # [m] inner board width (x)
    height_m: float  # [m] inner board height (y)
    walls: tuple[Wall, ...]
    holes: tuple[Hole, ...]
    start_m: tuple[float, float]  # [m] ball centre at the start
    goal: Goal
    ball: Ball = field(default_factory=Ball)

    # ----------------------------------------------------------------- arrays
    @property
    def walls_array(self) -> np.ndarray:
        """Listed walls as ``(K, 5)``: ``ax, ay, bx, by, half_thickness`` [m]."""
        if not self.walls:
            return np.zeros((0, 5))
        return np.array(
            [(*w.start_m, *w.end_m, w.half_thickness_m) for w in self.walls], dtype=np.float64
        )

    @property
    def holes_array(self) -> np.ndarray:
        """Holes as ``(H, 3)``: ``cx, cy, radius`` [m]."""
        if not self.holes:
            return np.zeros((0, 3))
        return np.array([(*h.center_m, h.radius_m) for h in self.holes], dtype=np.float64)

    @property
    def goal_array(self) -> np.ndarray:
        """Goal as ``(3,)``: ``cx, cy, radius`` [m]."""
        return np.array([*self.goal.center_m, self.goal.radius_m], dtype=np.float64)

    @property
    def start_state(self) -> np.ndarray:
        """The start as a state ``(x, y, dx, dy)`` at rest [m, m/s]."""
        return np.array([self.start_m[0], self.start_m[1], 0.0, 0.0])

    # --------------------------------------------------------------- identity
    def to_dict(self) -> dict[str, Any]:
        return maze_to_dict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2) + "\n"

    def content_hash(self) -> str:
        """SHA-256 of the canonical JSON of the layout (independent of file formatting)."""
        return canonical_sha256(self.to_dict())

    def summary(self) -> str:
        return f"{self.name} ({len(self.walls)} walls, {len(self.holes)} holes)"


# --------------------------------------------------------------------------- parsing

_TOP_REQUIRED = ("format", "name", "board", "walls", "holes", "start", "goal")
_TOP_ALLOWED = set(_TOP_REQUIRED) | {"ball"}


class _Ctx(DocumentContext):
    def __init__(self, source: str) -> None:
        super().__init__(MazeFormatError, source)


def _require_mapping(ctx: _Ctx, value: Any, name: str) -> Mapping[str, Any]:
    return ctx.mapping(value, name)


def _check_keys(
    ctx: _Ctx, obj: Mapping[str, Any], name: str, required: tuple[str, ...], allowed: set[str]
) -> None:
    ctx.keys(obj, name, required, allowed)


def _number(ctx: _Ctx, value: Any, name: str, *, positive: bool = False) -> float:
    number = ctx.number(value, name)
    if positive and not number > 0.0:
        raise ctx.fail(name, "must be positive", value)
    return number


def _point(ctx: _Ctx, value: Any, name: str) -> tuple[float, float]:
    return ctx.pair(value, name, "a list of two numbers [x, y]")


_json_type = json_type


def parse_maze(document: Any, *, source: str = "") -> Maze:
    """Validate a decoded ``stack-maze/1`` document and return the :class:`Maze`.

    Raises:
        MazeFormatError: naming the offending field and the reason.
    """
    ctx = _Ctx(source)
    doc = _require_mapping(ctx, document, "document")
    _check_keys(ctx, doc, "", _TOP_REQUIRED, _TOP_ALLOWED)

    if doc["format"] != FORMAT_TAG:
        raise ctx.fail("format", f"must be {FORMAT_TAG!r}", doc["format"])
    name = doc["name"]
    if not isinstance(name, str) or not name.strip():
        raise ctx.fail("name", "must be a non-empty string", name)

    board = _require_mapping(ctx, doc["board"], "board")
    _check_keys(ctx, board, "board", ("width", "height"), {"width", "height"})
    width = _number(ctx, board["width"], "board.width", positive=True)
    height = _number(ctx, board["height"], "board.height", positive=True)

    ball = Ball()
    if "ball" in doc:
        ball_doc = _require_mapping(ctx, doc["ball"], "ball")
        _check_keys(ctx, ball_doc, "ball", (), {"radius", "mass"})
        ball = Ball(
            radius_m=_number(ctx, ball_doc.get("radius", DEFAULT_BALL_RADIUS_M), "ball.radius", positive=True),
            mass_kg=_number(ctx, ball_doc.get("mass", DEFAULT_BALL_MASS_KG), "ball.mass", positive=True),
        )
        if 2.0 * ball.radius_m >= min(width, height):
            raise ctx.fail("ball.radius", "ball does not fit on the board", ball_doc.get("radius"))

    def inside_board(p: tuple[float, float], name_: str) -> None:
        if not (0.0 <= p[0] <= width and 0.0 <= p[1] <= height):
            raise ctx.fail(name_, f"must lie on the board [0, {width:g}] x [0, {height:g}]", list(p))

    if not isinstance(doc["walls"], list):
        raise ctx.fail("walls", f"must be a list, not {_json_type(doc['walls'])}", doc["walls"])
    walls = []
    for i, wall_doc in enumerate(doc["walls"]):
        where = f"walls[{i}]"
        wall_doc = _require_mapping(ctx, wall_doc, where)
        _check_keys(ctx, wall_doc, where, ("from", "to", "thickness"), {"from", "to", "thickness"})
        a = _point(ctx, wall_doc["from"], f"{where}.from")
        b = _point(ctx, wall_doc["to"], f"{where}.to")
        inside_board(a, f"{where}.from")
        inside_board(b, f"{where}.to")
        thickness = _number(ctx, wall_doc["thickness"], f"{where}.thickness", positive=True)
        walls.append(Wall(start_m=a, end_m=b, thickness_m=thickness))

    if not isinstance(doc["holes"], list):
        raise ctx.fail("holes", f"must be a list, not {_json_type(doc['holes'])}", doc["holes"])
    holes = []
    for i, hole_doc in enumerate(doc["holes"]):
        where = f"holes[{i}]"
        hole_doc = _require_mapping(ctx, hole_doc, where)
        _check_keys(ctx, hole_doc, where, ("center", "radius"), {"center", "radius"})
        c = _point(ctx, hole_doc["center"], f"{where}.center")
        inside_board(c, f"{where}.center")
        r = _number(ctx, hole_doc["radius"], f"{where}.radius", positive=True)
        holes.append(Hole(center_m=c, radius_m=r))

    start = _point(ctx, doc["start"], "start")
    inside_board(start, "start")

    goal_doc = _require_mapping(ctx, doc["goal"], "goal")
    _check_keys(ctx, goal_doc, "goal", ("center", "radius"), {"center", "radius"})
    goal_center = _point(ctx, goal_doc["center"], "goal.center")
    inside_board(goal_center, "goal.center")
    goal = Goal(center_m=goal_center, radius_m=_number(ctx, goal_doc["radius"], "goal.radius", positive=True))

    maze = Maze(
        name=name,
        width_m=width,
        height_m=height,
        walls=tuple(walls),
        holes=tuple(holes),
        start_m=start,
        goal=goal,
        ball=ball,
    )

    # Imported here: geometry depends on this module's dataclasses.
    from stack.maze.geometry import MazeGeometry

    geometry = MazeGeometry(maze)
    _check_legal(ctx, geometry, start, "start", "the start")
    _check_legal(ctx, geometry, goal_center, "goal.center", "the goal centre")
    return maze


def _check_legal(ctx: _Ctx, geometry: Any, p: tuple[float, float], name: str, what: str) -> None:
    point = np.asarray([p], dtype=np.float64)
    clearance = float(geometry.wall_clearance(point)[0])
    if clearance < 0.0:
        raise ctx.fail(
            name,
            f"{what} is not a legal ball position: its centre is {(-clearance) * 1000:.2f} mm "
            f"closer than one ball radius to a wall or board edge",
            list(p),
        )
    hole = int(geometry.hole_containing(point)[0])
    if hole >= 0:
        raise ctx.fail(name, f"{what} is inside holes[{hole}]", list(p))


def load_maze(path: str | Path) -> Maze:
    """Read and validate a ``stack-maze/1`` file.

    Raises:
        MazeFormatError: unreadable file, invalid JSON or an invalid field.
    """
    document, source = read_json_file(path, MazeFormatError, "a maze file")
    return parse_maze(document, source=source)


def maze_to_dict(maze: Maze) -> dict[str, Any]:
    """The ``stack-maze/1`` document of a maze."""
    return {
        "format": FORMAT_TAG,
        "name": maze.name,
        "board": {"width": maze.width_m, "height": maze.height_m},
        "ball": {"radius": maze.ball.radius_m, "mass": maze.ball.mass_kg},
        "walls": [
            {"from": list(w.start_m), "to": list(w.end_m), "thickness": w.thickness_m} for w in maze.walls
        ],
        "holes": [{"center": list(h.center_m), "radius": h.radius_m} for h in maze.holes],
        "start": list(maze.start_m),
        "goal": {"center": list(maze.goal.center_m), "radius": maze.goal.radius_m},
    }


def save_maze(maze: Maze, path: str | Path) -> Path:
    """Write a maze as ``stack-maze/1`` JSON (atomically: temp file then rename)."""
    return write_text_atomic(path, maze.to_json())
