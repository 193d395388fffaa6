"""OMPL control planners (thesis §3.3.1: trajectories "created by established planners such as A*
or RRT"): exact solutions only, plans re-simulate through the maze model to the goal, determinism
in and across processes, budgets and time limits, unreachable goals, quiet exit."""

from __future__ import annotations

import dataclasses
import hashlib
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from planners.model import STATUS_FAILED, STATUS_GOAL, STATUS_RUNNING
from planners.ompl_wrapper import TUNED_CONFIGS, OmplConfig, OmplPlanner, _Dynamics
from planners.problem import PlanningProblem
from stack.maze import parse_maze, registry
from stack.maze.physics import STATUS_HOLE, MazeModel
from stack.maze.planning import maze_problem

ROOT = Path(__file__).resolve().parents[1]
DT = 1.0 / 30.0


def _doc(name: str, walls: list, holes: list, goal: tuple[float, float] = (0.25, 0.15)) -> dict:
    return {
        "format": "stack-maze/1",
        "name": name,
        "board": {"width": 0.289, "height": 0.184},
        "walls": walls,
        "holes": holes,
        "start": [0.03, 0.03],
        "goal": {"center": list(goal), "radius": 0.012},
    }


def open_board():
    """No walls, no holes: start lower left, goal upper right."""
    return parse_maze(_doc("open", [], []))


def walled_off_goal():
    """The goal inside a closed square of walls: unreachable."""
    c, h, t = (0.2, 0.1), 0.03, 0.005
    corners = [(c[0] - h, c[1] - h), (c[0] + h, c[1] - h), (c[0] + h, c[1] + h), (c[0] - h, c[1] + h)]
    walls = [{"from": list(corners[i]), "to": list(corners[(i + 1) % 4]), "thickness": t} for i in range(4)]
    return parse_maze(_doc("walled", walls, [], goal=c))


def check_plan(maze, result, problem):
    """Shapes, the control-period grid, action bounds, and re-simulation to the goal event."""
    assert result.found and result.stop_reason == "solved"
    T = result.actions.shape[0]
    assert T >= 1
    assert result.states.shape == (T + 1, 4) and result.actions.shape == (T, 2) and result.times.shape == (T + 1,)
    assert result.times[0] == 0.0
    np.testing.assert_allclose(np.diff(result.times)[:-1], DT, rtol=0, atol=1e-12)
    assert 0.0 <= result.times[-1] - result.times[-2] <= DT + 1e-12
    assert result.duration_s == result.times[-1]
    assert np.all(result.actions >= problem.action_low) and np.all(result.actions <= problem.action_high)
    np.testing.assert_array_equal(result.states[0], problem.start)
    model = MazeModel(maze)
    s = result.states[0]
    for i, (a, t0, t1) in enumerate(zip(result.actions, result.times[:-1], result.times[1:])):
        r = model.step(s, a, dt_s=DT)
        assert r.status != STATUS_HOLE, f"step {i} falls into a hole"
        assert r.status == (STATUS_GOAL if i == T - 1 else STATUS_RUNNING)
        assert r.t_s == pytest.approx(t1 - t0, abs=1e-12)
        s = r.state
        np.testing.assert_array_equal(s, result.states[i + 1])
    d = np.hypot(*(s[0:2] - np.array(maze.goal.center_m)))
    assert d <= maze.goal.radius_m + 1e-9
    assert result.expansions >= 1 and result.info["iterations"] >= 1


def plan_hash(result) -> str:
    return hashlib.sha256(result.states.tobytes() + result.actions.tobytes() + result.times.tobytes()).hexdigest()


# ---------------------------------------------------------------------------------- solutions


def test_default_rrt_solves_the_open_board():
    maze = open_board()
    problem = maze_problem(maze)
    result = OmplPlanner().plan(problem, budget=20_000, time_limit_s=60, seed=0)
    check_plan(maze, result, problem)
    assert result.planner == "ompl-rrt"
    # One propagation per iteration (controls of one step); the tree holds the valid ones.
    assert result.info["propagations"] == result.info["iterations"]
    assert result.expansions <= result.info["iterations"] + 1


def test_default_rrt_solves_maze_a():
    maze = registry.load_registered("maze_a")
    problem = maze_problem(maze)
    result = OmplPlanner().plan(problem, budget=100_000, time_limit_s=60, seed=1)
    check_plan(maze, result, problem)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tuned_rrt_solves_maze_a_quickly(seed):
    maze = registry.load_registered("maze_a")
    problem = maze_problem(maze)
    result = OmplPlanner(TUNED_CONFIGS["rrt"]).plan(problem, budget=5_000, time_limit_s=60, seed=seed)
    check_plan(maze, result, problem)
    assert result.info["iterations"] < 5_000


@pytest.mark.parametrize("kind", ["est", "kpiece"])
def test_tuned_est_and_kpiece_solve_maze_a(kind):
    maze = registry.load_registered("maze_a")
    problem = maze_problem(maze)
    result = OmplPlanner(TUNED_CONFIGS[kind]).plan(problem, budget=10_000, time_limit_s=60, seed=0)
    check_plan(maze, result, problem)
    assert result.planner == f"ompl-{kind}"


