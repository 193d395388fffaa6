"""`make demo`: the maze simulator on maze A, a closed-loop roll-out and its picture.

Runs the analytic simulator (thesis §1.2.1) on maze A with a simple goal-path-following feedback
policy, at the plant's control period (1/30 s), and writes under ``results/demo/``:
``maze_a_rollout.png`` (board, walls, holes, start, goal, marble positions and action arrows as in
thesis fig. 3.7) and ``maze_a_rollout.npz`` (the stack-trace/1 trace). Later issues replace this
with the trajectory-library main job.

    .venv/bin/python scripts/demo.py [--maze maze_a] [--noise 0.0] [--seed 0] [--out results/demo]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from stack.cli.maze import resolve_maze
from stack.errors import StackError
from stack.maze.figures import save_maze_figure
from stack.maze.model_plant import ModelPlant, ModelPlantConfig
from stack.maze.path_follower import PathFollower
from stack.maze.physics import MazePhysicsConfig
from stack.maze.rollout import run_episode
from stack.maze.trace import save_trace


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maze", default="maze_a")
    parser.add_argument("--noise", type=float, default=0.0, help="force-noise scale [N per m/s]")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--out", default="results/demo")
    args = parser.parse_args()
    try:
        maze = resolve_maze(args.maze)
        t0 = time.perf_counter()
        plant = ModelPlant(maze, ModelPlantConfig(physics=MazePhysicsConfig(noise_scale=args.noise), seed=args.seed))
        policy = PathFollower(maze)
        trace = run_episode(plant, policy, max_time_s=args.seconds)
        wall = time.perf_counter() - t0
        out = Path(args.out)
        trace_path = save_trace(trace, out / f"{maze.name}_rollout.npz")
        png = save_maze_figure(maze, out / f"{maze.name}_rollout.png", trace=trace)
    except StackError as exc:
        print(f"error: {exc.one_line()}", file=sys.stderr)
        return 2
    print(f"maze {maze.summary()}: simulated roll-out with the goal-path follower")
    print(f"  outcome {trace.outcome} after {trace.t[-1]:.2f} s simulated ({trace.actions.shape[0]} control periods, "
          f"{trace.bounces} wall hits), {wall:.2f} s wall clock")
    print(f"  picture: {png}")
    print(f"  trace:   {trace_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
