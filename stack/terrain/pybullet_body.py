"""The terrain as a static PyBullet collision body (PyBullet through :mod:`stack._pybullet` only).

Default: a ``GEOM_HEIGHTFIELD``. Bullet triangulates a heightfield along the same anti-diagonal as
:class:`~stack.terrain.heightmap.Heightmap`, so vertical ray casts return the heightmap's heights
(``tests/test_terrain_pybullet.py``; measured errors in ``docs/terrain.md``). The alternative
``"mesh"`` (a concave ``GEOM_MESH`` of :class:`~stack.terrain.mesh.TerrainMesh`'s triangles) is
as exact but took longer to create (BVH build) and was no faster in contact-heavy steps, so the
heightfield is the default (measurements: ``.venv/bin/python scripts/bench_terrain.py``, ``docs/terrain.md``).

Bullet centres a heightfield on its bounding box, heights included: the body is placed at the
middle of the domain in x, y and at ``(min + max) / 2`` in z so that world heights match.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from stack._pybullet import pybullet as p
from stack.errors import InvalidInputError
from stack.terrain.heightmap import Heightmap

__all__ = ["TerrainBodyConfig", "TerrainBody", "create_terrain_body", "ray_heights"]

#: PyBullet's limit on rays per ``rayTestBatch`` call is 16384; stay well below.
_RAY_BATCH = 8192
#: ``createCollisionShape(vertices=..., indices=...)`` failed above ~524k indices (2^19) in
#: PyBullet 3.2.7 (501k worked, 536k did not); larger meshes are passed as an OBJ file.
_MAX_INLINE_INDICES = 500_000


@dataclass(frozen=True, kw_only=True)
class TerrainBodyConfig:
    """How the terrain becomes a PyBullet body.

    Attributes:
        kind: ``"heightfield"`` (default; ``GEOM_HEIGHTFIELD``) or ``"mesh"`` (concave ``GEOM_MESH``).
        lateral_friction: Coulomb friction coefficient of the terrain (PyBullet multiplies it with
            the other body's; LittleDog's rubber feet on the boards: about 1).
        restitution: bounciness, 0 for the boards.
        resolution_m: if set, the body is built from the heightmap resampled to this cell size [m]
            (coarser is faster in contact, see ``docs/terrain.md``); ``None``: the heightmap as is.
    """

    kind: str = "heightfield"
    lateral_friction: float = 1.0
    restitution: float = 0.0
    resolution_m: float | None = None


@dataclass(frozen=True)
class TerrainBody:
    """A terrain body in a PyBullet client.

    Attributes:
        body_id: the PyBullet body unique id.
        client_id: the physics client.
        heightmap: the surface the body was built from (after any resampling).
        kind: ``"heightfield"`` or ``"mesh"``.
    """

    body_id: int
    client_id: int
    heightmap: Heightmap
    kind: str


def create_terrain_body(heightmap: Heightmap, *, client_id: int, config: TerrainBodyConfig = TerrainBodyConfig()) -> TerrainBody:
    """Add ``heightmap`` as a static collision body (mass 0) to the PyBullet client ``client_id``."""
    if config.kind not in ("heightfield", "mesh"):
        raise InvalidInputError("kind", "must be 'heightfield' or 'mesh'", config.kind)
    for name in ("lateral_friction", "restitution"):
        value = getattr(config, name)
        if not (math.isfinite(value) and value >= 0.0):
            raise InvalidInputError(name, "must be a finite number >= 0", value)
    hm = heightmap if config.resolution_m is None else heightmap.resampled(config.resolution_m)
    if config.kind == "heightfield":
        shape = p.createCollisionShape(
            p.GEOM_HEIGHTFIELD,
            meshScale=[hm.resolution_m, hm.resolution_m, 1.0],
            heightfieldData=np.ascontiguousarray(hm.heights_m, dtype=np.float64).ravel().tolist(),
            numHeightfieldRows=hm.nx,  # Bullet's "rows" run along x
            numHeightfieldColumns=hm.ny,
            physicsClientId=client_id,
        )
        x0, y0, x1, y1 = hm.bounds_in_world
        position = [0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (hm.min_height_m + hm.max_height_m)]
    else:
        from stack.terrain.mesh import TerrainMesh

        mesh = TerrainMesh(hm)
        if mesh.faces.size <= _MAX_INLINE_INDICES:
            shape = p.createCollisionShape(
                p.GEOM_MESH,
                vertices=mesh.vertices_in_world.tolist(),
                indices=mesh.faces.ravel().tolist(),
                flags=p.GEOM_FORCE_CONCAVE_TRIMESH,
                physicsClientId=client_id,
            )
        else:  # too many indices for the in-memory call: go through an OBJ file
            with tempfile.TemporaryDirectory(prefix="stack-terrain-") as tmp:
                path = Path(tmp) / "terrain.obj"
                _write_obj(path, mesh.vertices_in_world, mesh.faces)
                shape = p.createCollisionShape(p.GEOM_MESH, fileName=str(path), flags=p.GEOM_FORCE_CONCAVE_TRIMESH,
                                               physicsClientId=client_id)
        position = [0.0, 0.0, 0.0]
    if shape < 0:
        raise InvalidInputError("heightmap", f"PyBullet refused the {config.kind} shape", hm.shape)
    body = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape, basePosition=position,
                             physicsClientId=client_id)
    p.changeDynamics(body, -1, lateralFriction=config.lateral_friction, restitution=config.restitution,
                     physicsClientId=client_id)
    return TerrainBody(body_id=body, client_id=client_id, heightmap=hm, kind=config.kind)


def ray_heights(body: TerrainBody, points_in_world: Any, *, margin_m: float = 1.0) -> np.ndarray:
    """Heights [m] of the PyBullet body under ``(N, 2)`` world points by vertical ray casts from
    ``margin_m`` above the highest to ``margin_m`` below the lowest sample; NaN where the ray hits
    nothing (or another body)."""
    pts = np.asarray(points_in_world, dtype=np.float64).reshape(-1, 2)
    top = body.heightmap.max_height_m + margin_m
    bottom = body.heightmap.min_height_m - margin_m
    out = np.full(pts.shape[0], np.nan)
    for start in range(0, pts.shape[0], _RAY_BATCH):
        chunk = pts[start:start + _RAY_BATCH]
        froms = np.column_stack([chunk, np.full(len(chunk), top)]).tolist()
        tos = np.column_stack([chunk, np.full(len(chunk), bottom)]).tolist()
        hits = p.rayTestBatch(froms, tos, physicsClientId=body.client_id)
        for k, hit in enumerate(hits):
            if hit[0] == body.body_id:
                out[start + k] = hit[3][2]
    return out


def _write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """A plain Wavefront OBJ (1-based faces), full float precision."""
    with open(path, "w", encoding="ascii") as handle:
        np.savetxt(handle, vertices, fmt="v %.17g %.17g %.17g")
        np.savetxt(handle, faces + 1, fmt="f %d %d %d")
