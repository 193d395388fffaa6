"""The PyBullet backend's walking disturbances (issue 6 §5): low-friction patches, foot-placement
noise, the experiment preset, and that all of it comes from the seed and is off by default.
PyBullet in DIRECT mode."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from stack._pybullet import pybullet as p
from stack.dog.gaits import trot_in_place
from stack.dog.backend import JointCommand
from stack.dog.kinematics import foot_positions_in_body, solve_leg_ik
from stack.dog.model import PARAMETERS as P
from stack.dog.pybullet_backend import (
    DISTURBANCE_PRESETS,
    EXPERIMENT_DISTURBANCES,
    HEAVY_DISTURBANCES,
    PyBulletBackendConfig,
    PyBulletQuadrupedBackend,
    standing_start,
    walking_disturbances,
)
from stack.errors import InvalidInputError
from stack.terrain.heightmap import heightmap_from_arrays


def _rocks():
    from stack.terrain import registry

    if "rocks_board" not in registry.registered_terrains():  # pragma: no cover
        pytest.skip("rocks_board is not registered")
    return registry.load_registered_heightmap("rocks_board")


def _run(backend: PyBulletQuadrupedBackend, commands: list[JointCommand], steps: int) -> np.ndarray:
    """Run and stack every state's measured and true vectors (for bit-for-bit comparisons)."""
    rows = []
    for k in range(steps):
        s = backend.step(commands[k % len(commands)])
        t = s.truth
        rows.append(np.concatenate([s.body_position_in_world_m, s.body_quaternion_xyzw, s.body_velocity_in_world_m_s,
                                    s.joint_angles_rad, s.joint_rates_rad_s, t.body_position_in_world_m,
                                    t.body_quaternion_xyzw, t.joint_angles_rad, s.joint_torques_nm, s.foot_normal_forces_n]))
    return np.array(rows)


def _foot_link_friction(backend: PyBulletQuadrupedBackend, leg: int) -> float:
    return p.getDynamicsInfo(backend.robot_id, backend._feet[leg], physicsClientId=backend.client_id)[1]


# ----------------------------------------------------------------------------- config and preset
def test_new_config_fields_are_validated():
    for bad in ({"low_friction_patch_fraction": 1.0}, {"low_friction_patch_fraction": -0.1},
                {"low_friction_patch_radius_m": 0.0}, {"low_friction_patch_friction": -1.0},
                {"foot_placement_noise_std_m": -0.001}, {"foot_placement_noise_std_m": math.nan},
                {"foot_placement_liftoff_ticks": 0}, {"low_friction_patch_bounds_m": (0.0, 0.0, -1.0, 1.0)},
                {"low_friction_patch_bounds_m": (0.0, 1.0)}):
        name = next(iter(bad))
        with pytest.raises(InvalidInputError, match=name):
            PyBulletBackendConfig(**bad)
    with pytest.raises(InvalidInputError, match=r"low_friction_patches_xyr\[1\]"):
        PyBulletBackendConfig(low_friction_patches_xyr=((0.0, 0.0, 0.1), (0.0, 0.0, -0.1)))
    cfg = PyBulletBackendConfig(low_friction_patches_xyr=[[0, 1, 0.5]], low_friction_patch_bounds_m=[0, 0, 1, 1])
    assert cfg.low_friction_patches_xyr == ((0.0, 1.0, 0.5),) and cfg.low_friction_patch_bounds_m == (0.0, 0.0, 1.0, 1.0)
    hash(cfg)  # frozen and hashable (tuples, not lists)
    defaults = PyBulletBackendConfig()
    assert (defaults.low_friction_patch_fraction, defaults.foot_placement_noise_std_m, defaults.low_friction_patches_xyr) == (0.0, 0.0, ())


def test_the_experiment_preset():
    cfg = walking_disturbances(seed=7)
    assert cfg.seed == 7
    for name, value in EXPERIMENT_DISTURBANCES.items():
        assert getattr(cfg, name) == value
    assert cfg.low_friction_patch_fraction > 0 and cfg.foot_placement_noise_std_m > 0 and cfg.slip_rate_per_s > 0
    assert cfg.position_noise_std_m == 0.001 and cfg.orientation_noise_std_rad == 0.005
    assert walking_disturbances(seed=1, slip_rate_per_s=0.0).slip_rate_per_s == 0.0
    with pytest.raises(InvalidInputError, match="overrides.slip_rat"):
        walking_disturbances(slip_rat=1.0)
    with pytest.raises(TypeError):
        EXPERIMENT_DISTURBANCES["slip_rate_per_s"] = 1.0  # read-only


