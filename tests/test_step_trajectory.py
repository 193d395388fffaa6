"""Step execution (thesis appendix A; stack.walk.body_targets, foot_path, step_trajectory): the body
targets B1' and B2' against their definitions, the orientation rule on hand-computed stances, the
1-D convex hull against brute force, the flight foot's clearance over synthetic rocks and steps,
the timing rule, the A.1 joint angles through forward kinematics, continuity, and the flight
slow-down."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stack.dog.kinematics import foot_positions_in_world, standing_body_height_m
from stack.dog.model import PARAMETERS, BodyPose, rotation_from_rpy
from stack.errors import InvalidInputError
from stack.terrain import heightmap_from_arrays
from stack.walk import body_targets as BT
from stack.walk.foot_path import flight_foot_path, upper_convex_hull_1d
from stack.walk.stance import FL, FR, HL, HR, GAIT_ORDER, incircle_radius, next_leg, stance_after, support_legs, support_roles, triangle_margin
from stack.walk.step_trajectory import StepTimingConfig, StepTrajectory, flight_slowdown_rate, plan_step

R_FOOT = PARAMETERS.foot_radius_m
NOMINAL_XY = np.array([[0.0667, 0.0735], [0.0667, -0.0735], [-0.0667, 0.0735], [-0.0667, -0.0735]])


def flat_map(height: float = 0.0):
    return heightmap_from_arrays(np.full((121, 161), height), 0.005, (-0.4, -0.3))


def square_stance(height: float = 0.0, dx: float = 0.0) -> np.ndarray:
    s = np.zeros((4, 3))
    s[:, :2] = NOMINAL_XY + [dx, 0.0]
    s[:, 2] = height + R_FOOT
    return s


def standing_pose(x: float = 0.0, y: float = 0.0, ground: float = 0.0) -> BodyPose:
    return BodyPose.from_rpy([x, y, ground + BT.NOMINAL_BODY_HEIGHT_M])


def random_stances(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    out = []
    while len(out) < n:
        s = square_stance()
        s[:, :2] += rng.uniform(-0.03, 0.03, size=(4, 2))
        s[:, 0] += rng.uniform(-0.05, 0.05, size=4) * np.array([1, 1, 0, 0])  # front feet ahead/behind
        s[:, 2] += rng.uniform(-0.01, 0.01, size=4)
        if min(incircle_radius(s[list(support_legs(i))]) for i in range(4)) > 0.035:
            out.append(s)
    return out


@pytest.fixture(scope="module")
def rock_map():
    """A 1 m x 0.6 m map at 5 mm: a 4 cm box step, a 3 cm gaussian rock and random 1 cm bumps."""
    rng = np.random.default_rng(7)
    x = -0.4 + 0.005 * np.arange(201)
    y = -0.3 + 0.005 * np.arange(121)
    X, Y = np.meshgrid(x, y)
    h = 0.01 * rng.random(X.shape)
    h += 0.03 * np.exp(-((X - 0.08) ** 2 + (Y - 0.07) ** 2) / (2 * 0.015 ** 2))
    h[(X > 0.0) & (X < 0.04) & (Y < 0.0)] += 0.04
    return heightmap_from_arrays(h, 0.005, (-0.4, -0.3))


# ============================================================================ body targets
def test_nominal_height_is_the_standing_height():
    assert BT.NOMINAL_BODY_HEIGHT_M == pytest.approx(standing_body_height_m(), abs=1e-4)


def test_b1_is_the_weighted_average_of_the_support_roles():
    s = square_stance()
    cfg = BT.BodyTargetConfig(single_weight=2.0, action_weight=1.0, nonaction_weight=1.0)
    for leg in range(4):
        single, action, nonaction = support_roles(leg)
        expected = 0.5 * s[single] + 0.25 * s[action] + 0.25 * s[nonaction]
        np.testing.assert_allclose(BT.b1_point(s, leg, cfg), expected, atol=1e-15)
    equal = BT.BodyTargetConfig(single_weight=1.0, action_weight=1.0, nonaction_weight=1.0)
    np.testing.assert_allclose(BT.b1_point(s, FL, equal), s[[FR, HL, HR]].mean(axis=0), atol=1e-15)


def test_default_weights_reduce_sway_towards_the_staying_diagonal():
    # B1 is nearer the single-action diagonal than the centroid is, and still inside by the margin
    s = square_stance()
    cfg = BT.BodyTargetConfig()
    for leg in range(4):
        single, action, nonaction = support_roles(leg)
        tri = s[[single, action, nonaction]]

        def dist_to_diagonal(p):
            a, b = s[single, :2], s[action, :2]
            e = b - a
            return abs(e[0] * (p[1] - a[1]) - e[1] * (p[0] - a[0])) / np.linalg.norm(e)

        b1 = BT.b1_point(s, leg, cfg)
        assert dist_to_diagonal(b1[:2]) < dist_to_diagonal(tri.mean(axis=0)[:2])
        assert triangle_margin(b1, tri) > cfg.entry_margin_m


def test_margin_interval_against_brute_force():
    rng = np.random.default_rng(1)
    s_grid = np.linspace(0.0, 1.0, 20001)
    for stance in random_stances(rng, 20):
        leg = int(rng.integers(4))
        tri = stance[list(support_legs(leg))]
        p0 = np.append(rng.uniform(-0.08, 0.08, 2), 0.15)
        p1 = np.append(rng.uniform(-0.08, 0.08, 2), 0.15)
        margin = float(rng.uniform(0.0, 0.03))
        pts = p0 + s_grid[:, None] * (p1 - p0)
        inside = triangle_margin(pts, tri[None]) >= margin
        iv = BT.margin_interval(p0, p1, tri, margin)
        if not inside.any():
            assert iv is None or iv[1] - iv[0] < 1e-4
            continue
        assert iv is not None
        assert iv[0] == pytest.approx(s_grid[inside][0], abs=1e-4)
        assert iv[1] == pytest.approx(s_grid[inside][-1], abs=1e-4)


def test_entry_and_exit_points_on_random_stances():
    rng = np.random.default_rng(2)
    cfg = BT.BodyTargetConfig()
    hm = flat_map()
    checked = 0
    for stance in random_stances(rng, 40):
        leg = int(rng.integers(4))
        target = stance[leg] + [rng.uniform(0.02, 0.08), rng.uniform(-0.02, 0.02), 0.0]
        b0 = BodyPose.from_rpy(np.append(stance[:, :2].mean(axis=0) + rng.uniform(-0.04, 0.04, 2), 0.146),
                               yaw=float(rng.uniform(-0.1, 0.1)))
        t = BT.step_body_targets(hm, stance, leg, target, body_start=b0, config=cfg)
        tri = t.support_triangle
        p0, p1 = t.b0.position_in_world, t.b1.position_in_world
        p1p, p2, p2p = t.b1_prime.position_in_world, t.b2.position_in_world, t.b2_prime.position_in_world
        # B1' on B0 -> B1, at the reported fraction
        np.testing.assert_allclose(p1p, p0 + t.entry_fraction * (p1 - p0), atol=1e-12)
        assert 0.0 <= t.entry_fraction <= 1.0
        if not t.entry_reached:
            np.testing.assert_allclose(p1p, p1, atol=1e-15)
            continue
        checked += 1
        assert triangle_margin(p1p, tri) >= cfg.entry_margin_m - 1e-9
        if t.entry_fraction > 0.0:  # the *first* such point: a little earlier is not inside by the margin
            earlier = p0 + (t.entry_fraction - 1e-3) * (p1 - p0)
            assert triangle_margin(earlier, tri) < cfg.entry_margin_m
        else:
            assert triangle_margin(p0, tri) >= cfg.entry_margin_m - 1e-9
        # B2' on B1' -> B2, the *last* point inside by the margin
        np.testing.assert_allclose(p2p, p1p + t.exit_fraction * (p2 - p1p), atol=1e-12)
        assert triangle_margin(p2p, tri) >= cfg.exit_margin_m - 1e-9
        if t.exit_fraction < 1.0:
            further = p1p + (t.exit_fraction + 1e-3) * (p2 - p1p)
            assert triangle_margin(further, tri) < cfg.exit_margin_m
        assert t.b1_prime_margin_m == pytest.approx(float(triangle_margin(p1p, tri)))
    assert checked >= 30


def test_entry_point_special_cases():
    tri = np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0], [0.0, 0.2, 0.0]])
    inside = np.array([0.05, 0.05, 0.1])
    far = np.array([0.5, 0.5, 0.1])
    p, f, ok = BT.entry_point(inside, far, tri, 0.02)
    assert ok and f == 0.0 and np.array_equal(p, inside)  # B0 already inside: B0
    p, f, ok = BT.entry_point(far, far + [0.1, 0, 0], tri, 0.02)
    assert not ok and f == 1.0 and np.array_equal(p, far + [0.1, 0, 0])  # never inside: B1
    # exit from a point not inside by the margin: stays there if the segment never gets inside
    p, f = BT.exit_point(far, far + [0.1, 0, 0], tri, 0.02)
    assert f == 0.0 and np.array_equal(p, far)
    p, f = BT.exit_point(inside, inside + [0.01, 0.0, 0.0], tri, 0.02)
    assert f == 1.0  # the whole segment is inside: B2


def test_b2_is_b1_of_the_likely_next_step():
    rng = np.random.default_rng(3)
    hm = flat_map()
    cfg = BT.BodyTargetConfig()
    for stance in random_stances(rng, 5):
        for leg in range(4):
            target = stance[leg] + [0.05, 0.0, 0.0]
            nxt = next_leg(leg)
            next_target = stance[nxt] + [0.05, 0.01, 0.0]
            t = BT.step_body_targets(hm, stance, leg, target, body_start=standing_pose(), next_target=next_target)
            after = stance_after(stance, leg, target)
            np.testing.assert_allclose(t.b2.position_in_world[:2], BT.b1_point(after, nxt, cfg)[:2], atol=1e-12)
            R = BT.body_rotation_from_feet(stance_after(after, nxt, next_target), nxt)
            np.testing.assert_allclose(t.b2.rotation, R, atol=1e-9)
            # without next_target the next leg stays where it stands
            t2 = BT.step_body_targets(hm, stance, leg, target, body_start=standing_pose())
            np.testing.assert_allclose(t2.b2.rotation, BT.body_rotation_from_feet(after, nxt), atol=1e-9)
            np.testing.assert_allclose(t.b1.rotation, BT.body_rotation_from_feet(after, leg), atol=1e-9)


def test_b1_prime_and_b2_prime_orientations_are_slerps():
    hm = flat_map()
    s = square_stance()
    b0 = BodyPose.from_rpy([0.03, 0.03, 0.15], roll=0.05, pitch=-0.04, yaw=0.3)
    t = BT.step_body_targets(hm, s, FL, s[FL] + [0.06, 0.0, 0.0], body_start=b0)
    total = BT.rotation_angle_rad(t.b0.quaternion_xyzw, t.b1.quaternion_xyzw)
    part = BT.rotation_angle_rad(t.b0.quaternion_xyzw, t.b1_prime.quaternion_xyzw)
    rest = BT.rotation_angle_rad(t.b1_prime.quaternion_xyzw, t.b1.quaternion_xyzw)
    assert part == pytest.approx(t.entry_fraction * total, abs=1e-9)
    assert part + rest == pytest.approx(total, abs=1e-9)  # on the great arc
    total2 = BT.rotation_angle_rad(t.b1_prime.quaternion_xyzw, t.b2.quaternion_xyzw)
    part2 = BT.rotation_angle_rad(t.b1_prime.quaternion_xyzw, t.b2_prime.quaternion_xyzw)
    assert part2 == pytest.approx(t.exit_fraction * total2, abs=1e-9)


# ============================================================================ orientation rule
@pytest.mark.parametrize("yaw", [0.0, 0.4, -1.2, 3.0])
@pytest.mark.parametrize("leg", range(4))
def test_level_square_stance_gives_pure_yaw(yaw, leg):
    Rz = rotation_from_rpy(0.0, 0.0, yaw)
    s = (square_stance() + [0.3, -0.2, 0.05]) @ Rz.T
    np.testing.assert_allclose(BT.body_rotation_from_feet(s, leg), Rz, atol=1e-12)


@pytest.mark.parametrize("leg", range(4))
@pytest.mark.parametrize("roll", [0.1, -0.25, 0.4])
def test_plane_tilted_about_x_gives_halved_roll(leg, roll):
    s = square_stance()
    s[:, 2] += s[:, 1] * math.tan(roll)  # feet on a plane rolled about the x axis
    R = BT.body_rotation_from_feet(s, leg)
    expected_roll = math.atan(math.tan(roll) / 2.0)  # z-component of the y-vector halved
    np.testing.assert_allclose(R, rotation_from_rpy(expected_roll, 0.0, 0.0), atol=1e-12)


def test_plane_pitched_about_y_gives_full_pitch():
    s = square_stance()
    pitch = 0.2
    s[:, 2] -= s[:, 0] * math.tan(pitch)  # front feet lower: positive pitch (nose down)
    np.testing.assert_allclose(BT.body_rotation_from_feet(s, FL), rotation_from_rpy(0.0, pitch, 0.0), atol=1e-12)


def test_rotation_from_irregular_feet_follows_the_rule():
    rng = np.random.default_rng(4)
    for s in random_stances(rng, 30):
        leg = int(rng.integers(4))
        R = BT.body_rotation_from_feet(s, leg)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0) and R[2, 2] > 0
        hind, front = s[[HL, HR]].mean(axis=0), s[[FL, FR]].mean(axis=0)
        np.testing.assert_allclose(R[:, 0], (front - hind) / np.linalg.norm(front - hind), atol=1e-12)
        single = s[support_roles(leg)[0]]
        x = R[:, 0]
        y = hind + ((single - hind) @ x) * x - single
        y[2] *= 0.5
        y -= (y @ x) * x
        y /= np.linalg.norm(y)
        if np.cross(x, y)[2] < 0:
            y = -y
        np.testing.assert_allclose(R[:, 1], y, atol=1e-12)


def test_degenerate_feet_raise():
    s = square_stance()
    s[[FL, FR]] = s[[HL, HR]]
    with pytest.raises(InvalidInputError):
        BT.body_rotation_from_feet(s, FL)


def test_body_height_from_the_terrain():
    cfg = BT.BodyTargetConfig()
    hm = flat_map(0.03)
    assert BT.body_height_m(hm, [0.0, 0.0], np.eye(3), cfg) == pytest.approx(0.03 + cfg.nominal_body_height_m)
    # a ramp in x: the mean of the samples is the height under the centre (samples symmetric)
    x = -0.4 + 0.005 * np.arange(161)
    ramp = heightmap_from_arrays(np.tile(0.1 * x, (121, 1)), 0.005, (-0.4, -0.3))
    assert BT.body_height_m(ramp, [0.1, 0.0], rotation_from_rpy(0, 0, 0.7), cfg) == pytest.approx(0.01 + cfg.nominal_body_height_m)
    t = BT.step_body_targets(hm, square_stance(0.03), FL, square_stance(0.03)[FL] + [0.05, 0, 0],
                             body_start=standing_pose(ground=0.03))
    assert t.b1.position_in_world[2] == pytest.approx(0.03 + cfg.nominal_body_height_m)
    with pytest.raises(InvalidInputError):
        BT.body_height_m(hm, [5.0, 5.0], np.eye(3), cfg)


def test_feet_height_reference_uses_the_mean_ground_under_the_feet():
    hm = flat_map(0.03)
    cfg = BT.BodyTargetConfig(height_reference="feet")
    s = square_stance(0.03)
    s[FR, 2] += 0.02  # FR on a (virtual) 2 cm rock: the mean foot height rises by 5 mm
    t = BT.step_body_targets(hm, s, FL, s[FL] + [0.05, 0, 0], body_start=standing_pose(ground=0.03), config=cfg)
    expected = float(s[:, 2].mean()) - PARAMETERS.foot_radius_m + cfg.nominal_body_height_m
    assert t.b1.position_in_world[2] == pytest.approx(expected, abs=1e-12)
    terrain = BT.step_body_targets(hm, s, FL, s[FL] + [0.05, 0, 0], body_start=standing_pose(ground=0.03))
    assert terrain.b1.position_in_world[2] == pytest.approx(0.03 + cfg.nominal_body_height_m)
    with pytest.raises(InvalidInputError, match="height_reference"):
        BT.BodyTargetConfig(height_reference="body")


def test_box_clearance_counts_the_body_pitch_and_roll():
    """On flat ground the lowest underside point of a body pitched by ``theta`` and rolled by
    ``phi`` lies ``(L/2)|sin theta| + cos theta ((W/2)|sin phi| + (H/2) cos phi)`` below the origin
    (closed form): the clearance rule raises the body by exactly that plus the clearance; the
    footstep planner's clearance check uses the same box (``box_underside_in_world``)."""
    hm = heightmap_from_arrays(np.zeros((121, 161)), 0.005, (-0.4, -0.3))
    length, width, height = PARAMETERS.body_size_m
    cfg = BT.BodyTargetConfig(nominal_body_height_m=0.01, min_body_clearance_m=0.01)
    for pitch, roll in ((0.0, 0.0), (0.2, 0.0), (-0.15, 0.0), (0.1, 0.08)):
        R = rotation_from_rpy(roll, pitch, 0.3)
        z = BT.body_heights_m(hm, [[0.0, 0.0]], R[None], cfg)[0]
        drop = 0.5 * length * abs(math.sin(pitch)) + math.cos(pitch) * (0.5 * width * abs(math.sin(roll)) + 0.5 * height * math.cos(roll))
        assert z == pytest.approx(drop + 0.01, abs=1e-9), (pitch, roll)
        xy, dz = BT.box_underside_in_world([[0.0, 0.0]], R[None])
        assert xy.shape == (1, 45, 2) and dz.min() == pytest.approx(-drop, abs=1e-12)
    # a 0.2 rad nose-down pitch needs ~3.4 cm more height than a level body
    level = BT.body_heights_m(hm, [[0.0, 0.0]], np.eye(3)[None], cfg)[0]
    pitched = BT.body_heights_m(hm, [[0.0, 0.0]], rotation_from_rpy(0.0, 0.2, 0.0)[None], cfg)[0]
    assert pitched - level > 0.03


