"""Benchmark of the OMPL control planners on the registered mazes (thesis §3.3.1: A* vs RRT).

For each maze, several start states (the maze start at rest plus legal random states near it,
seeded) and several planner seeds, each planner kind (RRT, EST, KPIECE1) runs at OMPL's defaults
and at the tuned settings of ``planners.ompl_wrapper.TUNED_CONFIGS``. Printed per maze and
planner: success rate (exact solutions only), median time to the first exact solution [s],
median iterations to it, median trajectory duration [s], median tree vertices. Iterations are
machine-independent; times depend on the machine and its load.

    .venv/bin/python scripts/bench_ompl.py --quick          # maze_a, 4 starts, < 1 min
    .venv/bin/python scripts/bench_ompl.py                   # maze_a + maze_b, 5 starts x 2 seeds
    .venv/bin/python scripts/bench_ompl.py --ablation        # + one-setting-at-a-time variants
    .venv/bin/python scripts/bench_ompl.py --json out.json   # also write every run

Record results in docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import time

import numpy as np

from planners.ompl_wrapper import TUNED_CONFIGS, OmplConfig, OmplPlanner
from stack.maze import registry
from stack.maze.geometry import MazeGeometry
from stack.maze.planning import maze_problem

_W = TUNED_CONFIGS["rrt"].state_weights


def variants(ablation: bool) -> list[tuple[str, str, OmplConfig]]:
    """``(planner kind, settings label, config)`` to run."""
    out = []
    for kind in ("rrt", "est", "kpiece"):
        out.append((kind, "default", OmplConfig(planner=kind)))
        out.append((kind, "tuned", TUNED_CONFIGS[kind]))
    if ablation:
        out += [
            ("rrt", "weights only", OmplConfig(state_weights=_W)),
            ("rrt", "1-10 steps only", OmplConfig(max_control_steps=10)),
            ("rrt", "tuned + goal bias 0.2", dataclasses.replace(TUNED_CONFIGS["rrt"], goal_bias=0.2)),
            ("est", "weights + 1-10 steps", OmplConfig(planner="est", state_weights=_W, max_control_steps=10)),
            ("kpiece", "position proj. only",
             OmplConfig(planner="kpiece", projection="position", projection_cell_m=0.01)),
            ("kpiece", "weights + 1-10 steps",
             OmplConfig(planner="kpiece", state_weights=_W, max_control_steps=10)),
        ]
    return out


def start_states(maze, n: int, rng: np.random.Generator, *, radius_m: float = 0.02,
                 max_speed_m_s: float = 0.05) -> np.ndarray:
    """The maze start at rest, then ``n - 1`` legal states within ``radius_m`` of it with
    velocities uniform in ``±max_speed_m_s`` per axis (thesis §3.3.1: "random states in the
    vicinity of the first path")."""
    geometry = MazeGeometry(maze)
    s0 = maze.start_state
    out = [s0]
    while len(out) < n:
        rho = radius_m * math.sqrt(rng.random())
        phi = 2 * math.pi * rng.random()
        xy = s0[0:2] + rho * np.array([math.cos(phi), math.sin(phi)])
        if bool(geometry.is_legal(xy[None, :])[0]):
            out.append(np.concatenate([xy, rng.uniform(-max_speed_m_s, max_speed_m_s, 2)]))
    return np.array(out)


def run(args: argparse.Namespace) -> list[dict]:
    rows = []
    for maze_name in args.mazes:
        maze = registry.load_registered(maze_name)
        rng = np.random.default_rng(args.seed)
        starts = start_states(maze, args.starts, rng)
        problems = [maze_problem(maze, start=s) for s in starts]
        for kind, label, cfg in variants(args.ablation):
            planner = OmplPlanner(cfg)
            for i, problem in enumerate(problems):
                for seed in range(args.seeds):
                    r = planner.plan(problem, budget=args.budget, time_limit_s=args.time_limit, seed=seed)
                    rows.append({
                        "maze": maze_name, "planner": kind, "settings": label, "start": i, "seed": seed,
                        "found": r.found, "stop_reason": r.stop_reason, "plan_time_s": r.plan_time_s,
                        "iterations": r.info["iterations"], "vertices": r.expansions,
                        "duration_s": r.duration_s if r.found else None,
                    })
            print(f"  ran {maze_name} {kind} {label}", flush=True)
    return rows


def _median(values: list[float]) -> float:
    return float(np.median(values)) if values else float("nan")


def table(rows: list[dict]) -> str:
    header = ("| maze | planner | settings | success | median time to solution [s] | median iterations "
              "to solution | median duration [s] | median vertices (solved) | median vertices (all) |")
    lines = [header, "|" + "---|" * 9]
    keys = []
    for r in rows:
        key = (r["maze"], r["planner"], r["settings"])
        if key not in keys:
            keys.append(key)
    for key in keys:
        group = [r for r in rows if (r["maze"], r["planner"], r["settings"]) == key]
        ok = [r for r in group if r["found"]]
        cut = sum(r["stop_reason"] == "time_limit" for r in group)
        success = f"{len(ok)}/{len(group)}" + (f" ({cut} cut by time)" if cut else "")
        lines.append(
            f"| {key[0]} | {key[1]} | {key[2]} | {success} | {_median([r['plan_time_s'] for r in ok]):.3f} | "
            f"{_median([r['iterations'] for r in ok]):.0f} | {_median([r['duration_s'] for r in ok]):.2f} | "
            f"{_median([r['vertices'] for r in ok]):.0f} | {_median([r['vertices'] for r in group]):.0f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="maze_a, 4 starts x 1 seed, budget 50k (< 1 min)")
    parser.add_argument("--mazes", default=None, help="comma-separated registered mazes (default maze_a,maze_b)")
    parser.add_argument("--starts", type=int, default=None, help="start states per maze (default 5)")
    parser.add_argument("--seeds", type=int, default=None, help="planner seeds per start (default 2)")
    parser.add_argument("--budget", type=int, default=None, help="planner iterations (default 100000)")
    parser.add_argument("--time-limit", type=float, default=60.0, help="wall-clock safety limit per plan [s]")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random start states")
    parser.add_argument("--ablation", action="store_true", help="also run one-setting-at-a-time variants")
    parser.add_argument("--json", default=None, help="write every run to this JSON file")
    args = parser.parse_args()
    quick = args.quick
    args.mazes = (args.mazes or ("maze_a" if quick else "maze_a,maze_b")).split(",")
    args.starts = args.starts or (4 if quick else 5)
    args.seeds = args.seeds or (1 if quick else 2)
    args.budget = args.budget or (50_000 if quick else 100_000)
    if quick:
        args.time_limit = min(args.time_limit, 10.0)

    print(f"OMPL planners: mazes {args.mazes}, {args.starts} starts x {args.seeds} seeds, budget "
          f"{args.budget} iterations, time limit {args.time_limit} s; {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}")
    t0 = time.perf_counter()
    rows = run(args)
    print()
    print(table(rows))
    print(f"\ntotal {time.perf_counter() - t0:.1f} s; load {os.getloadavg()[0]:.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"args": vars(args), "runs": rows}, f, indent=1)


if __name__ == "__main__":
    main()
