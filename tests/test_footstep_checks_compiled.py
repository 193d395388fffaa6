"""The footstep model's compiled per-candidate checks (``stack.walk.footholds``: reachability,
step-over, body clearance, the safety rules) against the vectorised numpy functions they replace
(``stance_ik``, ``Heightmap.height_at``, ``box_underside_in_world``, ``check_steps``): the same
verdict on every candidate, over random stances on every registered Table 3.1 terrain and the
flat board, including candidates off the map and at the rules' limits.
"""

from __future__ import annotations

import numpy as np
import pytest

from stack.dog.kinematics import stance_ik
from stack.terrain.registry import load_registered_heightmap
from stack.walk.body_targets import box_underside_in_world
from stack.walk.footholds import _SUPPORT, FootholdConfig, LittleDogFootstepModel, _all_poses, _safety_kernel
from stack.walk.stance import GAIT_ORDER, SafetyConfig, check_steps

_STANDING = np.array([[0.067, 0.074], [0.067, -0.074], [-0.067, 0.074], [-0.067, -0.074]])


def _reference_reachable(model: LittleDogFootstepModel, pos, rot, feet, margin: float) -> np.ndarray:
    if margin <= 0.0:
        return stance_ik(pos, rot, feet, model.params).all_reachable
    n = pos.shape[0]
    in_body = np.einsum("nji,nkj->nki", rot, feet - pos[:, None, :])
    out = in_body - model._hips
    out = in_body + margin * out / np.linalg.norm(out, axis=-1, keepdims=True)
    r = stance_ik(np.concatenate([pos, np.zeros((n, 3))]), np.concatenate([rot, np.broadcast_to(np.eye(3), (n, 3, 3))]),
                  np.concatenate([feet, out]), model.params).all_reachable
    return r[:n] & r[n:]


def _reference_step_over(model: LittleDogFootstepModel, liftoff, targets) -> np.ndarray:
    u = np.linspace(0.0, 1.0, 61)
    xy = liftoff[None, None, :2] + u[None, :, None] * (targets[:, None, :2] - liftoff[None, None, :2])
    h = model.heightmap.height_at(xy, outside=np.inf)
    top = np.maximum(liftoff[2], targets[:, 2]) - model.params.foot_radius_m
    return np.max(h, axis=1) - top <= model.config.max_step_over_m


def _reference_body_clear(model: LittleDogFootstepModel, pos, rot) -> np.ndarray:
    under, dz = box_underside_in_world(pos, rot, model.params)
    h = model.heightmap.height_at(under, outside=-np.inf)
    return np.min(pos[:, None, 2] + dz - h, axis=1) >= model.config.min_body_clearance_m


@pytest.mark.parametrize("terrain", ["modular_rocks", "truncated_rocks", "slopes", "flat"])
def test_compiled_checks_give_the_numpy_verdicts(terrain: str) -> None:
    hm = load_registered_heightmap(terrain)
    model = LittleDogFootstepModel(hm, np.array([2.0, 0.3]),
                                   config=FootholdConfig(reach_margin_m=0.01, min_body_clearance_m=0.005))
    rng = np.random.default_rng(7)
    x_max = hm.bounds_in_world[2]
    counts = {"reach": [0, 0], "step_over": [0, 0], "clear": [0, 0]}  # [agreeing True, agreeing False]
    for _ in range(120):
        # some stances reach past the far edge of the map (NaN heights, off-map candidates)
        base = np.array([rng.uniform(0.3, x_max - 0.02), rng.uniform(0.15, 0.45)])
        stance = np.column_stack([base + _STANDING + rng.normal(0.0, 0.02, (4, 2)), np.zeros(4)])
        stance[:, 2] = hm.height_at(stance[:, :2]) + 0.0103 + rng.normal(0.0, 0.005, 4)
        leg = int(rng.integers(4))
        targets = stance[leg] + np.array([rng.uniform(-0.05, 0.15), rng.uniform(-0.05, 0.05), 0.0]) \
            + rng.normal(0.0, 0.03, (20, 3))
        pos, rot, feet = _all_poses(stance, leg, np.ascontiguousarray(targets), model.config, hm)
        for margin in (0.0, 0.01, 0.02):
            got = model._reachable_with(pos, rot, feet, margin)
            want = _reference_reachable(model, pos, rot, feet, margin)
            np.testing.assert_array_equal(got, want)
            counts["reach"][0] += int(want.sum())
            counts["reach"][1] += int((~want).sum())
        got = model._step_over_ok(stance[leg], targets)
        want = _reference_step_over(model, stance[leg], targets)
        np.testing.assert_array_equal(got, want)
        counts["step_over"][0] += int(want.sum())
        counts["step_over"][1] += int((~want).sum())
        got = model._body_clear(pos, rot)
        want = _reference_body_clear(model, pos, rot)
        np.testing.assert_array_equal(got, want)
        counts["clear"][0] += int(want.sum())
        counts["clear"][1] += int((~want).sum())
    # the sample exercises both verdicts of every check (the rocks' step-over and clearance rules
    # bind; on flat ground and slopes only off-map candidates fail them)
    assert counts["reach"][0] > 100 and counts["reach"][1] > 100
    assert counts["step_over"][0] > 100 and counts["clear"][0] > 100
    if terrain in ("modular_rocks", "truncated_rocks"):
        assert counts["step_over"][1] > 0 and counts["clear"][1] > 0