def test_the_heavy_preset_doubles_the_slips_cover_and_placement_noise():
    """The first preset (sessions 5-13) against the calibrated one (``docs/walking.md``)."""
    assert DISTURBANCE_PRESETS["standard"] is EXPERIMENT_DISTURBANCES and DISTURBANCE_PRESETS["heavy"] is HEAVY_DISTURBANCES
    assert set(HEAVY_DISTURBANCES) == set(EXPERIMENT_DISTURBANCES)
    doubled = {"slip_rate_per_s", "low_friction_patch_fraction", "foot_placement_noise_std_m"}
    for name, value in HEAVY_DISTURBANCES.items():
        expected = 2.0 * EXPERIMENT_DISTURBANCES[name] if name in doubled else EXPERIMENT_DISTURBANCES[name]
        assert value == pytest.approx(expected, rel=1e-12), name
    assert (HEAVY_DISTURBANCES["slip_rate_per_s"], HEAVY_DISTURBANCES["low_friction_patch_fraction"],
            HEAVY_DISTURBANCES["foot_placement_noise_std_m"]) == (0.2, 0.1, 0.005)
    cfg = walking_disturbances(seed=2, preset="heavy", slip_duration_s=0.2)
    assert cfg.seed == 2 and cfg.slip_rate_per_s == 0.2 and cfg.slip_duration_s == 0.2
    with pytest.raises(InvalidInputError, match="preset"):
        walking_disturbances(preset="mild")

    from stack.walk.run import default_backend_config

    assert default_backend_config(4) == default_backend_config(4, disturbances="standard") == walking_disturbances(seed=4)
    assert default_backend_config(4, disturbances="heavy") == walking_disturbances(seed=4, preset="heavy")
    assert default_backend_config(4, disturbances=False) == default_backend_config(4, disturbances="off") \
        == PyBulletBackendConfig(seed=4)
    with pytest.raises(InvalidInputError, match="disturbances"):
        default_backend_config(4, disturbances="mild")


# ----------------------------------------------------------------------------- patches
def test_patches_are_drawn_from_the_seed_and_cover_the_asked_fraction():
    kw = dict(low_friction_patch_fraction=0.2, low_friction_patch_radius_m=0.03)
    with PyBulletQuadrupedBackend(None, PyBulletBackendConfig(seed=3, **kw)) as a, \
            PyBulletQuadrupedBackend(None, PyBulletBackendConfig(seed=3, **kw)) as b, \
            PyBulletQuadrupedBackend(None, PyBulletBackendConfig(seed=4, **kw)) as c:
        pa = a.low_friction_patches
        assert pa.shape[1] == 3 and np.all(pa[:, 2] == 0.03)
        assert np.array_equal(pa, b.low_friction_patches)
        assert pa.shape == c.low_friction_patches.shape and not np.array_equal(pa, c.low_friction_patches)
        # the plane's region: +-1 m grown by one radius; Boolean model with coverage 0.2
        assert np.all(np.abs(pa[:, :2]) <= 1.03)
        assert pa.shape[0] == round(-math.log(0.8) / (math.pi * 0.03 ** 2) * 2.06 ** 2)
        pts = np.random.default_rng(0).uniform(-1, 1, (20000, 2))
        covered = (np.linalg.norm(pts[:, None, :] - pa[None, :, :2], axis=2) <= 0.03).any(axis=1).mean()
        assert covered == pytest.approx(0.2, abs=0.04)
        a.reset()  # no seed: the world keeps its patches
        assert np.array_equal(a.low_friction_patches, pa)
        a.reset(seed=4)  # re-seeded: the patches of seed 4
        assert np.array_equal(a.low_friction_patches, c.low_friction_patches)
    with PyBulletQuadrupedBackend(_rocks(), PyBulletBackendConfig(seed=0, **kw)) as rocks:
        x0, y0, x1, y1 = rocks.terrain_heightmap.bounds_in_world
        q = rocks.low_friction_patches
        assert q.shape[0] > 0 and np.all((q[:, 0] >= x0 - 0.03) & (q[:, 0] <= x1 + 0.03) & (q[:, 1] >= y0 - 0.03) & (q[:, 1] <= y1 + 0.03))
    with PyBulletQuadrupedBackend(None, PyBulletBackendConfig(low_friction_patches_xyr=((0.1, 0.2, 0.05),))) as hand:
        assert np.array_equal(hand.low_friction_patches, [[0.1, 0.2, 0.05]])
    with PyBulletQuadrupedBackend(None) as none:
        assert none.low_friction_patches.shape == (0, 3) and none.in_low_friction_patch.tolist() == [False] * 4


