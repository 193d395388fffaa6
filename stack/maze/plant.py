"""The maze plant interface: what policies and experiments talk to (thesis §1.2.1).

Three implementations share it:

* :class:`stack.maze.model_plant.ModelPlant` — the analytic simulator (the planners' model);
* :class:`stack.maze.pybullet_plant.PyBulletMazePlant` — a rolling sphere on a tilting board in
  PyBullet, the stand-in for the physical maze, with servo latency, rate limits and camera noise;
* a real camera-and-servo maze: subclass :class:`MazePlant` (see ``docs/plant.md``).

A plant is driven in control periods: :meth:`MazePlant.apply` holds a force action ``(fx, fy)`` [N]
for one period and returns the next observation. Policies never import a simulator.
"""

from __future__ import annotations

import abc
import enum
from dataclasses import dataclass

import numpy as np

from stack.maze.layout import Maze

__all__ = ["Outcome", "MazeObservation", "MazePlant"]


class Outcome(str, enum.Enum):
    """Status of an episode. ``TIMEOUT`` is assigned by runners, never by a plant."""

    RUNNING = "running"
    GOAL = "goal"
    HOLE = "hole"
    TIMEOUT = "timeout"

    @property
    def terminal(self) -> bool:
        return self in (Outcome.GOAL, Outcome.HOLE)


@dataclass(frozen=True)
class MazeObservation:
    """What the controller sees after a control period.

    Attributes:
        t_s: plant time since reset [s].
        state: estimated ``(x, y, dx, dy)`` [m, m/s] (for the PyBullet plant and a real maze: the
            camera estimate, noisy; for the analytic plant: exact).
        status: ``running``, ``goal`` or ``hole``.
        true_state: ground truth when the plant knows it (simulators), else ``None``.
        bounces: wall hits during the last control period, when the plant can tell (else 0).
    """

    t_s: float
    state: np.ndarray
    status: Outcome
    true_state: np.ndarray | None = None
    bounces: int = 0


class MazePlant(abc.ABC):
    """A marble maze that can be reset, observed and actuated with force actions.

    Implementations must: start every episode with :meth:`reset`; refuse :meth:`apply` after a
    terminal status (raise :class:`stack.errors.PlantError`); express forces in the board frame
    (x right, y up) in newtons, converting to tilts internally if their hardware tilts.
    """

    #: The layout the plant runs.
    maze: Maze
    #: Duration [s] of one :meth:`apply` (the thesis' camera rate, 1/30 s, by default).
    control_period_s: float

    @abc.abstractmethod
    def reset(self, *, state: np.ndarray | None = None, seed: int | None = None) -> MazeObservation:
        """Place the marble at ``state`` (default: the maze start, at rest) and return the first
        observation. ``seed`` re-seeds the plant's noise; ``None`` keeps the configured stream."""

    @abc.abstractmethod
    def observe(self) -> MazeObservation:
        """The latest observation (no time passes)."""

    @abc.abstractmethod
    def apply(self, action_n: np.ndarray) -> MazeObservation:
        """Hold force ``action_n = (fx, fy)`` [N] for one control period; return the observation."""

    @property
    def status(self) -> Outcome:
        return self.observe().status

    def close(self) -> None:
        """Release resources (simulator connections, hardware)."""

    def __enter__(self) -> "MazePlant":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
