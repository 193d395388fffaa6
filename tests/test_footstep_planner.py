"""The footstep planner (``planners.footstep``) and the LittleDog footstep model
(``stack.walk.footholds``), thesis §3.4.1.

* the generic weighted A* against an independent Dijkstra on a small synthetic lattice problem
  (weight 1: the optimum; weight w: at most w times it), multi-leg roots, budgets and statuses;
* crossings of the registered terrains, every step re-checked independently: gait order,
  foothold validity and resting height (against the PyBullet backend's function), foot
  separation, the safety monitor (``check_step``), the nominal body poses inside the support
  triangles and the IK at them (the scalar appendix A.1 solve);
* no plan, time and expansion limits, determinism, the step in place, config validation.
"""

from __future__ import annotations

import dataclasses

import heapq
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planners.footstep import (
    FootstepInputError,
    FootstepModel,
    FootstepPlannerConfig,
    plan_footsteps,
)
from stack.dog.kinematics import joint_angles_for_feet
from stack.dog.model import PARAMETERS, BodyPose
from stack.errors import InvalidInputError
from stack.terrain import heightmap_from_arrays
from stack.terrain.registry import load_registered_heightmap
from stack.walk.footholds import (
    POSE_NAMES,
    FootholdConfig,
    LittleDogFootstepModel,
    nominal_body_poses,
    plan_crossing,
    resting_heights,
    standing_stance,
)
from stack.walk.stance import FL, GAIT_ORDER, check_step, support_legs, triangle_margin

ROOT = Path(__file__).resolve().parents[1]


# =========================================================================== synthetic lattice
class LatticeModel:
    """Four feet on a 1-D lattice (x = unit * integer, fixed y per leg): a step moves the flight
    foot 0 (in place) .. ``max_move`` cells forward onto a cell that is not forbidden, keeping
    the feet within ``max_spread`` cells; landing on cell c costs ``extra[c]``. Goal: the centroid
    at or beyond ``goal_cell``. Heuristic: remaining centroid distance over the largest centroid
    advance per step (``max_move / 4`` cells) -- consistent, since every step costs >= 1."""

    gait_order = GAIT_ORDER

    def __init__(self, extra: np.ndarray, forbidden: np.ndarray, goal_cell: float, *, max_move: int = 3,
                 max_spread: int = 4, unit: float = 0.01) -> None:
        self.extra, self.forbidden, self.goal_cell = extra, forbidden, goal_cell
        self.max_move, self.max_spread, self.unit = max_move, max_spread, unit
        self.calls = 0

    def cells(self, stance: np.ndarray) -> np.ndarray:
        return np.rint(stance[:, 0] / self.unit).astype(int)

    def moves(self, cells: np.ndarray, leg: int) -> list[tuple[int, float]]:
        """``(new cell, extra cost)`` of every valid move (shared with the reference Dijkstra)."""
        out = []
        for m in range(self.max_move + 1):
            c = cells[leg] + m
            if c >= len(self.extra) or (m > 0 and self.forbidden[c]):
                continue
            after = cells.copy()
            after[leg] = c
            if after.max() - after.min() > self.max_spread:
                continue
            out.append((c, 0.0 if m == 0 else float(self.extra[c])))
        return out

    def candidates(self, stance, leg):
        self.calls += 1
        cells = self.cells(stance)
        ok = dict(self.moves(cells, leg))
        c = cells[leg] + np.arange(self.max_move + 1)  # every displacement is offered; invalid ones flagged
        targets = np.column_stack([c * self.unit, np.full(c.size, stance[leg, 1]), np.zeros(c.size)])
        costs = np.array([ok.get(int(cc), 1.0) for cc in c])
        valid = np.array([int(cc) in ok for cc in c])
        return targets, costs, valid

    def at_goal(self, stance) -> bool:
        return self.cells(stance).mean() >= self.goal_cell - 1e-9

    def heuristic(self, stance) -> float:
        return max(0.0, self.goal_cell - self.cells(stance).mean()) / (self.max_move / 4.0)


