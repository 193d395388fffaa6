"""Stances, the gait sequence, support triangles and the safety monitor's rules (thesis §3.4.1,
appendix A.2).

A *stance* is the ``(4, 3)`` array of the four foot-sphere centres in the world [m], legs in
``stack.dog.model.LEG_NAMES`` order (FL, FR, HL, HR): the state of the footstep planner and the
key of the step library. A *step* moves one foot (the flight foot) of the fixed gait sequence to a
new foothold while the other three (the support triangle) stay.

Support geometry is horizontal: triangles, in-circles and margins use the x-y projection of the
foot centres (the support polygon of a statically stable robot). Diagonal distances are 3-D.
Plain numpy; no simulator, no planner.
"""

from __future__ import annotations

import math

from dataclasses import dataclass
from typing import Any

import numpy as np

from stack.dog.model import LEG_NAMES
from stack.errors import InvalidInputError

__all__ = [
    "FL", "FR", "HL", "HR",
    "GAIT_ORDER",
    "DIAGONAL_PAIRS",
    "LEG_COLORS",
    "next_leg",
    "support_legs",
    "support_roles",
    "as_stance",
    "stance_after",
    "incircle_radius",
    "triangle_margin",
    "convex_polygon",
    "polygon_edge_lines",
    "polygon_margin",
    "support_margin",
    "diagonal_distances",
    "SafetyConfig",
    "SafetyVerdict",
    "check_step",
    "check_steps",
]

FL, FR, HL, HR = 0, 1, 2, 3

#: The fixed gait sequence (issue 6 §1; the diagonal-sequence crawl): front-left, hind-right,
#: front-right, hind-left. Each front foot is followed by the diagonally opposite hind foot.
GAIT_ORDER: tuple[int, ...] = (FL, HR, FR, HL)

#: The two diagonal pairs (FL-HR, FR-HL).
DIAGONAL_PAIRS: tuple[tuple[int, int], ...] = ((FL, HR), (FR, HL))

#: Colours of the thesis' fig. 1.6 stance crosses: red front-left, green front-right, yellow
#: hind-left, blue hind-right.
LEG_COLORS: tuple[str, ...] = ("red", "green", "gold", "blue")

_SIDE = {FL: "L", HL: "L", FR: "R", HR: "R"}
_END = {FL: "F", FR: "F", HL: "H", HR: "H"}


def _leg(leg: Any) -> int:
    if isinstance(leg, str):
        if leg not in LEG_NAMES:
            raise InvalidInputError("leg", f"must be one of {', '.join(LEG_NAMES)}", leg)
        return LEG_NAMES.index(leg)
    if isinstance(leg, (bool, np.bool_)) or not isinstance(leg, (int, np.integer)) or not 0 <= int(leg) < 4:
        raise InvalidInputError("leg", "must be a leg index 0-3 or a leg name", leg)
    return int(leg)


def next_leg(leg: Any, gait: tuple[int, ...] = GAIT_ORDER) -> int:
    """The flight leg after ``leg`` in the gait sequence."""
    i = _leg(leg)
    return gait[(gait.index(i) + 1) % len(gait)]


def support_legs(leg: Any) -> tuple[int, int, int]:
    """The three stance legs while ``leg`` is in flight, in leg order."""
    i = _leg(leg)
    return tuple(j for j in range(4) if j != i)  # type: ignore[return-value]


def support_roles(leg: Any) -> tuple[int, int, int]:
    """``(single, action, nonaction)`` legs of a step of ``leg`` (appendix A.2): the *single* leg is
    the stance leg on the flight leg's side, the *action* leg the one at the same end on the other
    side, the *nonaction* leg the one diagonally across."""
    i = _leg(leg)
    single = next(j for j in range(4) if j != i and _SIDE[j] == _SIDE[i])
    action = next(j for j in range(4) if j != i and _END[j] == _END[i])
    nonaction = next(j for j in range(4) if j not in (i, single, action))
    return single, action, nonaction


def as_stance(stance: Any, field: str = "stance") -> np.ndarray:
    """Validate a ``(4, 3)`` finite stance [m]; returns a float64 copy."""
    s = np.array(stance, dtype=np.float64)
    if s.shape != (4, 3) or not np.all(np.isfinite(s)):
        raise InvalidInputError(field, "must be 4 finite foot positions (4, 3) [m]", s.shape if s.shape != (4, 3) else s.tolist())
    return s


def stance_after(stance: Any, leg: Any, target_in_world: Any) -> np.ndarray:
    """The stance once ``leg`` has stepped to ``target_in_world (3,)``."""
    s = as_stance(stance)
    t = np.asarray(target_in_world, dtype=np.float64)
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise InvalidInputError("target_in_world", "must be 3 finite numbers [m]", t.shape)
    s[_leg(leg)] = t
    return s


