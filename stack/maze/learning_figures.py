"""Figures of the trajectory-library experiments (thesis figs. 3.4, 3.5, 3.7); matplotlib (Agg).

Never imported by planning or learning code.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from stack.maze.figures import DEFAULT_ARROW_MM_PER_N, _draw_board
from stack.maze.layout import Maze

__all__ = ["save_library_evolution", "save_learning_curves", "per_ten"]


def per_ten(successes: Sequence[int]) -> np.ndarray:
    """Successes in each block of 10 starts (thesis fig. 3.4's y axis)."""
    s = np.asarray(successes, dtype=int)
    n = len(s) // 10
    return s[: n * 10].reshape(n, 10).sum(axis=1)


def _draw_library(ax, maze: Maze, trajectories, arrow_mm_per_n: float, every: int = 2) -> None:
    _draw_board(ax, maze)
    colors = ["#1b7837", "#2166ac", "#762a83", "#b35806", "#01665e", "#8c510a"]
    for i, (states, actions) in enumerate(trajectories):
        pos = states[:, 0:2] * 1000
        ax.add_collection(LineCollection([pos], colors=colors[i % len(colors)], linewidths=1.8, zorder=4))
        k = np.arange(0, actions.shape[0], every)
        ax.quiver(pos[k, 0], pos[k, 1], actions[k, 0] * arrow_mm_per_n, actions[k, 1] * arrow_mm_per_n,
                  angles="xy", scale_units="xy", scale=1.0, color="#b2182b", width=0.0015, headwidth=3,
                  headlength=3.5, headaxislength=3, zorder=5)


def save_library_evolution(
    maze: Maze,
    snapshots: Sequence[tuple[str, Sequence[tuple[np.ndarray, np.ndarray]]]],
    path: str | Path,
    *,
    arrow_mm_per_n: float = DEFAULT_ARROW_MM_PER_N * 0.6,
    dpi: int = 130,
) -> Path:
    """Fig. 3.5: the library (trajectories as thick lines, actions as thin arrows) at several moments.

    ``snapshots``: ``(title, [(states, actions), ...])`` per panel.
    """
    n = len(snapshots)
    cols = min(n, 3)
    rows = int(np.ceil(n / cols))
    fig = Figure(figsize=(5.2 * cols, 3.6 * rows), layout="constrained")
    FigureCanvasAgg(fig)
    for i, (title, trajectories) in enumerate(snapshots):
        ax = fig.add_subplot(rows, cols, i + 1)
        _draw_library(ax, maze, trajectories, arrow_mm_per_n)
        ax.set_title(title, fontsize=9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def save_learning_curves(
    curves: dict[str, Sequence[Sequence[int]]],
    path: str | Path,
    *,
    reference: dict[str, str] | None = None,
    baseline: dict[str, Sequence[Sequence[int]]] | None = None,
    baseline_label: str = "baseline (mean)",
    dpi: int = 130,
) -> Path:
    """Fig. 3.4: successes per 10 starts against starts, one panel per maze, one line per sequence
    plus the mean. ``curves[maze] = [successes of sequence 1, ...]``; ``baseline`` (same layout,
    e.g. another policy) adds its mean as a dashed line."""
    fig = Figure(figsize=(5.2 * len(curves), 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    for i, (name, sequences) in enumerate(curves.items()):
        ax = fig.add_subplot(1, len(curves), i + 1)
        blocks = [per_ten(s) for s in sequences]
        m = min(len(b) for b in blocks)
        x = (np.arange(m) + 1) * 10
        for k, b in enumerate(blocks):
            ax.plot(x, b[:m], marker="o", markersize=3, linewidth=1, alpha=0.6, label=f"sequence {k + 1}")
        ax.plot(x, np.mean([b[:m] for b in blocks], axis=0), color="black", linewidth=2, label="mean")
        if baseline and baseline.get(name):
            other = [per_ten(s) for s in baseline[name]]
            mb = min(len(b) for b in other)
            ax.plot((np.arange(mb) + 1) * 10, np.mean([b[:mb] for b in other], axis=0), color="0.45",
                    linestyle="--", linewidth=1.6, label=baseline_label)
        ax.set_ylim(-0.3, 10.3)
        ax.set_xlabel("starts")
        ax.set_ylabel("successes in 10 starts")
        title = name if not reference or name not in reference else f"{name} (thesis: {reference[name]})"
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path