def test_the_patch_lookup_grid_equals_the_brute_force_test():
    cfg = PyBulletBackendConfig(seed=8, low_friction_patch_fraction=0.3, low_friction_patch_bounds_m=(-0.3, -0.2, 0.3, 0.2),
                                low_friction_patches_xyr=((0.05, 0.0, 0.2), (-0.25, 0.15, 0.004)))
    with PyBulletQuadrupedBackend(None, cfg) as backend:
        discs = backend.low_friction_patches
        assert np.array_equal(discs[-2:], [[0.05, 0.0, 0.2], [-0.25, 0.15, 0.004]])
        pts = np.random.default_rng(1).uniform((-0.4, -0.3), (0.4, 0.3), (4000, 2))
        pts[:50] = discs[-1, :2] + np.random.default_rng(2).uniform(-0.005, 0.005, (50, 2))  # around the tiny disc
        brute = (np.linalg.norm(pts[:, None, :] - discs[None, :, :2], axis=2) <= discs[None, :, 2]).any(axis=1)
        grid = np.array([backend._inside_patch(float(x), float(y)) for x, y in pts])
        assert np.array_equal(grid, brute) and 0.2 < brute.mean() < 0.8


def test_a_foot_inside_a_patch_gets_the_patch_friction():
    body, q = standing_start(None)
    feet_xy = body.to_world(foot_positions_in_body(q))[:, :2]
    cfg = PyBulletBackendConfig(low_friction_patches_xyr=((float(feet_xy[0, 0]), float(feet_xy[0, 1]), 0.02),
                                                          (float(feet_xy[3, 0]), float(feet_xy[3, 1]), 0.02)))
    with PyBulletQuadrupedBackend(None, cfg) as backend:
        backend.reset(body=body, joint_angles_rad=q)
        assert backend.in_low_friction_patch.tolist() == [True, False, False, True]
        for _ in range(5):
            backend.step(JointCommand.hold(q))
        expected = [0.25, 0.8, 0.8, 0.25]
        assert backend.foot_frictions.tolist() == expected
        assert [_foot_link_friction(backend, i) for i in range(4)] == pytest.approx(expected)
        # lift FL out of its patch sideways (the foot centre leaves the 2 cm disc): normal friction again
        feet = foot_positions_in_body(q)
        q_out = q.copy()
        q_out[0:3] = solve_leg_ik(0, feet[0] + [0.0, 0.04, 0.03])
        for _ in range(30):
            backend.step(JointCommand.hold(q_out))
        assert backend.in_low_friction_patch.tolist() == [False, False, False, True]
        assert _foot_link_friction(backend, 0) == pytest.approx(0.8) and backend.foot_frictions[0] == 0.8


def test_patches_and_random_slips_combine_as_the_lower_coefficient():
    body, q = standing_start(None)
    feet_xy = body.to_world(foot_positions_in_body(q))[:, :2]
    discs = tuple((float(x), float(y), 0.02) for x, y in feet_xy[:2])  # FL and FR stand in patches
    for slip_mu, patch_mu in ((0.05, 0.3), (0.5, 0.3)):
        cfg = PyBulletBackendConfig(seed=1, slip_rate_per_s=5.0, slip_duration_s=0.05, slip_friction=slip_mu,
                                    low_friction_patches_xyr=discs, low_friction_patch_friction=patch_mu)
        seen = np.zeros(4, dtype=bool)
        with PyBulletQuadrupedBackend(None, cfg) as backend:
            backend.reset(body=body, joint_angles_rad=q)
            for _ in range(150):
                backend.step(JointCommand.hold(q))
                slipping, inside = backend.slipping, backend.in_low_friction_patch
                seen |= slipping
                for i in range(4):
                    base = patch_mu if inside[i] else cfg.foot_friction
                    mu = min(base, slip_mu) if slipping[i] else base
                    assert backend.foot_frictions[i] == mu
                    assert _foot_link_friction(backend, i) == pytest.approx(mu)
        assert seen.all()


def _slope(angle_rad: float):
    """A plane tilted about the x axis (rising with y), 0.8 x 0.8 m at 5 mm."""
    n = 161
    y = np.arange(n) * 0.005 - 0.4
    heights = np.tile((0.2 + math.tan(angle_rad) * y)[:, None], (1, n))
    return heightmap_from_arrays(heights, 0.005, (-0.4, -0.4), name="slope")


