"""The terrain mesh (trimesh, FCL BVH) and sphere distance / penetration queries against the
heightmap's ground truth (appendix E's virtual bumpers)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stack.errors import InvalidInputError
from stack.terrain.heightmap import Heightmap, heightmap_from_arrays
from stack.terrain.mesh import TerrainMesh, closest_points_on_triangles, grid_triangles
from stack.terrain.queries import grid_sphere_queries
from stack.terrain.registry import load_registered_heightmap


@pytest.fixture(scope="module")
def gallery():
    hm = load_registered_heightmap("board_gallery")
    return hm, TerrainMesh(hm)


@pytest.fixture(scope="module")
def rocks():
    hm = load_registered_heightmap("rocks_board")
    return hm, TerrainMesh(hm)


def slope_map(gx=0.25, gy=-0.1, res=0.01, n=(41, 61)) -> Heightmap:
    x = res * np.arange(n[1])
    y = res * np.arange(n[0])
    X, Y = np.meshgrid(x, y)
    return Heightmap(heights_m=0.05 + gx * X + gy * Y, resolution_m=res, origin_in_world=(0.0, 0.0))


def brute_force_distances(mesh: TerrainMesh, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Signed sphere clearance from the closest point over every triangle (numpy, no FCL)."""
    a, b, c = mesh.triangle_corners(np.arange(mesh.n_triangles))
    out = np.empty(len(centers))
    for i, p in enumerate(centers):
        q = closest_points_on_triangles(np.broadcast_to(p, a.shape), a, b, c)
        d = np.sqrt(np.einsum("ij,ij->i", q - p, q - p)).min()
        below = mesh.heightmap.clearance_at(p[None])[0] < 0
        out[i] = (-d if below else d) - radii[i]
    return out


# --------------------------------------------------------------------------- mesh
def test_grid_triangles_are_the_heightmap_triangles():
    faces = grid_triangles(3, 2)
    assert faces.dtype == np.int32 and faces.tolist() == [[0, 1, 3], [1, 4, 3], [1, 2, 4], [2, 5, 4]]


def test_trimesh_surface_equals_the_heightmap(gallery):
    hm, mesh = gallery
    tm = mesh.to_trimesh()
    assert len(tm.vertices) == hm.nx * hm.ny and len(tm.faces) == 2 * (hm.nx - 1) * (hm.ny - 1)
    assert (tm.face_normals[:, 2] > 0).all()  # counter-clockwise from above
    assert np.allclose(tm.face_normals, hm.normal_at(tm.triangles_center[:, :2]), atol=1e-12)
    # Random points on random triangles: the heightmap gives their exact height.
    rng = np.random.default_rng(0)
    tri = rng.integers(0, len(tm.faces), 5000)
    w = rng.dirichlet([1, 1, 1], 5000)
    pts = np.einsum("ij,ijk->ik", w, tm.triangles[tri])
    assert np.abs(hm.height_at(pts[:, :2]) - pts[:, 2]).max() < 1e-12


# --------------------------------------------------------------------------- sphere queries
def test_spheres_over_a_plane_match_the_analytic_clearance():
    hm = slope_map()
    mesh = TerrainMesh(hm)
    n = np.array([-0.25, 0.1, 1.0]) / np.linalg.norm([-0.25, 0.1, 1.0])
    rng = np.random.default_rng(1)
    m = 400
    xy = rng.uniform(0.15, 0.25, (m, 2))  # well inside: the closest point is on the plane
    radii = rng.uniform(0.005, 0.05, m)
    clearance = rng.uniform(-0.9, 1.5, m) * radii  # sphere-surface clearance along the normal
    on_plane = np.c_[xy, hm.height_at(xy)]
    centers = on_plane + (radii + clearance)[:, None] * n
    for answer in (mesh.sphere_queries(centers, radii), grid_sphere_queries(hm, centers, radii)):
        assert np.abs(answer.distance_m - clearance).max() < 1e-12
        assert np.abs(answer.penetration_m - np.maximum(0, -clearance)).max() < 1e-12
        assert np.abs(answer.point_in_world - on_plane).max() < 1e-12
        assert np.abs(answer.normal_in_world - n).max() < 1e-9
        assert (answer.in_collision == (clearance < 0)).all()
        assert (answer.center_inside == (radii + clearance < 0)).all()


def test_deeply_buried_spheres_are_penetrating():
    hm = slope_map(gx=0.0, gy=0.0)
    mesh = TerrainMesh(hm)
    centers = np.array([[0.3, 0.2, 0.05 - 0.2], [0.3, 0.2, 0.05 - 0.02]])
    for answer in (mesh.sphere_queries(centers, 0.01), grid_sphere_queries(hm, centers, 0.01)):
        assert answer.distance_m == pytest.approx([-0.21, -0.03])
        assert answer.center_inside.all()
        assert np.allclose(answer.normal_in_world, [0, 0, 1]) and np.allclose(answer.point_in_world[:, 2], 0.05)


