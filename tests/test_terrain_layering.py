"""Terrain layering: pictures only in figures.py, PyBullet only through stack._pybullet (in
pybullet_body.py and the bench), the format / query modules import no simulator and no plotting."""

from __future__ import annotations

from pathlib import Path

from test_layering import imported_modules

TERRAIN = Path(__file__).resolve().parents[1] / "stack" / "terrain"


def test_only_figures_import_matplotlib():
    for path in TERRAIN.rglob("*.py"):
        mods = imported_modules(path)
        if path.name != "figures.py":
            assert "matplotlib" not in mods and "stack.terrain.figures" not in mods, path


def test_simulator_imports_stay_in_the_body_module():
    for path in TERRAIN.rglob("*.py"):
        mods = imported_modules(path)
        assert "pybullet" not in mods, path
        if path.name not in ("pybullet_body.py", "bench.py"):
            assert "stack._pybullet" not in mods and "stack.terrain.pybullet_body" not in mods, path


def test_format_and_query_modules_are_light():
    for name in ("heightmap.py", "spec.py", "registry.py", "queries.py", "__init__.py"):
        mods = imported_modules(TERRAIN / name)
        assert not mods & {"fcl", "trimesh", "pybullet", "matplotlib", "stack._pybullet", "pybullet_data"}, name