def test_vectorised_body_heights_equal_the_single_pose_rule():
    """``body_heights_m`` (the planner's batch) is ``body_height_m`` pose by pose, the box
    clearance raise included: a 12 cm block under part of the body lifts it; off the map: NaN, or
    the fallback ground."""
    xs = -0.4 + 0.005 * np.arange(161)
    X, Y = np.meshgrid(xs, -0.3 + 0.005 * np.arange(121))
    H = 0.02 * np.sin(7 * X) * np.cos(5 * Y) + np.where((np.abs(X - 0.1) < 0.03) & (np.abs(Y) < 0.03), 0.12, 0.0)
    hm = heightmap_from_arrays(H, 0.005, (-0.4, -0.3))
    cfg = BT.BodyTargetConfig()
    rng = np.random.default_rng(4)
    xy = np.c_[rng.uniform(-0.2, 0.2, 40), rng.uniform(-0.1, 0.1, 40)]
    R = np.stack([rotation_from_rpy(*rng.uniform(-0.2, 0.2, 2), rng.uniform(-3, 3)) for _ in range(40)])
    batch = BT.body_heights_m(hm, xy, R, cfg)
    single = np.array([BT.body_height_m(hm, p, r, cfg) for p, r in zip(xy, R)])
    assert np.allclose(batch, single, atol=1e-12)
    raised = batch > BT.body_heights_m(hm, xy, R, BT.BodyTargetConfig(min_body_clearance_m=None)) + 1e-9
    assert raised.any() and not raised.all()
    off = BT.body_heights_m(hm, [[5.0, 5.0]], np.eye(3)[None], cfg)
    assert np.isnan(off[0])
    assert BT.body_heights_m(hm, [[5.0, 5.0]], np.eye(3)[None], cfg, fallback_ground_m=0.01)[0] == pytest.approx(
        0.01 + cfg.nominal_body_height_m)


