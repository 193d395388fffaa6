"""The step execution's feedback controllers (thesis §3.4.1, appendices B-E): body controllers I and
II (fig. C.1), the global flight-foot controller and its z rule, virtual bumpers and reachability."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from stack.dog.backend import JointCommand, roll_pitch_yaw
from stack.dog.fake_backend import FakeBackendConfig, FakeQuadrupedBackend
from stack.dog.kinematics import foot_positions_in_body, joint_angles_for_feet, leg_ik, standing_body_height_m
from stack.dog.model import LINK_NAMES, PARAMETERS, BodyPose
from stack.errors import InvalidInputError
from stack.terrain import heightmap_from_arrays
from stack.walk.body_controller import (
    BodyControllerConfig,
    BodyControllerI,
    BodyControllerII,
    NullBodyController,
    interpolate_poses,
    make_body_controller,
)
from stack.walk.bumpers import (
    BumperConfig,
    BumperSphere,
    VirtualBumpers,
    default_bumper_spheres,
    flight_blend_weight,
    flight_body_for_foot,
    link_frames_in_body,
)
from stack.walk.flight_controller import FlightFootConfig, FlightFootController

Q_STAND = PARAMETERS.standing_joint_angles()
H_STAND = standing_body_height_m()
FEET_STAND_IN_BODY = foot_positions_in_body(Q_STAND)
IDENTITY = BodyPose.identity()


def standing_pose(dx: float = 0.0, dy: float = 0.0, dz: float = 0.0, roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> BodyPose:
    return BodyPose.from_rpy([dx, dy, H_STAND + dz], roll, pitch, yaw)


def pairwise_distances(points: np.ndarray) -> np.ndarray:
    return np.array([np.linalg.norm(points[i] - points[j]) for i, j in itertools.combinations(range(len(points)), 2)])


def rotation_angle(a: BodyPose, b: BodyPose) -> float:
    R = a.rotation.T @ b.rotation
    return math.acos(min(1.0, max(-1.0, (np.trace(R) - 1.0) / 2.0)))


def fit_rigid(points_in_body: np.ndarray, points_in_world: np.ndarray) -> BodyPose:
    """The body pose that best maps body-relative points onto fixed world points (Kabsch): the
    pose a body with these commanded feet takes when the feet cannot move."""
    cb, cw = points_in_body.mean(axis=0), points_in_world.mean(axis=0)
    H = (points_in_body - cb).T @ (points_in_world - cw)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return BodyPose.from_rotation(cw - R @ cb, R)


# =========================================================================== poses
def test_interpolate_poses_lerps_positions_and_slerps_rotations():
    a = standing_pose(yaw=0.1)
    b = standing_pose(dx=0.02, dz=-0.01, yaw=0.5)
    mid = interpolate_poses(a, b, 0.25)
    np.testing.assert_allclose(mid.position_in_world, a.position_in_world + 0.25 * (b.position_in_world - a.position_in_world))
    np.testing.assert_allclose(roll_pitch_yaw(mid.rotation), [0.0, 0.0, 0.2], atol=1e-12)
    np.testing.assert_allclose(interpolate_poses(a, b, 1.0).rotation, b.rotation, atol=1e-12)
    np.testing.assert_allclose(interpolate_poses(a, b, 0.0).rotation, a.rotation, atol=1e-12)


# =========================================================================== body controllers
def fig_c1_update(controller, gain_error_pose: BodyPose) -> tuple[np.ndarray, np.ndarray]:
    """One update with the feet under the standing pose, the body at ``gain_error_pose`` and the
    desired body level at the standing pose: the corrected feet before and after."""
    controller.update(desired_body=standing_pose(), measured_body=gain_error_pose, measured_joint_angles_rad=Q_STAND,
                      stance_mask=np.ones(4, dtype=bool), dt_s=0.01)
    return FEET_STAND_IN_BODY, controller.apply(FEET_STAND_IN_BODY)


def test_fig_c1_controller_i_changes_the_distances_between_the_feet_and_ii_keeps_them():
    measured = standing_pose(dx=0.01, dy=-0.005, yaw=0.3)  # an orientation error (fig. C.1)
    before, after_i = fig_c1_update(BodyControllerI(gain=0.3), measured)
    d0 = pairwise_distances(before)
    d_i = pairwise_distances(after_i)
    # Controller I: the feet are pulled along chords, not arcs: every distance shrinks (internal forces).
    assert np.all(d_i < d0 - 1e-3)
    # Exactly: each foot-to-foot vector d becomes (1 - k) d + k Rz(0.3) d (the feet are level).
    k, theta = 0.3, 0.3
    np.testing.assert_allclose(d_i, d0 * math.sqrt(1.0 - 2.0 * k * (1.0 - k) * (1.0 - math.cos(theta))), rtol=1e-12)
    # Controller II: the update is the picture of an intermediate rigid pose: distances kept.
    _, after_ii = fig_c1_update(BodyControllerII(gain=0.3), measured)
    np.testing.assert_allclose(pairwise_distances(after_ii), d0, atol=1e-12)
    # ... and it is the measured body slerped 30 % of the way: the yaw error drops by exactly 30 %.
    implied = fit_rigid(after_ii, measured.to_world(before))
    np.testing.assert_allclose(roll_pitch_yaw(implied.rotation)[2], 0.3 * 0.7, atol=1e-9)
    # The thesis' remark: with the full correction (k = 1) controller I has no internal forces either.
    _, after_full = fig_c1_update(BodyControllerI(gain=1.0, max_offset_m=0.2), measured)  # (6 cm corrections: no clip)
    np.testing.assert_allclose(pairwise_distances(after_full), d0, atol=1e-12)


@pytest.mark.parametrize("kind", ["I", "II"])
def test_body_controllers_converge_in_a_kinematic_loop_with_slipped_feet(kind):
    """The footholds slipped (turned 0.08 rad and shifted); with the feet fixed, the body takes the
    best-fit rigid pose of the commanded feet. Both controllers bring the body to its desired
    pose; only controller I strains the feet (a non-rigid command) on the way."""
    desired = standing_pose(dz=-0.005)
    planned = desired.to_world(FEET_STAND_IN_BODY)
    slip = BodyPose.from_rpy([0.012, -0.008, 0.0], 0.0, 0.0, 0.08)
    actual = slip.to_world(planned)
    x_nominal = desired.to_body(planned)
    controller = make_body_controller(BodyControllerConfig(kind=kind, gain=0.05))
    strain = []
    for _ in range(300):
        x_cmd = controller.apply(x_nominal)
        q = joint_angles_for_feet(IDENTITY, x_cmd)
        measured = fit_rigid(x_cmd, actual)
        strain.append(np.max(np.abs(pairwise_distances(x_cmd) - pairwise_distances(actual))))
        controller.update(desired_body=desired, measured_body=measured, measured_joint_angles_rad=q,
                          stance_mask=np.ones(4, dtype=bool), dt_s=0.01)
    assert np.linalg.norm(measured.position_in_world - desired.position_in_world) < 2e-4
    assert rotation_angle(measured, desired) < 1e-3
    if kind == "II":
        assert max(strain) < 1e-9
    else:
        assert max(strain) > 1e-4


@pytest.mark.parametrize("kind", ["I", "II"])
def test_body_controllers_move_the_fake_backend_body_to_the_desired_position(kind):
    backend = FakeQuadrupedBackend(FakeBackendConfig(body_mode="feet"))
    state = backend.reset(body=standing_pose(dx=0.012, dy=-0.007))  # the feet pin where they land
    desired = standing_pose(dz=-0.006)
    x_nominal = FEET_STAND_IN_BODY  # the plan: feet under the standing pose at the origin
    controller = make_body_controller(BodyControllerConfig(kind=kind, gain=0.05))
    start_error = np.linalg.norm(state.body.position_in_world - desired.position_in_world)
    for _ in range(300):
        q = joint_angles_for_feet(IDENTITY, controller.apply(x_nominal))
        state = backend.step(JointCommand(joint_angles_rad=q))
        controller.update(desired_body=desired, measured_body=state.body, measured_joint_angles_rad=state.joint_angles_rad,
                          stance_mask=state.foot_contacts, dt_s=0.01)
    assert start_error > 0.014
    assert state.foot_contacts.all()
    assert np.linalg.norm(state.body.position_in_world - desired.position_in_world) < 5e-4


@pytest.mark.parametrize("cls", [BodyControllerI, BodyControllerII])
def test_flight_foot_integrator_decays_to_zero_while_stance_feet_keep_integrating(cls):
    controller = cls(gain=0.05, flight_decay_time_s=0.1)
    measured = standing_pose(dx=0.01, yaw=0.05)
    kw = dict(desired_body=standing_pose(), measured_body=measured, measured_joint_angles_rad=Q_STAND, dt_s=0.01)
    for _ in range(10):
        controller.update(stance_mask=np.ones(4, dtype=bool), **kw)
    start = controller.offsets_in_body
    assert np.all(np.linalg.norm(start, axis=1) > 1e-3)
    flight = np.array([False, True, True, True])
    for _ in range(50):  # 0.5 s of flight for FL
        controller.update(stance_mask=flight, **kw)
    end = controller.offsets_in_body
    np.testing.assert_allclose(end[0], start[0] * math.exp(-0.5 / 0.1), rtol=1e-9, atol=1e-15)
    assert np.linalg.norm(end[0]) < 0.01 * np.linalg.norm(start[0])
    assert np.all(np.linalg.norm(end[1:] - start[1:], axis=1) > 1e-3)  # the stance feet went on integrating


def test_null_controller_factory_and_input_checks():
    null = make_body_controller("none")
    assert isinstance(null, NullBodyController)
    null.update(desired_body=standing_pose(), measured_body=standing_pose(yaw=0.2), measured_joint_angles_rad=Q_STAND,
                stance_mask=np.ones(4, dtype=bool))
    np.testing.assert_array_equal(null.apply(FEET_STAND_IN_BODY), FEET_STAND_IN_BODY)
    assert isinstance(make_body_controller("I"), BodyControllerI)
    assert isinstance(make_body_controller(), BodyControllerII)
    tuned = make_body_controller("I", gain=0.1, max_offset_m=0.02)
    assert isinstance(tuned, BodyControllerI) and tuned.config.gain == 0.1 and tuned.config.max_offset_m == 0.02
    with pytest.raises(InvalidInputError):
        make_body_controller("III")
    with pytest.raises(InvalidInputError):
        BodyControllerII(gain=0.0)
    with pytest.raises(InvalidInputError):
        BodyControllerI().update(desired_body=standing_pose(), measured_body=standing_pose(), measured_joint_angles_rad=Q_STAND,
                                 stance_mask=[True, True, True], dt_s=0.01)
    with pytest.raises(InvalidInputError):
        BodyControllerI().update(desired_body=standing_pose(), measured_body=standing_pose(), measured_joint_angles_rad=Q_STAND,
                                 stance_mask=np.ones(4, dtype=bool), dt_s=0.0)
    with pytest.raises(InvalidInputError):
        BodyControllerI().apply(np.zeros((3, 3)))


def test_integrators_are_clipped_to_the_maximum_offset():
    controller = BodyControllerI(gain=1.0, max_offset_m=0.01)
    controller.update(desired_body=standing_pose(), measured_body=standing_pose(dx=0.05), measured_joint_angles_rad=Q_STAND,
                      stance_mask=np.ones(4, dtype=bool))
    np.testing.assert_allclose(np.linalg.norm(controller.offsets_in_body, axis=1), 0.01)


# =========================================================================== flight-foot controller
FLIGHT_TARGET = standing_pose().to_world(FEET_STAND_IN_BODY[0]) + [0.02, 0.0, 0.03]  # FL, 3 cm up


def test_flight_foot_controller_removes_a_steady_body_offset():
    desired = standing_pose()
    measured = standing_pose(dx=0.012, dy=-0.009, dz=-0.004, yaw=0.06)  # a body that is off and sags
    controller = FlightFootController(gain=0.05)

    def foot_in_world() -> np.ndarray:  # where servoing to x' puts the foot
        return measured.to_world(controller.foot_target_in_body(desired, FLIGHT_TARGET))

    assert np.linalg.norm(foot_in_world() - FLIGHT_TARGET) > 0.009
    for _ in range(300):
        controller.update(desired_body=desired, measured_body=measured, desired_foot_in_world=FLIGHT_TARGET)
    np.testing.assert_allclose(foot_in_world(), FLIGHT_TARGET, atol=1e-5)
    assert not controller.last_z_suppressed
    controller.reset()
    np.testing.assert_array_equal(controller.offset_in_body, np.zeros(3))
    # with another term in the command (a decaying body-controller offset), the error is that of
    # what was commanded: the integrator absorbs the extra term too
    extra = np.array([0.004, -0.003, -0.002])  # (it lowers the foot: the integrator may raise it back; the reverse meets the z rule)
    for _ in range(300):
        commanded = controller.foot_target_in_body(desired, FLIGHT_TARGET) + extra
        controller.update(desired_body=desired, measured_body=measured, desired_foot_in_world=FLIGHT_TARGET,
                          commanded_foot_in_body=commanded)
    np.testing.assert_allclose(measured.to_world(controller.foot_target_in_body(desired, FLIGHT_TARGET) + extra),
                               FLIGHT_TARGET, atol=1e-5)


def run_blocked_foot(controller: FlightFootController, ticks: int) -> tuple[float, np.ndarray]:
    """A target 2 mm underground: the foot stops on the ground and the shortfall lifts the body."""
    desired = standing_pose()
    ground = PARAMETERS.foot_radius_m  # lowest foot-centre height on flat ground
    target = FLIGHT_TARGET.copy()
    target[2] = ground - 0.002
    lift = 0.0
    for _ in range(ticks):
        commanded = desired.to_world(controller.foot_target_in_body(desired, target))
        lift = max(0.0, ground - commanded[2])
        measured = standing_pose(dz=lift)
        controller.update(desired_body=desired, measured_body=measured, desired_foot_in_world=target)
    return lift, controller.offset_in_body


def test_z_rule_prevents_wind_up_for_an_underground_target():
    lift, offset = run_blocked_foot(FlightFootController(gain=0.05, z_rule=False), 300)
    assert offset[2] < -0.02 and lift > 0.02  # wound up: the foot is driven down and the body lifted more and more
    lift, offset = run_blocked_foot(FlightFootController(gain=0.05, z_rule=True), 300)
    assert np.linalg.norm(offset) < 1e-12
    assert lift == pytest.approx(0.002)


def test_z_rule_lets_a_positive_z_error_integrate_and_a_raised_integrator_unwind():
    desired = standing_pose()
    controller = FlightFootController(gain=0.05)
    for _ in range(300):  # the body sags 3 mm: the foot would be low -> the integrator raises it
        controller.update(desired_body=desired, measured_body=standing_pose(dz=-0.003), desired_foot_in_world=FLIGHT_TARGET)
        assert not controller.last_z_suppressed
    assert controller.offset_in_body[2] == pytest.approx(0.003, abs=1e-6)
    for _ in range(300):  # now the body is 2 mm high: lowering is allowed only while it shrinks the integrator
        controller.update(desired_body=desired, measured_body=standing_pose(dz=0.002), desired_foot_in_world=FLIGHT_TARGET)
    z = controller.offset_in_body[2]
    assert -0.05 * 0.002 <= z < 1e-4  # unwound to (about) zero, not below
    assert controller.last_z_suppressed


def test_z_rule_judges_lowering_in_world_axes_of_the_measured_body():
    """With a rolled body, body-frame z is not world z: from a zero integrator no update may lower
    the commanded foot in the world, while some updates would without the rule."""
    desired = standing_pose()
    measured = standing_pose(dz=0.003, roll=0.3, pitch=-0.1)
    rng = np.random.default_rng(5)
    lowered_without_rule = 0
    for _ in range(20):
        target = FLIGHT_TARGET + rng.uniform(-0.03, 0.03, 3)
        for rule in (True, False):
            controller = FlightFootController(gain=0.5, z_rule=rule)
            controller.update(desired_body=desired, measured_body=measured, desired_foot_in_world=target)
            world_z = float(measured.rotation[2] @ controller.offset_in_body)  # how the commanded foot moved
            if rule:
                assert world_z >= -1e-15
            else:
                lowered_without_rule += world_z < -1e-4
    assert lowered_without_rule >= 5


def test_flight_foot_config_checks():
    with pytest.raises(InvalidInputError):
        FlightFootConfig(gain=1.5)
    with pytest.raises(InvalidInputError):
        FlightFootController(max_offset_m=-1.0)
    with pytest.raises(InvalidInputError):
        FlightFootController().update(desired_body=standing_pose(), measured_body=standing_pose(), desired_foot_in_world=[0.0, 0.0])


# =========================================================================== bumpers
def flat(height_m: float = 0.0, *, res: float = 0.005):
    return heightmap_from_arrays(np.full((121, 121), height_m), res, (-0.3, -0.3))


def block_terrain(x_range, y_range, height_m, *, res: float = 0.002):
    xs = np.arange(-0.3, 0.3 + 1e-9, res)
    X, Y = np.meshgrid(xs, xs)
    H = np.where((X >= x_range[0]) & (X <= x_range[1]) & (Y >= y_range[0]) & (Y <= y_range[1]), height_m, 0.0)
    return heightmap_from_arrays(H, res, (-0.3, -0.3))


def test_closed_form_link_frames_equal_pinocchio():
    from stack.dog.kinematics import default_kinematics

    kin = default_kinematics()
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(PARAMETERS.lower_limits(), PARAMETERS.upper_limits())
        body = BodyPose.from_rpy(rng.normal(size=3) * 0.1, *rng.normal(size=3) * 0.3)
        placements = kin.link_placements_in_world(body, q)
        positions, rotations = link_frames_in_body(q)
        for i, name in enumerate(LINK_NAMES):
            np.testing.assert_allclose(body.to_world(positions[i]), placements[name][0], atol=1e-12)
            np.testing.assert_allclose(body.rotation @ rotations[i], placements[name][1], atol=1e-12)


@pytest.mark.parametrize("query", ["grid", "fcl"])
def test_no_force_when_standing_clear_of_flat_ground(query):
    bumpers = VirtualBumpers(flat(), BumperConfig(query=query))
    assert len(bumpers.spheres) == 14
    body = standing_pose()
    for _ in range(3):
        result = bumpers.body_correction(body, joint_angles_rad=Q_STAND)
    assert not result.contact.in_collision.any()
    np.testing.assert_array_equal(result.force_in_world_n, np.zeros(3))
    np.testing.assert_array_equal(result.torque_in_world_nm, np.zeros(3))
    assert result.reachable.all() and result.correction_z_m == 0.0
    np.testing.assert_array_equal(result.body_target.as_array(), body.as_array())
    np.testing.assert_allclose(result.feet_in_body, FEET_STAND_IN_BODY, atol=1e-12)
    clearance = bumpers.sphere_centers_in_world(body, Q_STAND)[:, 2] - bumpers.radii_m
    assert clearance.min() > 0.03


@pytest.mark.parametrize("query", ["grid", "fcl"])
def test_sphere_penetration_over_flat_ground_matches_the_closed_form(query):
    ground = 0.04
    sphere = BumperSphere(link="body", offset_in_link=np.zeros(3), radius_m=0.02)
    bumpers = VirtualBumpers(flat(ground), BumperConfig(query=query), spheres=[sphere])
    for height in (0.07, 0.0601, 0.055, 0.045, 0.041, 0.035):  # clear ... centre below the surface
        body = BodyPose.from_rpy([0.013, -0.021, height], 0.0, 0.0, 0.3)
        contact = bumpers.contact(body, Q_STAND)
        expected = max(0.0, 0.02 - (height - ground))
        assert contact.penetration_m[0] == pytest.approx(expected, abs=1e-12)
        if expected > 0:
            np.testing.assert_allclose(contact.normal_in_world[0], [0.0, 0.0, 1.0], atol=1e-12)
            np.testing.assert_allclose(contact.force_in_world_n, [0.0, 0.0, 1000.0 * expected], atol=1e-9)
        else:
            np.testing.assert_array_equal(contact.force_in_world_n, np.zeros(3))


def test_fcl_and_grid_backends_agree_on_a_block():
    hm = block_terrain((0.0, 0.06), (0.0, 0.08), 0.05, res=0.005)
    rng = np.random.default_rng(7)
    spheres = [BumperSphere(link="body", offset_in_link=rng.uniform([-0.02, -0.02, -0.06], [0.08, 0.1, -0.02]), radius_m=0.015)
               for _ in range(40)]
    grid = VirtualBumpers(hm, BumperConfig(query="grid"), spheres=spheres)
    fcl_ = VirtualBumpers(hm, BumperConfig(query="fcl"), spheres=spheres)
    body = BodyPose.from_rpy([0.0, 0.0, 0.085])
    a, b = grid.contact(body, Q_STAND), fcl_.contact(body, Q_STAND)
    assert 5 < a.in_collision.sum() < 35
    np.testing.assert_allclose(a.penetration_m, b.penetration_m, atol=1e-9)
    np.testing.assert_allclose(a.sphere_forces_in_world_n, b.sphere_forces_in_world_n, atol=1e-6)


# The FL knee stands at (0.038, 0.064, 0.108) m: a block under it (not under the foot or the body).
KNEE_BLOCK = dict(x_range=(0.02, 0.054), y_range=(0.046, 0.09), height_m=0.0956)


def knee_sphere() -> BumperSphere:
    return next(s for s in default_bumper_spheres() if s.name == "FL_knee")


def test_knee_in_a_block_lifts_and_turns_the_body_target_away():
    bumpers = VirtualBumpers(block_terrain(**KNEE_BLOCK), spheres=[knee_sphere()])
    target = standing_pose()
    result = bumpers.body_correction(target, joint_angles_rad=Q_STAND)
    depth = result.contact.penetration_m[0]
    assert depth == pytest.approx(PARAMETERS.upper_leg_capsule_radius_m + 0.005 - (0.1076 - 0.0956), abs=3e-4)
    np.testing.assert_allclose(result.contact.normal_in_world[0], [0.0, 0.0, 1.0], atol=1e-9)
    force, torque = result.force_in_world_n, result.torque_in_world_nm
    assert force[2] == pytest.approx(1000.0 * depth)
    assert torque[0] > 0.0 and torque[1] < 0.0  # front-left pushed up: roll left side up, pitch nose up
    corrected = result.body_target
    assert corrected.position_in_world[2] > target.position_in_world[2]
    np.testing.assert_allclose(corrected.position_in_world[:2], target.position_in_world[:2])  # z only
    roll, pitch, _ = roll_pitch_yaw(corrected.rotation)
    assert roll > 0.0 and pitch < 0.0


def test_bumpers_push_the_flight_knee_out_of_the_block_and_release_when_clear():
    bumpers = VirtualBumpers(block_terrain(**KNEE_BLOCK), spheres=[knee_sphere()])
    target = standing_pose()
    feet = target.to_world(FEET_STAND_IN_BODY)
    stance = np.array([False, True, True, True])  # FL in flight: its leg moves with the body
    depths = []
    for _ in range(60):
        result = bumpers.body_correction(target, feet_in_world=feet, stance_mask=stance, flight_phase_fraction=0.2)
        depths.append(result.contact.penetration_m[0])
    assert depths[0] > 0.003 and depths[-1] < 0.3 * depths[0]
    assert np.all(np.diff(depths) <= 1e-12)
    # the flight foot moved with the body target (appendix E); the stance feet stayed put
    corrected = result.body_target
    np.testing.assert_allclose(result.feet_in_body[0], target.to_body(feet[0]), atol=1e-12)  # unmodified coordinates
    assert np.linalg.norm(corrected.to_world(result.feet_in_body[0]) - feet[0]) > 1e-3
    np.testing.assert_allclose(corrected.to_world(result.feet_in_body[1:]), feet[1:], atol=1e-12)
    # touch-down: the blended coordinates put the foot on its world target
    landing = bumpers.body_correction(target, feet_in_world=feet, stance_mask=stance, flight_phase_fraction=1.0)
    np.testing.assert_allclose(landing.body_target.to_world(landing.feet_in_body[0]), feet[0], atol=1e-12)
    # clear of the block, the correction relaxes back to the plan
    free = VirtualBumpers(flat(), spheres=[knee_sphere()])
    free._z_m, free._rotvec = bumpers.correction_z_m, bumpers.correction_rotation_in_world_rad
    z0 = free.correction_z_m
    for _ in range(100):
        free.body_correction(target, feet_in_world=feet, stance_mask=stance)
    assert 0.0 < free.correction_z_m == pytest.approx(z0 * math.exp(-1.0), rel=1e-9)


def test_flight_blend_weight_and_pose():
    a, b = standing_pose(), standing_pose(dz=0.01, roll=0.1)
    assert flight_blend_weight(0.5, 0.75) == 0.0 and flight_blend_weight(1.0, 0.75) == 1.0
    assert flight_blend_weight(0.875, 0.75) == pytest.approx(0.5)
    np.testing.assert_array_equal(flight_body_for_foot(a, b, 0.3).as_array(), a.as_array())
    np.testing.assert_allclose(flight_body_for_foot(a, b, 1.2).as_array(), b.as_array(), atol=1e-12)
    w = [flight_blend_weight(p) for p in np.linspace(0.7, 1.0, 31)]
    assert np.all(np.diff(w) >= 0.0)
    with pytest.raises(InvalidInputError):
        flight_blend_weight(0.5, 1.0)


def test_reachability_forces_pull_the_body_down_towards_out_of_reach_footholds():
    bumpers = VirtualBumpers(flat())
    feet = standing_pose().to_world(FEET_STAND_IN_BODY)
    target = standing_pose(dz=0.06)  # the legs cannot reach the ground from here
    first = bumpers.body_correction(target, feet_in_world=feet)
    assert not first.reachable.any()
    forces = first.reach_forces_in_world_n
    for i in range(4):
        direction = forces[i] / np.linalg.norm(forces[i])
        reach_point = feet[i] - forces[i] / 1000.0
        assert leg_ik(i, target.to_body(reach_point)).reachable  # the force starts at a reachable point ...
        margin = bumpers.config.reach_margin_m
        assert leg_ik(i, target.to_body(reach_point + (margin - 0.001) * direction)).reachable
        assert not leg_ik(i, target.to_body(reach_point + (margin + 0.001) * direction)).reachable  # ... the reach margin inside the edge
        np.testing.assert_allclose(direction, [0.0, 0.0, -1.0], atol=1e-9)  # straight down, towards the footholds
    assert first.force_in_world_n[2] < 0.0
    np.testing.assert_allclose(first.torque_in_world_nm, 0.0, atol=1e-9)  # symmetric stance, no turn
    for _ in range(200):
        result = bumpers.body_correction(target, feet_in_world=feet)
    assert result.reachable.all()
    assert result.body_target.position_in_world[2] < target.position_in_world[2] - 0.01
    q, reached, ok = bumpers.solve_legs(result.feet_in_body)
    assert ok.all() and np.all(np.isfinite(q))


def test_closest_reachable_position_when_a_joint_limit_ends_the_reach():
    """FL target 15 cm out to the left: within the stretched leg's length, but beyond the hip roll
    limit; the search along the line from the standing foot finds the limit's edge."""
    bumpers = VirtualBumpers(flat())
    feet = FEET_STAND_IN_BODY.copy()
    feet[0] = PARAMETERS.leg("FL").position_hip_roll_in_body + [0.0, 0.15, -0.07]
    assert leg_ik(0, feet[0]).reason_names() == "hip roll limit"
    q, reach, ok = bumpers.solve_legs(feet)
    assert ok.tolist() == [False, True, True, True]
    np.testing.assert_allclose(reach[1:], feet[1:])
    assert np.all(np.isfinite(q))
    np.testing.assert_allclose(foot_positions_in_body(q)[1:], feet[1:], atol=1e-9)
    direction = (feet[0] - reach[0]) / np.linalg.norm(feet[0] - reach[0])
    margin = bumpers.config.reach_margin_m
    assert leg_ik(0, reach[0]).reachable and leg_ik(0, reach[0] + (margin - 0.001) * direction).reachable
    assert not leg_ik(0, reach[0] + (margin + 0.001) * direction).reachable
    # the unreachable foot's joint angles put it at its closest reachable position on that line
    placed = foot_positions_in_body(q)[0]
    assert np.linalg.norm(placed - (reach[0] + margin * direction)) < 1e-3