def test_fcl_and_grid_queries_agree_on_rough_terrain(gallery):
    hm, mesh = gallery
    rng = np.random.default_rng(2)
    m = 600
    x0, y0, x1, y1 = hm.bounds_in_world
    xy = rng.uniform([x0 - 0.03, y0 - 0.03], [x1 + 0.03, y1 + 0.03], (m, 2))
    radii = rng.uniform(0.005, 0.03, m)
    centers = np.c_[xy, hm.height_at(xy, outside=0.0) + rng.uniform(-0.06, 0.08, m)]
    fcl_answer = mesh.sphere_queries(centers, radii)
    grid = grid_sphere_queries(hm, centers, radii)
    assert 0.2 < fcl_answer.in_collision.mean() < 0.8 and fcl_answer.center_inside.any()
    assert np.abs(fcl_answer.distance_m - grid.distance_m).max() < 1e-9
    assert np.abs(fcl_answer.point_in_world - grid.point_in_world).max() < 1e-9
    cosines = np.einsum("ij,ij->i", fcl_answer.normal_in_world, grid.normal_in_world)
    assert cosines.min() > 1 - 1e-9
    assert np.allclose(np.linalg.norm(grid.normal_in_world, axis=1), 1.0)
    # The closest point is on the surface and the normal points from it to the centre (or back).
    assert np.abs(hm.height_at(grid.point_in_world[:, :2], outside=np.nan) - grid.point_in_world[:, 2])[
        hm.contains(grid.point_in_world)].max() < 1e-12
    offset = centers - grid.point_in_world
    gap = np.linalg.norm(offset, axis=1)
    sign = np.where(grid.center_inside, -1.0, 1.0)
    assert np.allclose(sign * gap - radii, grid.distance_m, atol=1e-12)
    assert np.allclose(sign[:, None] * offset / gap[:, None], grid.normal_in_world, atol=1e-9)


def test_grid_queries_equal_brute_force_over_every_triangle(rocks):
    hm, mesh = rocks
    rng = np.random.default_rng(5)
    m = 80
    xy = rng.uniform(-0.02, 0.63, (m, 2))
    radii = rng.uniform(0.005, 0.03, m)
    centers = np.c_[xy, hm.height_at(xy, outside=0.0) + rng.uniform(-0.05, 0.08, m)]
    grid = grid_sphere_queries(hm, centers, radii)
    assert grid.in_collision.any() and (~grid.in_collision).any()
    assert np.abs(brute_force_distances(mesh, centers, radii) - grid.distance_m).max() < 1e-12


def test_bounded_grid_queries(rocks):
    hm, _ = rocks
    rng = np.random.default_rng(3)
    xy = rng.uniform(0.0, 0.61, (2000, 2))
    centers = np.c_[xy, hm.height_at(xy) + rng.uniform(-0.03, 0.2, 2000)]
    exact = grid_sphere_queries(hm, centers, 0.01)
    bounded = grid_sphere_queries(hm, centers, 0.01, max_distance_m=0.03)
    near = exact.distance_m <= 0.03
    assert near.any() and (~near).any()
    assert np.array_equal(bounded.distance_m[near], exact.distance_m[near])
    assert np.isinf(bounded.distance_m[~near]).all() and np.isnan(bounded.point_in_world[~near]).all()
    assert (bounded.penetration_m[~near] == 0).all()


def test_fcl_contacts_cover_every_touching_triangle(rocks):
    # More triangles touch a big sphere than the first contact budget; the budget grows.
    hm, _ = rocks
    mesh = TerrainMesh(hm, max_contacts=4)
    center = np.array([0.3, 0.3, float(hm.height_at([0.3, 0.3]))])
    a = mesh.sphere_query(center, 0.05)
    b = grid_sphere_queries(hm, center, 0.05)
    assert a.distance_m[0] == pytest.approx(b.distance_m[0], abs=1e-12)


def test_query_input_checks(rocks):
    hm, mesh = rocks
    for fn in (mesh.sphere_queries, lambda c, r: grid_sphere_queries(hm, c, r)):
        with pytest.raises(InvalidInputError, match="radii_m"):
            fn([[0.1, 0.1, 0.1]], 0.0)
        with pytest.raises(InvalidInputError, match="centers_in_world"):
            fn([[0.1, 0.1]], 0.01)
        with pytest.raises(InvalidInputError, match="centers_in_world"):
            fn([[0.1, math.nan, 0.1]], 0.01)
    with pytest.raises(InvalidInputError, match="max_distance_m"):
        grid_sphere_queries(hm, [0.1, 0.1, 0.1], 0.01, max_distance_m=-1.0)


def test_a_sphere_exactly_on_the_surface_gets_the_surface_normal():
    hm = heightmap_from_arrays(np.array([[0.0, 0.1], [0.0, 0.1]]), 0.1, (0.0, 0.0))
    center = [0.05, 0.02, 0.05]
    for answer in (TerrainMesh(hm).sphere_query(center, 0.01), grid_sphere_queries(hm, center, 0.01)):
        assert answer.distance_m[0] == pytest.approx(-0.01)
        assert np.allclose(answer.normal_in_world[0], np.array([-1.0, 0.0, 1.0]) / math.sqrt(2))
