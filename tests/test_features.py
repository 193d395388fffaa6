"""Local state descriptions (thesis §2.3.1, §2.5; docs/features.md): hand-computed feature
vectors on tiny synthetic mazes (including the layout of the thesis' two worked examples), the
logistic squash, invariance under rotating / mirroring the maze, the action frames and the
nearest discrete action."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stack.errors import InvalidInputError
from stack.maze import parse_maze
from stack.maze.dp import DPGridConfig, dp_actions, dp_grid
from stack.maze.features import (
    DESCRIPTIONS,
    QUADRANTS,
    FeatureConfig,
    GoalQuadrantDescription,
    VelocityAlignedDescription,
    make_description,
    nearest_action,
    squash_distance,
)
from stack.maze.geometry import MazeGeometry

BALL_R = 0.0064
CFG = FeatureConfig()


def sigma(d: float) -> float:
    """The documented squash, written out independently of the implementation."""
    return 1.0 / (1.0 + math.exp(-(d - 0.005) / 0.010))


def make_maze(*, board=(0.2, 0.06), walls=(), holes=(), start=(0.05, 0.024), goal=((0.17, 0.03), 0.01), name="t"):
    return parse_maze(
        {
            "format": "stack-maze/1",
            "name": name,
            "board": {"width": board[0], "height": board[1]},
            "ball": {"radius": BALL_R, "mass": 0.0084},
            "walls": [{"from": list(a), "to": list(b), "thickness": t} for a, b, t in walls],
            "holes": [{"center": list(c), "radius": r} for c, r in holes],
            "start": list(start),
            "goal": {"center": list(goal[0]), "radius": goal[1]},
        }
    )


# ====================================================================== squash
def test_squash_is_increasing_bounded_and_documented():
    d = np.linspace(-0.02, 0.2, 1001)
    s = squash_distance(d)
    assert np.all(np.diff(s) > 0)
    assert np.all((s > 0) & (s <= 1))
    assert squash_distance(np.array([CFG.squash_offset_m]))[0] == pytest.approx(0.5)
    assert squash_distance(np.array([np.inf]))[0] == 1.0
    for x in (0.0, 0.003, 0.0123, 0.05):
        assert squash_distance(np.array([x]))[0] == pytest.approx(sigma(x), rel=1e-12)
    steeper = FeatureConfig(squash_scale_m=0.002)
    assert squash_distance(np.array([0.009]), steeper)[0] > squash_distance(np.array([0.009]))[0]


def test_config_rejects_bad_values():
    with pytest.raises(InvalidInputError) as err:
        FeatureConfig(squash_scale_m=0.0)
    assert err.value.field == "squash_scale_m"
    with pytest.raises(InvalidInputError):
        FeatureConfig(goal_hole_margin_m=-1.0)
    with pytest.raises(InvalidInputError):
        FeatureConfig(squash_offset_m=float("nan"))
    with pytest.raises(InvalidInputError) as err:
        make_description("speed", make_maze())
    assert err.value.field == "description"
    d = make_description("velocity", make_maze())
    with pytest.raises(InvalidInputError):
        d.features(np.zeros((3, 3)))
    with pytest.raises(InvalidInputError):
        d.features(np.array([[0.05, 0.02, np.nan, 0.0]]))


def test_registry():
    assert set(DESCRIPTIONS) == {"velocity", "quadrant"}
    maze = make_maze()
    assert isinstance(make_description("velocity", maze), VelocityAlignedDescription)
    assert isinstance(make_description("quadrant", maze), GoalQuadrantDescription)
    assert make_description("quadrant", maze).n_features == 10
    assert make_description("quadrant", maze, FeatureConfig(quadrant_perpendicular_velocity=False)).n_features == 9
    assert make_description("velocity", maze).feature_units[0] == "m/s"


# ====================================================================== velocity-aligned, by hand
def corridor():
    """A 200 x 60 mm board, marble at (50, 24) mm: the goal straight ahead along +x (a unique
    straight grid path), the closest wall the bottom edge (24 mm), one hole up-right."""
    return make_maze(holes=[((0.09, 0.045), 0.005)])


def test_velocity_features_at_rest_by_hand():
    d = make_description("velocity", corridor())
    f = d.features(np.array([[0.05, 0.024, 0.0, 0.0]]))[0]
    # At rest: forward = the goal direction = +x, right = -y.
    gap = 0.024 - BALL_R
    hx, hy = 0.04, 0.021
    n = math.hypot(hx, hy)
    s_h = sigma(n - 0.005)
    expected = [0.0, 1.0, 0.0, 0.0, sigma(gap), s_h * hx / n, s_h * (-hy) / n]
    np.testing.assert_allclose(f, expected, atol=1e-12)
    np.testing.assert_allclose(d.frames(np.array([[0.05, 0.024, 0.0, 0.0]]))[0], [[1, 0], [0, -1]], atol=1e-12)


def test_velocity_features_moving_by_hand():
    d = make_description("velocity", corridor())
    f = d.features(np.array([[0.05, 0.024, 0.0, 0.02]]))[0]
    # Moving up (+y): forward = +y, right = +x. The goal (+x) is to the right, the bottom edge
    # behind, the hole ahead-right.
    gap = 0.024 - BALL_R
    hx, hy = 0.04, 0.021
    n = math.hypot(hx, hy)
    s_h = sigma(n - 0.005)
    expected = [0.02, 0.0, 1.0, -sigma(gap), 0.0, s_h * hy / n, s_h * hx / n]
    np.testing.assert_allclose(f, expected, atol=1e-12)
    # Below the rest speed the frame is the goal frame again.
    slow = d.features(np.array([[0.05, 0.024, 0.0, 0.0009]]))[0]
    np.testing.assert_allclose(slow[1:3], [1.0, 0.0], atol=1e-12)


def test_goal_direction_special_cases():
    maze = make_maze(walls=[((0.1, 0.0), (0.1, 0.06), 0.004)])  # a wall across: goal unreachable
    d = make_description("velocity", maze)
    f = d.features(np.array([[0.05, 0.024, 0.0, 0.0], [0.15, 0.024, 0.0, 0.0]]))
    np.testing.assert_array_equal(f[0, 1:3], [0.0, 0.0])  # no path: zero goal vector
    np.testing.assert_allclose(d.frames(np.array([[0.05, 0.024, 0.0, 0.0]]))[0], [[1, 0], [0, -1]])  # +x
    assert abs(np.hypot(*f[1, 1:3]) - 1.0) < 1e-12  # the goal's side has a path
    q = make_description("quadrant", maze)
    np.testing.assert_allclose(q.frames(np.array([[0.05, 0.024, 0.0, 0.0]]))[0], [[1, 0], [0, -1]])
    # Inside the goal disc: towards the goal centre.
    direction, defined = d.goal_direction(np.array([[0.165, 0.026], [0.17, 0.03]]))
    np.testing.assert_allclose(direction[0], np.array([0.005, 0.004]) / math.hypot(0.005, 0.004), atol=1e-12)
    assert defined[0] and not defined[1]  # exactly at the centre: no direction


def test_goal_direction_descends_the_distance_field():
    maze = make_maze(board=(0.12, 0.08), walls=[((0.06, 0.0), (0.06, 0.05), 0.004)],
                     start=(0.02, 0.02), goal=((0.1, 0.02), 0.008))
    d = make_description("velocity", maze)
    geometry = MazeGeometry(maze)
    rng = np.random.default_rng(1)
    pts = rng.uniform([0.0, 0.0], [0.12, 0.08], (400, 2))
    pts = pts[geometry.wall_clearance(pts) > 0.003]
    direction, defined = d.goal_direction(pts)
    assert defined.all()
    field = d.goal_direction.distance_m
    res = d.goal_direction.resolution_m

    def dist_at(p):
        i, j = np.rint(p / res).astype(int).T
        return field[np.clip(i, 0, field.shape[0] - 1), np.clip(j, 0, field.shape[1] - 1)]

    start = dist_at(pts)
    ahead = dist_at(pts + 0.006 * direction)
    ok = np.isfinite(start) & np.isfinite(ahead) & (start > 0.01)
    assert ok.sum() > 100
    assert np.mean(ahead[ok] < start[ok]) > 0.97  # a step along the direction gets closer to the goal
    # Left of the wall the path goes up and over it.
    left = d.goal_direction(np.array([[0.03, 0.02]]))[0][0]
    assert left[1] > 0.5


# ====================================================================== the thesis' examples (§2.3.1)
THESIS_EXAMPLES = {
    "rolling towards a hole": (0.037, -0.25, -0.97, 0.72, -0.38, 0.66, 0.34),
    "hole behind, wall left, goal right": (0.064, 0.062, 0.998, -0.087, -0.47, -0.70, 0.58),
}


def thesis_shaped_maze(vector):
    """A maze and a state built so that the velocity-aligned description *should* read the given
    thesis vector: the goal straight up (a unique straight grid path), the velocity turned so that
    the goal has the example's local direction, a wall and a hole placed in the example's local
    directions at the distances whose squash is the example's vector length."""
    speed = vector[0]
    g = np.array(vector[1:3]) / np.hypot(*vector[1:3])
    forward = np.array([-g[1], g[0]])  # (0, 1) . forward = g[0], (0, 1) . right = g[1]
    right = np.array([forward[1], -forward[0]])
    wall_local, hole_local = np.array(vector[3:5]), np.array(vector[5:7])

    def board(local):
        u = local / np.hypot(*local)
        return u[0] * forward + u[1] * right

    def unsquash(length):  # inverse of the documented squash
        return 0.005 + 0.010 * math.log(length / (1.0 - length))

    p = np.array([0.1, 0.08])
    wall_dir, hole_dir = board(wall_local), board(hole_local)
    core = p + wall_dir * (unsquash(np.hypot(*wall_local)) + BALL_R + 0.0025)
    along = np.array([-wall_dir[1], wall_dir[0]])
    hole = p + hole_dir * (unsquash(np.hypot(*hole_local)) + 0.006)
    maze = make_maze(board=(0.2, 0.2), walls=[(core - 0.01 * along, core + 0.01 * along, 0.005)],
                     holes=[(hole, 0.006)], start=p, goal=((0.1, 0.17), 0.01))
    state = np.array([[p[0], p[1], *(speed * forward)]])
    expected = np.concatenate([[speed], g, wall_local, hole_local])
    return maze, state, expected


