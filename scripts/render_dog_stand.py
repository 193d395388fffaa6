"""A picture of the LittleDog-like robot standing on a rocks board (README; issue 5).

Places the robot in the standing pose on the terrain (appendix A.1 joint angles for feet resting
on the surface), holds it for ``--seconds`` of simulated time on the PyBullet backend, and renders
one frame with PyBullet's software renderer (no display needed).

    .venv/bin/python scripts/render_dog_stand.py [--terrain rocks_board] [--seconds 1]
                                                 [--out docs/results/dog_stand_rocks.png]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from matplotlib.image import imsave

from stack._pybullet import pybullet as p
from stack.dog.backend import JointCommand
from stack.dog.pybullet_backend import PyBulletQuadrupedBackend, standing_start
from stack.errors import StackError
from stack.terrain.registry import load_registered_heightmap


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--terrain", default="rocks_board", help="a registered terrain")
    parser.add_argument("--seconds", type=float, default=1.0, help="simulated time held before the frame [s]")
    parser.add_argument("--size", type=int, nargs=2, default=(960, 640), metavar=("W", "H"))
    parser.add_argument("--out", default="docs/results/dog_stand_rocks.png")
    args = parser.parse_args()
    try:
        backend = PyBulletQuadrupedBackend(load_registered_heightmap(args.terrain))
    except StackError as exc:
        print(f"error: {exc.one_line()}", file=sys.stderr)
        return 2
    with backend:
        body, q = standing_start(backend.terrain_heightmap)
        state = backend.reset(body=body, joint_angles_rad=q)
        for _ in range(max(1, round(args.seconds / backend.command_period_s))):
            state = backend.step(JointCommand.hold(q))
        target = state.truth.body_position_in_world_m.tolist()
        view = p.computeViewMatrixFromYawPitchRoll(target, 0.75, 55, -20, 0, 2, physicsClientId=backend.client_id)
        w, h = args.size
        proj = p.computeProjectionMatrixFOV(50, w / h, 0.01, 5, physicsClientId=backend.client_id)
        _, _, rgb, _, _ = p.getCameraImage(w, h, view, proj, renderer=p.ER_TINY_RENDERER,
                                           physicsClientId=backend.client_id)
        image = np.asarray(rgb, dtype=np.uint8).reshape(h, w, 4)[:, :, :3]
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        imsave(out, image)
        tilt = float(np.degrees(state.truth.tilt_rad))
    print(f"{args.terrain}: standing after {args.seconds:.1f} s (fell: {state.fallen}, tilt {tilt:.1f} deg); wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
