"""Learning a trajectory library on the (stand-in) physical maze, with and without the model
update (thesis §3.3.2, fig. 3.6).

The thesis ran the library learner of §3.3.1 on the real maze with the simulator as the planner's
model ("the performance of the policy steadily increased until it successfully navigated the
marble to the goal in half the runs"), then added a model update from observed
state-action-state change triplets. Here the real maze is :class:`~stack.maze.pybullet_plant.
PyBulletMazePlant` at its fixed defaults, and :class:`ModelUpdateLearner` is the
:class:`~stack.maze.learning.LibraryLearner` whose plans are made on a
:class:`~stack.maze.learned_model.LearnedMazeModel` that is refitted after every run from all the
triplets observed so far (kept in the store's ``triplets`` table when a store is given).

What the subclass changes, and nothing else:

* ``plan_from``: the start state is extended with the actuator state the controller knows from
  the commands it has sent in the current run (level and idle at a reset), the problem is built
  on the learned model (:func:`~stack.maze.learned_model.learned_problem`), and the plan's
  ``(x, y, dx, dy)`` columns go into the library;
* ``initialise``: the random starts near the first path perturb that path's *extended* states,
  so they keep the actuator state the plan had there;
* ``run``: after the run, its triplets are stored and the model is refitted.

Use :func:`make_model_update_learner` (the ``stack maze learn --model-update`` entry point) or
:func:`run_hardware_sequence` (the experiment of ``scripts/exp_maze_hardware.py``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from planners.astar import AStarPlanner
from planners.problem import Planner
from stack.errors import InvalidInputError
from stack.library import TrajectoryLibrary
from stack.maze.experiment import learning_components
from stack.maze.layout import Maze
from stack.maze.learned_model import (
    ExtendedStateAStar,
    LearnedMazeModel,
    LearnedModelConfig,
    TripletSet,
    learned_problem,
    triplets_from_run,
)
from stack.maze.learning import LearningConfig, LibraryLearner, LibrarySink, RunRecord
from stack.maze.library_store import StoreSink, load_library, open_maze_store
from stack.maze.plant import MazeObservation, MazePlant
from stack.maze.planning import maze_problem
from stack.maze.pybullet_plant import PyBulletMazePlant, PyBulletPlantConfig
from stack.store import BehaviorStore

__all__ = [
    "ModelUpdateConfig",
    "EpisodeRecorder",
    "ModelUpdateLearner",
    "make_model_update_learner",
    "HardwareSequenceConfig",
    "run_hardware_sequence",
]


@dataclass(frozen=True, kw_only=True)
class ModelUpdateConfig:
    """How the learner uses the model update (thesis §3.3.2; docs/model_update.md).

    Attributes:
        update_model: refit the model after every run from all triplets so far (``False``:
            collect triplets, keep the model as it is).
        replan_on_first_fit: when the model is fitted for the first time (the first runs are
            planned on the analytic model: there is no data yet), discount every trajectory
            planned before by ``superseded_discount`` and plan the initial trajectory and its
            random neighbours again on the fitted model (thesis §3.3.1: "the new trajectories
            use the updated model").
        superseded_discount: penalty [weighted-distance units: 1 = 1 cm or 0.1 m/s] added to
            every segment of the superseded trajectories; they remain as a fallback.
    """

    update_model: bool = True
    replan_on_first_fit: bool = True
    superseded_discount: float = 2.0

    def __post_init__(self) -> None:
        if not (self.superseded_discount >= 0 and np.isfinite(self.superseded_discount)):
            raise InvalidInputError("superseded_discount", "must be a non-negative number", self.superseded_discount)


class EpisodeRecorder(MazePlant):
    """A transparent plant wrapper that remembers the current episode's observations and
    commands, so that a plan started from an observed state knows what the actuator is doing."""

    def __init__(self, plant: MazePlant) -> None:
        self.inner = plant
        self.maze = plant.maze
        self.control_period_s = plant.control_period_s
        self.observations: list[MazeObservation] = []
        self.actions: list[np.ndarray] = []

    def reset(self, *, state: np.ndarray | None = None, seed: int | None = None) -> MazeObservation:
        obs = self.inner.reset(state=state, seed=seed)
        self.observations, self.actions = [obs], []
        return obs

    def observe(self) -> MazeObservation:
        return self.inner.observe()

    def apply(self, action_n: np.ndarray) -> MazeObservation:
        obs = self.inner.apply(action_n)
        self.actions.append(np.array(action_n, dtype=np.float64).reshape(2))
        self.observations.append(obs)
        return obs

    def close(self) -> None:
        self.inner.close()

    def commands_before(self, state: np.ndarray) -> np.ndarray | None:
        """The commands sent before the observation whose state is ``state`` (latest match;
        identity first, then equality), or ``None`` when it is not an observation of this episode."""
        for k in range(len(self.observations) - 1, -1, -1):
            if self.observations[k].state is state:
                return np.array(self.actions[:k]).reshape(-1, 2)
        s = np.asarray(state, dtype=np.float64).reshape(-1)
        for k in range(len(self.observations) - 1, -1, -1):
            if np.array_equal(self.observations[k].state, s[0:4]):
                return np.array(self.actions[:k]).reshape(-1, 2)
        return None


class ModelUpdateLearner(LibraryLearner):
    """:class:`LibraryLearner` planning on a learned model updated after every run (§3.3.2).

    Args:
        maze, plant, planner, library, config, sink: as for :class:`LibraryLearner`. An A* planner
            is wrapped in :class:`ExtendedStateAStar` and plans with the actuator state; any other
            planner (OMPL) plans in ``(x, y, dx, dy)`` on the model's settled-actuator response.
        model: the learned model (its triplets are the starting data).
        store: where each run's triplets are appended (``store.add_triplets``, one transaction per
            run); ``None`` keeps them in memory only.
        update: how the update is used (:class:`ModelUpdateConfig`).
        run_label: prefix of the ``run`` label of stored triplets (``"<label>/<run>"``).
    """

    def __init__(
        self,
        maze: Maze,
        plant: MazePlant,
        planner: Planner,
        library: TrajectoryLibrary,
        config: LearningConfig | None = None,
        *,
        model: LearnedMazeModel,
        store: BehaviorStore | None = None,
        sink: LibrarySink | None = None,
        update: ModelUpdateConfig | None = None,
        run_label: str = "run",
    ) -> None:
        if isinstance(planner, AStarPlanner) and not isinstance(planner, ExtendedStateAStar):
            planner = ExtendedStateAStar.from_planner(planner)
        self.recorder = plant if isinstance(plant, EpisodeRecorder) else EpisodeRecorder(plant)
        super().__init__(maze, self.recorder, planner, library, config, sink=sink)
        self.model = model
        self.store = store
        self.update = update if update is not None else ModelUpdateConfig()
        self.replans = 0
        self.run_label = str(run_label)
        self.extended_plans: dict[int, np.ndarray] = {}  # trajectory id -> the plan's extended states
        self.fit_time_s = 0.0
        self.model_history: list[dict] = []

    # ---------------------------------------------------------------- planning
    def planning_problem(self, state: np.ndarray):
        """The problem on the learned model from ``state`` (4-d observation or extended)."""
        s = np.asarray(state, dtype=np.float64).reshape(-1)
        if s.shape[0] == self.model.state_dim and s.shape[0] > 4:
            start = s
        else:
            start = self.model.augment(s, self.recorder.commands_before(state))
        if isinstance(self.planner, ExtendedStateAStar):
            return learned_problem(self.maze, self.model, start=start, config=self.config.planning)
        # other planners (OMPL) plan in (x, y, dx, dy): the settled-actuator response
        return maze_problem(self.maze, start=start[0:4], config=self.config.planning, model=self.model)

    def store_plan(self, result, *, origin: str) -> int:
        """As :meth:`LibraryLearner.store_plan`, keeping the plan's extended states too."""
        tid = super().store_plan(result, origin=origin)
        self.extended_plans[tid] = np.array(result.states)
        return tid

    def initialise(self) -> int:
        """As :meth:`LibraryLearner.initialise`, perturbing the first plan's extended states."""
        before = self.library.n_trajectories
        if not self.plan_from(self.maze.start_state, origin="initial"):
            return 0
        tid = self.library.n_trajectories - 1
        first = self.extended_plans.get(tid, np.asarray(self.library.trajectory(tid).states))
        cfg = self.config
        attempts = added = 0
        while added < cfg.initial_random_trajectories and attempts < 4 * max(cfg.initial_random_trajectories, 1):
            attempts += 1
            k = int(self._rng.integers(first.shape[0] - 1))
            s = first[k].copy()
            s[0:2] += self._rng.normal(0.0, cfg.near_path_position_std_m, 2)
            s[2:4] += self._rng.normal(0.0, cfg.near_path_velocity_std_m_s, 2)
            if s.shape[0] != self.model.state_dim:
                s = self.model.augment(s)
            if self.plan_from(s, origin="random_near_path"):
                added += 1
        return self.library.n_trajectories - before

    # --------------------------------------------------------------------- runs
    def run(self) -> RunRecord:
        """One start (as :meth:`LibraryLearner.run`), then store its triplets and refit."""
        record = super().run()
        trace = record.trace
        obs = trace.observations if trace.observations is not None else trace.states
        triplets = triplets_from_run(obs, trace.actions, trace.t, control_period_s=self.plant.control_period_s,
                                     run=f"{self.run_label}/{record.run}", terminal=record.outcome in ("goal", "hole"))
        if len(triplets) and self.store is not None:
            self.store.add_triplets(triplets.states, triplets.actions, triplets.deltas, triplets.prev_actions,
                                    run=f"{self.run_label}/{record.run}")
        t0 = time.perf_counter()
        had_fit = self.model_ready
        if self.update.update_model:
            self.model.add(triplets)
        else:
            self.model.triplets = self.model.triplets.concat(triplets)
        self.fit_time_s += time.perf_counter() - t0
        self.model_history.append(self.model.describe())
        if self.update.replan_on_first_fit and self.model_ready and not had_fit and self.library.n_pairs:
            self.replan_library()
        return record

    @property
    def model_ready(self) -> bool:
        """Whether the model differs from the analytic one (fitted; or, for the thesis' look-up,
        holding triplets)."""
        if self.model.config.mode == "nearest":
            return self.model.n_triplets > 0
        return self.model.fit is not None

    def replan_library(self) -> int:
        """Discount every trajectory so far by ``superseded_discount`` and plan the initial set
        again on the current model; returns the trajectories added."""
        if self.update.superseded_discount > 0 and self.library.n_pairs:
            pairs = np.arange(self.library.n_pairs, dtype=np.int64)
            self.library.discount_segments(pairs, self.update.superseded_discount)
            if self.sink is not None:
                info = np.array([self.library.pair_info(int(p)) for p in pairs], dtype=np.int64).reshape(-1, 2)
                self.sink.segments_discounted(trajectory_ids=info[:, 0], segments=info[:, 1],
                                              amount=self.update.superseded_discount)
        self.replans += 1
        return self.initialise()


