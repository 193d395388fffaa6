"""The small model interface planners are generic over (no simulator imports).

A planner needs only a batched, deterministic transition function. The maze's analytic simulator
(:class:`stack.maze.physics.MazeModel`) satisfies it; so can a learned model or another robot's.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["BatchStep", "BatchModel", "STATUS_RUNNING", "STATUS_GOAL", "STATUS_FAILED"]

#: Status codes of a transition (the maze uses 2 = fell into a hole for "failed").
STATUS_RUNNING = 0
STATUS_GOAL = 1
STATUS_FAILED = 2


@runtime_checkable
class BatchStep(Protocol):
    """What one batched transition returns."""

    states: np.ndarray  # (N, d) next states (or the state at a terminal event)
    status: np.ndarray  # (N,) STATUS_RUNNING / STATUS_GOAL / STATUS_FAILED
    t_s: np.ndarray  # (N,) [s] time until the end of the step or the event


@runtime_checkable
class BatchModel(Protocol):
    """A deterministic dynamics model: ``step_batch(states (N, d), actions (N, k) or (k,))``."""

    def step_batch(self, states: np.ndarray, actions: np.ndarray, *, dt_s: float | None = None) -> BatchStep: ...


# Optional fast path: a model may also provide
#   rollout_batch(states (N, d), actions (N, k), n_steps, *, dt_s) -> (trail (n_steps, N, d),
#                 status (N,), t_s (N,), steps (N,))
# holding each action for up to n_steps steps and stopping a row at its first event; the A*
# action multiplier uses it when present (results identical to repeated step_batch calls).