def test_bumper_input_checks():
    with pytest.raises(InvalidInputError):
        BumperConfig(query="bullet")
    with pytest.raises(InvalidInputError):
        BumperSphere(link="tail", offset_in_link=np.zeros(3), radius_m=0.01)
    with pytest.raises(InvalidInputError):
        VirtualBumpers(np.zeros((3, 3)))
    bumpers = VirtualBumpers(flat())
    with pytest.raises(InvalidInputError):
        bumpers.body_correction(standing_pose())
    with pytest.raises(InvalidInputError):
        bumpers.body_correction(standing_pose(), joint_angles_rad=Q_STAND, feet_in_world=np.zeros((4, 3)))


def test_compiled_bumper_tick_equals_the_numpy_path():
    """The compiled common case of ``body_correction`` (and of ``solve_legs``) against the numpy
    path, tick by tick over a sequence of targets on rough ground (spheres in and out of the
    terrain, flight and stance feet, the leaky correction carried over): bit for bit where numpy
    rounds in the orders of :mod:`stack._blas_order` (the project's machine), else to 1e-12."""
    from stack._blas_order import numpy_orders_match

    exact = numpy_orders_match()

    def same(a, b, atol=1e-12):
        if exact:
            np.testing.assert_array_equal(a, b)
        else:
            np.testing.assert_allclose(a, b, atol=atol)
    rng = np.random.default_rng(11)
    xs = np.arange(-0.3, 0.3 + 1e-9, 0.005)
    X_, Y_ = np.meshgrid(xs, xs)
    H = 0.03 * np.sin(25.0 * X_) * np.cos(19.0 * Y_) + 0.02 * rng.random(X_.shape)
    hm = heightmap_from_arrays(H, 0.005, (-0.3, -0.3))
    fast, ref = VirtualBumpers(hm), VirtualBumpers(hm)
    feet_w = standing_pose().to_world(FEET_STAND_IN_BODY)
    compiled = []
    original = fast._body_correction_compiled
    fast._body_correction_compiled = lambda *args: compiled.append(original(*args)) or compiled[-1]
    hits = 0
    for k in range(400):
        target = standing_pose(dx=0.02 * math.sin(0.05 * k), dy=0.01 * math.cos(0.07 * k), dz=-0.05 + 0.03 * math.sin(0.031 * k),
                               roll=0.1 * math.sin(0.04 * k), pitch=0.1 * math.cos(0.05 * k), yaw=0.05)
        stance = np.ones(4, dtype=bool)
        if k % 3:
            stance[k % 4] = False
        fraction = (k % 50) / 49.0
        feet = feet_w + rng.normal(scale=0.01, size=(4, 3))
        a = fast.body_correction(target, feet_in_world=feet, stance_mask=stance, flight_phase_fraction=fraction)
        blend = flight_blend_weight(fraction, ref.config.flight_blend_start)
        b = ref._body_correction_numpy(target, np.asarray(feet, dtype=np.float64), stance, blend, 0.01)
        hits += int(b.contact.in_collision.any())
        same(a.feet_in_body, b.feet_in_body)
        same(a.body_target.as_array(), b.body_target.as_array())
        same(a.body_target.rotation, b.body_target.rotation)
        same(a.contact.centers_in_world, b.contact.centers_in_world)
        same(a.contact.penetration_m, b.contact.penetration_m)
        same(a.contact.normal_in_world, b.contact.normal_in_world)
        same(a.force_in_world_n, b.force_in_world_n)
        same(a.torque_in_world_nm, b.torque_in_world_nm)
        same(a.reach_forces_in_world_n, b.reach_forces_in_world_n)
        assert a.reachable.tolist() == b.reachable.tolist()
        same(a.correction_z_m, b.correction_z_m)
        same(a.correction_rotation_in_world_rad, b.correction_rotation_in_world_rad)
        ref._z_m, ref._rotvec = fast._z_m, fast._rotvec.copy()  # same state into the next tick
        x = a.feet_in_body + rng.normal(scale=0.005, size=(4, 3))
        q_fast, reach_fast, ok_fast = fast.solve_legs(x)
        q_ref, reach_ref, ok_ref = VirtualBumpers._solve_legs_numpy(fast, x)
        same(q_fast, q_ref)
        same(reach_fast, reach_ref)
        assert ok_fast.tolist() == ok_ref.tolist()
    assert hits > 50 and 100 < sum(r is not None for r in compiled) < 400  # both paths taken


