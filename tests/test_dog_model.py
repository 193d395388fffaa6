"""The LittleDog-like robot description (stack.dog.model) and urdf/littledog.urdf: the file matches
the parameter table, the table matches issue 5's published facts, the standing pose has the
described posture, and PyBullet and Pinocchio read the same robot (link frames, mass, inertia,
collision shapes) from the file."""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from stack._pybullet import pybullet as p
from stack.dog import kinematics as K
from stack.dog.model import (
    FOOT_FRAME_NAMES,
    JOINT_NAMES,
    LEG_NAMES,
    LINK_NAMES,
    PARAMETERS,
    URDF_PATH,
    BodyPose,
    DogParameters,
    Posture,
    leg_index,
    leg_joint_slice,
    quaternion_xyzw_from_rotation,
    rotation_from_quaternion_xyzw,
    rotation_from_rpy,
    urdf_xml,
)
from stack.errors import InvalidInputError

P = PARAMETERS


@pytest.fixture(scope="module")
def kin() -> K.DogKinematics:
    return K.DogKinematics()


@pytest.fixture(scope="module")
def bullet():
    """A PyBullet DIRECT client with the URDF loaded: ``(client, body, joint index by name, link index by name)``."""
    client = p.connect(p.DIRECT)
    body = p.loadURDF(str(URDF_PATH), flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
    joints, links = {}, {}
    for j in range(p.getNumJoints(body, physicsClientId=client)):
        info = p.getJointInfo(body, j, physicsClientId=client)
        joints[info[1].decode()] = j
        links[info[12].decode()] = j
    links[p.getBodyInfo(body, physicsClientId=client)[0].decode()] = -1
    yield client, body, joints, links
    p.disconnect(client)


def set_bullet_state(bullet, pose: BodyPose, q: np.ndarray) -> None:
    client, body, joints, _ = bullet
    p.resetBasePositionAndOrientation(body, pose.position_in_world.tolist(), pose.quaternion_xyzw.tolist(), physicsClientId=client)
    for name, angle in zip(JOINT_NAMES, q):
        p.resetJointState(body, joints[name], float(angle), physicsClientId=client)


def bullet_link_frame(bullet, link: str) -> tuple[np.ndarray, np.ndarray]:
    """World position and rotation of a link's URDF frame in PyBullet."""
    client, body, _, links = bullet
    j = links[link]
    if j == -1:  # the base pose is its inertial frame; the body's centre of mass is its origin here
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
    else:
        state = p.getLinkState(body, j, computeForwardKinematics=True, physicsClientId=client)
        pos, orn = state[4], state[5]
    return np.array(pos), np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)


def random_pose(rng: np.random.Generator) -> BodyPose:
    return BodyPose(position_in_world=rng.uniform(-1.0, 1.0, 3), quaternion_xyzw=rng.normal(size=4))


# ----------------------------------------------------------------------------- the file and the table
def test_committed_urdf_is_the_writer_output():
    assert URDF_PATH.read_text() == urdf_xml(), "regenerate: python -c 'from stack.dog.model import write_urdf; write_urdf()'"


def test_every_parameter_has_a_unit_and_a_source():
    rows = DogParameters.table()
    assert len(rows) == len(dataclasses.fields(DogParameters))
    for name, _, unit, source in rows:
        assert unit and len(source) > 10, name


