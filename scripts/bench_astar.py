"""A* with and without the action multiplier (thesis §3.3.1: "over 10x faster", quality unchanged),
and (``--ompl``) against OMPL RRT / EST / KPIECE1 on the same queries (target: A* >= 5x faster to
a solution that is no longer in duration).

Same queries for every planner: the maze start plus ``--starts - 1`` legal states near the first
path (seeded; the first path is always planned at the default heuristic inflation, so the queries
do not depend on ``--inflation``), on mazes A and B. Every (planner, query) pair is planned
``--repeat`` times (all planners are deterministic: A* by construction, OMPL by its seed) and its
time is the median of the repeats. Prints per maze: successes, median planning time, median
expansions (OMPL: tree vertices), time per expansion (A*: total time / total expansions over the
solved queries), median trajectory duration,
the multiplier's speed-up (time ratio of the medians over the queries both solved; target >= 10x)
and, with ``--ompl``, each A* setting against each OMPL planner over the queries both solved: the
time ratio of the medians, the median durations and on how many queries A*'s trajectory is no
longer than OMPL's ("met" = >= 5x, median duration no longer, at least as many queries solved).

Planner settings: by default each maze's learning-experiment setup (``stack.maze.defaults``: the
speed bound of planned trajectories and the A* hole-cost weight), i.e. the queries the library
experiments make; ``--max-speed 0.3`` overrides the speed bound on every maze, and
``--max-speed setup 0.3`` runs both (one block each, one JSON). ``--inflation w1 w2 ...``
sets A*'s heuristic inflation (``AStarConfig.heuristic_inflation``, default 2): the first value is
used for both A* variants, further values add "multiplier xW" rows (A* with the multiplier at
inflation W). The load average of the machine is printed and stored before and after the run.

    .venv/bin/python scripts/bench_astar.py [--mazes maze_a maze_b] [--starts 5] [--seed 0] [--quick]
                                            [--max-speed setup 0.3] [--ompl] [--inflation 2 8] [--repeat 3]
                                            [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform

import numpy as np

from planners.astar import AStarConfig
from stack.maze import registry
from stack.maze.defaults import learning_setup
from stack.maze.geometry import MazeGeometry
from stack.maze.planning import MazeAStarConfig, MazePlanningConfig, maze_astar, maze_problem

DEFAULT_INFLATION = AStarConfig().heuristic_inflation


def query_states(maze, first_states: np.ndarray, n: int, rng: np.random.Generator, low: np.ndarray,
                 high: np.ndarray) -> list[np.ndarray]:
    """The maze start plus ``n - 1`` perturbed states of the first path, legal, 1 mm from walls and
    inside the problem's state box (OMPL refuses a start outside it, e.g. above the speed bound)."""
    geometry = MazeGeometry(maze)
    states = [maze.start_state]
    while len(states) < n:
        s = first_states[rng.integers(first_states.shape[0] - 1)].copy()
        s[0:2] += rng.normal(0, 0.004, 2)
        s[2:4] += rng.normal(0, 0.02, 2)
        if (geometry.is_legal(s[None, 0:2])[0] and geometry.wall_clearance(s[None, 0:2])[0] > 0.001
                and np.all(s >= low) and np.all(s <= high)):
            states.append(s)
    return states


def _median(values):
    return float(np.median(values)) if len(values) else None


def _fmt(value, spec):
    return format(value, spec) if value is not None else format(float("nan"), spec)


