"""Run a policy on any :class:`~stack.maze.plant.MazePlant` and record a :class:`Trace`."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from stack.errors import InvalidInputError
from stack.maze.plant import MazeObservation, MazePlant, Outcome
from stack.maze.trace import Trace

__all__ = ["Policy", "run_episode", "constant_force_policy"]

#: A policy maps the latest observation to a force ``(fx, fy)`` [N].
Policy = Callable[[MazeObservation], np.ndarray]


def constant_force_policy(force_n: np.ndarray) -> Policy:
    """A policy that always returns ``force_n`` [N]."""
    force = np.asarray(force_n, dtype=np.float64).reshape(2).copy()
    return lambda observation: force


def run_episode(
    plant: MazePlant,
    policy: Policy,
    *,
    max_time_s: float,
    state: np.ndarray | None = None,
    seed: int | None = None,
) -> Trace:
    """Reset ``plant`` (to ``state``, default the maze start) and run ``policy`` until the goal, a
    hole, or ``max_time_s`` [s] of plant time (outcome ``timeout``)."""
    if not (math.isfinite(max_time_s) and max_time_s > 0):
        raise InvalidInputError("max_time_s", "must be a positive finite number of seconds", max_time_s)
    observation = plant.reset(state=state, seed=seed)
    times = [observation.t_s]
    states = [_truth(observation)]
    observations = [observation.state]
    actions: list[np.ndarray] = []
    bounces = 0
    # Stop when the next full period would pass max_time_s (small tolerance for float sums).
    eps = 1e-9 * plant.control_period_s
    while observation.status is Outcome.RUNNING and observation.t_s + plant.control_period_s <= max_time_s + eps:
        action = np.asarray(policy(observation), dtype=np.float64).reshape(2)
        observation = plant.apply(action)
        actions.append(action.copy())
        times.append(observation.t_s)
        states.append(_truth(observation))
        observations.append(observation.state)
        bounces += observation.bounces
    outcome = observation.status.value if observation.status.terminal else Outcome.TIMEOUT.value
    return Trace(
        t=np.array(times),
        states=np.array(states),
        actions=np.array(actions).reshape(-1, 2),
        outcome=outcome,
        maze_name=plant.maze.name,
        maze_hash=plant.maze.content_hash(),
        bounces=bounces,
        observations=np.array(observations),
    )


def _truth(observation: MazeObservation) -> np.ndarray:
    return observation.true_state if observation.true_state is not None else observation.state
