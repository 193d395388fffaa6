"""Kinematics of the quadruped (stack.dog.kinematics): the closed-form FK against Pinocchio's model
of the URDF, Pinocchio's Jacobians against finite differences, the leg IK round trip through
Pinocchio's FK, unreachable targets reported (never clipped), the scalar and vectorised IK paths
against each other, and the appendix A.1 solve."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stack.dog import kinematics as K
from stack.dog.model import LEG_NAMES, PARAMETERS, BodyPose, rotation_from_rpy
from stack.errors import InvalidInputError, NoSolutionError

P = PARAMETERS


@pytest.fixture(scope="module")
def kin() -> K.DogKinematics:
    return K.DogKinematics()


def natural_branch_angles(rng: np.random.Generator, n: int, leg: str) -> np.ndarray:
    """``(n, 3)`` random leg angles within the limits with the knee bent the natural way."""
    g = P.leg(leg)
    lo, hi = g.lower_limits.copy(), g.upper_limits.copy()
    straight = math.atan2(g.position_foot_in_lower_leg[0], -g.position_foot_in_lower_leg[2])
    if g.knee_bend < 0:
        hi[2] = straight
    else:
        lo[2] = straight
    return rng.uniform(lo, hi, size=(n, 3))


def pin_feet_in_body(kin, leg_angles: np.ndarray, leg: str) -> np.ndarray:
    """Pinocchio FK of one foot for ``(n, 3)`` leg angles (other legs standing)."""
    i = LEG_NAMES.index(leg)
    out = np.empty((len(leg_angles), 3))
    q = P.standing_joint_angles()
    for k, a in enumerate(leg_angles):
        q[3 * i:3 * i + 3] = a
        out[k] = kin.foot_positions_in_body(q)[i]
    return out


# ----------------------------------------------------------------------------- FK and Jacobians
def test_closed_form_fk_equals_pinocchio(kin):
    rng = np.random.default_rng(10)
    q = rng.uniform(P.lower_limits(), P.upper_limits(), size=(200, 12))
    closed = K.foot_positions_in_body(q)
    assert closed.shape == (200, 4, 3)
    pin_fk = np.stack([kin.foot_positions_in_body(qk) for qk in q])
    assert np.abs(closed - pin_fk).max() < 1e-12
    for i, leg in enumerate(LEG_NAMES):
        assert np.allclose(K.leg_forward_kinematics(leg, q[:, 3 * i:3 * i + 3]), closed[:, i], atol=1e-15)
    pose = BodyPose.from_rpy([0.3, -0.2, 0.15], 0.2, -0.1, 1.0)
    assert np.allclose(K.foot_positions_in_world(pose, q[0]), kin.foot_positions_in_world(pose, q[0]), atol=1e-12)


def test_closed_form_knees_equal_pinocchio_lower_leg_frames(kin):
    rng = np.random.default_rng(12)
    q = rng.uniform(P.lower_limits(), P.upper_limits(), size=(50, 12))
    knees = K.knee_positions_in_body(q)
    assert knees.shape == (50, 4, 3)
    for qk, kk in zip(q, knees):
        links = kin.link_placements_in_world(BodyPose.identity(), qk)
        for i, leg in enumerate(LEG_NAMES):
            assert np.abs(links[f"{leg}_lower_leg"][0] - kk[i]).max() < 1e-12


def test_leg_jacobians_match_finite_differences(kin):
    rng = np.random.default_rng(11)
    h = 1e-6
    for _ in range(10):
        q = rng.uniform(P.lower_limits(), P.upper_limits())
        J = kin.leg_jacobians_in_body(q)
        assert np.allclose(J, K.leg_jacobians_in_body(q))
        for i in range(4):
            for j in range(3):
                dq = np.zeros(12)
                dq[3 * i + j] = h
                fd = (K.foot_positions_in_body(q + dq)[i] - K.foot_positions_in_body(q - dq)[i]) / (2 * h)
                assert np.allclose(J[i, :, j], fd, atol=1e-8)


def test_world_jacobians_match_finite_differences(kin):
    """Columns 0-5: body twist in body axes (Pinocchio's free flyer); 6-17: joint rates."""
    rng = np.random.default_rng(12)
    h = 1e-6
    pose = BodyPose.from_rpy(rng.uniform(-0.5, 0.5, 3), *rng.uniform(-0.5, 0.5, 3))
    q = rng.uniform(P.lower_limits(), P.upper_limits())
    J = kin.foot_jacobians_in_world(pose, q)
    R, b = pose.rotation, pose.position_in_world

    def skew(w):
        return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])

    def expm(w):  # rotation by the vector w
        th = np.linalg.norm(w)
        if th == 0.0:
            return np.eye(3)
        S = skew(w / th)
        return np.eye(3) + math.sin(th) * S + (1 - math.cos(th)) * S @ S

    for c in range(18):
        e = np.zeros(6)
        if c < 6:
            e[c] = h
            plus = BodyPose.from_rotation(b + R @ e[:3], R @ expm(e[3:]))
            minus = BodyPose.from_rotation(b - R @ e[:3], R @ expm(-e[3:]))
            fd = (K.foot_positions_in_world(plus, q) - K.foot_positions_in_world(minus, q)) / (2 * h)
        else:
            dq = np.zeros(12)
            dq[c - 6] = h
            fd = (K.foot_positions_in_world(pose, q + dq) - K.foot_positions_in_world(pose, q - dq)) / (2 * h)
        assert np.allclose(J[:, :, c], fd, atol=1e-7), c


