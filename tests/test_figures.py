"""Maze pictures (thesis fig. 3.3 and fig. 3.7): files are written and not blank."""

from __future__ import annotations

import matplotlib.image as mpimg
import numpy as np
import pytest

from stack.maze.figures import capsule_outline, plot_maze, save_maze_figure
from stack.maze.layout import Wall
from stack.maze.registry import load_registered, registered_mazes
from stack.maze.trace import Trace


def _tiny_trace(maze, outcome: str = "goal") -> Trace:
    start = np.asarray(maze.start_m)
    steps = 12
    states = np.zeros((steps + 1, 4))
    states[:, 0] = start[0] + np.linspace(0.0, 0.03, steps + 1)
    states[:, 1] = start[1] + np.linspace(0.0, 0.01, steps + 1)
    states[:, 2] = 0.03 * 30 / steps
    actions = np.tile([[0.007, 0.0]], (steps, 1))
    actions[::2] = [0.001, -0.001]
    actions[3] = 0.0  # a zero action draws no arrow
    origins = states[:-1, 0:2] + 0.002
    return Trace(
        t=np.arange(steps + 1) / 30.0,
        states=states,
        actions=actions,
        outcome=outcome,
        maze_name=maze.name,
        maze_hash=maze.content_hash(),
        action_origins=origins,
    )


def _variance(path) -> float:
    image = mpimg.imread(path)
    return float(np.var(image[..., :3]))


@pytest.mark.parametrize("name", registered_mazes())
@pytest.mark.parametrize("with_trace", [False, True])
def test_png_written_and_not_blank(tmp_path, name, with_trace):
    maze = load_registered(name)
    trace = _tiny_trace(maze) if with_trace else None
    out = save_maze_figure(maze, tmp_path / "sub" / f"{name}.png", trace=trace, dpi=60)
    assert out.exists() and out.stat().st_size > 1000
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert _variance(out) > 1e-3


@pytest.mark.parametrize("outcome", ["goal", "hole", "timeout", "running"])
def test_trace_outcomes_and_goal_path_overlay(tmp_path, outcome):
    maze = load_registered("maze_a")
    ax = plot_maze(maze, trace=_tiny_trace(maze, outcome), show_goal_path=True, arrow_mm_per_n=4000.0)
    assert ax.get_aspect() == 1.0
    assert "mm" in ax.get_xlabel() and "mm" in ax.get_ylabel()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(outcome in label for label in labels)
    assert any("goal path" in label for label in labels)
    ax.figure.savefig(tmp_path / "x.png", dpi=50)
    assert _variance(tmp_path / "x.png") > 1e-3


def test_a_trace_changes_the_picture(tmp_path):
    maze = load_registered("maze_b")
    plain = save_maze_figure(maze, tmp_path / "plain.png", dpi=60)
    traced = save_maze_figure(maze, tmp_path / "traced.png", trace=_tiny_trace(maze), dpi=60)
    assert not np.array_equal(mpimg.imread(plain), mpimg.imread(traced))


def test_capsule_outline_has_true_width_and_rounded_ends():
    wall = Wall(start_m=(0.0, 0.0), end_m=(0.1, 0.0), thickness_m=0.004)
    outline = capsule_outline(wall)
    assert outline[:, 1].max() == pytest.approx(0.002) and outline[:, 1].min() == pytest.approx(-0.002)
    assert outline[:, 0].max() == pytest.approx(0.102) and outline[:, 0].min() == pytest.approx(-0.002)
    # every outline point is exactly half the thickness from the core segment
    x = np.clip(outline[:, 0], 0.0, 0.1)
    assert np.hypot(outline[:, 0] - x, outline[:, 1]) == pytest.approx(np.full(len(outline), 0.002))


def test_importing_and_plotting_does_not_need_pyplot():
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from stack.maze.figures import plot_maze\n"
        "from stack.maze.registry import load_registered\n"
        "plot_maze(load_registered('maze_a'))\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
