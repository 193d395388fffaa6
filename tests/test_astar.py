"""Continuous-state A* (thesis §3.3.1): finds paths, refuses unreachable goals, pruning and the
action multiplier behave as described, deterministic, budgets and limits respected."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from planners.astar import AStarConfig, AStarPlanner, action_grid
from planners.model import STATUS_FAILED, STATUS_GOAL, STATUS_RUNNING
from planners.problem import PlanningProblem
from stack.maze import parse_maze, registry
from stack.maze.physics import STATUS_HOLE, MazeModel
from stack.maze.planning import MazeAStarConfig, maze_astar, maze_problem


def resimulate(maze, result):
    """Replay the plan's actions through the model; return the states and final status."""
    model = MazeModel(maze)
    s = result.states[0]
    out = [s]
    status = 0
    for a, t0, t1 in zip(result.actions, result.times[:-1], result.times[1:]):
        r = model.step(s, a, dt_s=1 / 30)
        assert r.status != STATUS_HOLE
        s = r.state
        out.append(s)
        status = r.status
        assert r.t_s == pytest.approx(t1 - t0, abs=1e-12)
    return np.array(out), status


@pytest.mark.parametrize("name", registry.registered_mazes())
@pytest.mark.parametrize("multiplier", [True, False])
def test_astar_finds_a_valid_path_on_every_registered_maze(name, multiplier):
    maze = registry.load_registered(name)
    planner = maze_astar(maze, MazeAStarConfig(search=AStarConfig(use_multiplier=multiplier)))
    result = planner.plan(maze_problem(maze), budget=50_000, time_limit_s=120)
    assert result.found and result.stop_reason == "solved"
    assert result.states.shape == (result.actions.shape[0] + 1, 4)
    assert result.times[0] == 0 and np.all(np.diff(result.times) > 0)
    assert np.all(np.diff(result.times)[:-1] == pytest.approx(1 / 30))
    # Actions come from the 25-action grid of §3.3.1.
    grid = action_grid(np.full(2, -0.007), np.full(2, 0.007), 5)
    assert all(any(np.allclose(a, g) for g in grid) for a in result.actions)
    states, status = resimulate(maze, result)
    np.testing.assert_array_equal(states, result.states)
    assert status == STATUS_GOAL
    d = np.hypot(*(result.states[-1, 0:2] - np.array(maze.goal.center_m)))
    assert d <= maze.goal.radius_m + 1e-9
    # LaValle pruning: no two expansions of distinct nodes in one bin.
    assert result.info["closed_bins"] == result.expansions - result.info["re_expansions"]


def test_multiplier_is_much_cheaper_on_maze_b():
    maze = registry.load_registered("maze_b")
    problem = maze_problem(maze)
    on = maze_astar(maze, MazeAStarConfig(search=AStarConfig(use_multiplier=True))).plan(problem, budget=50_000, time_limit_s=120)
    off = maze_astar(maze, MazeAStarConfig(search=AStarConfig(use_multiplier=False))).plan(problem, budget=50_000, time_limit_s=120)
    assert on.found and off.found
    assert on.expansions * 10 <= off.expansions
    # With the multiplier, runs of one repeated action grow (1, 2, 3, ... periods).
    runs = np.diff(np.flatnonzero(np.r_[True, np.any(np.diff(on.actions, axis=0) != 0, axis=1), True]))
    assert runs.max() >= 3


WALLED = parse_maze(
    {
        "format": "stack-maze/1",
        "name": "walled",
        "board": {"width": 0.12, "height": 0.08},
        "walls": [{"from": [0.07, 0.0], "to": [0.07, 0.08], "thickness": 0.004}],
        "holes": [],
        "start": [0.02, 0.04],
        "goal": {"center": [0.10, 0.04], "radius": 0.01},
    }
)


def test_unreachable_goal_is_refused_within_the_budget():
    result = maze_astar(WALLED).plan(maze_problem(WALLED), budget=3000, time_limit_s=60)
    assert not result.found
    assert result.stop_reason in ("budget", "exhausted")
    assert result.expansions <= 3000
    assert result.states.shape == (0, 4)


def test_budget_and_time_limit_stop_the_search():
    maze = registry.load_registered("maze_b")
    problem = maze_problem(maze)
    planner = maze_astar(maze, MazeAStarConfig(search=AStarConfig(use_multiplier=False)))
    r = planner.plan(problem, budget=10, time_limit_s=60)
    assert not r.found and r.stop_reason == "budget" and r.expansions == 10
    r = planner.plan(problem, budget=10_000_000, time_limit_s=0.2)
    assert not r.found and r.stop_reason == "time_limit" and r.plan_time_s < 5