def test_compiled_body_controller_ii_update_equals_the_numpy_update():
    """``BodyControllerII.update`` (compiled) against the numpy update of the base class: the
    integrators tick by tick, bit for bit where numpy rounds in :mod:`stack._blas_order`'s orders."""
    from stack._blas_order import numpy_orders_match

    exact = numpy_orders_match()
    rng = np.random.default_rng(8)
    fast, ref = BodyControllerII(), BodyControllerII()
    for k in range(300):
        desired = standing_pose(*rng.normal(scale=0.02, size=3), *rng.normal(scale=0.1, size=3))
        measured = standing_pose(*rng.normal(scale=0.02, size=3), *rng.normal(scale=0.1, size=3))
        if k % 7 == 0:
            measured = desired  # the slerp's near-identity branch
        q = Q_STAND + rng.normal(scale=0.05, size=12)
        stance = rng.random(4) < 0.8
        args = dict(desired_body=desired, measured_body=measured, measured_joint_angles_rad=q, stance_mask=stance, dt_s=0.01)
        fast.update(**args)
        ref._update_numpy(**args)
        if exact:
            np.testing.assert_array_equal(fast.offsets_in_body, ref.offsets_in_body)
        else:
            np.testing.assert_allclose(fast.offsets_in_body, ref.offsets_in_body, atol=1e-12)
    assert np.abs(fast.offsets_in_body).max() > 1e-3


