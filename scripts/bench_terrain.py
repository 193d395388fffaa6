"""Terrain measurements behind ``docs/terrain.md``: ``.venv/bin/python scripts/bench_terrain.py [--json OUT]``.

1. PyBullet body: vertical ray casts against the heightfield and the mesh body versus
   :meth:`Heightmap.height_at`; creation times; cost of a 1/500 s step with resting foot spheres
   and with a small PD-driven quadruped (pybullet_data's A1 at ``globalScaling`` 0.5, about
   LittleDog's size, until ``urdf/littledog.urdf`` exists) on the rocks board, against a plane.
2. Queries: heights / normals / patches, the numba grid sphere queries and the FCL sphere queries.
3. FCL versus the heightmap: signed distances, points and normals over random spheres.

Timings take the best of ``--repeats`` interleaved runs (the machine is shared).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["main"]

ROCKS_BOARD = Path(__file__).resolve().parents[1] / "terrains" / "boards" / "rocks_board.json"


def _rocks_heightmap(resolution_m: float | None = None):
    from stack.terrain.spec import build_heightmap, load_terrain_spec

    hm = build_heightmap(load_terrain_spec(ROCKS_BOARD))
    return hm if resolution_m is None or resolution_m == hm.resolution_m else hm.resampled(resolution_m)


# --------------------------------------------------------------------------- PyBullet
def _client():
    from stack._pybullet import pybullet as p

    c = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.81, physicsClientId=c)
    p.setTimeStep(1.0 / 500.0, physicsClientId=c)
    return p, c


def _ground(p, c, kind: str, hm):
    from stack.terrain.pybullet_body import TerrainBodyConfig, create_terrain_body

    if kind == "plane":
        shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
        p.createMultiBody(0, shape, basePosition=[0, 0, 0], physicsClientId=c)
        return 0.0
    create_terrain_body(hm, client_id=c, config=TerrainBodyConfig(kind=kind))
    return hm.max_height_m


def bench_rays(n_rays: int = 20000, seed: int = 0) -> dict[str, Any]:
    from stack.terrain.pybullet_body import TerrainBodyConfig, create_terrain_body, ray_heights
    from stack.terrain.registry import load_registered_heightmap

    out: dict[str, Any] = {}
    rng = np.random.default_rng(seed)
    for name in ("rocks_board", "board_gallery"):
        hm = load_registered_heightmap(name)
        x0, y0, x1, y1 = hm.bounds_in_world
        pts = rng.uniform([x0, y0], [x1, y1], (n_rays, 2))
        ref = hm.height_at(pts)
        for kind in ("heightfield", "mesh"):
            p, c = _client()
            t0 = time.perf_counter()
            body = create_terrain_body(hm, client_id=c, config=TerrainBodyConfig(kind=kind))
            created = time.perf_counter() - t0
            z = ray_heights(body, pts)
            p.disconnect(c)
            err = np.abs(z - ref)
            out[f"{name}/{kind}"] = {
                "cells": [hm.nx, hm.ny], "create_s": created, "rays": n_rays, "misses": int(np.isnan(z).sum()),
                "max_abs_err_m": float(np.nanmax(err)), "p99_abs_err_m": float(np.nanpercentile(err, 99)),
            }
    return out


def _spheres_step_us(kind: str, hm, *, n_spheres: int, radius_m: float, steps: int, breaking_m: float | None,
                     shape_kind: str = "sphere") -> float:
    """Cost of one 1/500 s step with ``n_spheres`` bodies resting on the ground [µs]: foot spheres,
    or lying leg-like capsules (r 8 mm, 8 cm long) or boxes (10 x 1.6 x 1.6 cm)."""
    p, c = _client()
    if breaking_m is not None:
        p.setPhysicsEngineParameter(contactBreakingThreshold=breaking_m, physicsClientId=c)
    top = _ground(p, c, kind, hm)
    if shape_kind == "sphere":
        shape = p.createCollisionShape(p.GEOM_SPHERE, radius=radius_m, physicsClientId=c)
    elif shape_kind == "capsule":
        shape = p.createCollisionShape(p.GEOM_CAPSULE, radius=0.008, height=0.08, physicsClientId=c)
    else:
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.05, 0.008, 0.008], physicsClientId=c)
    lying = p.getQuaternionFromEuler([0.0, math.pi / 2 if shape_kind == "capsule" else 0.0, 0.0])
    x0, y0, x1, y1 = hm.bounds_in_world
    rng = np.random.default_rng(1)
    for _ in range(n_spheres):
        xy = rng.uniform([x0 + 0.1, y0 + 0.1], [x1 - 0.1, y1 - 0.1])
        if kind == "plane":
            xy = xy - np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
        p.createMultiBody(0.7, shape, basePosition=[xy[0], xy[1], top + 0.03], baseOrientation=lying, physicsClientId=c)
    for _ in range(400):  # settle
        p.stepSimulation(physicsClientId=c)
    t0 = time.perf_counter()
    for _ in range(steps):
        p.stepSimulation(physicsClientId=c)
    wall = time.perf_counter() - t0
    p.disconnect(c)
    return wall / steps * 1e6


def _quadruped_rtf(kind: str, hm, *, seconds: float, breaking_m: float | None) -> dict[str, float]:
    """A1 at half scale standing under a Python joint PD at 500 Hz (targets at 100 Hz)."""
    import pybullet_data

    p, c = _client()
    if breaking_m is not None:
        p.setPhysicsEngineParameter(contactBreakingThreshold=breaking_m, physicsClientId=c)
    top = _ground(p, c, kind, hm)
    x0, y0, x1, y1 = hm.bounds_in_world
    centre = [0.0, 0.0] if kind == "plane" else [0.5 * (x0 + x1), 0.5 * (y0 + y1)]
    robot = p.loadURDF(os.path.join(pybullet_data.getDataPath(), "a1/a1.urdf"),
                       [centre[0], centre[1], top + 0.2], globalScaling=0.5, physicsClientId=c)
    joints = [j for j in range(p.getNumJoints(robot, physicsClientId=c))
              if p.getJointInfo(robot, j, physicsClientId=c)[2] == p.JOINT_REVOLUTE]
    target = np.array([0.0, 0.8, -1.6] * 4)
    for j, q in zip(joints, target):
        p.resetJointState(robot, j, q, physicsClientId=c)
    p.setJointMotorControlArray(robot, joints, p.VELOCITY_CONTROL, forces=[0.0] * len(joints), physicsClientId=c)
    kp, kd, limit = 60.0, 1.0, 33.0
    steps = int(round(seconds * 500))
    contacts = 0
    t0 = time.perf_counter()
    for k in range(steps):
        states = p.getJointStates(robot, joints, physicsClientId=c)
        q = np.fromiter((s[0] for s in states), float, len(joints))
        dq = np.fromiter((s[1] for s in states), float, len(joints))
        tau = np.clip(kp * (target - q) - kd * dq, -limit, limit)
        p.setJointMotorControlArray(robot, joints, p.TORQUE_CONTROL, forces=tau.tolist(), physicsClientId=c)
        p.stepSimulation(physicsClientId=c)
        if k % 50 == 0:
            contacts += len(p.getContactPoints(robot, physicsClientId=c))
    wall = time.perf_counter() - t0
    z = p.getBasePositionAndOrientation(robot, physicsClientId=c)[0][2]
    p.disconnect(c)
    return {"realtime_factor": seconds / wall, "body_above_top_m": z - top, "mean_contacts": contacts / math.ceil(steps / 50)}


def bench_stepping(repeats: int = 3, steps: int = 3000) -> dict[str, Any]:
    out: dict[str, Any] = {"spheres_us_per_step": {}, "quadruped": {}}
    maps = {r: _rocks_heightmap(r) for r in (0.005, 0.01)}
    configs = [("plane", 0.005, None), ("heightfield", 0.005, None), ("mesh", 0.005, None),
               ("heightfield", 0.01, None), ("mesh", 0.01, None), ("heightfield", 0.005, 0.005)]
    best: dict[str, float] = {}
    for _ in range(repeats):
        for kind, res, breaking in configs:
            key = f"{kind}@{res * 1000:g}mm" + ("" if breaking is None else f",breaking={breaking}")
            for n in (0, 4):
                t = _spheres_step_us(kind, maps[res], n_spheres=n, radius_m=0.0103, steps=steps, breaking_m=breaking)
                best[f"{key}/{n}"] = min(best.get(f"{key}/{n}", math.inf), t)
    out["spheres_us_per_step"] = best
    shapes: dict[str, float] = {}
    for _ in range(repeats):
        for shape_kind in ("sphere", "capsule", "box"):
            for kind, res in (("plane", 0.005), ("heightfield", 0.005), ("heightfield", 0.01)):
                key = f"{shape_kind}/{kind}@{res * 1000:g}mm"
                t = _spheres_step_us(kind, maps[res], n_spheres=4, radius_m=0.0103, steps=max(steps // 3, 300),
                                     breaking_m=None, shape_kind=shape_kind)
                shapes[key] = min(shapes.get(key, math.inf), t)
    out["four_resting_shapes_us_per_step"] = shapes
    quad: dict[str, Any] = {}
    for _ in range(repeats):
        for kind, res, breaking in configs:
            key = f"{kind}@{res * 1000:g}mm" + ("" if breaking is None else f",breaking={breaking}")
            r = _quadruped_rtf(kind, maps[res], seconds=4.0, breaking_m=breaking)
            if key not in quad or r["realtime_factor"] > quad[key]["realtime_factor"]:
                quad[key] = r
    out["quadruped"] = quad
    return out


# --------------------------------------------------------------------------- queries
def _best_time(fn, repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_queries(repeats: int = 5, seed: int = 0) -> dict[str, Any]:
    from stack.terrain.mesh import TerrainMesh
    from stack.terrain.queries import grid_sphere_queries

    hm = _rocks_heightmap()
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = hm.bounds_in_world
    n = 100_000
    pts = rng.uniform([x0, y0], [x1, y1], (n, 2))
    out: dict[str, Any] = {"cells": [hm.nx, hm.ny]}
    out["height_at_100k_s"] = _best_time(lambda: hm.height_at(pts), repeats)
    out["normal_at_100k_s"] = _best_time(lambda: hm.normal_at(pts), repeats)
    out["height_at_single_us"] = _best_time(lambda: [hm.height_at(pts[i]) for i in range(1000)], repeats) * 1e3
    centres = pts[:100]
    out["patches_100x21x21_s"] = _best_time(lambda: hm.height_patches(centres, rng.uniform(0, 6.28, 100), half_size_m=0.1, cells=21), repeats)
    t0 = time.perf_counter()
    mesh = TerrainMesh(hm)
    out["mesh_and_bvh_build_s"] = time.perf_counter() - t0
    m = 2000
    xy = rng.uniform([x0 + 0.02, y0 + 0.02], [x1 - 0.02, y1 - 0.02], (m, 2))
    grid_sphere_queries(hm, np.c_[xy[:2], np.zeros(2)], 0.01)  # compile / load the numba cache
    for label, dz in (("separated_2cm", 0.02), ("penetrating_half_r", -0.005), ("mixed", None)):
        r = 0.0103
        if dz is None:
            z = hm.height_at(xy) + rng.uniform(-0.02, 0.04, m)
        else:
            z = hm.height_at(xy) + r + dz if dz > 0 else hm.height_at(xy) + r * 0.5
        centers = np.c_[xy, z]
        k = 300
        out[f"fcl_sphere_us/{label}"] = _best_time(lambda: mesh.sphere_queries(centers[:k], r), 2) / k * 1e6
        out[f"grid_sphere_us/{label}"] = _best_time(lambda: grid_sphere_queries(hm, centers, r), repeats) / m * 1e6
        out[f"grid_sphere_bounded_5cm_us/{label}"] = _best_time(
            lambda: grid_sphere_queries(hm, centers, r, max_distance_m=0.05), repeats) / m * 1e6
    return out


def bench_agreement(n: int = 3000, seed: int = 0) -> dict[str, Any]:
    """FCL sphere answers versus the heightmap (numba exact closest point; analytic on planes)."""
    import fcl

    from stack.terrain.mesh import TerrainMesh
    from stack.terrain.queries import grid_sphere_queries
    from stack.terrain.registry import load_registered_heightmap

    out: dict[str, Any] = {}
    rng = np.random.default_rng(seed)
    for name in ("rocks_board", "board_gallery"):
        hm = load_registered_heightmap(name)
        mesh = TerrainMesh(hm)
        x0, y0, x1, y1 = hm.bounds_in_world
        xy = rng.uniform([x0, y0], [x1, y1], (n, 2))
        radii = rng.uniform(0.005, 0.03, n)
        z = hm.height_at(xy) + rng.uniform(-0.05, 0.06, n)
        centers = np.c_[xy, z]
        a = mesh.sphere_queries(centers, radii)
        b = grid_sphere_queries(hm, centers, radii)
        # FCL's own reported points, before the exact re-projection
        raw_contact_err, raw_distance_err = [], []
        for i in range(min(n, 600)):
            sphere = fcl.CollisionObject(fcl.Sphere(float(radii[i])), fcl.Transform(centers[i]))
            res = fcl.CollisionResult()
            fcl.collide(mesh.fcl_object, sphere, fcl.CollisionRequest(enable_contact=True, num_max_contacts=100000), res)
            if res.contacts:
                d = min(float(np.linalg.norm(np.asarray(ct.pos) - centers[i])) for ct in res.contacts)
                raw_contact_err.append(abs(d - float(np.linalg.norm(b.point_in_world[i] - centers[i]))))
            else:
                dres = fcl.DistanceResult()
                dist = fcl.distance(mesh.fcl_object, sphere, fcl.DistanceRequest(enable_nearest_points=True), dres)
                if not b.center_inside[i]:
                    raw_distance_err.append(abs(dist - b.distance_m[i]))
        out[name] = {
            "spheres": n,
            "penetrating": int((b.distance_m < 0).sum()),
            "centre_inside": int(b.center_inside.sum()),
            "max_abs_distance_diff_m": float(np.abs(a.distance_m - b.distance_m).max()),
            "max_abs_point_diff_m": float(np.abs(a.point_in_world - b.point_in_world).max()),
            "max_normal_angle_deg": float(np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", a.normal_in_world, b.normal_in_world), -1, 1))).max()),
            "raw_fcl_contact_closest_err_max_m": float(max(raw_contact_err, default=0.0)),
            "raw_fcl_contact_closest_err_nonzero": int(sum(e > 1e-9 for e in raw_contact_err)),
            "raw_fcl_contact_cases": len(raw_contact_err),
            "raw_fcl_distance_err_max_m": float(max(raw_distance_err, default=0.0)),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=".venv/bin/python scripts/bench_terrain.py", description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="also write the results to this JSON file")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--only", choices=("rays", "stepping", "queries", "agreement"), action="append")
    args = parser.parse_args(argv)
    parts = args.only or ["rays", "stepping", "queries", "agreement"]
    results: dict[str, Any] = {
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                    "load_avg_1min_at_start": os.getloadavg()[0]},
    }
    for part in parts:
        fn = {"rays": bench_rays, "stepping": lambda: bench_stepping(repeats=args.repeats),
              "queries": lambda: bench_queries(repeats=max(args.repeats, 3)), "agreement": bench_agreement}[part]
        t0 = time.perf_counter()
        results[part] = fn()
        results[part + "_wall_s"] = time.perf_counter() - t0
        print(json.dumps({part: results[part]}, indent=1), flush=True)
    results["machine"]["load_avg_1min_at_end"] = os.getloadavg()[0]
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
