"""Local feedback gains along stored trajectories (stack.library.feedback): the Riccati recursion
against scipy's algebraic Riccati solution, the finite-difference Jacobians against the closed-form
sliding block, the corrected policy, persistence, and the closed-loop effect."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from stack.errors import InvalidInputError
from stack.library import TrajectoryLibrary
from stack.library.feedback import FeedbackConfig, linearize_along, trajectory_gains, tvlqr_gains
from stack.library.policy import LibraryPolicy
from stack.maze.layout import parse_maze
from stack.maze.library_store import StoreSink, load_library, open_maze_store
from stack.maze.model_plant import ModelPlant, ModelPlantConfig
from stack.maze.physics import MazeModel, MazePhysicsConfig
from stack.maze.plant import MazeObservation, Outcome
from stack.maze.registry import load_registered
from stack.maze.rollout import run_episode

DT = 1.0 / 30.0


def open_board(**physics):
    """A wall-less, hole-less board (goal far in a corner), so the marble flies freely."""
    doc = {
        "format": "stack-maze/1", "name": "open", "board": {"width": 0.289, "height": 0.184},
        "ball": {"radius": 0.0064, "mass": 0.0084}, "walls": [], "holes": [],
        "start": [0.05, 0.09], "goal": {"center": [0.27, 0.17], "radius": 0.008},
    }
    return parse_maze(doc)


def double_integrator(mass_kg: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    A = np.eye(4)
    A[0, 2] = A[1, 3] = dt
    B = np.zeros((4, 2))
    B[0, 0] = B[1, 1] = dt * dt / (2 * mass_kg)
    B[2, 0] = B[3, 1] = dt / mass_kg
    return A, B


def straight_trajectory(maze, model, *, steps: int = 40, force=(0.002, 0.0)):
    states = [np.array([0.05, 0.09, 0.0, 0.0])]
    for _ in range(steps):
        states.append(model.step(states[-1], np.array(force), dt_s=DT).state)
    return np.array(states), np.tile(np.array(force), (steps, 1))


def test_long_horizon_gain_converges_to_the_algebraic_riccati_gain():
    A, B = double_integrator(0.0084, DT)
    cfg = FeedbackConfig()
    T = 400
    K = tvlqr_gains(np.repeat(A[None], T, 0), np.repeat(B[None], T, 0), cfg.Q, cfg.R, cfg.Q)
    P = scipy.linalg.solve_discrete_are(A, B, cfg.Q, cfg.R)
    K_inf = np.linalg.solve(cfg.R + B.T @ P @ B, B.T @ P @ A)
    np.testing.assert_allclose(K[0], K_inf, rtol=1e-6)
    # the closed loop is stable
    assert np.max(np.abs(np.linalg.eigvals(A - B @ K[0]))) < 1.0


def test_finite_differences_match_the_frictionless_sliding_block():
    maze = open_board()
    model = MazeModel(maze, MazePhysicsConfig(friction_coefficient=0.0))
    states, actions = straight_trajectory(maze, model)
    A, B, valid = linearize_along(model, states, actions, dt_s=DT)
    assert valid.all()
    A0, B0 = double_integrator(maze.ball.mass_kg, DT)
    np.testing.assert_allclose(A, np.repeat(A0[None], len(actions), 0), atol=1e-6)
    np.testing.assert_allclose(B, np.repeat(B0[None], len(actions), 0), rtol=1e-5)


def test_segments_ending_in_an_event_borrow_the_nearest_valid_jacobians():
    maze = load_registered("maze_a")
    model = MazeModel(maze)
    hole = maze.holes_array[0]
    # Roll towards the first hole's centre until the marble falls in.
    states = [np.array([hole[0] - 0.04, hole[1], 0.0, 0.0])]
    actions = []
    while len(actions) < 200:
        r = model.step(states[-1], np.array([0.003, 0.0]), dt_s=DT)
        actions.append([0.003, 0.0])
        states.append(r.state)
        if r.status != 0:
            break
    A, B, valid = linearize_along(model, np.array(states), np.array(actions), dt_s=DT)
    assert not valid[-1] and valid[0]
    last_good = np.flatnonzero(valid)[-1]
    np.testing.assert_array_equal(A[-1], A[last_good])
    assert np.all(np.isfinite(trajectory_gains(model, np.array(states), np.array(actions), dt_s=DT)))


def test_policy_applies_the_correction_and_clips():
    lib = TrajectoryLibrary()
    states = np.array([[0.05, 0.05, 0.0, 0.0], [0.06, 0.05, 0.1, 0.0]])
    K = np.zeros((1, 2, 4))
    K[0, 0, 0] = 0.5  # N per m of x error: 2 mm ahead cancels the planned 0.001 N
    lib.add_trajectory(states, np.array([[0.001, 0.0]]), gains=K)
    obs = MazeObservation(t_s=0.0, state=np.array([0.052, 0.05, 0.0, 0.0]), status=Outcome.RUNNING)
    plain = LibraryPolicy(lib)(obs)
    with_fb = LibraryPolicy(lib, feedback=True)(obs)
    np.testing.assert_allclose(plain, [0.001, 0.0])
    np.testing.assert_allclose(with_fb, [0.0, 0.0], atol=1e-15)  # 0.001 - 0.5 * 0.002
    far = MazeObservation(t_s=0.0, state=np.array([0.07, 0.05, 0.0, 0.0]), status=Outcome.RUNNING)
    np.testing.assert_allclose(LibraryPolicy(lib, feedback=True, max_force_n=0.007)(far), [-0.007, 0.0])


def test_gains_validation_and_set_gains():
    lib = TrajectoryLibrary()
    states = np.zeros((3, 4))
    states[:, 0] = [0.05, 0.06, 0.07]
    with pytest.raises(InvalidInputError, match="gains"):
        lib.add_trajectory(states, np.zeros((2, 2)), gains=np.zeros((3, 2, 4)))
    tid = lib.add_trajectory(states, np.zeros((2, 2)))
    assert lib.trajectory(tid).gains is None
    np.testing.assert_array_equal(lib.lookup(states[1]).gain, np.zeros((2, 4)))
    g = np.arange(16, dtype=float).reshape(2, 2, 4)
    lib.set_gains(tid, g)
    np.testing.assert_array_equal(lib.trajectory(tid).gains, g)
    np.testing.assert_array_equal(lib.lookup(states[1]).gain, g[1])


def test_gains_survive_the_store(tmp_path):
    maze = load_registered("maze_a")
    model = MazeModel(maze)
    states, actions = straight_trajectory(maze, model, steps=10)
    states = states + np.array([0.0, -0.04, 0.0, 0.0])  # keep it on the board's free part
    gains = trajectory_gains(model, states, actions, dt_s=DT)
    store = open_maze_store(tmp_path / "lib.sqlite", maze)
    StoreSink(store).trajectory_added(trajectory_id=0, states=states, actions=actions,
                                      times=np.arange(11) * DT, origin="initial", planner="astar", gains=gains)
    store.close()
    store = open_maze_store(tmp_path / "lib.sqlite", maze, create=False)
    lib, _ = load_library(store)
    store.close()
    np.testing.assert_array_equal(lib.trajectory(0).gains, gains)


def test_feedback_pulls_the_marble_back_onto_the_trajectory():
    """Started 5 mm beside a straight stored trajectory, the plain policy keeps the offset; the
    feedback policy brings the marble back onto it."""
    maze = open_board()
    model = MazeModel(maze)
    states, actions = straight_trajectory(maze, model, steps=60, force=(0.0015, 0.0))
    lib = TrajectoryLibrary()
    lib.add_trajectory(states, actions, gains=trajectory_gains(model, states, actions, dt_s=DT))
    plant = ModelPlant(maze, ModelPlantConfig())
    start = states[0] + np.array([0.0, 0.005, 0.0, 0.0])
    offsets = {}
    for feedback in (False, True):
        trace = run_episode(plant, LibraryPolicy(lib, feedback=feedback), max_time_s=1.5, state=start)
        offsets[feedback] = abs(trace.states[-1, 1] - states[0, 1])
    assert offsets[False] > 0.004
    assert offsets[True] < 0.001


def test_config_validation():
    with pytest.raises(InvalidInputError, match="r_force"):
        FeedbackConfig(r_force=0.0)
    with pytest.raises(InvalidInputError, match="terminal_scale"):
        FeedbackConfig(terminal_scale=-1.0)