def test_compiled_flight_foot_update_equals_the_numpy_update():
    """``FlightFootController.update`` (compiled) against its numpy reference, with and without a
    commanded target, the z rule acting and the clip: bit for bit where numpy rounds in
    :mod:`stack._blas_order`'s orders, else to 1e-12."""
    from stack._blas_order import numpy_orders_match

    exact = numpy_orders_match()
    rng = np.random.default_rng(9)
    fast, ref = FlightFootController(max_offset_m=0.01), FlightFootController(max_offset_m=0.01)
    suppressed = 0
    for k in range(400):
        desired = standing_pose(*rng.normal(scale=0.01, size=3), *rng.normal(scale=0.05, size=3))
        measured = standing_pose(*rng.normal(scale=0.01, size=3), *rng.normal(scale=0.05, size=3))
        X_d = desired.to_world(FEET_STAND_IN_BODY[0]) + rng.normal(scale=0.01, size=3)
        cmd = None if k % 3 == 0 else desired.to_body(X_d) + rng.normal(scale=0.005, size=3)
        args = dict(desired_body=desired, measured_body=measured, desired_foot_in_world=X_d, dt_s=0.01, commanded_foot_in_body=cmd)
        fast.update(**args)
        ref._update_numpy(**args)
        check = np.testing.assert_array_equal if exact else (lambda a, b: np.testing.assert_allclose(a, b, atol=1e-12))
        check(fast.offset_in_body, ref.offset_in_body)
        check(fast.last_error_in_world_m, ref.last_error_in_world_m)
        assert fast.last_z_suppressed == ref.last_z_suppressed
        suppressed += fast.last_z_suppressed
    assert 20 < suppressed < 380