def test_compiled_safety_rules_give_check_steps_verdicts() -> None:
    rng = np.random.default_rng(3)
    agree = [0, 0]
    for _ in range(1500):
        stance = np.column_stack([_STANDING + rng.normal(0.0, 0.03, (4, 2)), rng.normal(0.0, 0.02, 4)])
        leg = int(rng.integers(4))
        targets = stance[leg] + rng.normal(0.0, 0.08, (22, 3))
        cfg = SafetyConfig(min_incircle_radius_m=float(rng.uniform(0.02, 0.05)),
                           max_diagonal_distance_m=float(rng.uniform(0.25, 0.36)))
        want = check_steps(stance, leg, targets, cfg)["safe"]
        got = np.empty(len(targets), dtype=np.bool_)
        _safety_kernel(stance, leg, GAIT_ORDER[(GAIT_ORDER.index(leg) + 1) % 4], targets, _SUPPORT,
                       cfg.min_incircle_radius_m, cfg.max_diagonal_distance_m, got)
        np.testing.assert_array_equal(got, want)
        agree[0] += int(want.sum())
        agree[1] += int((~want).sum())
    assert agree[0] > 1000 and agree[1] > 1000


def test_compiled_stance_frames_give_numpy_means_and_yaw() -> None:
    from stack.walk.footholds import _FRONT, _HIND, stance_frames

    rng = np.random.default_rng(11)
    s = rng.normal(0.0, 0.2, (5000, 4, 3))
    origin, yaw = stance_frames(s)
    d = s[..., _FRONT, :2].mean(axis=-2) - s[..., _HIND, :2].mean(axis=-2)
    np.testing.assert_array_equal(origin, s[..., :, :2].mean(axis=-2))
    # numpy's arctan2 is a SIMD kernel on AVX-512 CPUs (numpy's X86_V4 dispatch) that differs from
    # libm's atan2 (the kernel's) by at most one unit in the last place; elsewhere they are equal
    np.testing.assert_array_max_ulp(yaw, np.arctan2(d[..., 1], d[..., 0]), maxulp=1)
    o1, y1 = stance_frames(s[3])
    assert o1.shape == (2,) and np.shape(y1) == ()
    np.testing.assert_array_equal(o1, origin[3])
    assert float(y1) == float(yaw[3])


def test_reach_slack_cost_only_adds_its_cost_to_steps_near_the_reach_limit() -> None:
    """``FootholdConfig.reach_slack_cost`` (off by default): the same candidates and verdicts,
    and the cost of exactly the valid steps that fail the reach test with the extra push
    ``reach_slack_m`` (the reference: the numpy IK) grows by ``reach_slack_cost``."""
    hm = load_registered_heightmap("modular_rocks")
    goal = np.array([2.0, 0.3])
    plain_cfg = FootholdConfig(reach_margin_m=0.01, min_body_clearance_m=0.005)
    plain = LittleDogFootstepModel(hm, goal, config=plain_cfg)
    soft_cfg = FootholdConfig(reach_margin_m=0.01, min_body_clearance_m=0.005, reach_slack_cost=0.5, reach_slack_m=0.01)
    soft = LittleDogFootstepModel(hm, goal, config=soft_cfg)
    assert FootholdConfig().reach_slack_cost == 0.0
    rng = np.random.default_rng(3)
    penalised = spared = 0
    for _ in range(40):
        base = np.array([rng.uniform(0.4, 1.8), rng.uniform(0.2, 0.4)])
        stance = np.column_stack([base + _STANDING + rng.normal(0.0, 0.01, (4, 2)), np.zeros(4)])
        stance[:, 2] = hm.height_at(stance[:, :2]) + 0.0103
        for leg in GAIT_ORDER:
            t0, c0, v0 = plain.candidates(stance, leg)
            t1, c1, v1 = soft.candidates(stance, leg)
            np.testing.assert_array_equal(t0, t1)
            np.testing.assert_array_equal(v0, v1)
            idx = np.flatnonzero(v0)
            if idx.size == 0:
                continue
            pos, rot, feet = _all_poses(stance, leg, np.ascontiguousarray(t0[idx]), plain_cfg)
            roomy = _reference_reachable(plain, pos[1:], rot[1:], feet[1:], 0.02).reshape(-1, 3).all(axis=1)
            np.testing.assert_allclose(c1[idx] - c0[idx], np.where(roomy, 0.0, 0.5), atol=1e-12)
            penalised += int((~roomy).sum())
            spared += int(roomy.sum())
    assert penalised > 0 and spared > 0
