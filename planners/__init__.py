"""Planning algorithms, generic over small model interfaces (no simulator imports here).

Only ``planners.ompl_wrapper`` (a later issue) imports OMPL; nothing here imports PyBullet.
"""

from planners.grid_search import GridPath, distance_field, shortest_grid_path

__all__ = ["GridPath", "distance_field", "shortest_grid_path"]