def test_astar_is_deterministic():
    maze = registry.load_registered("maze_a")
    a = maze_astar(maze).plan(maze_problem(maze), budget=20_000, time_limit_s=60)
    b = maze_astar(maze).plan(maze_problem(maze), budget=20_000, time_limit_s=60)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.actions, b.actions)


# ----------------------------------------------- generic: the multiplier's halving rule
@dataclass
class _Step:
    states: np.ndarray
    status: np.ndarray
    t_s: np.ndarray


class CliffModel:
    """A 1-D double integrator along x (y, vy unused): running past x = 1 falls off a cliff;
    the goal disc is at x = 0.95. Long repeated actions overshoot, so the multiplier must halve."""

    def step_batch(self, states, actions, *, dt_s=None):
        dt = dt_s
        s = np.array(states, dtype=float)
        a = np.broadcast_to(actions, (s.shape[0], 2))
        s[:, 2] += a[:, 0] * dt
        s[:, 0] += s[:, 2] * dt
        status = np.full(s.shape[0], STATUS_RUNNING)
        status[np.abs(s[:, 0] - 0.95) <= 0.02] = STATUS_GOAL
        status[s[:, 0] > 1.0] = STATUS_FAILED
        return _Step(states=s, status=status, t_s=np.full(s.shape[0], dt))


def test_multiplier_halves_and_re_expands_when_no_successor_leads_on():
    problem = PlanningProblem(
        model=CliffModel(),
        start=np.array([0.0, 0.0, 0.0, 0.0]),
        goal_center=np.array([0.95, 0.0]),
        goal_radius=0.02,
        state_low=np.array([-2.0, -1.0, -5.0, -5.0]),
        state_high=np.array([2.0, 1.0, 5.0, 5.0]),
        action_low=np.array([-2.0, 0.0]),
        action_high=np.array([2.0, 0.0]),
        control_period_s=0.1,
    )
    planner = AStarPlanner(
        AStarConfig(levels_per_axis=3, travel_per_step_m=0.05, heuristic_inflation=3.0, bin_position_m=0.01,
                    bin_velocity_m_s=0.05, max_multiplier=64),
        goal_distance=lambda s: np.abs(0.95 - s[:, 0]),
    )
    result = planner.plan(problem, budget=5000, time_limit_s=30)
    assert result.found
    assert result.info["re_expansions"] >= 1
    assert result.states[-1, 0] == pytest.approx(0.95, abs=0.02)


class _StepOnly:
    """The maze model without its rollout_batch fast path."""

    def __init__(self, model):
        self.model = model

    def step_batch(self, states, actions, *, dt_s=None):
        return self.model.step_batch(states, actions, dt_s=dt_s)


def test_rollout_fast_path_gives_the_same_plan():
    maze = registry.load_registered("maze_b")
    planner = maze_astar(maze)
    fast = planner.plan(maze_problem(maze), budget=50_000, time_limit_s=60)
    slow = planner.plan(maze_problem(maze, model=_StepOnly(MazeModel(maze))), budget=50_000, time_limit_s=60)
    assert fast.found and slow.found and fast.expansions == slow.expansions
    np.testing.assert_array_equal(fast.states, slow.states)


def test_truncation_at_the_speed_bound_same_plan_on_both_paths_and_within_bounds():
    """With ``truncate_at_bounds`` a multiplied action is cut at its last period inside the state
    box; the step-by-step and rollout paths agree, and the plan respects the speed bound."""
    from planners.astar import AStarConfig
    from stack.maze.planning import MazeAStarConfig, MazePlanningConfig

    maze = registry.load_registered("maze_a")
    planning = MazePlanningConfig(max_speed_m_s=0.15)
    planner = maze_astar(maze, MazeAStarConfig(search=AStarConfig(truncate_at_bounds=True)))
    fast = planner.plan(maze_problem(maze, config=planning), budget=50_000, time_limit_s=60)
    slow = planner.plan(maze_problem(maze, model=_StepOnly(MazeModel(maze)), config=planning), budget=50_000,
                        time_limit_s=60)
    assert fast.found and slow.found and fast.expansions == slow.expansions
    np.testing.assert_array_equal(fast.states, slow.states)
    assert np.abs(fast.states[:, 2:4]).max() <= 0.15 + 1e-12
    plain = maze_astar(maze, MazeAStarConfig(search=AStarConfig(truncate_at_bounds=False))).plan(
        maze_problem(maze, config=planning), budget=50_000, time_limit_s=60)
    assert plain.found
    # cutting instead of discarding keeps more multiplied successors: fewer expansions
    assert fast.expansions < plain.expansions
