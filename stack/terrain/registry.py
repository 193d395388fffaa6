"""Registry of the quadruped terrains in ``terrains/boards/`` (thesis §3.4.3, §4.4.2, §4.5.2).

dm_control style, as :mod:`stack.maze.registry`: every ``*.json`` file in ``terrains/boards/`` is a
registered ``stack-terrain/1`` spec named by its file stem (``modular_rocks``, ``gap_rotated_boards``
...). The directory is found relative to the repository (the package is installed editable).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from stack.errors import InvalidInputError
from stack.terrain.heightmap import Heightmap
from stack.terrain.spec import TerrainSpec, build_heightmap, load_terrain_spec

__all__ = [
    "TERRAINS_DIR",
    "registered_terrains",
    "terrain_path",
    "load_registered",
    "load_registered_heightmap",
]

#: Where the registered terrain specs live: ``<repo>/terrains/boards``.
TERRAINS_DIR: Path = Path(__file__).resolve().parents[2] / "terrains" / "boards"


def registered_terrains() -> list[str]:
    """Names (file stems) of the registered terrain specs, sorted."""
    if not TERRAINS_DIR.is_dir():
        return []
    return sorted(p.stem for p in TERRAINS_DIR.glob("*.json") if p.is_file())


def terrain_path(name: str) -> Path:
    """Path of the registered spec ``name``.

    Raises:
        InvalidInputError: (field ``terrain``) when ``name`` is not registered; lists the known names.
    """
    known = registered_terrains()
    if not isinstance(name, str) or name not in known:
        listing = ", ".join(known) if known else "none"
        raise InvalidInputError("terrain", f"unknown terrain (known: {listing})", name)
    return TERRAINS_DIR / f"{name}.json"


def load_registered(name: str) -> TerrainSpec:
    """Load and validate the registered spec ``name``."""
    return load_terrain_spec(terrain_path(name))


@lru_cache(maxsize=16)
def _cached_heightmap(name: str, mtime_ns: int) -> Heightmap:
    return build_heightmap(load_registered(name))


def load_registered_heightmap(name: str) -> Heightmap:
    """The heightmap of the registered spec ``name`` (built once per process and file version)."""
    path = terrain_path(name)
    return _cached_heightmap(name, path.stat().st_mtime_ns)
