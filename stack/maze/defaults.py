"""Documented experiment defaults shared by the CLI, scripts and the learner (docs/maze_learning.md)."""

from __future__ import annotations

__all__ = ["DEFAULT_NOISE_SCALE", "LEARNING_SETUPS", "learning_setup"]

#: Force-noise scale [N per m/s] of the learning experiments (thesis fig. 3.4): the std of the
#: Gaussian noise on each force component is this times the marble's speed. At this level the first
#: planned trajectory alone, followed open-loop, almost never reaches the goal on maze A, so the
#: library's feedback is what makes the difference.
DEFAULT_NOISE_SCALE = 0.01

#: Planner settings of the learning experiments per registered maze: the speed bound of planned
#: trajectories [m/s] and the A* hole-cost weight [m^2]. Maze A (few holes): slow plans that keep
#: well away from holes (0.15 m/s, 4e-4). Maze B (36 holes, a hole within ~7 mm of every route):
#: a strong hole cost makes every step expensive and A* degenerates to uniform-cost search, and
#: a low speed bound prunes the multiplier's successors, so it uses 0.3 m/s and 1e-4 (the A*
#: default). Any other maze uses the maze B setting. Chosen by the sweeps in docs/maze_learning.md.
LEARNING_SETUPS: dict[str, dict[str, float]] = {
    "maze_a": {"max_speed_m_s": 0.15, "hole_cost_weight_m2": 4e-4},
    "maze_b": {"max_speed_m_s": 0.3, "hole_cost_weight_m2": 1e-4},
}
_FALLBACK = {"max_speed_m_s": 0.3, "hole_cost_weight_m2": 1e-4}


def learning_setup(maze_name: str) -> dict[str, float]:
    """The learning experiments' planner settings for a maze (see :data:`LEARNING_SETUPS`)."""
    return dict(LEARNING_SETUPS.get(maze_name, _FALLBACK))
