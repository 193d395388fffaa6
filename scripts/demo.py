"""`make demo`: the project's main job on its embedded defaults (thesis ch. 3).

Learns a trajectory library on maze A over 30 noisy starts on the analytic simulator (A* fills the
library; the nearest stored state gives the action plus its local feedback correction; failures
and stalls add trajectories and discount segments), prints the successes per 10 starts, and writes under ``results/demo/``:
the library file (SQLite), the learning curve, the library's evolution and one trace.

    .venv/bin/python scripts/demo.py [--runs 30] [--seed 0] [--policy feedback|nearest] [--out results/demo]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from stack.errors import StackError
from stack.maze import registry
from stack.maze.defaults import DEFAULT_POLICY, POLICIES
from stack.maze.experiment import run_sequence
from stack.maze.figures import save_maze_figure
from stack.maze.learning import DEFAULT_NOISE_SCALE
from stack.maze.learning_figures import per_ten, save_learning_curves, save_library_evolution


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maze", default="maze_a")
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--noise", type=float, default=DEFAULT_NOISE_SCALE, help="force-noise scale [N per m/s]")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--policy", choices=POLICIES, default=DEFAULT_POLICY,
                        help="library policy: stored action + local feedback (default) or the plain lookup")
    parser.add_argument("--out", default="results/demo")
    args = parser.parse_args()
    out = Path(args.out)
    try:
        maze = registry.load_registered(args.maze)
        t0 = time.perf_counter()
        seq, snapshots, records = run_sequence(
            maze, runs=args.runs, noise=args.noise, seed=args.seed, library_path=out / f"{maze.name}_library.sqlite",
            snapshot_at={1, 10, args.runs}, policy=args.policy,
        )
        wall = time.perf_counter() - t0
        curve = save_learning_curves({maze.name: [seq["successes"]]}, out / "learning_curve.png")
        evolution = save_library_evolution(maze, snapshots, out / "library_evolution.png")
        wins = [r for r in records if r.success]
        shown = wins[-1] if wins else records[-1]
        trace = save_maze_figure(maze, out / "trace.png", trace=shown.trace,
                                 title=f"{maze.name}: start {shown.run + 1} ({shown.outcome})")
    except StackError as exc:
        print(f"error: {exc.one_line()}", file=sys.stderr)
        return 2
    blocks = per_ten(seq["successes"]).tolist()
    print(f"{maze.summary()}: trajectory library learned over {args.runs} starts "
          f"(analytic simulator, force noise {args.noise} N per m/s, {args.policy} policy)")
    print(f"  successes per 10 starts: {blocks}")
    print(f"  library: {seq['trajectories']} trajectories, {seq['pairs']} state-action pairs, "
          f"{seq['plans']} plans in {seq['plan_time_s']:.1f} s; {wall:.1f} s in all")
    print(f"  library file:     {seq['library']}")
    print(f"  learning curve:   {curve}")
    print(f"  library pictures: {evolution}")
    print(f"  one trace:        {trace}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