def test_a_robot_standing_on_a_low_friction_patch_on_a_slope_slides_more():
    slope = _slope(math.radians(12.0))  # tan 12 deg = 0.21: holds at 0.8, not at 0.1
    drift = {}
    for label, discs in (("normal", ()), ("patch", ((0.0, 0.0, 1.0),))):  # the patch covers the board
        cfg = PyBulletBackendConfig(low_friction_patches_xyr=discs, low_friction_patch_friction=0.1, stop_on_fall=False)
        with PyBulletQuadrupedBackend(slope, cfg) as backend:
            s0 = backend.state()
            for _ in range(50):  # 0.5 s
                s = backend.step(JointCommand.hold(s0.truth.joint_angles_rad))
            if label == "patch":
                assert backend.in_low_friction_patch.all() and backend.foot_frictions.tolist() == [0.1] * 4
            drift[label] = float(np.linalg.norm(s.truth.body_position_in_world_m[:2] - s0.truth.body_position_in_world_m[:2]))
    assert drift["normal"] < 0.002  # the PD's sag only
    assert drift["patch"] > 0.03 and drift["patch"] > 10 * drift["normal"]


# ----------------------------------------------------------------------------- foot placement
def test_placement_noise_offsets_a_lifted_foot_by_the_drawn_amount_until_the_next_liftoff():
    std = 0.006
    cfg = PyBulletBackendConfig(seed=11, foot_placement_noise_std_m=std)
    draws = np.random.default_rng(np.random.SeedSequence(np.random.SeedSequence(11).entropy, spawn_key=(2,)))
    with PyBulletQuadrupedBackend(None, cfg) as backend:
        s = backend.state()
        q = s.truth.joint_angles_rad.copy()
        for _ in range(20):  # land and settle: touching is not a lift-off
            s = backend.step(JointCommand.hold(q))
        assert backend.foot_liftoffs.tolist() == [0] * 4 and not backend.foot_placement_offsets_m.any()
        assert np.array_equal(backend.applied_joint_angles_rad, q)
        feet = foot_positions_in_body(q)
        q_up = q.copy()
        q_up[0:3] = solve_leg_ik(0, feet[0] + [0.0, 0.0, 0.03])

        def check_offset(command_q: np.ndarray, state_before) -> None:
            """The applied command puts each foot at the command's position + R^T (dx, dy, 0) of its
            leg's offset (zero for legs that have not lifted: lifting FL tips the robot onto the
            FR-HL diagonal, so HR may lift too)."""
            R = state_before.truth.body_rotation
            moved = foot_positions_in_body(backend.applied_joint_angles_rad) - foot_positions_in_body(command_q)
            for leg, (dx, dy) in enumerate(backend.foot_placement_offsets_m):
                assert np.allclose(moved[leg], R.T @ [dx, dy, 0.0], atol=1e-12, rtol=0)
                if backend.foot_liftoffs[leg] == 0:
                    assert not moved[leg].any()

        offsets = []
        for lift in range(2):
            for k in range(25):  # swing: the offset is drawn after 3 ticks out of contact
                before = backend.state()
                backend.step(JointCommand.hold(q_up))
                if k >= 6:
                    check_offset(q_up, before)
            assert backend.foot_liftoffs[0] == lift + 1 and backend.foot_liftoffs[1] == 0
            offsets.append(backend.foot_placement_offsets_m[0].copy())
            if lift == 0:  # FL lifted first: the stream's first draw
                assert np.array_equal(offsets[-1], draws.normal(0.0, std, 2))
            for _ in range(40):  # touch down and stand: the offset stays
                before = backend.state()
                backend.step(JointCommand.hold(q))
                check_offset(q, before)
            assert backend.state().foot_contacts.all()
            assert np.array_equal(backend.foot_placement_offsets_m[0], offsets[-1])
        assert not np.array_equal(offsets[0], offsets[1])
        assert backend.foot_placements_skipped == 0
        backend.reset()
        assert not backend.foot_placement_offsets_m.any() and backend.foot_liftoffs.tolist() == [0] * 4