def lattice_start(cells=(1, 1, 0, 0), unit=0.01) -> np.ndarray:
    y = (0.07, -0.07, 0.07, -0.07)
    return np.array([[c * unit, yy, 0.0] for c, yy in zip(cells, y)])


def dijkstra_optimum(model: LatticeModel, start_cells, first_legs) -> float:
    """Uniform-cost search over the exact lattice states (cells, gait index)."""
    gait = model.gait_order
    heap = [(0.0, i, tuple(start_cells), gait.index(f)) for i, f in enumerate(first_legs)]
    heapq.heapify(heap)
    done = set()
    counter = len(heap)
    while heap:
        g, _, cells, gi = heapq.heappop(heap)
        if (cells, gi) in done:
            continue
        done.add((cells, gi))
        if np.mean(cells) >= model.goal_cell - 1e-9:
            return g
        leg = gait[gi]
        arr = np.array(cells)
        for c, extra in model.moves(arr, leg):
            nxt = list(cells)
            nxt[leg] = c
            counter += 1
            heapq.heappush(heap, (g + 1.0 + extra, counter, tuple(nxt), (gi + 1) % 4))
    return math.inf


def random_lattice(seed: int, n_cells: int = 18) -> LatticeModel:
    rng = np.random.default_rng(seed)
    extra = np.round(rng.uniform(0.0, 1.5, n_cells), 3)
    forbidden = rng.random(n_cells) < 0.2
    forbidden[:3] = False
    return LatticeModel(extra, forbidden, goal_cell=n_cells - 6.0)


def replay_cost(model: LatticeModel, plan) -> float:
    cost = 0.0
    for i in range(plan.n_steps):
        before = model.cells(plan.stances[i])
        after = model.cells(plan.stances[i + 1])
        leg = int(plan.legs[i])
        assert np.all(np.delete(before, leg) == np.delete(after, leg))
        moves = dict(model.moves(before, leg))
        assert after[leg] in moves
        cost += 1.0 + moves[after[leg]]
    return cost


def test_lattice_model_satisfies_the_protocol():
    assert isinstance(random_lattice(0), FootstepModel)


@pytest.mark.parametrize("seed", range(8))
def test_weight_one_finds_the_optimum(seed):
    model = random_lattice(seed)
    start = lattice_start()
    opt = dijkstra_optimum(model, model.cells(start), (FL,))
    plan = plan_footsteps(model, start, FL, FootstepPlannerConfig(weight=1.0, max_expansions=200_000, time_limit_s=60))
    if math.isinf(opt):
        assert plan.status == "no_plan"
        return
    assert plan.found
    assert plan.cost == pytest.approx(opt, abs=1e-9)
    assert replay_cost(model, plan) == pytest.approx(plan.cost, abs=1e-9)
    assert model.at_goal(plan.stances[-1])


@pytest.mark.parametrize("weight", [1.5, 2.0, 4.0])
def test_inflated_weight_is_within_its_bound(weight):
    found = 0
    for seed in range(8):
        model = random_lattice(seed)
        start = lattice_start()
        opt = dijkstra_optimum(model, model.cells(start), (FL,))
        plan = plan_footsteps(model, start, FL, FootstepPlannerConfig(weight=weight, max_expansions=200_000,
                                                                       time_limit_s=60))
        assert plan.found == math.isfinite(opt)
        if plan.found:
            found += 1
            assert opt - 1e-9 <= plan.cost <= weight * opt + 1e-9
            assert replay_cost(model, plan) == pytest.approx(plan.cost, abs=1e-9)
    assert found >= 4


def test_several_first_legs_search_from_all_roots():
    for seed in range(4):
        model = random_lattice(seed)
        start = lattice_start()
        opt = dijkstra_optimum(model, model.cells(start), GAIT_ORDER)
        plan = plan_footsteps(model, start, GAIT_ORDER, FootstepPlannerConfig(weight=1.0, max_expansions=200_000,
                                                                              time_limit_s=60))
        assert plan.cost == pytest.approx(opt, abs=1e-9)
        if plan.found and plan.n_steps:
            first = GAIT_ORDER.index(int(plan.legs[0]))
            assert [int(x) for x in plan.legs] == [GAIT_ORDER[(first + i) % 4] for i in range(plan.n_steps)]


