"""Argument parsers shared by the CLI commands: bounded numbers with one-line messages that name
the option (argparse turns them into ``error: argument --x: ...`` and exit code 2)."""

from __future__ import annotations

import argparse
import math
from typing import Callable

__all__ = ["number", "integer", "seed"]


def number(name: str, *, low: float | None = None, high: float | None = None,
           low_open: bool = False) -> Callable[[str], float]:
    """A finite float parser for option ``name``: ``value >= low`` (``> low`` with
    ``low_open``) and ``value <= high`` where given."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{name} must be finite, got {text!r}")
        if low is not None and (value <= low if low_open else value < low):
            if low == 0 and low_open:
                raise argparse.ArgumentTypeError(f"{name} must be positive, got {text!r}")
            raise argparse.ArgumentTypeError(f"{name} must be {'>' if low_open else '>='} {low:g}, got {text!r}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f"{name} must be <= {high:g}, got {text!r}")
        return value

    return parse


def integer(name: str, minimum: int = 0) -> Callable[[str], int]:
    """An integer parser for option ``name`` with ``value >= minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{name} must be >= {minimum}, got {text!r}")
        return value

    return parse


#: ``--seed``: an integer >= 0.
seed = integer("--seed", 0)
