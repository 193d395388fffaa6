"""Pictures of maze layouts and traces (thesis fig. 3.3 and fig. 3.7). Matplotlib, Agg only.

Never imported by planning code. Figures are built with :class:`matplotlib.figure.Figure` and
the Agg canvas directly, so importing this module does not touch pyplot's global backend.

Drawing (in millimetres, equal aspect): the board with its frame, walls as capsules of their true
width with rounded ends, holes as black discs, the goal as a green disc, the start as a marker.
With a trace: the marble's position at every frame as a small circle and, as in fig. 3.7, each
action drawn as an arrow at the position it was planned for (``trace.origins``), joined to the
marble's position by a thin black line; the final marker is coloured by the outcome.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PatchCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon, Rectangle

from stack.maze.layout import Maze, Wall
from stack.maze.trace import Trace

__all__ = ["OUTCOME_COLORS", "DEFAULT_ARROW_MM_PER_N", "capsule_outline", "plot_maze", "save_maze_figure"]

#: Colour of the final marble marker per trace outcome.
OUTCOME_COLORS = {"goal": "#1a9850", "hole": "#d73027", "timeout": "#fdae61", "running": "#4d4d4d"}

#: Arrow length per newton of action [mm/N]: 0.007 N (full force, §3.3.1) -> 17.5 mm and
#: 0.001 N -> 2.5 mm on the 289 mm board.
DEFAULT_ARROW_MM_PER_N = 2500.0

_WALL_COLOR = "#8c5a2b"
_BOARD_COLOR = "#f3e6c8"
_FRAME_MM = 6.0


def capsule_outline(wall: Wall, *, segments: int = 17) -> np.ndarray:
    """Outline ``(N, 2)`` [m] of a capsule wall: the segment swept by a disc of half its width."""
    a = np.asarray(wall.start_m, dtype=np.float64)
    b = np.asarray(wall.end_m, dtype=np.float64)
    h = wall.half_thickness_m
    d = b - a
    length = float(np.hypot(*d))
    angle = float(np.arctan2(d[1], d[0])) if length > 0 else 0.0
    # Half circle around b from -90 to +90 degrees (relative to the wall direction), then around a.
    arc = np.linspace(-np.pi / 2, np.pi / 2, segments)
    around_b = b + h * np.stack([np.cos(angle + arc), np.sin(angle + arc)], axis=1)
    around_a = a + h * np.stack([np.cos(angle + np.pi + arc), np.sin(angle + np.pi + arc)], axis=1)
    return np.concatenate([around_b, around_a], axis=0)


def _draw_board(ax: Axes, maze: Maze) -> None:
    W, H = maze.width_m * 1000, maze.height_m * 1000
    f = _FRAME_MM
    ax.add_patch(Rectangle((-f, -f), W + 2 * f, H + 2 * f, facecolor=_WALL_COLOR, edgecolor="none", zorder=0))
    ax.add_patch(Rectangle((0, 0), W, H, facecolor=_BOARD_COLOR, edgecolor="black", linewidth=0.8, zorder=0.5))
    walls = [Polygon(capsule_outline(w) * 1000, closed=True) for w in maze.walls]
    if walls:
        ax.add_collection(
            PatchCollection(walls, facecolor=_WALL_COLOR, edgecolor="#4a2e12", linewidth=0.5, zorder=2)
        )
    holes = [Circle((h.center_m[0] * 1000, h.center_m[1] * 1000), h.radius_m * 1000) for h in maze.holes]
    if holes:
        ax.add_collection(PatchCollection(holes, facecolor="black", edgecolor="none", zorder=2))
    g = maze.goal
    ax.add_patch(
        Circle(
            (g.center_m[0] * 1000, g.center_m[1] * 1000),
            g.radius_m * 1000,
            facecolor="#66bd63",
            edgecolor="#1a6630",
            alpha=0.8,
            linewidth=1.0,
            zorder=1.5,
        )
    )
    ax.plot(
        [maze.start_m[0] * 1000],
        [maze.start_m[1] * 1000],
        marker="*",
        markersize=11,
        color="#2166ac",
        markeredgecolor="white",
        markeredgewidth=0.6,
        linestyle="none",
        zorder=6,
        label="start",
    )
    ax.set_xlim(-f - 2, W + f + 2)
    ax.set_ylim(-f - 2, H + f + 2)
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")


def _draw_trace(ax: Axes, trace: Trace, arrow_mm_per_n: float) -> None:
    pos = trace.states[:, 0:2] * 1000
    ax.plot(
        pos[:, 0],
        pos[:, 1],
        linestyle="none",
        marker="o",
        markersize=2.6,
        markerfacecolor="none",
        markeredgecolor="#2166ac",
        markeredgewidth=0.5,
        zorder=4,
        label="marble (every frame)",
    )
    n = trace.actions.shape[0]
    if n:
        origins = trace.origins * 1000
        links = np.stack([pos[:n], origins], axis=1)
        ax.add_collection(LineCollection(links, colors="black", linewidths=0.4, zorder=4.5))
        act = trace.actions
        nonzero = np.hypot(act[:, 0], act[:, 1]) > 0
        if nonzero.any():
            ax.quiver(
                origins[nonzero, 0],
                origins[nonzero, 1],
                act[nonzero, 0] * arrow_mm_per_n,
                act[nonzero, 1] * arrow_mm_per_n,
                angles="xy",
                scale_units="xy",
                scale=1.0,
                color="#b2182b",
                width=0.0022,
                headwidth=3.5,
                headlength=4.0,
                headaxislength=3.5,
                minlength=0.3,
                zorder=5,
            )
            # Quiver has no legend handler: a proxy line stands in for the arrows.
            ax.plot([], [], color="#b2182b", linewidth=1.2, label="action at its planned position")
    ax.plot(
        [pos[-1, 0]],
        [pos[-1, 1]],
        marker="o",
        markersize=7,
        color=OUTCOME_COLORS.get(trace.outcome, "#4d4d4d"),
        markeredgecolor="black",
        markeredgewidth=0.6,
        linestyle="none",
        zorder=7,
        label=f"end ({trace.outcome})",
    )


def plot_maze(
    maze: Maze,
    *,
    ax: Axes | None = None,
    trace: Trace | None = None,
    show_goal_path: bool = False,
    arrow_mm_per_n: float = DEFAULT_ARROW_MM_PER_N,
    title: str | None = None,
) -> Axes:
    """Draw ``maze`` (and optionally a ``trace`` and the grid goal path) on ``ax``.

    Without ``ax`` a new Agg figure is made (``ax.figure``). ``arrow_mm_per_n`` scales action
    arrows [mm per N]. ``title`` defaults to the maze's summary. Returns the axes.
    """
    if ax is None:
        fig = Figure(figsize=(7.6, 5.2), layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
    _draw_board(ax, maze)
    if show_goal_path:
        from stack.maze.generator import goal_path  # local: only needed for this overlay

        path = goal_path(maze)
        if path is not None:
            pts = path.points_m * 1000
            ax.plot(pts[:, 0], pts[:, 1], linestyle="--", color="#542788", linewidth=1.1, zorder=3,
                    label=f"goal path {path.length_m * 1000:.0f} mm")
    if trace is not None:
        _draw_trace(ax, trace, arrow_mm_per_n)
    ax.set_title(title if title is not None else maze.summary(), fontsize=10)
    if show_goal_path or trace is not None:
        ax.legend(loc="upper left", fontsize=7, framealpha=0.85, bbox_to_anchor=(0.0, -0.09), ncol=3)
    return ax


def save_maze_figure(
    maze: Maze,
    path: str | Path,
    *,
    trace: Trace | None = None,
    show_goal_path: bool = False,
    arrow_mm_per_n: float = DEFAULT_ARROW_MM_PER_N,
    title: str | None = None,
    dpi: int = 150,
) -> Path:
    """Render :func:`plot_maze` to an image file (format from the suffix, e.g. ``.png``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ax = plot_maze(maze, trace=trace, show_goal_path=show_goal_path, arrow_mm_per_n=arrow_mm_per_n, title=title)
    ax.figure.savefig(path, dpi=dpi)
    return path
