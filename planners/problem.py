"""Planning problems, results and the planner base class (thesis §3.3.1).

Generic: a problem is a :class:`~planners.model.BatchModel` plus a start, box bounds on states and
actions, a control period and a goal disc in the first two state dimensions (the position).
Every planner takes a deterministic work budget and a wall-clock safety limit and returns a
:class:`PlanResult`, found or not — it never hangs.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field

import numpy as np

from planners.model import BatchModel

__all__ = ["PlanningProblem", "PlanResult", "Planner", "STOP_REASONS"]

#: Why a planner stopped: solved, its work budget ran out, the wall-clock limit cut it,
#: or the search space was exhausted without a solution.
STOP_REASONS = ("solved", "budget", "time_limit", "exhausted")


@dataclass(frozen=True, kw_only=True)
class PlanningProblem:
    """A kinodynamic planning query.

    Attributes:
        model: batched transition model; a step that ends in ``STATUS_GOAL`` reaches the goal, one
            that ends in ``STATUS_FAILED`` (a hole) is invalid.
        start: start state ``(d,)``.
        goal_center: goal centre in the position dimensions ``(2,)`` [m].
        goal_radius: goal radius [m].
        state_low, state_high: box bounds ``(d,)`` on states (positions [m], velocities [m/s]);
            sampling planners sample inside it, and states outside it are invalid.
        action_low, action_high: box bounds ``(k,)`` on actions [N].
        control_period_s: duration each action is held [s] (1/30 s, the camera rate).
    """

    model: BatchModel
    start: np.ndarray
    goal_center: np.ndarray
    goal_radius: float
    state_low: np.ndarray
    state_high: np.ndarray
    action_low: np.ndarray
    action_high: np.ndarray
    control_period_s: float = 1.0 / 30.0

    def __post_init__(self) -> None:
        for name in ("start", "goal_center", "state_low", "state_high", "action_low", "action_high"):
            value = np.asarray(getattr(self, name), dtype=np.float64).reshape(-1)
            if not np.isfinite(value).all():
                raise ValueError(f"{name} must be finite")
            object.__setattr__(self, name, value)
        d = self.start.shape[0]
        if self.state_low.shape != (d,) or self.state_high.shape != (d,):
            raise ValueError("state bounds must match the start's dimension")
        if not (self.state_low < self.state_high).all():
            raise ValueError("state_low must be below state_high")
        if self.action_low.shape != self.action_high.shape or not (self.action_low <= self.action_high).all():
            raise ValueError("action bounds must have one shape and low <= high")
        if self.goal_center.shape != (2,):
            raise ValueError("goal_center must be a position (2,)")
        if not (math.isfinite(self.goal_radius) and self.goal_radius > 0):
            raise ValueError("goal_radius must be positive")
        if not (math.isfinite(self.control_period_s) and self.control_period_s > 0):
            raise ValueError("control_period_s must be positive")

    @property
    def state_dim(self) -> int:
        return int(self.start.shape[0])

    @property
    def action_dim(self) -> int:
        return int(self.action_low.shape[0])


@dataclass(frozen=True)
class PlanResult:
    """A planner's answer.

    Attributes:
        found: an exact solution reaching the goal region.
        states: ``(T+1, d)``; the last state is at the goal event (empty when not found).
        actions: ``(T, k)``; ``actions[i]`` is held from ``times[i]`` to ``times[i+1]``.
        times: ``(T+1,)`` [s] from the start.
        expansions: A*: node expansions; OMPL: tree vertices.
        plan_time_s: wall-clock planning time [s].
        stop_reason: one of :data:`STOP_REASONS`.
        planner: the planner's name.
        info: planner-specific statistics (all JSON-serialisable).
    """

    found: bool
    states: np.ndarray
    actions: np.ndarray
    times: np.ndarray
    expansions: int
    plan_time_s: float
    stop_reason: str
    planner: str
    info: dict = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        """Length of the trajectory in time [s] (``nan`` when not found)."""
        return float(self.times[-1]) if self.found and self.times.size else float("nan")

    @classmethod
    def not_found(cls, *, state_dim: int, action_dim: int, expansions: int, plan_time_s: float,
                  stop_reason: str, planner: str, info: dict | None = None) -> "PlanResult":
        return cls(
            found=False,
            states=np.zeros((0, state_dim)),
            actions=np.zeros((0, action_dim)),
            times=np.zeros(0),
            expansions=expansions,
            plan_time_s=plan_time_s,
            stop_reason=stop_reason,
            planner=planner,
            info=dict(info or {}),
        )


class Planner(abc.ABC):
    """A planner: ``plan(problem, *, budget, time_limit_s, seed)``.

    ``budget`` is the deterministic stopping rule (expansions for A*, iterations for OMPL): the
    same seed and budget give the same plan on any machine. ``time_limit_s`` is only a safety
    limit; a run it cut reports ``stop_reason == "time_limit"``.
    """

    name: str = "planner"

    @abc.abstractmethod
    def plan(self, problem: PlanningProblem, *, budget: int, time_limit_s: float, seed: int = 0) -> PlanResult:
        """Plan from ``problem.start`` to the goal region."""