def make_model_update_learner(
    maze: Maze,
    plant: MazePlant,
    *,
    seed: int = 0,
    store: BehaviorStore | None = None,
    model_config: LearnedModelConfig | None = None,
    library: TrajectoryLibrary | None = None,
    sink: LibrarySink | None = None,
    planner: Planner | None = None,
    learning_config: LearningConfig | None = None,
    update: ModelUpdateConfig | None = None,
    run_label: str = "run",
    policy: str = "nearest",
) -> ModelUpdateLearner:
    """A :class:`ModelUpdateLearner` with the experiments' planner and settings for ``maze``
    (:func:`stack.maze.experiment.learning_components`).

    With a ``store``: the library (and its discounts) and the model's triplets are loaded from it
    unless ``library`` is given, every new trajectory and discount is written through (a
    :class:`StoreSink`, unless ``sink`` is given) and every run's triplets are appended, so a
    learner made again on the same file continues where the last one stopped. ``policy`` (used
    without ``learning_config``): ``"nearest"`` (fig. 3.6's thesis policy) or ``"feedback"``.
    """
    default_planner, default_config = learning_components(maze, seed=seed, policy=policy)
    planner = planner if planner is not None else default_planner
    config = learning_config if learning_config is not None else default_config
    triplets = None
    if store is not None:
        if library is None:
            library, ids = load_library(store)
            if sink is None:
                sink = StoreSink(store, ids)
        elif sink is None:
            sink = StoreSink(store)
        stored = store.triplets()
        if len(stored):
            triplets = TripletSet.from_store(stored)
    model = LearnedMazeModel(maze, config.planning.physics, model_config, triplets=triplets)
    return ModelUpdateLearner(maze, plant, planner, library if library is not None else TrajectoryLibrary(), config,
                              model=model, store=store, sink=sink, update=update, run_label=run_label)


