"""The model update of thesis §3.3.2 (stack/maze/learned_model.py, docs/model_update.md)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planners import BatchModel
from planners.astar import AStarPlanner
from stack.errors import InvalidInputError
from stack.maze import parse_maze, registry
from stack.maze.hardware_learning import EpisodeRecorder, ModelUpdateConfig, make_model_update_learner
from stack.maze.learned_model import (
    SOURCE_MODEL,
    SOURCE_NEAREST,
    ExtendedStateAStar,
    LearnedMazeModel,
    LearnedModelConfig,
    TripletSet,
    fit_actuator,
    learned_problem,
    triplets_from_run,
)
from stack.maze.library_store import open_maze_store
from stack.maze.physics import STATUS_RUNNING, MazeModel, MazePhysicsConfig
from stack.maze.planning import maze_astar, maze_problem
from stack.maze.pybullet_plant import PyBulletMazePlant, PyBulletPlantConfig

MAZE_A = registry.load_registered("maze_a")
DT = 1.0 / 30.0
MASS = MAZE_A.ball.mass_kg
LEVELS = np.array([-0.007, -0.0035, 0.0, 0.0035, 0.007])

# An open board (no walls, no holes) for fitting known dynamics without contacts.
OPEN = parse_maze({
    "format": "stack-maze/1", "name": "open", "board": {"width": 0.6, "height": 0.6}, "walls": [], "holes": [],
    "start": [0.3, 0.3], "goal": {"center": [0.58, 0.58], "radius": 0.01},
})


def _random_states(rng, n, maze=MAZE_A):
    """Legal states of ``maze``: free positions, speeds up to 0.2 m/s."""
    from stack.maze.geometry import MazeGeometry

    geo = MazeGeometry(maze)
    out = []
    while len(out) < n:
        p = rng.uniform([0.01, 0.01], [maze.width_m - 0.01, maze.height_m - 0.01])
        if geo.is_legal(p[None])[0] and geo.wall_clearance(p[None])[0] > 0.001:
            out.append(np.r_[p, rng.normal(0.0, 0.1, 2).clip(-0.2, 0.2)])
    return np.array(out)


def _camera_episodes(*, gain=0.7, latency=0, friction=0.005, episodes=12, steps=90, seed=0, bias=(0.0, 0.0)):
    """Episodes on the open board from a "true" dynamics that differs from the analytic model:
    the force acts ``latency`` periods late, scaled by ``gain``, plus a constant ``bias`` [N], with its
    own friction. Observed as
    the camera does, without noise: true positions, backward-difference velocities. Returns the
    triplets and the true episodes ``(states, actions)``."""
    rng = np.random.default_rng(seed)
    truth = MazeModel(OPEN, MazePhysicsConfig(friction_coefficient=friction))
    sets, episodes_out = [], []
    for e in range(episodes):
        s = np.array([0.3, 0.3, 0.0, 0.0])
        actions = np.repeat(rng.choice(LEVELS, (steps // 6 + 1, 2)), 6, axis=0)[:steps]  # held 6 periods
        applied = np.vstack([np.zeros((latency, 2)), actions])[:steps]
        states = [s]
        for k in range(steps):
            s = truth.step(s, gain * applied[k] + np.asarray(bias)).state
            states.append(s)
        states = np.array(states)
        obs = states.copy()
        obs[1:, 2:4] = np.diff(states[:, 0:2], axis=0) / DT
        sets.append(triplets_from_run(obs, actions, np.arange(steps + 1) * DT, run=f"e{e}"))
        episodes_out.append((states, actions))
    out = sets[0]
    for t in sets[1:]:
        out = out.concat(t)
    return out, episodes_out


# ------------------------------------------------------------- the empty model
@pytest.mark.parametrize("mode", ["nearest", "actuator", "actuator+residual"])
def test_no_triplets_equals_the_analytic_model_exactly(mode):
    rng = np.random.default_rng(1)
    states = _random_states(rng, 200)
    actions = rng.choice(LEVELS, (200, 2))
    model = LearnedMazeModel(MAZE_A, config=LearnedModelConfig(mode=mode))
    analytic = MazeModel(MAZE_A).step_batch(states, actions, dt_s=DT)
    learned = model.step_batch(states, actions, dt_s=DT)
    assert model.state_dim == 4 and model.fit is None
    assert np.array_equal(learned.states, analytic.states)
    assert np.array_equal(learned.status, analytic.status)
    assert np.array_equal(learned.t_s, analytic.t_s)
    assert (learned.source == SOURCE_MODEL).all()
    # a single action broadcast to every state, as the planners' protocol allows
    one = model.step_batch(states, actions[0])
    assert np.array_equal(one.states, MazeModel(MAZE_A).step_batch(states, actions[0]).states)


def test_too_few_triplets_keep_the_analytic_model():
    tri, _ = _camera_episodes(episodes=1, steps=30)
    model = LearnedMazeModel(OPEN, config=LearnedModelConfig(min_fit_triplets=300), triplets=tri)
    assert model.fit is None and model.state_dim == 4 and model.n_triplets == 30


# --------------------------------------------------------- the thesis' look-up
def test_nearest_applies_stored_changes_near_the_data_and_the_simulator_beyond_the_cutoff():
    """Thesis §3.3.2: triplets from a known different dynamics (force x0.5, friction x4)."""
    rng = np.random.default_rng(2)
    other = MazeModel(MAZE_A, MazePhysicsConfig(friction_coefficient=0.02))
    states = _random_states(rng, 300)
    actions = rng.choice(LEVELS, (300, 2))
    nxt = other.step_batch(states, 0.5 * actions, dt_s=DT)
    keep = (nxt.status == STATUS_RUNNING) & (nxt.bounces == 0)
    states, actions, deltas = states[keep], actions[keep], (nxt.states - states)[keep]
    tri = TripletSet(states, actions, deltas, np.zeros_like(actions), ("t",) * len(states))
    model = LearnedMazeModel(MAZE_A, config=LearnedModelConfig(mode="nearest"), triplets=tri)
    assert model.state_dim == 4

    # at the stored samples, and 1 mm / 1 cm/s away (weighted distance 0.14 < 1): the stored change
    near = states + np.array([0.001, 0.0, 0.01, 0.0])
    for query in (states, near):
        r = model.step_batch(query, actions, dt_s=DT)
        hit = r.source == SOURCE_NEAREST
        assert hit.mean() > 0.9
        np.testing.assert_allclose(r.states[hit], (query + deltas)[hit], atol=1e-12)
    # the other dynamics, as well as one stored sample can say (within the local variation)
    r = model.step_batch(near, actions, dt_s=DT)
    truth = other.step_batch(near, 0.5 * actions, dt_s=DT).states
    analytic = MazeModel(MAZE_A).step_batch(near, actions, dt_s=DT).states
    hit = r.source == SOURCE_NEAREST
    err_learned = np.abs(r.states[hit, 2:4] - truth[hit, 2:4]).mean()
    err_analytic = np.abs(analytic[hit, 2:4] - truth[hit, 2:4]).mean()
    assert err_learned < 0.2 * err_analytic

    # beyond the cutoff (an action off the stored grid: 0.00175 N x 1e6 = 1750; or 1.5 cm away):
    # the simulator, exactly
    other_action = actions + 0.00175
    far_states = _random_states(np.random.default_rng(3), 100)
    d = np.linalg.norm((far_states[:, None, 0:2] - states[None, :, 0:2]) * 100, axis=2).min(axis=1)
    far_states = far_states[d > 1.5]
    for q, a in ((states, other_action), (far_states, actions[: len(far_states)])):
        r = model.step_batch(q, a, dt_s=DT)
        assert (r.source == SOURCE_MODEL).all()
        assert np.array_equal(r.states, MazeModel(MAZE_A).step_batch(q, a, dt_s=DT).states)
    # another step length than the triplets': the simulator
    r = model.step_batch(states, actions, dt_s=DT / 2)
    assert (r.source == SOURCE_MODEL).all()


# --------------------------------------------------------- the actuator model
def test_actuator_fit_recovers_a_scaled_force_and_friction():
    tri, episodes = _camera_episodes(gain=0.7, latency=0, friction=0.02)
    fit = fit_actuator(tri, OPEN, LearnedModelConfig(min_fit_triplets=200))
    assert fit is not None
    assert fit.latency_periods == 0
    np.testing.assert_allclose(fit.gain, (0.7, 0.7), atol=0.02)
    assert abs(fit.friction_decel_m_s2 - 0.02 * 9.81) < 0.02
    assert fit.rms_fit_m < 0.8 * fit.rms_analytic_m  # (friction stops make the rest nonlinear)

    # the model predicts that dynamics near the data (from true states), far better than the simulator
    model = LearnedMazeModel(OPEN, config=LearnedModelConfig(min_fit_triplets=200), triplets=tri)
    truth = MazeModel(OPEN, MazePhysicsConfig(friction_coefficient=0.02))
    states, actions = episodes[0]
    ext = np.array([model.augment(states[k], actions[:k]) for k in range(len(actions))])
    pred = model.step_batch(ext, actions, dt_s=DT).states[:, 0:4]
    true_next = truth.step_batch(states[:-1], 0.7 * actions, dt_s=DT).states
    analytic = MazeModel(OPEN).step_batch(states[:-1], actions, dt_s=DT).states
    err = np.abs(pred[:, 2:4] - true_next[:, 2:4]).max()
    assert err < 0.05 * np.abs(analytic[:, 2:4] - true_next[:, 2:4]).max()
    assert err < 2e-3  # [m/s]


def test_actuator_fit_finds_a_latency_and_plans_for_it():
    tri, episodes = _camera_episodes(gain=0.7, latency=1)
    model = LearnedMazeModel(OPEN, config=LearnedModelConfig(min_fit_triplets=200), triplets=tri)
    fit = model.fit
    assert fit is not None and fit.latency_periods == 1
    np.testing.assert_allclose(fit.gain, (0.7, 0.7), atol=0.03)
    assert model.extended and model.state_dim == 8  # (x, y, dx, dy, u, q_1)
    # with a latency the command does not act in its own period...
    s = model.augment(np.array([0.3, 0.3, 0.0, 0.0]))
    r = model.step_batch(np.array([s, s]), np.array([[0.007, 0.0], [-0.007, 0.0]]), dt_s=DT)
    np.testing.assert_array_equal(r.states[0, 0:4], r.states[1, 0:4])
    np.testing.assert_array_equal(r.states[:, 6:8], [[0.007, 0.0], [-0.007, 0.0]])  # ...it is pending
    # ...and rollouts match the true (delayed) dynamics
    states, actions = episodes[1]
    x = model.augment(states[0])
    for k in range(60):
        x = model.step_batch(x[None], actions[k], dt_s=DT).states[0]
    assert np.linalg.norm(x[0:2] - states[60, 0:2]) < 0.002  # 2 s of rollout within 2 mm
    # a 4-column state is stepped with the actuator settled on the action (steady state)
    four = model.step_batch(states[:5], actions[:5], dt_s=DT)
    assert four.states.shape == (5, 4)


def test_residual_lookup_corrects_near_the_data_and_falls_back_beyond_the_cutoff():
    # a constant push of 1 mN in x (0.12 m/s^2) that the actuator model (gain x command) cannot express
    drifted, _ = _camera_episodes(gain=0.7, latency=0, episodes=8, bias=(0.001, 0.0))
    tri = drifted
    cfg = LearnedModelConfig(mode="actuator+residual", min_fit_triplets=200, wall_margin_m=0.0)
    plain = LearnedMazeModel(OPEN, config=dataclasses.replace(cfg, mode="actuator"), triplets=drifted)
    model = LearnedMazeModel(OPEN, config=cfg, triplets=drifted)
    rows = np.flatnonzero(np.array([r == "e0" for r in tri.runs]))  # the first episode, as recorded
    probe = np.array([model.augment(tri.states[k], tri.actions[rows[0]:k]) for k in rows])
    a = tri.actions[rows]
    r, r0 = model.step_batch(probe, a, dt_s=DT), plain.step_batch(probe, a, dt_s=DT)
    hit = r.source == SOURCE_NEAREST
    assert hit.any()
    corr = (r.states - r0.states)[hit]
    # corrected towards the push (the actuator fit absorbs part of it into gain and friction)
    assert corr[:, 2].mean() > 0.001 and abs(corr[:, 3].mean()) < 0.5 * corr[:, 2].mean()
    far = probe.copy()
    far[:, 0:2] = [0.05, 0.55]  # no sample within 1 cm there
    r, r0 = model.step_batch(far, a, dt_s=DT), plain.step_batch(far, a, dt_s=DT)
    assert (r.source == SOURCE_MODEL).all() and np.array_equal(r.states, r0.states)


# ---------------------------------------------------------------- planning
def test_protocol_and_astar_plans_on_the_learned_model():
    tri, _ = _camera_episodes(gain=0.7, latency=1, episodes=6)
    empty = LearnedMazeModel(MAZE_A)
    fitted = LearnedMazeModel(MAZE_A)
    fitted.adopt_fit(fit_actuator(tri, OPEN, LearnedModelConfig(min_fit_triplets=200)))  # the robot's actuator
    assert isinstance(empty, BatchModel) and isinstance(fitted, BatchModel)
    assert fitted.state_dim == 8
    planner = maze_astar(MAZE_A)
    # the empty model through maze_problem(model=...): the analytic plan exactly
    p0 = planner.plan(maze_problem(MAZE_A, model=empty), budget=20_000, time_limit_s=20)
    pa = planner.plan(maze_problem(MAZE_A), budget=20_000, time_limit_s=20)
    assert p0.found and np.array_equal(p0.states, pa.states) and np.array_equal(p0.actions, pa.actions)
    # the fitted model with its extended state
    problem = learned_problem(MAZE_A, fitted)
    assert problem.state_dim == 8
    plan = ExtendedStateAStar.from_planner(planner).plan(problem, budget=20_000, time_limit_s=20)
    assert plan.found and plan.states.shape[1] == 8
    # replaying the plan's actions on the model reproduces its states
    x = plan.states[0]
    for k in range(10):
        x = fitted.step_batch(x[None], plan.actions[k], dt_s=DT).states[0]
        np.testing.assert_allclose(x, plan.states[k + 1], atol=1e-12)
    # plain 4-d planning on it works too (the settled-actuator semantics)
    p4 = planner.plan(maze_problem(MAZE_A, model=fitted), budget=20_000, time_limit_s=20)
    assert p4.found and p4.states.shape[1] == 4


def test_extended_astar_bins_keep_pending_commands_apart():
    planner = ExtendedStateAStar.from_planner(maze_astar(MAZE_A))
    s = np.array([[0.1, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0035, 0.0], [0.1, 0.1, 0.0, 0.0, 0.001, 0.0, 0.007, 0.0]])
    b = planner._bins(s)
    assert b[0][:4] == b[1][:4] and b[0] != b[1]
    assert planner._bins(s[:, 0:4]) == AStarPlanner._bins(planner, s[:, 0:4])


# -------------------------------------------------------------------- store
def test_triplets_round_trip_through_the_store_and_give_the_same_model(tmp_path):
    tri, _ = _camera_episodes(gain=0.7, latency=1, episodes=5)
    store = open_maze_store(tmp_path / "lib.sqlite", OPEN)
    for run in dict.fromkeys(tri.runs):
        rows = np.array([r == run for r in tri.runs])
        store.add_triplets(tri.states[rows], tri.actions[rows], tri.deltas[rows], tri.prev_actions[rows], run=run)
    back = TripletSet.from_store(store.triplets())
    store.close()
    for name in ("states", "actions", "deltas", "prev_actions"):
        assert np.array_equal(getattr(back, name), getattr(tri, name))
    assert back.runs == tri.runs
    assert len(back.episodes()) == 5
    cfg = LearnedModelConfig(min_fit_triplets=200)
    a, b = LearnedMazeModel(OPEN, config=cfg, triplets=tri), LearnedMazeModel(OPEN, config=cfg, triplets=back)
    assert a.fit == b.fit


def test_triplets_from_run_drop_a_short_final_period():
    obs = np.cumsum(np.ones((5, 4)) * 0.001, axis=0)
    acts = np.full((4, 2), 0.0035)
    t = np.array([0, 1, 2, 3, 3.4]) * DT
    tri = triplets_from_run(obs, acts, t, run="r")
    assert len(tri) == 3
    np.testing.assert_array_equal(tri.prev_actions[0], [0, 0])
    np.testing.assert_array_equal(tri.prev_actions[1:], acts[:2])
    np.testing.assert_allclose(tri.deltas, np.diff(obs, axis=0)[:3])
    with pytest.raises(InvalidInputError):
        triplets_from_run(obs, acts[:2])
    with pytest.raises(InvalidInputError):
        LearnedModelConfig(mode="kernel")


# ---------------------------------------------------------- learning loop
def test_model_update_learner_on_the_pybullet_plant(tmp_path):
    """A few starts on the PyBullet plant: triplets stored per run, the model fitted once there
    are enough, the initial library re-planned on it, a resumed learner reloads everything."""
    path = tmp_path / "hw.sqlite"
    store = open_maze_store(path, MAZE_A)
    with PyBulletMazePlant(MAZE_A, PyBulletPlantConfig(seed=5)) as plant:
        learner = make_model_update_learner(MAZE_A, plant, seed=5, store=store,
                                            model_config=LearnedModelConfig(min_fit_triplets=60))
        assert isinstance(learner.plant, EpisodeRecorder)
        records = [learner.run() for _ in range(3)]
        stored = store.triplets()
        assert len(stored) == learner.model.n_triplets > 0
        assert len(stored) == sum(len(r.trace.actions) - (r.outcome in ("goal", "hole")) for r in records)
        assert learner.model.fit is not None and learner.model.state_dim >= 4
        assert learner.replans == 1
        n_traj = learner.library.n_trajectories
        store.close()
    store = open_maze_store(path, MAZE_A)
    with PyBulletMazePlant(MAZE_A, PyBulletPlantConfig(seed=6)) as plant:
        again = make_model_update_learner(MAZE_A, plant, seed=6, store=store,
                                          model_config=LearnedModelConfig(min_fit_triplets=60),
                                          update=ModelUpdateConfig())
        assert again.library.n_trajectories == n_traj
        assert again.model.n_triplets == len(stored) and again.model.fit == learner.model.fit
        again.run()
        assert again.replans == 0  # the model was fitted already
    store.close()


def test_episode_recorder_knows_the_commands_before_an_observation():
    with PyBulletMazePlant(MAZE_A, PyBulletPlantConfig(seed=1)) as plant:
        rec = EpisodeRecorder(plant)
        o0 = rec.reset(seed=1)
        o1 = rec.apply([0.0035, 0.0])
        o2 = rec.apply([0.0, 0.007])
        assert rec.commands_before(o0.state).shape == (0, 2)
        np.testing.assert_array_equal(rec.commands_before(o2.state), [[0.0035, 0.0], [0.0, 0.007]])
        np.testing.assert_array_equal(rec.commands_before(o1.state.copy()), [[0.0035, 0.0]])
        assert rec.commands_before(np.array([0.5, 0.5, 0.0, 0.0])) is None
