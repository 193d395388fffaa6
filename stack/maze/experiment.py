"""Running learning experiments on the maze (thesis §3.3.2): one sequence of starts from an empty
library persisted in its own store, and the open-loop baseline of the first plan. Shared by
``scripts/exp_maze_learning.py`` and ``scripts/demo.py``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from stack.library import TrajectoryLibrary
from stack.maze.learning import LearningConfig, LibraryLearner
from stack.maze.library_store import StoreSink, open_maze_store
from stack.maze.model_plant import ModelPlant, ModelPlantConfig
from stack.maze.physics import MazePhysicsConfig
from stack.maze.defaults import learning_setup
from stack.maze.planning import MazeAStarConfig, MazePlanningConfig, maze_astar, maze_problem
from stack.maze.rollout import run_episode

__all__ = ["learning_components", "open_loop_success", "run_sequence"]


def learning_components(maze, *, seed: int = 0, **overrides):
    """The A* planner and learning configuration of the experiments for ``maze``
    (:func:`stack.maze.defaults.learning_setup`); ``overrides`` go to :class:`LearningConfig`."""
    setup = learning_setup(maze.name)
    planner = maze_astar(maze, MazeAStarConfig(hole_cost_weight_m2=setup["hole_cost_weight_m2"]))
    config = LearningConfig(seed=seed, planning=MazePlanningConfig(max_speed_m_s=setup["max_speed_m_s"]), **overrides)
    return planner, config


def open_loop_success(maze, planner, config: LearningConfig, noise: float, *, trials: int, seed: int) -> dict:
    """How often the first planned trajectory, followed open-loop, reaches the goal under noise."""
    plan = planner.plan(maze_problem(maze, config=config.planning), budget=config.plan_budget,
                        time_limit_s=config.plan_time_limit_s)
    if not plan.found:
        return {"found": False, "successes": 0, "trials": trials}
    plant = ModelPlant(maze, ModelPlantConfig(physics=MazePhysicsConfig(noise_scale=noise), seed=seed))
    ok = 0
    for k in range(trials):
        actions = iter(plan.actions)
        trace = run_episode(plant, lambda obs: next(actions, np.zeros(2)), max_time_s=plan.duration_s + 1.0,
                            seed=seed + 1 + k)
        ok += trace.outcome == "goal"
    return {"found": True, "successes": ok, "trials": trials, "duration_s": plan.duration_s}


def run_sequence(maze, *, runs: int, noise: float, seed: int, library_path: Path, snapshot_at: set[int],
                 progress=None):
    """``runs`` starts on the analytic plant from an empty library stored at ``library_path``.
    Returns (numbers, library snapshots at the starts in ``snapshot_at``, run records)."""
    if library_path.exists():
        library_path.unlink()
    store = open_maze_store(library_path, maze)
    sink = StoreSink(store)
    plant = ModelPlant(maze, ModelPlantConfig(physics=MazePhysicsConfig(noise_scale=noise), seed=seed))
    planner, config = learning_components(maze, seed=seed)
    learner = LibraryLearner(maze, plant, planner, TrajectoryLibrary(), config, sink=sink)
    records, snapshots = [], []
    t0 = time.perf_counter()
    for r in range(runs):
        records.append(learner.run())
        if progress is not None:
            progress.update(1)
        if r + 1 in snapshot_at:
            trajectories = [(t.states, t.actions) for t in learner.library.trajectories]
            snapshots.append((f"after {r + 1} starts: {len(trajectories)} trajectories", trajectories))
    store.close()
    return {
        "seed": seed,
        "successes": [int(r.success) for r in records],
        "outcomes": [r.outcome for r in records],
        "trajectories": learner.library.n_trajectories,
        "pairs": learner.library.n_pairs,
        "plans": learner.plans_attempted,
        "plan_time_s": learner.plan_time_s,
        "wall_s": time.perf_counter() - t0,
        "library": str(library_path),
    }, snapshots, records
