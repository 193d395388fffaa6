"""Random maze generator, goal paths and route measures (thesis §2.4, §2.3, §3.3.1).

The thesis trains on pools of 30 training and 10 test mazes "created using a random maze
generator" (§2.4). :func:`generate_maze` draws labyrinth-like boards: mostly axis-aligned capsule
walls (attached to a board edge, branching off another wall, or free-standing), holes placed beside
the route, and a start and goal whose position-only goal path (§2.3.1, §3.3.1: a grid search at
2 mm with walls inflated by the ball radius and holes inflated by their radius plus a margin) has
a length in ``[min_path_m, max_path_m]``. :func:`generate_pool` writes such a pool to disk.

Why the path-length bound: chapter 2's value iteration gets a 1000-sweep budget (§2.4); at
50 mm/s and 1/60 s a sweep carries the goal's value less than a millimetre, so a goal path must
stay well under ~0.6 m for the value to reach the start at all. The default maximum is 0.40 m
(the value front reaches the start after about half the budget), the default minimum 0.15 m keeps
the mazes from being trivial. See ``docs/maze_layouts.md``.

All randomness comes from ``np.random.default_rng(seed)``; the same configuration gives a
byte-identical JSON document.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

from planners.grid_search import distance_field, shortest_grid_path
from stack._files import write_text_atomic
from stack.errors import InvalidInputError, NoSolutionError
from stack.maze.geometry import MazeGeometry, OccupancyGrid
from stack.maze.layout import (
    DEFAULT_BALL_MASS_KG,
    DEFAULT_BALL_RADIUS_M,
    FORMAT_TAG,
    Goal,
    Maze,
    Wall,
    parse_maze,
)

__all__ = [
    "DIFFICULTIES",
    "HOLE_MARGIN_M",
    "POOL_FORMAT",
    "DifficultyProfile",
    "PROFILES",
    "GeneratorConfig",
    "GeneratedMaze",
    "MazeGenerationError",
    "GoalPath",
    "RouteMetrics",
    "goal_path",
    "passage_widths",
    "route_metrics",
    "generate_maze",
    "generate_maze_with_stats",
    "generate_pool",
]

DIFFICULTIES = ("easy", "medium", "hard")

#: Default extra clearance [m] kept from hole rims by the reachability check (holes are inflated
#: by their radius plus this margin). 3 mm: a route must leave the ball centre a few millimetres
#: of room beside every hole to be drivable under noise.
HOLE_MARGIN_M = 0.003

POOL_FORMAT = "stack-maze-pool/1"

_MM = 0.001


# ----------------------------------------------------------------------------- errors


class MazeGenerationError(NoSolutionError):
    """The generator used up ``max_attempts`` without an acceptable maze (CLI exit code 3).

    Attributes:
        attempts: how many mazes were drawn.
        rejections: rejection reason -> count.
    """

    def __init__(self, message: str, *, attempts: int, rejections: dict[str, int]) -> None:
        super().__init__(message)
        self.attempts = attempts
        self.rejections = dict(rejections)


# ----------------------------------------------------------------------------- configuration


@dataclass(frozen=True)
class DifficultyProfile:
    """Layout parameters of one difficulty (counts are inclusive ranges)."""

    walls: tuple[int, int]  # number of walls
    holes: tuple[int, int]  # number of holes
    wall_length_m: tuple[float, float]  # [m] wall segment lengths
    min_gap_m: float  # [m] two wall surfaces (edges included) either touch or are >= this apart
    hole_band_m: float  # [m] free band for the ball centre beside a hole, unless the hole seals a wall
    near_fraction: float  # fraction of holes placed right beside the route
    near_clearance_m: tuple[float, float]  # [m] rim distance of those holes from the grid route
    diagonal_fraction: float  # fraction of free-standing walls at 45 degrees


#: The three difficulties. Passages: easy >= 50 mm between wall surfaces (~4 ball diameters),
#: medium >= 40 mm, hard >= 32 mm (2.5 diameters). Hard mazes also put most holes 4-12 mm from the
#: route, but every hole leaves a free band of >= 7 mm for the ball centre or seals its wall.
PROFILES: dict[str, DifficultyProfile] = {
    "easy": DifficultyProfile(
        walls=(3, 5),
        holes=(3, 6),
        wall_length_m=(0.040, 0.110),
        min_gap_m=0.050,
        hole_band_m=0.016,
        near_fraction=0.3,
        near_clearance_m=(0.012, 0.030),
        diagonal_fraction=0.0,
    ),
    "medium": DifficultyProfile(
        walls=(5, 8),
        holes=(7, 11),
        wall_length_m=(0.040, 0.130),
        min_gap_m=0.040,
        hole_band_m=0.011,
        near_fraction=0.5,
        near_clearance_m=(0.007, 0.020),
        diagonal_fraction=0.1,
    ),
    "hard": DifficultyProfile(
        walls=(7, 11),
        holes=(11, 16),
        wall_length_m=(0.050, 0.150),
        min_gap_m=0.032,
        hole_band_m=0.007,
        near_fraction=0.7,
        near_clearance_m=(0.004, 0.012),
        diagonal_fraction=0.15,
    ),
}


@dataclass(frozen=True, kw_only=True)
class GeneratorConfig:
    """Parameters of :func:`generate_maze` (thesis §2.4). All lengths in metres.

    Attributes:
        seed: seed of ``np.random.default_rng`` (non-negative int).
        difficulty: ``"easy"``, ``"medium"`` or ``"hard"`` (:data:`PROFILES`): wall and hole
            counts, passage widths, how close holes come to the route.
        width_m, height_m: inner board size; default 289 x 184 mm as the thesis' mazes (§2.3).
        hole_radius_m: 7.5 mm (15 mm holes, a little wider than the 12.8 mm marble).
        wall_thickness_m: 5 mm, full width of the capsule walls.
        goal_radius_m: 10 mm goal disc.
        min_path_m, max_path_m: bounds on the goal-path length, default 0.15-0.40 m (the 0.40 m
            maximum follows from the 1000-sweep value-iteration budget, see the module doc).
        hole_margin_m: extra clearance from hole rims in the reachability check.
        resolution_m: grid resolution of the reachability check (2 mm as §3.3.1).
        start_goal_wall_clearance_m: start and goal centres keep this much beyond ball contact
            from walls and edges.
        start_goal_hole_clearance_m: hole rims keep at least this from the start and from the goal
            disc (3 ball radii), so the DP is not trivially lost at the start.
        max_attempts: mazes drawn before :class:`MazeGenerationError`.
    """

    seed: int = 0
    difficulty: str = "medium"
    width_m: float = 0.289
    height_m: float = 0.184
    hole_radius_m: float = 0.0075
    wall_thickness_m: float = 0.005
    goal_radius_m: float = 0.010
    min_path_m: float = 0.15
    max_path_m: float = 0.40
    hole_margin_m: float = HOLE_MARGIN_M
    resolution_m: float = 0.002
    start_goal_wall_clearance_m: float = 0.004
    start_goal_hole_clearance_m: float = 3 * DEFAULT_BALL_RADIUS_M
    max_attempts: int = 200

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise InvalidInputError("seed", "must be a non-negative integer", self.seed)
        if self.difficulty not in PROFILES:
            raise InvalidInputError("difficulty", f"must be one of {', '.join(DIFFICULTIES)}", self.difficulty)
        for name in ("width_m", "height_m", "hole_radius_m", "wall_thickness_m", "goal_radius_m", "resolution_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise InvalidInputError(name, "must be a positive number", value)
        for name in ("hole_margin_m", "start_goal_wall_clearance_m", "start_goal_hole_clearance_m", "min_path_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
                raise InvalidInputError(name, "must be a non-negative number", value)
        if not self.max_path_m >= self.min_path_m:
            raise InvalidInputError("max_path_m", f"must be >= min_path_m ({self.min_path_m:g})", self.max_path_m)
        if not self.hole_radius_m > DEFAULT_BALL_RADIUS_M:
            raise InvalidInputError(
                "hole_radius_m", f"must exceed the ball radius {DEFAULT_BALL_RADIUS_M:g} m", self.hole_radius_m
            )
        if min(self.width_m, self.height_m) < 4 * DEFAULT_BALL_RADIUS_M:
            raise InvalidInputError("width_m", "board too small for the ball", (self.width_m, self.height_m))
        if isinstance(self.max_attempts, bool) or not isinstance(self.max_attempts, int) or self.max_attempts < 1:
            raise InvalidInputError("max_attempts", "must be a positive integer", self.max_attempts)

    @property
    def profile(self) -> DifficultyProfile:
        return PROFILES[self.difficulty]


@dataclass(frozen=True)
class GeneratedMaze:
    """A maze from :func:`generate_maze_with_stats` with how it was found."""

    maze: Maze
    attempts: int  # mazes drawn, including the accepted one
    path_length_m: float  # [m] goal-path length (grid search, see :func:`goal_path`)
    rejections: dict[str, int] = field(default_factory=dict)  # reason -> count


# ----------------------------------------------------------------------------- goal path


@dataclass(frozen=True)
class GoalPath:
    """A position-only route from the start to the goal disc on an occupancy grid (§3.3.1).

    ``cells (M, 2)`` grid indices and ``points_m (M, 2)`` their centres, start first.
    """

    cells: np.ndarray
    points_m: np.ndarray
    length_m: float  # [m]
    grid: OccupancyGrid


def _goal_mask(grid: OccupancyGrid, maze: Maze) -> np.ndarray:
    nx, ny = grid.free.shape
    xs = grid.origin_m[0] + np.arange(nx) * grid.resolution_m
    ys = grid.origin_m[1] + np.arange(ny) * grid.resolution_m
    gx, gy = maze.goal.center_m
    inside = (xs[:, None] - gx) ** 2 + (ys[None, :] - gy) ** 2 <= maze.goal.radius_m**2
    inside[grid.cell_of(np.asarray(maze.goal.center_m))] = True
    return inside & grid.free


def _start_cell(grid: OccupancyGrid, start_m: tuple[float, float]) -> tuple[int, int] | None:
    """The start's cell, or the nearest free cell within two cells of the start."""
    cell = grid.cell_of(np.asarray(start_m))
    if grid.free[cell]:
        return cell
    best, best_d = None, np.inf
    nx, ny = grid.free.shape
    for di in range(-2, 3):
        for dj in range(-2, 3):
            i, j = cell[0] + di, cell[1] + dj
            if 0 <= i < nx and 0 <= j < ny and grid.free[i, j]:
                d = float(np.hypot(*(grid.center_of((i, j)) - np.asarray(start_m))))
                if d < best_d and d <= 2.0 * grid.resolution_m:
                    best, best_d = (i, j), d
    return best