def test_lattice_step_in_place_when_the_leg_cannot_advance():
    # the front-left foot is already max_spread ahead of the hind feet: it can only step in place
    model = LatticeModel(np.zeros(30), np.zeros(30, dtype=bool), goal_cell=10.0, max_spread=4)
    start = lattice_start(cells=(4, 2, 0, 0))
    plan = plan_footsteps(model, start, FL, FootstepPlannerConfig(weight=1.0))
    assert plan.found and plan.in_place[0] and int(plan.legs[0]) == FL
    assert not plan.in_place[1:].all()


def test_start_at_goal_is_an_empty_plan():
    model = LatticeModel(np.zeros(10), np.zeros(10, dtype=bool), goal_cell=0.0)
    plan = plan_footsteps(model, lattice_start(), FL)
    assert plan.found and plan.n_steps == 0 and plan.cost == 0.0 and plan.stances.shape == (1, 4, 3)


def test_lattice_no_plan_when_a_wall_blocks_every_foot():
    forbidden = np.zeros(30, dtype=bool)
    forbidden[6:11] = True  # five cells: wider than max_move
    model = LatticeModel(np.zeros(30), forbidden, goal_cell=15.0)
    # exhausting the reachable lattice takes a few seconds: a wall-clock limit far above that, so
    # the verdict does not depend on the machine's load
    plan = plan_footsteps(model, lattice_start(), FL, FootstepPlannerConfig(time_limit_s=120.0))
    assert plan.status == "no_plan" and not plan.found
    assert plan.legs.shape == (0,) and plan.targets.shape == (0, 3) and plan.stances.shape == (0, 4, 3)
    assert math.isinf(plan.cost) and plan.expansions > 0


def test_expansion_limit_and_time_limit_statuses():
    model = random_lattice(1, n_cells=60)
    plan = plan_footsteps(model, lattice_start(), FL, FootstepPlannerConfig(weight=1.0, max_expansions=7))
    assert plan.status == "expansion_limit" and plan.expansions == 7 and model.calls == 7
    plan = plan_footsteps(model, lattice_start(), FL, FootstepPlannerConfig(weight=1.0, time_limit_s=1e-9))
    assert plan.status == "time_limit" and plan.expansions == 0


def test_model_answers_are_checked():
    class Bad(LatticeModel):
        def candidates(self, stance, leg):
            t, c, v = super().candidates(stance, leg)
            return t, -np.ones_like(c), v

    with pytest.raises(FootstepInputError, match="model.candidates"):
        plan_footsteps(Bad(np.zeros(10), np.zeros(10, dtype=bool), goal_cell=5.0), lattice_start(), FL)


@pytest.mark.parametrize("kwargs, field", [
    ({"weight": 0.5}, "weight"), ({"weight": math.nan}, "weight"), ({"time_limit_s": 0.0}, "time_limit_s"),
    ({"time_limit_s": -1.0}, "time_limit_s"), ({"max_expansions": 0}, "max_expansions"),
    ({"max_expansions": 2.5}, "max_expansions"), ({"position_bin_m": 0.0}, "position_bin_m"),
    ({"step_cost": math.inf}, "step_cost"), ({"step_cost": True}, "step_cost"),
])
def test_planner_config_rejects_bad_values(kwargs, field):
    with pytest.raises(FootstepInputError) as err:
        FootstepPlannerConfig(**kwargs)
    assert err.value.field == field and isinstance(err.value, ValueError)


def test_plan_footsteps_rejects_bad_arguments():
    model = random_lattice(0)
    with pytest.raises(FootstepInputError, match="first_leg"):
        plan_footsteps(model, lattice_start(), 4)
    with pytest.raises(FootstepInputError, match="first_leg"):
        plan_footsteps(model, lattice_start(), (0, 0))
    with pytest.raises(FootstepInputError, match="start_stance"):
        plan_footsteps(model, np.zeros((3, 3)), FL)
    with pytest.raises(FootstepInputError, match="config"):
        plan_footsteps(model, lattice_start(), FL, {"weight": 2})


