"""OMPL kinodynamic planners (RRT, EST, KPIECE1) over the planners' model interface (thesis §3.3.1).

Thesis §3.3.1 builds trajectory libraries with "established planners such as A* or RRT"; this module
wraps the control-based planners of OMPL 2.0 (new nanobind Python bindings) so that they plan on
exactly the same :class:`~planners.model.BatchModel` as :class:`~planners.astar.AStarPlanner`
and return the same :class:`~planners.problem.PlanResult`:

* State space: ``RealVectorStateSpace(d)`` with the problem's state box (optionally scaled per
  dimension by a power of two, :attr:`OmplConfig.state_weights`, to weight OMPL's Euclidean metric).
* Control space: ``RealVectorControlSpace(k)`` with the problem's action box [N].
* Propagation: the Python state propagator calls ``problem.model.step_batch(state[None],
  control[None], dt_s=problem.control_period_s)``; one OMPL propagation step is
  :attr:`OmplConfig.propagation_step_periods` control periods, and each control is held for
  ``min_control_steps .. max_control_steps`` propagation steps. By default each control is held
  for exactly one control period (1/30 s), so plans lie on the A* planner's and the plant's grid.
* A step that falls into a hole (``STATUS_FAILED``) or leaves the state box propagates into an
  out-of-box sentinel state that the state validity checker rejects (OMPL's
  ``propagateWhileValid`` then keeps only the valid prefix). A step that ends at the goal event
  (``STATUS_GOAL``) is recorded, and only such recorded states satisfy the goal: the goal is the
  goal disc in the position dimensions, decided by the model's own goal event.
* Only exact solutions count (``haveExactSolutionPath()``); approximate ones are "not found".
* Budget: a number of planner iterations, enforced by a counting
  ``PlannerTerminationCondition``; the wall-clock limit is only a safety net.
* Determinism: ``ompl.util.RNG.setSeed`` is called before every plan (see :func:`seed_ompl`).
* The returned controls are re-simulated through the model on the control-period grid; the states
  of the :class:`PlanResult` are the re-simulated ones and must end at the goal event.

Only this module of ``planners/`` imports OMPL (tests/test_layering.py).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import ompl.base as ob
import ompl.control as oc
import ompl.util as ou

from planners.model import STATUS_FAILED, STATUS_GOAL
from planners.problem import Planner, PlanningProblem, PlanResult

__all__ = [
    "PLANNER_KINDS",
    "OMPL_DEFAULT_GOAL_BIAS",
    "OmplConfig",
    "OmplPlanner",
    "TUNED_CONFIGS",
    "seed_ompl",
    "quiet_ompl",
]

#: Planner kinds and their OMPL control-planner classes.
PLANNER_KINDS: dict[str, Any] = {"rrt": oc.RRT, "est": oc.EST, "kpiece": oc.KPIECE1}

#: OMPL's default goal bias of RRT, EST and KPIECE1 (``goal_bias = 0.05``).
OMPL_DEFAULT_GOAL_BIAS = 0.05

_PROJECTIONS = ("default", "position")

#: Goal threshold [m]: recorded goal-event states have distance 0, all others >= 1e-9 m.
_GOAL_THRESHOLD = 1e-12


def quiet_ompl(level: Any = ou.LogLevel.LOG_WARN) -> None:
    """Silence OMPL's console output below ``level`` (default: drop the Info lines); a stricter
    level already set (e.g. ``LOG_NONE``) is kept."""
    if ou.getLogLevel().value < level.value:
        ou.setLogLevel(level)


def seed_ompl(seed: int) -> int:
    """Seed OMPL's global seed generator for one plan; returns the OMPL seed used (>= 1).

    OMPL draws one local seed per ``ompl::RNG`` object (planner, state sampler, control sampler,
    projection, nearest-neighbour structure) from a global generator. ``RNG.setSeed`` re-seeds
    that generator every time it is called, but after the first RNG exists it also logs the error
    "Random number generation already started. Changing seed now will not lead to deterministic
    sampling." The warning is about RNG objects that already exist; every plan here builds all its
    OMPL objects *after* this call, in the same order, so they draw the same seeds. The error line
    is suppressed (log level NONE around the call). OMPL ignores seed 0, so ``seed`` (>= 0) is
    mapped to ``seed % (2**32 - 1) + 1``.
    """
    if not (isinstance(seed, (int, np.integer)) and seed >= 0):
        raise ValueError("seed must be a non-negative integer")
    ompl_seed = int(seed) % (2**32 - 1) + 1
    previous = ou.getLogLevel()
    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    try:
        ou.RNG.setSeed(ompl_seed)
    finally:
        ou.setLogLevel(previous)
    return ompl_seed


def _is_power_of_two(x: float) -> bool:
    if not (math.isfinite(x) and x > 0):
        return False
    mantissa, _ = math.frexp(x)
    return mantissa == 0.5


@dataclass(frozen=True, kw_only=True)
class OmplConfig:
    """Settings of :class:`OmplPlanner` (thesis §3.3.1 compares A* with RRT).

    Defaults are OMPL's unless stated. OMPL 2.0.1's bindings do not bind ``ParamSet``
    (``Planner.params()`` raises ``TypeError``), so EST's and KPIECE1's own parameters (goal bias
    0.05, range, KPIECE1's score factors) stay at OMPL's defaults; only RRT has a bound
    ``setGoalBias``. Everything else acts through the space information, which all three share.

    Attributes:
        planner: ``"rrt"`` (``oc.RRT``), ``"est"`` (``oc.EST``) or ``"kpiece"`` (``oc.KPIECE1``).
        goal_bias: probability of steering towards a sampled goal state (RRT only; ``None`` =
            OMPL's 0.05). Setting it for EST/KPIECE1 raises ``ValueError`` (not bound).
        rrt_intermediate_states: RRT keeps every propagation step as a tree vertex (OMPL default
            ``False``). With one step per control (the default) it changes nothing.
        propagation_step_periods: OMPL's propagation step size in control periods (1: step =
            ``problem.control_period_s`` = 1/30 s). A step of n periods is simulated as n model
            steps of one period each, so plans stay on the control-period grid.
        min_control_steps, max_control_steps: how many propagation steps each sampled control is
            held (OMPL's ``setMinMaxControlDuration``; OMPL would assume 1..10 when unset). Default
            1..1: every control is held for exactly one control period, like the A* planner's
            actions without the multiplier and like the plant.
        state_weights: per-dimension scale of the coordinates OMPL plans in (its metric is plain
            Euclidean over them), ``None`` = all 1 (OMPL's metric on SI units, dominated by the
            ±1 m/s velocity box). Must be powers of two so that scaling and unscaling states is
            exact (re-simulation reproduces the tree's states bit for bit). Thesis §3.3.1 weighs
            position x100 and velocity x10 for nearest neighbours: ``(128, 128, 16, 16)``.
        projection: the projection KPIECE1 and EST grid their tree on. ``"default"``: OMPL's
            default for a 4-D real vector space (a random linear projection to 2-D, drawn from the
            seeded RNG). ``"position"``: the position dimensions (0, 1).
        projection_cell_m: cell size [m] of the ``"position"`` projection; ``None`` = 1/20 of the
            board extent per axis (what OMPL would infer). Tuned: 0.01 m, thesis §3.3.1's
            "reasonable neighborhood for positions".
    """

    planner: str = "rrt"
    goal_bias: float | None = None
    rrt_intermediate_states: bool = False
    propagation_step_periods: int = 1
    min_control_steps: int = 1
    max_control_steps: int = 1
    state_weights: tuple[float, ...] | None = None
    projection: str = "default"
    projection_cell_m: float | None = None

    def __post_init__(self) -> None:
        if self.planner not in PLANNER_KINDS:
            raise ValueError(f"planner must be one of {sorted(PLANNER_KINDS)}")
        if self.goal_bias is not None:
            if not (math.isfinite(self.goal_bias) and 0.0 <= self.goal_bias <= 1.0):
                raise ValueError("goal_bias must be in [0, 1]")
            if self.planner != "rrt":
                raise ValueError("goal_bias can only be set for RRT (OMPL 2.0.1 binds no ParamSet)")
        for name in ("propagation_step_periods", "min_control_steps", "max_control_steps"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise ValueError(f"{name} must be an integer >= 1")
        if self.min_control_steps > self.max_control_steps:
            raise ValueError("min_control_steps must not exceed max_control_steps")
        if self.state_weights is not None:
            object.__setattr__(self, "state_weights", tuple(float(w) for w in self.state_weights))
            if not all(_is_power_of_two(w) for w in self.state_weights):
                raise ValueError("state_weights must be positive powers of two (exact scaling)")
        if self.projection not in _PROJECTIONS:
            raise ValueError(f"projection must be one of {_PROJECTIONS}")
        if self.projection_cell_m is not None:
            if not (math.isfinite(self.projection_cell_m) and self.projection_cell_m > 0):
                raise ValueError("projection_cell_m must be positive")
            if self.projection != "position":
                raise ValueError("projection_cell_m needs projection='position'")

    @property
    def name(self) -> str:
        """Planner name used in :attr:`PlanResult.planner` (``ompl-rrt`` ...)."""
        return f"ompl-{self.planner}"


#: Settings tuned on maze_a and checked on maze_b (scripts/bench_ompl.py --ablation; the reasons are
#: in docs/ompl_planners.md): thesis-like metric weights, controls held 1..10 periods, and for
#: EST/KPIECE1 a position projection with 1 cm cells. Goal bias stays at OMPL's 0.05.
TUNED_CONFIGS: dict[str, OmplConfig] = {
    "rrt": OmplConfig(planner="rrt", state_weights=(128.0, 128.0, 16.0, 16.0), max_control_steps=10),
    "est": OmplConfig(planner="est", state_weights=(128.0, 128.0, 16.0, 16.0), max_control_steps=10,
                      projection="position", projection_cell_m=0.01),
    "kpiece": OmplConfig(planner="kpiece", state_weights=(128.0, 128.0, 16.0, 16.0), max_control_steps=10,
                         projection="position", projection_cell_m=0.01),
}


class _Budget:
    """The termination condition's callable: allows ``budget`` planner iterations.

    OMPL's RRT, EST and KPIECE1 evaluate the condition once at the top of every iteration
    (``while (!ptc)``), so the number of ``False`` answers is the number of iterations started.
    """

    def __init__(self, budget: int, time_limit_s: float, t0: float) -> None:
        self.budget = budget
        self.deadline = t0 + time_limit_s
        self.iterations = 0
        self.reason: str | None = None

    def __call__(self) -> bool:
        if self.reason is not None:
            return True
        if self.iterations >= self.budget:
            self.reason = "budget"
            return True
        if time.perf_counter() > self.deadline:
            self.reason = "time_limit"
            return True
        self.iterations += 1
        return False


class _Dynamics:
    """The model seen through OMPL's scaled coordinates (holds no OMPL object: no ref cycles)."""

    def __init__(self, problem: PlanningProblem, weights: np.ndarray, periods: int) -> None:
        self.model = problem.model
        self.d = problem.state_dim
        self.k = problem.action_dim
        self.dt = problem.control_period_s
        self.periods = periods
        self.w = [float(x) for x in weights]
        self.lo = problem.state_low.copy()
        self.hi = problem.state_high.copy()
        self.lo_scaled = [float(x) for x in problem.state_low * weights]
        self.hi_scaled = [float(x) for x in problem.state_high * weights]
        # Out-of-box marker for "fell into a hole / left the box": rejected by the checker.
        self.sentinel = [lo - 1.0 - abs(lo) for lo in self.lo_scaled]
        self.goal_states: set[tuple[float, ...]] = set()
        self.propagations = 0

    def to_physical(self, scaled: list[float]) -> np.ndarray:
        return np.array([v / w for v, w in zip(scaled, self.w)])

    def to_scaled(self, physical: np.ndarray) -> list[float]:
        return [float(v) * w for v, w in zip(physical, self.w)]

    def propagate(self, start: Any, control: Any, duration: float, result: Any) -> None:
        """OMPL state propagator: ``periods`` model steps of one control period each."""
        del duration  # always one propagation step = ``periods`` control periods
        self.propagations += 1
        d = self.d
        x = self.to_physical(start[0:d])[None, :]
        u = np.array([[control[i] for i in range(self.k)]])
        out = self.sentinel
        for _ in range(self.periods):
            step = self.model.step_batch(x, u, dt_s=self.dt)
            status = int(step.status[0])
            x = step.states
            if status == STATUS_GOAL:
                out = self.to_scaled(x[0])
                self.goal_states.add(tuple(out))
                break
            if status == STATUS_FAILED or ((x[0] < self.lo) | (x[0] > self.hi)).any():
                out = self.sentinel
                break
            out = self.to_scaled(x[0])
        result[0:d] = out

    def is_valid(self, state: Any) -> bool:
        """OMPL state validity checker: inside the (scaled) state box, or a recorded goal event."""
        vals = state[0:self.d]
        for v, lo, hi in zip(vals, self.lo_scaled, self.hi_scaled):
            if not (lo <= v <= hi):  # also rejects NaN
                return tuple(vals) in self.goal_states
        return True


class _DiscGoal(ob.GoalSampleableRegion):
    """Goal disc in the position dimensions (thesis §3.3.1: the maze's goal hole).

    ``distanceGoal`` is 0 exactly for states the propagator recorded as reached at the model's
    goal event, and the distance [m] from the disc plus 1e-9 m for the others; the threshold is
    1e-12 m because OMPL's ``GoalRegion::isSatisfied`` tests ``distance < threshold`` (strictly),
    so a threshold of 0 would accept nothing. The distances of the others rank approximate
    solutions. ``sampleGoal`` (RRT's goal bias) draws a position uniformly in the disc and a
    velocity uniformly in the state box, from ``numpy.random.default_rng(seed)``.
    """

    def __init__(self, si: Any, dyn: _Dynamics, center: np.ndarray, radius: float, seed: int) -> None:
        super().__init__(si)
        self.setThreshold(_GOAL_THRESHOLD)
        self._dyn = dyn
        self._cx, self._cy = float(center[0]), float(center[1])
        self._r = float(radius)
        self._rng = np.random.default_rng(seed)

    def distanceGoal(self, state: Any) -> float:  # noqa: N802 (OMPL's name)
        vals = state[0:self._dyn.d]
        if tuple(vals) in self._dyn.goal_states:
            return 0.0
        x = vals[0] / self._dyn.w[0]
        y = vals[1] / self._dyn.w[1]
        return max(math.hypot(x - self._cx, y - self._cy) - self._r, 0.0) + 1e-9

    def sampleGoal(self, state: Any) -> None:  # noqa: N802
        dyn = self._dyn
        rho = self._r * math.sqrt(self._rng.random())
        phi = 2.0 * math.pi * self._rng.random()
        phys = self._rng.uniform(dyn.lo, dyn.hi)
        phys[0] = self._cx + rho * math.cos(phi)
        phys[1] = self._cy + rho * math.sin(phi)
        state[0:dyn.d] = dyn.to_scaled(phys)

    def maxSampleCount(self) -> int:  # noqa: N802
        return 2**31 - 1


def _real_bounds(low: np.ndarray, high: np.ndarray) -> Any:
    bounds = ob.RealVectorBounds(int(low.shape[0]))
    for i, (lo, hi) in enumerate(zip(low, high)):
        bounds.setLow(i, float(lo))
        bounds.setHigh(i, float(hi))
    return bounds


class OmplPlanner(Planner):
    """An OMPL control planner on the problem's model (thesis §3.3.1: "A* or RRT").

    ``plan(problem, budget=..., time_limit_s=..., seed=...)``: ``budget`` is the number of planner
    iterations (calls of the termination condition that let planning continue; for RRT one
    iteration = one sample, one nearest-neighbour query and one propagation attempt), the
    deterministic stopping rule; ``time_limit_s`` [s] is a safety net (``stop_reason
    "time_limit"``). ``expansions`` of the result = tree vertices (OMPL planner data).
    """

    def __init__(self, config: OmplConfig | None = None) -> None:
        self.config = config if config is not None else OmplConfig()
        self.name = self.config.name

    def plan(self, problem: PlanningProblem, *, budget: int, time_limit_s: float, seed: int = 0) -> PlanResult:
        """Plan from ``problem.start`` to the goal disc; see the class docstring."""
        if not (isinstance(budget, (int, np.integer)) and not isinstance(budget, bool) and budget >= 1):
            raise ValueError("budget must be a positive integer (planner iterations)")
        if not (math.isfinite(time_limit_s) and time_limit_s > 0):
            raise ValueError("time_limit_s must be positive")
        t0 = time.perf_counter()
        # Every OMPL object lives inside _solve and holds no reference cycle through Python (the
        # callbacks reference only _Dynamics/_Budget), so all are freed when it returns and none
        # survives to interpreter exit (nanobind prints "leaked instance" warnings for survivors).
        return self._plan(problem, int(budget), float(time_limit_s), seed, t0)

    # ------------------------------------------------------------------ internals
    def _plan(self, problem: PlanningProblem, budget: int, time_limit_s: float, seed: int, t0: float) -> PlanResult:
        cfg = self.config
        d, k = problem.state_dim, problem.action_dim
        weights = np.ones(d) if cfg.state_weights is None else np.asarray(cfg.state_weights, dtype=np.float64)
        if weights.shape != (d,):
            raise ValueError(f"state_weights must have {d} entries")
        info: dict[str, Any] = {"config": asdict(cfg), "seed": int(seed)}
        dyn = _Dynamics(problem, weights, cfg.propagation_step_periods)

        start_scaled = dyn.to_scaled(problem.start)
        if not _inside(start_scaled, dyn):
            info["reason"] = "start outside the state box"
            return PlanResult.not_found(state_dim=d, action_dim=k, expansions=0,
                                        plan_time_s=time.perf_counter() - t0, stop_reason="exhausted",
                                        planner=self.name, info=info)

        quiet_ompl()
        info["ompl_seed"] = seed_ompl(seed)  # before any OMPL object of this plan exists
        out = self._solve(problem, dyn, weights, _Budget(budget, time_limit_s, t0), seed)
        plan_time = time.perf_counter() - t0
        info.update(
            iterations=out.iterations, propagations=dyn.propagations, ompl_status=out.status,
            approximate_distance_m=out.approximate_distance_m,
        )
        if not out.found:
            return PlanResult.not_found(state_dim=d, action_dim=k, expansions=out.vertices, plan_time_s=plan_time,
                                        stop_reason=out.reason or "exhausted", planner=self.name, info=info)
        states, actions, times = _resimulate(problem, out.controls, out.steps, cfg.propagation_step_periods)
        info["ompl_controls"] = len(out.controls)
        return PlanResult(found=True, states=states, actions=actions, times=times, expansions=out.vertices,
                          plan_time_s=plan_time, stop_reason="solved", planner=self.name, info=info)

    def _solve(self, problem: PlanningProblem, dyn: _Dynamics, weights: np.ndarray, counter: _Budget,
               seed: int) -> "_Outcome":
        """Build the OMPL objects, solve, and copy out plain data; no OMPL object escapes."""
        cfg = self.config
        d, k = problem.state_dim, problem.action_dim
        space = ob.RealVectorStateSpace(d)
        space.setBounds(_real_bounds(problem.state_low * weights, problem.state_high * weights))
        if cfg.projection == "position":
            # Cell sizes must be given explicitly: StateSpace::setup() re-registers its default
            # projections and keeps a user projection only if userConfigured() (cell sizes set).
            extent = (problem.state_high - problem.state_low)[0:2] * weights[0:2]
            if cfg.projection_cell_m is None:
                cells = [float(e) / 20.0 for e in extent]  # OMPL's inferred size: extent / 20
            else:
                cells = [cfg.projection_cell_m * float(weights[0]), cfg.projection_cell_m * float(weights[1])]
            space.registerDefaultProjection(ob.RealVectorOrthogonalProjectionEvaluator(space, cells, [0, 1]))
        cspace = oc.RealVectorControlSpace(space, k)
        cspace.setBounds(_real_bounds(problem.action_low, problem.action_high))
        si = oc.SpaceInformation(space, cspace)
        si.setStatePropagator(dyn.propagate)
        si.setStateValidityChecker(dyn.is_valid)
        si.setPropagationStepSize(problem.control_period_s * cfg.propagation_step_periods)
        si.setMinMaxControlDuration(cfg.min_control_steps, cfg.max_control_steps)
        si.setup()
        ss = oc.SimpleSetup(si)
        start = si.allocState()
        start[0:d] = dyn.to_scaled(problem.start)
        ss.setStartState(start)
        ss.setGoal(_DiscGoal(si, dyn, problem.goal_center, problem.goal_radius, seed))
        planner = PLANNER_KINDS[cfg.planner](si)
        if cfg.planner == "rrt":
            planner.setGoalBias(OMPL_DEFAULT_GOAL_BIAS if cfg.goal_bias is None else cfg.goal_bias)
            planner.setIntermediateStates(cfg.rrt_intermediate_states)
        ss.setPlanner(planner)
        status = ss.solve(ob.PlannerTerminationCondition(counter)).asString()
        # haveExactSolutionPath() also accepts an "approximate" path whose difference is below
        # machine epsilon; non-goal states are >= 1e-9 m from the goal here, so it cannot.
        found = bool(ss.haveExactSolutionPath())
        approx: float | None = None
        controls: list[list[float]] = []
        steps: list[int] = []
        step_size = si.getPropagationStepSize()
        if ss.haveSolutionPath():
            path = ss.getSolutionPath()
            if found:
                for i in range(path.getControlCount()):
                    c = path.getControl(i)
                    controls.append([c[j] for j in range(k)])
                    steps.append(int(round(path.getControlDuration(i) / step_size)))
            else:
                approx = float(ss.getProblemDefinition().getSolutionDifference())
        pdata = ob.PlannerData(si)
        ss.getPlannerData(pdata)
        return _Outcome(
            found=found, controls=controls, steps=steps, vertices=int(pdata.numVertices()), status=status,
            approximate_distance_m=approx, iterations=counter.iterations,
            reason="solved" if found else counter.reason,
        )


@dataclass(frozen=True, kw_only=True)
class _Outcome:
    """Plain-data result of one OMPL solve (controls [N] and their durations in steps)."""

    found: bool
    controls: list[list[float]]
    steps: list[int]
    vertices: int
    status: str
    approximate_distance_m: float | None
    iterations: int
    reason: str | None


def _inside(scaled: list[float], dyn: _Dynamics) -> bool:
    return all(lo <= v <= hi for v, lo, hi in zip(scaled, dyn.lo_scaled, dyn.hi_scaled))


def _resimulate(problem: PlanningProblem, controls: list[list[float]], steps: list[int],
                periods: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Replay OMPL's controls through the model on the control-period grid, up to the goal event.

    Returns ``states (T+1, d)``, ``actions (T, k)``, ``times (T+1,)`` [s]: ``times[i] = i * dt``
    (accumulated) except the last, which is the goal event time. Raises ``RuntimeError`` if the replay does not
    reach the goal or enters a hole (it reproduces the propagator's steps exactly, so it cannot).
    """
    dt = problem.control_period_s
    x = problem.start[None, :].copy()
    states = [problem.start.copy()]
    actions: list[np.ndarray] = []
    times = [0.0]
    for control, n in zip(controls, steps):
        u = np.asarray(control, dtype=np.float64)[None, :]
        for _ in range(n * periods):
            step = problem.model.step_batch(x, u, dt_s=dt)
            status = int(step.status[0])
            x = step.states
            if status == STATUS_FAILED:
                raise RuntimeError("OMPL plan re-simulation entered a hole")
            states.append(x[0].copy())
            actions.append(u[0].copy())
            times.append(times[-1] + (float(step.t_s[0]) if status == STATUS_GOAL else dt))
            if status == STATUS_GOAL:
                return np.array(states), np.array(actions), np.array(times)
            if ((x[0] < problem.state_low) | (x[0] > problem.state_high)).any():
                raise RuntimeError("OMPL plan re-simulation left the state box")
    raise RuntimeError("OMPL plan re-simulation did not reach the goal")