@pytest.mark.parametrize("kind", ["est", "kpiece"])
def test_default_est_and_kpiece_run_and_approximate_is_not_found(kind):
    maze = registry.load_registered("maze_a")
    problem = maze_problem(maze)
    result = OmplPlanner(OmplConfig(planner=kind)).plan(problem, budget=2_000, time_limit_s=60, seed=0)
    assert result.planner == f"ompl-{kind}"
    if result.found:  # allowed, but then it must be a real plan
        check_plan(maze, result, problem)
    else:
        assert result.stop_reason == "budget"
        assert result.info["iterations"] == 2_000
        assert result.states.shape == (0, 4) and result.actions.shape == (0, 2) and result.times.shape == (0,)
        assert result.expansions >= 1
        # OMPL kept its best approximate solution; it is reported, but not as found.
        assert "Approximate" in result.info["ompl_status"] or "Timeout" in result.info["ompl_status"]
        assert result.info["approximate_distance_m"] > 0


def test_multi_period_propagation_steps_stay_on_the_control_grid():
    maze = registry.load_registered("maze_a")
    problem = maze_problem(maze)
    cfg = dataclasses.replace(TUNED_CONFIGS["rrt"], propagation_step_periods=2, max_control_steps=5)
    result = OmplPlanner(cfg).plan(problem, budget=10_000, time_limit_s=60, seed=0)
    check_plan(maze, result, problem)


def test_holes_and_the_box_propagate_into_a_rejected_state():
    maze = parse_maze(_doc("hole", [], [{"center": [0.055, 0.03], "radius": 0.01}]))
    problem = maze_problem(maze, start=np.array([0.03, 0.03, 0.6, 0.0]))
    dyn = _Dynamics(problem, np.ones(4), 1)
    result = [0.0] * 4
    dyn.propagate(list(problem.start), [0.007, 0.0], DT, result)  # rolls into the hole
    assert MazeModel(maze).step(problem.start, np.array([0.007, 0.0]), dt_s=DT).status == STATUS_FAILED
    assert not dyn.is_valid(result)
    dyn.propagate([0.03, 0.03, 0.0, 0.0], [0.0, 0.0], DT, result)  # stays put: valid
    assert dyn.is_valid(result) and result[0:2] == [0.03, 0.03]
    assert not dyn.is_valid([0.03, 0.03, 1.5, 0.0])  # outside the velocity box
    assert not dyn.is_valid([float("nan")] * 4)


# ------------------------------------------------------------------------------- determinism


def test_same_seed_same_plan_in_one_process():
    problem = maze_problem(registry.load_registered("maze_a"))
    planner = OmplPlanner(TUNED_CONFIGS["rrt"])
    a = planner.plan(problem, budget=3_000, time_limit_s=60, seed=5)
    OmplPlanner(TUNED_CONFIGS["kpiece"]).plan(problem, budget=300, time_limit_s=60, seed=9)  # in between
    b = OmplPlanner(TUNED_CONFIGS["rrt"]).plan(problem, budget=3_000, time_limit_s=60, seed=5)
    c = planner.plan(problem, budget=3_000, time_limit_s=60, seed=6)
    assert a.found and b.found
    assert plan_hash(a) == plan_hash(b) and a.expansions == b.expansions
    assert a.info["iterations"] == b.info["iterations"]
    assert plan_hash(a) != plan_hash(c)
    # Unsolved runs are deterministic too (same tree size at the same budget).
    d1 = OmplPlanner().plan(problem, budget=500, time_limit_s=60, seed=3)
    d2 = OmplPlanner().plan(problem, budget=500, time_limit_s=60, seed=3)
    assert not d1.found and d1.expansions == d2.expansions
    assert d1.info["approximate_distance_m"] == d2.info["approximate_distance_m"]


_SUBPROCESS_PLAN = """
import hashlib
from planners.ompl_wrapper import TUNED_CONFIGS, OmplPlanner
from stack.maze import registry
from stack.maze.planning import maze_problem
problem = maze_problem(registry.load_registered("maze_a"))
for kind in ("rrt", "est", "kpiece"):
    r = OmplPlanner(TUNED_CONFIGS[kind]).plan(problem, budget=3000, time_limit_s=60, seed=5)
    h = hashlib.sha256(r.states.tobytes() + r.actions.tobytes() + r.times.tobytes()).hexdigest()
    print(kind, r.found, r.expansions, h)
from planners.ompl_wrapper import OmplConfig
r = OmplPlanner(OmplConfig(planner="est")).plan(problem, budget=300, time_limit_s=60, seed=5)  # unsolved
print("est-default", r.found, r.stop_reason, r.expansions)
"""