# =========================================================================== LittleDog model
def crossing_goal(hm) -> tuple[float, float]:
    x0, y0, x1, y1 = hm.bounds_in_world
    return (min(2.1, x1 - 0.25), 0.5 * (y0 + y1))


@pytest.fixture(scope="module")
def rocks_model():
    hm = load_registered_heightmap("modular_rocks")
    return hm, LittleDogFootstepModel(hm, crossing_goal(hm))


def check_plan_steps(hm, model: LittleDogFootstepModel, plan, first_leg: int) -> None:
    """Every step of ``plan`` is valid, checked as independently of the model as possible."""
    from stack.dog.pybullet_backend import resting_foot_heights

    cfg = model.config
    assert plan.found
    n = plan.n_steps
    start = GAIT_ORDER.index(first_leg)
    assert [int(x) for x in plan.legs] == [GAIT_ORDER[(start + i) % 4] for i in range(n)]
    in_place = plan.in_place
    for i in range(n):
        before, after, leg, target = plan.stances[i], plan.stances[i + 1], int(plan.legs[i]), plan.targets[i]
        expected = before.copy()
        expected[leg] = target
        assert np.array_equal(after, expected)
        if not in_place[i]:
            ok, cost = model.foothold_at(target[None, :2])
            assert ok[0] and np.isfinite(cost[0])
            z = resting_foot_heights(hm, target[None, :2], PARAMETERS.foot_radius_m)[0]
            assert target[2] == pytest.approx(z, abs=1e-9)
        others = np.delete(before, leg, axis=0)
        assert np.hypot(*(others[:, :2] - target[:2]).T).min() >= cfg.min_foot_separation_m - 1e-9
        verdict = check_step(before, leg, target)
        assert verdict.safe, (i, verdict)
        poses = nominal_body_poses(before, leg, target[None], cfg, heightmap=hm)
        support = before[list(support_legs(leg))]
        lift_pos, lift_rot = poses["lift_off"]
        assert triangle_margin(lift_pos[:2], support) >= cfg.body_support_margin_m - 1e-9
        touch_pos = poses["touchdown"][0][0]
        assert triangle_margin(touch_pos[:2], support) >= cfg.body_support_margin_m - 1e-9
        assert np.allclose(poses["rest"][0][0][:2], after[:, :2].mean(axis=0))
        # the scalar appendix A.1 solve (not the vectorised path the model used) finds joint angles
        joint_angles_for_feet(BodyPose.from_rotation(lift_pos, lift_rot), before)
        for name in POSE_NAMES:
            pos, rot = poses[name]
            joint_angles_for_feet(BodyPose.from_rotation(pos[0], rot[0]), after)
    assert model.at_goal(plan.stances[-1])
    assert np.hypot(*(plan.stances[-1][:, :2].mean(axis=0) - model.goal_xy)) <= model.goal_radius_m + 1e-12


@pytest.mark.parametrize("name", ["flat", "modular_rocks", "truncated_rocks", "slopes"])
def test_crossings_of_the_registered_terrains_are_valid_step_by_step(name):
    hm = load_registered_heightmap(name)
    goal = crossing_goal(hm)
    model = LittleDogFootstepModel(hm, goal)
    start = standing_stance(hm, (0.3, 0.305))
    plan = plan_crossing(hm, start, goal, model=model)
    assert plan.found, plan.status
    assert plan.planning_time_s < FootstepPlannerConfig().time_limit_s
    check_plan_steps(hm, model, plan, FL)
    moved = np.linalg.norm(plan.targets[:, :2] - plan.stances[np.arange(plan.n_steps), plan.legs, :2], axis=1)
    distance = goal[0] - 0.3
    assert plan.n_steps <= distance / 0.02  # at least 2 cm of body advance per step on average
    assert moved[~plan.in_place].mean() >= 0.12  # long strides


