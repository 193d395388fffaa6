"""A* with and without the action multiplier (thesis §3.3.1: "over 10x faster", quality unchanged),
and (``--ompl``) against OMPL RRT / EST / KPIECE1 on the same queries (target: A* >= 5x faster).

Same queries for both: the maze start plus ``--starts - 1`` legal states near the first path
(seeded), on mazes A and B. Prints per maze: successes, median planning time, median expansions and
median trajectory duration for each variant, and the speed-up (time ratio of the medians over the
queries both solved). Target: >= 10x.

Planner settings: by default each maze's learning-experiment setup (``stack.maze.defaults``: the
speed bound of planned trajectories and the A* hole-cost weight), i.e. the queries the library
experiments make; ``--max-speed`` overrides the speed bound on every maze.

    .venv/bin/python scripts/bench_astar.py [--mazes maze_a maze_b] [--starts 5] [--seed 0] [--quick]
                                            [--max-speed 0.3] [--ompl] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import platform

import numpy as np

from planners.astar import AStarConfig
from stack.maze import registry
from stack.maze.geometry import MazeGeometry
from stack.maze.defaults import learning_setup
from stack.maze.planning import MazeAStarConfig, MazePlanningConfig, maze_astar, maze_problem


def query_states(maze, first_states: np.ndarray, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    geometry = MazeGeometry(maze)
    states = [maze.start_state]
    while len(states) < n:
        s = first_states[rng.integers(first_states.shape[0] - 1)].copy()
        s[0:2] += rng.normal(0, 0.004, 2)
        s[2:4] += rng.normal(0, 0.02, 2)
        if geometry.is_legal(s[None, 0:2])[0] and geometry.wall_clearance(s[None, 0:2])[0] > 0.001:
            states.append(s)
    return states


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mazes", nargs="+", default=["maze_a", "maze_b"])
    parser.add_argument("--starts", type=int, default=5)
    parser.add_argument("--budget", type=int, default=200_000)
    parser.add_argument("--time-limit", type=float, default=120.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="maze A, 2 starts")
    parser.add_argument("--ompl", action="store_true", help="also OMPL RRT / EST / KPIECE1 (tuned) on the same queries")
    parser.add_argument("--json", help="also write the numbers to this file")
    parser.add_argument("--max-speed", type=float, default=None,
                        help="speed bound of the plans [m/s] (default: each maze's learning setup)")
    args = parser.parse_args()
    if args.quick:
        args.mazes, args.starts = ["maze_a"], 2
    rng = np.random.default_rng(args.seed)
    report = {"machine": f"{platform.machine()}, Python {platform.python_version()}", "mazes": {}}
    print(f"{'maze':8} {'variant':14} {'solved':>7} {'time [s]':>9} {'expansions':>11} {'duration [s]':>13}")
    for name in args.mazes:
        maze = registry.load_registered(name)
        setup = learning_setup(name)
        planning = MazePlanningConfig(max_speed_m_s=args.max_speed or setup["max_speed_m_s"])
        weight = setup["hole_cost_weight_m2"]
        print(f"{name}: speed bound {planning.max_speed_m_s} m/s, hole-cost weight {weight} m^2")
        planners = {
            "multiplier": maze_astar(maze, MazeAStarConfig(search=AStarConfig(use_multiplier=True),
                                                           hole_cost_weight_m2=weight)),
            "no multiplier": maze_astar(maze, MazeAStarConfig(search=AStarConfig(use_multiplier=False),
                                                              hole_cost_weight_m2=weight)),
        }
        if args.ompl:
            from planners.ompl_wrapper import TUNED_CONFIGS, OmplPlanner

            for kind in ("rrt", "est", "kpiece"):
                planners[f"ompl {kind}"] = OmplPlanner(TUNED_CONFIGS[kind])
        first = planners["multiplier"].plan(maze_problem(maze, config=planning), budget=args.budget,
                                            time_limit_s=args.time_limit)
        starts = query_states(maze, first.states, args.starts, rng) if first.found else [maze.start_state]
        rows = {}
        for variant, planner in planners.items():
            results = [planner.plan(maze_problem(maze, start=s, config=planning), budget=args.budget,
                                    time_limit_s=args.time_limit) for s in starts]
            rows[variant] = results
        both = [i for i in range(len(starts)) if rows["multiplier"][i].found and rows["no multiplier"][i].found]
        summary = {"max_speed_m_s": planning.max_speed_m_s, "hole_cost_weight_m2": weight}
        for variant, results in rows.items():
            sel = [r for r in results if r.found]
            summary[variant] = {
                "solved": sum(r.found for r in results),
                "queries": len(results),
                "median_time_s": float(np.median([r.plan_time_s for r in sel])) if sel else None,
                "median_expansions": float(np.median([r.expansions for r in sel])) if sel else None,
                "median_duration_s": float(np.median([r.duration_s for r in sel])) if sel else None,
                "stop_reasons": [r.stop_reason for r in results],
            }
            s = summary[variant]
            print(f"{name:8} {variant:14} {s['solved']:>3}/{s['queries']:<3} {s['median_time_s'] or float('nan'):>9.3f} "
                  f"{s['median_expansions'] or float('nan'):>11.0f} {s['median_duration_s'] or float('nan'):>13.2f}")
        if both:
            on = np.array([rows["multiplier"][i].plan_time_s for i in both])
            off = np.array([rows["no multiplier"][i].plan_time_s for i in both])
            speedup = float(np.median(off) / np.median(on))
            summary["speedup_median_time"] = speedup
            print(f"{name:8} speed-up of the multiplier (median time ratio over {len(both)} queries): {speedup:.1f}x "
                  f"(target >= 10x)")
        if args.ompl:
            a_star = summary["multiplier"]
            for kind in ("rrt", "est", "kpiece"):
                o = summary[f"ompl {kind}"]
                if o["median_time_s"] and a_star["median_time_s"]:
                    print(f"{name:8} A* vs OMPL {kind}: {o['median_time_s'] / a_star['median_time_s']:.1f}x faster, "
                          f"duration {a_star['median_duration_s']:.2f} s vs {o['median_duration_s']:.2f} s "
                          f"(target >= 5x, no longer)")
        report["mazes"][name] = summary
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=1)


if __name__ == "__main__":
    main()
