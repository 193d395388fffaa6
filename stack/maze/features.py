"""Local state descriptions of the marble maze (thesis §2.3.1 and §2.5; issue 4 §2).

A local description maps a global state ``(x, y, dx, dy)`` [m, m/s] to features "as seen from
the marble" that do not depend on where on which board the marble is, so that a policy expressed
in them transfers to other mazes (thesis §2.1, fig. 2.1). Two descriptions, registered by name:

- ``"velocity"`` (:class:`VelocityAlignedDescription`, the default, §2.3.1): the scalar speed,
  then the unit direction along the path to the goal, the (squashed) vector to the closest wall
  and the (squashed) vector to the closest hole, each as ``(forward, right)`` components in the
  frame of the direction of motion: 7 features, the layout of the thesis' two worked examples.
- ``"quadrant"`` (:class:`GoalQuadrantDescription`, §2.5): the frame is aligned with the path to
  the goal; the velocity in that frame, then for each of the four 90° quadrants (front, left,
  right, rear) the squashed distance to the closest wall and to the closest hole not behind a
  wall: 10 features (9 without the perpendicular velocity).

Frames (both descriptions): a local frame is two orthonormal axes given in board coordinates,
``forward`` and ``right = (forward_y, -forward_x)`` (``forward`` turned by -90° on the y-up
board). A vector ``w`` has local components ``(w . forward, w . right)``; positive second
components are to the *right*, as in the thesis' examples (§2.3.1: "the hole vector is pointing
ahead, slightly to the right ... (.66, .34)"). Forces are relativised the same way
(:meth:`LocalDescription.to_local`) and mapped back (:meth:`LocalDescription.to_global`,
:meth:`LocalDescription.to_global_actions` to the nearest discrete action).

Distances are "distances to contact": for a wall, the gap between the marble's surface and the
wall's surface (centre distance to the wall surface minus the ball radius); for a hole, the
distance from the marble's centre to the hole's rim (the marble falls in when it reaches 0).
Both are squashed by the logistic function ``1 / (1 + exp(-(d - offset) / scale))`` (< 1, thesis:
"normalized to be at most length 1 by applying the logistic function").

Everything is vectorised over N states; the position-dependent part (goal direction, walls,
holes, quadrants) is computed once per distinct position, so the 487,134 nodes of the DP grid
(only 6,014 distinct positions) take well under a second. See ``docs/features.md``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar, Mapping

import numpy as np
from scipy import ndimage
from scipy.special import expit

from stack.errors import InvalidInputError
from stack.maze.geometry import MazeGeometry, segment_distance
from stack.maze.layout import Maze
from stack.maze.planning import goal_distance_field

__all__ = [
    "FeatureConfig",
    "GoalDirectionField",
    "LocalDescription",
    "VelocityAlignedDescription",
    "GoalQuadrantDescription",
    "DESCRIPTIONS",
    "make_description",
    "squash_distance",
    "nearest_action",
    "QUADRANTS",
]

#: Quadrant order of :class:`GoalQuadrantDescription` (thesis §2.5: "towards the path to the
#: goal, 90 degrees to the left, to the right and to the rear").
QUADRANTS = ("front", "left", "right", "rear")

_MOVES = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))
_CHUNK = 4096  # positions per chunk of the (positions x walls) geometric arrays


def _positive(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise InvalidInputError(name, "must be a positive finite number", value)


@dataclass(frozen=True, kw_only=True)
class FeatureConfig:
    """Parameters of the local state descriptions (``docs/features.md``).

    Attributes:
        squash_offset_m: distance [m] at which the logistic squash is 0.5 (5 mm: a wall or hole
            closer than this is "near"; the squash is steepest there).
        squash_scale_m: scale [m] of the logistic squash (10 mm: 0.38 at contact, 0.62 at 10 mm,
            0.82 at 20 mm, 0.95 at 35 mm, so the range of distances that matter inside a
            maze's passages is spread over most of (0, 1)).
        rest_speed_m_s: below this speed [m/s] the marble counts as at rest and the
            velocity-aligned frame takes the goal direction as ``forward`` (1 mm/s: below the
            DP grid's velocity resolution, so on that grid only the zero-velocity nodes).
        goal_grid_resolution_m: cell size [m] of the position-only grid on which the path to
            the goal is searched (2 mm, as the A* grid of thesis §3.3.1).
        goal_hole_margin_m: holes are inflated by their radius plus this [m] in that grid (the
            path keeps clear of them; the default of :func:`stack.maze.planning.goal_distance_field`).
        goal_lookahead_m: the goal direction points at the cell this far [m] (in path steps of
            one cell) down the path, which smooths the 8-connected path's 45° staircase
            (10 mm = 5 steps: direction resolution about 45°/5).
        quadrant_perpendicular_velocity: keep the velocity component perpendicular to the path
            to the goal in the quadrant description (default ``True``; ``False``: only the
            projection on the path, the thesis' literal wording).
    """

    squash_offset_m: float = 0.005
    squash_scale_m: float = 0.010
    rest_speed_m_s: float = 0.001
    goal_grid_resolution_m: float = 0.002
    goal_hole_margin_m: float = 0.002
    goal_lookahead_m: float = 0.010
    quadrant_perpendicular_velocity: bool = True

    def __post_init__(self) -> None:
        if isinstance(self.squash_offset_m, bool) or not isinstance(self.squash_offset_m, (int, float)) \
                or not math.isfinite(self.squash_offset_m):
            raise InvalidInputError("squash_offset_m", "must be a finite number", self.squash_offset_m)
        for name in ("squash_scale_m", "rest_speed_m_s", "goal_grid_resolution_m", "goal_lookahead_m"):
            _positive(name, getattr(self, name))
        m = self.goal_hole_margin_m
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not (math.isfinite(m) and m >= 0):
            raise InvalidInputError("goal_hole_margin_m", "must be a non-negative finite number", m)
        if not isinstance(self.quadrant_perpendicular_velocity, bool):
            raise InvalidInputError("quadrant_perpendicular_velocity", "must be a bool",
                                    self.quadrant_perpendicular_velocity)


def squash_distance(distance_m: np.ndarray, config: FeatureConfig | None = None) -> np.ndarray:
    """Logistic squash of distances [m] to (0, 1): ``1 / (1 + exp(-(d - offset) / scale))``,
    increasing, ``inf -> 1`` (thesis §2.3.1, §2.5)."""
    cfg = config if config is not None else FeatureConfig()
    d = np.asarray(distance_m, dtype=np.float64)
    return expit((d - cfg.squash_offset_m) / cfg.squash_scale_m)


def nearest_action(forces_n: np.ndarray, actions_n: np.ndarray) -> np.ndarray:
    """Index (N,) of the discrete action ``actions_n (A, 2)`` [N] nearest (Euclidean) to each
    force ``forces_n (N, 2)`` [N]; ties go to the lowest index."""
    f = _array(forces_n, "forces_n", 2)
    a = _array(actions_n, "actions_n", 2)
    if a.shape[0] == 0:
        raise InvalidInputError("actions_n", "must hold at least one action", a.shape)
    out = np.empty(f.shape[0], dtype=np.int64)
    for s in range(0, f.shape[0], 65536):
        fc = f[s : s + 65536]
        d2 = (fc[:, None, 0] - a[None, :, 0]) ** 2 + (fc[:, None, 1] - a[None, :, 1]) ** 2
        out[s : s + 65536] = np.argmin(d2, axis=1)
    return out


def _array(value: np.ndarray, name: str, width: int) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 1 and a.shape[0] == width:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != width:
        raise InvalidInputError(name, f"must have shape (N, {width})", a.shape)
    if not np.isfinite(a).all():
        raise InvalidInputError(name, "must be finite")
    return a


def _right_of(forward: np.ndarray) -> np.ndarray:
    """``forward`` turned by -90° (to the right on the y-up board)."""
    return np.stack([forward[:, 1], -forward[:, 0]], axis=1)


def _unit(v: np.ndarray, tiny: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors of ``v (N, 2)`` and the mask of those that are defined (norm > tiny)."""
    n = np.hypot(v[:, 0], v[:, 1])
    ok = n > tiny
    return np.where(ok[:, None], v / np.where(ok, n, 1.0)[:, None], 0.0), ok


# ============================================================================ goal direction
class GoalDirectionField:
    """Unit direction [board frame] along a position-only shortest path to the goal.

    The path is that of an A* from every cell at once, i.e. the 8-connected grid distance field
    of :func:`stack.maze.planning.goal_distance_field` (walls inflated by the ball radius, holes
    by their radius plus ``hole_margin_m``; thesis §2.3.1: "A* on a discretized grid of the
    configuration space (position only)"). Every free reachable cell's successor is the
    neighbour on a shortest path (ties: the move best aligned with the straight line to the goal
    centre, then move order); the direction at a position is towards the cell ``lookahead`` steps
    down that path from the position's cell.

    Explicit cases: a position whose cell is blocked (inside a wall's or hole's inflation) uses
    the nearest free cell (ties: the one nearer the goal); a position inside the goal disc, or whose cell is a goal cell, or
    closer than half a cell to its look-ahead cell, points at the goal centre; a position whose
    cell cannot reach the goal (or exactly at the goal centre) has no direction (``defined`` is
    False and the direction is the zero vector).
    """

    def __init__(self, maze: Maze, *, resolution_m: float = 0.002, hole_margin_m: float = 0.002,
                 lookahead_m: float = 0.010) -> None:
        self.maze = maze
        self.resolution_m = float(resolution_m)
        self.lookahead_steps = max(1, int(round(lookahead_m / resolution_m)))
        res = self.resolution_m
        distance = goal_distance_field(maze, resolution_m=res, hole_margin_m=hole_margin_m).values
        free = MazeGeometry(maze).occupancy_grid(resolution_m=res, hole_margin_m=hole_margin_m).free
        nx, ny = free.shape
        dist = np.where(free, distance, np.inf)
        self.distance_m = dist  # (nx, ny), inf: blocked or unreachable
        self._goal = np.asarray(maze.goal.center_m, dtype=np.float64)
        self._goal_radius = float(maze.goal.radius_m)
        ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
        to_goal, _ = _unit(np.stack([self._goal[0] - ii.ravel() * res, self._goal[1] - jj.ravel() * res], axis=1))
        gx, gy = to_goal[:, 0].reshape(nx, ny), to_goal[:, 1].reshape(nx, ny)
        flat = np.arange(nx * ny).reshape(nx, ny)
        parent = flat.copy()
        best_align = np.full((nx, ny), -np.inf)
        pad_d = np.full((nx + 2, ny + 2), np.inf)
        pad_d[1:-1, 1:-1] = dist
        pad_f = np.zeros((nx + 2, ny + 2), dtype=bool)
        pad_f[1:-1, 1:-1] = free
        tol = 1e-9  # [m]; distinct path lengths differ by far more on grids of < 1000 steps
        moving = np.isfinite(dist) & (dist > 0.0)
        for di, dj in _MOVES:
            nb = pad_d[1 + di : 1 + di + nx, 1 + dj : 1 + dj + ny]
            ok = moving & (nb < dist) & (nb + res * math.hypot(di, dj) <= dist + tol)
            if di and dj:  # no corner cutting, as in the distance field
                ok &= pad_f[1 + di : 1 + di + nx, 1 : 1 + ny] & pad_f[1 : 1 + nx, 1 + dj : 1 + dj + ny]
            align = (di * gx + dj * gy) / math.hypot(di, dj)
            better = ok & (align > best_align + 1e-12)
            best_align = np.where(better, align, best_align)
            parent = np.where(better, flat + di * ny + dj, parent)
        parent = parent.ravel()
        target = np.arange(nx * ny)
        for _ in range(self.lookahead_steps):
            target = parent[target]
        self._target = target
        self._nearest_free = _nearest_free_cells(free, dist)
        self._free = free
        self._shape = (nx, ny)

    def __call__(self, positions_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Directions ``(N, 2)`` (unit, board frame) and ``defined (N,)`` at positions ``(N, 2)`` [m]."""
        p = np.asarray(positions_m, dtype=np.float64).reshape(-1, 2)
        nx, ny = self._shape
        res = self.resolution_m
        i = np.clip(np.rint(p[:, 0] / res), 0, nx - 1).astype(np.int64)
        j = np.clip(np.rint(p[:, 1] / res), 0, ny - 1).astype(np.int64)
        cell = self._nearest_free[i * ny + j]
        d = self.distance_m.ravel()[cell]
        reachable = np.isfinite(d)
        tgt = self._target[cell]
        aim = np.stack([(tgt // ny) * res, (tgt % ny) * res], axis=1) - p
        to_goal = self._goal[None, :] - p
        at_goal = (d == 0.0) | (np.hypot(aim[:, 0], aim[:, 1]) < 0.5 * res) \
            | (np.hypot(to_goal[:, 0], to_goal[:, 1]) <= self._goal_radius)
        direction, ok = _unit(np.where(at_goal[:, None], to_goal, aim))
        defined = reachable & ok
        return np.where(defined[:, None], direction, 0.0), defined


def _nearest_free_cells(free: np.ndarray, dist: np.ndarray, max_radius: int = 16) -> np.ndarray:
    """Flat index of the free cell nearest to every cell (a free cell: itself). Among equally
    near free cells the one with the smallest goal distance ``dist`` wins (then the first offset
    in a fixed order), so that the choice does not depend on the board's orientation; cells
    farther than ``max_radius`` cells from any free cell take the Euclidean distance
    transform's nearest free cell."""
    nx, ny = free.shape
    flat = np.arange(nx * ny).reshape(nx, ny)
    if not free.any() or free.all():
        return flat.ravel()
    edt, (ni, nj) = ndimage.distance_transform_edt(~free, return_indices=True)
    out = (ni * ny + nj).ravel()
    blocked = np.flatnonzero(~free.ravel() & (edt.ravel() <= max_radius))
    if blocked.size == 0:
        return out
    bi, bj = blocked // ny, blocked % ny
    radius = int(min(max_radius, np.ceil(edt.ravel()[blocked].max())))
    offsets = [(di, dj) for di in range(-radius, radius + 1) for dj in range(-radius, radius + 1)
               if 0 < di * di + dj * dj <= radius * radius]
    offsets.sort(key=lambda o: o[0] * o[0] + o[1] * o[1])
    best = np.full(blocked.size, -1, dtype=np.int64)
    best_d2 = np.full(blocked.size, np.iinfo(np.int64).max)
    best_goal = np.full(blocked.size, np.inf)
    flat_dist = dist.ravel()
    for di, dj in offsets:
        d2 = di * di + dj * dj
        i, j = bi + di, bj + dj
        inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        cand = np.where(inside, np.clip(i, 0, nx - 1) * ny + np.clip(j, 0, ny - 1), 0)
        ok = inside & free.ravel()[cand]
        goal = flat_dist[cand]
        better = ok & ((best < 0) | ((d2 == best_d2) & (goal < best_goal - 1e-12)))
        best = np.where(better, cand, best)
        best_d2 = np.where(better, d2, best_d2)
        best_goal = np.where(better, goal, best_goal)
    found = best >= 0
    out[blocked[found]] = best[found]
    return out


# ============================================================================ geometry helpers
def _wedge_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray, n1: np.ndarray, n2: np.ndarray) -> np.ndarray:
    """Distance (N, K) from ``p (N, 2)`` to the part of each segment ``a``-``b (K, 2)`` inside the
    wedge ``{p + w : n1 . w >= 0, n2 . w >= 0}`` (normals ``(N, 2)``); ``inf`` where empty."""
    ap = a[None, :, :] - p[:, None, :]  # (N, K, 2)
    ab = (b - a)[None, :, :]  # (1, K, 2)
    lo = np.zeros(ap.shape[:2])
    hi = np.ones(ap.shape[:2])
    empty = np.zeros(ap.shape[:2], dtype=bool)
    for n in (n1, n2):
        c0 = ap[..., 0] * n[:, None, 0] + ap[..., 1] * n[:, None, 1]
        c1 = ab[..., 0] * n[:, None, 0] + ab[..., 1] * n[:, None, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -c0 / c1
        lo = np.where(c1 > 0, np.maximum(lo, t), lo)
        hi = np.where(c1 < 0, np.minimum(hi, t), hi)
        empty |= (c1 == 0) & (c0 < -1e-15)
    empty |= lo > hi
    ab2 = ab[..., 0] ** 2 + ab[..., 1] ** 2
    proj = -(ap[..., 0] * ab[..., 0] + ap[..., 1] * ab[..., 1]) / np.where(ab2 > 0, ab2, 1.0)
    t = np.clip(proj, lo, np.maximum(lo, hi))
    cx = ap[..., 0] + t * ab[..., 0]
    cy = ap[..., 1] + t * ab[..., 1]
    return np.where(empty, np.inf, np.hypot(cx, cy))


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points to segments, all broadcast ``(..., 2)``."""
    ab = b - a
    ap = p - a
    ab2 = ab[..., 0] ** 2 + ab[..., 1] ** 2
    u = (ap[..., 0] * ab[..., 0] + ap[..., 1] * ab[..., 1]) / np.where(ab2 > 0, ab2, 1.0)
    u = np.clip(np.where(ab2 > 0, u, 0.0), 0.0, 1.0)
    return np.hypot(ap[..., 0] - u * ab[..., 0], ap[..., 1] - u * ab[..., 1])


def _segment_segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Distance between segments ``p0``-``p1`` and ``q0``-``q1`` (broadcast ``(..., 2)``)."""

    def cross(u, v):
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    d1, d2 = p1 - p0, q1 - q0
    crossing = (cross(d1, q0 - p0) * cross(d1, q1 - p0) < 0) & (cross(d2, p0 - q0) * cross(d2, p1 - q0) < 0)
    dist = np.minimum(
        np.minimum(_point_segment_distance(p0, q0, q1), _point_segment_distance(p1, q0, q1)),
        np.minimum(_point_segment_distance(q0, p0, p1), _point_segment_distance(q1, p0, p1)),
    )
    return np.where(crossing, 0.0, dist)


# ============================================================================ descriptions
class LocalDescription(ABC):
    """A local state description of one maze (thesis §2.3.1): features of states and the frame
    in which actions are relativised.

    Subclasses define :attr:`name`, :attr:`feature_names`, :attr:`feature_units`,
    :meth:`frames` and :meth:`features`. States are ``(N, 4)`` arrays ``(x, y, dx, dy)``
    [m, m/s]; forces are ``(N, 2)`` [N].
    """

    #: the registry name (:data:`DESCRIPTIONS`).
    name: ClassVar[str] = ""

    def __init__(self, maze: Maze, config: FeatureConfig | None = None) -> None:
        if not isinstance(maze, Maze):
            raise InvalidInputError("maze", "must be a Maze", type(maze).__name__)
        self.maze = maze
        self.config = config if config is not None else FeatureConfig()
        if not isinstance(self.config, FeatureConfig):
            raise InvalidInputError("config", "must be a FeatureConfig", type(self.config).__name__)
        cfg = self.config
        self.goal_direction = GoalDirectionField(
            maze, resolution_m=cfg.goal_grid_resolution_m, hole_margin_m=cfg.goal_hole_margin_m,
            lookahead_m=cfg.goal_lookahead_m,
        )
        self._geometry = MazeGeometry(maze)
        walls = maze.walls_array
        self._wall_a = walls[:, 0:2].copy()
        self._wall_b = walls[:, 2:4].copy()
        self._wall_half = walls[:, 4].copy()
        self._holes = maze.holes_array
        self._ball_radius = float(maze.ball.radius_m)

    # ------------------------------------------------------------------ interface
    @property
    @abstractmethod
    def feature_names(self) -> tuple[str, ...]:
        """Name of every feature column."""

    @property
    @abstractmethod
    def feature_units(self) -> tuple[str, ...]:
        """Unit of every feature column: ``"m/s"`` (velocities) or ``"1"`` (dimensionless)."""

    @property
    def n_features(self) -> int:
        return len(self.feature_names)

    @abstractmethod
    def frames(self, states: np.ndarray) -> np.ndarray:
        """Local frames ``(N, 2, 2)``: row 0 is ``forward``, row 1 ``right``, in board coordinates."""

    @abstractmethod
    def features(self, states: np.ndarray) -> np.ndarray:
        """Local features ``(N, n_features)`` of states ``(N, 4)``."""

    # ------------------------------------------------------------------ actions
    def to_local(self, states: np.ndarray, forces_n: np.ndarray) -> np.ndarray:
        """Board-frame forces ``(N, 2)`` [N] -> local ``(forward, right)`` components [N]."""
        f = _array(forces_n, "forces_n", 2)
        r = self.frames(states)
        if f.shape[0] != r.shape[0]:
            raise InvalidInputError("forces_n", f"must have one row per state ({r.shape[0]})", f.shape)
        return np.einsum("nij,nj->ni", r, f)

    def to_global(self, states: np.ndarray, local_forces_n: np.ndarray) -> np.ndarray:
        """Local ``(forward, right)`` forces ``(N, 2)`` [N] -> board-frame forces [N] (the inverse
        of :meth:`to_local`: the frames are orthonormal)."""
        f = _array(local_forces_n, "local_forces_n", 2)
        r = self.frames(states)
        if f.shape[0] != r.shape[0]:
            raise InvalidInputError("local_forces_n", f"must have one row per state ({r.shape[0]})", f.shape)
        return np.einsum("nji,nj->ni", r, f)

    def to_global_actions(self, states: np.ndarray, local_forces_n: np.ndarray, actions_n: np.ndarray) -> np.ndarray:
        """Local forces -> the index of the nearest discrete action of ``actions_n (A, 2)`` [N]
        (e.g. :func:`stack.maze.dp.dp_actions`) in the board frame."""
        return nearest_action(self.to_global(states, local_forces_n), actions_n)

    # ------------------------------------------------------------------ shared geometry
    def _states(self, states: np.ndarray) -> np.ndarray:
        return _array(states, "states", 4)

    @staticmethod
    def _distinct_positions(states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distinct positions ``(M, 2)`` and, per state, the index of its position."""
        key = states[:, 0] + 1j * states[:, 1]
        uniq, inverse = np.unique(key, return_inverse=True)
        return np.stack([uniq.real, uniq.imag], axis=1), inverse.reshape(-1)

    def closest_wall(self, positions_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gap [m] between the marble's surface and the closest wall surface (board edges
        included; negative when overlapping) and the unit direction (board frame) from the
        marble's centre towards that wall (towards the wall's core segment, or the edge's
        outward normal), for positions ``(N, 2)``."""
        p = np.asarray(positions_m, dtype=np.float64).reshape(-1, 2)
        n = p.shape[0]
        W, H = self.maze.width_m, self.maze.height_m
        gap = np.empty(n)
        direction = np.empty((n, 2))
        edge_dirs = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
        for s in range(0, n, _CHUNK):
            q = p[s : s + _CHUNK]
            m = q.shape[0]
            edge_d = np.stack([q[:, 0], W - q[:, 0], q[:, 1], H - q[:, 1]], axis=1)
            k = np.argmin(edge_d, axis=1)
            best = edge_d[np.arange(m), k]
            best_dir = edge_dirs[k]
            if self._wall_a.shape[0]:
                dist, closest = segment_distance(q, self._wall_a, self._wall_b)
                surf = dist - self._wall_half[None, :]
                j = np.argmin(surf, axis=1)
                rows = np.arange(m)
                wall_d = surf[rows, j]
                toward, ok = _unit(closest[rows, j] - q)
                ab = self._wall_b[j] - self._wall_a[j]
                normal, has_normal = _unit(np.stack([-ab[:, 1], ab[:, 0]], axis=1))
                normal = np.where(has_normal[:, None], normal, [[1.0, 0.0]])
                toward = np.where(ok[:, None], toward, normal)  # on the core line: its normal
                use = wall_d < best
                best = np.where(use, wall_d, best)
                best_dir = np.where(use[:, None], toward, best_dir)
            gap[s : s + m] = best - self._ball_radius
            direction[s : s + m] = best_dir
        return gap, direction

    def closest_hole(self, positions_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance [m] from the marble's centre to the closest hole's rim (negative inside;
        ``inf`` without holes) and the unit direction (board frame) towards its centre (zero at
        the centre or without holes), for positions ``(N, 2)``."""
        p = np.asarray(positions_m, dtype=np.float64).reshape(-1, 2)
        rim = np.empty(p.shape[0])
        direction = np.empty((p.shape[0], 2))
        for s in range(0, p.shape[0], _CHUNK):
            d, to_centre, _ = self._geometry.closest_hole(p[s : s + _CHUNK])
            rim[s : s + _CHUNK] = d
            direction[s : s + _CHUNK] = _unit(to_centre)[0]
        return rim, direction

    def _velocity_frame(self, states: np.ndarray, goal_dir: np.ndarray, goal_ok: np.ndarray) -> np.ndarray:
        """``forward`` (N, 2): the direction of motion; at rest the goal direction; at rest
        without a goal direction the board's +x."""
        v = states[:, 2:4]
        speed = np.hypot(v[:, 0], v[:, 1])
        moving = speed >= self.config.rest_speed_m_s
        fallback = np.where(goal_ok[:, None], goal_dir, [[1.0, 0.0]])
        return np.where(moving[:, None], v / np.where(moving, speed, 1.0)[:, None], fallback)


def _project(vectors: np.ndarray, forward: np.ndarray, right: np.ndarray) -> np.ndarray:
    return np.stack([np.einsum("nd,nd->n", vectors, forward), np.einsum("nd,nd->n", vectors, right)], axis=1)


class VelocityAlignedDescription(LocalDescription):
    """The local description of thesis §2.3.1 (fig. 2.2), aligned with the direction of motion.

    Features (7): ``speed_m_s`` [m/s]; ``goal_forward, goal_right`` (unit direction along the
    path to the goal, zero when the goal is unreachable); ``wall_forward, wall_right`` (direction
    to the closest wall times ``squash(gap)``); ``hole_forward, hole_right`` (direction to the
    closest hole's centre times ``squash(rim distance)``; zero without holes). The frame's
    ``forward`` is the velocity direction; at rest (speed < ``rest_speed_m_s``) the goal direction,
    and the board's +x when that is undefined too.
    """

    name: ClassVar[str] = "velocity"

    @property
    def feature_names(self) -> tuple[str, ...]:
        return ("speed_m_s", "goal_forward", "goal_right", "wall_forward", "wall_right", "hole_forward", "hole_right")

    @property
    def feature_units(self) -> tuple[str, ...]:
        return ("m/s",) + ("1",) * 6

    def _position_vectors(self, positions: np.ndarray):
        goal_dir, goal_ok = self.goal_direction(positions)
        gap, wall_dir = self.closest_wall(positions)
        rim, hole_dir = self.closest_hole(positions)
        wall_vec = squash_distance(gap, self.config)[:, None] * wall_dir
        hole_vec = squash_distance(rim, self.config)[:, None] * hole_dir
        return goal_dir, goal_ok, wall_vec, hole_vec

    def frames(self, states: np.ndarray) -> np.ndarray:
        s = self._states(states)
        pos, inv = self._distinct_positions(s)
        goal_dir, goal_ok = self.goal_direction(pos)
        forward = self._velocity_frame(s, goal_dir[inv], goal_ok[inv])
        return np.stack([forward, _right_of(forward)], axis=1)

    def features(self, states: np.ndarray) -> np.ndarray:
        s = self._states(states)
        pos, inv = self._distinct_positions(s)
        goal_dir, goal_ok, wall_vec, hole_vec = self._position_vectors(pos)
        goal_dir, goal_ok = goal_dir[inv], goal_ok[inv]
        forward = self._velocity_frame(s, goal_dir, goal_ok)
        right = _right_of(forward)
        out = np.empty((s.shape[0], 7))
        out[:, 0] = np.hypot(s[:, 2], s[:, 3])
        out[:, 1:3] = _project(goal_dir, forward, right)
        out[:, 3:5] = _project(wall_vec[inv], forward, right)
        out[:, 5:7] = _project(hole_vec[inv], forward, right)
        return out


class GoalQuadrantDescription(LocalDescription):
    """The alternative description of thesis §2.5, aligned with the direction of the path to the
    goal and split into four 90° quadrants.

    The frame's ``forward`` is the goal direction (:class:`GoalDirectionField`; the board's +x
    where it is undefined), so the frame depends on the position only. Quadrant ``front`` covers
    bearings within ±45° of ``forward``, then ``left``, ``right`` and ``rear`` (boundaries at
    ±45°, ±135°). Features: ``velocity_forward_m_s`` (the velocity projected on the path to the
    goal) and, unless ``quadrant_perpendicular_velocity`` is False, ``velocity_right_m_s``; then
    per quadrant ``wall_<q>`` and ``hole_<q>``, the squashed distance to contact with the closest
    wall and the closest visible hole in that quadrant (1 = none).

    - Wall in a quadrant: the closest point of any wall's core segment or board edge inside the
      quadrant's wedge (exact segment-wedge clipping), minus the wall's half thickness and the
      ball radius.
    - Hole in a quadrant: a hole belongs to the quadrant containing the bearing of its centre
      (boundary bearings: front or rear); its distance is the rim distance. A hole is *behind a
      wall* (ignored) when the straight segment from the marble's centre to the hole's centre
      passes through a wall, i.e. comes closer to the wall's core segment than its half
      thickness (board edges never hide a hole).
    """

    name: ClassVar[str] = "quadrant"

    @property
    def feature_names(self) -> tuple[str, ...]:
        velocity = ("velocity_forward_m_s", "velocity_right_m_s") if self.config.quadrant_perpendicular_velocity \
            else ("velocity_forward_m_s",)
        return velocity + tuple(f"{kind}_{q}" for q in QUADRANTS for kind in ("wall", "hole"))

    @property
    def feature_units(self) -> tuple[str, ...]:
        n_v = 2 if self.config.quadrant_perpendicular_velocity else 1
        return ("m/s",) * n_v + ("1",) * 8

    def _goal_frame(self, positions: np.ndarray) -> np.ndarray:
        goal_dir, goal_ok = self.goal_direction(positions)
        return np.where(goal_ok[:, None], goal_dir, [[1.0, 0.0]])

    def frames(self, states: np.ndarray) -> np.ndarray:
        s = self._states(states)
        pos, inv = self._distinct_positions(s)
        forward = self._goal_frame(pos)[inv]
        return np.stack([forward, _right_of(forward)], axis=1)

    def quadrant_distances(self, positions_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unsquashed distances to contact [m] per quadrant (:data:`QUADRANTS` order), walls
        ``(N, 4)`` and visible holes ``(N, 4)`` (``inf`` = none), for positions ``(N, 2)``."""
        p = np.asarray(positions_m, dtype=np.float64).reshape(-1, 2)
        forward = self._goal_frame(p)
        right = _right_of(forward)
        W, H = self.maze.width_m, self.maze.height_m
        corners = np.array([[0.0, 0.0], [W, 0.0], [W, H], [0.0, H]])
        seg_a = np.concatenate([self._wall_a, corners])
        seg_b = np.concatenate([self._wall_b, np.roll(corners, -1, axis=0)])
        seg_half = np.concatenate([self._wall_half, np.zeros(4)])
        n = p.shape[0]
        walls = np.empty((n, 4))
        holes = np.full((n, 4), np.inf)
        # Wedge normals per quadrant, as (coefficient of forward, coefficient of right) pairs.
        wedges = {"front": ((1, -1), (1, 1)), "left": ((-1, -1), (1, -1)),
                  "right": ((-1, 1), (1, 1)), "rear": ((-1, -1), (-1, 1))}
        for s in range(0, n, _CHUNK):
            q = p[s : s + _CHUNK]
            f, r = forward[s : s + _CHUNK], right[s : s + _CHUNK]
            for k, name in enumerate(QUADRANTS):
                (a1, b1), (a2, b2) = wedges[name]
                d = _wedge_segment_distance(q, seg_a, seg_b, a1 * f + b1 * r, a2 * f + b2 * r)
                walls[s : s + q.shape[0], k] = (d - seg_half[None, :]).min(axis=1) - self._ball_radius
            if self._holes.shape[0]:
                centres = self._holes[:, 0:2]
                to_c = centres[None, :, :] - q[:, None, :]  # (M, H, 2)
                rim = np.hypot(to_c[..., 0], to_c[..., 1]) - self._holes[None, :, 2]
                cf = np.einsum("mhd,md->mh", to_c, f)
                cr = np.einsum("mhd,md->mh", to_c, r)
                quadrant = np.where(cf >= np.abs(cr), 0, np.where(-cf >= np.abs(cr), 3, np.where(cr < 0, 1, 2)))
                visible = np.ones(rim.shape, dtype=bool)
                p0 = np.broadcast_to(q[:, None, :], to_c.shape)
                p1 = np.broadcast_to(centres[None, :, :], to_c.shape)
                for w in range(self._wall_a.shape[0]):
                    d = _segment_segment_distance(p0, p1, self._wall_a[w], self._wall_b[w])
                    visible &= d >= self._wall_half[w]
                for k in range(4):
                    holes[s : s + q.shape[0], k] = np.where(visible & (quadrant == k), rim, np.inf).min(axis=1)
        return walls, holes

    def features(self, states: np.ndarray) -> np.ndarray:
        s = self._states(states)
        pos, inv = self._distinct_positions(s)
        forward = self._goal_frame(pos)
        walls, holes = self.quadrant_distances(pos)
        per_position = np.empty((pos.shape[0], 8))
        per_position[:, 0::2] = squash_distance(walls, self.config)
        per_position[:, 1::2] = squash_distance(holes, self.config)
        forward = forward[inv]
        v = _project(s[:, 2:4], forward, _right_of(forward))
        if not self.config.quadrant_perpendicular_velocity:
            v = v[:, :1]
        return np.concatenate([v, per_position[inv]], axis=1)


#: The local descriptions by name (``--features velocity|quadrant``).
DESCRIPTIONS: Mapping[str, type[LocalDescription]] = {
    VelocityAlignedDescription.name: VelocityAlignedDescription,
    GoalQuadrantDescription.name: GoalQuadrantDescription,
}


def make_description(name: str, maze: Maze, config: FeatureConfig | None = None) -> LocalDescription:
    """The local description ``name`` (``"velocity"`` or ``"quadrant"``) of ``maze``."""
    if name not in DESCRIPTIONS:
        raise InvalidInputError("description", f"must be one of {', '.join(sorted(DESCRIPTIONS))}", name)
    return DESCRIPTIONS[name](maze, config)