def test_config_validation():
    with pytest.raises(InvalidInputError):
        BT.BodyTargetConfig(nonaction_weight=0.0)
    with pytest.raises(InvalidInputError):
        BT.BodyTargetConfig(entry_margin_m=-0.01)
    with pytest.raises(InvalidInputError):
        BT.BodyTargetConfig(height_samples_in_body_m=((0.0, 0.0, 1.0),))
    with pytest.raises(InvalidInputError):
        StepTimingConfig(max_foot_speed_m_s=0.0)
    with pytest.raises(InvalidInputError):
        StepTimingConfig(min_zmp_margin_m=math.nan)


# ============================================================================ flight foot
def test_upper_hull_against_brute_force():
    rng = np.random.default_rng(5)
    for n in (1, 2, 3, 5, 20, 80):
        for _ in range(20):
            s = np.sort(rng.choice(1000, size=n, replace=False)).astype(float) * 0.001
            z = rng.normal(size=n) * 0.02
            if n > 3 and rng.random() < 0.3:
                z[1:-1:2] = z[0]  # ties and collinear points
            idx = upper_convex_hull_1d(s, z)
            brute = [i for i in range(n)
                     if not any(s[a] < s[i] < s[b] and z[i] <= z[a] + (z[b] - z[a]) * (s[i] - s[a]) / (s[b] - s[a]) + 1e-15
                                for a in range(n) for b in range(n))]
            assert idx.tolist() == brute
            # every point is on or below the hull
            assert np.all(z <= np.interp(s, s[idx], z[idx]) + 1e-12)


