"""Planning algorithms, generic over small model interfaces (no simulator imports here).

Only ``planners.ompl_wrapper`` (a later issue) imports OMPL; nothing here imports PyBullet.
"""

from planners.grid_search import GridPath, distance_field, shortest_grid_path
from planners.model import STATUS_FAILED, STATUS_GOAL, STATUS_RUNNING, BatchModel, BatchStep

__all__ = [
    "GridPath",
    "distance_field",
    "shortest_grid_path",
    "BatchModel",
    "BatchStep",
    "STATUS_RUNNING",
    "STATUS_GOAL",
    "STATUS_FAILED",
    "GeneralizedPolicyIteration",
    "GPIStats",
    "generalized_policy_iteration",
    "value_iteration_informed",
]

# Imported on first use (numba kernels and scipy load in ~0.5 s): ``planners.GeneralizedPolicyIteration``.
_LAZY_DP = ("GeneralizedPolicyIteration", "GPIStats", "generalized_policy_iteration", "value_iteration_informed")


def __getattr__(name: str):
    if name in _LAZY_DP:
        from planners import dp

        return getattr(dp, name)
    raise AttributeError(f"module 'planners' has no attribute {name!r}")
