"""The terrain as a PyBullet body: ray casts return the heightmap's heights; bodies rest on it."""

from __future__ import annotations

import numpy as np
import pytest

from stack._pybullet import pybullet as p
from stack.errors import InvalidInputError
from stack.terrain.pybullet_body import TerrainBodyConfig, create_terrain_body, ray_heights
from stack.terrain.registry import load_registered_heightmap
from stack.terrain.spec import build_heightmap, parse_terrain_spec


@pytest.fixture
def client():
    c = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.81, physicsClientId=c)
    yield c
    p.disconnect(c)


def random_points(hm, n, seed=0):
    x0, y0, x1, y1 = hm.bounds_in_world
    return np.random.default_rng(seed).uniform([x0, y0], [x1, y1], (n, 2))


@pytest.mark.parametrize("kind, tolerance_m", [("heightfield", 1e-8), ("mesh", 1e-5)])
def test_ray_casts_return_the_heightmap_heights(client, kind, tolerance_m):
    # An asymmetric terrain (nx != ny, off-origin, negative heights, rotated boards) catches axis
    # swaps, the wrong diagonal and the heightfield's vertical centring.
    spec = parse_terrain_spec({"format": "stack-terrain/1", "name": "t", "floor": -0.04, "margin": 0.03, "boards": [
        {"type": "modular_rocks", "position": [-1.0, 2.0], "seed": 5, "yaw_deg": 20},
        {"type": "barrier", "position": [-0.39, 2.0], "yaw_deg": -10, "size": [0.61, 0.4]}]})
    hm = build_heightmap(spec)
    assert hm.nx != hm.ny
    body = create_terrain_body(hm, client_id=client, config=TerrainBodyConfig(kind=kind))
    pts = random_points(hm, 4000)
    z = ray_heights(body, pts)
    assert not np.isnan(z).any()
    assert np.abs(z - hm.height_at(pts)).max() < tolerance_m
    lo, hi = p.getAABB(body.body_id, physicsClientId=client)
    assert lo[2] == pytest.approx(hm.min_height_m, abs=2e-3) and hi[2] == pytest.approx(hm.max_height_m, abs=2e-3)


def test_a_sphere_rests_on_the_heightfield_surface(client):
    hm = load_registered_heightmap("slopes")
    create_terrain_body(hm, client_id=client)
    p.setTimeStep(1 / 500, physicsClientId=client)
    radius = 0.0103
    shape = p.createCollisionShape(p.GEOM_SPHERE, radius=radius, physicsClientId=client)
    xy = [(0.3, 0.3), (2.1, 0.2)]  # flat boards at 0 m, a 7.5 deg ramp would roll it
    spheres = [p.createMultiBody(0.2, shape, basePosition=[x, y, 0.05], physicsClientId=client) for x, y in xy]
    for _ in range(500):
        p.stepSimulation(physicsClientId=client)
    for s, (x, y) in zip(spheres, xy):
        pos = p.getBasePositionAndOrientation(s, physicsClientId=client)[0]
        assert pos[2] - radius == pytest.approx(float(hm.height_at([pos[0], pos[1]])), abs=1e-3)
        assert np.hypot(pos[0] - x, pos[1] - y) < 1e-3


def test_coarser_physics_bodies_and_bad_configs(client):
    hm = load_registered_heightmap("rocks_board")
    body = create_terrain_body(hm, client_id=client, config=TerrainBodyConfig(resolution_m=0.01))
    assert body.heightmap.resolution_m == 0.01 and body.heightmap.nx == 62
    pts = random_points(hm, 500, seed=1)
    assert np.abs(ray_heights(body, pts) - body.heightmap.height_at(pts)).max() < 1e-8
    with pytest.raises(InvalidInputError, match="kind"):
        create_terrain_body(hm, client_id=client, config=TerrainBodyConfig(kind="plane"))
    with pytest.raises(InvalidInputError, match="lateral_friction"):
        create_terrain_body(hm, client_id=client, config=TerrainBodyConfig(lateral_friction=-1.0))
