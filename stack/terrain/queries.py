"""Sphere-vs-terrain queries on the heightmap itself (appendix E's virtual bumpers), in numba.

The same answers as the FCL path of :class:`stack.terrain.mesh.TerrainMesh` (the tests hold them
to 1e-9 m), computed directly on the heightmap's triangles: for every sphere, the exact closest
point of the triangulated surface to the centre, searched over the grid squares that can hold it.
The vertical point ``(x, y, height(x, y))`` under (or over) the centre is a surface point, so the
closest point lies within that vertical distance in x and y; squares are culled with their bounding
boxes. About two orders of magnitude faster than going through FCL, vectorised over spheres.

The terrain is the solid below the surface (over the domain). Conventions: :class:`SphereQuery`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba as nb
import numpy as np

from stack.errors import InvalidInputError
from stack.terrain.heightmap import Heightmap

__all__ = ["SphereQuery", "grid_sphere_queries", "finish_sphere_query"]


@dataclass(frozen=True)
class SphereQuery:
    """Sphere-vs-terrain answers for ``N`` spheres (appendix E). Metres, world frame.

    Attributes:
        distance_m: ``(N,)`` signed clearance of the sphere surface: > 0 separated, < 0 penetrating;
            ``+inf`` when the terrain is farther than the query's ``max_distance_m``.
        penetration_m: ``(N,)`` ``max(0, -distance_m)``: how deep the terrain reaches into the sphere.
        point_in_world: ``(N, 3)`` the terrain point closest to the sphere centre (NaN beyond the bound).
        normal_in_world: ``(N, 3)`` unit outward normal: the direction that moves the sphere out of
            (or away from) the terrain -- from the point to the centre when the centre is above the
            surface, the reverse when it is below (NaN beyond the bound).
        center_inside: ``(N,)`` whether the centre itself is inside the terrain solid.
    """

    distance_m: np.ndarray
    penetration_m: np.ndarray
    point_in_world: np.ndarray
    normal_in_world: np.ndarray
    center_inside: np.ndarray

    @property
    def in_collision(self) -> np.ndarray:
        """``(N,)`` whether the sphere overlaps the terrain."""
        return self.distance_m < 0.0

    def __len__(self) -> int:
        return int(self.distance_m.shape[0])


def check_spheres(centers_in_world: Any, radii_m: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(N, 3)`` centres and ``(N,)`` radii as float64, validated."""
    centers = np.atleast_2d(np.asarray(centers_in_world, dtype=np.float64))
    if centers.ndim != 2 or centers.shape[1] != 3 or not np.isfinite(centers).all():
        raise InvalidInputError("centers_in_world", "must be finite with shape (N, 3)", centers.shape)
    try:
        radii = np.broadcast_to(np.asarray(radii_m, dtype=np.float64), (centers.shape[0],)).copy()
    except ValueError:
        raise InvalidInputError("radii_m", "must be a scalar or have shape (N,)", np.shape(radii_m)) from None
    if not (np.isfinite(radii).all() and (radii > 0).all()):
        raise InvalidInputError("radii_m", "must be finite and positive", None)
    return centers, radii


