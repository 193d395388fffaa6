"""Documented experiment defaults shared by the CLI, scripts and the learner (docs/maze_learning.md)."""

__all__ = ["DEFAULT_NOISE_SCALE"]

#: Force-noise scale [N per m/s] of the learning experiments (thesis fig. 3.4): the std of the
#: Gaussian noise on each force component is this times the marble's speed. At this level the first
#: planned trajectory alone, followed open-loop, almost never reaches the goal on maze A, so the
#: library's feedback is what makes the difference.
DEFAULT_NOISE_SCALE = 0.01
