"""`make demo`: the project's main job on its embedded defaults (thesis ch. 3), both robots.

1. The marble maze: learns a trajectory library on maze A over 30 noisy starts on the analytic
   simulator (A* fills the library; the nearest stored state gives the action plus its local
   feedback correction; failures and stalls add trajectories and discount segments), prints the
   successes per 10 starts; writes the library file (SQLite), the learning curve, the library's
   evolution and one trace.
2. The quadruped: library-driven crossings of a rocks terrain in PyBullet (DIRECT) with the
   walking disturbances (thesis §3.4.2): the step library starts empty, each start's plans are
   added, later starts reuse them; prints per crossing reached / planner invocations / time and
   the library's size; writes the step library (SQLite), the fig. 1.6 picture of the last
   crossing and the fig. 3.9 picture of the library.

Everything goes under ``results/demo/``.

    .venv/bin/python scripts/demo.py [--runs 30] [--seed 0] [--policy feedback|nearest]
        [--dog-terrain truncated_rocks] [--dog-starts 3] [--skip-maze] [--skip-dog] [--out results/demo]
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
    parser.add_argument("--dog-terrain", default="truncated_rocks", help="registered terrain of the quadruped half")
    parser.add_argument("--dog-starts", type=int, default=3, help="crossings that share the step library")
    parser.add_argument("--skip-maze", action="store_true")
    parser.add_argument("--skip-dog", action="store_true")
    parser.add_argument("--out", default="results/demo")
    args = parser.parse_args()
    out = Path(args.out)
    if args.dog_starts < 1:
        print("error: --dog-starts: must be at least 1", file=sys.stderr)
        return 2
    rc = 0 if args.skip_maze else _maze(args, out)
    if rc == 0 and not args.skip_dog:
        rc = _dog(args, out)
    return rc


def _maze(args: argparse.Namespace, out: Path) -> int:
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


#: The quadruped half: starts (x, y, heading [rad]) across the board's width and the goal at the
#: far end (the Table 3.1 layout, docs/walking.md).
DOG_STARTS = ((0.30, 0.305, 0.0), (0.30, 0.27, 0.0), (0.30, 0.34, 0.0), (0.30, 0.235, 0.0), (0.30, 0.375, 0.0))
DOG_GOAL = (2.1, 0.305)


def _dog(args: argparse.Namespace, out: Path) -> int:
    from stack.terrain.registry import load_registered_heightmap
    from stack.walk.figures import save_crossing_figure, save_step_library_figure
    from stack.walk.run import default_backend_config, run_crossing
    from stack.walk.step_library import open_library_source

    try:
        hm = load_registered_heightmap(args.dog_terrain)
        lib_path = out / f"{args.dog_terrain}_step_library.sqlite"
        out.mkdir(parents=True, exist_ok=True)
        if lib_path.exists():
            lib_path.unlink()  # the demo starts from an empty library
        rows, trace, library = [], None, None
        t0 = time.perf_counter()
        starts = [DOG_STARTS[k % len(DOG_STARTS)] for k in range(args.dog_starts)]
        for k, start in enumerate(starts):
            seed = args.seed + 1000 * k
            source = open_library_source(lib_path, heightmap=hm, terrain_name=args.dog_terrain, goal_xy=DOG_GOAL,
                                         goal_radius_m=0.05)
            try:
                summary, trace = run_crossing(hm, start=start, goal_xy=DOG_GOAL, seed=seed, source=source,
                                              backend_config=default_backend_config(seed), terrain_name=args.dog_terrain)
                library = source.library
            finally:
                source.close()
            rows.append(summary)
        wall = time.perf_counter() - t0
        fig16 = save_crossing_figure(trace, out / "dog_crossing.png")
        fig39 = save_step_library_figure(library, out / "dog_step_library.png", hm.resampled(0.01), goal_xy=DOG_GOAL)
    except StackError as exc:
        print(f"error: {exc.one_line()}", file=sys.stderr)
        return 2
    print(f"LittleDog on {args.dog_terrain}: {len(rows)} library-driven crossings to x = {DOG_GOAL[0]} m "
          f"(PyBullet DIRECT, walking disturbances, one step library shared by the starts)")
    for k, (start, r) in enumerate(zip(starts, rows)):
        result = "reached" if r["reached"] else (f"fell ({r.get('fall_reason')})" if r["falls"] else r.get("status"))
        print(f"  start {k + 1} (y = {start[1]:.3f} m): {result}; {r['planner_invocations']} planner invocations "
              f"({r['planning_time_s']:.2f} s), {r['steps']} steps, {r['sim_time_s']:.1f} s, {r['speed_cm_s']:.1f} cm/s")
    print(f"  reached {sum(bool(r['reached']) for r in rows)} of {len(rows)}; planner invocations "
          f"{[r['planner_invocations'] for r in rows]}; library: {len(library)} steps; {wall:.1f} s in all")
    print(f"  step library:     {lib_path}")
    print(f"  last crossing:    {fig16}")
    print(f"  library picture:  {fig39}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