# ----------------------------------------------------------------------------- IK
@pytest.mark.parametrize("leg", LEG_NAMES)
def test_leg_ik_round_trip_through_pinocchio(kin, leg):
    """Targets from random reachable configurations -> IK -> Pinocchio FK lands on the target."""
    rng = np.random.default_rng(13 + LEG_NAMES.index(leg))
    angles = natural_branch_angles(rng, 300, leg)
    targets = pin_feet_in_body(kin, angles, leg)
    result = K.leg_ik(leg, targets)
    assert result.reachable.all(), result.reason_names()[~result.reachable][:5]
    g = P.leg(leg)
    assert np.all(result.joint_angles >= g.lower_limits) and np.all(result.joint_angles <= g.upper_limits)
    back = pin_feet_in_body(kin, result.joint_angles, leg)
    assert np.abs(back - targets).max() < 1e-6
    # where the foot is well below the hip (the walking posture) the solution is the sampled one
    wz = -np.sin(angles[:, 0]) * (targets[:, 1] - g.position_hip_roll_in_body[1]) + np.cos(angles[:, 0]) * targets[:, 2]
    below = wz < -0.03
    assert below.sum() > 50
    assert np.allclose(result.joint_angles[below], angles[below], atol=1e-7)


def test_standing_feet_give_back_the_standing_pose():
    stand = P.standing_joint_angles()
    feet = K.foot_positions_in_body(stand)
    for i, leg in enumerate(LEG_NAMES):
        assert np.allclose(K.solve_leg_ik(leg, feet[i]), stand[3 * i:3 * i + 3], atol=1e-12)


def test_scalar_and_vectorised_ik_agree_on_everything():
    """Over a cloud of targets around each hip (reachable and not): same angles, same reasons."""
    rng = np.random.default_rng(20)
    for leg in LEG_NAMES:
        hip = P.leg(leg).position_hip_roll_in_body
        targets = hip + rng.uniform(-0.2, 0.2, size=(2000, 3))
        vec = K.leg_ik(leg, targets)
        reasons = set()
        for t, q, r in zip(targets, vec.joint_angles, vec.reason):
            q0, q1, q2, rs = K._ik_scalar(LEG_NAMES.index(leg), *t, P)
            assert rs == r
            reasons.add(int(r))
            if r == K.IK_OK:
                assert np.allclose([q0, q1, q2], q, atol=1e-12)
            else:
                assert np.isnan(q).all()
        assert {K.IK_OK, K.IK_TOO_FAR} <= reasons