def test_replan_from_every_leg_after_a_slip_is_valid(rocks_model):
    hm, model = rocks_model
    plan = plan_crossing(hm, standing_stance(hm, (0.3, 0.305)), model.goal_xy, model=model)
    k = plan.n_steps // 2
    stance = plan.stances[k].copy()
    stance[:, 0] += np.array([0.01, -0.01, 0.005, 0.0])
    stance[:, 2] = resting_heights(hm, stance[:, :2], PARAMETERS.foot_radius_m)
    order = GAIT_ORDER[GAIT_ORDER.index(int(plan.legs[k])):] + GAIT_ORDER[:GAIT_ORDER.index(int(plan.legs[k]))]
    replan = plan_crossing(hm, stance, model.goal_xy, model=model, first_leg=order)
    assert replan.found
    check_plan_steps(hm, model, replan, int(replan.legs[0]))


def test_plans_are_deterministic(rocks_model):
    hm, model = rocks_model
    start = standing_stance(hm, (0.27, 0.33))
    a = plan_crossing(hm, start, model.goal_xy, model=model)
    b = plan_crossing(hm, start, model.goal_xy, model=LittleDogFootstepModel(hm, model.goal_xy))
    assert a.found and a.status == b.status and a.expansions == b.expansions and a.generated == b.generated
    assert np.array_equal(a.legs, b.legs) and np.array_equal(a.targets, b.targets) and a.cost == b.cost


def test_heuristic_is_steps_over_the_body_advance(rocks_model):
    hm, model = rocks_model
    stance = standing_stance(hm, (0.3, 0.305))
    d = np.hypot(*(stance[:, :2].mean(axis=0) - model.goal_xy)) - model.goal_radius_m
    assert model.heuristic(stance) == pytest.approx(d / (model.config.max_stride_m / 4.0))
    at_goal = stance.copy()
    at_goal[:, :2] += model.goal_xy - stance[:, :2].mean(axis=0)
    assert model.at_goal(at_goal) and model.heuristic(at_goal) == 0.0


def test_candidates_include_the_step_in_place_and_flag_invalid_ones(rocks_model):
    hm, model = rocks_model
    stance = standing_stance(hm, (0.3, 0.305))
    info = model.explain(stance, FL)
    targets, costs, valid = model.candidates(stance, FL)
    assert np.array_equal(targets, info["targets"]) and np.array_equal(valid, info["valid"])
    assert np.array_equal(targets[-1], stance[FL])  # the step in place
    assert np.all(np.isinf(costs[~valid])) and np.all(costs[valid] >= 0.0)
    assert np.array_equal(valid, info["foothold"] & info["separation"] & info["safety"] & info["ik"])
    assert valid[:-1].sum() >= 5


def test_step_reachable_agrees_with_the_plan(rocks_model):
    hm, model = rocks_model
    plan = plan_crossing(hm, standing_stance(hm, (0.3, 0.305)), model.goal_xy, model=model)
    for i in range(0, plan.n_steps, 5):
        before, leg, target = plan.stances[i], int(plan.legs[i]), plan.targets[i]
        assert model.step_reachable(before, leg, target, look_ahead=True)
        too_far = target + np.array([0.25, 0.0, 0.0])
        assert not model.step_reachable(before, leg, too_far)
    with pytest.raises(InvalidInputError, match="leg"):
        model.step_reachable(plan.stances[0], 4, plan.targets[0])


def pit_with_a_post(res=0.005):
    """Flat ground with a 15 cm deep pit ahead of the front-left foot, which stands on a 3 cm post
    in the pit: from the start, the pit covers every foothold the foot could step to."""
    nx, ny = int(1.2 / res) + 1, int(0.6 / res) + 1
    X, Y = np.meshgrid(np.arange(nx) * res, np.arange(ny) * res)
    H = np.zeros((ny, nx))
    H[(X >= 0.30) & (X <= 0.55) & (Y >= 0.32) & (Y <= 0.44)] = -0.15
    H[(np.abs(X - 0.365) <= 0.015 + 1e-9) & (np.abs(Y - 0.375) <= 0.015 + 1e-9)] = 0.0
    hm = heightmap_from_arrays(H, res, (0.0, 0.0), name="pit")
    stance = np.array([[0.365, 0.375, 0.0], [0.365, 0.225, 0.0], [0.235, 0.375, 0.0], [0.235, 0.225, 0.0]])
    stance[:, 2] = resting_heights(hm, stance[:, :2], PARAMETERS.foot_radius_m)
    return hm, stance


