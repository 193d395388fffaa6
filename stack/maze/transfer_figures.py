"""Figures of the value-function transfer experiments (thesis figs. 2.3-2.7); matplotlib (Agg).

Inputs are the plain numbers of ``docs/results/dp_transfer.json`` (no DP objects), so the figures
can be redrawn from the JSON alone. Never imported by planning or DP code.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["save_reward_curves", "save_relative_computation"]

_COLORS = ["#1b7837", "#2166ac", "#762a83", "#b35806", "#01665e", "#8c510a", "#d6604d"]


def _save(fig: Figure, path: str | Path, dpi: int) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    return out


def save_reward_curves(curves: Mapping[str, Sequence[Sequence[float]]], path: str | Path, *, title: str = "",
                       reference: str = "", dpi: int = 130) -> Path:
    """Fig. 2.3: trial reward against value backups, one line per method.

    ``curves``: label -> ``[(backups, sweeps, reward), ...]`` (the protocol's trials); the label
    ``"value iteration"`` is drawn in black, the others in colour, in the given order.
    """
    fig = Figure(figsize=(7.2, 4.4), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    k = 0
    for label, pts in curves.items():
        a = np.asarray(pts, dtype=float).reshape(-1, 3)
        if a.size == 0:
            continue
        if label == "value iteration":
            style = {"color": "black", "lw": 2.0, "marker": "s", "ms": 3.5}
        else:
            style = {"color": _COLORS[k % len(_COLORS)], "lw": 1.4, "marker": "o", "ms": 3.0}
            k += 1
        ax.plot(a[:, 0], a[:, 2], label=label, **style)
    ax.set_xscale("log")
    ax.set_xlabel("value backups")
    ax.set_ylabel("trial reward")
    ax.axhline(-2100, color="0.6", lw=0.8, ls=":")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(title, fontsize=10)
    if reference:
        ax.text(0.01, 0.99, reference, transform=ax.transAxes, va="top", fontsize=7.5, color="0.35")
    return _save(fig, path, dpi)


def save_relative_computation(series: Mapping[str, Mapping[str, Sequence]], path: str | Path, *,
                              title: str = "", target: float | None = None, floors: Mapping[str, float] | None = None,
                              reference: str = "", ylabel: str = "relative computation (transfer / value iteration)",
                              dpi: int = 130) -> Path:
    """Figs. 2.4-2.7: relative computation against the number of training mazes.

    ``series``: label -> ``{"n_train": [...], "values": [...], "style": "solid"|"dashed"|"dotted",
    "unsolved": [...] (optional: unsolved counts, written beside the points), "band": [[lo...],
    [hi...]] (optional: a shaded range, e.g. the maze-to-maze quartiles)}``. ``target``: a
    horizontal line (the issue's target). ``floors``: label -> a horizontal dotted line (e.g. the
    cost of one GPI sweep relative to a value-iteration sweep: the protocol's floor when both
    solve at the same trial).
    """
    fig = Figure(figsize=(7.0, 4.4), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for k, (label, s) in enumerate(series.items()):
        n = np.asarray(s["n_train"], dtype=float)
        v = np.array([np.nan if x is None else x for x in s["values"]], dtype=float)
        color = s.get("color", _COLORS[k % len(_COLORS)])
        ls = {"solid": "-", "dashed": "--", "dotted": ":"}.get(s.get("style", "solid"), "-")
        ax.plot(n, v, ls=ls, marker="o", ms=4, color=color, label=label)
        if s.get("band") is not None:
            lo, hi = (np.array([np.nan if x is None else x for x in b], dtype=float) for b in s["band"])
            ax.fill_between(n, lo, hi, color=color, alpha=0.12, lw=0)
        for x, y, u in zip(n, v, s.get("unsolved") or []):
            if u and np.isfinite(y):
                ax.annotate(f"{u} unsolved", (x, y), textcoords="offset points", xytext=(4, 6), fontsize=7,
                            color=color)
    if target is not None:
        ax.axhline(target, color="#b2182b", lw=0.9, ls="--", label=f"target {target:g}")
    for k, (label, y) in enumerate(sorted((floors or {}).items(), key=lambda item: item[1])):
        ax.axhline(y, color="0.5", lw=0.8, ls=":")
        x, ha = (0.99, "right") if k % 2 == 0 else (0.30, "left")  # alternate: close lines stay readable
        ax.annotate(label, (x, y), xycoords=("axes fraction", "data"), textcoords="offset points", xytext=(0, 2),
                    ha=ha, va="bottom", fontsize=7, color="0.35")
    ax.set_xlabel("training mazes")
    ax.set_ylabel(ylabel)
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    if reference:
        ax.text(0.01, 0.99, reference, transform=ax.transAxes, va="top", fontsize=7.5, color="0.35")
    return _save(fig, path, dpi)