def incircle_radius(triangles: Any) -> np.ndarray:
    """``(...)`` in-circle radius [m] of triangles ``(..., 3, >=2)`` in their x-y projection:
    ``2 area / perimeter`` (0 for degenerate triangles)."""
    t = np.asarray(triangles, dtype=np.float64)[..., :2]
    a, b, c = t[..., 0, :], t[..., 1, :], t[..., 2, :]
    cross = (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])
    perimeter = (np.linalg.norm(b - a, axis=-1) + np.linalg.norm(c - b, axis=-1) + np.linalg.norm(a - c, axis=-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(perimeter > 0.0, np.abs(cross) / perimeter, 0.0)
    return r


def triangle_margin(points: Any, triangles: Any) -> np.ndarray:
    """``(...)`` signed x-y distance [m] from points ``(..., >=2)`` to the boundary of triangles
    ``(..., 3, >=2)``: positive inside (the distance to the nearest edge line), negative outside.

    "Inside the support triangle by a margin m" (appendix A.2) is ``triangle_margin >= m``.
    """
    p = np.asarray(points, dtype=np.float64)[..., :2]
    t = np.asarray(triangles, dtype=np.float64)[..., :2]
    if p.shape == (2,) and t.shape == (3, 2):
        return np.float64(_triangle_margin_one(p.tolist(), t.tolist()))
    a, b, c = t[..., 0, :], t[..., 1, :], t[..., 2, :]
    orient = np.sign((b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0]))
    orient = np.where(orient == 0.0, 1.0, orient)
    out = None
    for u, v in ((a, b), (b, c), (c, a)):
        e = v - u
        length = np.linalg.norm(e, axis=-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            d = orient * (e[..., 0] * (p[..., 1] - u[..., 1]) - e[..., 1] * (p[..., 0] - u[..., 0])) / length
        d = np.where(length > 0.0, d, -np.inf)
        out = d if out is None else np.minimum(out, d)
    return out


def _triangle_margin_one(p: list[float], t: list[list[float]]) -> float:
    """:func:`triangle_margin` of one point and one triangle in Python floats (the control loop's
    case): the same operations in the same order, bit-identical."""
    (ax, ay), (bx, by), (cx, cy) = t
    px, py = p
    cross = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    if math.isnan(cross):
        return math.nan
    orient = 1.0 if cross >= 0.0 else -1.0  # np.sign, 0 -> 1
    out = math.inf
    for ux, uy, vx, vy in ((ax, ay, bx, by), (bx, by, cx, cy), (cx, cy, ax, ay)):
        ex, ey = vx - ux, vy - uy
        length = math.sqrt(ex * ex + ey * ey)
        if length > 0.0:
            d = orient * (ex * (py - uy) - ey * (px - ux)) / length
        else:
            d = -math.inf
        if d != d:
            return math.nan
        out = d if d < out else out
    return out


def convex_polygon(points_xy: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull ``(M, 2)`` of a few x-y points (monotone chain); fewer than
    three rows when the points are collinear."""
    pts = sorted(map(tuple, np.asarray(points_xy, dtype=np.float64).tolist()))

    def half(seq: Any) -> list:
        out: list = []
        for q in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (q[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0])) <= 0.0:
                out.pop()
            out.append(q)
        return out

    lower, upper = half(pts), half(reversed(pts))
    return np.array(lower[:-1] + upper[:-1], dtype=np.float64).reshape(-1, 2)


def polygon_edge_lines(polygon_ccw: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Inward unit normals ``(M, 2)`` and offsets ``(M,)`` of a convex ccw polygon's edges:
    the signed distance of ``p`` to edge ``k`` is ``normals[k] . p - offsets[k]``."""
    if len(polygon_ccw) < 3:
        return None
    e = np.roll(polygon_ccw, -1, axis=0) - polygon_ccw
    length = np.hypot(e[:, 0], e[:, 1])
    normals = np.column_stack([-e[:, 1], e[:, 0]]) / length[:, None]
    return normals, np.einsum("ij,ij->i", normals, polygon_ccw)


def polygon_margin(points_xy: np.ndarray, lines: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    """Signed x-y distance of points ``(..., 2)`` to the boundary of a convex polygon given by
    :func:`polygon_edge_lines` (positive inside; -inf for a degenerate polygon)."""
    p = np.asarray(points_xy, dtype=np.float64)[..., :2]
    if lines is None:
        return np.full(p.shape[:-1], -np.inf)
    normals, offsets = lines
    return np.min(p @ normals.T - offsets, axis=-1)


def support_margin(point_xy: Any, vertices_xy: Any) -> float:
    """Signed x-y distance [m] of one point inside the convex hull of ``(K, 2)`` support points
    (the feet's x-y): to the nearest hull edge, negative outside, ``-inf`` for collinear points.
    For three points it is :func:`triangle_margin`."""
    return float(polygon_margin(np.asarray(point_xy, dtype=np.float64).reshape(2),
                                polygon_edge_lines(convex_polygon(np.asarray(vertices_xy, dtype=np.float64).reshape(-1, 2)))))


def diagonal_distances(stances: Any) -> np.ndarray:
    """``(..., 2)`` 3-D distances [m] between the diagonal feet FL-HR and FR-HL."""
    s = np.asarray(stances, dtype=np.float64)
    return np.stack([np.linalg.norm(s[..., a, :] - s[..., b, :], axis=-1) for a, b in DIAGONAL_PAIRS], axis=-1)


@dataclass(frozen=True, kw_only=True)
class SafetyConfig:
    """The safety monitor's rules (thesis §3.4.1).

    Attributes:
        min_incircle_radius_m: the in-circle of the next step's three stance feet, and of the
            probable step after it, must be at least this [m]; thesis: 4 cm.
        max_diagonal_distance_m: the diagonal feet at the end of the step may be at most this far
            apart [m]; thesis: 36 cm.
        gait_order: the gait sequence that names the probable next flight foot.
    """

    min_incircle_radius_m: float = 0.04
    max_diagonal_distance_m: float = 0.36
    gait_order: tuple[int, ...] = GAIT_ORDER

    def __post_init__(self) -> None:
        for name in ("min_incircle_radius_m", "max_diagonal_distance_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
                raise InvalidInputError(name, "must be a positive number [m]", v)
        if sorted(self.gait_order) != [0, 1, 2, 3]:
            raise InvalidInputError("gait_order", "must be a permutation of the four legs 0-3", self.gait_order)


@dataclass(frozen=True)
class SafetyVerdict:
    """The safety monitor's answer for one step.

    Attributes:
        safe: every rule holds.
        reason: ``""`` when safe, else the first broken rule: ``"incircle"`` (this step's support
            triangle), ``"next_incircle"`` (the probable next step's) or ``"diagonal"``.
        incircle_m: in-circle radius of this step's support triangle [m].
        next_incircle_m: in-circle radius of the probable next step's support triangle [m].
        diagonal_m: the larger diagonal foot distance at the end of the step [m].
    """

    safe: bool
    reason: str
    incircle_m: float
    next_incircle_m: float
    diagonal_m: float


def check_steps(stances: Any, legs: Any, targets_in_world: Any, config: SafetyConfig = SafetyConfig()) -> dict[str, np.ndarray]:
    """The safety rules for many steps at once (the planner's validity test).

    Args:
        stances: ``(K, 4, 3)`` stances before each step [m] (or one ``(4, 3)`` for all).
        legs: ``(K,)`` flight legs (or one int).
        targets_in_world: ``(K, 3)`` footholds [m].

    Returns:
        ``safe``, ``incircle_m``, ``next_incircle_m``, ``diagonal_m`` arrays of shape ``(K,)``.
    """
    t = np.asarray(targets_in_world, dtype=np.float64).reshape(-1, 3)
    k = len(t)
    s = np.broadcast_to(np.asarray(stances, dtype=np.float64), (k, 4, 3)) if np.ndim(stances) == 2 else np.asarray(stances, dtype=np.float64)
    legs_arr = np.broadcast_to(np.asarray(legs, dtype=np.int64), (k,))
    rows = np.arange(k)
    support = np.array([support_legs(i) for i in range(4)])  # (4, 3)
    incircle = incircle_radius(s[rows[:, None], support[legs_arr]])
    after = s.copy()
    after[rows, legs_arr] = t
    nxt = np.array([next_leg(i, config.gait_order) for i in range(4)])[legs_arr]
    next_incircle = incircle_radius(after[rows[:, None], support[nxt]])
    diagonal = diagonal_distances(after).max(axis=-1)
    safe = (incircle >= config.min_incircle_radius_m) & (next_incircle >= config.min_incircle_radius_m) \
        & (diagonal <= config.max_diagonal_distance_m)
    return {"safe": safe, "incircle_m": incircle, "next_incircle_m": next_incircle, "diagonal_m": diagonal}


def check_step(stance: Any, leg: Any, target_in_world: Any, config: SafetyConfig = SafetyConfig()) -> SafetyVerdict:
    """The safety monitor before one step (thesis §3.4.1): the in-circle of the three stance feet,
    the in-circle of the probable next step (the gait sequence's next flight foot lifted from the
    stance after this step), and the diagonal foot distances at the end of the step."""
    s = as_stance(stance)
    t = np.asarray(target_in_world, dtype=np.float64)
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise InvalidInputError("target_in_world", "must be 3 finite numbers [m]", t.shape)
    r = check_steps(s, _leg(leg), t, config)
    inc, nxt, diag = float(r["incircle_m"][0]), float(r["next_incircle_m"][0]), float(r["diagonal_m"][0])
    if inc < config.min_incircle_radius_m:
        reason = "incircle"
    elif nxt < config.min_incircle_radius_m:
        reason = "next_incircle"
    elif diag > config.max_diagonal_distance_m:
        reason = "diagonal"
    else:
        reason = ""
    return SafetyVerdict(safe=reason == "", reason=reason, incircle_m=inc, next_incircle_m=nxt, diagonal_m=diag)
