"""Benchmark of the footstep planner (``planners.footstep`` + ``stack.walk.footholds``; thesis §3.4.1).

For each terrain (default: the registered ``flat``, ``modular_rocks``, ``truncated_rocks`` and
``slopes``): the foothold map's precomputation, then crossings from standing start stances on
the first flat board (x in ``--start-x``, y in ``--start-y``; the standing footprint with each
foot resting on the terrain) to a goal near the far end (x = min(2.1, x_max - 0.25), the board
row's centre line; goal radius 5 cm), and replans from the middle of each plan (the stance
before step ``n/2`` with every foot moved by up to ``--slip`` in x-y, as after a slip; the
search starts from every leg, the gait's next one first). Prints,
per query, planning time, expansions, steps (in place), strides and cost, and per terrain the
median and worst planning time.

``--crossing-settings``: the model and search settings a crossing plans with
(``stack.walk.crossing.CrossingConfig``: the planning margins, weight 3, the 6000-expansion
budget) instead of the planner's own defaults; the standing footprint of the crossings.

Usage: ``python scripts/bench_footstep.py [--terrains flat modular_rocks] [--weight 2]
[--repeats 3] [--crossing-settings] [--quick]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from planners.footstep import FootstepPlannerConfig
from stack._machine import cpu_name
from stack.terrain.registry import load_registered_heightmap
from stack.walk.footholds import FootholdConfig, LittleDogFootstepModel, plan_crossing, standing_stance
from stack.walk.stance import GAIT_ORDER

DEFAULT_TERRAINS = ("flat", "modular_rocks", "truncated_rocks", "slopes")


def describe(plan) -> str:
    if not plan.found:
        return f"{plan.status:>15s} {plan.planning_time_s * 1e3:8.1f} ms {plan.expansions:6d} exp"
    idx = np.arange(plan.n_steps)
    moved = np.linalg.norm(plan.targets[:, :2] - plan.stances[idx, plan.legs, :2], axis=1)
    stride = moved[~plan.in_place]
    return (f"{plan.status:>15s} {plan.planning_time_s * 1e3:8.1f} ms {plan.expansions:6d} exp "
            f"{plan.n_steps:4d} steps ({int(plan.in_place.sum())} in place) "
            f"stride mean {stride.mean() * 100:5.1f} max {stride.max() * 100:5.1f} cm  cost {plan.cost:6.2f}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--terrains", nargs="+", default=list(DEFAULT_TERRAINS))
    parser.add_argument("--start-x", nargs="+", type=float, default=[0.25, 0.3, 0.35])
    parser.add_argument("--start-y", nargs="+", type=float, default=[0.22, 0.305, 0.39])
    parser.add_argument("--weight", type=float, default=FootstepPlannerConfig().weight)
    parser.add_argument("--time-limit", type=float, default=FootstepPlannerConfig().time_limit_s)
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs per query")
    parser.add_argument("--slip", type=float, default=0.02, help="foot perturbation of the replans [m]")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--crossing-settings", action="store_true",
                        help="plan as a crossing does (CrossingConfig's margins, weight and budget)")
    parser.add_argument("--quick", action="store_true", help="one terrain, one start, one run (smoke test)")
    args = parser.parse_args(argv)
    if args.quick:
        args.terrains, args.start_x, args.start_y, args.repeats = ["flat"], [0.3], [0.305], 1

    planner = FootstepPlannerConfig(weight=args.weight, time_limit_s=args.time_limit)
    footholds = FootholdConfig()
    goal_radius_m = 0.05
    half_width_m = None
    if args.crossing_settings:
        from dataclasses import replace

        from stack.walk.crossing import CrossingConfig

        crossing = CrossingConfig()
        planner = crossing.planner
        footholds = replace(crossing.footholds, safety=crossing.plan_safety, reach_margin_m=crossing.plan_reach_margin_m)
        goal_radius_m = crossing.goal_radius_m * crossing.plan_goal_fraction
        half_width_m = crossing.footholds.nominal_half_width_m
        print(f"crossing settings: weight {planner.weight}, {planner.max_expansions} expansions, "
              f"backstop {planner.time_limit_s} s")
    print(f"footstep planner benchmark -- {cpu_name()}; weight {planner.weight}, time limit {planner.time_limit_s} s, "
          f"{planner.max_expansions} expansions, best of {args.repeats}")
    rng = np.random.default_rng(args.seed)
    for name in args.terrains:
        hm = load_registered_heightmap(name)
        x0, y0, x1, y1 = hm.bounds_in_world
        goal = (min(2.1, x1 - 0.25), 0.5 * (y0 + y1))
        t0 = time.perf_counter()
        model = LittleDogFootstepModel(hm, goal, goal_radius_m=goal_radius_m, config=footholds)
        stand = (lambda xy: standing_stance(hm, xy)) if half_width_m is None else \
            (lambda xy: standing_stance(hm, xy, half_width_m=half_width_m))
        build_s = time.perf_counter() - t0
        # warm-up: loads the compiled kernels (first use in a process)
        t0 = time.perf_counter()
        plan_crossing(hm, stand((args.start_x[0], args.start_y[0])), goal, model=model,
                      planner_config=FootstepPlannerConfig(max_expansions=1))
        warm_s = time.perf_counter() - t0
        print(f"\n{name}: {hm.summary()}\n  goal ({goal[0]:.2f}, {goal[1]:.3f}); foothold map {build_s * 1e3:.0f} ms "
              f"({model.map.valid.mean() * 100:.0f} % of the grid valid); first call {warm_s * 1e3:.0f} ms")
        times, replan_times = [], []
        for sx in args.start_x:
            for sy in args.start_y:
                start = stand((sx, sy))
                best = None
                for _ in range(args.repeats):
                    plan = plan_crossing(hm, start, goal, model=model, planner_config=planner)
                    if best is None or plan.planning_time_s < best.planning_time_s:
                        best = plan
                times.append(best.planning_time_s)
                print(f"  start ({sx:.2f}, {sy:.3f})  {describe(best)}")
                if not best.found or best.n_steps < 4:
                    continue
                k = best.n_steps // 2
                stance = best.stances[k].copy()
                stance[:, :2] += rng.uniform(-args.slip, args.slip, size=(4, 2))
                stance = standing_stance_like(hm, stance, model)
                i = GAIT_ORDER.index(int(best.legs[k]))
                order = GAIT_ORDER[i:] + GAIT_ORDER[:i]  # the gait's next leg first, then the others
                rbest = None
                for _ in range(args.repeats):
                    plan = plan_crossing(hm, stance, goal, model=model, first_leg=order, planner_config=planner)
                    if rbest is None or plan.planning_time_s < rbest.planning_time_s:
                        rbest = plan
                replan_times.append(rbest.planning_time_s)
                print(f"    replan at step {k:2d}         {describe(rbest)}")
        t = np.array(times)
        line = f"  {name}: crossing median {np.median(t) * 1e3:.0f} ms, worst {t.max() * 1e3:.0f} ms"
        if replan_times:
            r = np.array(replan_times)
            line += f"; replan median {np.median(r) * 1e3:.0f} ms, worst {r.max() * 1e3:.0f} ms"
        print(line)


def standing_stance_like(hm, stance: np.ndarray, model: LittleDogFootstepModel) -> np.ndarray:
    """``stance`` with each foot's z put on the terrain (a slipped foot rests where it slid)."""
    from stack.walk.footholds import resting_heights

    out = stance.copy()
    out[:, 2] = resting_heights(hm, stance[:, :2], model.params.foot_radius_m)
    return out


if __name__ == "__main__":
    main()