def test_parameters_match_the_published_facts():
    """Issue 5 §1 (numbers quoted there) against the table and the file read by a third parser."""
    assert 2.7 <= P.total_mass_kg <= 3.0
    assert 1.8 <= P.body_mass_kg <= 2.2
    assert 0.19 <= P.leg_mass_kg <= 0.24
    root = ET.fromstring(URDF_PATH.read_text())
    joints = {j.get("name"): j for j in root.iter("joint")}
    for leg in LEG_NAMES:
        front, left = leg[0] == "F", leg[1] == "L"
        roll = joints[f"{leg}_hip_roll"]
        xyz = [float(v) for v in roll.find("origin").get("xyz").split()]
        assert xyz == pytest.approx([0.101 if front else -0.101, 0.036 if left else -0.036, 0.0], abs=0.001)
        pitch_y = float(joints[f"{leg}_hip_pitch"].find("origin").get("xyz").split()[1])
        assert (pitch_y > 0) == left and 0.02 <= abs(pitch_y) <= 0.035  # "about 0.03 m further out"
        knee_z = float(joints[f"{leg}_knee"].find("origin").get("xyz").split()[2])
        assert knee_z == pytest.approx(-0.075, abs=0.0005)
        foot = [float(v) for v in joints[f"{leg}_foot_fixed"].find("origin").get("xyz").split()]
        assert foot == pytest.approx([-0.0265 if front else 0.0265, 0.0, -0.0985], abs=1e-9)
        for kind, axis in (("hip_roll", "1 0 0"), ("hip_pitch", "0 1 0"), ("knee", "0 1 0")):
            assert joints[f"{leg}_{kind}"].find("axis").get("xyz") == axis
        limits = {kind: tuple(float(joints[f"{leg}_{kind}"].find("limit").get(k)) for k in ("lower", "upper"))
                  for kind in ("hip_roll", "hip_pitch", "knee")}
        assert limits["hip_roll"] == (-0.6, 0.6)
        assert limits["hip_pitch"] == ((-3.5, 2.4) if front else (-2.4, 3.5))
        assert limits["knee"] == ((-3.1, 1.0) if front else (-1.0, 3.1))
    spheres = [float(s.get("radius")) for s in root.iter("sphere")]
    assert spheres and all(r == 0.0103 for r in spheres)
    stand = P.standing_joint_angles().reshape(4, 3)
    assert stand.tolist() == [[0.1, 1.0, -1.55], [-0.1, 1.0, -1.55], [0.1, -1.0, 1.55], [-0.1, -1.0, 1.55]]
    assert P.kp().tolist()[:3] == [7.5, 7.5, 6.7] and P.kd().tolist()[:3] == [0.32, 0.32, 0.32]


def test_names_order_and_slices():
    assert JOINT_NAMES[:3] == ("FL_hip_roll", "FL_hip_pitch", "FL_knee") and len(JOINT_NAMES) == 12
    assert JOINT_NAMES[leg_joint_slice("HL")] == ("HL_hip_roll", "HL_hip_pitch", "HL_knee")
    assert leg_index("hr") == 3 and leg_index(1) == 1
    for bad in ("XX", 4, -1, True, 1.0):
        with pytest.raises(InvalidInputError):
            leg_index(bad)


@pytest.mark.parametrize("change", [
    {"upper_leg_length_m": -0.01},
    {"hip_roll_limits_rad": (0.6, -0.6)},
    {"stand_knee_rad": 3.5},
    {"torque_limit_nm": (3.0, 0.0, 1.0)},
    {"body_inertia_kg_m2": (0.001, 0.001, 0.01)},
    {"foot_radius_m": float("nan")},
    {"reflected_inertia_kg_m2": (1e-3, -1e-3, 0.0)},
])
def test_bad_parameters_are_rejected(change):
    with pytest.raises(InvalidInputError):
        DogParameters(**change)


