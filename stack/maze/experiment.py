"""Running learning experiments on the maze (thesis §3.3.2): one sequence of starts from an empty
library persisted in its own store, and the open-loop baseline of the first plan. Shared by
``scripts/exp_maze_learning.py`` and ``scripts/demo.py``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from planners.astar import AStarConfig
from stack.errors import InvalidInputError
from stack.library import TrajectoryLibrary
from stack.library.feedback import FeedbackConfig, trajectory_gains
from stack.library.policy import LibraryPolicy
from stack.maze.learning import LearningConfig, LibraryLearner
from stack.maze.library_store import StoreSink, open_maze_store
from stack.maze.model_plant import ModelPlant, ModelPlantConfig
from stack.maze.physics import MazeModel, MazePhysicsConfig
from stack.maze.defaults import DEFAULT_POLICY, POLICIES, learning_setup
from stack.maze.planning import MazeAStarConfig, MazePlanningConfig, maze_astar, maze_problem
from stack.maze.rollout import run_episode

__all__ = ["learning_components", "open_loop_success", "run_sequence"]


def learning_components(maze, *, seed: int = 0, policy: str = DEFAULT_POLICY, truncate_at_bounds: bool = True,
                        **overrides):
    """The A* planner and learning configuration of the experiments for ``maze``
    (:func:`stack.maze.defaults.learning_setup`) with the library ``policy`` (``"feedback"``:
    local TVLQR gains with every trajectory; ``"nearest"``: the thesis' plain lookup);
    ``truncate_at_bounds`` goes to the A* (:class:`planners.astar.AStarConfig`);
    ``overrides`` go to :class:`LearningConfig`."""
    if policy not in POLICIES:
        raise InvalidInputError("policy", f"must be one of {', '.join(POLICIES)}", policy)
    setup = learning_setup(maze.name)
    planner = maze_astar(maze, MazeAStarConfig(search=AStarConfig(truncate_at_bounds=truncate_at_bounds),
                                               hole_cost_weight_m2=setup["hole_cost_weight_m2"]))
    overrides.setdefault("feedback", FeedbackConfig() if policy == "feedback" else None)
    config = LearningConfig(seed=seed, planning=MazePlanningConfig(max_speed_m_s=setup["max_speed_m_s"]), **overrides)
    return planner, config


def open_loop_success(maze, planner, config: LearningConfig, noise: float, *, trials: int, seed: int) -> dict:
    """How often the first planned trajectory alone reaches the goal under noise: followed
    open-loop (``successes``), and as a one-trajectory library with its local feedback gains
    (``with_feedback``, the feedback policy without any library growth)."""
    plan = planner.plan(maze_problem(maze, config=config.planning), budget=config.plan_budget,
                        time_limit_s=config.plan_time_limit_s)
    if not plan.found:
        return {"found": False, "successes": 0, "with_feedback": 0, "trials": trials}
    plant = ModelPlant(maze, ModelPlantConfig(physics=MazePhysicsConfig(noise_scale=noise), seed=seed))
    ok = 0
    for k in range(trials):
        actions = iter(plan.actions)
        trace = run_episode(plant, lambda obs: next(actions, np.zeros(2)), max_time_s=plan.duration_s + 1.0,
                            seed=seed + 1 + k)
        ok += trace.outcome == "goal"
    feedback = config.feedback if config.feedback is not None else FeedbackConfig()
    library = TrajectoryLibrary()
    library.add_trajectory(plan.states, plan.actions, times=plan.times, gains=trajectory_gains(
        MazeModel(maze), plan.states, plan.actions, dt_s=plant.control_period_s, config=feedback))
    policy = LibraryPolicy(library, record=False, feedback=True, max_force_n=feedback.max_force_n)
    ok_fb = 0
    for k in range(trials):
        trace = run_episode(plant, policy, max_time_s=config.run_time_limit_s, seed=seed + 1 + k)
        ok_fb += trace.outcome == "goal"
    return {"found": True, "successes": ok, "with_feedback": ok_fb, "trials": trials, "duration_s": plan.duration_s}


def run_sequence(maze, *, runs: int, noise: float, seed: int, library_path: Path, snapshot_at: set[int],
                 progress=None, policy: str = DEFAULT_POLICY):
    """``runs`` starts on the analytic plant from an empty library stored at ``library_path``, with
    the library ``policy``. Returns (numbers, library snapshots at the starts in ``snapshot_at``,
    run records)."""
    library_path = Path(library_path)
    library_path.parent.mkdir(parents=True, exist_ok=True)
    if library_path.exists():
        library_path.unlink()
    store = open_maze_store(library_path, maze)
    sink = StoreSink(store)
    plant = ModelPlant(maze, ModelPlantConfig(physics=MazePhysicsConfig(noise_scale=noise), seed=seed))
    planner, config = learning_components(maze, seed=seed, policy=policy)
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
        "policy": policy,
        "successes": [int(r.success) for r in records],
        "outcomes": [r.outcome for r in records],
        "trajectories": learner.library.n_trajectories,
        "pairs": learner.library.n_pairs,
        "plans": learner.plans_attempted,
        "plan_time_s": learner.plan_time_s,
        "wall_s": time.perf_counter() - t0,
        "library": str(library_path),
    }, snapshots, records
