"""Benchmark of the quadruped kinematics (``stack.dog.kinematics``; thesis appendix A.1).

Measures, each single call timed alone from Python (median and p90 over ``--calls`` calls):

* single-leg IK: ``solve_leg_ik`` (the scalar path) and ``leg_ik`` on one target (the vectorised
  path), on random reachable targets of all four legs (feet of random joint angles within the
  limits, natural knee bend);
* the full-body appendix A.1 solve ``joint_angles_for_feet`` (body pose + four world footholds ->
  12 joint angles): footholds of the standing pose, the body moved +-2 cm and rotated +-0.1 rad;
* for reference: FK of the four feet (closed form and Pinocchio) and the Pinocchio leg Jacobians;

and vectorised throughput (best of 3): ``leg_ik`` / ``leg_reachable`` over ``--batch`` targets
(a mix of reachable and unreachable ones), ``stance_ik`` over ``--batch`` body poses. Every
answer is checked: the round-trip error of the reachable targets through Pinocchio's FK is printed.

Usage: ``python scripts/bench_dog_ik.py [--calls 20000] [--batch 100000] [--seed 0]``.
"""

from __future__ import annotations

import argparse
import math
import platform
import time

import numpy as np
import pinocchio as pin

from stack._machine import cpu_name
from stack.dog import kinematics as K
from stack.dog.model import LEG_NAMES, PARAMETERS, BodyPose, rotation_from_rpy


def reachable_leg_targets(rng: np.random.Generator, n: int, leg: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(n,)`` leg indices (random, or all ``leg``) and ``(n, 3)`` reachable foot targets in the body frame."""
    legs = rng.integers(0, 4, n) if leg is None else np.full(n, leg)
    targets = np.empty((n, 3))
    for i in range(4):
        g = PARAMETERS.leg(i)
        lo, hi = g.lower_limits.copy(), g.upper_limits.copy()
        straight = math.atan2(g.position_foot_in_lower_leg[0], -g.position_foot_in_lower_leg[2])
        if g.knee_bend < 0:
            hi[2] = straight
        else:
            lo[2] = straight
        sel = legs == i
        targets[sel] = K.leg_forward_kinematics(i, rng.uniform(lo, hi, size=(int(sel.sum()), 3)))
    return legs, targets


def body_poses(rng: np.random.Generator, n: int, home: BodyPose) -> tuple[np.ndarray, np.ndarray]:
    positions = home.position_in_world + rng.uniform([-0.02, -0.02, -0.03], [0.02, 0.02, 0.005], size=(n, 3))
    rotations = np.stack([home.rotation @ rotation_from_rpy(*r) for r in rng.uniform(-0.1, 0.1, size=(n, 3))])
    return positions, rotations


def time_calls(fn, args: list) -> np.ndarray:
    """Per-call latencies [µs] of ``fn(*a)`` for each ``a`` in ``args``, each call timed alone."""
    out = np.empty(len(args))
    clock = time.perf_counter_ns
    for i, a in enumerate(args):
        t0 = clock()
        fn(*a)
        out[i] = clock() - t0
    return out / 1000.0


def best_of(fn, repeats: int = 3) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20_000, help="single calls timed per measurement")
    parser.add_argument("--batch", type=int, default=100_000, help="targets / poses in the vectorised measurements")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    kin = K.default_kinematics()

    print(f"machine: {cpu_name()}, {platform.machine()}, Python {platform.python_version()}, "
          f"numpy {np.__version__}, pinocchio {pin.__version__}")
    print(f"single calls: median / p90 over {args.calls} calls; vectorised: best of 3 over {args.batch}")

    rows: list[tuple[str, np.ndarray]] = []
    legs, targets = reachable_leg_targets(rng, args.calls)
    leg_names = [LEG_NAMES[i] for i in legs]
    single = [(name, t.copy()) for name, t in zip(leg_names, targets)]
    K.solve_leg_ik(*single[0])  # warm-up
    rows.append(("single-leg IK, solve_leg_ik (scalar)", time_calls(K.solve_leg_ik, single)))
    rows.append(("single-leg IK, leg_ik on 1 target (vectorised path)", time_calls(K.leg_ik, single)))

    stand = PARAMETERS.standing_joint_angles()
    home = BodyPose.from_rpy([0.0, 0.0, K.standing_body_height_m()])
    footholds = K.foot_positions_in_world(home, stand)
    positions, rotations = body_poses(rng, args.calls, home)
    poses = [(BodyPose.from_rotation(p, R), footholds) for p, R in zip(positions, rotations)]
    rows.append(("full-body A.1, joint_angles_for_feet", time_calls(K.joint_angles_for_feet, poses)))

    qs = [(q,) for q in rng.uniform(PARAMETERS.lower_limits(), PARAMETERS.upper_limits(), size=(args.calls, 12))]
    rows.append(("FK 4 feet, closed form (foot_positions_in_body)", time_calls(K.foot_positions_in_body, qs)))
    rows.append(("FK 4 feet, Pinocchio (DogKinematics.foot_positions_in_world)",
                 time_calls(kin.foot_positions_in_world, [(home, q) for (q,) in qs])))
    rows.append(("leg Jacobians 4x3x3, Pinocchio", time_calls(kin.leg_jacobians_in_body, qs)))

    width = max(len(name) for name, _ in rows)
    for name, lat in rows:
        print(f"{name:<{width}}  median {np.median(lat):7.1f} µs   p90 {np.percentile(lat, 90):7.1f} µs")

    # vectorised throughput
    _, reach_targets = reachable_leg_targets(rng, args.batch // 2, leg=0)  # half reachable by FL, half random
    mixed = np.concatenate([reach_targets,
                            PARAMETERS.leg(0).position_hip_roll_in_body + rng.uniform(-0.2, 0.2, (args.batch - args.batch // 2, 3))])
    t_ik = best_of(lambda: K.leg_ik("FL", mixed))
    t_reach = best_of(lambda: K.leg_reachable("FL", mixed))
    bpos, brot = body_poses(rng, args.batch, home)
    t_stance = best_of(lambda: K.stance_ik(bpos, brot, footholds))
    print(f"leg_ik vectorised         {args.batch / t_ik / 1e6:6.2f} M targets/s")
    print(f"leg_reachable vectorised  {args.batch / t_reach / 1e6:6.2f} M targets/s")
    print(f"stance_ik (A.1) vectorised {args.batch / t_stance / 1e6:5.2f} M poses/s ({4 * args.batch / t_stance / 1e6:.2f} M leg solves/s)")

    # correctness of what was timed
    worst = 0.0
    for (name, t) in single[: min(len(single), 2000)]:
        q = np.array(stand)
        i = LEG_NAMES.index(name)
        q[3 * i:3 * i + 3] = K.solve_leg_ik(name, t)
        worst = max(worst, float(np.linalg.norm(kin.foot_positions_in_body(q)[i] - t)))
    n_check = min(2000, len(bpos))
    res = K.stance_ik(bpos[:n_check], brot[:n_check], footholds)
    assert res.all_reachable.all()
    for t in range(0, n_check, 10):
        pose = BodyPose.from_rotation(bpos[t], brot[t])
        worst = max(worst, float(np.abs(kin.foot_positions_in_world(pose, res.joint_angles[t]) - footholds).max()))
    mixed_ok = K.leg_ik("FL", mixed).reachable.mean()
    print(f"check: worst round-trip error through Pinocchio's FK {worst:.1e} m; "
          f"{100 * mixed_ok:.0f}% of the mixed batch reachable")


if __name__ == "__main__":
    main()
