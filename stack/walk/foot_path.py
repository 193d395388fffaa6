"""The flight-foot trajectory of one step (thesis appendix A.2).

"Loosely based on a trapezoidal pattern": the start (lift-off) point, a point a fixed height above
it, a point the same height above the target and the target. The terrain between start and target
is sampled every 5 mm along the straight x-y line, and the 1-D upper convex hull of those heights
(:func:`upper_convex_hull_1d`) is raised by the same fixed height: the path runs through

    start, above start, above the hull vertices, above the target, target

as a cubic spline, giving "a smooth, collision free path for the leg without unnecessary vertical
movement". All points are foot-sphere centres [m]: the terrain samples are raised by the foot
radius first, so ``lift_height_m`` is the clearance of the bottom of the sphere over the hull.

The spline is parameterised by the normalised chord length ``u`` in [0, 1] of the waypoints; the
step trajectory runs ``u`` linearly in time, so the foot's speed is nearly uniform and zero at
lift-off and touch-down (zero end tangents). The default spline is *shape preserving* (cubic
Hermite with Fritsch-Carlson / PCHIP tangents, C1): each coordinate is monotone between
waypoints, so the foot never swings behind its lift-off point or past its target and never dips
between two waypoints of equal height -- a C2 cubic spline with clamped ends overshoots by a few
millimetres at the trapezoid's corners (``shape_preserving=False`` gives that one).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline, PchipInterpolator

from stack.dog.model import PARAMETERS
from stack.errors import InvalidInputError
from stack.terrain.heightmap import Heightmap

__all__ = [
    "FootPath",
    "upper_convex_hull_1d",
    "flight_foot_path",
]

_LENGTH_SAMPLES = 512  # samples of the spline for its arc length


def upper_convex_hull_1d(s: Any, z: Any) -> np.ndarray:
    """Indices (increasing) of the vertices of the upper convex hull of the points ``(s_i, z_i)``
    with strictly increasing ``s`` (Andrew's monotone chain). Always contains the first and last
    index; points on a hull edge (collinear) are not vertices. NaN heights are skipped."""
    sa = np.asarray(s, dtype=np.float64)
    za = np.asarray(z, dtype=np.float64)
    if sa.ndim != 1 or sa.shape != za.shape or len(sa) == 0:
        raise InvalidInputError("s", "s and z must be 1-D arrays of the same non-zero length", (sa.shape, za.shape))
    if not np.all(np.isfinite(sa)) or np.any(np.diff(sa) <= 0.0):
        raise InvalidInputError("s", "must be finite and strictly increasing", None)
    keep = np.flatnonzero(np.isfinite(za))
    hull: list[int] = []
    for i in keep.tolist():
        si, zi = sa[i], za[i]
        while len(hull) >= 2:
            a, b = hull[-2], hull[-1]
            # pop b unless it lies strictly above the line a -> i (a right turn)
            cross = (sa[b] - sa[a]) * (zi - za[a]) - (za[b] - za[a]) * (si - sa[a])
            if cross >= 0.0:
                hull.pop()
            else:
                break
        hull.append(i)
    return np.asarray(hull, dtype=np.intp)


def _point(x: Any, name: str) -> np.ndarray:
    p = np.asarray(x, dtype=np.float64)
    if p.shape != (3,) or not np.isfinite(p).all():
        raise InvalidInputError(name, "must be 3 finite numbers [m]", p.tolist() if p.size <= 6 else p.shape)
    return p


@dataclass(frozen=True, kw_only=True, eq=False)
class FootPath:
    """The flight foot's path (appendix A.2): a cubic spline of the normalised chord length ``u``.

    Attributes:
        start, end: ``(3,)`` lift-off and touch-down foot-sphere centres [m].
        waypoints: ``(K, 3)`` start, above start, above the hull vertices, above the end, end [m].
        knots_u: ``(K,)`` the waypoints' parameters (normalised cumulative chord length).
        lift_height_m: height of the path over the hull of the terrain (+ foot radius) [m].
        foot_radius_m: the foot-sphere radius the terrain was raised by [m].
        hull_s_m, hull_z_m: the hull vertices: distance along the start -> end x-y line [m] and
            foot-centre height (terrain + foot radius, no lift) [m].
        length_m: arc length of the spline [m].
        descent_start_u: ``u`` of the point above the target, where the final descent begins.
        shape_preserving: PCHIP tangents (True) or a C2 spline with clamped ends (False).
    """

    start: np.ndarray
    end: np.ndarray
    waypoints: np.ndarray
    knots_u: np.ndarray
    lift_height_m: float
    foot_radius_m: float
    hull_s_m: np.ndarray
    hull_z_m: np.ndarray
    length_m: float
    descent_start_u: float
    shape_preserving: bool = True
    _breaks: list = field(default_factory=list, repr=False)
    _coeffs: np.ndarray = field(default=None, repr=False)  # type: ignore[assignment]
    _direction_xy: np.ndarray = field(default=None, repr=False)  # type: ignore[assignment]
    _span_m: float = field(default=0.0, repr=False)

    # ------------------------------------------------------------------ evaluation
    def position(self, u: Any) -> np.ndarray:
        """Foot-sphere centre(s) [m] at parameter(s) ``u`` (clipped to [0, 1]): ``(3,)`` for a
        scalar, ``(..., 3)`` for an array."""
        if np.ndim(u) == 0:
            return np.array(self._position_scalar(float(u)))
        ua = np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0)
        x = np.asarray(self._breaks)
        k = np.clip(np.searchsorted(x, ua, side="right") - 1, 0, len(x) - 2)
        d = (ua - x[k])[..., None]
        c = self._coeffs
        return ((c[0, k] * d + c[1, k]) * d + c[2, k]) * d + c[3, k]

    def velocity(self, u: Any) -> np.ndarray:
        """``d position / d u`` [m] at ``u`` (``(..., 3)``)."""
        ua = np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0)
        x = np.asarray(self._breaks)
        k = np.clip(np.searchsorted(x, ua, side="right") - 1, 0, len(x) - 2)
        d = (ua - x[k])[..., None]
        c = self._coeffs
        return (3.0 * c[0, k] * d + 2.0 * c[1, k]) * d + c[2, k]

    def _position_scalar(self, u: float) -> tuple[float, float, float]:
        """:meth:`position` of one ``u`` in Python floats (the same operations in the same order)."""
        u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
        x = self._breaks
        k = min(max(bisect.bisect_right(x, u) - 1, 0), len(x) - 2)
        d = u - x[k]
        c = self.__dict__.get("_coeffs_py")
        if c is None:  # the coefficients as nested lists of floats, (K-1, 3, 4) (built on first use)
            c = [[[float(v) for v in self._coeffs[:, i, j]] for j in range(3)] for i in range(self._coeffs.shape[1])]
            object.__setattr__(self, "_coeffs_py", c)
        (c3x, c2x, c1x, c0x), (c3y, c2y, c1y, c0y), (c3z, c2z, c1z, c0z) = c[k]
        return ((((c3x * d + c2x) * d + c1x) * d + c0x), (((c3y * d + c2y) * d + c1y) * d + c0y),
                (((c3z * d + c2z) * d + c1z) * d + c0z))

    # ------------------------------------------------------------------ terrain checks
    def along_m(self, points: Any) -> np.ndarray:
        """Distance [m] of points ``(..., >=2)`` along the start -> end x-y line (projection)."""
        p = np.asarray(points, dtype=np.float64)[..., :2]
        return (p - self.start[:2]) @ self._direction_xy

    def hull_height_at(self, points: Any) -> np.ndarray:
        """Height [m] of the hull (terrain + foot radius, no lift) under points ``(..., >=2)``
        projected onto the start -> end line (clamped to its ends)."""
        if len(self.hull_s_m) > 1 and type(points) is np.ndarray and points.shape in ((3,), (2,)) and points.dtype == np.float64:
            # one point (the slow-down's case): np.clip of one value in Python (NaN passes through)
            s = (points[:2] - self.start[:2]) @ self._direction_xy
            return np.interp(min(max(float(s), 0.0), self._span_m), self.hull_s_m, self.hull_z_m)
        s = np.clip(self.along_m(points), 0.0, self._span_m)
        if len(self.hull_s_m) == 1:
            return np.full(np.shape(s), float(self.hull_z_m[0]))
        return np.interp(s, self.hull_s_m, self.hull_z_m)

    def clearance_m(self, heightmap: Heightmap, u: Any) -> np.ndarray:
        """Vertical clearance [m] of the bottom of the foot sphere over the terrain at ``u``:
        ``z - height(x, y) - foot_radius`` (+inf off the map)."""
        p = self.position(u)
        return heightmap.clearance_at(p) - self.foot_radius_m

    def min_clearance_m(self, heightmap: Heightmap, *, u_range: tuple[float, float] = (0.0, 1.0),
                        spacing_m: float = 0.005) -> float:
        """Smallest :meth:`clearance_m` over ``u`` in ``u_range``, sampled every ``spacing_m`` of
        arc length (at least 50 samples). The ends touch the ground (clearance ~ 0)."""
        u0, u1 = float(u_range[0]), float(u_range[1])
        n = max(50, int(math.ceil(self.length_m * max(u1 - u0, 0.0) / spacing_m)) + 1)
        return float(np.min(self.clearance_m(heightmap, np.linspace(u0, u1, n))))


def flight_foot_path(
    heightmap: Heightmap,
    start: Any,
    end: Any,
    *,
    lift_height_m: float,
    sample_spacing_m: float = 0.005,
    foot_radius_m: float = PARAMETERS.foot_radius_m,
    shape_preserving: bool = True,
) -> FootPath:
    """Appendix A.2: the flight foot's path from ``start (3,)`` to ``end (3,)`` (foot-sphere
    centres [m]) over ``heightmap``: the trapezoid raised ``lift_height_m`` [m] over the 1-D upper
    convex hull of the terrain (+ foot radius) sampled every ``sample_spacing_m`` [m] (5 mm, as in
    the thesis) along the x-y line, as a cubic spline with zero end tangents. Terrain samples off
    the map are skipped."""
    if not isinstance(heightmap, Heightmap):
        raise InvalidInputError("heightmap", "must be a Heightmap", type(heightmap).__name__)
    a = _point(start, "start")
    b = _point(end, "end")
    for name, v in (("lift_height_m", lift_height_m), ("sample_spacing_m", sample_spacing_m), ("foot_radius_m", foot_radius_m)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v) or v < 0:
            raise InvalidInputError(name, "must be a finite non-negative number [m]", v)
    if not sample_spacing_m > 0:
        raise InvalidInputError("sample_spacing_m", "must be positive [m]", sample_spacing_m)
    lift = float(lift_height_m)
    r = float(foot_radius_m)

    dxy = b[:2] - a[:2]
    span = float(math.hypot(dxy[0], dxy[1]))
    direction = dxy / span if span > 1e-9 else np.array([1.0, 0.0])
    n = max(1, int(math.ceil(span / sample_spacing_m - 1e-9)))
    s = np.linspace(0.0, span, n + 1)
    xy = a[:2] + s[:, None] * direction
    z = heightmap.height_at(xy) + r
    z[0] = a[2] if not math.isfinite(z[0]) else max(z[0], a[2])
    z[-1] = b[2] if not math.isfinite(z[-1]) else max(z[-1], b[2])
    if span <= 1e-9:
        hs, hz = np.array([0.0]), np.array([max(z[0], z[-1])])
    else:
        idx = upper_convex_hull_1d(s, z)
        hs, hz = s[idx], z[idx]

    # waypoints: start, above the hull vertices (the first is above start, the last above end), end
    above = np.column_stack([a[0] + hs * direction[0], a[1] + hs * direction[1], hz + lift])
    if span <= 1e-9:
        above[0, :2] = 0.5 * (a[:2] + b[:2])
    pts = [a]
    for p in above:
        if np.linalg.norm(p - pts[-1]) > 1e-9:
            pts.append(p)
    if np.linalg.norm(b - pts[-1]) > 1e-9:
        pts.append(b)
    W = np.asarray(pts)
    if len(W) < 2:  # start == end and no lift: a path that stays put
        W = np.vstack([a, b + 1e-9])
    chord = np.linalg.norm(np.diff(W, axis=0), axis=1)
    u = np.concatenate([[0.0], np.cumsum(chord)]) / chord.sum()
    u[-1] = 1.0
    if shape_preserving:
        if len(W) >= 3:
            tangents = PchipInterpolator(u, W, axis=0).derivative()(u)
        else:
            tangents = np.zeros_like(W)
        tangents[0] = 0.0
        tangents[-1] = 0.0
        spline = CubicHermiteSpline(u, W, tangents, axis=0)
    else:
        spline = CubicSpline(u, W, axis=0, bc_type="clamped")
    coeffs = np.array(spline.c)  # (4, K-1, 3)
    coeffs.setflags(write=False)
    samples = spline(np.linspace(0.0, 1.0, _LENGTH_SAMPLES + 1))
    length = float(np.linalg.norm(np.diff(samples, axis=0), axis=1).sum())
    # the point above the target is the last waypoint before the end
    descent_u = float(u[-2]) if len(u) >= 3 else 0.0

    def ro(x: np.ndarray) -> np.ndarray:
        x = np.array(x, dtype=np.float64)
        x.setflags(write=False)
        return x

    return FootPath(
        start=ro(a), end=ro(b), waypoints=ro(W), knots_u=ro(u), lift_height_m=lift, foot_radius_m=r,
        hull_s_m=ro(hs), hull_z_m=ro(hz), length_m=length, descent_start_u=descent_u,
        shape_preserving=bool(shape_preserving), _breaks=[float(x) for x in spline.x], _coeffs=coeffs,
        _direction_xy=ro(direction), _span_m=span,
    )
