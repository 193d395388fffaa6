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
]
