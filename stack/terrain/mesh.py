"""The terrain as a triangle mesh: trimesh for geometry, an FCL BVH for sphere queries (appendix E).

The mesh has one vertex per heightmap sample and two triangles per grid square, cut along the
anti-diagonal exactly as :class:`~stack.terrain.heightmap.Heightmap` interpolates (and as Bullet
triangulates its heightfields), wound counter-clockwise seen from above (normals up).

The terrain is the solid **below** the surface: a point is inside when it lies over the domain and
below ``height(x, y)``. Sphere queries (appendix E's virtual bumpers: "is the sphere intersecting
the terrain and which point on the terrain is closest to its centre") report the signed clearance,
the penetration depth, the closest terrain point and the outward normal. FCL does the geometry:

* separated spheres: ``fcl.distance`` (correct while the objects do not overlap);
* overlapping spheres: ``fcl.collide`` with contacts -- ``fcl.distance`` is wrong under penetration
  (``TOOLCHAIN.md``). The contacts name every triangle the sphere touches; the closest point is the
  nearest point over those triangles (recomputed exactly, because FCL's sphere-triangle contact
  point is the last edge within the radius, not always the nearest, when the centre projects
  outside a triangle);
* a sphere entirely below the surface touches no triangle: FCL sees it as separated from the
  surface sheet, ``fcl.distance`` gives the distance to the surface, and the heightmap's
  inside test makes it a penetration.
"""

from __future__ import annotations

import math
from typing import Any

import fcl
import numpy as np

from stack.terrain.heightmap import Heightmap
from stack.terrain.queries import SphereQuery, check_spheres, finish_sphere_query

__all__ = [
    "grid_triangles",
    "TerrainMesh",
    "SphereQuery",
    "closest_points_on_triangles",
]


def grid_triangles(nx: int, ny: int) -> np.ndarray:
    """``(2 (nx-1)(ny-1), 3)`` int32 vertex indices (vertex ``iy * nx + ix``) of the grid's
    triangles: for square ``(ix, iy)``, ``(00, 10, 01)`` then ``(10, 11, 01)``; the triangles of
    square ``(ix, iy)`` are ``2 * (iy * (nx - 1) + ix)`` and the next one."""
    idx = np.arange(nx * ny, dtype=np.int64).reshape(ny, nx)
    v00 = idx[:-1, :-1]
    v10 = idx[:-1, 1:]
    v01 = idx[1:, :-1]
    v11 = idx[1:, 1:]
    lower = np.stack([v00, v10, v01], axis=-1)
    upper = np.stack([v10, v11, v01], axis=-1)
    return np.stack([lower, upper], axis=2).reshape(-1, 3).astype(np.int32)