@pytest.mark.parametrize("example", sorted(THESIS_EXAMPLES))
def test_thesis_examples_layout(example):
    vector = THESIS_EXAMPLES[example]
    maze, state, expected = thesis_shaped_maze(vector)
    f = make_description("velocity", maze).features(state)[0]
    np.testing.assert_allclose(f, expected, atol=1e-9)
    np.testing.assert_allclose(f, vector, atol=0.005)  # the printed (rounded) vector


def test_thesis_example_signs_read_as_the_text_says():
    maze, state, _ = thesis_shaped_maze(THESIS_EXAMPLES["rolling towards a hole"])
    v = make_description("velocity", maze).features(state)[0]
    assert v[5] > 0.5 and 0 < v[6] < v[5]  # hole ahead, slightly right
    assert v[4] < 0  # wall to the left
    assert v[1] < 0 and v[2] < 0 and abs(v[2]) > abs(v[1])  # goal left, slightly aft


# ====================================================================== quadrants, by hand
def quadrant_maze(*, with_wall=True):
    walls = [((0.09, 0.068), (0.09, 0.09), 0.004)] if with_wall else []
    holes = [((0.12, 0.02), 0.005), ((0.095, 0.095), 0.004), ((0.02, 0.095), 0.004), ((0.07, 0.015), 0.004)]
    return make_maze(board=(0.2, 0.1), walls=walls, holes=holes, start=(0.06, 0.05), goal=((0.17, 0.05), 0.01))