def test_same_seed_same_plan_across_processes_and_no_stderr_noise():
    runs = [
        subprocess.run([sys.executable, "-c", _SUBPROCESS_PLAN], cwd=ROOT, capture_output=True, text=True, timeout=120)
        for _ in range(2)
    ]
    for run in runs:
        assert run.returncode == 0, run.stderr
        assert run.stderr == "", run.stderr  # no OMPL log lines, no nanobind "leaked" warnings
    assert runs[0].stdout == runs[1].stdout
    lines = runs[0].stdout.splitlines()
    assert len(lines) == 4 and all(line.split()[1] == "True" for line in lines[:3])
    assert lines[3].startswith("est-default False budget")
    # ... and the same as in this process.
    problem = maze_problem(registry.load_registered("maze_a"))
    r = OmplPlanner(TUNED_CONFIGS["rrt"]).plan(problem, budget=3000, time_limit_s=60, seed=5)
    assert lines[0] == f"rrt True {r.expansions} {plan_hash(r)}"


# -------------------------------------------------------------------------- budgets and limits


@pytest.mark.parametrize("kind", ["rrt", "est", "kpiece"])
def test_unreachable_goal_is_not_found_within_the_budget(kind):
    problem = maze_problem(walled_off_goal())
    t0 = time.perf_counter()
    result = OmplPlanner(TUNED_CONFIGS[kind]).plan(problem, budget=2_000, time_limit_s=60, seed=0)
    assert time.perf_counter() - t0 < 30
    assert not result.found
    assert result.stop_reason in ("budget", "exhausted")
    assert result.info["iterations"] <= 2_000
    assert result.info["approximate_distance_m"] > 0


def test_time_limit_cuts_a_long_run():
    problem = maze_problem(walled_off_goal())
    t0 = time.perf_counter()
    result = OmplPlanner().plan(problem, budget=10**9, time_limit_s=0.5, seed=0)
    elapsed = time.perf_counter() - t0
    assert not result.found and result.stop_reason == "time_limit"
    assert 0.5 <= result.plan_time_s and elapsed < 5.0
    assert 0 < result.info["iterations"] < 10**9


def test_invalid_start_is_exhausted_not_an_ompl_error():
    base = maze_problem(registry.load_registered("maze_a"))
    fast_start = dataclasses.replace(base, start=np.array([0.03, 0.03, 2.0, 0.0]))  # outside ±1 m/s
    result = OmplPlanner().plan(fast_start, budget=100, time_limit_s=10)
    assert not result.found and result.stop_reason == "exhausted" and result.expansions == 0


def test_arguments_and_config_are_validated():
    problem = maze_problem(registry.load_registered("maze_a"))
    with pytest.raises(ValueError):
        OmplPlanner().plan(problem, budget=0, time_limit_s=1)
    with pytest.raises(ValueError):
        OmplPlanner().plan(problem, budget=10, time_limit_s=0)
    with pytest.raises(ValueError):
        OmplPlanner().plan(problem, budget=10, time_limit_s=1, seed=-1)
    with pytest.raises(ValueError):
        OmplConfig(planner="sst")
    with pytest.raises(ValueError):
        OmplConfig(planner="est", goal_bias=0.2)  # EST/KPIECE1 parameters are not bound
    with pytest.raises(ValueError):
        OmplConfig(state_weights=(100.0, 100.0, 10.0, 10.0))  # not powers of two
    with pytest.raises(ValueError):
        OmplConfig(min_control_steps=3, max_control_steps=2)
    with pytest.raises(ValueError):
        OmplConfig(projection_cell_m=0.01)  # needs projection="position"
    with pytest.raises(ValueError):
        OmplPlanner(OmplConfig(state_weights=(1.0, 1.0))).plan(problem, budget=10, time_limit_s=1)


def test_generic_problem_without_the_maze_model():
    """The wrapper needs only a BatchModel: a frictionless point mass on an open square."""

    @dataclasses.dataclass
    class Step:
        states: np.ndarray
        status: np.ndarray
        t_s: np.ndarray

    class PointMass:
        def step_batch(self, states, actions, *, dt_s=None):
            s = np.array(states, dtype=float)
            a = np.broadcast_to(actions, (s.shape[0], 2))
            s[:, 0:2] += s[:, 2:4] * dt_s + 0.5 * a * dt_s**2
            s[:, 2:4] += a * dt_s
            goal = np.hypot(s[:, 0] - 0.8, s[:, 1] - 0.8) <= 0.05
            return Step(s, np.where(goal, STATUS_GOAL, STATUS_RUNNING), np.full(s.shape[0], dt_s))

    problem = PlanningProblem(
        model=PointMass(), start=np.array([0.1, 0.1, 0.0, 0.0]), goal_center=np.array([0.8, 0.8]),
        goal_radius=0.05, state_low=np.array([0.0, 0.0, -1.0, -1.0]), state_high=np.array([1.0, 1.0, 1.0, 1.0]),
        action_low=np.full(2, -1.0), action_high=np.full(2, 1.0), control_period_s=0.1,
    )
    result = OmplPlanner(OmplConfig(max_control_steps=5)).plan(problem, budget=20_000, time_limit_s=60, seed=0)
    assert result.found
    np.testing.assert_allclose(np.diff(result.times), 0.1, atol=1e-12)
    assert np.hypot(*(result.states[-1, 0:2] - 0.8)) <= 0.05
