"""Pictures of terrains: a top-down height image with a colour bar (thesis fig. 1.6 draws plans
over such a heightmap). Matplotlib, Agg only; never imported by planning or simulation code.

Built with :class:`matplotlib.figure.Figure` and the Agg canvas directly, so importing this module
does not touch pyplot's global backend.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from stack.terrain.heightmap import Heightmap
from stack.terrain.spec import TerrainSpec

__all__ = ["plot_heightmap", "save_heightmap_figure", "save_gallery_figure"]

_CMAP = "viridis"


def plot_heightmap(ax, heightmap: Heightmap, *, spec: TerrainSpec | None = None, colorbar: bool = True,
                   title: str | None = None, vmin_m: float | None = None, vmax_m: float | None = None):
    """Draw ``heightmap`` top-down on ``ax`` (x right, y up, metres; heights in mm). With ``spec``,
    the board outlines and types are drawn too. Returns the image."""
    x0, y0, x1, y1 = heightmap.bounds_in_world
    half = 0.5 * heightmap.resolution_m
    heights_mm = heightmap.heights_m * 1000.0
    image = ax.imshow(
        heights_mm,
        origin="lower",
        extent=(x0 - half, x1 + half, y0 - half, y1 + half),
        cmap=_CMAP,
        interpolation="nearest",
        vmin=None if vmin_m is None else vmin_m * 1000.0,
        vmax=None if vmax_m is None else vmax_m * 1000.0,
    )
    if spec is not None:
        for i, board in enumerate(spec.boards):
            ax.add_patch(Polygon(board.corners_in_world(), closed=True, fill=False, edgecolor="black",
                                 linewidth=0.6, linestyle="--"))
            cx, cy = board.position_in_world
            ax.text(cx, cy - 0.42 * board.size_m[1], f"{i}: {board.type}", ha="center", va="bottom", fontsize=6,
                    color="black", bbox=dict(boxstyle="round,pad=0.15", facecolor="white", alpha=0.6, linewidth=0))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title if title is not None else (heightmap.name or "terrain"), fontsize=9)
    if colorbar:
        bar = ax.figure.colorbar(image, ax=ax, fraction=0.046 if heightmap.nx <= 2 * heightmap.ny else 0.02, pad=0.02)
        bar.set_label("height [mm]")
    return image


def save_heightmap_figure(heightmap: Heightmap, out: str | Path, *, spec: TerrainSpec | None = None,
                          title: str | None = None, dpi: int = 120) -> Path:
    """Write the top-down height picture of ``heightmap`` to the PNG ``out``."""
    out = Path(out)
    sx, sy = heightmap.size_m
    width_in = float(np.clip(2.0 + 2.2 * sx, 4.5, 12.0))
    axes_in = width_in - 2.0  # labels and the colour bar
    height_in = float(np.clip(1.3 + axes_in * sy / max(sx, 1e-9), 2.5, 9.0))
    fig = Figure(figsize=(width_in, height_in))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    plot_heightmap(ax, heightmap, spec=spec, title=title)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    return out


def save_gallery_figure(items: Sequence[tuple[Heightmap, TerrainSpec | None]], out: str | Path, *,
                        dpi: int = 110) -> Path:
    """Several terrains stacked vertically on one shared colour scale (for ``docs/results``)."""
    out = Path(out)
    lo = min(h.min_height_m for h, _ in items)
    hi = max(h.max_height_m for h, _ in items)
    widest = max(h.size_m[0] for h, _ in items)
    rows = [max(h.size_m[1], 0.3) for h, _ in items]
    width_in = float(np.clip(2.5 + 2.4 * widest, 5.0, 12.0))
    fig = Figure(figsize=(width_in, 0.9 + sum(width_in * r / widest for r in rows) + 0.35 * len(items)))
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(items), 1, squeeze=False, gridspec_kw={"height_ratios": rows})[:, 0]
    image = None
    for ax, (heightmap, spec) in zip(axes, items):
        image = plot_heightmap(ax, heightmap, spec=spec, colorbar=False, vmin_m=lo, vmax_m=hi)
        ax.set_xlim(heightmap.bounds_in_world[0], heightmap.bounds_in_world[0] + widest)
    fig.tight_layout(rect=(0, 0, 0.87, 1))
    cax = fig.add_axes((0.885, 0.1, 0.015, 0.8))
    bar = fig.colorbar(image, cax=cax)
    bar.set_label("height [mm]")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    return out


#: The pictures in ``docs/results`` (``python -m stack.terrain.figures [OUT_DIR]``): file stem ->
#: registered terrains drawn one above the other on a shared colour scale.
DOCS_FIGURES: dict[str, tuple[str, ...]] = {
    "terrain_board_gallery": ("board_gallery",),
    "terrain_rocks_board": ("rocks_board",),
    "terrain_table3_1": ("modular_rocks", "truncated_rocks", "slopes"),
    "terrain_matching_4_4_2": ("matching_a", "matching_b", "matching_a_modified_end"),
    "terrain_gap_4_5_2": ("gap", "gap_rotated_boards", "gap_raised"),
    "terrain_barrier_4_5_2": ("barrier", "barrier_changed", "barrier_raised"),
}


def write_docs_figures(out_dir: str | Path) -> list[Path]:
    """Draw :data:`DOCS_FIGURES` into ``out_dir``; returns the written paths."""
    from stack.terrain import registry

    out_dir = Path(out_dir)
    written = []
    for stem, names in DOCS_FIGURES.items():
        items = [(registry.load_registered_heightmap(n), registry.load_registered(n)) for n in names]
        path = out_dir / f"{stem}.png"
        if len(items) == 1:
            save_heightmap_figure(items[0][0], path, spec=items[0][1])
        else:
            save_gallery_figure(items, path)
        written.append(path)
    return written


if __name__ == "__main__":  # pragma: no cover
    import sys

    for written_path in write_docs_figures(sys.argv[1] if len(sys.argv) > 1 else "docs/results"):
        print(f"wrote {written_path}")