# ----------------------------------------------------------------------------- the standing posture
def test_standing_pose_has_the_described_posture(kin):
    """Feet roughly under the hips and slightly outwards, front knees pointing backwards and hind
    knees forwards, body ~0.146 m above flat ground (Pinocchio's FK of the file)."""
    stand = P.standing_joint_angles()
    placements = kin.link_placements_in_world(BodyPose.identity(), stand)
    height = K.standing_body_height_m()
    assert height == pytest.approx(0.146, abs=0.002)
    feet = kin.foot_positions_in_body(stand)
    assert np.allclose(feet[:, 2], feet[0, 2], atol=1e-12)  # level body: all feet at one height
    for i, leg in enumerate(LEG_NAMES):
        g = P.leg(leg)
        hip = g.position_hip_roll_in_body
        foot = feet[i]
        knee = placements[f"{leg}_lower_leg"][0]
        assert abs(foot[0] - hip[0]) < 0.05  # under the hip (within 5 cm fore-aft)
        assert abs(foot[1]) > abs(hip[1])  # outwards of the roll joint
        # knee relative to the hip-pitch -> foot line, fore-aft: behind it on front legs, ahead on hind legs
        pitch = placements[f"{leg}_upper_leg"][0]
        t = (knee[2] - pitch[2]) / (foot[2] - pitch[2])
        line_x = pitch[0] + t * (foot[0] - pitch[0])
        assert (knee[0] < line_x - 0.02) if g.is_front else (knee[0] > line_x + 0.02)
        assert knee[2] < pitch[2] and knee[2] > foot[2]  # knee between hip and foot in height


def test_static_stance_torques_are_well_within_the_torque_limits(kin):
    """Holding the standing pose on four feet, or on three (a leg lifted), needs at most a third
    of the chosen torque limits."""
    stand = P.standing_joint_angles()
    limits = P.torque_limits()
    four = kin.static_stance_torques(BodyPose.identity(), stand)
    weight_share = kin.total_mass_kg * 9.81 / 4
    assert np.abs(four).max() > 0.01 * weight_share  # legs do carry load
    worst = np.abs(four)
    for lifted in range(4):
        stance = np.ones(4, dtype=bool)
        stance[lifted] = False
        worst = np.maximum(worst, np.abs(kin.static_stance_torques(BodyPose.identity(), stand, stance)))
    assert np.all(worst < limits / 3.0), (worst, limits)


def _pd_spectral_radius(kin, reflected: bool) -> float:
    """Spectral radius of the linearised, fixed-base joint PD loop at the PD rate with the
    published gains, integrated as PyBullet does (semi-implicit Euler, torque held per step)."""
    M = kin.mass_matrix(BodyPose.identity(), P.standing_joint_angles())[6:, 6:]
    if not reflected:
        M = M - np.diag(P.reflected_inertia())
    T = 1.0 / 500.0
    Mi = np.linalg.inv(M)
    Kp, Kd = np.diag(P.kp()), np.diag(P.kd())
    n = len(Kp)
    A = np.block([[np.eye(n) - T * T * Mi @ Kp, T * (np.eye(n) - T * Mi @ Kd)],
                  [-T * Mi @ Kp, np.eye(n) - T * Mi @ Kd]])
    return float(np.abs(np.linalg.eigvals(A)).max())


def test_published_pd_gains_need_the_reflected_motor_inertia(kin):
    """With the public model's link inertias alone, a 500 Hz PD with kd = 0.32 N m s/rad is
    unstable on a leg in the air; the reflected motor inertia of the table makes it stable. The
    linear analysis (Pinocchio) and a PyBullet simulation of the hanging robot agree."""
    assert _pd_spectral_radius(kin, reflected=True) < 1.0
    assert _pd_spectral_radius(kin, reflected=False) > 2.0

    def hang(reflected: bool) -> float:
        client = p.connect(p.DIRECT)
        try:
            p.setGravity(0, 0, -9.81, physicsClientId=client)
            p.setTimeStep(1.0 / 500.0, physicsClientId=client)
            body = p.loadURDF(str(URDF_PATH), [0, 0, 1], useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE,
                              physicsClientId=client)
            idx = {p.getJointInfo(body, j, physicsClientId=client)[1].decode(): j
                   for j in range(p.getNumJoints(body, physicsClientId=client))}
            js = [idx[n] for n in JOINT_NAMES]
            if reflected:  # the joint axis is a principal axis of the child link: add to that moment
                for k, j in enumerate(js):
                    diag = list(p.getDynamicsInfo(body, j, physicsClientId=client)[2])
                    diag[0 if k % 3 == 0 else 1] += P.reflected_inertia()[k]
                    p.changeDynamics(body, j, localInertiaDiagonal=diag, physicsClientId=client)
            target = P.standing_joint_angles()
            for k, j in enumerate(js):
                p.resetJointState(body, j, target[k] + 0.1, physicsClientId=client)
            p.setJointMotorControlArray(body, js, p.VELOCITY_CONTROL, forces=[0.0] * 12, physicsClientId=client)
            speeds = []
            for _ in range(500):
                states = p.getJointStates(body, js, physicsClientId=client)
                q = np.array([s[0] for s in states])
                dq = np.array([s[1] for s in states])
                tau = np.clip(P.kp() * (target - q) - P.kd() * dq, -P.torque_limits(), P.torque_limits())
                p.setJointMotorControlArray(body, js, p.TORQUE_CONTROL, forces=tau.tolist(), physicsClientId=client)
                p.stepSimulation(physicsClientId=client)
                speeds.append(np.abs(dq).max())
            return max(speeds[250:])  # joint speed in the second half second [rad/s]
        finally:
            p.disconnect(client)

    assert hang(reflected=True) < 0.05
    assert hang(reflected=False) > 5.0