def test_upper_hull_rejects_bad_input():
    with pytest.raises(InvalidInputError):
        upper_convex_hull_1d([0.0, 0.0, 1.0], [0.0, 1.0, 2.0])


def test_foot_path_passes_through_the_trapezoid_on_flat_ground():
    hm = flat_map()
    start, end = np.array([0.05, 0.07, R_FOOT]), np.array([0.15, 0.09, R_FOOT])
    lift = 0.03
    for shape_preserving in (True, False):
        p = flight_foot_path(hm, start, end, lift_height_m=lift, shape_preserving=shape_preserving)
        expected = np.array([start, start + [0, 0, lift], end + [0, 0, lift], end])
        np.testing.assert_allclose(p.waypoints, expected, atol=1e-12)
        np.testing.assert_allclose(p.position(p.knots_u), p.waypoints, atol=1e-12)
        np.testing.assert_allclose(p.velocity(np.array([0.0, 1.0])), 0.0, atol=1e-12)  # smooth lift-off, touch-down
        np.testing.assert_allclose(p.position(0.0), start)
        np.testing.assert_allclose(p.position(1.0), end)
        assert p.length_m >= np.linalg.norm(np.diff(p.waypoints, axis=0), axis=1).sum() - 1e-6
    p = flight_foot_path(hm, start, end, lift_height_m=lift)
    assert p.descent_start_u == pytest.approx(p.knots_u[-2])