# ============================================================================ experiment


@dataclass(frozen=True, kw_only=True)
class HardwareSequenceConfig:
    """One sequence of fig. 3.6 (thesis §3.3.2).

    Attributes:
        runs: starts from an empty library.
        seed: seeds the learner (plans, perturbations, per-run plant seeds) and the plant.
        model_update: plan on the learned model (``False``: the analytic model, the thesis' first
            hardware experiment).
        model_config: the update's settings (mode etc.).
        update: how the learner uses it (re-plan at the first fit, ...).
        policy: the library policy (``"nearest"``: the thesis' plain lookup, what fig. 3.6 was
            measured with; ``"feedback"``: with local TVLQR gains, docs/library_policy.md).
        truncate_at_bounds: the A*'s cut of multiplied actions at the speed bound (fig. 3.6 was
            measured without it, before it became the planner's default).
    """

    runs: int = 100
    seed: int = 0
    model_update: bool = True
    model_config: LearnedModelConfig = LearnedModelConfig()
    update: ModelUpdateConfig = ModelUpdateConfig()
    policy: str = "nearest"
    truncate_at_bounds: bool = False


def run_hardware_sequence(maze: Maze, config: HardwareSequenceConfig, *, library_path: Path | None = None,
                          progress: Callable[[], Any] | None = None) -> dict:
    """``config.runs`` starts on :class:`PyBulletMazePlant` (fixed defaults, ``seed``) from an
    empty library (stored at ``library_path`` when given, triplets included). Returns the numbers
    of the sequence (JSON-friendly)."""
    store = None
    if library_path is not None:
        library_path = Path(library_path)
        if library_path.exists():
            library_path.unlink()
        store = open_maze_store(library_path, maze)
    t0 = time.perf_counter()
    plant = PyBulletMazePlant(maze, PyBulletPlantConfig(seed=config.seed))
    try:
        if config.model_update:
            learner: LibraryLearner = make_model_update_learner(
                maze, plant, seed=config.seed, store=store, model_config=config.model_config,
                library=TrajectoryLibrary(), sink=StoreSink(store) if store is not None else None,
                update=config.update, run_label=f"seed{config.seed}",
                planner=learning_components(maze, seed=config.seed, truncate_at_bounds=config.truncate_at_bounds)[0],
                learning_config=learning_components(maze, seed=config.seed, policy=config.policy)[1])
        else:
            planner, lcfg = learning_components(maze, seed=config.seed, policy=config.policy,
                                                truncate_at_bounds=config.truncate_at_bounds)
            learner = LibraryLearner(maze, plant, planner, TrajectoryLibrary(), lcfg,
                                     sink=StoreSink(store) if store is not None else None)
        records: list[RunRecord] = []
        for _ in range(config.runs):
            rec = learner.run()
            records.append(rec)
            if store is not None and not config.model_update:  # the baseline stores what it observed too
                trace = rec.trace
                tri = triplets_from_run(trace.observations, trace.actions, trace.t, run=f"seed{config.seed}/{rec.run}",
                                        terminal=rec.outcome in ("goal", "hole"))
                if len(tri):
                    store.add_triplets(tri.states, tri.actions, tri.deltas, tri.prev_actions, run=f"seed{config.seed}/{rec.run}")
            if progress is not None:
                progress()
    finally:
        plant.close()
    out: dict[str, Any] = {
        "seed": config.seed,
        "model_update": config.model_update,
        "policy": config.policy,
        "mode": config.model_config.mode if config.model_update else None,
        "successes": [int(r.success) for r in records],
        "outcomes": [r.outcome for r in records],
        "library_trajectories": [r.library_trajectories for r in records],
        "library_pairs": [r.library_pairs for r in records],
        "trajectories": learner.library.n_trajectories,
        "pairs": learner.library.n_pairs,
        "plans": learner.plans_attempted,
        "plan_time_s": round(learner.plan_time_s, 3),
        "wall_s": round(time.perf_counter() - t0, 3),
    }
    if isinstance(learner, ModelUpdateLearner):
        out["triplets"] = [h["triplets"] for h in learner.model_history]
        out["fit_time_s"] = round(learner.fit_time_s, 3)
        out["model"] = learner.model.describe()
        out["model"].pop("candidates", None)
        if "actuator" in out["model"]:
            out["model"]["actuator"].pop("candidates", None)
        out["fit_history"] = [_short_fit(h) for h in learner.model_history]
    if store is not None:
        out["stored_triplets"] = len(store.triplets())
        out["library"] = str(library_path)
        store.close()
    return out


def _short_fit(h: dict) -> dict | None:
    a = h.get("actuator")
    if a is None:
        return None
    return {"latency": a["latency_periods"], "rate_n_per_s": a["rate_n_per_s"],
            "gain": [round(g, 4) for g in a["gain"]], "friction_decel": round(a["friction_decel_m_s2"], 4),
            "restitution": a["restitution"], "wall_tangential": a["wall_tangential"]}
