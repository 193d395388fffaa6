"""CPU time per 10 ms control tick of a walking crossing's execution, split into the controllers
(the step executor: trajectory, bumpers, body / flight controllers, feedforward, tipping check)
and the PyBullet backend (``backend.step``: 5 PD ticks of physics, state measurement and the
walking disturbances), with the resulting CPU-time real-time factor.

Each crossing is :func:`stack.walk.run.run_crossing` with the walking disturbances; the timers are
``time.process_time`` around ``StepExecutor.execute`` and ``PyBulletQuadrupedBackend.step``
(wrapped here, not in the library), so planning, setup and the 0.3 s settle are excluded.
A short warm-up crossing compiles the numba kernels first. CPU time is less sensitive than wall
clock to other processes on a shared machine; compare figures measured back to back.

Also prints each crossing's summary (status, steps, planner invocations, simulated time, final
distance): the figures of an optimisation must not change them.

Usage: ``python scripts/bench_walk_tick.py [--cases truncated_rocks:0.39:0 modular_rocks:0.305:1 ...]
[--repeats 1] [--json OUT]``; a case is ``terrain:start_y:seed`` (goal x 1.5 m on ``flat``, else
2.1 m; goal y 0.305 m).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

DEFAULT_CASES = ("truncated_rocks:0.39:0", "modular_rocks:0.305:1", "flat:0.305:0")


def _instrument() -> dict[str, float]:
    """Wrap the executor and the backend with CPU timers; returns the accumulator."""
    from stack.dog.pybullet_backend import PyBulletQuadrupedBackend
    from stack.walk.executor import StepExecutor

    acc = {"execute_s": 0.0, "backend_s": 0.0, "ticks": 0, "in_execute": 0}
    step, execute = PyBulletQuadrupedBackend.step, StepExecutor.execute

    def timed_step(self: Any, command: Any) -> Any:
        t = time.process_time()
        try:
            return step(self, command)
        finally:
            if acc["in_execute"]:
                acc["backend_s"] += time.process_time() - t
                acc["ticks"] += 1

    def timed_execute(self: Any, *args: Any, **kwargs: Any) -> Any:
        t = time.process_time()
        acc["in_execute"] += 1
        try:
            return execute(self, *args, **kwargs)
        finally:
            acc["in_execute"] -= 1
            acc["execute_s"] += time.process_time() - t

    PyBulletQuadrupedBackend.step = timed_step  # type: ignore[method-assign]
    StepExecutor.execute = timed_execute  # type: ignore[method-assign]
    return acc


def run_case(case: str, acc: dict[str, float], disturbances: str = "standard") -> dict[str, Any]:
    from stack.terrain.registry import load_registered_heightmap
    from stack.walk.run import default_backend_config, run_crossing

    terrain, y, seed = case.split(":")
    hm = load_registered_heightmap(terrain)
    goal = (1.5 if terrain == "flat" else 2.1, 0.305)
    acc.update(execute_s=0.0, backend_s=0.0, ticks=0)
    s, _ = run_crossing(hm, start=(0.3, float(y), 0.0), goal_xy=goal, seed=int(seed),
                        backend_config=default_backend_config(int(seed), disturbances=disturbances), record=False)
    ticks = max(int(acc["ticks"]), 1)
    control = acc["execute_s"] - acc["backend_s"]
    return {"case": case, "status": s["status"], "steps": s["steps"], "planner_invocations": s["planner_invocations"],
            "sim_time_s": s["sim_time_s"], "final_distance_m": s["final_distance_m"], "ticks": int(acc["ticks"]),
            "controllers_us_per_tick": round(1e6 * control / ticks, 1),
            "backend_us_per_tick": round(1e6 * acc["backend_s"] / ticks, 1),
            "cpu_rtf": round(0.01 * ticks / acc["execute_s"], 2) if acc["execute_s"] > 0 else None,
            "wall_rtf": s["realtime_factor"]}


def main(argv: list[str] | None = None) -> int:
    from stack.dog.disturbances import DISTURBANCE_CHOICES

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", nargs="+", default=list(DEFAULT_CASES))
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--disturbances", choices=DISTURBANCE_CHOICES, default="standard",
                    help="the walking disturbances (docs/walking.md; default: standard)")
    args = ap.parse_args(argv)
    acc = _instrument()
    from stack.terrain.registry import load_registered_heightmap
    from stack.walk.run import default_backend_config, run_crossing

    run_crossing(load_registered_heightmap("flat"), start=(0.3, 0.305, 0.0), goal_xy=(0.5, 0.305), seed=0,
                 backend_config=default_backend_config(0), record=False)  # warm-up (numba, imports)
    rows = []
    for r in range(args.repeats):
        for case in args.cases:
            row = run_case(case, acc, args.disturbances)
            row["repeat"] = r
            rows.append(row)
            print(f"{case:28s} {row['status']:8s} steps {row['steps']:3d} plans {row['planner_invocations']:2d} "
                  f"sim {row['sim_time_s']:7.3f} s  final {row['final_distance_m']:.4f} m | ticks {row['ticks']:5d}  "
                  f"controllers {row['controllers_us_per_tick']:6.1f} us  backend {row['backend_us_per_tick']:6.1f} us  "
                  f"CPU RTF {row['cpu_rtf']:5.2f}x  wall RTF {row['wall_rtf']}x", flush=True)
    ticks = sum(r["ticks"] for r in rows)
    c = sum(r["controllers_us_per_tick"] * r["ticks"] for r in rows) / ticks
    b = sum(r["backend_us_per_tick"] * r["ticks"] for r in rows) / ticks
    print(f"all: controllers {c:.1f} us + backend {b:.1f} us per tick = {c + b:.1f} us (CPU RTF {1e4 / (c + b):.2f}x)")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"machine": platform.processor() or platform.machine(), "python": sys.version.split()[0],
                                         "date": time.strftime("%Y-%m-%d %H:%M"), "disturbances": args.disturbances, "rows": rows,
                                         "controllers_us_per_tick": round(c, 1), "backend_us_per_tick": round(b, 1)},
                                        indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
