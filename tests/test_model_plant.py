"""The analytic plant behind the MazePlant interface, the rollout runner, traces and the env."""

from __future__ import annotations

import numpy as np
import pytest

from stack.errors import InvalidInputError, PlantError
from stack.maze import Outcome, parse_maze
from stack.maze.env import MazeEnv
from stack.maze.model_plant import ModelPlant, ModelPlantConfig
from stack.maze.physics import MazeModel, MazePhysicsConfig
from stack.maze.rollout import constant_force_policy, run_episode
from stack.maze.trace import Trace, load_trace, save_trace

MAZE = parse_maze(
    {
        "format": "stack-maze/1",
        "name": "plant_test",
        "board": {"width": 0.289, "height": 0.184},
        "walls": [{"from": [0.10, 0.0], "to": [0.10, 0.12], "thickness": 0.005}],
        "holes": [{"center": [0.05, 0.14], "radius": 0.008}],
        "start": [0.02, 0.02],
        "goal": {"center": [0.26, 0.16], "radius": 0.012},
    }
)


def test_reset_observe_apply_follow_the_model_exactly():
    plant = ModelPlant(MAZE)
    obs = plant.reset()
    np.testing.assert_array_equal(obs.state, MAZE.start_state)
    assert obs.status is Outcome.RUNNING and obs.t_s == 0.0
    model = MazeModel(MAZE, MazePhysicsConfig())
    s = MAZE.start_state
    for _ in range(10):
        obs = plant.apply(np.array([0.003, 0.004]))
        s = model.step(s, np.array([0.003, 0.004])).state
        np.testing.assert_array_equal(obs.state, s)
    assert obs.t_s == pytest.approx(10 / 30)


def test_terminal_status_and_apply_after_it():
    plant = ModelPlant(MAZE)
    plant.reset(state=np.array([0.05, 0.11, 0.0, 0.3]))
    obs = plant.observe()
    while obs.status is Outcome.RUNNING:
        obs = plant.apply(np.zeros(2))
    assert obs.status is Outcome.HOLE
    with pytest.raises(PlantError, match="reset"):
        plant.apply(np.zeros(2))
    plant.reset()
    assert plant.status is Outcome.RUNNING


@pytest.mark.parametrize(
    "state", [np.array([0.10, 0.05, 0, 0]), np.array([0.05, 0.14, 0, 0]), np.array([0.1, 0.1, np.nan, 0]), np.zeros(3)]
)
def test_bad_reset_states_are_refused(state):
    with pytest.raises(InvalidInputError, match="state"):
        ModelPlant(MAZE).reset(state=state)


def test_noise_is_seeded_by_config_and_reset():
    cfg = ModelPlantConfig(physics=MazePhysicsConfig(noise_scale=0.02), seed=4)
    a = run_episode(ModelPlant(MAZE, cfg), constant_force_policy([0.004, 0.002]), max_time_s=1.0)
    b = run_episode(ModelPlant(MAZE, cfg), constant_force_policy([0.004, 0.002]), max_time_s=1.0)
    c = run_episode(ModelPlant(MAZE, cfg), constant_force_policy([0.004, 0.002]), max_time_s=1.0, seed=5)
    np.testing.assert_array_equal(a.states, b.states)
    assert not np.array_equal(a.states, c.states)


def test_rollout_trace_round_trips(tmp_path):
    trace = run_episode(ModelPlant(MAZE), constant_force_policy([0.006, 0.0]), max_time_s=2.0)
    assert trace.outcome in ("timeout", "goal", "hole")
    assert trace.states.shape == (trace.actions.shape[0] + 1, 4)
    assert trace.bounces >= 1  # it hits the wall at x = 0.10
    path = save_trace(trace, tmp_path / "t.npz")
    back = load_trace(path)
    np.testing.assert_array_equal(back.states, trace.states)
    np.testing.assert_array_equal(back.actions, trace.actions)
    assert (back.outcome, back.maze_hash, back.bounces) == (trace.outcome, MAZE.content_hash(), trace.bounces)


def test_timeout_stops_at_the_limit():
    trace = run_episode(ModelPlant(MAZE), constant_force_policy([0.0, 0.0]), max_time_s=0.5)
    assert trace.outcome == "timeout"
    assert trace.t[-1] == pytest.approx(0.5)


def test_trace_validation(tmp_path):
    with pytest.raises(InvalidInputError, match="actions"):
        Trace(t=np.zeros(3), states=np.zeros((3, 4)), actions=np.zeros((3, 2)), outcome="goal")
    with pytest.raises(InvalidInputError, match="outcome"):
        Trace(t=np.zeros(1), states=np.zeros((1, 4)), actions=np.zeros((0, 2)), outcome="won")
    junk = tmp_path / "junk.npz"
    np.savez(junk, a=np.zeros(2))
    with pytest.raises(InvalidInputError, match="stack-trace/1"):
        load_trace(junk)
    (tmp_path / "text.npz").write_text("hello")
    with pytest.raises(InvalidInputError):
        load_trace(tmp_path / "text.npz")


def test_env_rewards_and_truncation():
    env = MazeEnv(ModelPlant(MAZE))
    obs, info = env.reset(state=np.array([0.05, 0.11, 0.0, 0.3]))
    total, terminated = 0.0, False
    while not terminated:
        obs, reward, terminated, truncated, info = env.step(np.zeros(2))
        total += reward
    assert info["status"] == "hole" and total < -900
    from stack.maze.env import MazeEnvConfig

    env = MazeEnv(ModelPlant(MAZE), MazeEnvConfig(max_time_s=0.2))
    env.reset()
    steps = 0
    truncated = False
    while not truncated:
        _, reward, _, truncated, _ = env.step(np.array([1.0, 1.0]))  # clipped to 0.007 N
        steps += 1
    assert steps == 6 and reward == -1.0