def test_a_foot_that_cannot_advance_steps_in_place():
    hm, start = pit_with_a_post()
    goal = (0.95, 0.3)
    model = LittleDogFootstepModel(hm, goal)
    info = model.explain(start, FL)
    assert info["valid"][-1]  # in place
    advance = info["targets"][info["valid"], 0] - start[FL, 0]
    assert np.all(advance <= 0.01)  # nothing valid ahead: the pit
    plan = plan_crossing(hm, start, goal, model=model)
    assert plan.found and plan.in_place[0] and int(plan.legs[0]) == FL
    assert plan.targets[0].tolist() == start[FL].tolist()
    check_plan_steps(hm, model, plan, FL)


def posts_in_a_pit(res=0.005):
    """The four feet on 3 cm posts in a 30 cm deep pit; flat ground 33 cm ahead: no plan."""
    nx, ny = int(1.0 / res) + 1, int(0.6 / res) + 1
    X, Y = np.meshgrid(np.arange(nx) * res, np.arange(ny) * res)
    H = np.full((ny, nx), -0.3)
    stance = np.array([[0.365, 0.375, 0.0], [0.365, 0.225, 0.0], [0.235, 0.375, 0.0], [0.235, 0.225, 0.0]])
    for x, y, _ in stance:
        H[(np.abs(X - x) <= 0.015 + 1e-9) & (np.abs(Y - y) <= 0.015 + 1e-9)] = 0.0
    H[X >= 0.7] = 0.0
    hm = heightmap_from_arrays(H, res, (0.0, 0.0), name="posts")
    stance[:, 2] = resting_heights(hm, stance[:, :2], PARAMETERS.foot_radius_m)
    return hm, stance


def test_no_plan_when_the_feet_cannot_leave_their_posts():
    hm, start = posts_in_a_pit()
    plan = plan_crossing(hm, start, (0.85, 0.3), planner_config=FootstepPlannerConfig(max_expansions=20_000,
                                                                                     time_limit_s=30.0))
    assert plan.status == "no_plan" and not plan.found and plan.n_steps == 0
    assert 0 < plan.expansions < 20_000


def test_time_limit_is_honoured(rocks_model):
    hm, model = rocks_model
    start = standing_stance(hm, (0.3, 0.305))
    limit = 0.005
    plan = plan_crossing(hm, start, model.goal_xy, model=model,
                         planner_config=FootstepPlannerConfig(weight=1.0, time_limit_s=limit))
    assert plan.status == "time_limit" and not plan.found and plan.n_steps == 0
    assert limit <= plan.planning_time_s < limit + 0.05  # at most one expansion past the limit
    plan = plan_crossing(hm, start, model.goal_xy, model=model,
                         planner_config=FootstepPlannerConfig(weight=1.0, max_expansions=10))
    assert plan.status == "expansion_limit" and plan.expansions == 10


def test_resting_heights_match_the_pybullet_backend(rocks_model):
    from stack.dog.pybullet_backend import resting_foot_heights

    hm, _ = rocks_model
    rng = np.random.default_rng(3)
    xy = np.column_stack([rng.uniform(0.05, 2.4, 300), rng.uniform(0.05, 0.56, 300)])
    ours = resting_heights(hm, xy, PARAMETERS.foot_radius_m)
    theirs = resting_foot_heights(hm, xy, PARAMETERS.foot_radius_m)
    assert np.max(np.abs(ours - theirs)) < 1e-12
    assert np.isnan(resting_heights(hm, [[-1.0, 0.3]], PARAMETERS.foot_radius_m)[0])


