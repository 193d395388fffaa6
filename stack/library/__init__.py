"""Trajectory libraries used as policies (thesis chapter 3, §3.3.1).

* :mod:`stack.library.index` — :class:`NearestIndex`, an exact nearest-neighbour index over
  weighted points with per-point additive penalties (a forest of numba kd-trees; a few µs per
  single query from Python at 100,000 points).
* :mod:`stack.library.policy` — :class:`TrajectoryLibrary` (maze trajectories -> state-action
  pairs, weights x100 position / x10 velocity, segment discounts) and :class:`LibraryPolicy`
  (observation -> planned action of the nearest pair, with a record of every lookup).
* :mod:`stack.library.feedback` — local linear (TVLQR) feedback gains along a stored trajectory,
  so the policy can add ``-K_k (x - x_k)`` to the nearest pair's action.

See ``docs/library_policy.md``.
"""

from stack.library.feedback import FeedbackConfig, linearize_along, trajectory_gains, tvlqr_gains
from stack.library.index import IndexConfig, NearestIndex, Neighbour, weighted_distances
from stack.library.policy import (
    DEFAULT_CONTROL_PERIOD_S,
    BatchLookup,
    LibraryConfig,
    LibraryPairs,
    LibraryPolicy,
    Lookup,
    StoredTrajectory,
    TrajectoryLibrary,
)

__all__ = [
    "FeedbackConfig",
    "linearize_along",
    "trajectory_gains",
    "tvlqr_gains",
    "IndexConfig",
    "NearestIndex",
    "Neighbour",
    "weighted_distances",
    "DEFAULT_CONTROL_PERIOD_S",
    "BatchLookup",
    "LibraryConfig",
    "LibraryPairs",
    "LibraryPolicy",
    "Lookup",
    "StoredTrajectory",
    "TrajectoryLibrary",
]
