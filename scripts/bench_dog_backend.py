"""Real-time factor of the PyBullet quadruped backend (``stack.dog.pybullet_backend``; issue 5 §4).

The loop is the robot's: a 100 Hz command loop (``backend.step``) over the backend's 500 Hz
explicit joint PD (thesis §1.2.2). The commands are precomputed, so the figures are the backend
alone (PyBullet physics + the Python PD + the state the controller gets each period):

* ``stand``: hold the standing start (:func:`~stack.dog.pybullet_backend.standing_start`);
* ``step``: a trot in place -- the diagonal pairs FL+HR and FR+HL lift their feet 1.5 cm in turn
  (half a sine per half period of 0.3 s, joint angles by closed-form leg IK).

Scenarios: ``rocks`` = the registered modular-rocks board ``rocks_board`` (0.61 x 0.61 m, 5 mm
heightmap) with the backend's default settings (physics body resampled to 10 mm); ``rocks-5mm`` =
the same heightmap used as is; ``rocks-feet`` = defaults but only feet and body collide with the
terrain (``leg_terrain_collision=False``); ``flat`` = the infinite plane. Each measurement settles
0.5 s (not timed), then times ``--seconds`` of simulated time; the scenarios are interleaved and repeated
``--repeats`` times (the machine is shared: the best run is the least disturbed one). Reported:
wall-clock real-time factor (best and median), CPU-time real-time factor (``time.process_time``,
less sensitive to other processes), mean contact points, whether it fell, and a breakdown of the
CPU time per PD tick into ``stepSimulation`` and everything else (separate instrumented runs,
the smallest of each part; "everything else" includes ~1 us of the instrumentation).

Usage: ``python scripts/bench_dog_backend.py [--seconds 10] [--repeats 3] [--only rocks,flat] [--json OUT]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from dataclasses import asdict, replace
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from stack._machine import cpu_name
from stack.dog.gaits import trot_in_place
from stack.dog.backend import JointCommand
from stack.dog.pybullet_backend import PyBulletBackendConfig, PyBulletQuadrupedBackend, standing_start

SCENARIOS = ("rocks", "rocks-5mm", "rocks-feet", "flat")
MOTIONS = ("stand", "step")


def make_backend(scenario: str, heightmap: Any) -> PyBulletQuadrupedBackend:
    cfg = PyBulletBackendConfig(stop_on_fall=False)
    if scenario == "flat":
        return PyBulletQuadrupedBackend(None, cfg)
    if scenario == "rocks-5mm":
        cfg = replace(cfg, terrain_resolution_m=None)
    if scenario == "rocks-feet":
        cfg = replace(cfg, leg_terrain_collision=False)
    return PyBulletQuadrupedBackend(heightmap, cfg)


def measure(scenario: str, motion: str, heightmap: Any, seconds: float, breakdown: bool = False) -> dict[str, Any]:
    from stack._pybullet import pybullet as p

    with make_backend(scenario, heightmap) as backend:
        body, q_hold = standing_start(backend.terrain_heightmap)
        backend.reset(body=body, joint_angles_rad=q_hold)
        stand = JointCommand.hold(q_hold)
        for _ in range(50):  # settle 0.5 s onto the feet
            backend.step(stand)
        cycle = trot_in_place(q_hold) if motion == "step" else [stand]
        n = int(round(seconds / backend.command_period_s))
        contacts = samples = 0
        physics_s = 0.0
        real_step = p.stepSimulation
        if breakdown:
            def timed_step(**kwargs: Any) -> Any:
                nonlocal physics_s
                t = time.process_time()
                result = real_step(**kwargs)
                physics_s += time.process_time() - t
                return result
            p.stepSimulation = timed_step
        try:
            t0, c0 = time.perf_counter(), time.process_time()
            for k in range(n):
                state = backend.step(cycle[k % len(cycle)])
                if k % 10 == 0:
                    contacts += len(p.getContactPoints(backend.robot_id, backend.terrain_id, physicsClientId=backend.client_id))
                    samples += 1
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        finally:
            p.stepSimulation = real_step
        truth = state.truth
        ticks = n * backend.config.pd_ticks_per_command
        out = {
            "scenario": scenario, "motion": motion, "simulated_s": n * backend.command_period_s,
            "wall_rtf": n * backend.command_period_s / wall, "cpu_rtf": n * backend.command_period_s / cpu,
            "us_per_pd_tick": wall / ticks * 1e6, "mean_contact_points": contacts / max(samples, 1),
            "fell": bool(state.fallen), "fall_reason": state.fall_reason,
            "final_body_z_m": float(truth.body_position_in_world_m[2]), "final_tilt_deg": math.degrees(truth.tilt_rad),
            "terrain_cells": None if backend.terrain_heightmap is None else [backend.terrain_heightmap.nx, backend.terrain_heightmap.ny],
        }
        if breakdown:  # CPU time (process_time), so other processes' share does not count
            out["physics_us_per_tick"] = physics_s / ticks * 1e6
            out["other_us_per_tick"] = (cpu - physics_s) / ticks * 1e6
        return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per measurement (default 10)")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved repeats (default 3)")
    parser.add_argument("--only", default=",".join(SCENARIOS), help=f"comma-separated scenarios of {SCENARIOS}")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = parser.parse_args(argv)
    scenarios = [s for s in args.only.split(",") if s]
    if any(s not in SCENARIOS for s in scenarios) or args.seconds <= 0 or args.repeats < 1:
        parser.error(f"--only must name scenarios of {SCENARIOS}; --seconds > 0; --repeats >= 1")

    heightmap = None
    if any(s.startswith("rocks") for s in scenarios):
        from stack.terrain.registry import load_registered_heightmap

        heightmap = load_registered_heightmap("rocks_board")
    machine = {
        "cpu": cpu_name(), "cores": os.cpu_count(), "python": platform.python_version(),
        "numpy": np.__version__, "pybullet": metadata.version("pybullet"),
        "load_avg_at_start": list(os.getloadavg()),
    }
    cfg = PyBulletBackendConfig()
    settings = {k: v for k, v in asdict(cfg).items() if k in (
        "pd_period_s", "command_period_s", "physics_steps_per_pd_tick", "solver_iterations",
        "contact_breaking_threshold_m", "contact_processing_threshold_m", "terrain_kind", "terrain_resolution_m",
        "foot_friction", "leg_friction", "body_friction")}
    settings["pd"] = "explicit, Python, TORQUE_CONTROL, velocity motors off, clipped at 3.0 / 3.0 / 1.5 N m"
    print(f"machine: {machine['cpu']}, {machine['cores']} cores, Python {machine['python']}, pybullet {machine['pybullet']}, "
          f"load average {machine['load_avg_at_start'][0]:.2f}")
    print(f"settings: {settings}")

    runs: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for _ in range(args.repeats):
        for scenario in scenarios:
            for motion in MOTIONS:
                runs.setdefault((scenario, motion), []).append(measure(scenario, motion, heightmap, args.seconds))
    breakdown: dict[tuple[str, str], dict[str, float]] = {}
    for _ in range(min(args.repeats, 3)):  # instrumented runs: keep the least disturbed parts
        for key in runs:
            b = measure(key[0], key[1], heightmap, min(args.seconds, 4.0), breakdown=True)
            best = breakdown.setdefault(key, {"physics_us_per_tick": math.inf, "other_us_per_tick": math.inf})
            for part in best:
                best[part] = min(best[part], b[part])
    machine["load_avg_at_end"] = list(os.getloadavg())

    rows = []
    print(f"\n{'scenario':10s} {'motion':6s} {'wall RTF best':>13s} {'median':>7s} {'CPU RTF':>8s} {'us/tick':>8s} "
          f"{'physics':>8s} {'other':>6s} {'contacts':>8s}  fell   (physics / other: CPU us per PD tick)")
    for (scenario, motion), rs in runs.items():
        best = max(rs, key=lambda r: r["wall_rtf"])
        b = breakdown[(scenario, motion)]
        row = {
            "scenario": scenario, "motion": motion,
            "wall_rtf_best": best["wall_rtf"], "wall_rtf_median": statistics.median(r["wall_rtf"] for r in rs),
            "cpu_rtf_best": max(r["cpu_rtf"] for r in rs), "us_per_pd_tick_best": best["us_per_pd_tick"],
            "physics_us_per_tick": b["physics_us_per_tick"], "other_us_per_tick": b["other_us_per_tick"],
            "mean_contact_points": best["mean_contact_points"], "fell_any": any(r["fell"] for r in rs),
            "final_body_z_m": best["final_body_z_m"], "final_tilt_deg": best["final_tilt_deg"],
            "terrain_cells": best["terrain_cells"], "runs": rs,
        }
        rows.append(row)
        print(f"{scenario:10s} {motion:6s} {row['wall_rtf_best']:12.1f}x {row['wall_rtf_median']:6.1f}x {row['cpu_rtf_best']:7.1f}x "
              f"{row['us_per_pd_tick_best']:8.1f} {row['physics_us_per_tick']:8.1f} {row['other_us_per_tick']:6.1f} "
              f"{row['mean_contact_points']:8.1f}  {'yes' if row['fell_any'] else 'no'}")
    print(f"\nload average at the end: {machine['load_avg_at_end'][0]:.2f} (2-core machine: above ~2 the runs share the CPU)")
    print("target: >= 20x for the backend alone on the rocks board")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"machine": machine, "settings": settings, "seconds": args.seconds,
                                         "repeats": args.repeats, "rows": rows}, indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