def test_foothold_map_limits_and_costs(rocks_model):
    hm, model = rocks_model
    fm, cfg = model.map, model.config
    v = fm.valid
    assert 0.2 < v.mean() < 0.9
    assert np.all(fm.slope_rad[v] <= cfg.slope_limit_rad) and np.all(fm.roughness_m[v] <= cfg.roughness_limit_m)
    assert np.all(fm.edge_m[v] <= cfg.edge_limit_m) and np.all(np.isinf(fm.cost[~v])) and np.all(fm.cost[v] >= 0)
    assert not v[:, :3].any() and not v[:3].any()  # the border
    # a snapped foothold is a valid one within the snap radius
    iy, ix = np.nonzero(fm.snap >= 0)
    pick = np.random.default_rng(0).choice(len(iy), 500, replace=False)
    s = fm.snap[iy[pick], ix[pick]]
    sy, sx = np.divmod(s, hm.nx)
    assert v[sy, sx].all()
    assert np.all(np.hypot(sx - ix[pick], sy - iy[pick]) * hm.resolution_m <= cfg.snap_radius_m + 1e-9)
    # the drop limit: within the edge radius the resting surface falls at most drop_limit_m from a
    # valid foothold (brute force over 300 valid cells), and it removes footholds on the rocks
    R, res = fm.resting_m, hm.resolution_m
    n = int(cfg.edge_radius_m / res + 1e-9)
    vy, vx = np.nonzero(v)
    pick = np.random.default_rng(1).choice(len(vy), 300, replace=False)
    for iy, ix in zip(vy[pick], vx[pick]):
        win = [R[iy + dy, ix + dx] for dy in range(-n, n + 1) for dx in range(-n, n + 1)
               if dx * dx + dy * dy <= (cfg.edge_radius_m / res) ** 2 + 1e-9]
        assert R[iy, ix] - min(win) <= cfg.drop_limit_m + 1e-12
    # each of the two our-addition limits removes footholds the other leaves (so neither is idle)
    no_drop = LittleDogFootstepModel(hm, model.goal_xy, config=dataclasses.replace(cfg, drop_limit_m=None))
    no_contact = LittleDogFootstepModel(hm, model.goal_xy, config=dataclasses.replace(cfg, contact_slope_limit_rad=None))
    neither = LittleDogFootstepModel(hm, model.goal_xy, config=dataclasses.replace(cfg, drop_limit_m=None, contact_slope_limit_rad=None))
    for relaxed in (no_drop, no_contact):
        assert not (v & ~relaxed.map.valid).any() and not (relaxed.map.valid & ~neither.map.valid).any()
    assert neither.map.valid.sum() > no_drop.map.valid.sum() and neither.map.valid.sum() > no_contact.map.valid.sum()
    assert no_contact.map.valid.sum() > v.sum()
    # the contact-slope limit: within the edge radius of a valid foothold no gradient of the
    # resting surface is steeper than the limit (brute force by central differences)
    gy, gx = np.gradient(R, res)
    steep = np.arctan(np.hypot(gx, gy))
    for iy, ix in zip(vy[pick], vx[pick]):
        win = [steep[iy + dy, ix + dx] for dy in range(-n, n + 1) for dx in range(-n, n + 1)
               if dx * dx + dy * dy <= (cfg.edge_radius_m / res) ** 2 + 1e-9]
        assert max(win) <= cfg.contact_slope_limit_rad + 1e-12
    # a flat board is valid everywhere away from its border and free
    flat = LittleDogFootstepModel(load_registered_heightmap("flat"), (1.5, 0.3))
    inner = flat.map.valid[10:-10, 10:-10]
    assert inner.all() and np.all(flat.map.cost[10:-10, 10:-10] < 1e-12)


