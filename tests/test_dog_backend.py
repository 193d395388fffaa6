"""The quadruped backend interface, its PyBullet implementation and the fake (issue 5 §4).

PD law against closed form and against Pinocchio's dynamics, torque limits, reflected inertia,
standing 10 s on flat ground and on the rocks board, fall detection, determinism, noise, slips,
and the fake backend's contract. Everything runs PyBullet in DIRECT mode.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from stack.dog.gaits import trot_in_place
from stack.dog.backend import (
    COMMAND_PERIOD_S,
    FALL_BODY_CONTACT,
    FALL_TILT,
    JointCommand,
    QuadrupedBackend,
    QuadrupedState,
    pd_torques,
    roll_pitch_yaw,
    tilt_exceeded,
)
from stack.dog.fake_backend import FakeBackendConfig, FakeQuadrupedBackend
from stack.dog.kinematics import foot_positions_in_body, solve_leg_ik, standing_body_height_m
from stack.dog.model import JOINT_NAMES, PARAMETERS as P, BodyPose, rotation_from_rpy
from stack.dog.pybullet_backend import PyBulletBackendConfig, PyBulletQuadrupedBackend, standing_start
from stack.errors import InvalidInputError, PlantError

ROOT = Path(__file__).resolve().parents[1]
P_URDF_TEXT = (ROOT / "urdf" / "littledog.urdf").read_text()


def _rocks_heightmap():
    """The registered modular-rocks board (the terrain package's), or skip."""
    try:
        from stack.terrain import registry
    except ImportError:  # pragma: no cover - terrain package not there yet
        pytest.skip("stack.terrain is not available")
    if "rocks_board" not in registry.registered_terrains():  # pragma: no cover
        pytest.skip("terrains/boards/rocks_board.json is not available")
    return registry.load_registered_heightmap("rocks_board")


def hold_for(backend: QuadrupedBackend, command: JointCommand, seconds: float) -> tuple[QuadrupedState, float]:
    """Hold ``command``; return the last state and the largest true tilt [rad]."""
    state, tilt = backend.state(), 0.0
    for _ in range(int(round(seconds / backend.command_period_s))):
        state = backend.step(command)
        tilt = max(tilt, (state.truth or state).tilt_rad)
        if state.fallen:
            break
    return state, tilt


@pytest.fixture(scope="module")
def flat_backend():
    backend = PyBulletQuadrupedBackend(None)
    yield backend
    backend.close()


# ----------------------------------------------------------------------------- interface
def test_the_interface_module_imports_no_simulator():
    from test_layering import imported_modules

    for name in ("backend.py", "fake_backend.py"):
        mods = imported_modules(ROOT / "stack" / "dog" / name)
        assert not mods & {"pybullet", "stack._pybullet", "stack.dog.pybullet_backend", "matplotlib"}, name


def test_pd_law_is_the_closed_form_clipped_at_the_limits():
    rng = np.random.default_rng(3)
    lim = P.torque_limits()
    for _ in range(50):
        q, dq, qd, vd, ff = (rng.normal(0, s, 12) for s in (1.0, 5.0, 1.0, 2.0, 1.0))
        kp, kd = rng.uniform(0, 20, 12), rng.uniform(0, 1, 12)
        tau = pd_torques(q, dq, qd, vd, kp, kd, ff, lim)
        for j in range(12):
            raw = kp[j] * (qd[j] - q[j]) + kd[j] * (vd[j] - dq[j]) + ff[j]
            assert tau[j] == pytest.approx(min(lim[j], max(-lim[j], raw)), abs=1e-12)
    assert np.all(np.abs(pd_torques(np.zeros(12), np.zeros(12), np.full(12, 9.0), np.zeros(12), P.kp(), P.kd(),
                                    np.zeros(12), lim)) == lim)


def test_joint_command_validation_and_defaults():
    cmd = JointCommand.standing()
    q, v, kp, kd, ff = cmd.resolved()
    assert np.array_equal(q, P.standing_joint_angles()) and np.array_equal(kp, P.kp()) and np.array_equal(kd, P.kd())
    assert not v.any() and not ff.any()
    with pytest.raises(InvalidInputError, match="joint_angles_rad"):
        JointCommand(joint_angles_rad=np.zeros(11))
    with pytest.raises(InvalidInputError, match="finite"):
        JointCommand(joint_angles_rad=np.full(12, np.nan))
    with pytest.raises(InvalidInputError, match="kp_nm_per_rad"):
        JointCommand(joint_angles_rad=np.zeros(12), kp_nm_per_rad=-np.ones(12))
    with pytest.raises(InvalidInputError, match="feedforward"):
        JointCommand(joint_angles_rad=np.zeros(12), feedforward_torques_nm=np.zeros(3))
    with pytest.raises(ValueError):
        cmd.joint_angles_rad[0] = 1.0  # read-only


def test_attitude_helpers_and_the_tilt_rule():
    for roll, pitch, yaw in [(0.1, -0.2, 0.3), (-2.0, 0.5, -1.0), (0.0, 1.2, 3.0)]:
        assert np.allclose(roll_pitch_yaw(rotation_from_rpy(roll, pitch, yaw)), [roll, pitch, yaw], atol=1e-12)
    assert not tilt_exceeded(rotation_from_rpy(0.7, -0.7, 2.0))  # 40 deg each: not a fall
    assert tilt_exceeded(rotation_from_rpy(0.8, 0.0, 0.0)) and tilt_exceeded(rotation_from_rpy(0.0, -0.8, 0.0))
    assert tilt_exceeded(rotation_from_rpy(math.pi, 0.0, 0.0))  # upside down


def test_state_validation_and_trusted_construction():
    base = dict(time_s=0.0, body_position_in_world_m=np.zeros(3), body_quaternion_xyzw=np.array([0, 0, 0, 2.0]),
                body_velocity_in_world_m_s=np.zeros(3), body_angular_velocity_in_world_rad_s=np.zeros(3),
                joint_angles_rad=np.zeros(12), joint_rates_rad_s=np.zeros(12))
    s = QuadrupedState(**base)
    assert np.allclose(s.body_quaternion_xyzw, [0, 0, 0, 1]) and isinstance(s.body, BodyPose)
    assert np.allclose(s.body_rotation, np.eye(3)) and s.posture().stance.all()
    with pytest.raises(InvalidInputError, match="joint_rates_rad_s"):
        QuadrupedState(**{**base, "joint_rates_rad_s": np.zeros(4)})
    with pytest.raises(InvalidInputError, match="fall_reason"):
        QuadrupedState(**{**base, "fall_reason": "bored"})
    t = QuadrupedState.trusted(**{**base, "body_quaternion_xyzw": np.array([0, 0, 0, 1.0])})
    assert t.fall_reason == "" and t.truth is None and not t.joint_angles_rad.flags.writeable
    with pytest.raises(TypeError):
        QuadrupedState.trusted(**base, colour="red")
    full = QuadrupedState(**{**base, "body_quaternion_xyzw": np.array([0, 0, 0, 1.0]), "foot_contacts": np.ones(4, dtype=bool)})
    fast = QuadrupedState.trusted(**{**base, "body_quaternion_xyzw": np.array([0, 0, 0, 1.0]), "foot_contacts": np.ones(4, dtype=bool)})
    for f in dataclasses.fields(QuadrupedState):  # the same fields, the same values
        a, b = getattr(full, f.name), getattr(fast, f.name)
        assert (np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b), f.name
    assert list(vars(fast)) == [f.name for f in dataclasses.fields(QuadrupedState)]


# ----------------------------------------------------------------------------- PyBullet: PD
def _bullet_like_pinocchio_model():
    """Pinocchio's model with the backend's link-inertia version of the reflected inertia."""
    import pinocchio as pin

    from stack.dog.kinematics import default_kinematics

    kin = default_kinematics()
    model = kin.pin_model.copy()
    model.armature = np.zeros(model.nv)
    reflected = P.reflected_inertia()
    for k, name in enumerate(JOINT_NAMES):
        jid = model.getJointId(name)
        inertia = model.inertias[jid]
        I = inertia.inertia.copy()
        axis = 0 if k % 3 == 0 else 1
        I[axis, axis] += reflected[k]
        if k % 3 == 1:
            I[1, 1] -= reflected[k + 1]
        model.inertias[jid] = pin.Inertia(inertia.mass, inertia.lever, I)
    return kin, model


def test_backend_applies_exactly_the_clipped_pd_torque():
    """One PD tick on a bolted robot without gravity, from rest: the reported torque is the closed
    form, and PyBullet's joint accelerations equal Pinocchio's ``M^-1 tau`` for the same inertias
    (so the torque really is applied, clipped, and the reflected inertia is where it should be)."""
    import pinocchio as pin

    kin, model = _bullet_like_pinocchio_model()
    cfg = PyBulletBackendConfig(fixed_base=True, gravity_m_s2=0.0, command_period_s=0.002)
    q0 = P.standing_joint_angles()
    body = BodyPose.from_rpy([0.0, 0.0, 1.0], 0.1, -0.2, 0.3)
    with PyBulletQuadrupedBackend(None, cfg) as backend:
        s0 = backend.reset(body=body, joint_angles_rad=q0)
        target = q0.copy()
        target[[1, 2, 6, 11]] += [-0.3, 0.05, 1.0, -0.5]  # FL pitch, FL knee, HL roll (clips at 3 N m), HR knee (clips)
        ff = np.zeros(12)
        ff[4] = 0.2
        s1 = backend.step(JointCommand(joint_angles_rad=target, feedforward_torques_nm=ff))
    expected = pd_torques(s0.truth.joint_angles_rad, s0.truth.joint_rates_rad_s, target, np.zeros(12), P.kp(), P.kd(),
                          ff, P.torque_limits())
    assert np.allclose(s1.joint_torques_nm, expected, atol=1e-12)
    assert s1.joint_torques_nm[6] == 3.0 and s1.joint_torques_nm[11] == -1.5 and s1.joint_torques_nm[4] == pytest.approx(0.2)
    data = model.createData()
    M = pin.crba(model, data, kin.configuration(body, q0))
    M = np.triu(M) + np.triu(M, 1).T
    predicted = backend.pd_period_s * np.linalg.solve(M[6:, 6:], expected)
    assert np.allclose(s1.truth.joint_rates_rad_s, predicted, rtol=1e-9, atol=1e-9)
    # the joint-space diagonal equals Pinocchio's with armature (the reflected inertia as a joint property)
    Ma = kin.mass_matrix(body, q0)[6:, 6:]
    assert np.allclose(np.diag(M[6:, 6:]), np.diag(Ma), rtol=1e-9)


def test_torque_limits_hold_under_large_errors(flat_backend):
    flat_backend.reset()
    far = P.standing_joint_angles() + np.tile([0.5, -1.5, 1.5], 4)
    cmd = JointCommand(joint_angles_rad=far, kp_nm_per_rad=np.full(12, 50.0), feedforward_torques_nm=np.full(12, 2.0))
    saturated = 0
    for _ in range(20):
        state = flat_backend.step(cmd)
        assert np.all(np.abs(state.joint_torques_nm) <= P.torque_limits() + 1e-12)
        saturated += int(np.sum(np.isclose(np.abs(state.joint_torques_nm), P.torque_limits())))
        if state.fallen:
            break
    assert saturated > 0


def test_reflected_inertia_makes_the_published_gains_stable_in_the_air():
    """A bolted robot released 0.1 rad off the standing pose: the joints settle with the reflected
    motor inertia and keep oscillating fast without it (docs/littledog.md)."""
    speeds = {}
    for reflected in (True, False):
        cfg = PyBulletBackendConfig(fixed_base=True, add_reflected_inertia=reflected)
        with PyBulletQuadrupedBackend(None, cfg) as backend:
            backend.reset(body=BodyPose.from_rpy([0, 0, 1.0]), joint_angles_rad=P.standing_joint_angles() + 0.1)
            states = [backend.step(JointCommand.standing()) for _ in range(100)]
        speeds[reflected] = max(np.abs(s.truth.joint_rates_rad_s).max() for s in states[50:])
    assert speeds[True] < 0.05, speeds
    assert speeds[False] > 5.0, speeds


# ----------------------------------------------------------------------------- PyBullet: standing
def test_standing_start_on_flat_ground_is_the_standing_pose():
    body, q = standing_start(None)
    assert np.array_equal(q, P.standing_joint_angles())
    assert body.position_in_world[2] == pytest.approx(standing_body_height_m() + 0.002, abs=1e-12)
    with pytest.raises(InvalidInputError, match="xy_in_world"):
        standing_start(None, xy_in_world=[0.0, np.nan])


def test_stands_10_s_on_flat_ground(flat_backend):
    state = flat_backend.reset()
    assert not state.fallen and state.time_s == 0.0
    state, tilt = hold_for(flat_backend, JointCommand.standing(), 10.0)
    assert not state.fallen
    assert state.time_s == pytest.approx(10.0)
    assert 0.140 < state.truth.body_position_in_world_m[2] < standing_body_height_m() + 1e-3
    assert math.degrees(tilt) < 0.5
    assert state.foot_contacts.all() and np.all(state.foot_normal_forces_n > 3.0)
    assert np.all(np.abs(state.joint_torques_nm) < P.torque_limits() / 3)
    assert np.abs(state.truth.body_position_in_world_m[:2]).max() < 1e-3  # no drift


def test_stands_10_s_on_the_rocks_board():
    hm = _rocks_heightmap()
    with PyBulletQuadrupedBackend(hm) as backend:
        assert backend.terrain_heightmap.resolution_m == pytest.approx(0.01)  # resampled for speed
        body, q = standing_start(backend.terrain_heightmap)
        feet = foot_positions_in_body(q) @ body.rotation.T + body.position_in_world
        ground = backend.terrain_heightmap.height_at(feet[:, :2])
        assert np.ptp(ground) > 0.005  # really uneven under the feet
        backend.reset(body=body, joint_angles_rad=q)
        state, tilt = hold_for(backend, JointCommand.hold(q), 10.0)
    assert not state.fallen and state.time_s == pytest.approx(10.0)
    assert math.degrees(tilt) < 10.0
    assert state.foot_contacts.sum() >= 3
    assert state.truth.body_position_in_world_m[2] - ground.mean() > 0.13


# ----------------------------------------------------------------------------- PyBullet: falls
def test_the_backends_fast_tilt_check_is_the_tilt_rule(flat_backend):
    rng = np.random.default_rng(11)
    for limit in (math.radians(45.0), math.radians(20.0), math.radians(100.0)):
        backend = flat_backend if limit == math.radians(45.0) else PyBulletQuadrupedBackend(None, PyBulletBackendConfig(fall_tilt_rad=limit))
        for _ in range(400):
            R = rotation_from_rpy(*rng.uniform(-math.pi, math.pi, 3) * [1.0, 0.5, 1.0])
            assert backend._tilted(R[2, 0], R[2, 1], R[2, 2]) == tilt_exceeded(R, limit)
        if backend is not flat_backend:
            backend.close()


def test_no_fall_while_standing_or_trotting_in_place(flat_backend):
    flat_backend.reset()
    cycle = trot_in_place(P.standing_joint_angles())
    state = flat_backend.state()
    for k in range(150):
        state = flat_backend.step(cycle[k % len(cycle)])
    assert not state.fallen and state.fall_reason == ""


def test_fall_detected_when_dropped_upside_down(flat_backend):
    state = flat_backend.reset(body=BodyPose.from_rpy([0, 0, 0.3], roll=math.pi), joint_angles_rad=P.standing_joint_angles())
    assert state.fallen and state.fall_reason == FALL_TILT
    with pytest.raises(PlantError, match="fallen"):
        flat_backend.step(JointCommand.standing())


def test_fall_detected_when_the_body_lands_on_the_ground(flat_backend):
    """Legs pointing straight up: the level body drops onto the plane (no tilt: body contact)."""
    q = P.standing_joint_angles().copy()
    q[[1, 4]], q[[7, 10]], q[[2, 5, 8, 11]] = -math.pi, math.pi, 0.0
    flat_backend.reset(body=BodyPose.from_rpy([0, 0, 0.12]), joint_angles_rad=q)
    state, _ = hold_for(flat_backend, JointCommand.hold(q), 1.0)
    assert state.fallen and state.fall_reason == FALL_BODY_CONTACT
    assert 0.1 < state.time_s < 0.5  # ~sqrt(2 * 0.05 / g) = 0.1 s after the start
    # where it touched, in the body frame: on the level box's underside (z = -0.07 m)
    contact = flat_backend.fall_contact_in_body_m
    hx, hy, hz = (0.5 * v for v in P.body_size_m)
    assert contact is not None and contact[2] == pytest.approx(-hz, abs=2e-3)
    assert abs(contact[0]) <= hx + 1e-3 and abs(contact[1]) <= hy + 1e-3
    flat_backend.reset(body=BodyPose.from_rpy([0, 0, 0.3], roll=math.pi), joint_angles_rad=P.standing_joint_angles())
    assert flat_backend.fall_contact_in_body_m is None  # a tilt reports no contact; reset clears it


def test_fall_detected_when_pushed_over_but_not_by_a_nudge(flat_backend):
    """A 0.2 s sideways push on the body: 10 N leaves it standing, 40 N tips it past 45 deg roll."""
    outcome = {}
    for force_n in (10.0, 40.0):
        flat_backend.reset()
        hold_for(flat_backend, JointCommand.standing(), 0.3)
        state = flat_backend.push([0.0, force_n, 0.0], duration_s=0.2, command=JointCommand.standing())
        if not state.fallen:
            state, _ = hold_for(flat_backend, JointCommand.standing(), 1.5)
        outcome[force_n] = (state.fallen, state.fall_reason)
    assert outcome[10.0] == (False, "")
    assert outcome[40.0] == (True, FALL_TILT)


def test_step_after_a_fall_can_continue_when_configured():
    cfg = PyBulletBackendConfig(stop_on_fall=False)
    with PyBulletQuadrupedBackend(None, cfg) as backend:
        backend.reset(body=BodyPose.from_rpy([0, 0, 0.3], roll=math.pi))
        for _ in range(30):
            state = backend.step(JointCommand.standing())
    assert state.fallen and state.fall_reason == FALL_TILT and state.time_s == pytest.approx(0.3)


# ----------------------------------------------------------------------------- PyBullet: determinism, noise, slips
NOISY = dict(position_noise_std_m=0.001, orientation_noise_std_rad=0.005, joint_angle_noise_std_rad=0.001,
             joint_rate_noise_std_rad_s=0.01, slip_rate_per_s=2.0)


def _episode(backend: PyBulletQuadrupedBackend, steps: int = 60, seed: int | None = None) -> np.ndarray:
    backend.reset(seed=seed)
    cycle = trot_in_place(P.standing_joint_angles())
    rows = []
    for k in range(steps):
        s = backend.step(cycle[k % len(cycle)])
        rows.append(np.concatenate([s.body_position_in_world_m, s.body_quaternion_xyzw, s.joint_angles_rad,
                                    s.body_velocity_in_world_m_s, s.truth.body_position_in_world_m, s.joint_torques_nm]))
    return np.array(rows)


def test_same_seed_same_result_different_seed_different_noise():
    cfg = PyBulletBackendConfig(seed=7, **NOISY)
    with PyBulletQuadrupedBackend(None, cfg) as a, PyBulletQuadrupedBackend(None, cfg) as b:
        ea = _episode(a)
        assert np.array_equal(ea, _episode(b))  # two backends, same seed
        assert np.array_equal(_episode(a, seed=3), _episode(b, seed=3))  # re-seeded resets
        assert not np.array_equal(ea[:, :3], _episode(a, seed=4)[:, :3])


def test_noise_has_the_configured_size_and_twist_comes_from_pose_differences():
    cfg = PyBulletBackendConfig(seed=1, position_noise_std_m=0.001, joint_angle_noise_std_rad=0.002)
    with PyBulletQuadrupedBackend(None, cfg) as backend:
        states = [backend.step(JointCommand.standing()) for _ in range(200)]
    dp = np.array([s.body_position_in_world_m - s.truth.body_position_in_world_m for s in states])
    dq = np.array([s.joint_angles_rad - s.truth.joint_angles_rad for s in states])
    assert 0.0008 < dp.std() < 0.0012 and 0.0016 < dq.std() < 0.0024
    v = np.array([s.body_velocity_in_world_m_s for s in states[1:]])
    assert np.allclose(v, np.diff([s.body_position_in_world_m for s in states], axis=0) / COMMAND_PERIOD_S)
    with PyBulletQuadrupedBackend(None) as backend:  # noise-free: differences of exact poses
        backend.reset(body=BodyPose.from_rpy([0, 0, 0.4]))
        s0, s1 = backend.state(), backend.step(JointCommand.standing())
        assert s1.body_velocity_in_world_m_s[2] == pytest.approx(
            (s1.truth.body_position_in_world_m[2] - s0.truth.body_position_in_world_m[2]) / COMMAND_PERIOD_S, abs=1e-9)
        assert s1.truth.body_velocity_in_world_m_s[2] == pytest.approx(-9.81 * 0.01, rel=1e-3)


def test_slips_lower_the_foot_friction_for_a_while():
    from stack._pybullet import pybullet as p

    cfg = PyBulletBackendConfig(seed=2, slip_rate_per_s=5.0, slip_duration_s=0.05, slip_friction=0.05)
    with PyBulletQuadrupedBackend(None, cfg) as backend:
        seen, frictions = [], set()
        for _ in range(100):
            backend.step(JointCommand.standing())
            slipping = backend.slipping
            seen.append(slipping)
            for i, link in enumerate(backend._feet):
                mu = p.getDynamicsInfo(backend.robot_id, link, physicsClientId=backend.client_id)[1]
                assert mu == pytest.approx(0.05 if slipping[i] else cfg.foot_friction)
                frictions.add(round(mu, 3))
        seen = np.array(seen)
    assert seen.any() and not seen.all() and frictions == {0.05, 0.8}


def test_leg_terrain_collision_can_be_switched_off():
    """Bolted 9 cm above the plane in the standing pose, feet and shins are in the ground."""
    from stack._pybullet import pybullet as p

    touching = {}
    for legs in (True, False):
        cfg = PyBulletBackendConfig(fixed_base=True, leg_terrain_collision=legs)
        with PyBulletQuadrupedBackend(None, cfg) as backend:
            backend.reset(body=BodyPose.from_rpy([0, 0, 0.09]))
            backend.step(JointCommand.standing())
            c, r = backend.client_id, backend.robot_id
            names = {j: p.getJointInfo(r, j, physicsClientId=c)[12].decode() for j in range(p.getNumJoints(r, physicsClientId=c))}
            touching[legs] = {names[cp[3]].split("_", 1)[1] for cp in p.getContactPoints(r, backend.terrain_id, physicsClientId=c)}
    assert touching[True] == {"foot", "lower_leg"} and touching[False] == {"foot"}


def test_config_validation():
    for bad in ({"seed": 1.5}, {"gui": 1}, {"solver_iterations": 0}, {"foot_friction": -0.1},
                {"command_period_s": 0.003}, {"terrain_kind": "voxels"}, {"fall_tilt_rad": 0.0},
                {"terrain_resolution_m": 0.0}, {"contact_processing_threshold_m": -1.0}, {"slip_duration_s": 0.0}):
        with pytest.raises(InvalidInputError, match="config"):
            PyBulletBackendConfig(**bad)
    with pytest.raises(InvalidInputError, match="terrain"):
        PyBulletQuadrupedBackend(terrain=np.zeros((3, 3)))


def test_gui_without_a_display_is_a_one_line_error(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(PlantError, match="display"):
        PyBulletQuadrupedBackend(None, PyBulletBackendConfig(gui=True))


def test_closed_backend_refuses_work():
    backend = PyBulletQuadrupedBackend(None)
    backend.close()
    backend.close()
    with pytest.raises(PlantError, match="closed"):
        backend.step(JointCommand.standing())


def test_other_parameters_get_their_own_urdf():
    params = dataclasses.replace(P, torque_limit_nm=(2.0, 2.0, 1.0))
    with PyBulletQuadrupedBackend(None, params=params) as backend:
        far = P.standing_joint_angles() + 1.0
        state = backend.step(JointCommand.hold(far))
        assert np.abs(state.joint_torques_nm).max() <= 2.0
        assert backend._tmp_dir is not None and backend._urdf_path.read_text() != P_URDF_TEXT


# ----------------------------------------------------------------------------- fake backend
def test_fake_backend_contract_joint_lag_time_and_torques():
    fake = FakeQuadrupedBackend(FakeBackendConfig(time_constant_s=0.02))
    assert isinstance(fake, QuadrupedBackend)
    s0 = fake.state()
    assert s0.time_s == 0.0 and s0.foot_contacts.all() and not s0.fallen
    assert s0.body_position_in_world_m[2] == pytest.approx(standing_body_height_m())
    target = P.standing_joint_angles() + 0.1
    s1 = fake.step(JointCommand.hold(target))
    assert s1.time_s == pytest.approx(0.01)
    lag = math.exp(-0.01 / 0.02)
    assert np.allclose(s1.joint_angles_rad, target - 0.1 * lag, atol=1e-12)
    assert np.all(np.abs(s1.joint_torques_nm) <= P.torque_limits())
    for _ in range(30):
        s = fake.step(JointCommand.hold(target))
    assert np.allclose(s.joint_angles_rad, target, atol=1e-6) and np.abs(s.joint_rates_rad_s).max() < 1e-3
    assert np.array_equal(s.body_position_in_world_m, s0.body_position_in_world_m)  # "fixed" body
    beyond = P.upper_limits() + 1.0
    for _ in range(50):
        s = fake.step(JointCommand.hold(beyond))
    assert np.all(s.joint_angles_rad <= P.upper_limits() + 1e-12)  # joints stop at their limits


def test_fake_backend_body_follows_the_feet():
    fake = FakeQuadrupedBackend(FakeBackendConfig(body_mode="feet", time_constant_s=0.005))
    q0 = P.standing_joint_angles()
    feet = foot_positions_in_body(q0)
    lower = np.concatenate([solve_leg_ik(leg, feet[leg] - [0, 0, 0.01]) for leg in range(4)])
    for _ in range(20):
        s = fake.step(JointCommand.hold(lower))
    assert s.body_position_in_world_m[2] == pytest.approx(standing_body_height_m() + 0.01, abs=1e-6)  # body up 1 cm
    assert s.foot_contacts.all()
    lifted = lower.copy()
    lifted[0:3] = solve_leg_ik(0, feet[0] + [0, 0, 0.02])
    for _ in range(20):
        s = fake.step(JointCommand.hold(lifted))
    assert s.foot_contacts.tolist() == [False, True, True, True]
    assert s.body_position_in_world_m[2] == pytest.approx(standing_body_height_m() + 0.01, abs=1e-6)


def test_fake_backend_falls_seeds_and_refusals():
    fake = FakeQuadrupedBackend()
    s = fake.reset(body=BodyPose.from_rpy([0, 0, 0.2], pitch=1.0))
    assert s.fallen and s.fall_reason == FALL_TILT
    with pytest.raises(PlantError):
        fake.step(JointCommand.standing())
    cfg = FakeBackendConfig(joint_angle_noise_std_rad=0.01, seed=5)
    a, b = FakeQuadrupedBackend(cfg), FakeQuadrupedBackend(cfg)
    qa = [a.step(JointCommand.standing()).joint_angles_rad for _ in range(5)]
    qb = [b.step(JointCommand.standing()).joint_angles_rad for _ in range(5)]
    assert np.array_equal(qa, qb) and not np.allclose(qa[0], P.standing_joint_angles())
    with pytest.raises(InvalidInputError):
        FakeBackendConfig(body_mode="floating")
    with pytest.raises(InvalidInputError):
        fake.step("stand")


def test_one_controller_runs_on_both_backends():
    """Controllers see only QuadrupedBackend: the same loop runs on the fake and on PyBullet."""

    def crouch(backend: QuadrupedBackend, steps: int = 40) -> QuadrupedState:
        state = backend.state()
        feet = foot_positions_in_body(state.joint_angles_rad)
        q = np.concatenate([solve_leg_ik(leg, feet[leg] + [0, 0, 0.01]) for leg in range(4)])
        for _ in range(steps):
            state = backend.step(JointCommand.hold(q))
        return state

    fake_end = crouch(FakeQuadrupedBackend(FakeBackendConfig(body_mode="feet")))
    with PyBulletQuadrupedBackend(None) as sim:
        sim_end = crouch(sim)
    assert fake_end.body_position_in_world_m[2] == pytest.approx(standing_body_height_m() - 0.01, abs=1e-4)
    assert sim_end.body_position_in_world_m[2] == pytest.approx(fake_end.body_position_in_world_m[2], abs=4e-3)
    assert not sim_end.fallen and sim_end.foot_contacts.all()


def test_benchmark_script_runs(tmp_path, capsys):
    """scripts/bench_dog_backend.py end to end with tiny settings (no speed is asserted)."""
    import importlib.util
    import json

    spec = importlib.util.spec_from_file_location("bench_dog_backend", ROOT / "scripts" / "bench_dog_backend.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert bench.main(["--seconds", "0.2", "--repeats", "1", "--only", "flat", "--json", str(tmp_path / "b.json")]) == 0
    rows = json.loads((tmp_path / "b.json").read_text())["rows"]
    assert [(r["scenario"], r["motion"]) for r in rows] == [("flat", "stand"), ("flat", "step")]
    assert all(not r["fell_any"] and r["wall_rtf_best"] > 0 for r in rows)
    assert "target: >= 20x" in capsys.readouterr().out


def test_static_feedforward_removes_the_pd_sag_while_standing(flat_backend):
    """PD alone holds the standing pose with the joints sagging by ``tau_static / kp`` (pitch and
    knee ~0.02-0.03 rad at the published gains); adding the static stance torques of
    ``DogKinematics.stance_forces_and_torques`` (Pinocchio, the measured state) as feedforward
    cuts the sag of pitch and knee joints by more than 10x and lifts the body by it."""
    from stack.dog.kinematics import DogKinematics

    kin = DogKinematics()
    q0 = P.standing_joint_angles()
    errors, heights = {}, {}
    for ff in (False, True):
        state = flat_backend.reset()
        for _ in range(200):
            tau = kin.stance_forces_and_torques(state.body, state.joint_angles_rad, np.ones(4))[1] if ff else None
            state = flat_backend.step(JointCommand(joint_angles_rad=q0, feedforward_torques_nm=tau))
        assert not state.fallen
        errors[ff] = np.abs(state.truth.joint_angles_rad - q0).reshape(4, 3)
        heights[ff] = state.truth.body_position_in_world_m[2]
    # PD alone: the static sag is the static torque over the gain (closed form, per joint)
    tau_static = np.abs(kin.static_stance_torques(state.truth.body, q0)).reshape(4, 3)
    kp = P.kp().reshape(4, 3)
    assert np.allclose(errors[False][:, 1:], tau_static[:, 1:] / kp[:, 1:], rtol=0.25)
    assert np.all(errors[True][:, 1:] < errors[False][:, 1:] / 10.0)
    assert heights[True] > heights[False] + 1e-3


def test_compiled_motion_capture_math_equals_the_numpy_helpers():
    """The backend's compiled orientation noise and twist-from-poses against the numpy helpers
    (``_rotation_from_vector``, ``quaternion_xyzw_from_rotation``, ``_rotation_vector``), also
    near a half turn."""
    from stack.dog.model import quaternion_xyzw_from_rotation
    from stack.dog.pybullet_backend import (
        _noisy_rotation_kernel,
        _relative_rotation_vector_kernel,
        _rotation_from_vector,
        _rotation_vector,
    )

    from stack._blas_order import numpy_orders_match

    exact = numpy_orders_match()  # bit for bit where numpy rounds in stack._blas_order's orders
    rng = np.random.default_rng(5)
    for k in range(300):
        R = _rotation_from_vector(rng.normal(size=3))
        v = rng.normal(scale=[0.005, 1.0, 3.0][k % 3], size=3)
        out, quat = np.empty((3, 3)), np.empty(4)
        _noisy_rotation_kernel(v, R, out, quat)
        check = np.testing.assert_array_equal if exact else (lambda a, b: np.testing.assert_allclose(a, b, atol=1e-14))
        check(out, _rotation_from_vector(v) @ R)
        check(quat, quaternion_xyzw_from_rotation(out))
        step = [1e-8, 0.01, 0.5, math.pi - 1e-7][k % 4] * (v / np.linalg.norm(v))
        prev = _rotation_from_vector(step).T @ R
        w = np.empty(3)
        _relative_rotation_vector_kernel(R, prev, 0.002, w)
        want = _rotation_vector(R @ prev.T) / 0.002
        if exact:
            np.testing.assert_array_equal(w, want)
        else:
            np.testing.assert_allclose(w, want, rtol=1e-9, atol=1e-9)
