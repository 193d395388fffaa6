"""``stack dog ...``: the simulated LittleDog (thesis §1.2.2; ``docs/dog_backend.md``).

``stack dog stand TERRAIN --seconds T [--json] [--gui]`` spawns the robot in the standing pose on
the terrain and holds it with the on-board PD for ``T`` seconds. TERRAIN is ``flat`` (an infinite
plane at z = 0), a registered terrain name (``terrains/boards/<name>.json``, e.g. ``rocks_board``),
a ``stack-terrain/1`` spec (``.json``) or a heightmap (``.npz``).

Exit codes: 0 the robot stood, 1 it fell (or the simulator failed, e.g. ``--gui`` without a
display), 2 bad input (one line on stderr), 3 no standing pose fits the terrain.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

import numpy as np

from stack.cli._args import number, seed
from stack.dog.disturbances import DISTURBANCE_CHOICES
from stack.errors import InvalidInputError

__all__ = ["register", "run_stand", "resolve_dog_terrain"]

#: Exit code when no footstep plan exists from the start (issue 6 §6).
EXIT_NO_PLAN = 3

#: Longest stand the CLI accepts [s].
MAX_SECONDS = 3600.0


_positive_seconds = number("--seconds", low=0.0, low_open=True, high=MAX_SECONDS)
_seed = seed


def _finite(name: str):
    return number(name)


def _positive(name: str):
    return number(name, low=0.0, low_open=True)


def resolve_dog_terrain(text: str):
    """``(heightmap or None, label)``: ``flat`` is the plane (``None``); anything else goes through
    :func:`stack.cli.terrain.resolve_terrain` (registered name, spec ``.json`` or heightmap ``.npz``)."""
    if text == "flat":
        return None, "flat"
    from stack.cli.terrain import resolve_terrain

    heightmap, spec = resolve_terrain(text)
    return heightmap, (spec.name if spec is not None else (heightmap.name or text))


def run_stand(
    terrain: Any,
    seconds: float,
    *,
    seed: int = 0,
    gui: bool = False,
    xy_in_world: Any = None,
    yaw_rad: float = 0.0,
    config: Any = None,
) -> dict[str, Any]:
    """Stand on ``terrain`` (a heightmap or ``None`` for the plane) for ``seconds`` and report.

    Procedure (``docs/dog_backend.md``): :func:`~stack.dog.pybullet_backend.standing_start` puts a
    level body above the terrain with the four foot spheres at their standing-pose positions,
    resting on the physics surface (joint angles by appendix A.1; on flat ground exactly the
    standing pose), 2 mm high; the robot drops onto its feet and the PD holds those joint angles at
    100 Hz commands / 500 Hz PD. The stand ends early if the robot falls.

    Returns a JSON-friendly dict: ``fell``, ``fall_reason``, ``fall_time_s``, ``body_height_m``
    (final height of the body origin above the mean ground height under the four feet),
    ``body_z_m``, ``max_tilt_deg`` (largest angle between body z and world z over the stand),
    final roll / pitch, feet in contact, peak |torque| per joint kind, ``realtime_factor``
    (simulated / wall-clock seconds of the stepping loop) and the settings.
    """
    from dataclasses import replace

    from stack.dog.backend import JointCommand
    from stack.dog.kinematics import foot_positions_in_world
    from stack.dog.model import JOINT_KINDS, LEG_NAMES
    from stack.dog.pybullet_backend import PyBulletBackendConfig, PyBulletQuadrupedBackend, standing_start

    cfg = config if config is not None else PyBulletBackendConfig()
    cfg = replace(cfg, seed=seed, gui=gui)
    with PyBulletQuadrupedBackend(terrain, cfg) as backend:
        surface = backend.terrain_heightmap
        body, q_hold = standing_start(surface, xy_in_world=xy_in_world, yaw_rad=yaw_rad, params=backend.params)
        state = backend.reset(body=body, joint_angles_rad=q_hold)
        command = JointCommand.hold(q_hold)
        n = max(1, int(round(seconds / backend.command_period_s)))
        max_tilt = state.truth.tilt_rad
        peak = np.zeros(len(q_hold))
        wall0 = time.perf_counter()
        cpu0 = time.process_time()
        for _ in range(n):
            state = backend.step(command)
            truth = state.truth
            max_tilt = max(max_tilt, truth.tilt_rad)
            np.maximum(peak, np.abs(truth.joint_torques_nm), out=peak)
            if state.fallen:
                break
        wall = time.perf_counter() - wall0
        cpu = time.process_time() - cpu0
        truth = state.truth
        feet = foot_positions_in_world(truth.body, truth.joint_angles_rad, backend.params)
        ground = np.zeros(4) if surface is None else surface.height_at(feet[:, :2], outside=np.nan)
        ground_mean = float(np.nanmean(ground)) if np.any(np.isfinite(ground)) else 0.0
        roll, pitch, _ = truth.roll_pitch_yaw_rad
        per_kind = peak.reshape(4, 3).max(axis=0)
        limits = backend.params.torque_limit_nm
        simulated = truth.time_s
        return {
            "terrain_cells": None if surface is None else [surface.nx, surface.ny],
            "terrain_resolution_m": None if surface is None else surface.resolution_m,
            "seconds": float(seconds),
            "simulated_s": simulated,
            "fell": bool(state.fallen),
            "fall_reason": state.fall_reason or None,
            "fall_time_s": simulated if state.fallen else None,
            "body_height_m": float(truth.body_position_in_world_m[2] - ground_mean),
            "body_z_m": float(truth.body_position_in_world_m[2]),
            "body_xy_m": truth.body_position_in_world_m[:2].tolist(),
            "max_tilt_deg": math.degrees(max_tilt),
            "final_roll_deg": math.degrees(roll),
            "final_pitch_deg": math.degrees(pitch),
            "feet_in_contact": dict(zip(LEG_NAMES, truth.foot_contacts.tolist())),
            "peak_torque_nm": dict(zip(JOINT_KINDS, per_kind.tolist())),
            "torque_limit_nm": dict(zip(JOINT_KINDS, [float(v) for v in limits])),
            "realtime_factor": simulated / wall if wall > 0 else math.inf,
            "cpu_realtime_factor": simulated / cpu if cpu > 0 else math.inf,
            "wall_s": wall,
            "seed": seed,
            "settings": {
                "pd_rate_hz": 1.0 / backend.pd_period_s,
                "command_rate_hz": 1.0 / backend.command_period_s,
                "solver_iterations": cfg.solver_iterations,
                "contact_breaking_threshold_m": cfg.contact_breaking_threshold_m,
                "contact_processing_threshold_m": cfg.contact_processing_threshold_m,
                "terrain_kind": None if surface is None else cfg.terrain_kind,
                "foot_friction": cfg.foot_friction,
            },
        }


def _cmd_stand(args: argparse.Namespace) -> int:
    if (args.x is None) != (args.y is None):
        raise InvalidInputError("--x/--y", "give both or neither", [args.x, args.y])
    terrain, label = resolve_dog_terrain(args.terrain)
    xy = None if args.x is None else (args.x, args.y)
    report = run_stand(terrain, args.seconds, seed=args.seed, gui=args.gui, xy_in_world=xy,
                       yaw_rad=math.radians(args.yaw_deg))
    report = {"terrain": label, **report}
    if args.json:
        sys.stdout.write(json.dumps(report) + "\n")
    elif report["fell"]:
        print(f"fell on {label} after {report['fall_time_s']:.2f} s ({report['fall_reason']}); "
              f"max tilt {report['max_tilt_deg']:.1f} deg; {report['realtime_factor']:.1f}x real time")
    else:
        down = sum(report["feet_in_contact"].values())
        print(f"stood {report['simulated_s']:.2f} s on {label}: body {report['body_height_m']:.4f} m above the ground "
              f"under the feet, max tilt {report['max_tilt_deg']:.2f} deg, {down} feet down, "
              f"{report['realtime_factor']:.1f}x real time")
    return 1 if report["fell"] else 0



def _cmd_cross(args: argparse.Namespace) -> int:
    from stack.cli.terrain import resolve_terrain

    heightmap, spec = resolve_terrain(args.terrain)
    label = spec.name if spec is not None else (heightmap.name or args.terrain)
    x, y, yaw_deg = args.start
    from stack.walk.crossing import CrossingConfig
    from stack.walk.run import run_crossing

    config = CrossingConfig(goal_radius_m=args.goal_radius)
    for name, xy in (("start", (x, y)), ("goal", tuple(args.goal))):
        if not bool(heightmap.contains(np.array([xy]))[0]):
            raise InvalidInputError(name, "must lie on the terrain", list(xy))
    if args.library is not None and args.mode != "library":
        raise InvalidInputError("--library", "only with --mode library", args.library)
    source = None  # sequential execution with replanning
    if args.mode == "library":
        if args.library is None:
            raise InvalidInputError("--library", "--mode library needs a library file (--library LIB)")
        from stack.walk.step_library import open_library_source

        source = open_library_source(args.library, heightmap=heightmap, terrain_name=label,
                                     goal_xy=tuple(args.goal), goal_radius_m=args.goal_radius)
    from stack.walk.run import default_backend_config

    disturbances = "off" if args.no_disturbances else args.disturbances
    try:
        library_before = len(source.library) if source is not None else None
        summary, trace = run_crossing(heightmap, start=(x, y, math.radians(yaw_deg)), goal_xy=tuple(args.goal),
                                      seed=args.seed, config=config, source=source, gui=args.gui, terrain_name=label,
                                      record=args.trace is not None,
                                      backend_config=default_backend_config(args.seed, disturbances=disturbances))
        if source is not None:
            summary["library"] = {"file": str(args.library), "steps_before": library_before,
                                  "steps_after": len(source.library), "plans_added": source.plans_added}
    finally:
        if source is not None:
            source.close()
    summary = {"terrain": label, "mode": args.mode, "seed": args.seed, **summary}
    if args.trace is not None and trace is not None:
        from stack.walk.trace import save_crossing_trace

        save_crossing_trace(trace, args.trace)
    if args.json:
        sys.stdout.write(json.dumps(summary) + "\n")
    else:
        state = "reached the goal" if summary["reached"] else f"did not reach the goal ({summary['status']})"
        print(f"{label}: {state} in {summary['sim_time_s']:.1f} s ({summary['speed_cm_s']:.1f} cm/s), "
              f"{summary['steps']} steps, {summary['planner_invocations']} planner invocations "
              f"({summary['planning_time_s']:.2f} s planning), falls {summary['falls']}")
    if summary["status"] == "no_plan":
        return EXIT_NO_PLAN
    return 0 if summary["reached"] else 1


def _cmd_show(args: argparse.Namespace) -> int:
    from stack.walk.figures import save_crossing_figure
    from stack.walk.trace import load_crossing_trace

    trace = load_crossing_trace(args.trace)
    path = save_crossing_figure(trace, args.out)
    print(f"wrote {path}")
    return 0


def register(domains: argparse._SubParsersAction) -> None:
    dog = domains.add_parser("dog", help="the LittleDog-like quadruped in simulation (thesis §1.2.2)")
    commands = dog.add_subparsers(dest="command", metavar="COMMAND", parser_class=type(dog))
    dog.set_defaults(handler=lambda args: (dog.print_help(sys.stderr), 2)[1])

    p = commands.add_parser("stand", help="spawn in the standing pose on a terrain and hold it (PyBullet)")
    p.add_argument("terrain", metavar="TERRAIN",
                   help="'flat' (plane), a registered terrain name, a stack-terrain/1 spec (.json) or a heightmap (.npz)")
    p.add_argument("--seconds", type=_positive_seconds, default=10.0, help="simulated time to hold the stand [s] (default 10)")
    p.add_argument("--json", action="store_true", help="print one JSON object (fell, body_height_m, max_tilt_deg, realtime_factor, ...)")
    p.add_argument("--gui", action="store_true", help="open the PyBullet GUI (needs a display); runs at real time")
    p.add_argument("--seed", type=_seed, default=0, help="backend seed (noise and slips are off by default)")
    p.add_argument("--x", type=_finite("--x"), default=None, help="body x in the world [m] (default: terrain centre)")
    p.add_argument("--y", type=_finite("--y"), default=None, help="body y in the world [m] (default: terrain centre)")
    p.add_argument("--yaw-deg", type=_finite("--yaw-deg"), default=0.0, help="heading [deg] (default 0: along +x)")
    p.set_defaults(handler=_cmd_stand)

    p = commands.add_parser("cross", help="walk across a terrain to a goal (footstep planner, appendix A controllers)")
    p.add_argument("terrain", metavar="TERRAIN", help="a registered terrain name, a stack-terrain/1 spec (.json) or a heightmap (.npz)")
    p.add_argument("--start", nargs=3, type=_finite("--start"), required=True, metavar=("X", "Y", "YAW"),
                   help="start body position [m] and heading [deg]")
    p.add_argument("--goal", nargs=2, type=_finite("--goal"), required=True, metavar=("X", "Y"), help="goal [m]")
    p.add_argument("--goal-radius", type=_positive("--goal-radius"), default=0.05,
                   help="the goal is reached when the body centre is within this in x-y [m] (default 0.05)")
    p.add_argument("--mode", choices=("sequential", "library"), default="sequential",
                   help="sequential execution with replanning (thesis §3.4.1, default) or the step library (§3.4.2)")
    p.add_argument("--library", default=None,
                   help="step library file (SQLite store) for --mode library: created, or loaded and extended")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the slips, patches and noise (default 0)")
    p.add_argument("--disturbances", choices=DISTURBANCE_CHOICES, default="standard",
                   help="the slips, low-friction patches, placement and motion-capture noise: the "
                        "experiments' set (standard, the default), the first preset with twice the slips "
                        "and placement noise (heavy), or none (off); docs/walking.md")
    p.add_argument("--no-disturbances", action="store_true", help="the same as --disturbances off")
    p.add_argument("--trace", default=None, help="write the crossing trace (stack-dog-trace/1 .npz)")
    p.add_argument("--gui", action="store_true", help="open the PyBullet GUI (needs a display)")
    p.add_argument("--json", action="store_true", help="print one JSON object (reached, sim_time_s, planner_invocations, ...)")
    p.set_defaults(handler=_cmd_cross)

    p = commands.add_parser("show", help="draw a crossing trace (thesis fig. 1.6 view)")
    p.add_argument("trace", metavar="TRACE", help="a stack-dog-trace/1 .npz")
    p.add_argument("--out", required=True, help="PNG to write")
    p.set_defaults(handler=_cmd_show)