def bench_maze(name: str, speed: float | None, args, rng: np.random.Generator) -> dict:
    """All planners on the queries of one maze at one speed bound (None: its learning setup)."""
    w0 = args.inflation[0]
    maze = registry.load_registered(name)
    setup = learning_setup(name)
    planning = MazePlanningConfig(max_speed_m_s=speed if speed is not None else setup["max_speed_m_s"])
    weight = setup["hole_cost_weight_m2"]
    print(f"{name}: speed bound {planning.max_speed_m_s} m/s, hole-cost weight {weight} m^2")

    def astar(multiplier: bool, inflation: float):
        return maze_astar(maze, MazeAStarConfig(
            search=AStarConfig(use_multiplier=multiplier, heuristic_inflation=inflation),
            hole_cost_weight_m2=weight))

    planners = {"multiplier": astar(True, w0), "no multiplier": astar(False, w0)}
    for w in args.inflation[1:]:
        planners[f"multiplier x{w:g}"] = astar(True, w)
    astar_variants = list(planners)
    if args.ompl:
        from planners.ompl_wrapper import TUNED_CONFIGS, OmplPlanner

        for kind in ("rrt", "est", "kpiece"):
            planners[f"ompl {kind}"] = OmplPlanner(TUNED_CONFIGS[kind])
    # the queries come from a default-inflation plan, whatever --inflation says
    base = maze_problem(maze, config=planning)
    first = astar(True, DEFAULT_INFLATION).plan(base, budget=args.budget, time_limit_s=args.time_limit)
    starts = (query_states(maze, first.states, args.starts, rng, base.state_low, base.state_high)
              if first.found else [maze.start_state])
    rows, times = {}, {}
    for variant, planner in planners.items():
        results, medians = [], []
        for s in starts:
            problem = maze_problem(maze, start=s, config=planning)
            runs = [planner.plan(problem, budget=args.budget, time_limit_s=args.time_limit)
                    for _ in range(args.repeat)]
            results.append(runs[0])
            medians.append(float(np.median([r.plan_time_s for r in runs])))
        rows[variant], times[variant] = results, medians
    summary = {"max_speed_m_s": planning.max_speed_m_s, "hole_cost_weight_m2": weight,
               "starts": [np.asarray(s).tolist() for s in starts]}
    for variant, results in rows.items():
        sel = [i for i, r in enumerate(results) if r.found]
        s = {
            "solved": len(sel),
            "queries": len(results),
            "median_time_s": _median([times[variant][i] for i in sel]),
            "median_expansions": _median([results[i].expansions for i in sel]),
            "median_duration_s": _median([results[i].duration_s for i in sel]),
            "times_s": times[variant],
            "expansions": [r.expansions for r in results],
            "durations_s": [r.duration_s if r.found else None for r in results],
            "stop_reasons": [r.stop_reason for r in results],
        }
        if variant in astar_variants:
            s["inflation"] = planners[variant].config.heuristic_inflation
            s["median_us_per_expansion"] = _median([1e6 * times[variant][i] / results[i].expansions for i in sel])
            # all solved queries together: total time over total expansions (weights the long searches)
            s["us_per_expansion"] = (1e6 * sum(times[variant][i] for i in sel)
                                     / sum(results[i].expansions for i in sel)) if sel else None
        summary[variant] = s
        print(f"{name:8} {variant:16} {s['solved']:>3}/{s['queries']:<3} {_fmt(s['median_time_s'], '>9.4f')} "
              f"{_fmt(s['median_expansions'], '>11.0f')} {_fmt(s.get('us_per_expansion'), '>7.0f')} "
              f"{_fmt(s['median_duration_s'], '>13.2f')}")
    both = [i for i in range(len(starts)) if rows["multiplier"][i].found and rows["no multiplier"][i].found]
    if both:
        on = np.array([times["multiplier"][i] for i in both])
        off = np.array([times["no multiplier"][i] for i in both])
        speedup = float(np.median(off) / np.median(on))
        summary["speedup_median_time"] = speedup
        print(f"{name:8} speed-up of the multiplier (median time ratio over {len(both)} queries): {speedup:.1f}x "
              f"(target >= 10x)")
    if args.ompl:
        comparisons = {}
        for variant in [v for v in astar_variants if v != "no multiplier"]:
            a_star = summary[variant]
            for kind in ("rrt", "est", "kpiece"):
                o = summary[f"ompl {kind}"]
                if not (o["median_time_s"] and a_star["median_time_s"]):
                    continue
                paired = [i for i in range(len(starts)) if rows[variant][i].found and rows[f"ompl {kind}"][i].found]
                if not paired:
                    continue
                # over the queries both solved: time ratio of the medians, median durations
                t_a = _median([times[variant][i] for i in paired])
                t_o = _median([times[f"ompl {kind}"][i] for i in paired])
                d_a = _median([rows[variant][i].duration_s for i in paired])
                d_o = _median([rows[f"ompl {kind}"][i].duration_s for i in paired])
                no_longer = sum(rows[variant][i].duration_s <= rows[f"ompl {kind}"][i].duration_s for i in paired)
                ratio = t_o / t_a
                meets = ratio >= 5 and d_a <= d_o and a_star["solved"] >= o["solved"]
                comparisons[f"{variant} vs ompl {kind}"] = {
                    "queries_paired": len(paired), "speedup_median_time": ratio,
                    "astar_median_time_s": t_a, "ompl_median_time_s": t_o,
                    "astar_median_duration_s": d_a, "ompl_median_duration_s": d_o,
                    "queries_no_longer": no_longer, "meets_target": bool(meets),
                }
                print(f"{name:8} A* {variant} vs OMPL {kind} ({len(paired)} queries): {ratio:.1f}x faster, "
                      f"duration {d_a:.2f} s vs {d_o:.2f} s, no longer on {no_longer}/{len(paired)} "
                      f"-> target >= 5x, no longer: {'met' if meets else 'NOT met'}")
        summary["comparisons"] = comparisons
    return summary