def goal_path(
    maze: Maze,
    *,
    resolution_m: float = 0.002,
    hole_margin_m: float = HOLE_MARGIN_M,
    wall_margin_m: float = 0.0,
) -> GoalPath | None:
    """Shortest position-only path from ``maze.start_m`` to the goal disc, or ``None``.

    The grid (thesis §3.3.1, 2 mm) has walls and edges inflated by the ball radius plus
    ``wall_margin_m`` and holes by their radius plus ``hole_margin_m``; 8-connected, no corner
    cutting (:func:`planners.grid_search.shortest_grid_path`). Goal cells: free cells whose centre
    lies in the goal disc. ``None`` when the goal is unreachable.
    """
    grid = MazeGeometry(maze).occupancy_grid(
        resolution_m=resolution_m, wall_margin_m=wall_margin_m, hole_margin_m=hole_margin_m
    )
    goal_cells = _goal_mask(grid, maze)
    start = _start_cell(grid, maze.start_m)
    if start is None or not goal_cells.any():
        return None
    path = shortest_grid_path(grid.free, start, goal_cells, resolution_m=resolution_m)
    if path is None:
        return None
    points = grid.origin_m + path.cells.astype(np.float64) * resolution_m
    return GoalPath(cells=path.cells, points_m=points, length_m=path.length_m, grid=grid)