def test_foot_path_clears_rocks_and_steps(rock_map):
    rng = np.random.default_rng(6)
    lift = 0.03
    for _ in range(40):
        a = np.array([rng.uniform(-0.15, 0.05), rng.uniform(-0.1, 0.1)])
        b = a + [rng.uniform(0.04, 0.14), rng.uniform(-0.03, 0.03)]
        start = np.append(a, float(rock_map.height_at(a)) + R_FOOT)
        end = np.append(b, float(rock_map.height_at(b)) + R_FOOT)
        p = flight_foot_path(rock_map, start, end, lift_height_m=lift)
        # the hull is above the terrain sampled every 5 mm between start and end
        along = np.linspace(0.0, np.linalg.norm(b - a), int(np.ceil(np.linalg.norm(b - a) / 0.005)) + 1)
        xy = a + along[:, None] * (b - a) / np.linalg.norm(b - a)
        assert np.all(p.hull_height_at(xy) >= rock_map.height_at(xy) + R_FOOT - 1e-12)
        # the path: never in the terrain; between the corners above start and end, about the lift height
        u = np.linspace(0.0, 1.0, 2001)
        pos = p.position(u)
        clearance = p.clearance_m(rock_map, u)
        assert clearance.min() >= -1e-9
        mid = (u >= p.knots_u[1]) & (u <= p.descent_start_u)
        assert clearance[mid].min() >= 0.7 * lift
        over_hull = pos[:, 2] - p.hull_height_at(pos)
        assert over_hull[mid].min() >= 0.7 * lift
        # no unnecessary vertical movement: never above the highest waypoint (shape preserving)
        assert pos[:, 2].max() <= p.hull_z_m.max() + lift + 1e-12
        # shape preserving: no swing behind the lift-off point or past the target
        s = p.along_m(pos)
        assert np.all(np.diff(s) >= -1e-12) and s.min() >= -1e-12 and s.max() <= np.linalg.norm(b - a) + 1e-12
        assert p.min_clearance_m(rock_map, u_range=(p.knots_u[1], p.descent_start_u)) >= 0.7 * lift


def test_foot_path_over_a_box_step_rises_and_descends():
    h = np.zeros((41, 81))
    h[:, 40:50] = 0.04  # a 4 cm box from x = 0.2 m to 0.245 m
    hm = heightmap_from_arrays(h, 0.005, (0.0, 0.0))
    p = flight_foot_path(hm, [0.15, 0.1, R_FOOT], [0.30, 0.1, R_FOOT], lift_height_m=0.03)
    np.testing.assert_allclose(p.waypoints[:, 2], [R_FOOT, R_FOOT + 0.03, R_FOOT + 0.07, R_FOOT + 0.07, R_FOOT + 0.03, R_FOOT])
    u = np.linspace(0, 1, 4001)
    pos = p.position(u)
    over = (pos[:, 0] >= 0.195) & (pos[:, 0] <= 0.25)
    assert p.clearance_m(hm, u)[over].min() >= 0.03 - 1e-9


def test_foot_path_in_place_and_off_the_map():
    hm = flat_map()
    s = np.array([0.0, 0.0, R_FOOT])
    p = flight_foot_path(hm, s, s, lift_height_m=0.02)
    assert p.position(0.5)[2] == pytest.approx(R_FOOT + 0.02)
    np.testing.assert_allclose(p.position(1.0), s)
    far = flight_foot_path(hm, [5.0, 5.0, 0.0], [5.1, 5.0, 0.0], lift_height_m=0.02)  # no terrain: start/end only
    assert far.waypoints[:, 2].max() == pytest.approx(0.02)


# ============================================================================ trajectories
def walk_step(hm=None, leg=FL, step=(0.06, 0.0, 0.0), **kwargs) -> StepTrajectory:
    hm = flat_map() if hm is None else hm
    s = square_stance()
    return plan_step(hm, s, leg, s[leg] + np.asarray(step), body_start=kwargs.pop("body_start", standing_pose()), **kwargs)