@pytest.mark.parametrize("resolution_m, radius_m", [(0.005, 0.0075), (0.01, 0.01), (0.01, 0.015)])
def test_interior_cost_marks_the_rim_of_valid_regions(resolution_m, radius_m):
    from stack.walk.footholds import foothold_map

    hm = load_registered_heightmap("modular_rocks")
    if hm.resolution_m != resolution_m:  # the crossings plan on the backend's 1 cm surface
        hm = hm.resampled(resolution_m)
    assert hm.resolution_m == pytest.approx(resolution_m)
    cfg = FootholdConfig(interior_cost=0.4, interior_radius_m=radius_m)
    base, fm = foothold_map(hm), foothold_map(hm, cfg)
    v = base.valid
    assert np.array_equal(fm.valid, v)  # a cost, not a limit
    extra = np.zeros(v.shape)
    extra[v] = fm.cost[v] - base.cost[v]
    # brute force: a valid cell pays the extra cost iff a cell centre within the radius is invalid
    reach = radius_m / resolution_m
    n = int(reach + 1e-9)
    padded = np.pad(v, n, constant_values=True)  # (the map's border cells are invalid anyway)
    ny, nx = v.shape
    rim = np.zeros_like(v)
    for dy in range(-n, n + 1):
        for dx in range(-n, n + 1):
            if dx * dx + dy * dy <= reach * reach + 1e-9:
                rim |= ~padded[n + dy:n + dy + ny, n + dx:n + dx + nx]
    rim &= v
    assert np.allclose(extra[rim], 0.4) and np.allclose(extra[v & ~rim], 0.0)
    assert 0.05 < rim.sum() / v.sum() < 0.95  # both kinds exist on the rocks
    # the foothold adjustment now prefers the inside: fewer snapped footholds on the rim
    snapped = lambda m: m.snap[m.snap >= 0]  # noqa: E731
    assert rim.flat[snapped(fm)].mean() < rim.flat[snapped(base)].mean()


@pytest.mark.parametrize("kwargs, field", [
    ({"interior_cost": -0.1}, "interior_cost"), ({"interior_radius_m": math.inf}, "interior_radius_m"),
    ({"slope_limit_rad": 0.0}, "slope_limit_rad"), ({"slope_limit_rad": 2.0}, "slope_limit_rad"),
    ({"roughness_limit_m": -0.01}, "roughness_limit_m"), ({"edge_limit_m": math.nan}, "edge_limit_m"),
    ({"snap_radius_m": -0.01}, "snap_radius_m"), ({"contact_slope_limit_rad": -1.0}, "contact_slope_limit_rad"),
    ({"contact_slope_limit_rad": math.nan}, "contact_slope_limit_rad"), ({"forward_m": ()}, "forward_m"),
    ({"forward_m": (0.05, -0.02)}, "forward_m"), ({"backward_m": (0.03,)}, "backward_m"),
    ({"lateral_m": (0.03,)}, "lateral_m"), ({"lateral_m": [0.0]}, "lateral_m"),
    ({"nominal_body_height_m": 0.0}, "nominal_body_height_m"), ({"max_stride_m": 0.0}, "max_stride_m"),
    ({"heading_cost": -1.0}, "heading_cost"), ({"check_ik": 1}, "check_ik"), ({"safety": None}, "safety"),
])
def test_foothold_config_rejects_bad_values(kwargs, field):
    with pytest.raises(InvalidInputError) as err:
        FootholdConfig(**kwargs)
    assert err.value.field == field


def test_model_and_plan_crossing_reject_bad_arguments(rocks_model):
    hm, model = rocks_model
    start = standing_stance(hm, (0.3, 0.305))
    with pytest.raises(InvalidInputError, match="goal_xy"):
        LittleDogFootstepModel(hm, (1.0,))
    with pytest.raises(InvalidInputError, match="goal_radius_m"):
        LittleDogFootstepModel(hm, (1.0, 0.3), goal_radius_m=0.0)
    with pytest.raises(InvalidInputError, match="heightmap"):
        LittleDogFootstepModel(np.zeros((5, 5)), (1.0, 0.3))
    with pytest.raises(InvalidInputError, match="first_leg"):
        plan_crossing(hm, start, model.goal_xy, model=model, first_leg=7)
    with pytest.raises(InvalidInputError, match="start_stance"):
        plan_crossing(hm, start[:3], model.goal_xy, model=model)
    with pytest.raises(InvalidInputError, match="xy_in_world"):
        standing_stance(hm, (-1.0, 0.3))


def test_bench_script_quick():
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_footstep.py"), "--quick"],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "found" in proc.stdout and "crossing median" in proc.stdout
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_footstep.py"), "--quick", "--crossing-settings"],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "crossing settings: weight 3.0, 6000 expansions" in proc.stdout and "found" in proc.stdout
