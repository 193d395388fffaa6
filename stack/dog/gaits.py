"""Simple open-loop motions for tests and benchmarks of a backend (not a walking controller:
walking is ``stack.walk``)."""

from __future__ import annotations

import math

import numpy as np

from stack.dog.backend import COMMAND_PERIOD_S, JointCommand
from stack.dog.kinematics import foot_positions_in_body, solve_leg_ik

__all__ = ["trot_in_place"]


def trot_in_place(q_hold: np.ndarray, *, period_s: float = 0.3, lift_m: float = 0.015,
                  command_period_s: float = COMMAND_PERIOD_S) -> list[JointCommand]:
    """One cycle of a trot in place: diagonal pairs (FL+HR, FR+HL) lift their feet ``lift_m`` [m]
    in turn (half a sine per half period ``period_s`` [s]) from the stance ``q_hold (12,)``; one
    command per ``command_period_s``."""
    feet = foot_positions_in_body(q_hold)
    n = int(round(period_s / command_period_s))
    out = []
    for k in range(n):
        q = np.array(q_hold, dtype=np.float64)
        for leg in range(4):
            local = (k / n - (0.0 if leg in (0, 3) else 0.5)) % 1.0
            if local < 0.5:
                q[3 * leg:3 * leg + 3] = solve_leg_ik(leg, feet[leg] + [0.0, 0.0, lift_m * math.sin(2 * math.pi * local)])
        out.append(JointCommand.hold(q))
    return out