def test_timing_rule_without_the_zmp_stretch():
    timing = StepTimingConfig(min_zmp_margin_m=-math.inf, max_body_speed_m_s=0.2, max_foot_speed_m_s=0.8,
                              max_body_rotation_rad_s=0.5)
    for leg in GAIT_ORDER:
        b0 = BodyPose.from_rpy([0.01, -0.01, 0.15], yaw=0.2)
        tr = walk_step(leg=leg, timing=timing, body_start=b0)
        bt = tr.body_targets
        p0, p1, p2 = (bt.b0.position_in_world, bt.b1_prime.position_in_world, bt.b2_prime.position_in_world)
        q0, q1, q2 = bt.b0.quaternion_xyzw, bt.b1_prime.quaternion_xyzw, bt.b2_prime.quaternion_xyzw
        stance = max(np.linalg.norm(p1 - p0) / 0.2, BT.rotation_angle_rad(q0, q1) / 0.5, timing.min_stance_duration_s)
        flight = max(tr.foot_path.length_m / 0.8, np.linalg.norm(p2 - p1) / 0.2, BT.rotation_angle_rad(q1, q2) / 0.5,
                     timing.min_flight_duration_s)
        assert tr.stance_duration_s == pytest.approx(stance, rel=1e-12)
        assert tr.flight_duration_s == pytest.approx(flight, rel=1e-12)
        assert tr.duration_s == pytest.approx(stance + flight)
        # the rotation speed limit holds exactly (constant-rate slerp)
        ts = np.linspace(0.0, tr.duration_s, 801)
        q = tr.body_quaternions_at(ts)
        rate = [BT.rotation_angle_rad(a, b) for a, b in zip(q[:-1], q[1:])] / np.diff(ts)
        assert np.max(rate) <= 0.5 * (1 + 1e-6)


def test_default_timing_keeps_the_zmp_over_the_support():
    rng = np.random.default_rng(8)
    hm = flat_map()
    for s in random_stances(rng, 12):
        leg = int(rng.integers(4))
        b0 = BodyPose.from_rpy(np.append(s[:, :2].mean(axis=0) + rng.uniform(-0.02, 0.02, 2), 0.146))
        v0 = np.append(rng.uniform(-0.1, 0.1, 2), 0.0)
        tr = plan_step(hm, s, leg, s[leg] + [0.06, 0.0, 0.0], body_start=b0, body_start_velocity_m_s=v0)
        rule = StepTimingConfig(min_zmp_margin_m=-math.inf)
        bare = plan_step(hm, s, leg, s[leg] + [0.06, 0.0, 0.0], body_start=b0, body_start_velocity_m_s=v0, timing=rule)
        assert tr.stance_duration_s >= bare.stance_duration_s - 1e-12
        assert tr.flight_duration_s >= bare.flight_duration_s - 1e-12
        assert min(tr.stance_zmp_margin_m, tr.flight_zmp_margin_m) >= -1e-9
        # check the ZMP independently on a fine grid
        t = np.linspace(tr.stance_duration_s, tr.duration_s, 400)
        p, a = tr.body_positions_at(t), tr.body_accelerations_at(t)
        zmp = p[:, :2] - ((p[:, 2] - 0.0) / 9.81)[:, None] * a[:, :2]
        assert triangle_margin(zmp, tr.body_targets.support_triangle[None]).min() >= -2e-3


def test_acceleration_limit():
    tr = walk_step(timing=StepTimingConfig(max_body_acceleration_m_s2=1.0))
    assert tr.peak_body_acceleration_m_s2 <= 1.0 + 1e-9
    t = np.linspace(0, tr.duration_s, 2001)
    assert np.linalg.norm(tr.body_accelerations_at(t), axis=-1).max() <= 1.0 + 1e-9


def test_joint_angles_put_the_feet_where_feet_at_says(rock_map):
    s = np.zeros((4, 3))
    s[:, :2] = NOMINAL_XY
    s[:, 2] = rock_map.height_at(NOMINAL_XY) + R_FOOT
    leg = HR
    tgt_xy = NOMINAL_XY[leg] + [0.05, 0.01]
    target = np.append(tgt_xy, float(rock_map.height_at(tgt_xy)) + R_FOOT)
    b0 = BodyPose.from_rpy([0.0, 0.0, float(np.mean(s[:, 2])) - R_FOOT + BT.NOMINAL_BODY_HEIGHT_M])
    tr = plan_step(rock_map, s, leg, target, body_start=b0)
    times = np.linspace(0.0, tr.duration_s, 60)
    q, ok = tr.joint_angles_at(times)
    feet = tr.feet_at(times)
    positions, rotations = tr.body_poses_at(times)
    assert ok.all()
    for k, t in enumerate(times):
        body = BodyPose.from_rotation(positions[k], rotations[k])
        np.testing.assert_allclose(foot_positions_in_world(body, q[k]), feet[k], atol=1e-9)
        c = tr.command_at(t)  # the per-tick fast path gives the same answer
        np.testing.assert_allclose(c.joint_angles, q[k], atol=1e-12)
        np.testing.assert_allclose(c.feet_in_world, feet[k], atol=1e-15)
        np.testing.assert_allclose(c.body_rotation, rotations[k], atol=1e-12)
        np.testing.assert_allclose(tr.body_pose_at(t).position_in_world, positions[k], atol=1e-15)
        qk, okk = tr.joint_angles_at(float(t))
        np.testing.assert_allclose(qk, q[k], atol=1e-12)


def test_feet_fixed_in_stance_and_the_flight_foot_on_its_path():
    tr = walk_step(leg=FR, step=(0.07, -0.01, 0.0))
    times = np.linspace(-0.05, tr.duration_s + 0.05, 300)
    feet = tr.feet_at(times)
    others = [i for i in range(4) if i != FR]
    np.testing.assert_array_equal(feet[:, others], np.broadcast_to(tr.stance_start[others], (len(times), 3, 3)))
    stance = times < tr.stance_duration_s
    np.testing.assert_array_equal(feet[stance, FR], np.broadcast_to(tr.stance_start[FR], (stance.sum(), 3)))
    np.testing.assert_allclose(tr.feet_at(tr.duration_s)[FR], tr.target, atol=1e-15)
    flight = ~stance & (times <= tr.duration_s)
    u = (times[flight] - tr.stance_duration_s) / tr.flight_duration_s
    np.testing.assert_allclose(feet[flight, FR], tr.foot_path.position(u), atol=1e-15)
    assert tr.phase_at(0.0) == "stance" and tr.phase_at(tr.stance_duration_s) == "flight"
    assert tr.in_flight([0.0, tr.stance_duration_s, tr.duration_s]).tolist() == [False, True, False]