def _speed(text: str) -> float | None:
    return None if text == "setup" else float(text)


def _option(key: str, value) -> str:
    flag = "--" + key.replace("_", "-")
    if value is True:
        return flag
    values = value if isinstance(value, list) else [value]
    return " ".join([flag] + ["setup" if v is None else str(v) for v in values])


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
    parser.add_argument("--max-speed", type=_speed, nargs="+", default=[None], metavar="SPEED",
                        help="speed bound(s) of the plans [m/s]; 'setup' = each maze's learning setup (default); "
                             "several values = one block per value (e.g. --max-speed setup 0.3)")
    parser.add_argument("--inflation", type=float, nargs="+", default=[DEFAULT_INFLATION],
                        help=f"A* heuristic inflation(s) (default {DEFAULT_INFLATION:g}); the first is used for both "
                             "A* variants, further values add 'multiplier xW' rows")
    parser.add_argument("--repeat", type=int, default=3, help="plans per (planner, query); time = their median")
    args = parser.parse_args()
    if args.quick:
        args.mazes, args.starts = ["maze_a"], 2
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")
    load_before = os.getloadavg()
    report = {
        "machine": f"{platform.machine()}, Python {platform.python_version()}, {os.cpu_count()} cores",
        "command": "scripts/bench_astar.py " + " ".join(_option(k, v) for k, v in vars(args).items()
                                                        if v not in (None, False)),
        "load_average_before": [round(x, 2) for x in load_before],
        "repeat": args.repeat,
        "inflation": args.inflation,
        "settings": {},
    }
    print(f"load average before: {load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f} "
          f"({os.cpu_count()} cores); each time = median of {args.repeat} plans")
    for speed in args.max_speed:
        label = "learning setup" if speed is None else f"{speed:g} m/s"
        print(f"--- speed bound: {label}")
        print(f"{'maze':8} {'variant':16} {'solved':>7} {'time [s]':>9} {'expansions':>11} {'us/exp':>7} "
              f"{'duration [s]':>13}")
        rng = np.random.default_rng(args.seed)  # the same queries whatever other settings run
        report["settings"][label] = {"mazes": {name: bench_maze(name, speed, args, rng) for name in args.mazes}}
    load_after = os.getloadavg()
    report["load_average_after"] = [round(x, 2) for x in load_after]
    print(f"load average after: {load_after[0]:.2f} {load_after[1]:.2f} {load_after[2]:.2f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=1)


if __name__ == "__main__":
    main()