# ----------------------------------------------------------------------------- PyBullet == Pinocchio
def test_pybullet_and_pinocchio_agree_on_every_link_frame(kin, bullet):
    _, _, joints, links = bullet
    assert set(joints) >= set(JOINT_NAMES) and set(links) == set(LINK_NAMES)
    rng = np.random.default_rng(5)
    lo, hi = P.lower_limits(), P.upper_limits()
    worst_p = worst_r = 0.0
    for _ in range(60):
        pose, q = random_pose(rng), rng.uniform(lo, hi)
        set_bullet_state(bullet, pose, q)
        pin_frames = kin.link_placements_in_world(pose, q)
        for link in LINK_NAMES:
            pos, rot = bullet_link_frame(bullet, link)
            worst_p = max(worst_p, np.linalg.norm(pos - pin_frames[link][0]))
            worst_r = max(worst_r, np.abs(rot - pin_frames[link][1]).max())
        feet = kin.foot_positions_in_world(pose, q)
        assert np.allclose(feet, [bullet_link_frame(bullet, f)[0] for f in FOOT_FRAME_NAMES], atol=1e-6)
    # PyBullet computes in single precision: ~1e-7 m at |base| <= 1 m
    assert worst_p < 1e-6 and worst_r < 2e-6, (worst_p, worst_r)


def test_pybullet_and_pinocchio_agree_on_mass_and_inertia(kin, bullet):
    client, body, _, links = bullet
    rng = np.random.default_rng(6)
    for _ in range(3):
        pose, q = random_pose(rng), rng.uniform(P.lower_limits(), P.upper_limits())
        set_bullet_state(bullet, pose, q)
        masses, coms, inertias = [], [], []
        for link, j in links.items():
            info = p.getDynamicsInfo(body, j, physicsClientId=client)
            if j == -1:
                com, orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
            else:
                state = p.getLinkState(body, j, computeForwardKinematics=True, physicsClientId=client)
                com, orn = state[0], state[1]
            R = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
            masses.append(info[0])
            coms.append(np.array(com))
            inertias.append(R @ np.diag(info[2]) @ R.T)
        m = np.array(masses)
        com = (m[:, None] * np.array(coms)).sum(0) / m.sum()
        inertia = sum(I + mi * (np.dot(c - com, c - com) * np.eye(3) - np.outer(c - com, c - com))
                      for I, mi, c in zip(inertias, m, coms))
        assert m.sum() == pytest.approx(kin.total_mass_kg, abs=1e-9) == pytest.approx(P.total_mass_kg, abs=1e-9)
        assert np.allclose(com, kin.center_of_mass_in_world(pose, q), atol=1e-6)
        assert np.allclose(inertia, kin.inertia_about_com_in_world(pose, q), atol=1e-8)


