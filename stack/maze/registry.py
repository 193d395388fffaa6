"""Registry of the hand-designed maze layouts in ``terrains/mazes/`` (thesis §3.3.2, fig. 3.3).

dm_control style: every ``*.json`` file in ``terrains/mazes/`` is a registered maze, named by its
file stem (``maze_a``, ``maze_b``). The directory is found relative to the repository (the package
is installed editable).
"""

from __future__ import annotations

from pathlib import Path

from stack.errors import InvalidInputError
from stack.maze.layout import Maze, load_maze

__all__ = ["MAZES_DIR", "registered_mazes", "maze_path", "load_registered"]

#: Where the registered layouts live: ``<repo>/terrains/mazes``.
MAZES_DIR: Path = Path(__file__).resolve().parents[2] / "terrains" / "mazes"


def registered_mazes() -> list[str]:
    """Names (file stems) of the registered layouts, sorted."""
    if not MAZES_DIR.is_dir():
        return []
    return sorted(p.stem for p in MAZES_DIR.glob("*.json") if p.is_file())


def maze_path(name: str) -> Path:
    """Path of the registered layout ``name``.

    Raises:
        InvalidInputError: (field ``maze``) when ``name`` is not registered; the message lists the
            known names.
    """
    known = registered_mazes()
    if not isinstance(name, str) or name not in known:
        listing = ", ".join(known) if known else "none"
        raise InvalidInputError("maze", f"unknown maze (known: {listing})", name)
    return MAZES_DIR / f"{name}.json"


def load_registered(name: str) -> Maze:
    """Load and validate the registered layout ``name`` (see :func:`maze_path`)."""
    return load_maze(maze_path(name))
