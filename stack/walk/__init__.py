"""Walking across rough terrain (thesis §3.4, appendices A–E): stances and the safety monitor,
the LittleDog footstep model for ``planners.footstep``, step execution (appendix A), the body and
flight-foot controllers (B–D), virtual bumpers (E) and sequential execution with replanning.

Only :mod:`stack.walk.stance` is imported here; the other modules are imported where needed
(some import Pinocchio or FCL). See ``docs/walking.md``.
"""

from stack.walk.stance import (
    FL,
    FR,
    GAIT_ORDER,
    HL,
    HR,
    SafetyConfig,
    SafetyVerdict,
    check_step,
    check_steps,
    diagonal_distances,
    incircle_radius,
    next_leg,
    stance_after,
    support_legs,
    support_roles,
    triangle_margin,
)

__all__ = [
    "FL", "FR", "HL", "HR", "GAIT_ORDER",
    "SafetyConfig", "SafetyVerdict", "check_step", "check_steps",
    "diagonal_distances", "incircle_radius", "next_leg", "stance_after",
    "support_legs", "support_roles", "triangle_margin",
]