def test_ik_never_returns_a_solution_off_target_or_outside_the_limits():
    rng = np.random.default_rng(21)
    for leg in LEG_NAMES:
        g = P.leg(leg)
        targets = g.position_hip_roll_in_body + rng.uniform(-0.2, 0.2, size=(20000, 3))
        result = K.leg_ik(leg, targets)
        ok = result.reachable
        assert 0.05 < ok.mean() < 0.95
        assert np.abs(K.leg_forward_kinematics(leg, result.joint_angles[ok]) - targets[ok]).max() < 1e-9
        assert np.all(result.joint_angles[ok] >= g.lower_limits) and np.all(result.joint_angles[ok] <= g.upper_limits)
        assert np.isnan(result.joint_angles[~ok]).all()
        assert np.array_equal(K.leg_reachable(leg, targets), ok)


def test_unreachable_targets_are_reported_with_their_reason():
    leg = "FL"
    g = P.leg(leg)
    hip = g.position_hip_roll_in_body
    pitch_joint = hip + g.position_hip_pitch_in_hip

    def fk(q0, q1, q2):
        return K.leg_forward_kinematics(leg, [q0, q1, q2])

    cases = {
        K.IK_TOO_FAR: hip + [0.0, 0.03, -0.25],
        K.IK_TOO_CLOSE: pitch_joint + [0.0, 0.0, -0.01],  # inside the folded leg's reach
        K.IK_INSIDE_HIP: hip + [0.05, 0.0, -0.01],  # closer to the roll axis than the pitch joint
        K.IK_ROLL_LIMIT: fk(0.9, 0.3, -1.2),
        K.IK_PITCH_LIMIT: fk(0.0, 2.6, -1.0),  # in the gap between 2.4 and -3.5 + 2 pi
        K.IK_KNEE_LIMIT: fk(0.0, 0.5, -3.25),  # folded past the knee's lower limit
        K.IK_NOT_FINITE: np.array([np.nan, 0.0, -0.1]),
    }
    targets = np.stack(list(cases.values()))
    result = K.leg_ik(leg, targets)
    assert result.reason.tolist() == list(cases)
    assert np.isnan(result.joint_angles).all()
    assert list(result.reason_names()) == [K.IK_REASON_NAMES[c] for c in cases]
    for code, target in cases.items():
        with pytest.raises(K.UnreachableError) as info:
            K.solve_leg_ik(leg, target)
        assert isinstance(info.value, NoSolutionError) and info.value.exit_code == 3
        assert info.value.legs == (leg,) and info.value.reasons == (K.IK_REASON_NAMES[code],)
    # just inside the limits is reachable, just outside is not
    assert K.leg_reachable(leg, fk(0.59, 0.3, -1.2)) and not K.leg_reachable(leg, fk(0.61, 0.3, -1.2))


def test_ik_input_errors():
    with pytest.raises(InvalidInputError):
        K.leg_ik("XX", [0.1, 0.1, -0.1])
    with pytest.raises(InvalidInputError):
        K.leg_ik("FL", [0.1, 0.1])
    with pytest.raises(InvalidInputError):
        K.solve_leg_ik("FL", np.zeros((2, 3)))
    with pytest.raises(InvalidInputError):
        K.foot_positions_in_body(np.zeros(11))


