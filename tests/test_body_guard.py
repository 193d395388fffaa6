"""The measured-pose body guard (our addition to appendix E, ``stack.walk.body_guard``): the grown
body spheres at the measured pose against closed forms on flat ground and a block."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stack.dog.kinematics import standing_body_height_m
from stack.dog.model import PARAMETERS, BodyPose
from stack.errors import InvalidInputError
from stack.terrain import heightmap_from_arrays
from stack.walk.body_guard import BodyGuardConfig, MeasuredBodyGuard
from stack.walk.executor import ExecutorConfig

Q_STAND = PARAMETERS.standing_joint_angles()
H_STAND = standing_body_height_m()
HX, HY, HZ = (0.5 * s for s in PARAMETERS.body_size_m)
INNER = 0.02  # the body spheres' radius before the margin [m]


def ground(height_m: float, *, x_from: float = -0.3) -> object:
    H = np.zeros((121, 121))
    xs = -0.3 + 0.005 * np.arange(121)
    H[:, xs >= x_from] = height_m
    return heightmap_from_arrays(H, 0.005, (-0.3, -0.3))


def sphere_bottom_in_body(margin_m: float) -> float:
    """z [m] of the lowest point of the body spheres in the body frame."""
    return -(HZ - INNER) - (INNER + margin_m)


def test_clear_body_is_not_moved() -> None:
    guard = MeasuredBodyGuard(ground(0.0))
    body = BodyPose.from_rotation(np.array([0.0, 0.0, H_STAND]), np.eye(3))
    guard.update(body, 0.01)
    assert guard.lift_m == 0.0 and not guard.rotation_in_world_rad.any()
    assert guard.apply(body) is body


def test_level_penetration_lifts_by_the_closed_form() -> None:
    cfg = BodyGuardConfig()
    depth = 0.001  # [m] each of the six spheres
    z_body = 0.2
    hm = ground(z_body + sphere_bottom_in_body(cfg.margin_m) + depth)
    guard = MeasuredBodyGuard(hm, cfg)
    body = BodyPose.from_rotation(np.array([0.0, 0.0, z_body]), np.eye(3))
    step = cfg.position_gain_m_per_n * 6 * cfg.stiffness_n_per_m * depth  # 1.2 mm per tick
    decay = math.exp(-0.01 / cfg.release_time_s)
    expected = 0.0
    for _ in range(5):
        guard.update(body, 0.01)
        expected = min(cfg.max_lift_m, decay * expected + step)
        assert guard.lift_m == pytest.approx(expected, rel=1e-6)
    assert np.linalg.norm(guard.rotation_in_world_rad) < 1e-9  # symmetric: no torque
    lifted = guard.apply(body)
    assert lifted.position_in_world[2] == pytest.approx(z_body + expected, rel=1e-9)
    np.testing.assert_allclose(lifted.rotation, np.eye(3), atol=1e-9)


def test_lift_is_capped_and_relaxes_once_clear() -> None:
    cfg = BodyGuardConfig(max_lift_m=0.004)
    z_body = 0.2
    guard = MeasuredBodyGuard(ground(z_body + sphere_bottom_in_body(cfg.margin_m) + 0.01), cfg)
    body = BodyPose.from_rotation(np.array([0.0, 0.0, z_body]), np.eye(3))
    for _ in range(20):
        guard.update(body, 0.01)
    assert guard.lift_m == pytest.approx(0.004)
    clear = MeasuredBodyGuard(ground(0.0), cfg)
    clear.lift_m = guard.lift_m
    clear.update(body, 0.01)
    assert clear.lift_m == pytest.approx(0.004 * math.exp(-0.01 / cfg.release_time_s))


def test_a_rock_under_the_front_turns_the_nose_up() -> None:
    cfg = BodyGuardConfig()
    z_body = 0.2
    hm = ground(z_body + sphere_bottom_in_body(cfg.margin_m) + 0.002, x_from=0.1)  # only the front spheres
    guard = MeasuredBodyGuard(hm, cfg)
    body = BodyPose.from_rotation(np.array([0.0, 0.0, z_body]), np.eye(3))
    guard.update(body, 0.01)
    # two front spheres, 2 mm each: 4 N up at x = HX - INNER in front of the origin
    force_n = 2 * cfg.stiffness_n_per_m * 0.002
    assert guard.lift_m == pytest.approx(cfg.position_gain_m_per_n * force_n, rel=1e-6)
    arm = HX - INNER
    np.testing.assert_allclose(guard.rotation_in_world_rad, [0.0, -cfg.rotation_gain_rad_per_n_m * force_n * arm, 0.0], atol=1e-9)
    turned = guard.apply(body)
    nose = turned.to_world(np.array([[HX, 0.0, -HZ]]))[0]
    assert nose[2] > z_body - HZ + guard.lift_m  # the front underside rose more than the lift


def test_rotation_can_be_switched_off() -> None:
    cfg = BodyGuardConfig(rotation=False)
    z_body = 0.2
    guard = MeasuredBodyGuard(ground(z_body + sphere_bottom_in_body(cfg.margin_m) + 0.002, x_from=0.1), cfg)
    guard.update(BodyPose.from_rotation(np.array([0.0, 0.0, z_body]), np.eye(3)), 0.01)
    assert guard.lift_m > 0.0 and not guard.rotation_in_world_rad.any()


@pytest.mark.parametrize("field,value", [("margin_m", -0.01), ("release_time_s", 0.0), ("max_lift_m", math.nan),
                                         ("rotation", 1)])
def test_bad_settings_name_the_field(field: str, value: object) -> None:
    with pytest.raises(InvalidInputError) as e:
        BodyGuardConfig(**{field: value})
    assert e.value.field == field


def test_executor_config_checks_the_guard() -> None:
    assert isinstance(ExecutorConfig().body_guard, BodyGuardConfig)
    assert ExecutorConfig(body_guard=None).body_guard is None
    with pytest.raises(InvalidInputError) as e:
        ExecutorConfig(body_guard=0.02)
    assert e.value.field == "body_guard"


def test_wrench_matches_the_bumpers_query() -> None:
    """The guard's compiled wrench against appendix E's bumpers (``VirtualBumpers.contact``) with
    the same grown body spheres, on a rough heightmap and tilted poses."""
    from stack.walk.bumpers import BumperConfig, VirtualBumpers, default_bumper_spheres

    rng = np.random.default_rng(4)
    H = 0.005 * rng.standard_normal((121, 121)).cumsum(axis=0).cumsum(axis=1) / 30.0
    hm = heightmap_from_arrays(H - H.mean(), 0.005, (-0.3, -0.3))
    cfg = BodyGuardConfig()
    guard = MeasuredBodyGuard(hm, cfg)
    spheres = [s for s in default_bumper_spheres(PARAMETERS, margin_m=cfg.margin_m) if s.link == "body"]
    bumpers = VirtualBumpers(hm, BumperConfig(stiffness_n_per_m=cfg.stiffness_n_per_m), spheres=spheres)
    touching = 0
    for _ in range(40):
        xyz = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(0.08, 0.16)])
        from stack.walk.bumpers import rotation_from_vector

        body = BodyPose.from_rotation(xyz, rotation_from_vector(rng.uniform(-0.2, 0.2, 3)))
        force, torque = guard.wrench(body)
        ref = bumpers.contact(body, Q_STAND)
        np.testing.assert_allclose(force, ref.force_in_world_n, atol=1e-9)
        np.testing.assert_allclose(torque, ref.torque_in_world_nm, atol=1e-9)
        touching += bool(ref.force_in_world_n.any())
    assert 5 <= touching <= 35  # both touching and clear poses were checked
