"""Documented experiment defaults shared by the CLI, scripts and the learner (docs/maze_learning.md)."""

from __future__ import annotations

__all__ = ["DEFAULT_NOISE_SCALE", "DEFAULT_POLICY", "POLICIES", "LEARNING_SETUPS", "learning_setup"]

#: Force-noise scale [N per m/s] of the learning experiments (thesis fig. 3.4): the std of the
#: Gaussian noise on each force component is this times the marble's speed. At this level the first
#: planned trajectory alone, followed open-loop, almost never reaches the goal on maze A, so the
#: library's feedback is what makes the difference.
DEFAULT_NOISE_SCALE = 0.01

#: The library policies: ``"feedback"`` = the nearest stored state's action plus its local
#: linear (TVLQR) correction (:mod:`stack.library.feedback`, docs/library_policy.md);
#: ``"nearest"`` = the thesis' plain nearest-neighbour action (§3.3.1).
POLICIES = ("feedback", "nearest")

#: The policy of the learning experiments (fig. 3.4), ``stack maze learn`` and the demo. The
#: plain thesis policy stays available (``--policy nearest``) and fig. 3.4 reports both.
DEFAULT_POLICY = "feedback"

#: Planner settings of the learning experiments per registered maze: the speed bound of planned
#: trajectories [m/s] and the A* hole-cost weight [m^2]. Maze A (few holes): slow plans that keep
#: well away from holes (0.15 m/s, 4e-4). Maze B (36 holes, a hole within ~7 mm of every route):
#: 0.15 m/s and 1e-4 (the A* default); a stronger hole cost makes every step expensive and A*
#: degenerates to uniform-cost search. Any other maze uses 0.3 m/s and 1e-4. Chosen by the sweeps
#: in docs/maze_learning.md (with the feedback policy and A*'s cut at the speed bound).
LEARNING_SETUPS: dict[str, dict[str, float]] = {
    "maze_a": {"max_speed_m_s": 0.15, "hole_cost_weight_m2": 4e-4},
    "maze_b": {"max_speed_m_s": 0.15, "hole_cost_weight_m2": 1e-4},
}
_FALLBACK = {"max_speed_m_s": 0.3, "hole_cost_weight_m2": 1e-4}


def learning_setup(maze_name: str) -> dict[str, float]:
    """The learning experiments' planner settings for a maze (see :data:`LEARNING_SETUPS`)."""
    return dict(LEARNING_SETUPS.get(maze_name, _FALLBACK))