def test_body_trajectory_is_continuous_and_hits_its_knots():
    b0 = BodyPose.from_rpy([-0.02, 0.02, 0.15], yaw=0.1)
    tr = walk_step(leg=HL, body_start=b0, body_start_velocity_m_s=[0.05, -0.02, 0.0])
    bt = tr.body_targets
    np.testing.assert_allclose(tr.body_positions_at(0.0), bt.b0.position_in_world, atol=1e-15)
    np.testing.assert_allclose(tr.body_positions_at(tr.stance_duration_s), bt.b1_prime.position_in_world, atol=1e-12)
    np.testing.assert_allclose(tr.body_positions_at(tr.duration_s), bt.b2_prime.position_in_world, atol=1e-12)
    np.testing.assert_allclose(tr.body_velocities_at(0.0), [0.05, -0.02, 0.0], atol=1e-12)
    for t, pose in ((0.0, bt.b0), (tr.stance_duration_s, bt.b1_prime), (tr.duration_s, bt.b2_prime)):
        assert BT.rotation_angle_rad(tr.body_quaternions_at(t), pose.quaternion_xyzw) < 1e-9
    eps = 1e-7
    for t in (tr.stance_duration_s,):  # C2 at B1'
        np.testing.assert_allclose(tr.body_velocities_at(t - eps), tr.body_velocities_at(t + eps), atol=1e-5)
        np.testing.assert_allclose(tr.body_accelerations_at(t - eps), tr.body_accelerations_at(t + eps), atol=1e-4)
    dt = 1e-3
    times = np.arange(0.0, tr.duration_s, dt)
    steps = np.linalg.norm(np.diff(tr.body_positions_at(times), axis=0), axis=1)
    assert steps.max() <= tr.peak_body_speed_m_s * dt * 1.01 + 1e-12
    q = tr.body_quaternions_at(times)
    assert max(BT.rotation_angle_rad(a, b) for a, b in zip(q[:-1], q[1:])) < 2e-3
    np.testing.assert_allclose(tr.body_accelerations_at(tr.duration_s), 0.0, atol=1e-9)  # natural end


def test_consecutive_steps_join_smoothly_and_a_walk_ends_at_rest():
    hm = flat_map()
    s = square_stance()
    body, v = standing_pose(), None
    leg = GAIT_ORDER[0]
    prev = None
    for k in range(6):
        target = s[leg] + [0.06, 0.0, 0.0]
        last = k == 5
        tr = plan_step(hm, s, leg, target, body_start=body, body_start_velocity_m_s=v, body_end_at_rest=last,
                       next_target=s[next_leg(leg)] + [0.06, 0.0, 0.0])
        if prev is not None:
            np.testing.assert_allclose(tr.body_positions_at(0.0), prev.body_positions_at(prev.duration_s), atol=1e-15)
            np.testing.assert_allclose(tr.body_velocities_at(0.0), prev.body_end_velocity_m_s, atol=1e-15)
        assert tr.flight_min_margin_m > 0.0  # the spline stays inside the support triangle in flight
        body, v, prev = tr.body_targets.b2_prime, tr.body_end_velocity_m_s, tr
        s = stance_after(s, leg, target)
        leg = next_leg(leg)
    np.testing.assert_allclose(prev.body_end_velocity_m_s, 0.0, atol=1e-12)


def test_sample_is_the_stored_step():
    tr = walk_step()
    d = tr.sample(0.01)
    T = len(d["times_s"])
    assert d["times_s"][0] == 0.0 and d["times_s"][-1] == pytest.approx(tr.duration_s)
    assert np.all(np.diff(d["times_s"]) > 0) and np.all(np.diff(d["times_s"]) <= 0.01 + 1e-12)
    assert d["body_positions_in_world"].shape == (T, 3) and d["body_quaternions_xyzw"].shape == (T, 4)
    assert d["feet_in_world"].shape == (T, 4, 3) and d["joint_angles"].shape == (T, 12)
    assert d["reachable"].all()
    np.testing.assert_array_equal(d["feet_in_contact"][:, FL], ~d["in_flight"])
    np.testing.assert_allclose(d["joint_angles"], tr.joint_angles_at(d["times_s"])[0], atol=1e-12)
    assert int(d["leg"]) == FL
    with pytest.raises(InvalidInputError):
        tr.sample(0.0)


def test_body_height_and_orientation_follow_a_tilted_plane():
    roll = 0.2
    x = -0.4 + 0.005 * np.arange(161)
    y = -0.3 + 0.005 * np.arange(121)
    X, Y = np.meshgrid(x, y)
    hm = heightmap_from_arrays(Y * math.tan(roll), 0.005, (-0.4, -0.3))
    s = square_stance()
    s[:, 2] = s[:, 1] * math.tan(roll) + R_FOOT
    tr = plan_step(hm, s, FL, s[FL] + [0.05, 0.0, 0.0], body_start=standing_pose())
    b1 = tr.body_targets.b1
    np.testing.assert_allclose(b1.rotation, rotation_from_rpy(math.atan(math.tan(roll) / 2), 0.0, 0.0), atol=1e-9)
    # height: mean terrain under the (rolled) sample points + nominal height
    cfg = BT.BodyTargetConfig()
    pts = np.asarray(cfg.height_samples_in_body_m)
    world = b1.position_in_world[:2] + pts @ b1.rotation[:2, :2].T
    assert b1.position_in_world[2] == pytest.approx(float(hm.height_at(world).mean()) + cfg.nominal_body_height_m)


