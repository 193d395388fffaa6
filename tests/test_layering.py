"""Architecture rules: planners/ never imports PyBullet (and OMPL only in its wrapper); policies
and the plant interface import no simulator; planning never imports visualisation."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module.split(".")[0] if node.level == 0 else "")
            if node.level == 0 and node.module.startswith("stack."):
                names.add(node.module)
    return names


def test_planners_import_no_simulator_no_figures():
    for path in (ROOT / "planners").rglob("*.py"):
        mods = imported_modules(path)
        assert "pybullet" not in mods, path
        assert "matplotlib" not in mods, path
        assert not any(m.startswith("stack") for m in mods), f"{path} must stay generic (no stack imports)"
        if path.name != "ompl_wrapper.py":
            assert "ompl" not in mods, path


def test_only_the_backend_module_imports_pybullet():
    for path in (ROOT / "stack").rglob("*.py"):
        if path.name == "_pybullet.py":
            continue
        assert "pybullet" not in imported_modules(path), f"{path}: import it via stack._pybullet"


def test_policy_side_modules_import_no_simulator():
    for name in ("plant.py", "rollout.py", "path_follower.py", "env.py", "physics.py", "layout.py", "geometry.py"):
        mods = imported_modules(ROOT / "stack" / "maze" / name)
        assert "stack._pybullet" not in mods and "pybullet" not in mods and "ompl" not in mods, name
        assert "matplotlib" not in mods and "stack.maze.figures" not in mods, name


def test_the_maze_model_satisfies_the_planners_model_interface():
    import numpy as np

    import planners
    from stack.maze import registry
    from stack.maze.physics import STATUS_GOAL, STATUS_HOLE, STATUS_RUNNING, MazeModel

    model = MazeModel(registry.load_registered("maze_a"))
    assert isinstance(model, planners.BatchModel)
    step = model.step_batch(np.array([[0.05, 0.05, 0.0, 0.0]]), np.array([0.002, 0.0]))
    assert isinstance(step, planners.BatchStep)
    assert (STATUS_RUNNING, STATUS_GOAL, STATUS_HOLE) == (planners.STATUS_RUNNING, planners.STATUS_GOAL, planners.STATUS_FAILED)
