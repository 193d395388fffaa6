"""Crossings of the thesis' Table 3.1 terrains and a flat board by sequential execution with
replanning (thesis §3.4.1; issue 6 §7), with the walking disturbances on.

For every terrain, every start (x = 0.3 m, y from ``--start-y``, heading +x) and every seed, one
crossing to the goal at the far end; prints per crossing and per terrain: reached / fell /
stuck, execution time, speed, planner invocations, planning time, real-time factor; writes
``dog_crossings.json`` and the fig. 1.6 view of the first reached rocks (else any) crossing.

    .venv/bin/python scripts/exp_dog_crossings.py [--terrains flat modular_rocks truncated_rocks slopes]
        [--start-y 0.22 0.26 0.305 0.35 0.39] [--seeds 0] [--workers 2] [--disturbances standard|heavy|off]
        [--out docs/results] [--quick]

``--quick``: one flat crossing of 0.4 m (the smoke test in ``make test``), output under
``results/dog_crossings_quick``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

#: Goal x [m] per terrain (the last board's middle); every terrain is 0.61 m wide (y 0 .. 0.61).
GOALS_X = {"flat": 1.5, "modular_rocks": 2.1, "truncated_rocks": 2.1, "slopes": 2.1}
START_X = 0.3
GOAL_Y = 0.305


def _one(job: tuple[str, float, int, str, str]) -> dict:
    terrain, start_y, seed, disturbances, trace_dir = job
    from stack.terrain.registry import load_registered_heightmap
    from stack.walk.run import default_backend_config, run_crossing
    from stack.walk.trace import save_crossing_trace

    hm = load_registered_heightmap(terrain)
    goal_x = GOALS_X.get(terrain, hm.bounds_in_world[2] - 0.3)
    t0 = time.perf_counter()
    summary, trace = run_crossing(hm, start=(START_X, start_y, 0.0), goal_xy=(goal_x, GOAL_Y), seed=seed,
                                  backend_config=default_backend_config(seed, disturbances=disturbances),
                                  terrain_name=terrain)
    name = f"{terrain}_y{start_y:.3f}_s{seed}.npz"
    save_crossing_trace(trace, Path(trace_dir) / name)
    return {"terrain": terrain, "start": [START_X, start_y, 0.0], "goal": [goal_x, GOAL_Y], "seed": seed,
            "trace": name, "wall_s": round(time.perf_counter() - t0, 2), **summary}


def _summarise(rows: list[dict]) -> dict:
    from stack.walk.falls import FALL_KINDS

    out = {}
    for terrain in dict.fromkeys(r["terrain"] for r in rows):
        rs = [r for r in rows if r["terrain"] == terrain]
        reached = [r for r in rs if r["reached"]]
        ex = sum(r["sim_time_s"] for r in rs)
        out[terrain] = {
            "crossings": len(rs),
            "reached": len(reached),
            "falls": sum(r["falls"] for r in rs),
            # stack.walk.falls: "tip" (centre of mass outside its support), "graze" (the box hit a
            # rock while the robot stood balanced), "tilt"
            "falls_by_kind": {k: sum(1 for r in rs if (r.get("fall_detail") or {}).get("kind") == k)
                              for k in FALL_KINDS},
            "not_reached_without_fall": sum(1 for r in rs if not r["reached"] and not r["falls"]),
            "mean_planner_invocations": round(sum(r["planner_invocations"] for r in rs) / len(rs), 2),
            "mean_speed_reached_cm_s": round(sum(r["speed_cm_s"] for r in reached) / len(reached), 2) if reached else None,
            "planning_over_execution": round(sum(r["planning_time_s"] for r in rs) / ex, 4) if ex > 0 else None,
            "realtime_factor": round(ex / sum(r["execution_wall_s"] for r in rs), 2)
            if sum(r["execution_wall_s"] for r in rs) > 0 else None,
        }
    return out


def main() -> int:
    from stack.dog.disturbances import DISTURBANCE_CHOICES

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--terrains", nargs="+", default=["flat", "modular_rocks", "truncated_rocks", "slopes"])
    parser.add_argument("--start-y", nargs="+", type=float, default=[0.22, 0.26, 0.305, 0.35, 0.39])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--disturbances", choices=DISTURBANCE_CHOICES, default="standard",
                        help="the walking disturbances (docs/walking.md; default: standard)")
    parser.add_argument("--no-disturbances", action="store_true", help="the same as --disturbances off")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--quick", action="store_true", help="one 0.4 m flat crossing (smoke test)")
    args = parser.parse_args()
    if args.workers < 1 or any(s < 0 for s in args.seeds):
        print("error: --workers must be >= 1 and seeds >= 0", file=sys.stderr)
        return 2
    if args.quick:
        GOALS_X["flat"] = 0.7
        args.terrains, args.start_y, args.seeds = ["flat"], [0.305], [0]
        args.no_disturbances = True
    if args.no_disturbances:
        args.disturbances = "off"
    out = args.out or (ROOT / ("results/dog_crossings_quick" if args.quick else "docs/results"))
    trace_dir = ROOT / "results" / ("dog_crossings_quick" if args.quick else "dog_crossings") / "traces"
    out.mkdir(parents=True, exist_ok=True)
    trace_dir.mkdir(parents=True, exist_ok=True)
    jobs = [(t, y, s, args.disturbances, str(trace_dir)) for t in args.terrains for y in args.start_y
            for s in args.seeds]
    t0 = time.perf_counter()
    rows = []
    if args.workers == 1 or len(jobs) == 1:
        results = map(_one, jobs)
    else:
        pool = ProcessPoolExecutor(max_workers=args.workers)
        results = pool.map(_one, jobs)
    for r in results:
        rows.append(r)
        print(f"{r['terrain']:16s} y={r['start'][1]:.3f} seed {r['seed']}: {r['status']:10s} "
              f"{r['sim_time_s']:6.1f} s {r['speed_cm_s']:5.1f} cm/s, {r['steps']:3d} steps, "
              f"{r['planner_invocations']} plans ({r['planning_time_s']:.2f} s), {r['realtime_factor']}x real time",
              flush=True)
    summary = _summarise(rows)
    for terrain, s in summary.items():
        print(f"{terrain}: {s}")
    result = {"command": " ".join(sys.argv), "disturbances": args.disturbances, "summary": summary,
              "crossings": rows, "wall_s": round(time.perf_counter() - t0, 1)}
    (out / "dog_crossings.json").write_text(json.dumps(result, indent=1) + "\n")
    pick = next((r for r in rows if r["reached"] and "rocks" in r["terrain"]), None) or \
        next((r for r in rows if r["reached"]), rows[0])
    from stack.walk.figures import save_crossing_figure
    from stack.walk.trace import load_crossing_trace

    fig = save_crossing_figure(load_crossing_trace(trace_dir / pick["trace"]), out / "fig1_6_crossing.png")
    print(f"wrote {out / 'dog_crossings.json'} and {fig}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