def test_pybullet_and_pinocchio_load_the_same_collision_shapes(kin, bullet):
    """Box body, capsule upper and lower legs, foot spheres: kinds, sizes and world placements."""
    client, body, _, links = bullet
    kinds = {p.GEOM_BOX: "box", p.GEOM_SPHERE: "sphere", p.GEOM_CAPSULE: "capsule"}
    shapes = kin.collision_shapes
    assert sorted(s.kind for s in shapes) == sorted(["box"] + ["capsule"] * 8 + ["sphere"] * 4)
    rng = np.random.default_rng(7)
    pose, q = random_pose(rng), rng.uniform(P.lower_limits(), P.upper_limits())
    set_bullet_state(bullet, pose, q)
    placements = kin.collision_placements_in_world(pose, q)
    for shape, (pos, rot) in zip(shapes, placements):
        j = links[shape.link]
        data = p.getCollisionShapeData(body, j, physicsClientId=client)
        assert len(data) == 1, shape.link
        _, _, geom, dims, _, local_pos, local_orn = data[0]
        assert kinds[geom] == shape.kind
        if shape.kind == "box":
            size = tuple(dims)
        elif shape.kind == "sphere":
            size = (dims[0],)
        else:  # PyBullet reports (length, radius)
            size = (dims[1], dims[0])
        assert size == pytest.approx(shape.size, abs=1e-9)
        if j == -1:
            com, orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
        else:
            state = p.getLinkState(body, j, computeForwardKinematics=True, physicsClientId=client)
            com, orn = state[0], state[1]  # PyBullet's local collision frame is relative to the inertial frame
        wpos, worn = p.multiplyTransforms(com, orn, local_pos, local_orn)
        wrot = np.array(p.getMatrixFromQuaternion(worn)).reshape(3, 3)
        assert np.allclose(wpos, pos, atol=1e-6), shape.link
        assert abs(abs(float(wrot[:, 2] @ rot[:, 2])) - 1.0) < 1e-6, shape.link  # same axis (capsules)
    lower = [s for s in shapes if s.link.endswith("lower_leg")]
    for s in lower:  # the shin capsule is thinner than the foot sphere and ends above its centre
        assert s.size[0] < P.foot_radius_m
        ends = s.position_in_link + np.outer([-0.5, 0.5], s.rotation_in_link[:, 2]) * s.size[1]
        foot = P.leg(s.link[:2]).position_foot_in_lower_leg
        lower_end = ends[np.argmin(ends[:, 2])]
        assert lower_end[2] > foot[2] + 0.015 and np.linalg.norm(lower_end - foot) == pytest.approx(P.lower_leg_capsule_foot_gap_m)


def test_pybullet_reads_the_limits_and_efforts(bullet):
    client, body, joints, _ = bullet
    lo, hi, eff = P.lower_limits(), P.upper_limits(), P.torque_limits()
    for k, name in enumerate(JOINT_NAMES):
        info = p.getJointInfo(body, joints[name], physicsClientId=client)
        assert info[2] == p.JOINT_REVOLUTE
        assert (info[8], info[9], info[10]) == pytest.approx((lo[k], hi[k], eff[k]))


# ----------------------------------------------------------------------------- poses
def test_rotation_helpers_match_pinocchio():
    rng = np.random.default_rng(8)
    for _ in range(20):
        rpy = rng.uniform(-1.5, 1.5, 3)
        R = rotation_from_rpy(*rpy)
        assert np.allclose(R, pin.rpy.rpyToMatrix(*rpy), atol=1e-12)
        quat = quaternion_xyzw_from_rotation(R)
        pq = pin.Quaternion(R)
        expected = np.array([pq.x, pq.y, pq.z, pq.w]) * (1 if pq.w >= 0 else -1)
        assert np.allclose(quat, expected, atol=1e-12)
        assert np.allclose(rotation_from_quaternion_xyzw(quat), R, atol=1e-12)
    for R in (np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])):  # w = 0 cases
        assert np.allclose(rotation_from_quaternion_xyzw(quaternion_xyzw_from_rotation(R)), R, atol=1e-12)


