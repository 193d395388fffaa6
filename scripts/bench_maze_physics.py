"""Benchmark of the analytic maze simulator (issue: maze world; thesis §1.2.1).

Prints the single-step latency (median over calls of ``MazeModel.step`` from Python) and the
batched throughput (state-steps per second of ``MazeModel.step_batch``) on a maze (default
maze B). Targets on the project's 2-core machine: single step <= 20 us median, batched >=
1,000,000 state-steps/s. Record results in docs/benchmarks.md.

    .venv/bin/python scripts/bench_maze_physics.py [--maze maze_b] [--batch 200000] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from stack.cli.maze import resolve_maze
from stack.maze.geometry import MazeGeometry
from stack.maze.physics import MazeModel, MazePhysicsConfig


def legal_random_states(maze, n: int, rng: np.random.Generator, max_speed: float) -> np.ndarray:
    geometry = MazeGeometry(maze)
    out = np.empty((0, 4))
    while out.shape[0] < n:
        xy = np.column_stack([rng.uniform(0, maze.width_m, 2 * n), rng.uniform(0, maze.height_m, 2 * n)])
        xy = xy[geometry.is_legal(xy)]
        v = rng.uniform(-max_speed, max_speed, (xy.shape[0], 2))
        out = np.vstack([out, np.column_stack([xy, v])])
    return out[:n]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maze", default="maze_b", help="maze file or registered name (default maze_b)")
    parser.add_argument("--batch", type=int, default=200_000, help="states per batch call")
    parser.add_argument("--single", type=int, default=20_000, help="single-step calls to time")
    parser.add_argument("--repeats", type=int, default=5, help="batch calls to time (best is kept)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--dt", type=float, default=1.0 / 30.0, help="step [s] (1/30 plant, 1/60 DP)")
    args = parser.parse_args()

    maze = resolve_maze(args.maze)
    rng = np.random.default_rng(args.seed)
    model = MazeModel(maze, MazePhysicsConfig(dt_s=args.dt))
    states = legal_random_states(maze, args.batch, rng, max_speed=0.5)
    actions = rng.uniform(-0.007, 0.007, (args.batch, 2))

    t0 = time.perf_counter()
    model.step(states[0], actions[0])
    model.step_batch(states[:16], actions[:16])
    warm = time.perf_counter() - t0

    times = np.empty(args.single)
    for i in range(args.single):
        j = i % args.batch
        s, a = states[j], actions[j]
        t = time.perf_counter()
        model.step(s, a)
        times[i] = time.perf_counter() - t
    best = np.inf
    for _ in range(args.repeats):
        t = time.perf_counter()
        result = model.step_batch(states, actions)
        best = min(best, time.perf_counter() - t)
    hits = int(np.count_nonzero(result.bounces))
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"maze: {maze.name} ({len(maze.walls)} walls, {len(maze.holes)} holes), dt = {args.dt:.5f} s")
    print(f"load/compile (first calls): {warm:.2f} s")
    print(f"single step: median {np.median(times) * 1e6:.2f} us, p90 {np.percentile(times, 90) * 1e6:.2f} us "
          f"over {args.single} calls (target <= 20 us)")
    print(f"batched: {args.batch / best:,.0f} state-steps/s (best of {args.repeats} calls of {args.batch}; "
          f"{hits / args.batch:.1%} of steps had a wall hit) (target >= 1,000,000)")


if __name__ == "__main__":
    main()
