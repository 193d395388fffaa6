"""stack: policies from libraries of stored behaviours (Stolle 2008, CMU-RI-TR-08-27)."""

from stack.errors import InvalidInputError, MazeFormatError, NoSolutionError, PlantError, StackError

__version__ = "0.1.0"

__all__ = [
    "StackError",
    "InvalidInputError",
    "MazeFormatError",
    "NoSolutionError",
    "PlantError",
    "__version__",
]
