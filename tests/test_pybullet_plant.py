"""The PyBullet maze plant (thesis §1.2.1's physical maze, stand-in): PyBullet in DIRECT mode."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from stack.errors import InvalidInputError, PlantError
from stack.maze import Outcome, load_maze, parse_maze
from stack.maze.board_rims import hole_ring_boxes, rect_disc_distance
from stack.maze.pybullet_plant import PyBulletMazePlant, PyBulletPlantConfig

MAZES_DIR = Path(__file__).resolve().parents[1] / "terrains" / "mazes"

# Free lanes of the test maze (ball radius 6.4 mm): y < 0.14 is hole-free for x < 0.24; the wall
# at x = 0.25 (faces at 0.248 / 0.252) spans y 0.02-0.08; holes sit at y = 0.16.
MAZE = parse_maze(
    {
        "format": "stack-maze/1",
        "name": "pybullet_test",
        "board": {"width": 0.30, "height": 0.20},
        "walls": [{"from": [0.25, 0.02], "to": [0.25, 0.08], "thickness": 0.004}],
        "holes": [{"center": [0.10, 0.16], "radius": 0.0075}, {"center": [0.20, 0.16], "radius": 0.0075}],
        "start": [0.03, 0.05],
        "goal": {"center": [0.28, 0.18], "radius": 0.01},
    }
)
R = MAZE.ball.radius_m
M = MAZE.ball.mass_kg
G = 9.81
PERIOD = 1.0 / 30.0
WALL_FACE_X = 0.25 - 0.002  # the test wall's -x face [m]

#: one control period per physics step, no latency, no camera noise: sees every substep exactly
FINE = PyBulletPlantConfig(control_period_s=1 / 240, servo_latency_periods=0, position_noise_std_m=0.0)


@pytest.fixture()
def plant():
    with PyBulletMazePlant(MAZE) as plant_:
        yield plant_


@pytest.fixture()
def fine_plant():
    with PyBulletMazePlant(MAZE, FINE) as plant_:
        yield plant_


def coast(plant: PyBulletMazePlant, periods: int) -> list:
    """Apply zero force until the episode ends or ``periods`` pass; the observations."""
    observations = []
    for _ in range(periods):
        obs = plant.apply(np.zeros(2))
        observations.append(obs)
        if obs.status.terminal:
            break
    return observations


# ------------------------------------------------------------------ holes, goal, walls
@pytest.mark.parametrize("speed_m_s", [0.1, 0.4])
def test_ball_falls_through_a_hole(plant, speed_m_s):
    plant.reset(state=np.array([0.05, 0.16, speed_m_s, 0.0]))
    obs = coast(plant, 60)[-1]
    assert obs.status is Outcome.HOLE
    z = plant.true_position_m()[2]
    assert z < -R  # really below the board top, not just flagged
    assert math.hypot(obs.true_state[0] - 0.10, obs.true_state[1] - 0.16) < 0.0075
    with pytest.raises(PlantError, match="ended"):
        plant.apply(np.zeros(2))


def test_ball_passing_beside_a_hole_stays_on_the_board(plant):
    # centre 1.5 mm outside the rim: the bottom of the ball never leaves the solid board
    plant.reset(state=np.array([0.05, 0.16 - 0.0075 - 0.0015, 0.3, 0.0]))
    observations = coast(plant, 12)
    assert all(o.status is Outcome.RUNNING for o in observations)
    assert abs(plant.true_position_m()[2] - R) < 1e-5


def test_ball_reaches_the_goal_inside_a_period(plant):
    plant.reset(state=np.array([0.23, 0.18, 0.2, 0.0]))
    obs = coast(plant, 30)[-1]
    assert obs.status is Outcome.GOAL
    assert math.hypot(obs.true_state[0] - 0.28, obs.true_state[1] - 0.18) <= 0.01 + 1e-9
    # the event counts where it happens: at a physics substep, not at the end of the period
    assert obs.t_s / PERIOD != pytest.approx(round(obs.t_s / PERIOD))
    with pytest.raises(PlantError):
        plant.apply(np.zeros(2))


@pytest.mark.parametrize("speed_m_s", [0.2, 0.5, 0.8])
def test_wall_bounces_back_with_restitution(fine_plant, speed_m_s):
    fine_plant.reset(state=np.array([0.20, 0.05, speed_m_s, 0.0]))
    xs, vxs, bounces = [], [], 0
    for _ in range(120):
        obs = fine_plant.apply(np.zeros(2))
        xs.append(obs.true_state[0])
        vxs.append(obs.true_state[2])
        bounces += obs.bounces
    vxs_arr = np.array(vxs)
    hit = int(np.argmax(vxs_arr < 0.0))
    assert hit > 0, "the ball never came back"
    ratio = -vxs_arr[hit] / vxs_arr[hit - 1]  # normal speed just after / just before, 1/240 s apart
    assert ratio == pytest.approx(0.7, abs=0.05)
    assert max(xs) < WALL_FACE_X - R + 0.0045  # at most one physics step into the wall
    assert max(xs) < 0.25  # never through it
    assert bounces >= 1


def test_fast_ball_never_passes_a_wall_or_the_board_edge(fine_plant):
    for start, velocity, limit in (
        ((0.20, 0.05), (1.0, 0.0), lambda s: s[0] < 0.25),
        ((0.05, 0.05), (-1.0, 0.0), lambda s: s[0] > 0.0),
        ((0.10, 0.10), (0.0, -1.0), lambda s: s[1] > 0.0),
    ):
        fine_plant.reset(state=np.array([*start, *velocity]))
        states = [o.true_state for o in coast(fine_plant, 120)]
        assert all(limit(s) for s in states)


# ------------------------------------------------------------------ the board surface
def test_ball_keeps_its_line_on_a_hole_free_stretch(fine_plant):
    fine_plant.reset(state=np.array([0.02, 0.10, 0.3, 0.0]))
    states = np.array([o.true_state for o in coast(fine_plant, 240) if o.true_state[0] < 0.235])
    assert states[-1, 0] - 0.02 > 0.2
    assert np.max(np.abs(states[:, 1] - 0.10)) < 0.001


@pytest.mark.parametrize("angle_deg", [0.0, 30.0, 45.0])
def test_ball_passing_close_to_a_hole_keeps_its_line(fine_plant, angle_deg):
    # the path's closest approach: centre 0.5 mm outside the rim of the hole at (0.10, 0.16)
    direction = np.array([math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))])
    normal = np.array([direction[1], -direction[0]])
    start = np.array([0.10, 0.16]) + normal * (0.0075 + 0.0005) - direction * 0.05
    fine_plant.reset(state=np.array([*start, *(0.3 * direction)]))
    states = np.array([o.true_state for o in coast(fine_plant, 80)])  # 0.1 m
    assert fine_plant.status is Outcome.RUNNING
    assert (states[-1, 0:2] - start) @ direction > 0.09
    assert np.max(np.abs((states[:, 0:2] - start) @ normal)) < 1e-4


def test_ball_at_rest_beside_a_hole_stays_put(plant):
    for offset_m in (0.0001, 0.0005):
        for angle in np.linspace(0.0, 2 * math.pi, 8, endpoint=False):
            xy = np.array([0.10, 0.16]) + (0.0075 + offset_m) * np.array([math.cos(angle), math.sin(angle)])
            plant.reset(state=np.array([*xy, 0.0, 0.0]))
            obs = coast(plant, 15)[-1]
            assert obs.status is Outcome.RUNNING
            np.testing.assert_allclose(obs.true_state[0:2], xy, atol=1e-6)


def test_hole_rim_boxes_ring_the_hole_without_entering_it():
    boxes = hole_ring_boxes(MAZE, segments=48, rim_width_m=0.002)
    assert len(boxes) == 2 * 48
    for b in boxes:
        c = np.array(MAZE.holes[b.hole_index].center_m)
        # no corner of a rim box is inside the hole polygon (inscribed in the circle)
        assert np.all(np.linalg.norm(b.corners_m() - c, axis=1) >= 0.0075 * math.cos(math.pi / 48) - 1e-12)
    # every point of the ring between the hole circle and 1.9 mm outside it is covered
    rng = np.random.default_rng(0)
    for k, hole in enumerate(MAZE.holes):
        angle = rng.uniform(0.0, 2 * math.pi, 300)
        radius = rng.uniform(hole.radius_m, hole.radius_m + 0.0019, 300)
        points = np.array(hole.center_m) + radius[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        for q in points:
            assert min(rect_disc_distance(b, q) for b in boxes if b.hole_index == k) == 0.0
    # boxes that would cover part of a neighbouring hole are left out
    close = parse_maze(
        {
            "format": "stack-maze/1",
            "name": "close_holes",
            "board": {"width": 0.1, "height": 0.1},
            "walls": [],
            "holes": [{"center": [0.04, 0.05], "radius": 0.0075}, {"center": [0.056, 0.05], "radius": 0.0075}],
            "start": [0.01, 0.01],
            "goal": {"center": [0.09, 0.09], "radius": 0.005},
        }
    )
    kept = hole_ring_boxes(close, segments=48, rim_width_m=0.002)
    assert len(kept) < 2 * 48
    for b in kept:
        other = close.holes[1 - b.hole_index]
        assert rect_disc_distance(b, np.array(other.center_m)) >= other.radius_m


# ------------------------------------------------------------------ force -> tilt, dynamics
def test_constant_force_gives_the_rolling_sphere_acceleration(plant):
    tilt = math.radians(5.0)
    force = M * G * math.sin(tilt)
    plant.reset(state=np.array([0.02, 0.10, 0.0, 0.0]))
    times, velocities = [], []
    for k in range(12):
        obs = plant.apply(np.array([force, 0.0]))
        times.append(obs.t_s)
        velocities.append(obs.true_state[2])
    np.testing.assert_allclose(plant.tilt_rad, [tilt, 0.0])
    # latency 1 period + ramp 0.087 rad at 1 rad/s (2.6 periods): the tilt is constant from k = 4
    accel = np.polyfit(times[4:], velocities[4:], 1)[0]
    rolling = 5.0 / 7.0 * force / M
    assert accel / rolling == pytest.approx(1.0, abs=0.03)  # measured 0.982 (rolling resistance)
    assert accel / (force / M) == pytest.approx(5.0 / 7.0, abs=0.03)  # not the sliding block's F/m


def test_latency_a_command_does_not_act_in_its_own_period(plant):
    plant.reset(state=np.array([0.10, 0.10, 0.0, 0.0]))
    obs = plant.apply(np.array([0.01, -0.01]))
    np.testing.assert_array_equal(plant.tilt_rad, [0.0, 0.0])
    np.testing.assert_allclose(obs.true_state, [0.10, 0.10, 0.0, 0.0], atol=1e-9)
    obs = plant.apply(np.zeros(2))  # the first command acts now
    assert plant.tilt_rad[0] > 0.0 and plant.tilt_rad[1] < 0.0
    assert obs.true_state[2] > 1e-4 and obs.true_state[3] < -1e-4


def test_tilt_rate_limit_and_range(plant):
    plant.reset(state=np.array([0.02, 0.02, 0.0, 0.0]))  # pushed into the lower-left corner
    np.testing.assert_allclose(plant.force_to_tilt_rad(np.array([1.0, -1.0])), np.radians([10.0, -10.0]))
    tilts = [plant.tilt_rad]
    for _ in range(12):
        plant.apply(np.array([-1.0, -1.0]))
        tilts.append(plant.tilt_rad)
    steps = np.abs(np.diff(np.array(tilts), axis=0))
    assert np.all(steps <= 1.0 * PERIOD + 1e-12)
    assert steps.max() == pytest.approx(1.0 * PERIOD)
    np.testing.assert_allclose(tilts[-1], np.radians([-10.0, -10.0]))
    # back the other way: still rate limited
    plant.apply(np.array([1.0, 1.0]))
    before = plant.tilt_rad
    plant.apply(np.array([1.0, 1.0]))
    assert np.all(np.abs(plant.tilt_rad - before) <= PERIOD + 1e-12)


def test_gravity_direction_from_tilt(plant):
    g = plant.gravity_in_board(np.radians([10.0, -5.0]))
    assert np.linalg.norm(g) == pytest.approx(G)
    np.testing.assert_allclose(g[0:2], G * np.sin(np.radians([10.0, -5.0])))
    np.testing.assert_allclose(plant.tilt_to_force_n(plant.force_to_tilt_rad(np.array([0.004, -0.002]))), [0.004, -0.002])


# ------------------------------------------------------------------ camera
def test_observation_noise_and_finite_difference_velocity(plant):
    plant.reset(state=np.array([0.10, 0.10, 0.0, 0.0]), seed=5)
    observations = [plant.apply(np.zeros(2)) for _ in range(600)]
    states = np.array([o.state for o in observations])
    truth = np.array([o.true_state for o in observations])
    error = states[:, 0:2] - truth[:, 0:2]
    assert np.std(error[:, 0]) == pytest.approx(0.0005, rel=0.12)
    assert np.std(error[:, 1]) == pytest.approx(0.0005, rel=0.12)
    assert abs(np.mean(error)) < 0.0001
    # velocity = difference of the last two observed positions / period, no filtering
    np.testing.assert_allclose(states[1:, 2:4], np.diff(states[:, 0:2], axis=0) / PERIOD, rtol=1e-9, atol=1e-12)
    assert np.std(states[:, 2]) == pytest.approx(math.sqrt(2) * 0.0005 / PERIOD, rel=0.15)


def test_reset_velocity_rolls_without_slip_and_is_observed(fine_plant):
    obs = fine_plant.reset(state=np.array([0.05, 0.10, 0.2, -0.1]))
    np.testing.assert_allclose(obs.state, [0.05, 0.10, 0.2, -0.1], atol=1e-9)  # no noise in FINE
    obs = fine_plant.apply(np.zeros(2))
    np.testing.assert_allclose(obs.true_state[2:4], [0.2, -0.1], rtol=1e-3)  # rolling: no slip loss


# ------------------------------------------------------------------ reproducibility
def _run(plant: PyBulletMazePlant, seed: int) -> np.ndarray:
    plant.reset(state=np.array([0.05, 0.08, 0.0, 0.0]), seed=seed)
    out = []
    for k in range(60):
        obs = plant.apply(np.array([0.004 * math.sin(k / 7), 0.003 * math.cos(k / 5)]))
        out.append(obs.state)
        if obs.status.terminal:
            break
    return np.array(out)


def test_same_seed_same_observations_different_seed_different():
    with PyBulletMazePlant(MAZE) as a, PyBulletMazePlant(MAZE) as b:
        assert a.client_id != b.client_id
        first = _run(a, 3)
        np.testing.assert_array_equal(first, _run(b, 3))  # two plants in one process
        np.testing.assert_array_equal(first, _run(a, 3))  # and a reused one
        other = _run(b, 4)
        assert first.shape != other.shape or not np.array_equal(first, other)
    with PyBulletMazePlant(MAZE, PyBulletPlantConfig(seed=11)) as c, PyBulletMazePlant(
        MAZE, PyBulletPlantConfig(seed=11)
    ) as d:
        np.testing.assert_array_equal(c.observe().state, d.observe().state)
        np.testing.assert_array_equal(c.apply(np.array([0.002, 0.0])).state, d.apply(np.array([0.002, 0.0])).state)


def test_force_noise_is_speed_scaled(plant):
    with PyBulletMazePlant(MAZE, PyBulletPlantConfig(force_noise_scale=0.05)) as noisy:
        for p_ in (plant, noisy):
            p_.reset(state=np.array([0.10, 0.10, 0.0, 0.0]), seed=1)
        for _ in range(3):  # at rest the speed is 0: no force noise
            np.testing.assert_array_equal(plant.apply(np.zeros(2)).state, noisy.apply(np.zeros(2)).state)
        assert not np.array_equal(_run(plant, 1), _run(noisy, 1))


# ------------------------------------------------------------------ errors and lifecycle
@pytest.mark.parametrize(
    "state",
    [
        [0.10, 0.10, np.nan, 0.0],
        [0.10, 0.10, 0.0],
        [[0.10, 0.10], [0.0, 0.0]],
        ["a", "b", "c", "d"],
        [0.25, 0.05, 0.0, 0.0],  # inside the wall
        [0.244, 0.05, 0.0, 0.0],  # overlapping the wall
        [0.10, 0.16, 0.0, 0.0],  # inside a hole
        [0.003, 0.10, 0.0, 0.0],  # overlapping the board edge
        [0.40, 0.10, 0.0, 0.0],  # off the board
        [np.inf, 0.1, 0.0, 0.0],
    ],
)
def test_bad_reset_state_is_refused(plant, state):
    with pytest.raises(InvalidInputError) as info:
        plant.reset(state=state)
    assert info.value.field == "state"


@pytest.mark.parametrize("action", [[np.nan, 0.0], [0.0], [0.0, 0.0, 0.0], "x"])
def test_bad_action_is_refused(plant, action):
    with pytest.raises(InvalidInputError) as info:
        plant.apply(action)
    assert info.value.field == "action_n"


def test_bad_config_is_refused():
    with pytest.raises(InvalidInputError, match="control_period_s"):
        PyBulletPlantConfig(control_period_s=0.035)  # not a multiple of 1/240 s
    with pytest.raises(InvalidInputError, match="tilt_limit_rad"):
        PyBulletPlantConfig(tilt_limit_rad=2.0)
    with pytest.raises(TypeError):
        PyBulletPlantConfig(0)  # keyword-only


def test_lifecycle(plant):
    obs = plant.observe()  # the constructor placed the ball at the start
    np.testing.assert_allclose(obs.true_state, MAZE.start_state, atol=1e-9)
    assert plant.status is Outcome.RUNNING and obs.t_s == 0.0
    plant.apply(np.zeros(2))
    assert plant.observe().t_s == pytest.approx(PERIOD)
    assert plant.reset().t_s == 0.0
    plant.close()
    plant.close()  # idempotent
    with pytest.raises(PlantError, match="closed"):
        plant.apply(np.zeros(2))
    with pytest.raises(PlantError, match="closed"):
        plant.reset()


def test_hole_smaller_than_the_ball_still_traps_it():
    maze = parse_maze(
        {
            "format": "stack-maze/1",
            "name": "small_hole",
            "board": {"width": 0.20, "height": 0.10},
            "walls": [],
            "holes": [{"center": [0.10, 0.05], "radius": 0.005}],
            "start": [0.03, 0.05],
            "goal": {"center": [0.18, 0.08], "radius": 0.01},
        }
    )
    with PyBulletMazePlant(maze) as plant:
        plant.reset(state=np.array([0.08, 0.05, 0.05, 0.0]))
        assert coast(plant, 60)[-1].status is Outcome.HOLE


# ------------------------------------------------------------------ registered layouts
@pytest.mark.parametrize("path", sorted(MAZES_DIR.glob("*.json")), ids=lambda p_: p_.stem)
def test_registered_layouts_build_and_step(path):
    maze = load_maze(path)
    with PyBulletMazePlant(maze) as plant:
        obs = plant.reset(seed=0)
        assert obs.status is Outcome.RUNNING
        for _ in range(10):
            obs = plant.apply(np.array([0.002, 0.002]))
            assert np.all(np.isfinite(obs.state)) and np.all(np.isfinite(obs.true_state))
            if obs.status.terminal:
                break
        assert plant.true_position_m()[2] > 0.0 or obs.status is Outcome.HOLE
