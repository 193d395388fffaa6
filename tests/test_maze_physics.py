"""The analytic simulator against closed form (thesis §1.2.1; docs/maze_physics.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stack.errors import InvalidInputError
from stack.maze import parse_maze
from stack.maze.geometry import MazeGeometry
from stack.maze.physics import STATUS_GOAL, STATUS_HOLE, STATUS_RUNNING, MazeModel, MazePhysicsConfig

W, H = 0.289, 0.184
R_BALL = 0.0064
M_BALL = 0.0084
G = 9.81
MU = MazePhysicsConfig().friction_coefficient
MUG = MU * G


def make_maze(walls=(), holes=(), start=(0.02, 0.02), goal=((0.27, 0.165), 0.01)):
    return parse_maze(
        {
            "format": "stack-maze/1",
            "name": "t",
            "board": {"width": W, "height": H},
            "walls": [{"from": list(a), "to": list(b), "thickness": t} for a, b, t in walls],
            "holes": [{"center": list(c), "radius": r} for c, r in holes],
            "start": list(start),
            "goal": {"center": list(goal[0]), "radius": goal[1]},
        }
    )


EMPTY = make_maze()


def model(maze=EMPTY, **kw):
    return MazeModel(maze, MazePhysicsConfig(**kw))


# ------------------------------------------------------------------ free motion
@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.6, 0.8), (-0.28, 0.96)])
def test_constant_force_from_rest_matches_closed_form(direction):
    d = np.array(direction)
    force = 0.004 * d
    m = model()
    s = np.array([0.14, 0.09, 0.0, 0.0])
    T = 0.1
    for _ in range(3):  # three steps of 1/30 s
        s = m.step(s, force).state
    acc = (0.004 - MUG * M_BALL) / M_BALL
    expected_pos = np.array([0.14, 0.09]) + 0.5 * acc * T**2 * d
    np.testing.assert_allclose(s[0:2], expected_pos, atol=1e-12)
    np.testing.assert_allclose(s[2:4], acc * T * d, atol=1e-12)


def test_force_below_friction_does_not_move_a_resting_marble():
    m = model()
    assert m.friction_force_n < 0.0007375  # the smallest non-zero action used anywhere
    s = np.array([0.14, 0.09, 0.0, 0.0])
    r = m.step(s, np.array([0.9 * m.friction_force_n, 0.0]))
    np.testing.assert_array_equal(r.state, s)
    r = m.step(s, np.array([0.0007375, 0.0]))
    assert r.state[2] > 0.0


@pytest.mark.parametrize("speed,angle", [(0.05, 0.0), (0.1, 1.0), (0.12, 2.5)])
def test_friction_stopping_distance_and_time(speed, angle):
    m = model()
    d = np.array([math.cos(angle), math.sin(angle)])
    s0 = np.array([0.0, 0.0, *(speed * d)])
    s0[0:2] = [0.144, 0.092] - d * speed**2 / (4 * MUG)  # centred path
    s = s0.copy()
    t_stop = speed / MUG
    steps = int(math.ceil(t_stop / m.dt_s)) + 3
    for k in range(steps):
        s = m.step(s, np.zeros(2)).state
    np.testing.assert_allclose(np.linalg.norm(s[0:2] - s0[0:2]), speed**2 / (2 * MUG), rtol=1e-10)
    np.testing.assert_array_equal(s[2:4], [0.0, 0.0])
    # Still moving just before t_stop, at rest just after (exact stop time).
    s = s0.copy()
    r = m.step(s, np.zeros(2), dt_s=t_stop * (1 - 1e-6))
    assert np.linalg.norm(r.state[2:4]) > 0
    r = m.step(s0, np.zeros(2), dt_s=t_stop * (1 + 1e-6))
    assert np.linalg.norm(r.state[2:4]) == 0


# --------------------------------------------------------------------- bounces
WALL_X = 0.15
THICK = 0.004
VERTICAL = make_maze(walls=[((WALL_X, 0.0), (WALL_X, H), THICK)])
SURFACE_X = WALL_X - THICK / 2 - R_BALL  # where the ball centre touches the wall


def _decel_path(x0, v0, a, t):
    return x0 + v0 * t + 0.5 * a * t * t, v0 + a * t


def test_head_on_bounce_matches_closed_form():
    m = model(VERTICAL)
    v0 = 0.4
    x0 = SURFACE_X - 0.006
    r = m.step(np.array([x0, 0.09, v0, 0.0]), np.zeros(2))
    # Contact time: x0 + v0 t - mug t^2/2 = SURFACE_X.
    tc = (v0 - math.sqrt(v0**2 - 2 * MUG * (SURFACE_X - x0))) / MUG
    vc = v0 - MUG * tc
    rest = m.dt_s - tc
    v_after = -0.7 * vc
    x_exp, v_exp = _decel_path(SURFACE_X, v_after, +MUG, rest)
    assert r.bounces == 1
    np.testing.assert_allclose(r.state, [x_exp, 0.09, v_exp, 0.0], atol=1e-9)


def test_oblique_bounce_scales_normal_speed_and_keeps_tangential():
    m = model(VERTICAL, friction_coefficient=0.0)
    vx, vy = 0.3, 0.2
    x0 = SURFACE_X - 0.003
    r = m.step(np.array([x0, 0.05, vx, vy]), np.zeros(2))
    tc = (SURFACE_X - x0) / vx
    rest = m.dt_s - tc
    expected = [SURFACE_X - 0.7 * vx * rest, 0.05 + vy * m.dt_s, -0.7 * vx, vy]
    np.testing.assert_allclose(r.state, expected, atol=1e-9)
    # With friction: the tangential speed is kept up to friction (it only loses mu*g*t).
    mf = model(VERTICAL)
    rf = mf.step(np.array([x0, 0.05, vx, vy]), np.zeros(2))
    assert rf.bounces == 1
    assert rf.state[3] < vy
    assert rf.state[3] > vy - MUG * mf.dt_s - 1e-12
    assert rf.state[2] < 0


def test_multiple_bounces_in_one_slice_in_a_corner():
    m = model(EMPTY, friction_coefficient=0.0)
    # Heading into the lower-left corner; both walls are hit within one step.
    xw = yw = R_BALL
    x0, y0 = xw + 0.004, yw + 0.007
    vx, vy = -0.5, -0.5
    r = m.step(np.array([x0, y0, vx, vy]), np.zeros(2))
    assert r.bounces == 2
    t1 = (x0 - xw) / -vx  # x wall first
    t2 = (y0 - yw) / -vy
    T = m.dt_s
    x_exp = xw + 0.7 * -vx * (T - t1)
    y_exp = yw + 0.7 * -vy * (T - t2)
    np.testing.assert_allclose(r.state, [x_exp, y_exp, 0.35, 0.35], atol=1e-9)


def test_marble_pushed_into_a_corner_comes_to_rest():
    m = model()
    s = np.array([0.03, 0.03, -0.2, -0.3])
    for _ in range(300):
        s = m.step(s, np.array([-0.007, -0.007])).state
    np.testing.assert_allclose(s, [R_BALL, R_BALL, 0.0, 0.0], atol=1e-8)
    # Pushed along a wall it slides along it with the tangential force minus friction.
    s = np.array([0.1, R_BALL, 0.0, 0.0])
    r = m.step(s, np.array([0.004, -0.007]))
    acc = (0.004 - MUG * M_BALL) / M_BALL
    np.testing.assert_allclose(r.state, [0.1 + 0.5 * acc * m.dt_s**2, R_BALL, acc * m.dt_s, 0.0], atol=1e-9)


@settings(max_examples=300, deadline=None)
@given(
    x=st.floats(0.01, SURFACE_X - 0.0001),
    y=st.floats(0.01, H - 0.01),
    vx=st.floats(-5.0, 5.0),
    vy=st.floats(-5.0, 5.0),
    fx=st.floats(-0.007, 0.007),
    fy=st.floats(-0.007, 0.007),
)
def test_no_tunnelling_through_a_thin_wall_at_any_speed(x, y, vx, vy, fx, fy):
    m = model(make_maze(walls=[((WALL_X, 0.0), (WALL_X, H), 0.0005)]))
    s = np.array([x, y, vx, vy])
    for _ in range(5):
        s = m.step(s, np.array([fx, fy])).state
        assert s[0] <= WALL_X - 0.00025 - R_BALL + 1e-9
        assert R_BALL - 1e-9 <= s[1] <= H - R_BALL + 1e-9


@pytest.mark.parametrize("speed", [0.5, 2.0, 5.0])
def test_no_tunnelling_through_a_post_end_cap(speed):
    post = make_maze(walls=[((0.15, 0.09), (0.15, 0.09), 0.002)])
    m = model(post, friction_coefficient=0.0)
    geometry = MazeGeometry(post)
    for offset in np.linspace(-0.0073, 0.0073, 15):
        s = np.array([0.15 - 0.02, 0.09 + offset, speed, 0.0])
        r = m.step(s, np.zeros(2), dt_s=0.04 / speed)
        assert r.bounces == 1
        assert geometry.wall_clearance(r.state[None, 0:2])[0] >= -1e-9


MAZE = make_maze(
    walls=[((0.10, 0.0), (0.10, 0.12), 0.005), ((0.18, 0.184), (0.18, 0.06), 0.005), ((0.2, 0.03), (0.26, 0.09), 0.004)],
    holes=[((0.05, 0.14), 0.008), ((0.14, 0.05), 0.008), ((0.23, 0.15), 0.0075)],
)


@settings(max_examples=400, deadline=None)
@given(
    x=st.floats(0.0, W),
    y=st.floats(0.0, H),
    vx=st.floats(-1.0, 1.0),
    vy=st.floats(-1.0, 1.0),
)
def test_energy_never_grows_without_applied_force(x, y, vx, vy):
    m = model(MAZE)
    s = np.array([x, y, vx, vy])
    for _ in range(4):
        r = m.step(s, np.zeros(2))
        assert np.all(np.isfinite(r.state))
        assert r.state[2] ** 2 + r.state[3] ** 2 <= s[2] ** 2 + s[3] ** 2 + 1e-15
        if r.status != STATUS_RUNNING:
            break
        # Every running state is a legal position (pushed out of walls if it started inside one).
        assert MazeGeometry(MAZE).wall_clearance(r.state[None, 0:2])[0] >= -1e-9
        s = r.state


# --------------------------------------------------------------- holes and goal
def test_fast_marble_cannot_skip_a_hole_and_the_event_is_where_it_happens():
    maze = make_maze(holes=[((0.15, 0.09), 0.007)])
    m = model(maze)
    # 1.5 m/s: 50 mm per step, much more than the hole's 14 mm diameter.
    s = np.array([0.15 - 0.03, 0.09 + 0.003, 1.5, 0.0])
    r = m.step(s, np.zeros(2))
    assert r.status == STATUS_HOLE
    assert 0.0 < r.t_s < m.dt_s
    np.testing.assert_allclose(np.hypot(r.state[0] - 0.15, r.state[1] - 0.09), 0.007, atol=1e-9)
    # Closed-form entry time: x(t) = x0 + v t - mug t^2 / 2 reaches 0.15 - sqrt(r^2 - 0.003^2).
    x_entry = 0.15 - math.sqrt(0.007**2 - 0.003**2)
    d = x_entry - s[0]
    t_exp = (1.5 - math.sqrt(1.5**2 - 2 * MUG * d)) / MUG
    assert r.t_s == pytest.approx(t_exp, abs=1e-9)


def test_goal_event():
    m = model()
    gx, gy = EMPTY.goal.center_m
    s = np.array([gx - 0.05, gy, 2.0, 0.0])
    r = m.step(s, np.zeros(2))
    assert r.status == STATUS_GOAL
    assert r.state[0] == pytest.approx(gx - EMPTY.goal.radius_m, abs=1e-9)


# -------------------------------------------------------------- batch and noise
def test_batch_and_single_step_agree_exactly():
    m = model(MAZE)
    rng = np.random.default_rng(3)
    n = 3000
    states = np.column_stack(
        [rng.uniform(0, W, n), rng.uniform(0, H, n), rng.uniform(-0.6, 0.6, n), rng.uniform(-0.6, 0.6, n)]
    )
    actions = rng.uniform(-0.007, 0.007, (n, 2))
    batch = m.step_batch(states, actions)
    for i in range(n):
        r = m.step(states[i], actions[i])
        assert np.array_equal(r.state, batch.states[i])
        assert r.status == batch.status[i]
        assert r.t_s == batch.t_s[i]
        assert r.bounces == batch.bounces[i]
    assert set(np.unique(batch.status)) >= {STATUS_RUNNING, STATUS_HOLE}
    # Small batches run on the serial kernel: identical results.
    small = m.step_batch(states[:100], actions[:100])
    np.testing.assert_array_equal(small.states, batch.states[:100])
    np.testing.assert_array_equal(small.status, batch.status[:100])


def test_noise_is_speed_scaled_seeded_and_reproducible():
    cfg = MazePhysicsConfig(noise_scale=0.01)
    s = np.array([0.14, 0.09, 0.1, 0.0])
    a = np.array([0.001, 0.0])

    def run(seed):
        m = MazeModel(EMPTY, cfg, rng=np.random.default_rng(seed))
        return np.array([m.step(s, a).state for _ in range(200)])

    r1, r2, r3 = run(1), run(1), run(2)
    np.testing.assert_array_equal(r1, r2)
    assert not np.array_equal(r1, r3)
    # At rest there is no noise (std proportional to speed).
    m = MazeModel(EMPTY, cfg, rng=np.random.default_rng(0))
    rest = np.array([0.14, 0.09, 0.0, 0.0])
    clean = model().step(rest, a).state
    np.testing.assert_array_equal(m.step(rest, a).state, clean)
    # The velocity change's std matches noise_scale * speed * dt / m (per axis, no hits).
    dv = r1[:, 3] - 0.0
    expected_std = 0.01 * 0.1 * cfg.dt_s / M_BALL
    assert np.std(dv) == pytest.approx(expected_std, rel=0.15)
    # Batch noise: same generator stream gives the same result as sequential steps.
    mb = MazeModel(EMPTY, cfg, rng=np.random.default_rng(5))
    ms = MazeModel(EMPTY, cfg, rng=np.random.default_rng(5))
    batch = mb.step_batch(np.tile(s, (4, 1)), np.tile(a, (4, 1)))
    seq = np.array([ms.step(s, a).state for _ in range(4)])
    np.testing.assert_array_equal(batch.states, seq)


def test_noise_without_generator_is_refused():
    with pytest.raises(InvalidInputError, match="rng"):
        MazeModel(EMPTY, MazePhysicsConfig(noise_scale=0.1)).step(np.zeros(4) + 0.05, np.zeros(2))


def test_bad_config_and_inputs_are_refused():
    with pytest.raises(InvalidInputError, match="friction_coefficient"):
        MazePhysicsConfig(friction_coefficient=-1.0)
    with pytest.raises(InvalidInputError, match="restitution"):
        MazePhysicsConfig(restitution=1.5)
    m = model()
    with pytest.raises(InvalidInputError):
        m.step(np.array([np.nan, 0, 0, 0]), np.zeros(2))
    with pytest.raises(InvalidInputError, match="states"):
        m.step_batch(np.zeros((3, 3)), np.zeros((3, 2)))


# ------------------------------------------------------ invariants, every registered maze
from stack.maze import registry  # noqa: E402


@pytest.mark.parametrize("name", registry.registered_mazes())
def test_every_registered_maze_keeps_states_finite_legal_and_on_the_board(name):
    maze = registry.load_registered(name)
    geometry = MazeGeometry(maze)
    m = MazeModel(maze, MazePhysicsConfig(noise_scale=0.05), rng=np.random.default_rng(0))
    rng = np.random.default_rng(1)
    n = 20000
    states = np.column_stack(
        [rng.uniform(0, maze.width_m, n), rng.uniform(0, maze.height_m, n), rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)]
    )
    for _ in range(10):
        result = m.step_batch(states, rng.uniform(-0.007, 0.007, (n, 2)))
        assert np.isfinite(result.states).all()
        r = maze.ball.radius_m
        assert (result.states[:, 0] >= r - 1e-9).all() and (result.states[:, 0] <= maze.width_m - r + 1e-9).all()
        assert (result.states[:, 1] >= r - 1e-9).all() and (result.states[:, 1] <= maze.height_m - r + 1e-9).all()
        assert (geometry.wall_clearance(result.states[:, 0:2]) >= -1e-9).all()
        running = result.status == STATUS_RUNNING
        assert (geometry.hole_containing(result.states[running, 0:2]) < 0).all()
        holed = result.status == STATUS_HOLE
        rim_distance, _, _ = geometry.closest_hole(result.states[holed, 0:2])
        assert (rim_distance <= 1e-9).all()  # in a hole, or on its rim where it entered
        assert ((result.t_s > 0) | ~running).all() and (result.t_s <= m.dt_s).all()
        states = result.states[running]
        n = states.shape[0]


def test_rollout_batch_equals_repeated_steps():
    m = model(MAZE)
    rng = np.random.default_rng(8)
    n = 200
    states = np.column_stack(
        [rng.uniform(0, W, n), rng.uniform(0, H, n), rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n)]
    )
    actions = rng.uniform(-0.007, 0.007, (n, 2))
    trail, status, t_total, steps = m.rollout_batch(states, actions, 7)
    for i in range(n):
        s, total = states[i], 0.0
        for j in range(steps[i]):
            r = m.step(s, actions[i])
            np.testing.assert_array_equal(r.state, trail[j, i])
            s, total = r.state, total + r.t_s
            if r.status != STATUS_RUNNING:
                assert j == steps[i] - 1 and r.status == status[i]
        assert total == pytest.approx(t_total[i], abs=1e-15)
        if steps[i] < 7:
            assert status[i] != STATUS_RUNNING