# ============================================================================ slow-down
def test_flight_slowdown_rate():
    tr = walk_step(step=(0.08, 0.0, 0.0))
    ts, T = tr.stance_duration_s, tr.duration_s
    path = tr.foot_path
    # outside the flight phase: full speed
    assert tr.flight_slowdown_rate(tr.stance_start[FL], 0.5 * ts) == 1.0
    # on the plan: full speed everywhere in flight
    for u in np.linspace(0.0, 0.999, 30):
        t = ts + u * tr.flight_duration_s
        assert tr.flight_slowdown_rate(path.position(u), t) == pytest.approx(1.0)
    # mid-flight, the foot lower than planned: slower the lower it is, floored by min_rate
    u_mid = 0.5
    t_mid = ts + u_mid * tr.flight_duration_s
    planned = path.position(u_mid)
    rates = [tr.flight_slowdown_rate(planned - [0, 0, dz], t_mid) for dz in (0.0, 0.01, 0.02, 0.025, 0.03, 0.06)]
    assert rates[0] == 1.0 and rates[1] == 1.0  # still 2 cm over the hull: above min_clearance (1 cm)
    assert rates[2] == pytest.approx(1.0)  # exactly at 1 cm
    assert rates[3] == pytest.approx(0.5) and rates[4] == pytest.approx(0.1)
    assert rates[5] == pytest.approx(0.1)
    assert all(0.0 < r <= 1.0 for r in rates) and rates == sorted(rates, reverse=True)
    assert flight_slowdown_rate(tr, planned - [0, 0, 0.025], t_mid) == rates[3]
    # descending but not over the target: slow; over the target: full speed
    u_desc = 0.5 * (path.descent_start_u + 1.0)
    t_desc = ts + u_desc * tr.flight_duration_s
    planned = path.position(u_desc)
    assert tr.flight_slowdown_rate(planned, t_desc) == pytest.approx(1.0)
    behind = planned - [0.02, 0.0, 0.0]
    assert tr.flight_slowdown_rate(behind, t_desc) == pytest.approx(0.5)
    # the same lag before the descent does not slow the foot down
    u_before = 0.5 * (path.knots_u[1] + path.descent_start_u)
    t_before = ts + u_before * tr.flight_duration_s
    assert tr.flight_slowdown_rate(path.position(u_before) - [0.02, 0, 0], t_before) == pytest.approx(1.0)
    assert tr.flight_slowdown_rate(path.position(1.0), T) == 1.0
    with pytest.raises(InvalidInputError):
        tr.flight_slowdown_rate([0.0, 0.0], t_mid)
    with pytest.raises(InvalidInputError):
        tr.flight_slowdown_rate(planned, t_mid, min_rate=0.0)


def test_plan_step_input_errors():
    hm = flat_map()
    s = square_stance()
    with pytest.raises(InvalidInputError):
        plan_step(hm, s, FL, [0.1, 0.0], body_start=standing_pose())
    with pytest.raises(InvalidInputError):
        plan_step(hm, s[:3], FL, s[FL], body_start=standing_pose())
    with pytest.raises(InvalidInputError):
        plan_step(hm, s, "XX", s[FL], body_start=standing_pose())
    with pytest.raises(InvalidInputError):
        plan_step(hm, s, FL, s[FL], body_start=np.zeros(7))
    with pytest.raises(InvalidInputError):
        plan_step(hm, s, FL, s[FL], body_start=standing_pose(), next_target=[np.nan, 0, 0])
    with pytest.raises(InvalidInputError):
        walk_step().body_positions_at(np.nan)


def test_flight_fraction_of_one_time_is_the_array_answer_bit_for_bit():
    hm = heightmap_from_arrays(np.zeros((121, 161)), 0.005, (-0.4, -0.3))
    s = square_stance()
    s[:, 2] = R_FOOT
    tr = plan_step(hm, s, FL, s[FL] + [0.05, 0.0, 0.0], body_start=standing_pose())
    times = np.concatenate([np.linspace(-0.1, tr.duration_s + 0.1, 301), [tr.stance_duration_s, tr.duration_s, 0.0]])
    want = tr.flight_fraction(times)
    got = np.array([tr.flight_fraction(float(t)) for t in times])
    np.testing.assert_array_equal(got, want)
    with pytest.raises(InvalidInputError):
        tr.flight_fraction(math.nan)


def test_one_point_foot_path_queries_equal_the_vectorised_ones(rock_map):
    """The control loop's one-point paths (``FootPath._position_scalar`` on float lists, the
    one-point ``hull_height_at``) give the vectorised paths' numbers bit for bit."""
    a, b = np.array([-0.1, 0.02]), np.array([0.03, 0.0])
    start = np.append(a, float(rock_map.height_at(a)) + R_FOOT)
    end = np.append(b, float(rock_map.height_at(b)) + R_FOOT)
    path = flight_foot_path(rock_map, start, end, lift_height_m=0.03)
    assert len(path.hull_s_m) > 1
    rng = np.random.default_rng(4)
    for u in np.concatenate([rng.uniform(-0.1, 1.1, 300), [0.0, 1.0, path.descent_start_u]]):
        one = np.array(path._position_scalar(float(u)))
        assert one.tobytes() == path.position(np.array([u]))[0].tobytes() == path.position(float(u)).tobytes()
        for point in (one, one[:2], one + rng.normal(0.0, 0.05, 3), np.array([np.nan, 0.3, 0.1])):
            fast, vectorised = path.hull_height_at(point), path.hull_height_at(point[None])[0]
            assert np.asarray(fast).tobytes() == np.asarray(vectorised).tobytes()