def test_body_pose_and_posture_round_trip():
    pose = BodyPose.from_rpy([0.1, -0.2, 0.15], 0.1, -0.2, 2.5)
    again = BodyPose.from_array(pose.as_array())
    assert np.allclose(again.rotation, pose.rotation) and np.allclose(again.position_in_world, pose.position_in_world)
    pts = np.random.default_rng(9).normal(size=(5, 3))
    assert np.allclose(pose.to_body(pose.to_world(pts)), pts)
    posture = Posture(body=pose, joint_angles=P.standing_joint_angles(), stance=[True, False, True, True])
    back = Posture.from_array(posture.as_array())
    assert back.stance.tolist() == [True, False, True, True]
    assert np.array_equal(back.joint_angles, posture.joint_angles)
    with pytest.raises(ValueError):
        posture.joint_angles[0] = 1.0  # read-only
    with pytest.raises(InvalidInputError):
        BodyPose(position_in_world=[0, 0, math.nan], quaternion_xyzw=[0, 0, 0, 1])
    with pytest.raises(InvalidInputError):
        BodyPose(position_in_world=[0, 0, 0], quaternion_xyzw=[0, 0, 0, 0])
    with pytest.raises(InvalidInputError):
        Posture(body=pose, joint_angles=np.zeros(11))
    with pytest.raises(InvalidInputError):
        Posture(body=pose, joint_angles=np.zeros(12), stance=[1, 0, 1])


def test_single_quaternion_fast_path_equals_the_batch_path():
    from stack.dog.model import rotation_from_quaternion_xyzw

    q = np.random.default_rng(8).normal(size=(100, 4))
    batch = rotation_from_quaternion_xyzw(q)
    single = np.stack([rotation_from_quaternion_xyzw(v) for v in q])
    assert np.allclose(batch, single, atol=1e-15)
    assert np.allclose(np.einsum("nij,nkj->nik", single, single), np.eye(3), atol=1e-12)  # orthonormal
    for bad in ([0.0, 0.0, 0.0, 0.0], [np.nan, 0.0, 0.0, 1.0], [np.inf, 0.0, 0.0, 1.0]):
        with pytest.raises(InvalidInputError, match="quaternion_xyzw"):
            rotation_from_quaternion_xyzw(bad)


def test_stance_forces_balance_gravity_and_follow_the_load_shares(kin):
    """Weighted static forces: they hold the whole robot (force and moment about the centre of
    mass), a zero share carries nothing, a smaller share carries less, booleans give the
    unweighted solution, and the joint rows match ``g - J^T f`` leg by leg."""
    body = BodyPose(position_in_world=[0.1, -0.05, 0.15], quaternion_xyzw=quaternion_xyzw_from_rotation(rotation_from_rpy(0.05, -0.08, 0.3)))
    q = P.standing_joint_angles() + 0.05 * np.sin(np.arange(12))
    weight = kin.total_mass_kg * 9.81
    com = kin.center_of_mass_in_world(body, q)
    feet = kin.foot_positions_in_world(body, q)
    for shares in ([1, 1, 1, 1], [1, 1, 1, 0.3], [0, 1, 1, 1], [1, 0.5, 0.2, 1]):
        f, tau = kin.stance_forces_and_torques(body, q, np.asarray(shares, dtype=float))
        assert np.allclose(f.sum(axis=0), [0.0, 0.0, weight], atol=1e-9)
        moment = np.cross(feet - com, f).sum(axis=0)
        assert np.allclose(moment, 0.0, atol=1e-9)
        assert np.all(f[np.asarray(shares) == 0] == 0.0)
        J = kin.foot_jacobians_in_world(body, q)
        g = kin.gravity_torques(body, q)
        assert np.allclose(tau, g[6:] - np.einsum("kij,ki->j", J[:, :, 6:], f), atol=1e-9)
    full, _ = kin.stance_forces_and_torques(body, q, np.ones(4))
    part, _ = kin.stance_forces_and_torques(body, q, [1, 1, 1, 0.3])
    assert part[3, 2] < full[3, 2]
    assert np.array_equal(kin.static_stance_torques(body, q, [True, True, False, True]),
                          kin.stance_forces_and_torques(body, q, [1.0, 1.0, 0.0, 1.0])[1])
    for bad in ([0, 0, 0, 0], [1, 1, 1, 1.5], [1, 1, -0.1, 1], [1, 1, 1], [np.nan, 1, 1, 1]):
        with pytest.raises(InvalidInputError, match="load_shares"):
            kin.stance_forces_and_torques(body, q, bad)


