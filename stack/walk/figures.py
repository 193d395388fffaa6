"""The picture of a crossing (``stack dog show TRACE --out PNG``): the thesis' fig. 1.6 view.

Top view over the heightmap (grey, light = high): the body path as a black line, at each step's
start the four stance feet as crosses coloured by leg (red front-left, green front-right, yellow
hind-left, blue hind-right: :data:`stack.walk.stance.LEG_COLORS`), optionally each step's target as
a small circle in the flight leg's colour, the goal circle (green, as in the thesis), the start
marker, where the planner was invoked, and a fall. Matplotlib with the Agg canvas only (no pyplot
state); never imported by planning or control code.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LinearSegmentedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from stack.dog.model import LEG_NAMES
from stack.errors import InvalidInputError
from stack.terrain.heightmap import Heightmap
from stack.walk.stance import LEG_COLORS
from stack.walk.trace import CrossingTrace

__all__ = ["plot_crossing", "save_crossing_figure", "plot_step_library", "save_step_library_figure"]

_GOAL_COLOR = "limegreen"
#: Mid to light grey (light = high), so the black path and the coloured crosses stand out.
_TERRAIN_CMAP = LinearSegmentedColormap.from_list("terrain_grey", ["#707070", "#f4f4f4"])
_PLAN_COLOR = "magenta"


def _draw_terrain(ax, heightmap: Heightmap, colorbar: bool) -> tuple[float, float, float, float, float]:
    """The heightmap as the grey background (light = high) with an optional colour bar [mm];
    returns its bounds ``(x0, y0, x1, y1)`` [m] and half a cell [m]."""
    x0, y0, x1, y1 = heightmap.bounds_in_world
    half = 0.5 * heightmap.resolution_m
    image = ax.imshow(heightmap.heights_m * 1000.0, origin="lower", cmap=_TERRAIN_CMAP, interpolation="nearest",
                      extent=(x0 - half, x1 + half, y0 - half, y1 + half), alpha=0.9)
    if colorbar:
        from mpl_toolkits.axes_grid1 import make_axes_locatable

        cax = make_axes_locatable(ax).append_axes("right", size=0.15, pad=0.1)
        ax.figure.colorbar(image, cax=cax).set_label("height [mm]")
    return x0, y0, x1, y1, half


def plot_crossing(ax, trace: CrossingTrace, heightmap: Heightmap | None = None, *, show_targets: bool = True,
                  colorbar: bool = True) -> list[Line2D]:
    """Draw ``trace`` on ``ax`` (x right, y up, metres) over ``heightmap`` (default: the one in
    the trace; none: a white background). Returns legend handles (not drawn here)."""
    heightmap = heightmap if heightmap is not None else trace.heightmap
    extent_pts = [trace.start[None, :2], trace.goal_xy[None, :]]
    if heightmap is not None:
        x0, y0, x1, y1, half = _draw_terrain(ax, heightmap, colorbar)
    xy = trace.body_position_in_world_m[:, :2]
    if xy.shape[0]:
        ax.plot(xy[:, 0], xy[:, 1], color="black", linewidth=1.2, zorder=3, label="body path")
        extent_pts.append(xy)
    # stance crosses, one colour per leg
    for leg in range(4):
        feet = trace.step_stance[:, leg, :2]
        if feet.shape[0]:
            ax.plot(feet[:, 0], feet[:, 1], linestyle="none", marker="+", markersize=7, markeredgewidth=1.6,
                    color=LEG_COLORS[leg], zorder=4)
            extent_pts.append(feet)
    if show_targets and trace.num_steps:
        for leg in range(4):
            sel = trace.step_leg == leg
            if sel.any():
                ax.plot(trace.step_target[sel, 0], trace.step_target[sel, 1], linestyle="none", marker="o",
                        markersize=3.5, markerfacecolor="none", markeredgewidth=0.8, color=LEG_COLORS[leg], zorder=4)
    # where the planner was invoked (the body's position then)
    if trace.num_plans and trace.num_ticks:
        at = trace.body_xy_at(trace.plan_time_s)
        ax.plot(at[:, 0], at[:, 1], linestyle="none", marker="D", markersize=5, markerfacecolor="none",
                markeredgewidth=1.2, color=_PLAN_COLOR, zorder=5)
    falls = np.flatnonzero(trace.step_outcome == "fall")
    if falls.size and trace.num_ticks:
        at = trace.body_xy_at(trace.step_end_time_s[falls[-1]])
        ax.plot([at[0]], [at[1]], linestyle="none", marker="X", markersize=10, color="black", zorder=6)
    ax.add_patch(Circle(tuple(trace.goal_xy), trace.goal_radius_m, fill=False, edgecolor=_GOAL_COLOR, linewidth=2.0,
                        zorder=5))
    sx, sy, syaw = trace.start
    ax.plot([sx], [sy], linestyle="none", marker="o", markersize=6, markerfacecolor="white", markeredgecolor="black",
            zorder=6)
    arrow = 0.04
    ax.annotate("", xy=(sx + arrow * math.cos(syaw), sy + arrow * math.sin(syaw)), xytext=(sx, sy),
                arrowprops=dict(arrowstyle="->", color="black", linewidth=1.0), zorder=6)
    if heightmap is not None:
        ax.set_xlim(x0 - half, x1 + half)
        ax.set_ylim(y0 - half, y1 + half)
    else:
        pts = np.concatenate(extent_pts, axis=0)
        pad = 0.05 + trace.goal_radius_m
        ax.set_xlim(pts[:, 0].min() - pad, pts[:, 0].max() + pad)
        ax.set_ylim(pts[:, 1].min() - pad, pts[:, 1].max() + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(_title(trace), fontsize=9)
    handles = [Line2D([], [], color="black", linewidth=1.2, label="body path")]
    handles += [Line2D([], [], linestyle="none", marker="+", markersize=7, markeredgewidth=1.6, color=c,
                       label=f"{name} stance") for name, c in zip(LEG_NAMES, LEG_COLORS)]
    handles += [Line2D([], [], linestyle="none", marker="o", markerfacecolor="none", color=_GOAL_COLOR,
                       markeredgewidth=2.0, markersize=9, label="goal"),
                Line2D([], [], linestyle="none", marker="D", markerfacecolor="none", color=_PLAN_COLOR,
                       markeredgewidth=1.2, markersize=5, label="planner invoked")]
    return handles


def _title(trace: CrossingTrace) -> str:
    s = trace.summary
    name = trace.terrain_name or "terrain"
    if s.get("reached"):
        head = f"{name}: reached the goal in {float(s['sim_time_s']):.1f} s"
    else:
        status = s.get("status")
        head = f"{name}: goal not reached" + (f" ({status})" if status else "") + f" after {float(s['sim_time_s']):.1f} s"
    return (f"{head}\n{int(s['steps'])} steps, {int(s['planner_invocations'])} planner invocations "
            f"({float(s['planning_time_s']):.2f} s planning), {float(s['speed_cm_s']):.1f} cm/s")


def save_crossing_figure(trace: CrossingTrace, path: str | Path, heightmap: Heightmap | None = None, *,
                         show_targets: bool = True, dpi: int = 130) -> Path:
    """Write the fig. 1.6 picture of ``trace`` to the PNG ``path``; returns the path.

    ``heightmap`` overrides the one embedded in the trace (it must be the terrain the trace was
    recorded on: same ``content_hash()``).

    Raises:
        InvalidInputError: ``heightmap`` is another terrain than the trace's.
    """
    if not isinstance(trace, CrossingTrace):
        raise InvalidInputError("trace", "must be a CrossingTrace", type(trace).__name__)
    if heightmap is not None:
        if not isinstance(heightmap, Heightmap):
            raise InvalidInputError("heightmap", "must be a stack.terrain Heightmap or None", type(heightmap).__name__)
        if trace.terrain_hash and heightmap.content_hash() != trace.terrain_hash:
            raise InvalidInputError("heightmap", "is not the terrain the trace was recorded on (content hash differs)",
                                    heightmap.name or None)
    shown = heightmap if heightmap is not None else trace.heightmap
    if shown is not None:
        sx, sy = shown.size_m
    else:
        sx, sy = 1.0, 0.6
    axes_w = float(np.clip(2.6 * sx, 4.0, 10.0))
    axes_h = float(np.clip(axes_w * sy / max(sx, 1e-9), 1.2, 8.0))
    width_in, height_in = axes_w + 1.9, axes_h + 1.9
    fig = Figure(figsize=(width_in, height_in))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    handles = plot_crossing(ax, trace, heightmap, show_targets=show_targets)
    ncol = 7 if width_in >= 8.0 else 4
    legend_in = 0.3 if ncol == 7 else 0.5
    fig.legend(handles=handles, loc="lower center", ncol=ncol, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0.0, legend_in / height_in, 1.0, 1.0))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, format="png")
    return path


def plot_step_library(ax, library, heightmap: Heightmap | None = None, *, goal_xy=None, goal_radius_m: float = 0.05,
                      colorbar: bool = True) -> list[Line2D]:
    """Draw a step library on ``ax`` (the thesis' fig. 3.9 view): for every stored step its
    touch-down foothold as a cross in the flight leg's colour, and per stored plan the path of its
    stance centroids (one grey line per plan); the goal circle. Returns legend handles."""
    if heightmap is not None:
        x0, y0, x1, y1, half = _draw_terrain(ax, heightmap, colorbar)
    n = len(library)
    plans = np.unique(library.plan_ids) if n else np.zeros(0, dtype=np.int64)
    for pid in plans:
        sel = np.flatnonzero(library.plan_ids == pid)
        c = library.stances[sel, :, :2].mean(axis=1)
        ax.plot(c[:, 0], c[:, 1], color="black", linewidth=0.8, alpha=0.6, zorder=3)
    for leg in range(4):
        sel = library.legs == leg
        if sel.any():
            ax.plot(library.targets[sel, 0], library.targets[sel, 1], linestyle="none", marker="+", markersize=6,
                    markeredgewidth=1.3, color=LEG_COLORS[leg], zorder=4)
    if goal_xy is not None:
        ax.add_patch(Circle(tuple(float(v) for v in goal_xy), goal_radius_m, fill=False, edgecolor=_GOAL_COLOR,
                            linewidth=2.0, zorder=5))
    if heightmap is not None:
        ax.set_xlim(x0 - half, x1 + half)
        ax.set_ylim(y0 - half, y1 + half)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"step library: {n} steps from {len(plans)} plans", fontsize=9)
    handles = [Line2D([], [], color="black", linewidth=0.8, alpha=0.6, label="a plan (stance centroids)")]
    handles += [Line2D([], [], linestyle="none", marker="+", markersize=6, markeredgewidth=1.3, color=c,
                       label=f"{name} foothold") for name, c in zip(LEG_NAMES, LEG_COLORS)]
    return handles


def save_step_library_figure(library, path: str | Path, heightmap: Heightmap | None = None, *, goal_xy=None,
                             goal_radius_m: float = 0.05, dpi: int = 130) -> Path:
    """Write the fig. 3.9 picture of a :class:`~stack.walk.step_library.StepLibrary` to the PNG
    ``path`` (parents created); returns the path."""
    if not hasattr(library, "stances") or not hasattr(library, "plan_ids"):
        raise InvalidInputError("library", "must be a StepLibrary", type(library).__name__)
    width = 10.0 if heightmap is None else max(6.0, min(14.0, 4.0 * (heightmap.bounds_in_world[2] - heightmap.bounds_in_world[0])))
    fig = Figure(figsize=(width, 4.2))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    handles = plot_step_library(ax, library, heightmap, goal_xy=goal_xy, goal_radius_m=goal_radius_m)
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0.0, 0.08, 1.0, 1.0))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, format="png")
    return path