# ----------------------------------------------------------------------------- route measures


def _path_normals(points: np.ndarray, half_window: int = 3) -> np.ndarray:
    """Unit normals (M, 2) of a polyline, tangents from points ``i +- half_window``."""
    m = points.shape[0]
    if m < 2:
        return np.tile([[0.0, 1.0]], (m, 1))
    idx = np.arange(m)
    tangent = points[np.minimum(idx + half_window, m - 1)] - points[np.maximum(idx - half_window, 0)]
    norm = np.linalg.norm(tangent, axis=1, keepdims=True)
    tangent = np.where(norm > 0, tangent / np.maximum(norm, 1e-300), [[1.0, 0.0]])
    return np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)


def _ray_to_wall(geometry: MazeGeometry, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Distance [m] along each ray to the nearest wall surface or board edge (sphere tracing)."""
    t = np.zeros(origins.shape[0])
    active = np.ones(origins.shape[0], dtype=bool)
    for _ in range(400):
        if not active.any():
            break
        d, _ = geometry.closest_wall(origins[active] + t[active, None] * directions[active])
        t[active] += np.maximum(d, 0.0)
        done = d < 1e-6
        idx = np.flatnonzero(active)
        active[idx[done]] = False
    return t


def passage_widths(maze: Maze, points_m: np.ndarray) -> np.ndarray:
    """Free width [m] between wall surfaces (edges included) across a route, at every point.

    The width at a route point is the length of the chord through it perpendicular to the route
    (tangent over +-3 points), from wall surface to wall surface; holes do not count. Across a
    straight corridor this is the corridor width; any chord through a gap is at least the gap, so
    the minimum never understates the narrowest passage the route goes through.
    """
    points = np.asarray(points_m, dtype=np.float64).reshape(-1, 2)
    geometry = MazeGeometry(maze)
    normals = _path_normals(points)
    return _ray_to_wall(geometry, points, normals) + _ray_to_wall(geometry, points, -normals)


@dataclass(frozen=True)
class RouteMetrics:
    """Difficulty measures of a maze's route (see ``docs/maze_layouts.md``). Lengths in metres.

    Attributes:
        length_m: goal-path length (:func:`goal_path` with the given hole margin).
        narrowest_passage_m: minimum of :func:`passage_widths` along that path.
        bottleneck_gap_m: the narrowest wall-to-wall gap that *every* route must pass (holes
            ignored): twice the ball radius plus the largest clearance from walls and edges that a
            route can keep everywhere; quantised to the grid resolution.
        hole_bottleneck_m: the largest clearance from every hole rim that a route (walls at ball
            contact) can keep; how close the holes force the marble.
        min_hole_clearance_m: closest approach of the shortest path to a hole rim.
        holes_near_route: holes whose rim comes within ``near_route_m`` of the shortest path.
        holes: number of holes.
    """

    length_m: float
    narrowest_passage_m: float
    bottleneck_gap_m: float
    hole_bottleneck_m: float
    min_hole_clearance_m: float
    holes_near_route: int
    holes: int


def _connected(free: np.ndarray, start: tuple[int, int], goal: np.ndarray) -> bool:
    # 8-connected moves without corner cutting connect exactly the 4-connected components.
    if not free[start]:
        return False
    labels, _ = ndimage.label(free)
    return bool(np.any(labels[goal & free] == labels[start]))


def _max_threshold(clearance: np.ndarray, base: np.ndarray, start: tuple[int, int], goal: np.ndarray) -> float:
    """Largest c such that cells with ``base & (clearance >= c)`` connect start and goal."""
    values = np.unique(clearance[base & np.isfinite(clearance)])
    if values.size == 0 or not _connected(base, start, goal):
        return float("nan")
    lo, hi = 0, values.size - 1  # values[lo] always connects (it keeps every base cell)
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if _connected(base & (clearance >= values[mid]), start, goal):
            lo = mid
        else:
            hi = mid - 1
    return float(values[lo])


def route_metrics(
    maze: Maze,
    *,
    resolution_m: float = 0.001,
    hole_margin_m: float = HOLE_MARGIN_M,
    near_route_m: float = 0.020,
) -> RouteMetrics:
    """Measure a maze's route: length, narrowest passages, how close holes force the marble.

    Raises:
        InvalidInputError: (field ``maze``) when the goal is unreachable.
    """
    path = goal_path(maze, resolution_m=resolution_m, hole_margin_m=hole_margin_m)
    if path is None:
        raise InvalidInputError("maze", "the goal is not reachable from the start", maze.name)
    geometry = MazeGeometry(maze)
    widths = passage_widths(maze, path.points_m)

    grid = path.grid
    nx, ny = grid.free.shape
    xs = grid.origin_m[0] + np.arange(nx) * resolution_m
    ys = grid.origin_m[1] + np.arange(ny) * resolution_m
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    cells = np.stack([X.ravel(), Y.ravel()], axis=1)
    wall_cl = geometry.wall_clearance(cells).reshape(nx, ny)
    hole_d = geometry.closest_hole(cells)[0].reshape(nx, ny)
    start = tuple(int(v) for v in path.cells[0])
    goal_cells = _goal_mask(grid, maze)

    wall_margin = _max_threshold(wall_cl, wall_cl >= 0, start, goal_cells)
    hole_clear = _max_threshold(hole_d, (wall_cl >= 0) & (hole_d > 0), start, goal_cells)

    if maze.holes:
        rim = geometry.closest_hole(path.points_m)[0]
        holes = maze.holes_array
        d = np.linalg.norm(holes[:, None, 0:2] - path.points_m[None, :, :], axis=2).min(axis=1) - holes[:, 2]
        near = int(np.count_nonzero(d <= near_route_m))
        min_rim = float(rim.min())
    else:
        near, min_rim = 0, float("inf")
    return RouteMetrics(
        length_m=path.length_m,
        narrowest_passage_m=float(widths.min()),
        bottleneck_gap_m=2.0 * (maze.ball.radius_m + wall_margin),
        hole_bottleneck_m=hole_clear,
        min_hole_clearance_m=min_rim,
        holes_near_route=near,
        holes=len(maze.holes),
    )


# ----------------------------------------------------------------------------- sampling helpers


def _m(mm: float) -> float:
    """Millimetres (snapped to the 1 mm grid of generated layouts) to metres, JSON-clean."""
    return round(float(mm) * _MM, 6)


def _segment_segment_distance(p1: np.ndarray, p2: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> float:
    def cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    d1, d2 = cross(q1, q2, p1), cross(q1, q2, p2)
    d3, d4 = cross(p1, p2, q1), cross(p1, p2, q2)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 != 0 and d2 != 0 and d3 != 0 and d4 != 0:
        return 0.0

    def point_seg(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
        ab = b - a
        den = float(ab @ ab)
        u = 0.0 if den == 0 else min(max(float((p - a) @ ab) / den, 0.0), 1.0)
        return float(np.hypot(*(p - (a + u * ab))))

    return min(point_seg(p1, q1, q2), point_seg(p2, q1, q2), point_seg(q1, p1, p2), point_seg(q2, p1, p2))


class _Sampler:
    """One maze draw. Works in millimetres internally, integers for wall and hole coordinates."""

    def __init__(self, config: GeneratorConfig, rng: np.random.Generator) -> None:
        self.c = config
        self.p = config.profile
        self.rng = rng
        self.W = config.width_m / _MM
        self.H = config.height_m / _MM
        self.t = config.wall_thickness_m / _MM
        self.r = DEFAULT_BALL_RADIUS_M / _MM
        self.rh = config.hole_radius_m / _MM
        self.gap = self.p.min_gap_m / _MM

    # ---------------------------------------------------------------- walls
    def _edge_gaps(self, a: np.ndarray, b: np.ndarray) -> list[float]:
        """Surface distance of a wall to each of the four board edges [mm]."""
        h = 0.5 * self.t
        return [
            min(a[0], b[0]) - h,
            self.W - max(a[0], b[0]) - h,
            min(a[1], b[1]) - h,
            self.H - max(a[1], b[1]) - h,
        ]

    def _wall_ok(self, a: np.ndarray, b: np.ndarray, walls: list[tuple[np.ndarray, np.ndarray]]) -> bool:
        if float(np.hypot(*(b - a))) < 10.0:
            return False
        direction = (b - a) / float(np.hypot(*(b - a)))
        # Touching (surface distance <= 0) or at least one passage width apart: no slivers. Parallel
        # walls may not touch (no doubled walls, no walls lying along an edge).
        for k, d in enumerate(self._edge_gaps(a, b)):
            along_edge = abs(direction[0 if k < 2 else 1]) < 1e-9
            if (0.0 < d < self.gap) or (along_edge and d <= 0.0):
                return False
        for qa, qb in walls:
            d = _segment_segment_distance(a, b, qa, qb) - self.t
            if 0.0 < d < self.gap:
                return False
            if d <= 0.0:
                other = (qb - qa) / max(float(np.hypot(*(qb - qa))), 1e-12)
                if abs(float(direction[0] * other[1] - direction[1] * other[0])) < 0.1:
                    return False
        return True

    def _wall_candidate(self, walls: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
        rng = self.rng
        length = rng.uniform(*self.p.wall_length_m) / _MM
        kind = rng.random()
        axis_walls = [w for w in walls if w[0][0] == w[1][0] or w[0][1] == w[1][1]]
        if kind < 0.45 or not walls:  # attached to an edge, perpendicular to it
            edge = int(rng.integers(4))
            if edge < 2:  # bottom / top: vertical wall
                x = float(rng.integers(0, int(self.W) + 1))
                y0 = 0.0 if edge == 0 else self.H
                y1 = y0 + length if edge == 0 else y0 - length
                a, b = np.array([x, y0]), np.array([x, y1])
            else:  # left / right: horizontal wall
                y = float(rng.integers(0, int(self.H) + 1))
                x0 = 0.0 if edge == 2 else self.W
                x1 = x0 + length if edge == 2 else x0 - length
                a, b = np.array([x0, y]), np.array([x1, y])
        elif kind < 0.70 and axis_walls:  # branching off an existing wall
            qa, qb = axis_walls[int(rng.integers(len(axis_walls)))]
            u = rng.random()
            base = np.round(qa + u * (qb - qa))
            vertical_parent = qa[0] == qb[0]
            sign = 1.0 if rng.random() < 0.5 else -1.0
            step = np.array([sign * length, 0.0]) if vertical_parent else np.array([0.0, sign * length])
            a, b = base, base + step
        else:  # free-standing
            centre = np.array([rng.uniform(0, self.W), rng.uniform(0, self.H)])
            if rng.random() < self.p.diagonal_fraction:
                angle = np.pi / 4 if rng.random() < 0.5 else 3 * np.pi / 4
            else:
                angle = 0.0 if rng.random() < 0.5 else np.pi / 2
            half = 0.5 * length * np.array([np.cos(angle), np.sin(angle)])
            a, b = centre - half, centre + half
        a = np.clip(np.round(a), [0, 0], [np.floor(self.W), np.floor(self.H)])
        b = np.clip(np.round(b), [0, 0], [np.floor(self.W), np.floor(self.H)])
        return a, b

    def walls(self) -> list[tuple[np.ndarray, np.ndarray]]:
        n = int(self.rng.integers(self.p.walls[0], self.p.walls[1] + 1))
        walls: list[tuple[np.ndarray, np.ndarray]] = []
        for _ in range(n):
            for _try in range(40):
                a, b = self._wall_candidate(walls)
                if self._wall_ok(a, b, walls):
                    walls.append((a, b))
                    break
        return walls

    # ---------------------------------------------------------------- holes
    def _hole_ok(
        self,
        centre: np.ndarray,
        holes: list[np.ndarray],
        walls: list[tuple[np.ndarray, np.ndarray]],
        keep_clear: np.ndarray,
        start: np.ndarray,
        goal: np.ndarray,
    ) -> bool:
        c, r, rh, band = self.c, self.r, self.rh, self.p.hole_band_m / _MM
        # Hole-to-wall gaps (edges included): the hole rim stays off the wall and either seals it
        # (gap < ball radius: no ball centre fits between) or leaves a band for the ball centre.
        gaps = [centre[0] - rh, self.W - centre[0] - rh, centre[1] - rh, self.H - centre[1] - rh]
        for qa, qb in walls:
            ab = qb - qa
            u = min(max(float((centre - qa) @ ab) / max(float(ab @ ab), 1e-12), 0.0), 1.0)
            gaps.append(float(np.hypot(*(centre - (qa + u * ab)))) - 0.5 * self.t - rh)
        for gap in gaps:
            if gap < 1.0 or (r <= gap < r + band):
                return False
        for other in holes:
            if float(np.hypot(*(centre - other))) - 2 * rh < band:
                return False
        sg = c.start_goal_hole_clearance_m / _MM
        if float(np.hypot(*(centre - start))) - rh < sg:
            return False
        if float(np.hypot(*(centre - goal))) - rh < max(sg, c.goal_radius_m / _MM + r):
            return False
        # Keep the wall-only route free: the final goal path is then the same length.
        if keep_clear.size:
            d = np.sqrt(np.min(np.sum((keep_clear - centre) ** 2, axis=1)))
            if d - rh < c.hole_margin_m / _MM + 1.0:
                return False
        return True

    def holes(
        self,
        walls: list[tuple[np.ndarray, np.ndarray]],
        route_mm: np.ndarray,
        start: np.ndarray,
        goal: np.ndarray,
    ) -> list[np.ndarray]:
        rng, p = self.rng, self.p
        n = int(rng.integers(p.holes[0], p.holes[1] + 1))
        normals = _path_normals(route_mm)
        holes: list[np.ndarray] = []
        for _ in range(n):
            for _try in range(60):
                if rng.random() < p.near_fraction and route_mm.shape[0] > 2:
                    k = int(rng.integers(route_mm.shape[0]))
                    side = 1.0 if rng.random() < 0.5 else -1.0
                    offset = self.rh + rng.uniform(*p.near_clearance_m) / _MM
                    centre = route_mm[k] + side * offset * normals[k]
                else:
                    centre = np.array([rng.uniform(0, self.W), rng.uniform(0, self.H)])
                centre = np.round(centre)
                if self._hole_ok(centre, holes, walls, route_mm, start, goal):
                    holes.append(centre)
                    break
        return holes


def _document(
    config: GeneratorConfig,
    name: str,
    walls: list[tuple[np.ndarray, np.ndarray]],
    holes: list[np.ndarray],
    start_m: tuple[float, float],
    goal_m: tuple[float, float],
) -> dict[str, Any]:
    return {
        "format": FORMAT_TAG,
        "name": name,
        "board": {"width": config.width_m, "height": config.height_m},
        "ball": {"radius": DEFAULT_BALL_RADIUS_M, "mass": DEFAULT_BALL_MASS_KG},
        "walls": [
            {"from": [_m(a[0]), _m(a[1])], "to": [_m(b[0]), _m(b[1])], "thickness": config.wall_thickness_m}
            for a, b in walls
        ],
        "holes": [{"center": [_m(h[0]), _m(h[1])], "radius": config.hole_radius_m} for h in holes],
        "start": list(start_m),
        "goal": {"center": list(goal_m), "radius": config.goal_radius_m},
    }


# ----------------------------------------------------------------------------- generator


def generate_maze_with_stats(config: GeneratorConfig, *, name: str | None = None) -> GeneratedMaze:
    """Like :func:`generate_maze`, also returning the attempts used and the rejection reasons."""
    if not isinstance(config, GeneratorConfig):
        raise InvalidInputError("config", "must be a GeneratorConfig", type(config).__name__)
    name = name if name is not None else f"generated_{config.difficulty}_{config.seed}"
    if not isinstance(name, str) or not name.strip():
        raise InvalidInputError("name", "must be a non-empty string", name)
    rng = np.random.default_rng(int(config.seed))
    sampler = _Sampler(config, rng)
    res = config.resolution_m
    rejections: dict[str, int] = {}

    def reject(reason: str) -> None:
        rejections[reason] = rejections.get(reason, 0) + 1

    for attempt in range(1, config.max_attempts + 1):
        walls = sampler.walls()
        bare = Maze(
            name=name,
            width_m=config.width_m,
            height_m=config.height_m,
            walls=tuple(
                Wall(start_m=(_m(a[0]), _m(a[1])), end_m=(_m(b[0]), _m(b[1])), thickness_m=config.wall_thickness_m)
                for a, b in walls
            ),
            holes=(),
            start_m=(0.0, 0.0),
            goal=Goal(center_m=(0.0, 0.0), radius_m=config.goal_radius_m),
        )
        geometry = MazeGeometry(bare)
        grid = geometry.occupancy_grid(resolution_m=res, hole_margin_m=config.hole_margin_m)
        nx, ny = grid.free.shape
        xs, ys = np.arange(nx) * res, np.arange(ny) * res
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        clearance = geometry.wall_clearance(np.stack([X.ravel(), Y.ravel()], axis=1)).reshape(nx, ny)
        roomy = grid.free & (clearance >= config.start_goal_wall_clearance_m)
        candidates = np.argwhere(roomy)
        if candidates.shape[0] == 0:
            reject("no room for the goal")
            continue
        gi, gj = candidates[int(rng.integers(candidates.shape[0]))]
        goal_xy = (round(float(xs[gi]), 6), round(float(ys[gj]), 6))
        goal_cells = (X - goal_xy[0]) ** 2 + (Y - goal_xy[1]) ** 2 <= config.goal_radius_m**2
        goal_cells[gi, gj] = True
        field_m = distance_field(grid.free, goal_cells & grid.free, resolution_m=res)
        starts = np.argwhere(roomy & (field_m >= config.min_path_m) & (field_m <= config.max_path_m))
        if starts.shape[0] == 0:
            reject("no start at a goal-path length in bounds")
            continue
        # Aim at a length drawn uniformly from the bounds (a uniform start cell would favour short
        # paths): pick among the starts within 5 mm of the closest achievable length.
        target_m = rng.uniform(config.min_path_m, config.max_path_m)
        miss = np.abs(field_m[starts[:, 0], starts[:, 1]] - target_m)
        near_target = starts[miss <= miss.min() + 0.005]
        si, sj = near_target[int(rng.integers(near_target.shape[0]))]
        start_xy = (round(float(xs[si]), 6), round(float(ys[sj]), 6))
        route = shortest_grid_path(grid.free, (int(si), int(sj)), goal_cells & grid.free, resolution_m=res)
        if route is None:  # cannot happen: the start was picked from finite distances
            reject("goal unreachable")
            continue
        route_mm = route.cells.astype(np.float64) * (res / _MM)
        holes = sampler.holes(walls, route_mm, np.array(start_xy) / _MM, np.array(goal_xy) / _MM)
        if len(holes) < config.profile.holes[0]:
            reject("too few holes placed")
            continue
        document = _document(config, name, walls, holes, start_xy, goal_xy)
        try:
            maze = parse_maze(document, source=f"generator seed {config.seed}")
        except InvalidInputError:
            reject("layout invalid")
            continue
        path = goal_path(maze, resolution_m=res, hole_margin_m=config.hole_margin_m)
        if path is None:
            reject("goal unreachable")
            continue
        if not (config.min_path_m <= path.length_m <= config.max_path_m):
            reject("goal-path length out of bounds")
            continue
        return GeneratedMaze(maze=maze, attempts=attempt, path_length_m=path.length_m, rejections=rejections)

    reasons = ", ".join(f"{k}: {v}" for k, v in sorted(rejections.items(), key=lambda kv: -kv[1]))
    raise MazeGenerationError(
        f"no acceptable {config.difficulty} maze in {config.max_attempts} attempts (seed {config.seed}, "
        f"goal path {config.min_path_m:g}-{config.max_path_m:g} m; rejections: {reasons})",
        attempts=config.max_attempts,
        rejections=rejections,
    )


def generate_maze(config: GeneratorConfig, *, name: str | None = None) -> Maze:
    """Draw a random maze (thesis §2.4) by rejection sampling.

    Each attempt draws walls (edge-attached, branching or free-standing capsules, axis-aligned
    except a few 45-degree ones; wall surfaces touch or leave >= the difficulty's passage width),
    a goal, a start whose wall-only goal path lies in ``[min_path_m, max_path_m]``, then holes
    beside that route (they keep it free, leave a ball-centre band or seal against a wall, and
    stay clear of start and goal). It is accepted when (a) :func:`parse_maze` accepts it, (b) the
    goal is reachable (:func:`goal_path`) and (c) the path length is within bounds.

    ``name`` defaults to ``generated_<difficulty>_<seed>``.

    Raises:
        InvalidInputError: a bad ``config`` or ``name``.
        MazeGenerationError: ``max_attempts`` drawn without success.
    """
    return generate_maze_with_stats(config, name=name).maze


# ----------------------------------------------------------------------------- pools

_POOL_FILE = re.compile(r"^(train|test)_\d+\.json$")


def _child_seed(seq: np.random.SeedSequence) -> int:
    return int(seq.generate_state(1, dtype=np.uint64)[0])


def generate_pool(
    *,
    seed: int,
    out_dir: str | Path,
    train: int = 30,
    test: int = 10,
    difficulty: str = "medium",
    overwrite: bool = False,
    config: GeneratorConfig | None = None,
) -> list[Path]:
    """Write a pool of training and test mazes (thesis §2.4: 30 + 10) to ``out_dir``.

    Files: ``train_00.json`` ... and ``test_00.json`` ... (maze names ``pool<seed>_train_00`` ...)
    and a manifest ``pool.json`` (seed, counts, difficulty, generator settings, and per maze its
    file, name, seed, hole count and goal-path length). Maze seeds come from
    ``np.random.SeedSequence(seed).spawn(2)`` (train, test) each spawned per maze, so the test
    mazes do not depend on the number of training mazes. ``config`` (optional) supplies the other
    generator settings; its ``seed`` and ``difficulty`` are replaced.

    ``out_dir`` may be missing, empty, or already hold this very pool (nothing is rewritten);
    anything else is refused unless ``overwrite=True``, which rewrites the pool files and removes
    stale ``train_*.json`` / ``test_*.json`` (other files are left alone).

    Returns the maze file paths, training first.

    Raises:
        InvalidInputError: bad counts, seed or difficulty, or a non-empty ``out_dir`` with
            different content and ``overwrite=False``.
        MazeGenerationError: a maze could not be generated.
    """
    for name_, value in (("train", train), ("test", test)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise InvalidInputError(name_, "must be a non-negative integer", value)
    if train + test == 0:
        raise InvalidInputError("train", "the pool must hold at least one maze", train)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InvalidInputError("seed", "must be a non-negative integer", seed)
    base = config if config is not None else GeneratorConfig(difficulty=difficulty)
    base = GeneratorConfig(**{**asdict(base), "seed": 0, "difficulty": difficulty})
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InvalidInputError("out_dir", "exists and is not a directory", str(out_dir))

    train_seq, test_seq = np.random.SeedSequence(int(seed)).spawn(2)
    plan = [("train", i, s) for i, s in enumerate(train_seq.spawn(train))]
    plan += [("test", i, s) for i, s in enumerate(test_seq.spawn(test))]
    width = max(2, len(str(max(train, test) - 1)))

    files: dict[str, str] = {}
    entries = []
    for pool, index, seq in plan:
        maze_seed = _child_seed(seq)
        cfg = GeneratorConfig(**{**asdict(base), "seed": maze_seed})
        stem = f"{pool}_{index:0{width}d}"
        result = generate_maze_with_stats(cfg, name=f"pool{seed}_{stem}")
        files[f"{stem}.json"] = result.maze.to_json()
        entries.append(
            {
                "file": f"{stem}.json",
                "name": result.maze.name,
                "pool": pool,
                "index": index,
                "seed": maze_seed,
                "walls": len(result.maze.walls),
                "holes": len(result.maze.holes),
                "path_length_m": round(result.path_length_m, 6),
                "attempts": result.attempts,
                "content_hash": result.maze.content_hash(),
            }
        )
    settings = {k: v for k, v in asdict(base).items() if k not in ("seed", "difficulty")}
    manifest = {
        "format": POOL_FORMAT,
        "seed": int(seed),
        "difficulty": difficulty,
        "train": train,
        "test": test,
        "generator": settings,
        "mazes": entries,
    }
    files["pool.json"] = json.dumps(manifest, indent=2) + "\n"

    existing = sorted(p.name for p in out_dir.iterdir()) if out_dir.is_dir() else []
    if existing:
        same = set(existing) == set(files) and all(
            (out_dir / n).is_file() and (out_dir / n).read_text(encoding="utf-8") == text for n, text in files.items()
        )
        if same:
            return [out_dir / e["file"] for e in entries]
        if not overwrite:
            raise InvalidInputError(
                "out_dir",
                "is not empty and holds something other than this pool; refusing to overwrite it "
                "(overwrite=True, or --overwrite on the command line, replaces it)",
                str(out_dir),
            )
        for n in existing:
            if (_POOL_FILE.match(n) or n == "pool.json") and n not in files and (out_dir / n).is_file():
                (out_dir / n).unlink()
    out_dir.mkdir(parents=True, exist_ok=True)
    for n, text in files.items():
        write_text_atomic(out_dir / n, text)
    return [out_dir / e["file"] for e in entries]