# ----------------------------------------------------------------------------- appendix A.1
def test_a1_joint_angles_put_the_feet_on_their_world_positions(kin):
    """Feet pinned at world footholds, the body moved by hand: every pose's joint angles put the
    feet back on the footholds (Pinocchio's world FK), and the vectorised solve agrees."""
    rng = np.random.default_rng(30)
    stand = P.standing_joint_angles()
    home = BodyPose.from_rpy([0.2, 0.1, K.standing_body_height_m()], 0.0, 0.0, 0.3)
    footholds = kin.foot_positions_in_world(home, stand)
    T = 50
    # within the reach of the standing legs: +-2 cm sideways, 3 cm down to 0.5 cm up, +-0.1 rad
    positions = home.position_in_world + rng.uniform([-0.02, -0.02, -0.03], [0.02, 0.02, 0.005], size=(T, 3))
    rotations = np.stack([home.rotation @ rotation_from_rpy(*rng.uniform(-0.1, 0.1, 3)) for _ in range(T)])
    batch = K.stance_ik(positions, rotations, footholds)  # one foothold set broadcast over T poses
    assert batch.joint_angles.shape == (T, 12) and batch.all_reachable.all()
    for t in range(T):
        pose = BodyPose.from_rotation(positions[t], rotations[t])
        q = K.joint_angles_for_feet(pose, footholds)
        assert np.allclose(q, batch.joint_angles[t], atol=1e-12)
        assert np.abs(kin.foot_positions_in_world(pose, q) - footholds).max() < 1e-6
        assert K.feet_reachable(pose, footholds).all()
    assert np.allclose(K.joint_angles_for_feet(home, footholds), stand, atol=1e-12)


def test_a1_reports_the_legs_that_cannot_reach():
    stand = P.standing_joint_angles()
    home = BodyPose.from_rpy([0.0, 0.0, K.standing_body_height_m()])
    footholds = K.foot_positions_in_world(home, stand)
    raised = BodyPose.from_rpy([0.0, 0.0, 0.40])
    with pytest.raises(K.UnreachableError) as info:
        K.joint_angles_for_feet(raised, footholds)
    assert info.value.legs == LEG_NAMES and set(info.value.reasons) == {"too far"}
    shifted = BodyPose.from_rpy([0.0, 0.10, K.standing_body_height_m()])  # body far to the left
    assert K.feet_reachable(shifted, footholds).tolist() == [True, False, True, False]  # right feet too far
    result = K.stance_ik(shifted.position_in_world, shifted.rotation, footholds)
    assert result.reason.tolist() == [K.IK_OK, K.IK_TOO_FAR, K.IK_OK, K.IK_TOO_FAR]
    assert np.isnan(result.joint_angles[3:6]).all() and np.isfinite(result.joint_angles[0:3]).all()
    with pytest.raises(K.UnreachableError) as info:
        K.joint_angles_for_feet(shifted, footholds)
    assert info.value.legs == ("FR", "HR") and np.allclose(info.value.targets, result.positions_feet_in_body[[1, 3]])
    with pytest.raises(InvalidInputError):
        K.joint_angles_for_feet(home, footholds[:3])


def test_single_configuration_fk_and_placed_leg_ik_are_the_vectorised_ones_bit_for_bit():
    """``foot_positions_in_body`` on one ``(12,)`` configuration (compiled scalar path) equals the
    vectorised path exactly; ``_ik_legs_near_kernel`` equals per-leg ``solve_leg_ik`` with the
    branch check."""
    from stack.dog.kinematics import UnreachableError, _ik_legs_near_kernel, _scalar_constant_array, foot_positions_in_body, solve_leg_ik

    rng = np.random.default_rng(2)
    lo, hi = PARAMETERS.lower_limits(), PARAMETERS.upper_limits()
    for _ in range(500):
        q = rng.uniform(lo, hi)
        fast = foot_positions_in_body(q)
        np.testing.assert_array_equal(fast, foot_positions_in_body(q[None, :])[0])
        targets = fast + rng.normal(scale=0.02, size=(4, 3))
        offset = rng.random(4) < 0.8
        got = q.copy()
        skipped = _ik_legs_near_kernel(_scalar_constant_array(PARAMETERS), targets, offset, got, 0.5)
        want, n = q.copy(), 0
        for i in np.flatnonzero(offset):
            try:
                placed = solve_leg_ik(int(i), targets[i])
            except UnreachableError:
                n += 1
                continue
            if np.abs(placed - q[3 * i:3 * i + 3]).max() > 0.5:
                n += 1
                continue
            want[3 * i:3 * i + 3] = placed
        np.testing.assert_array_equal(got, want)
        assert skipped == n
