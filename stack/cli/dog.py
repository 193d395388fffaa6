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

from stack.errors import InvalidInputError

__all__ = ["register", "run_stand", "resolve_dog_terrain"]

#: Longest stand the CLI accepts [s].
MAX_SECONDS = 3600.0


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seconds must be a number, got {text!r}") from None
    if not math.isfinite(value) or value <= 0 or value > MAX_SECONDS:
        raise argparse.ArgumentTypeError(f"--seconds must be in (0, {MAX_SECONDS:g}], got {text!r}")
    return value


def _finite(name: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{name} must be finite, got {text!r}")
        return value

    return parse


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seed must be an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"--seed must be >= 0, got {text!r}")
    return value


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
