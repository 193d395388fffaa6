"""Crossing a terrain: sequential execution with replanning (thesis §3.4.1; issue 6 §4, §6).

Short DIRECT crossings on flat ground, the CLI contract (JSON fields, exit codes 2 and 3), the
trace and the fig. 1.6 picture, determinism with the walking disturbances on.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from stack.cli.main import main
from stack.errors import InvalidInputError


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


FIELDS = {"reached", "sim_time_s", "planner_invocations", "planning_time_s", "steps", "falls", "speed_cm_s"}


def test_flat_crossing_reaches_the_goal_and_draws_fig_1_6(capsys, tmp_path):
    trace = tmp_path / "cross.npz"
    code, out, err = run(capsys, "dog", "cross", "flat", "--start", 0.3, 0.305, 0, "--goal", 0.7, 0.305,
                         "--no-disturbances", "--json", "--trace", trace)
    assert err == "" and code == 0, err
    r = json.loads(out)
    assert FIELDS <= set(r)
    assert r["reached"] is True and r["falls"] == 0 and r["status"] == "reached"
    assert r["planner_invocations"] == 1  # no disturbance: one plan is enough (thesis §3.4.1)
    assert r["final_distance_m"] <= 0.05
    assert r["speed_cm_s"] == pytest.approx(40.0 / r["sim_time_s"], rel=1e-3)
    assert r["steps"] >= 8 and 0 < r["planning_time_s"] < r["sim_time_s"]

    from stack.walk.trace import load_crossing_trace

    t = load_crossing_trace(trace)
    assert t.num_steps == r["steps"] and t.num_plans == 1
    assert np.all(np.diff(t.tick_time_s) > 0)
    # the body ends within the goal radius, and the legs followed the gait sequence
    assert np.linalg.norm(t.body_position_in_world_m[-1, :2] - [0.7, 0.305]) <= 0.05
    from stack.walk.stance import GAIT_ORDER

    legs = list(t.step_leg)
    k = GAIT_ORDER.index(legs[0])
    assert legs == [GAIT_ORDER[(k + i) % 4] for i in range(len(legs))]
    png = tmp_path / "cross.png"
    code, out, _ = run(capsys, "dog", "show", trace, "--out", png)
    assert code == 0 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_same_seed_same_crossing_with_disturbances(capsys):
    argv = ("dog", "cross", "flat", "--start", 0.3, 0.305, 0, "--goal", 0.55, 0.305, "--seed", 3, "--json")
    runs = []
    for _ in range(2):
        code, out, _ = run(capsys, *argv)
        r = json.loads(out)
        for key in ("planning_time_s", "execution_wall_s", "realtime_factor", "wall_s"):
            r.pop(key)
        runs.append(r)
    assert runs[0] == runs[1]


@pytest.mark.parametrize("argv, needle", [
    (["dog", "cross", "no_such_terrain", "--start", "0.3", "0.3", "0", "--goal", "1", "0.3"], "unknown terrain"),
    (["dog", "cross", "flat", "--start", "0.3", "0.3", "0", "--goal", "9", "0.3"], "goal"),
    (["dog", "cross", "flat", "--start", "-5", "0.3", "0", "--goal", "1", "0.3"], "start"),
    (["dog", "cross", "flat", "--start", "0.3", "x", "0", "--goal", "1", "0.3"], "--start"),
    (["dog", "cross", "flat", "--start", "0.3", "0.3", "0", "--goal", "1", "0.3", "--goal-radius", "0"], "--goal-radius"),
    (["dog", "cross", "flat", "--start", "0.3", "0.3", "0", "--goal", "1", "0.3", "--seed", "-1"], "--seed"),
    (["dog", "cross", "flat", "--start", "0.3", "0.3", "0", "--goal", "1", "0.3", "--disturbances", "mild"], "--disturbances"),
    (["dog", "show", "missing.npz", "--out", "x.png"], "missing.npz"),
])
def test_bad_input_is_one_line_exit_2(capsys, argv, needle):
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == ""
    assert needle in err and err.strip().count("\n") == 0 and "Traceback" not in err


def test_no_plan_from_the_start_is_exit_3_with_the_same_json(capsys, tmp_path):
    from stack.terrain.heightmap import heightmap_from_arrays, save_heightmap

    h = np.zeros((61, 121))
    h[:, 60:66] = 0.4  # a 40 cm wall across the board: no foothold sequence crosses it
    path = save_heightmap(heightmap_from_arrays(h, 0.01, (0.0, 0.0), name="wall"), tmp_path / "wall.npz")
    code, out, err = run(capsys, "dog", "cross", path, "--start", 0.3, 0.3, 0, "--goal", 1.0, 0.3, "--json")
    assert code == 3, err
    r = json.loads(out)
    assert FIELDS <= set(r) and r["reached"] is False and r["status"] == "no_plan"
    assert r["planner_invocations"] == 1 and r["steps"] == 0 and r["sim_time_s"] == 0.0


def test_dead_end_check_passes_ordinary_steps():
    """CrossingConfig.dead_end_check (off by default): ordinary steps pass it, a trap step is
    refused (by the rules or the check), and a flat crossing with it on still needs one plan."""
    from stack.terrain.registry import load_registered_heightmap
    from stack.walk.crossing import CrossingConfig, PlannedStep, _unsafe_reason
    from stack.walk.footholds import LittleDogFootstepModel

    hm = load_registered_heightmap("flat")
    model = LittleDogFootstepModel(hm, (1.5, 0.305))
    stance = np.array([[0.3667, 0.385, 0.0103], [0.3667, 0.225, 0.0103], [0.2333, 0.385, 0.0103], [0.2333, 0.225, 0.0103]])
    cfg = CrossingConfig(dead_end_check=True, reach_check=False)
    ok = PlannedStep(leg=0, target=stance[0] + [0.06, 0.0, 0.0])
    assert _unsafe_reason(stance, ok, cfg, model, None) == ("", None)
    # FL onto the FR-HR side line: the rules of this step hold (its support triangle is FR-HL-HR),
    # but afterwards every leg's support triangle is degenerate or tiny
    trap = PlannedStep(leg=0, target=np.array([0.30, 0.305, 0.0103]))
    reason, _ = _unsafe_reason(stance, trap, cfg, model, None)
    assert reason in ("dead_end", "next_incircle", "incircle")
    from stack.walk.run import run_crossing

    summary, _ = run_crossing(hm, start=(0.3, 0.305, 0.0), goal_xy=(0.6, 0.305), config=CrossingConfig(dead_end_check=True),
                              backend_config=__import__("stack.walk.run", fromlist=["x"]).default_backend_config(0, disturbances=False),
                              record=False)
    assert summary["reached"] and summary["planner_invocations"] == 1


def _settled_stance(backend, half_width_m: float):
    """Stand the robot at (0.3, 0.3) heading +x with the given half width, settle 0.3 s, and
    return the terrain surface and the measured stance."""
    from stack.dog.backend import JointCommand
    from stack.dog.pybullet_backend import standing_start
    from stack.walk.executor import measured_stance

    surface = backend.terrain_heightmap
    body, q = standing_start(surface, xy_in_world=(0.3, 0.3), yaw_rad=0.0, params=backend.params, half_width_m=half_width_m)
    backend.reset(body=body, joint_angles_rad=q)
    for _ in range(30):
        state = backend.step(JointCommand.hold(q))
    return surface, measured_stance(state)


def test_a_start_stance_inside_the_monitor_but_outside_the_planning_margins_still_gets_a_plan():
    """The planner plans with stricter rules than the monitor (in-circles 4.2 cm against 4 cm).
    A settled start stance whose support triangles have 4.1 cm in-circles (the standing start
    after motion-capture noise can be one) has no step under the planning rules; the first
    invocation then searches again with the monitor's rules, as a replan does, instead of ending
    as "no_plan" (seed 3 left 3 of 5 rocks starts without a plan)."""
    from dataclasses import replace

    from planners.footstep import plan_footsteps
    from stack.dog.pybullet_backend import PyBulletBackendConfig, PyBulletQuadrupedBackend
    from stack.terrain.registry import load_registered_heightmap
    from stack.walk.crossing import CrossingConfig, cross_terrain
    from stack.walk.footholds import LittleDogFootstepModel
    from stack.walk.stance import GAIT_ORDER, incircle_radius, support_legs

    hm = load_registered_heightmap("flat")
    cfg = CrossingConfig(max_sim_time_s=0.5)
    with PyBulletQuadrupedBackend(hm, PyBulletBackendConfig(seed=0)) as backend:
        surface, stance = _settled_stance(backend, 0.074)
        radii = [incircle_radius(stance[list(support_legs(i))]) for i in range(4)]
        assert cfg.safety.min_incircle_radius_m < min(radii) < cfg.plan_safety.min_incircle_radius_m, radii
        strict = LittleDogFootstepModel(surface, (1.0, 0.3), config=replace(cfg.footholds, safety=cfg.plan_safety))
        assert not plan_footsteps(strict, stance, GAIT_ORDER[0], cfg.planner).found
        result = cross_terrain(backend, surface, (1.0, 0.3), config=cfg)
    assert result.status == "time_limit" and result.planner_invocations == 1 and result.steps >= 1


def test_a_stance_with_every_in_circle_below_the_rule_steps_out_under_the_recovery_rule():
    """``CrossingConfig.recovery_incircle_radius_m``: from a stance whose four support triangles
    all have in-circles below 4 cm no step can pass the monitor's rule, so neither search finds a
    plan ("no_plan" at the start, "stuck" later). With the recovery rule (3 cm) the same
    invocation finds a plan, the monitor lets its first ``recovery_steps`` steps through under
    the relaxed rule, and then the robot replans with the ordinary rules ("recovery_end")."""
    from stack.dog.pybullet_backend import PyBulletBackendConfig, PyBulletQuadrupedBackend
    from stack.terrain.registry import load_registered_heightmap
    from stack.walk.crossing import CrossingConfig, cross_terrain
    from stack.walk.stance import incircle_radius, support_legs

    hm = load_registered_heightmap("flat")
    results = {}
    for name, cfg in (("plain", CrossingConfig(max_sim_time_s=4.0, recovery_incircle_radius_m=None)),
                      ("recovery", CrossingConfig(max_sim_time_s=4.0, recovery_incircle_radius_m=0.03, recovery_steps=1))):
        with PyBulletQuadrupedBackend(hm, PyBulletBackendConfig(seed=0)) as backend:
            surface, stance = _settled_stance(backend, 0.065)
            radii = [float(incircle_radius(stance[list(support_legs(i))])) for i in range(4)]
            assert 0.03 < min(radii) and max(radii) < cfg.safety.min_incircle_radius_m, radii
            results[name] = cross_terrain(backend, surface, (1.0, 0.3), config=cfg)
    assert results["plain"].status == "no_plan" and results["plain"].steps == 0
    r = results["recovery"]
    assert r.steps >= 3 and r.status in ("time_limit", "reached"), r.status
    assert r.replans[:2] == ["start", "recovery_end"], r.replans
    with pytest.raises(InvalidInputError, match="recovery_incircle_radius_m"):
        CrossingConfig(recovery_incircle_radius_m=0.0)
    with pytest.raises(InvalidInputError, match="recovery_steps"):
        CrossingConfig(recovery_steps=0)


def test_front_slope_rule_refuses_a_hind_step_over_a_front_foot_on_a_slope():
    """CrossingConfig.front_slope_limit_rad (off by default): a hind leg's step is refused when the
    same side's front foot stands on a steep cell of the monitor's map; front steps are not."""
    from stack.terrain.registry import load_registered_heightmap
    from stack.walk.crossing import REASON_FRONT_SLOPE, CrossingConfig, PlannedStep, _unsafe_reason, front_slope_rad
    from stack.walk.footholds import LittleDogFootstepModel

    surface = load_registered_heightmap("modular_rocks").resampled(0.01)  # as the crossings' monitor
    model = LittleDogFootstepModel(surface, (2.1, 0.305))
    rect = np.array([[0.0667, 0.08, 0.0], [0.0667, -0.08, 0.0], [-0.0667, 0.08, 0.0], [-0.0667, -0.08, 0.0]])
    slope = model.map.slope_rad
    xs, ys = surface.x_m, surface.y_m
    steep = [(iy, ix) for iy, ix in zip(*np.nonzero(np.nan_to_num(slope) > 0.8)) if 1.0 < xs[ix] < 1.5 and 0.25 < ys[iy] < 0.45]
    iy, ix = steep[0]
    stance = rect + [xs[ix] - rect[0, 0], ys[iy] - rect[0, 1], 0.0]  # FL on the steep cell (+3 mm off its centre)
    stance[:, :2] += 0.003
    # a second lookup: the nearest grid point by brute force
    jx, jy = int(np.argmin(np.abs(xs - stance[0, 0]))), int(np.argmin(np.abs(ys - stance[0, 1])))
    assert front_slope_rad(stance, 2, model) == pytest.approx(slope[jy, jx]) and slope[jy, jx] > 0.8
    hind = PlannedStep(leg=2, target=stance[2] + [0.06, 0.0, 0.0])
    front = PlannedStep(leg=0, target=stance[0] + [0.06, 0.0, 0.0])
    other_side = PlannedStep(leg=3, target=stance[3] + [0.06, 0.0, 0.0])
    on, off = CrossingConfig(front_slope_limit_rad=0.6, reach_check=False), CrossingConfig(reach_check=False)
    assert _unsafe_reason(stance, hind, off, model, None) == ("", None)
    assert _unsafe_reason(stance, hind, on, model, None) == (REASON_FRONT_SLOPE, None)
    assert _unsafe_reason(stance, hind, on, model, None, front_slope=False) == ("", None)
    assert _unsafe_reason(stance, front, on, model, None) == ("", None)
    fr = front_slope_rad(stance, 3, model)
    assert _unsafe_reason(stance, other_side, on, model, None)[0] == ("" if fr <= 0.6 else REASON_FRONT_SLOPE)
    with pytest.raises(InvalidInputError, match="front_slope_limit_rad"):
        CrossingConfig(front_slope_limit_rad=2.0)


def test_front_slope_rule_replans_with_the_front_leg_first_on_the_rocks():
    """With the rule on, a rocks crossing replans for it, and the step after such a replan moves
    the front foot of the refused hind step's side."""
    from stack.terrain.registry import load_registered_heightmap
    from stack.walk.crossing import CrossingConfig
    from stack.walk.run import default_backend_config, run_crossing

    hm = load_registered_heightmap("modular_rocks")
    cfg = CrossingConfig(front_slope_limit_rad=0.4, max_sim_time_s=8.0)
    summary, trace = run_crossing(hm, start=(0.3, 0.305, 0.0), goal_xy=(2.1, 0.305), config=cfg,
                                  backend_config=default_backend_config(0, disturbances=False))
    from stack.walk.stance import next_leg

    reasons = list(trace.plan_reason)
    assert "front_slope" in reasons, reasons
    checked = 0
    for t in trace.plan_time_s[[r == "front_slope" for r in reasons]]:
        k = int(np.searchsorted(trace.step_start_time_s, t - 1e-9))  # the first step after the replan
        if 0 < k < len(trace.step_leg):
            refused = next_leg(int(trace.step_leg[k - 1]))  # the plan's next step, a hind leg's
            assert refused in (2, 3) and trace.step_leg[k] == refused - 2, (t, refused, trace.step_leg[k])
            checked += 1
    assert checked >= 1