def test_quadrant_distances_by_hand():
    q = make_description("quadrant", quadrant_maze())
    assert QUADRANTS == ("front", "left", "right", "rear")
    walls, holes = q.quadrant_distances(np.array([[0.06, 0.05]]))
    # Facing +x (the goal), left = +y, right = -y.
    expected_walls = [
        math.hypot(0.03, 0.018) - 0.002 - BALL_R,  # front: the wall's lower end
        math.hypot(0.03, 0.03) - 0.002 - BALL_R,  # left: the wall where the 45° ray crosses it
        0.05 - BALL_R,  # right: the bottom edge
        0.06 - BALL_R,  # rear: the left edge
    ]
    expected_holes = [
        math.hypot(0.06, 0.03) - 0.005,  # front: hole 0
        math.hypot(0.04, 0.045) - 0.004,  # left: hole 2 (hole 1 is nearer but behind the wall)
        math.hypot(0.01, 0.035) - 0.004,  # right: hole 3
        math.inf,  # rear: none
    ]
    np.testing.assert_allclose(walls[0], expected_walls, atol=1e-12)
    np.testing.assert_allclose(holes[0], expected_holes, atol=1e-12)
    # Without the wall, hole 1 is visible (and the left wall is the top edge).
    q2 = make_description("quadrant", quadrant_maze(with_wall=False))
    walls2, holes2 = q2.quadrant_distances(np.array([[0.06, 0.05]]))
    assert holes2[0, 1] == pytest.approx(math.hypot(0.035, 0.045) - 0.004, abs=1e-12)
    assert walls2[0, 1] == pytest.approx(0.05 - BALL_R, abs=1e-12)


