"""The analytic simulator behind the :class:`~stack.maze.plant.MazePlant` interface (thesis §1.2.1).

Observations are exact; the only randomness is the optional speed-scaled force noise of the model
(``physics.noise_scale``), drawn from a generator seeded by ``seed``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from stack.errors import InvalidInputError, PlantError
from stack.maze.geometry import MazeGeometry
from stack.maze.layout import Maze
from stack.maze.physics import STATUS_GOAL, STATUS_HOLE, MazeModel, MazePhysicsConfig
from stack.maze.plant import MazeObservation, MazePlant, Outcome

__all__ = ["ModelPlantConfig", "ModelPlant", "validate_state"]


@dataclass(frozen=True, kw_only=True)
class ModelPlantConfig:
    """Configuration of :class:`ModelPlant`.

    Attributes:
        control_period_s: duration of one :meth:`ModelPlant.apply` [s] (camera rate, 1/30 s).
        physics: the simulator's parameters; its ``dt_s`` is ignored (the control period is used).
        seed: seed of the force-noise generator.
    """

    control_period_s: float = 1.0 / 30.0
    physics: MazePhysicsConfig = field(default_factory=MazePhysicsConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.control_period_s) and self.control_period_s > 0):
            raise InvalidInputError("control_period_s", "must be a positive finite number", self.control_period_s)


def validate_state(maze: Maze, state: np.ndarray | None, *, field_name: str = "state") -> np.ndarray:
    """A reset state: the maze start at rest for ``None``; otherwise a finite ``(x, y, dx, dy)``
    whose position is a legal ball position (raises :class:`InvalidInputError`)."""
    if state is None:
        return maze.start_state
    s = np.asarray(state, dtype=np.float64).reshape(-1)
    if s.shape != (4,) or not np.isfinite(s).all():
        raise InvalidInputError(field_name, "must be four finite numbers (x, y, dx, dy)", state)
    geometry = MazeGeometry(maze)
    if float(geometry.wall_clearance(s[None, 0:2])[0]) < -1e-9:
        raise InvalidInputError(field_name, "position overlaps a wall or the board edge", list(s[0:2]))
    if int(geometry.hole_containing(s[None, 0:2])[0]) >= 0:
        raise InvalidInputError(field_name, "position is inside a hole", list(s[0:2]))
    return s.copy()


class ModelPlant(MazePlant):
    """The analytic maze simulator as a plant."""

    def __init__(self, maze: Maze, config: ModelPlantConfig | None = None) -> None:
        self.maze = maze
        self.config = config if config is not None else ModelPlantConfig()
        self.control_period_s = self.config.control_period_s
        self._seed = self.config.seed
        self._rng = np.random.default_rng(self._seed)
        self.model = MazeModel(maze, self.config.physics, rng=self._rng)
        self._state = maze.start_state
        self._t = 0.0
        self._status = Outcome.RUNNING
        self._bounces = 0

    def reset(self, *, state: np.ndarray | None = None, seed: int | None = None) -> MazeObservation:
        self._state = validate_state(self.maze, state)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            self.model.rng = self._rng
        self._t = 0.0
        self._status = Outcome.RUNNING
        self._bounces = 0
        return self.observe()

    def observe(self) -> MazeObservation:
        return MazeObservation(
            t_s=self._t, state=self._state.copy(), status=self._status, true_state=self._state.copy(),
            bounces=self._bounces,
        )

    def apply(self, action_n: np.ndarray) -> MazeObservation:
        if self._status.terminal:
            raise PlantError(f"the episode has ended ({self._status.value}); call reset() first")
        action = np.asarray(action_n, dtype=np.float64).reshape(-1)
        if action.shape != (2,) or not np.isfinite(action).all():
            raise InvalidInputError("action_n", "must be two finite numbers (fx, fy) [N]", action_n)
        result = self.model.step(self._state, action, dt_s=self.control_period_s)
        self._state = result.state
        self._t += result.t_s
        self._bounces = result.bounces
        if result.status == STATUS_GOAL:
            self._status = Outcome.GOAL
        elif result.status == STATUS_HOLE:
            self._status = Outcome.HOLE
        return self.observe()