def closest_points_on_triangles(points: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest points on triangles ``(a, b, c)`` to ``points`` (all ``(N, 3)``), vectorised
    (Ericson, *Real-Time Collision Detection*, §5.1.5)."""
    p = np.asarray(points, dtype=np.float64)
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        v_face = vb * denom
        w_face = vc * denom
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    result = a + ab * v_face[:, None] + ac * w_face[:, None]  # interior
    # Regions, most specific last so they override.
    edge_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    result = np.where(edge_bc[:, None], b + (c - b) * t_bc[:, None], result)
    edge_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    result = np.where(edge_ac[:, None], a + ac * t_ac[:, None], result)
    edge_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    result = np.where(edge_ab[:, None], a + ab * t_ab[:, None], result)
    vert_c = (d6 >= 0) & (d5 <= d6)
    result = np.where(vert_c[:, None], c, result)
    vert_b = (d3 >= 0) & (d4 <= d3)
    result = np.where(vert_b[:, None], b, result)
    vert_a = (d1 <= 0) & (d2 <= 0)
    result = np.where(vert_a[:, None], a, result)
    return result


class TerrainMesh:
    """A heightmap's triangle mesh with its trimesh and FCL representations.

    Args:
        heightmap: the terrain.
        max_contacts: first contact budget of a penetration query; doubled until FCL returns fewer.
    """

    def __init__(self, heightmap: Heightmap, *, max_contacts: int = 1024) -> None:
        self.heightmap = heightmap
        X, Y = np.meshgrid(heightmap.x_m, heightmap.y_m)
        self.vertices_in_world = np.stack([X.ravel(), Y.ravel(), heightmap.heights_m.ravel()], axis=1)
        self.vertices_in_world.setflags(write=False)
        self.faces = grid_triangles(heightmap.nx, heightmap.ny)
        self.faces.setflags(write=False)
        self._max_contacts = int(max_contacts)
        self._bvh = fcl.BVHModel()
        self._bvh.beginModel(self.vertices_in_world.shape[0], self.faces.shape[0])
        self._bvh.addSubModel(np.ascontiguousarray(self.vertices_in_world), np.ascontiguousarray(self.faces))
        self._bvh.endModel()
        self.fcl_object = fcl.CollisionObject(self._bvh, fcl.Transform())
        self._spheres: dict[float, Any] = {}

    # ----------------------------------------------------------------- shapes
    @property
    def n_triangles(self) -> int:
        return int(self.faces.shape[0])

    def to_trimesh(self):
        """The surface as a ``trimesh.Trimesh`` (vertices and faces as here, not merged or reordered)."""
        import trimesh

        return trimesh.Trimesh(vertices=np.array(self.vertices_in_world), faces=np.array(self.faces), process=False)

    def triangle_corners(self, triangle: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World corners ``(a, b, c)``, each ``(K, 3)``, of triangle indices ``triangle``."""
        tri = self.faces[np.asarray(triangle, dtype=np.intp)]
        v = self.vertices_in_world
        return v[tri[..., 0]], v[tri[..., 1]], v[tri[..., 2]]

    # ----------------------------------------------------------------- queries
    def _sphere_object(self, radius_m: float):
        obj = self._spheres.get(radius_m)
        if obj is None:
            if len(self._spheres) > 256:
                self._spheres.clear()
            obj = fcl.CollisionObject(fcl.Sphere(radius_m), fcl.Transform())
            self._spheres[radius_m] = obj
        return obj

    def _touching_triangles(self, sphere) -> np.ndarray:
        budget = self._max_contacts
        while True:
            request = fcl.CollisionRequest(enable_contact=True, num_max_contacts=budget)
            result = fcl.CollisionResult()
            fcl.collide(self.fcl_object, sphere, request, result)
            if len(result.contacts) < budget:
                return np.fromiter((ct.b1 for ct in result.contacts), dtype=np.intp, count=len(result.contacts))
            budget *= 4

    def sphere_queries(self, centers_in_world: Any, radii_m: Any) -> SphereQuery:
        """Distance / penetration of spheres against the terrain (see the module docstring).

        Args:
            centers_in_world: ``(N, 3)`` (or ``(3,)``) sphere centres [m].
            radii_m: scalar or ``(N,)`` radii [m], positive.
        """
        centers, radii = check_spheres(centers_in_world, radii_m)
        n = centers.shape[0]
        points = np.empty((n, 3))
        inside = self.heightmap.clearance_at(centers, outside=math.inf) < 0.0
        distance_request = fcl.DistanceRequest(enable_nearest_points=True)
        for i in range(n):
            sphere = self._sphere_object(float(radii[i]))
            sphere.setTranslation(centers[i])
            triangles = self._touching_triangles(sphere)
            if triangles.size:
                a, b, c = self.triangle_corners(triangles)
                candidates = closest_points_on_triangles(np.broadcast_to(centers[i], a.shape), a, b, c)
                best = int(np.argmin(np.einsum("ij,ij->i", candidates - centers[i], candidates - centers[i])))
                points[i] = candidates[best]
            else:
                result = fcl.DistanceResult()
                fcl.distance(self.fcl_object, sphere, distance_request, result)
                # The terrain side is o1 at the identity transform: its nearest point is in the world
                # frame. Re-project it onto its triangle (and neighbours) for an exact point.
                points[i] = self._refine(centers[i], int(result.b1), np.asarray(result.nearest_points[0], dtype=np.float64))
        return finish_sphere_query(self.heightmap, centers, radii, points, inside)

    def sphere_query(self, center_in_world: Any, radius_m: float) -> SphereQuery:
        """One sphere (a :class:`SphereQuery` of length 1)."""
        return self.sphere_queries(np.asarray(center_in_world, dtype=np.float64).reshape(1, 3), radius_m)

    def _refine(self, center: np.ndarray, triangle: int, fcl_point: np.ndarray) -> np.ndarray:
        """Exact closest point among ``triangle`` and the triangles around it (FCL reports the
        nearest triangle; its nearest point is recomputed here)."""
        hm = self.heightmap
        n_squares_x = hm.nx - 1
        if 0 <= triangle < self.n_triangles:
            square = triangle // 2
            sx, sy = square % n_squares_x, square // n_squares_x
        else:  # pragma: no cover - FCL always names a triangle for a BVH
            fx = (fcl_point[0] - hm.origin_in_world[0]) / hm.resolution_m
            fy = (fcl_point[1] - hm.origin_in_world[1]) / hm.resolution_m
            sx, sy = int(np.clip(fx, 0, hm.nx - 2)), int(np.clip(fy, 0, hm.ny - 2))
        xs = np.arange(max(sx - 1, 0), min(sx + 2, hm.nx - 1))
        ys = np.arange(max(sy - 1, 0), min(sy + 2, hm.ny - 1))
        squares = (ys[:, None] * n_squares_x + xs[None, :]).ravel()
        triangles = np.concatenate([2 * squares, 2 * squares + 1])
        a, b, c = self.triangle_corners(triangles)
        candidates = closest_points_on_triangles(np.broadcast_to(center, a.shape), a, b, c)
        d2 = np.einsum("ij,ij->i", candidates - center, candidates - center)
        return candidates[int(np.argmin(d2))]