def test_compiled_statics_equal_pinocchio(kin):
    """The control loop's closed-form statics (stance forces, joint torques, centre of mass)
    against Pinocchio's gravity, frame Jacobians and centre of mass over random poses, joint
    angles and load shares (one share 0 in half of them); a model whose URDF is not the
    parameter table's keeps the Pinocchio path."""
    assert kin._statics is not None
    rng = np.random.default_rng(11)
    lo = np.concatenate([g.lower_limits for g in P.legs()])
    hi = np.concatenate([g.upper_limits for g in P.legs()])
    for n in range(300):
        body = BodyPose.from_rpy(rng.uniform(-0.6, 0.6, 3), *rng.uniform(-1.0, 1.0, 3))
        q = rng.uniform(lo, hi)
        shares = rng.uniform(0.2, 1.0, 4)
        if n % 2:
            shares[rng.integers(4)] = 0.0
        f, tau = kin.stance_forces_and_torques(body, q, shares)
        f_ref, tau_ref = kin._stance_statics_pinocchio(body, q, shares)
        np.testing.assert_allclose(f, f_ref, atol=1e-6)
        np.testing.assert_allclose(tau, tau_ref, atol=1e-7)
        com_ref = np.array(pin.centerOfMass(kin.pin_model, kin.pin_data, kin.configuration(body, q)))
        np.testing.assert_allclose(kin.center_of_mass_in_world(body, q), com_ref, atol=1e-12)
    with pytest.raises(InvalidInputError, match="joint_angles"):
        kin.center_of_mass_in_world(body, np.full(12, np.nan))
    with pytest.raises(InvalidInputError, match="joint_angles"):
        kin.stance_forces_and_torques(body, np.full(12, np.nan), np.ones(4))
    other = K.DogKinematics(params=dataclasses.replace(P, lower_leg_mass_kg=0.1))  # the URDF still says 0.0464 kg
    assert other._statics is None


def test_compiled_rotation_helpers_equal_the_numpy_ones():
    """``stack.dog.rotations_compiled`` against ``rotation_from_vector``,
    ``quaternion_xyzw_from_rotation`` and what ``BodyPose`` stores: bit for bit where numpy rounds
    in ``stack._blas_order``'s orders, else to 1e-14."""
    from stack._blas_order import numpy_orders_match
    from stack.dog.model import quaternion_xyzw_from_rotation
    from stack.dog.rotations_compiled import pose_rotation_kernel, quaternion_from_rotation_kernel, rotation_from_vector_kernel
    from stack.walk.bumpers import rotation_from_vector

    check = np.testing.assert_array_equal if numpy_orders_match() else (lambda a, b: np.testing.assert_allclose(a, b, atol=1e-14))
    rng = np.random.default_rng(6)
    for k in range(500):
        v = rng.normal(size=3) * [1e-13, 1e-3, 1.0, 3.1][k % 4]
        R = np.empty((3, 3))
        rotation_from_vector_kernel(v[0], v[1], v[2], R)
        check(R, rotation_from_vector(v))
        quat = np.empty(4)
        quaternion_from_rotation_kernel(R, quat)
        check(quat, quaternion_xyzw_from_rotation(R))
        stored, Rp = quat.copy(), np.empty((3, 3))
        pose_rotation_kernel(stored, Rp)
        pose = BodyPose(position_in_world=np.zeros(3), quaternion_xyzw=quat)
        check(stored, pose.quaternion_xyzw)
        check(Rp, pose.rotation)
        trusted = BodyPose._trusted(np.zeros(3), stored, Rp)
        check(trusted.as_array(), pose.as_array())
        assert not trusted.rotation.flags.writeable


