"""Growing a trajectory library with experience (thesis §3.3.1–3.3.2).

One *run* starts the marble at the maze start and drives it with the library policy (the action of
the nearest stored state) on any :class:`~stack.maze.plant.MazePlant`. The library grows in the
three ways of §3.3.1:

1. **initial**: the first trajectory from the start, then ``initial_random_trajectories`` more from
   random states in the vicinity of that first path;
2. **no progress**: when the marble stops making progress through the maze (its grid distance to
   the goal has not improved by ``no_progress_min_m`` for ``no_progress_window_s``), a trajectory is
   planned from where it is, and the segments that led there are discounted;
3. **after failure**: at the end of a failed run (hole, or the run's time limit), the segments used
   in the last ``failure_discount_periods`` are discounted and a trajectory is planned from the last
   state before failure, backtracking to earlier states until a plan is found.

Additions and discounts can be mirrored into a persistent store through :class:`LibrarySink`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from planners.model import BatchModel
from planners.problem import PlanResult, Planner, PlanningProblem
from stack.errors import InvalidInputError
from stack.library.feedback import FeedbackConfig, trajectory_gains
from stack.library.policy import LibraryPolicy, TrajectoryLibrary
from stack.maze.defaults import DEFAULT_NOISE_SCALE
from stack.maze.layout import Maze
from stack.maze.plant import MazePlant, Outcome
from stack.maze.planning import MazePlanningConfig, goal_distance_field, maze_problem
from stack.maze.trace import Trace

__all__ = ["DEFAULT_NOISE_SCALE", "LearningConfig", "RunRecord", "LibrarySink", "LibraryLearner", "ORIGINS"]

ORIGINS = ("initial", "random_near_path", "no_progress", "after_failure")


@dataclass(frozen=True, kw_only=True)
class LearningConfig:
    """Parameters of library growth (thesis §3.3.1; defaults documented in docs/maze_learning.md).

    Attributes:
        seed: seed of every random choice (perturbed start states, per-run plant seeds).
        run_time_limit_s: a run that neither reaches the goal nor falls in this simulated time fails.
        initial_random_trajectories: trajectories added from random states near the first path.
        near_path_position_std_m: position perturbation of those states [m].
        near_path_velocity_std_m_s: velocity perturbation of those states [m/s].
        no_progress_window_s: time without progress that triggers a new trajectory [s].
        no_progress_min_m: goal-distance improvement that counts as progress [m].
        max_no_progress_additions: cap on no-progress trajectories per run.
        failure_discount_periods: control periods before a failure whose segments are discounted.
        discount: penalty added per discount (weighted-distance units; 0.5 = 5 mm or 0.05 m/s).
        backtrack_periods: how many control periods to step back per failed planning attempt.
        max_backtracks: planning attempts after a failure.
        plan_budget: planner work budget per trajectory (A* expansions).
        plan_time_limit_s: wall-clock safety limit per plan [s].
        feedback: local feedback gains stored with every new trajectory and used by the policy
            (:mod:`stack.library.feedback`; ``None`` = the thesis' plain nearest-neighbour policy).
            The experiments of fig. 3.4 use :class:`~stack.library.feedback.FeedbackConfig`'s
            defaults (docs/maze_learning.md).
        planning: the planning problem's settings (control period, force bounds, and the speed
            bound 0.3 m/s of planned trajectories: thesis §3.3.1 "typical velocities are around
            0.1 m/s"; faster plans are not robust to the speed-scaled noise). Per-maze
            settings of the experiments: :func:`stack.maze.defaults.learning_setup`.
    """

    seed: int = 0
    run_time_limit_s: float = 40.0
    initial_random_trajectories: int = 10
    near_path_position_std_m: float = 0.004
    near_path_velocity_std_m_s: float = 0.02
    no_progress_window_s: float = 3.0
    no_progress_min_m: float = 0.01
    max_no_progress_additions: int = 3
    failure_discount_periods: int = 15
    discount: float = 0.5
    backtrack_periods: int = 10
    max_backtracks: int = 8
    plan_budget: int = 20_000
    plan_time_limit_s: float = 20.0
    planning: MazePlanningConfig = MazePlanningConfig(max_speed_m_s=0.3)
    feedback: FeedbackConfig | None = None

    def __post_init__(self) -> None:
        if self.feedback is not None and not isinstance(self.feedback, FeedbackConfig):
            raise InvalidInputError("feedback", "must be a FeedbackConfig or None", type(self.feedback).__name__)
        for name in ("run_time_limit_s", "no_progress_window_s", "plan_time_limit_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InvalidInputError(name, "must be a positive number", value)
        for name in ("initial_random_trajectories", "max_no_progress_additions", "failure_discount_periods",
                     "backtrack_periods", "max_backtracks", "plan_budget"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 0):
                raise InvalidInputError(name, "must be a non-negative integer", value)


class LibrarySink(Protocol):
    """Receives every change to the library (e.g. the SQLite store of stored behaviours)."""

    def trajectory_added(self, *, trajectory_id: int, states: np.ndarray, actions: np.ndarray,
                         times: np.ndarray, origin: str, planner: str, gains: np.ndarray | None = None) -> None: ...

    def segments_discounted(self, *, trajectory_ids: np.ndarray, segments: np.ndarray, amount: float) -> None: ...


@dataclass(frozen=True)
class RunRecord:
    """One run: outcome, time, what was added, planning effort, and its trace."""

    run: int
    success: bool
    outcome: str
    t_s: float
    trajectories_added: int
    plans_attempted: int
    plan_time_s: float
    library_pairs: int
    library_trajectories: int
    trace: Trace = field(repr=False)


class LibraryLearner:
    """Runs starts in sequence on a plant, growing ``library`` (thesis §3.3.1).

    ``feedback_model`` is the deterministic model the local feedback gains are linearised on
    (with ``config.feedback``); default: the noise-free analytic simulator of ``maze``.
    """

    def __init__(
        self,
        maze: Maze,
        plant: MazePlant,
        planner: Planner,
        library: TrajectoryLibrary,
        config: LearningConfig | None = None,
        *,
        sink: LibrarySink | None = None,
        feedback_model: BatchModel | None = None,
    ) -> None:
        self.maze = maze
        self.plant = plant
        self.planner = planner
        self.library = library
        self.config = config if config is not None else LearningConfig()
        self.sink = sink
        fb = self.config.feedback
        if fb is not None and feedback_model is None:
            from stack.maze.physics import MazeModel  # noise-free analytic model

            feedback_model = MazeModel(maze)
        self.feedback_model = feedback_model
        self.policy = LibraryPolicy(library, feedback=fb is not None,
                                    max_force_n=fb.max_force_n if fb is not None else 0.007)
        if fb is not None:
            self.ensure_gains()
        self._rng = np.random.default_rng(self.config.seed)
        self._progress = goal_distance_field(maze)
        self.plan_time_s = 0.0
        self.plans_attempted = 0
        self.plans_found = 0
        self.runs_done = 0

    # ---------------------------------------------------------------- planning
    def planning_problem(self, state: np.ndarray) -> PlanningProblem:
        """The planning problem from ``state`` (raises :class:`InvalidInputError` for an illegal
        start, e.g. a noisy observation overlapping a wall). Subclasses plan on other models."""
        return maze_problem(self.maze, start=np.asarray(state, dtype=np.float64), config=self.config.planning)

    def plan_from(self, state: np.ndarray, *, origin: str) -> bool:
        """Plan from ``state`` and add the trajectory; False when no plan was found."""
        try:
            problem = self.planning_problem(state)
        except InvalidInputError:
            return False
        self.plans_attempted += 1
        result = self.planner.plan(problem, budget=self.config.plan_budget,
                                   time_limit_s=self.config.plan_time_limit_s, seed=int(self._rng.integers(2**31)))
        self.plan_time_s += result.plan_time_s
        if not result.found or result.actions.shape[0] == 0:
            return False
        self.plans_found += 1
        self.store_plan(result, origin=origin)
        return True

    def ensure_gains(self) -> int:
        """Compute the feedback gains of library trajectories that have none (e.g. loaded from a
        file written by the plain policy; in memory only). Returns how many were computed."""
        if self.config.feedback is None:
            return 0
        done = 0
        for traj in self.library.trajectories:
            if traj.gains is None:
                self.library.set_gains(traj.trajectory_id, trajectory_gains(
                    self.feedback_model, traj.states, traj.actions, dt_s=self.plant.control_period_s,
                    config=self.config.feedback))
                done += 1
        return done

    def store_plan(self, result: PlanResult, *, origin: str) -> int:
        """Add a found plan to the library (its ``(x, y, dx, dy)`` part, with feedback gains when
        configured) and to the sink; returns the trajectory id."""
        states = np.ascontiguousarray(np.asarray(result.states, dtype=np.float64)[:, 0:4])
        actions = np.asarray(result.actions, dtype=np.float64)
        gains = None
        if self.config.feedback is not None:
            gains = trajectory_gains(self.feedback_model, states, actions, dt_s=self.plant.control_period_s,
                                     config=self.config.feedback)
        tid = self.library.add_trajectory(states, actions, times=result.times, label=origin, gains=gains)
        if self.sink is not None:
            self.sink.trajectory_added(trajectory_id=tid, states=states, actions=actions, times=result.times,
                                       origin=origin, planner=self.planner.name, gains=gains)
        return tid

    def _discount(self, pairs: np.ndarray) -> None:
        pairs = np.unique(np.asarray(pairs, dtype=np.int64))
        if pairs.size == 0:
            return
        self.library.discount_segments(pairs, self.config.discount)
        if self.sink is not None:
            info = np.array([self.library.pair_info(int(p)) for p in pairs], dtype=np.int64).reshape(-1, 2)
            self.sink.segments_discounted(trajectory_ids=info[:, 0], segments=info[:, 1], amount=self.config.discount)

    def initialise(self) -> int:
        """The first trajectory from the start and the random ones near it; returns how many were added."""
        before = self.library.n_trajectories
        if not self.plan_from(self.maze.start_state, origin="initial"):
            return 0
        first = self.library.trajectory(self.library.n_trajectories - 1)
        cfg = self.config
        attempts = 0
        added = 0
        while added < cfg.initial_random_trajectories and attempts < 4 * max(cfg.initial_random_trajectories, 1):
            attempts += 1
            k = int(self._rng.integers(first.states.shape[0] - 1))
            s = first.states[k].copy()
            s[0:2] += self._rng.normal(0.0, cfg.near_path_position_std_m, 2)
            s[2:4] += self._rng.normal(0.0, cfg.near_path_velocity_std_m_s, 2)
            if self.plan_from(s, origin="random_near_path"):
                added += 1
        return self.library.n_trajectories - before

    # --------------------------------------------------------------------- runs
    def run(self) -> RunRecord:
        """One start from the maze start; grows the library as it goes."""
        cfg = self.config
        t_plan0, n_plan0, n_traj0 = self.plan_time_s, self.plans_attempted, self.library.n_trajectories
        if self.library.n_trajectories == 0:
            self.initialise()
        run_seed = int(self._rng.integers(2**31))
        observation = self.plant.reset(seed=run_seed)
        self.policy.reset()
        times, states, observed, actions, origins = [observation.t_s], [_truth(observation)], [observation.state], [], []
        best = float(self._progress(observation.state[None, :])[0])
        t_best = observation.t_s
        additions = 0
        period = self.plant.control_period_s
        outcome = Outcome.RUNNING
        if self.library.n_pairs == 0:
            outcome = Outcome.TIMEOUT  # nothing to act with: no plan from the start
        while outcome is Outcome.RUNNING:
            if observation.t_s + period > cfg.run_time_limit_s + 1e-9:
                outcome = Outcome.TIMEOUT
                break
            action = self.policy(observation)
            origins.append(self.policy.last_lookup.position.copy())
            observation = self.plant.apply(action)
            actions.append(np.asarray(action, dtype=np.float64).copy())
            times.append(observation.t_s)
            states.append(_truth(observation))
            observed.append(observation.state)
            if observation.status.terminal:
                outcome = observation.status
                break
            progress = float(self._progress(observation.state[None, :])[0])
            if progress < best - cfg.no_progress_min_m:
                best, t_best = progress, observation.t_s
            elif observation.t_s - t_best >= cfg.no_progress_window_s and additions < cfg.max_no_progress_additions:
                self._discount(self.policy.used_pairs(since_t_s=t_best))
                if self.plan_from(observation.state, origin="no_progress"):
                    additions += 1
                best, t_best = progress, observation.t_s
        success = outcome is Outcome.GOAL
        if not success and self.library.n_pairs > 0:
            self._discount(self.policy.used_pairs(last=cfg.failure_discount_periods))
            # The last state before failure, then earlier ones (observations: what the robot knew).
            last = len(observed) - (2 if outcome is Outcome.HOLE else 1)
            for attempt in range(cfg.max_backtracks):
                k = last - attempt * cfg.backtrack_periods
                if k < 0:
                    break
                if self.plan_from(observed[k], origin="after_failure"):
                    break
        trace = Trace(
            t=np.array(times), states=np.array(states), actions=np.array(actions).reshape(-1, 2),
            outcome=outcome.value, maze_name=self.maze.name, maze_hash=self.maze.content_hash(),
            observations=np.array(observed), action_origins=np.array(origins).reshape(-1, 2),
        )
        record = RunRecord(
            run=self.runs_done, success=success, outcome=outcome.value, t_s=float(times[-1]),
            trajectories_added=self.library.n_trajectories - n_traj0, plans_attempted=self.plans_attempted - n_plan0,
            plan_time_s=self.plan_time_s - t_plan0, library_pairs=self.library.n_pairs,
            library_trajectories=self.library.n_trajectories, trace=trace,
        )
        self.runs_done += 1
        return record


def _truth(observation) -> np.ndarray:
    return observation.true_state if observation.true_state is not None else observation.state