def test_placement_noise_moves_where_the_foot_lands():
    """On a bolted body pressing its feet 1 mm into the ground, a foot lifted and put down again
    lands off its commanded foothold by the drawn world offset (to the PD's tracking error under
    the contact load: 2 mm of 17 mm measured)."""
    body, q = standing_start(None, clearance_m=-0.001)
    cfg = PyBulletBackendConfig(seed=2, foot_placement_noise_std_m=0.01, fixed_base=True)
    with PyBulletQuadrupedBackend(None, cfg) as backend:
        backend.reset(body=body, joint_angles_rad=q)
        for _ in range(20):
            s = backend.step(JointCommand.hold(q))
        assert s.foot_contacts.all()
        planned = body.to_world(foot_positions_in_body(s.truth.joint_angles_rad))[0]
        feet = foot_positions_in_body(q)
        q_up = q.copy()
        q_up[0:3] = solve_leg_ik(0, feet[0] + [0.0, 0.0, 0.03])
        for _ in range(25):
            backend.step(JointCommand.hold(q_up))
        for _ in range(40):
            s = backend.step(JointCommand.hold(q)).truth
        assert s.foot_contacts[0] and backend.foot_liftoffs.tolist() == [1, 0, 0, 0]
        landed = body.to_world(foot_positions_in_body(s.joint_angles_rad))[0]
        offset = backend.foot_placement_offsets_m[0]
        assert np.linalg.norm(offset) > 0.005
        assert np.linalg.norm(landed[:2] - planned[:2] - offset) < 0.2 * np.linalg.norm(offset)


# ----------------------------------------------------------------------------- determinism
def test_same_seed_same_trajectories_with_every_disturbance():
    rocks = _rocks()
    cfg = walking_disturbances(seed=5, stop_on_fall=False, slip_rate_per_s=2.0, low_friction_patch_fraction=0.3)
    runs = []
    for _ in range(2):
        with PyBulletQuadrupedBackend(rocks, cfg) as backend:
            cmds = trot_in_place(backend.state().truth.joint_angles_rad.copy())
            first = _run(backend, cmds, 120)
            backend.reset(seed=5)
            again = _run(backend, cmds, 120)
            runs.append((first, again, backend.foot_liftoffs, backend.low_friction_patches))
    (a, a2, la, pa), (b, b2, lb, pb) = runs
    assert np.array_equal(a, b) and np.array_equal(a2, b2) and np.array_equal(la, lb) and np.array_equal(pa, pb)
    assert np.array_equal(a, a2)  # reset(seed) reproduces the constructor's run
    assert la.sum() > 0  # the placement noise was active
    with PyBulletQuadrupedBackend(rocks, dataclasses.replace(cfg, seed=6)) as other:
        c = _run(other, trot_in_place(other.state().truth.joint_angles_rad.copy()), 120)
    assert not np.array_equal(a, c)


def test_off_by_default_and_bit_identical_to_the_old_behaviour():
    """The new fields at zero change nothing (against the old noise + slip streams), and the new
    streams are independent: patches nowhere near the robot and placement noise on a robot that
    never lifts a foot leave the old trajectory bit for bit."""
    old = dict(seed=4, position_noise_std_m=0.001, orientation_noise_std_rad=0.005, joint_angle_noise_std_rad=0.001,
               joint_rate_noise_std_rad_s=0.01, slip_rate_per_s=2.0)
    rocks = _rocks()
    variants = [
        PyBulletBackendConfig(**old),
        PyBulletBackendConfig(**old, low_friction_patch_fraction=0.0, foot_placement_noise_std_m=0.0,
                              low_friction_patches_xyr=()),
        PyBulletBackendConfig(**old, low_friction_patches_xyr=((5.0, 5.0, 0.1),)),
        PyBulletBackendConfig(**old, foot_placement_noise_std_m=0.01),
    ]
    results = []
    for cfg in variants:
        with PyBulletQuadrupedBackend(rocks, cfg) as backend:
            q = backend.state().truth.joint_angles_rad.copy()
            results.append(_run(backend, [JointCommand.hold(q)], 150))
            assert backend.foot_liftoffs.sum() == 0
    for r in results[1:]:
        assert np.array_equal(results[0], r)