def test_exact_pose_equals_the_constructor():
    """``BodyPose._exact`` (one compiled call) stores what ``BodyPose(...)`` stores, bit for bit
    where numpy rounds in ``stack._blas_order``'s orders, and rejects what it rejects."""
    from stack._blas_order import numpy_orders_match

    check = np.testing.assert_array_equal if numpy_orders_match() else (lambda a, b: np.testing.assert_allclose(a, b, atol=1e-14))
    rng = np.random.default_rng(7)
    for k in range(2000):
        p = rng.normal(size=3) * [1e-3, 1.0, 30.0][k % 3]
        q = rng.normal(size=4) * 10.0 ** rng.uniform(-4, 4)
        a, b = BodyPose(position_in_world=p, quaternion_xyzw=q), BodyPose._exact(p, q)
        check(b.position_in_world, a.position_in_world)
        check(b.quaternion_xyzw, a.quaternion_xyzw)
        check(b.rotation, a.rotation)
        assert b.position_in_world is not p and not b.rotation.flags.writeable and not b.quaternion_xyzw.flags.writeable
    for p, q in ((np.array([np.nan, 0.0, 0.0]), np.array([0.0, 0.0, 0.0, 1.0])),
                 (np.zeros(3), np.zeros(4)), (np.zeros(3), np.array([np.inf, 0.0, 0.0, 1.0])),
                 (np.zeros(2), np.array([0.0, 0.0, 0.0, 1.0]))):
        with pytest.raises(InvalidInputError):
            BodyPose._exact(p, q)
    # other inputs go through the constructor
    pose = BodyPose._exact([1.0, 2.0, 3.0], (0.0, 0.0, 0.0, 2.0))
    np.testing.assert_array_equal(pose.quaternion_xyzw, [0.0, 0.0, 0.0, 1.0])


def test_joint_order_slices_equal_the_index_arrays(kin):
    """Pinocchio's joint order is JOINT_NAMES order here: the configuration and the stance
    feedforward read slices instead of index arrays; the index-array path gives the same bits."""
    import copy

    assert kin._q_slice is not None and kin._v_identity
    generic = copy.copy(kin)
    generic._q_slice, generic._v_identity = None, False
    rng = np.random.default_rng(3)
    for _ in range(50):
        body = BodyPose.from_rpy(rng.normal(size=3) * 0.2, *(rng.normal(size=3) * 0.2))
        q = P.standing_joint_angles() + 0.2 * rng.normal(size=12)
        assert np.array_equal(kin.configuration(body, q), generic.configuration(body, q))
        shares = rng.uniform(0.0, 1.0, 4)
        shares[rng.integers(4)] = rng.choice([0.0, 1.0])
        for a, b in zip(kin.stance_forces_and_torques(body, q, shares), generic.stance_forces_and_torques(body, q, shares)):
            assert a.tobytes() == b.tobytes()


def test_parameter_table_caches_return_the_cached_constants():
    """The per-table constant caches (identity first, then the LRU cache) give the same arrays
    for the same table, equal arrays for an equal copy, and new ones for another table."""
    from stack.dog.kinematics import _fk_constant_array, _leg_constants, _scalar_constant_array

    other = dataclasses.replace(P, upper_leg_length_m=P.upper_leg_length_m + 0.01)
    twin = dataclasses.replace(P)
    for fn in (_fk_constant_array, _scalar_constant_array):
        a = fn(P)
        assert fn(P) is a and np.array_equal(fn(twin), a)
        assert not np.array_equal(fn(other), a)
        assert fn(P) is a  # back to the first table: the LRU cache's array
    assert _leg_constants(P) is _leg_constants(P)