def test_quadrant_features_by_hand():
    q = make_description("quadrant", quadrant_maze())
    f = q.features(np.array([[0.06, 0.05, 0.01, -0.02]]))[0]
    assert q.feature_names[:4] == ("velocity_forward_m_s", "velocity_right_m_s", "wall_front", "hole_front")
    walls, holes = q.quadrant_distances(np.array([[0.06, 0.05]]))
    np.testing.assert_allclose(f[:2], [0.01, 0.02], atol=1e-12)  # right = -y
    np.testing.assert_allclose(f[2::2], [sigma(x) for x in walls[0]], atol=1e-12)
    np.testing.assert_allclose(f[3::2], [sigma(x) for x in holes[0]], atol=1e-12)
    assert f[9] == 1.0  # no hole in the rear
    only_along = make_description("quadrant", quadrant_maze(), FeatureConfig(quadrant_perpendicular_velocity=False))
    np.testing.assert_allclose(only_along.features(np.array([[0.06, 0.05, 0.01, -0.02]]))[0], np.delete(f, 1))


# ====================================================================== invariances
def generic_maze_doc():
    return {
        "board": (0.12, 0.08),
        "walls": [((0.041, 0.0), (0.041, 0.047), 0.004), ((0.083, 0.08), (0.083, 0.031), 0.004),
                  ((0.0, 0.063), (0.017, 0.063), 0.004)],
        "holes": [((0.0617, 0.0163), 0.005), ((0.0233, 0.0471), 0.0045), ((0.1013, 0.0579), 0.004)],
        "start": (0.0131, 0.0127),
        "goal": ((0.1047, 0.0153), 0.008),
    }


def transform_doc(doc, point, board):
    return {
        "board": board,
        "walls": [(point(a), point(b), t) for a, b, t in doc["walls"]],
        "holes": [(point(c), r) for c, r in doc["holes"]],
        "start": point(doc["start"]),
        "goal": (point(doc["goal"][0]), doc["goal"][1]),
    }


