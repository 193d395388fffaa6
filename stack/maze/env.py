"""A gymnasium-style environment over any :class:`~stack.maze.plant.MazePlant`, for RL users.

No dependency on gymnasium: the API mirrors it (``reset(seed=...) -> (obs, info)``,
``step(action) -> (obs, reward, terminated, truncated, info)``) so it can be wrapped by one.
Rewards follow thesis §2.3: a small cost per step, a large reward at the goal, a large penalty in
a hole (both terminal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stack.errors import InvalidInputError
from stack.maze.plant import MazePlant, Outcome

__all__ = ["MazeEnvConfig", "MazeEnv"]


@dataclass(frozen=True, kw_only=True)
class MazeEnvConfig:
    """Reward and episode settings.

    Attributes:
        step_reward: reward of every control period (thesis: -1 per step).
        goal_reward: terminal reward at the goal.
        hole_reward: terminal reward in a hole.
        max_time_s: episode time limit [s] (then ``truncated``).
        max_force_n: actions are clipped to ``[-max_force_n, max_force_n]`` per axis [N]
            (0.007 N, the largest force of thesis §3.3.1).
    """

    step_reward: float = -1.0
    goal_reward: float = 1000.0
    hole_reward: float = -1000.0
    max_time_s: float = 70.0
    max_force_n: float = 0.007

    def __post_init__(self) -> None:
        for name in ("max_time_s", "max_force_n"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InvalidInputError(name, "must be a positive finite number", value)


class MazeEnv:
    """Observation: the plant's ``(x, y, dx, dy)`` estimate; action: ``(fx, fy)`` [N]."""

    def __init__(self, plant: MazePlant, config: MazeEnvConfig | None = None) -> None:
        self.plant = plant
        self.config = config if config is not None else MazeEnvConfig()
        self.action_low = np.full(2, -self.config.max_force_n)
        self.action_high = np.full(2, self.config.max_force_n)
        self._t0 = 0.0

    def reset(self, *, seed: int | None = None, state: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
        observation = self.plant.reset(state=state, seed=seed)
        self._t0 = observation.t_s
        return observation.state.copy(), {"t_s": observation.t_s, "status": observation.status.value}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        force = np.clip(np.asarray(action, dtype=np.float64).reshape(2), self.action_low, self.action_high)
        observation = self.plant.apply(force)
        reward = self.config.step_reward
        if observation.status is Outcome.GOAL:
            reward += self.config.goal_reward
        elif observation.status is Outcome.HOLE:
            reward += self.config.hole_reward
        terminated = observation.status.terminal
        truncated = (not terminated) and observation.t_s - self._t0 >= self.config.max_time_s - 1e-9
        info = {"t_s": observation.t_s, "status": observation.status.value, "bounces": observation.bounces}
        return observation.state.copy(), float(reward), bool(terminated), bool(truncated), info

    def close(self) -> None:
        self.plant.close()