def finish_sphere_query(heightmap: Heightmap, centers: np.ndarray, radii: np.ndarray, points: np.ndarray,
                        inside: np.ndarray) -> SphereQuery:
    """Signed distances and outward normals from closest points (NaN rows: beyond the bound)."""
    offset = centers - points
    gap = np.sqrt(np.einsum("ij,ij->i", offset, offset))
    found = np.isfinite(gap)
    signed_center = np.where(inside, -gap, gap)
    distance = np.where(found, signed_center - radii, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        normal = np.where(inside[:, None], -offset, offset) / gap[:, None]
    degenerate = found & ~(gap > 1e-12)
    if degenerate.any():  # centre on the surface: the surface normal there
        fallback = heightmap.normal_at(points[degenerate], outside=math.nan)
        fallback[~np.isfinite(fallback).all(axis=1)] = (0.0, 0.0, 1.0)
        normal[degenerate] = fallback
    return SphereQuery(
        distance_m=distance,
        penetration_m=np.maximum(0.0, -distance),
        point_in_world=points,
        normal_in_world=normal,
        center_inside=inside,
    )


def grid_sphere_queries(heightmap: Heightmap, centers_in_world: Any, radii_m: Any, *,
                        max_distance_m: float = math.inf) -> SphereQuery:
    """Exact sphere-vs-terrain distance / penetration on the heightmap's triangles.

    Args:
        heightmap: the terrain.
        centers_in_world: ``(N, 3)`` or ``(3,)`` sphere centres [m].
        radii_m: scalar or ``(N,)`` radii [m], positive.
        max_distance_m: bounded query (appendix E): spheres whose clearance exceeds this get
            ``distance_m = +inf`` and NaN point / normal, and cost less. Default: unbounded.
    """
    centers, radii = check_spheres(centers_in_world, radii_m)
    if not (isinstance(max_distance_m, (int, float)) and max_distance_m >= 0.0) or math.isnan(max_distance_m):
        raise InvalidInputError("max_distance_m", "must be a number >= 0 (inf: unbounded)", max_distance_m)
    points, inside = _closest_points_kernel(
        np.ascontiguousarray(heightmap.heights_m), float(heightmap.resolution_m),
        float(heightmap.origin_in_world[0]), float(heightmap.origin_in_world[1]),
        centers, radii, float(max_distance_m),
    )
    return finish_sphere_query(heightmap, centers, radii, points, inside)


# --------------------------------------------------------------------------- kernel
@nb.njit(cache=True, inline="always")
def _closest_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Closest point on triangle abc to p (Ericson, Real-Time Collision Detection §5.1.5)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w


@nb.njit(cache=True, inline="always")
def surface_height_kernel(H, res, ox, oy, x, y, outside):  # pragma: no cover - compiled
    """:meth:`Heightmap.height_at` of one point ``(x, y)`` [m] on the grid ``H`` (resolution
    ``res``, origin ``(ox, oy)``), compiled, with the same arithmetic: exact on the triangulated
    surface; ``outside`` off the grid."""
    ny, nx = H.shape
    fx = (x - ox) / res
    fy = (y - oy) / res
    if not (fx >= 0.0 and fx <= nx - 1 and fy >= 0.0 and fy <= ny - 1):
        return outside
    ix = min(int(math.floor(fx)), nx - 2)
    iy = min(int(math.floor(fy)), ny - 2)
    tx = fx - ix
    ty = fy - iy
    h00 = H[iy, ix]
    h10 = H[iy, ix + 1]
    h01 = H[iy + 1, ix]
    h11 = H[iy + 1, ix + 1]
    if tx + ty <= 1.0:
        return h00 + tx * (h10 - h00) + ty * (h01 - h00)
    return h11 + (1.0 - tx) * (h01 - h11) + (1.0 - ty) * (h10 - h11)


@nb.njit(cache=True)
def _closest_points_kernel(H, res, ox, oy, centers, radii, bound):
    ny, nx = H.shape
    n = centers.shape[0]
    points = np.full((n, 3), np.nan)
    inside = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        px, py, pz = centers[i, 0], centers[i, 1], centers[i, 2]
        fx = (px - ox) / res
        fy = (py - oy) / res
        best = np.inf
        bx_, by_, bz_ = np.nan, np.nan, np.nan
        if fx >= 0.0 and fx <= nx - 1 and fy >= 0.0 and fy <= ny - 1:
            h = surface_height_kernel(H, res, ox, oy, px, py, np.nan)
            inside[i] = pz < h
            vertical = abs(pz - h)
            best = vertical * vertical
            bx_, by_, bz_ = px, py, h
            if not inside[i] and vertical - radii[i] > bound:
                best = (radii[i] + bound) ** 2  # the vertical point is beyond the bound
                bx_, by_, bz_ = np.nan, np.nan, np.nan
        else:
            # Outside the domain: the surface point at the nearest domain position bounds the search.
            cxp = min(max(fx, 0.0), nx - 1.0)
            cyp = min(max(fy, 0.0), ny - 1.0)
            jx = int(round(cxp))
            jy = int(round(cyp))
            qx, qy, qz = ox + jx * res, oy + jy * res, H[jy, jx]
            d = (qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2
            limit = (radii[i] + bound) ** 2 if bound < np.inf else np.inf
            if d <= limit:
                best = d
                bx_, by_, bz_ = qx, qy, qz
            else:
                best = limit
        reach = math.sqrt(best) if best < np.inf else np.inf
        if reach < np.inf:
            x_lo = max(int(math.floor((px - reach - ox) / res)), 0)
            x_hi = min(int(math.floor((px + reach - ox) / res)), nx - 2)
            y_lo = max(int(math.floor((py - reach - oy) / res)), 0)
            y_hi = min(int(math.floor((py + reach - oy) / res)), ny - 2)
        else:
            x_lo, x_hi, y_lo, y_hi = 0, nx - 2, 0, ny - 2
        for sy in range(y_lo, y_hi + 1):
            y0 = oy + sy * res
            y1 = y0 + res
            dy = max(y0 - py, 0.0, py - y1)
            if dy * dy >= best:
                continue
            for sx in range(x_lo, x_hi + 1):
                x0 = ox + sx * res
                x1 = x0 + res
                dx = max(x0 - px, 0.0, px - x1)
                dxy = dx * dx + dy * dy
                if dxy >= best:
                    continue
                h00 = H[sy, sx]
                h10 = H[sy, sx + 1]
                h01 = H[sy + 1, sx]
                h11 = H[sy + 1, sx + 1]
                zlo = min(min(h00, h10), min(h01, h11))
                zhi = max(max(h00, h10), max(h01, h11))
                dz = max(zlo - pz, 0.0, pz - zhi)
                if dxy + dz * dz >= best:
                    continue
                # lower triangle (00, 10, 01), upper (10, 11, 01)
                qx, qy, qz = _closest_on_triangle(px, py, pz, x0, y0, h00, x1, y0, h10, x0, y1, h01)
                d = (qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2
                if d < best:
                    best = d
                    bx_, by_, bz_ = qx, qy, qz
                qx, qy, qz = _closest_on_triangle(px, py, pz, x1, y0, h10, x1, y1, h11, x0, y1, h01)
                d = (qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2
                if d < best:
                    best = d
                    bx_, by_, bz_ = qx, qy, qz
        points[i, 0] = bx_
        points[i, 1] = by_
        points[i, 2] = bz_
    return points, inside
