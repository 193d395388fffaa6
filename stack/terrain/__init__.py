"""Quadruped terrains (thesis §1.2.2, §3.4.3, §4.4-4.5, appendix E): heightmaps, board specs,
meshes and sphere queries. See ``docs/terrain.md``.

Modules:
    heightmap      the ``.npz`` exchange format, validation, height / normal / patch queries
    spec           the ``stack-terrain/1`` JSON spec and the board generators
    registry       the registered terrains in ``terrains/boards/``
    queries        numba sphere-vs-terrain queries on the heightmap (bumpers, appendix E)
    mesh           trimesh mesh and FCL BVH; FCL sphere distance / penetration queries
    pybullet_body  the terrain as a PyBullet heightfield (or mesh) body
    figures        pictures (matplotlib; never imported by planning or simulation)
    (measurements: scripts/bench_terrain.py, docs/terrain.md)

This package imports only the light modules; ``queries`` (numba), ``mesh`` (FCL) and
``pybullet_body`` (PyBullet) are imported where needed.
"""

from stack.terrain.heightmap import (
    Heightmap,
    TerrainFormatError,
    heightmap_from_arrays,
    load_heightmap,
    save_heightmap,
)
from stack.terrain.spec import (
    BoardSpec,
    TerrainSpec,
    build_heightmap,
    load_terrain_spec,
    parse_terrain_spec,
    save_terrain_spec,
)

__all__ = [
    "Heightmap",
    "TerrainFormatError",
    "heightmap_from_arrays",
    "load_heightmap",
    "save_heightmap",
    "BoardSpec",
    "TerrainSpec",
    "build_heightmap",
    "load_terrain_spec",
    "parse_terrain_spec",
    "save_terrain_spec",
]