def random_states(maze, n, seed):
    geometry = MazeGeometry(maze)
    rng = np.random.default_rng(seed)
    pts = rng.uniform([0, 0], [maze.width_m, maze.height_m], (4 * n, 2))
    frac = pts / 0.002 - np.floor(pts / 0.002)
    pts = pts[geometry.is_legal(pts) & (np.abs(frac - 0.5) > 0.02).all(axis=1)][:n]
    v = rng.uniform(-0.05, 0.05, (pts.shape[0], 2))
    v[: pts.shape[0] // 4] = 0.0  # some at rest
    return np.column_stack([pts, v])


@pytest.mark.parametrize("name", ["velocity", "quadrant"])
def test_rotating_the_maze_by_90_degrees_leaves_the_features_unchanged(name):
    doc = generic_maze_doc()
    W, H = doc["board"]

    def rot(p):  # +90° about the origin, then shifted onto the (H x W) board
        return (H - p[1], p[0])

    maze = make_maze(**doc)
    rdoc = transform_doc(doc, rot, (H, W))
    rmaze = make_maze(**rdoc)
    states = random_states(maze, 300, seed=2)
    rstates = np.column_stack([H - states[:, 1], states[:, 0], -states[:, 3], states[:, 2]])
    f = make_description(name, maze).features(states)
    rf = make_description(name, rmaze).features(rstates)
    np.testing.assert_allclose(rf, f, atol=1e-9)


def test_mirroring_the_maze_flips_the_right_components():
    doc = generic_maze_doc()
    W, H = doc["board"]
    maze = make_maze(**doc)
    mdoc = transform_doc(doc, lambda p: (W - p[0], p[1]), (W, H))
    mmaze = make_maze(**mdoc)
    states = random_states(maze, 300, seed=3)
    mstates = np.column_stack([W - states[:, 0], states[:, 1], -states[:, 2], states[:, 3]])
    f = make_description("velocity", maze).features(states)
    mf = make_description("velocity", mmaze).features(mstates)
    np.testing.assert_allclose(mf, f * [1, 1, -1, 1, -1, 1, -1], atol=1e-9)


def test_batched_features_equal_one_state_at_a_time():
    maze = make_maze(**generic_maze_doc())
    states = random_states(maze, 40, seed=4)
    states = np.concatenate([states, states[:10] * [1, 1, -1, 0.5]])  # repeated positions
    for name in DESCRIPTIONS:
        d = make_description(name, maze)
        batch = d.features(states)
        single = np.concatenate([d.features(s[None, :]) for s in states])
        np.testing.assert_allclose(batch, single, atol=1e-14)


def test_features_over_a_whole_dp_grid():
    maze = make_maze(**generic_maze_doc())
    nodes = dp_grid(maze, DPGridConfig(position_resolution_m=0.006, velocity_resolution_m_s=0.025)).nodes()
    for name in DESCRIPTIONS:
        f = make_description(name, maze).features(nodes)
        assert f.shape == (nodes.shape[0], DESCRIPTIONS[name](maze).n_features)
        assert np.isfinite(f).all()
        assert np.all(np.abs(f[:, 1:]) <= 1.0 + 1e-12)


# ====================================================================== actions
@pytest.mark.parametrize("name", ["velocity", "quadrant"])
def test_to_local_and_back_round_trip(name):
    maze = make_maze(**generic_maze_doc())
    d = make_description(name, maze)
    states = random_states(maze, 200, seed=5)
    rng = np.random.default_rng(6)
    forces = rng.uniform(-0.0015, 0.0015, (states.shape[0], 2))
    local = d.to_local(states, forces)
    np.testing.assert_allclose(d.to_global(states, local), forces, atol=1e-18)
    np.testing.assert_allclose(np.hypot(*local.T), np.hypot(*forces.T), rtol=1e-12)
    frames = d.frames(states)
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", frames, frames), np.broadcast_to(np.eye(2), frames.shape),
                               atol=1e-12)
    # Every discrete action survives global -> local -> nearest global action.
    for n_actions in (9, 25):
        actions = dp_actions(n_actions)
        for a in range(n_actions):
            local = d.to_local(states, np.broadcast_to(actions[a], states.shape[:1] + (2,)))
            np.testing.assert_array_equal(d.to_global_actions(states, local, actions), a)


def test_velocity_frame_relativises_forces_along_the_motion():
    d = make_description("velocity", corridor())
    state = np.array([[0.05, 0.024, -0.03, 0.0]])  # moving -x: forward = -x, right = +y
    np.testing.assert_allclose(d.to_local(state, np.array([[-0.001, 0.0005]])), [[0.001, 0.0005]], atol=1e-18)
    F = 0.001475
    actions = dp_actions(9)
    # Pushing "forward" while moving -x is the force (-F, 0): action 1 (levels i=0, j=1).
    assert d.to_global_actions(state, np.array([[F, 0.0]]), actions)[0] == 1
    assert d.to_global_actions(state, np.array([[0.0, F]]), actions)[0] == 5  # right of -x is +y


def test_nearest_action_by_hand():
    actions9 = dp_actions(9)
    F = 0.001475
    forces = np.array([[0.0014, 0.0001], [0.0, 0.0], [-0.0009, 0.0008], [0.0008, -0.0002], [0.003, -0.003]])
    # index = i * 3 + j with level i of x, j of y (0: -F, 1: 0, 2: +F)
    np.testing.assert_array_equal(nearest_action(forces, actions9), [7, 4, 2, 7, 6])
    actions25 = dp_actions(25)
    np.testing.assert_array_equal(nearest_action(np.array([[0.5 * F, -F], [0.3 * F, 0.2 * F]]), actions25),
                                  [3 * 5 + 0, 3 * 5 + 2])
    brute = np.array([min(range(25), key=lambda a: float(np.sum((actions25[a] - f) ** 2)))
                      for f in np.random.default_rng(7).uniform(-0.002, 0.002, (50, 2))])
    np.testing.assert_array_equal(
        nearest_action(np.random.default_rng(7).uniform(-0.002, 0.002, (50, 2)), actions25), brute)