@pytest.mark.parametrize("release_s", [0.0, 0.05])
def test_placement_offset_released_at_touchdown(release_s):
    """With ``foot_placement_release_s`` the offset of a leg lives from its lift-off to its
    touch-down (0) or fades out over the release time after it; the foot still lands off."""
    cfg = PyBulletBackendConfig(seed=11, foot_placement_noise_std_m=0.006, foot_placement_release_s=release_s)
    with PyBulletQuadrupedBackend(None, cfg) as backend:
        q = backend.state().truth.joint_angles_rad.copy()
        for _ in range(20):
            backend.step(JointCommand.hold(q))
        q_up = q.copy()
        q_up[0:3] = solve_leg_ik(0, foot_positions_in_body(q)[0] + [0.0, 0.0, 0.03])
        for _ in range(25):
            backend.step(JointCommand.hold(q_up))
        drawn = backend.foot_placement_offsets_m[0].copy()
        assert backend.foot_liftoffs[0] == 1 and np.linalg.norm(drawn) > 0
        sizes = []
        for _ in range(30):
            backend.step(JointCommand.hold(q))
            sizes.append(float(np.linalg.norm(backend.foot_placement_offsets_m[0])))
        assert backend.state().foot_contacts[0]
        assert sizes[-1] == 0.0  # released
        if release_s > 0:
            fading = [v for v in sizes if 0.0 < v < np.linalg.norm(drawn)]
            assert len(fading) >= 2 and all(a >= b for a, b in zip(sizes, sizes[1:]))  # a monotone fade


def test_placement_release_must_be_none_or_non_negative():
    with pytest.raises(InvalidInputError, match="foot_placement_release_s"):
        PyBulletBackendConfig(foot_placement_release_s=-0.1)
    assert walking_disturbances(seed=0).foot_placement_release_s is None  # the experiments hold the offset


def test_measurement_noise_draw_equals_generator_normal():
    """The backend draws its measurement noise as ``0 + scales * standard_normal(n)``: the same
    numbers as ``Generator.normal(0, scales)`` and the same stream afterwards (numpy's
    ``random_normal`` is ``loc + scale * standard_normal``, element by element in order)."""
    scales = np.array([0.001] * 3 + [0.005] * 3 + [0.001] * 12)
    for seed in range(20):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        for _ in range(200):
            assert a.normal(0.0, scales).tobytes() == (0.0 + scales * b.standard_normal(scales.shape[0])).tobytes()
        assert a.random(8).tobytes() == b.random(8).tobytes()


def test_reused_joint_states_and_base_pose_equal_fresh_queries():
    """The first PD tick of a step reuses the joint states the last state measurement read, and
    the measurement reuses the fall check's base pose: the same trajectories, bit for bit, as
    querying PyBullet every time."""
    rocks = _rocks()
    cfg = walking_disturbances(seed=3, stop_on_fall=False, slip_rate_per_s=2.0, low_friction_patch_fraction=0.3)
    runs = []
    for fresh in (False, True):
        with PyBulletQuadrupedBackend(rocks, cfg) as backend:
            if fresh:
                measure = backend._measure
                backend._measure = lambda base=None: measure()  # type: ignore[method-assign]
            cmds = trot_in_place(backend.state().truth.joint_angles_rad.copy())
            out = []
            for k in range(150):
                if fresh:
                    backend._joint_states_read = (-1, None)
                s = backend.step(cmds[k % len(cmds)])
                out.append(np.concatenate([s.truth.joint_angles_rad, s.truth.joint_rates_rad_s, s.body_position_in_world_m,
                                           s.body_quaternion_xyzw, s.joint_torques_nm]))
            runs.append(np.array(out))
    assert runs[0].tobytes() == runs[1].tobytes()


def test_every_disturbance_choice_of_the_command_lines_builds_its_backend_config():
    """``--disturbances`` offers :data:`stack.dog.disturbances.DISTURBANCE_CHOICES` (no PyBullet
    import in the parsers): each name builds the backend config it stands for, and every preset
    names only real config fields."""
    import stack.dog.disturbances as d
    from stack.walk.run import default_backend_config

    assert d.DISTURBANCE_PRESETS is DISTURBANCE_PRESETS and d.DISTURBANCE_CHOICES == ("standard", "heavy", "off")
    fields = {f.name for f in dataclasses.fields(PyBulletBackendConfig)}
    for name in d.DISTURBANCE_CHOICES:
        cfg = default_backend_config(5, disturbances=name)
        assert cfg.seed == 5
        preset = DISTURBANCE_PRESETS.get(name, {})
        assert set(preset) <= fields
        for field, value in preset.items():
            assert getattr(cfg, field) == value, (name, field)
    assert default_backend_config(5, disturbances="off").slip_rate_per_s == PyBulletBackendConfig().slip_rate_per_s
    with pytest.raises(InvalidInputError, match="standard, heavy, off"):
        default_backend_config(5, disturbances="light")
