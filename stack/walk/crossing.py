"""Crossing a terrain: sequential execution with replanning (thesis §3.4.1), the baseline the step
library (§3.4.2) is compared against.

Loop: measure the stance (motion capture + encoders), ask the step source for the next step,
check it with the safety monitor (in-circle radii, diagonal distance) and the IK (the foothold
reachable from the step's body targets); if it fails, or the source has nothing, the robot holds
its stance and the footstep planner plans from the measured stance (every call counted, the first
included; planning time is wall-clock and kept apart from execution time, which only the backend
advances). Then the step is executed (:mod:`stack.walk.executor`). A fall ends the crossing.
"""

from __future__ import annotations

import abc
import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from planners.footstep import FootstepPlan, FootstepPlannerConfig, plan_footsteps
from stack.dog.backend import QuadrupedBackend
from stack.errors import InvalidInputError, StackError
from stack.terrain.heightmap import Heightmap
from stack.walk.executor import (
    OUTCOME_DONE,
    OUTCOME_FALL,
    ExecutorConfig,
    StepExecutor,
    measured_stance,
)
from stack.walk.falls import FallDetail
from stack.walk.footholds import FootholdConfig, LittleDogFootstepModel
from stack.walk.stance import GAIT_ORDER, HL, HR, SafetyConfig, check_step, next_leg

__all__ = [
    "CrossingConfig",
    "CrossingResult",
    "PlannedStep",
    "StepSource",
    "SequentialSource",
    "cross_terrain",
    "front_slope_rad",
    "REASON_FRONT_SLOPE",
]

#: The monitor's reason for refusing a hind step over a front foot on a slope
#: (:attr:`CrossingConfig.front_slope_limit_rad`).
REASON_FRONT_SLOPE = "front_slope"


@dataclass(frozen=True)
class PlannedStep:
    """A step to take: flight ``leg`` to ``target (3,)`` [m]; ``next_target`` is the likely next
    step's foothold (appendix A.2's B2) or None; ``key`` identifies it in its source."""

    leg: int
    target: np.ndarray
    next_target: np.ndarray | None = None
    key: Any = None
    slow_factor: float = 1.0


class StepSource(abc.ABC):
    """Where the next step comes from: a single plan (sequential execution) or a library.

    ``replan_after_recovery``: after the steps of a recovery plan (relaxed in-circle rule,
    ``CrossingConfig.recovery_incircle_radius_m``) the robot plans with the ordinary rules (True),
    or first asks the source for a step that passes the ordinary monitor (False: a library, whose
    ordinary plans may already cover the stance).
    """

    replan_after_recovery: bool = True

    @abc.abstractmethod
    def next_step(self, stance: np.ndarray, expected_leg: int) -> PlannedStep | None:
        """The step to take from the measured ``stance`` (None: nothing usable, plan)."""

    @abc.abstractmethod
    def add_plan(self, plan: FootstepPlan) -> None:
        """A new plan from the planner (made from the current stance)."""

    def step_done(self, step: PlannedStep, outcome: str) -> None:  # noqa: B027 - optional hook
        """The step was executed (``outcome`` from the executor)."""

    def rejected(self, step: PlannedStep) -> None:  # noqa: B027 - optional hook
        """``step`` cannot go on: the safety monitor rejected it, or it ended early (a caught tip)."""

    def unsafe(self, step: PlannedStep, reason: str = "") -> None:
        """The safety monitor rejected ``step`` from the current stance (``reason``: its rule);
        :meth:`next_step` may offer another one from the same stance (the step library's
        ``candidates``) or ``None`` (plan). Default: :meth:`rejected`."""
        self.rejected(step)


class SequentialSource(StepSource):
    """Single-plan sequential execution: the steps of the latest plan, in order (thesis §3.4.1)."""

    def __init__(self) -> None:
        self.plan: FootstepPlan | None = None
        self.index = 0

    def next_step(self, stance: np.ndarray, expected_leg: int) -> PlannedStep | None:
        if self.plan is None or self.index >= len(self.plan.legs):
            return None
        i = self.index
        nxt = self.plan.targets[i + 1] if i + 1 < len(self.plan.legs) else None
        return PlannedStep(leg=int(self.plan.legs[i]), target=np.asarray(self.plan.targets[i]), next_target=nxt, key=i)

    def add_plan(self, plan: FootstepPlan) -> None:
        self.plan = plan
        self.index = 0

    def step_done(self, step: PlannedStep, outcome: str) -> None:
        self.index += 1

    def rejected(self, step: PlannedStep) -> None:
        self.plan = None


@dataclass(frozen=True, kw_only=True)
class CrossingConfig:
    """A crossing's settings (``docs/walking.md``).

    Attributes:
        goal_radius_m: the goal is reached when the body centre is within this of the goal in x-y
            [m]; 0.05 (issue 6 §6).
        plan_goal_fraction: the planner aims the feet's centroid at this fraction of the goal
            radius, so that the body (which sways about the centroid) ends inside it; 0.5.
        max_sim_time_s: execution time after which the crossing is given up [s]; 180.
        max_planner_invocations: planner calls after which the crossing is given up; 40.
        reach_check: check before each step that every foot of the step is reachable from its
            body targets (the IK of appendix A.1); True.
        dead_end_check: *our addition* to the monitor: a step is refused (``"dead_end"``) when
            from the stance after it no leg has a valid next step under the monitor's rules (the
            planner then fails at once); False (off: on the slopes' Table 3.1 part it changed
            nothing, the stance the robot actually reaches differs from the planned one).
        safety: the safety monitor's rules (thesis §3.4.1: in-circles >= 4 cm, diagonals <= 36 cm).
        plan_safety: the stricter rules the planner plans with (in-circles >= 4.2 cm, diagonals
            <= 33 cm), so that a plan's later steps survive the slips and rolling feet of execution
            without tripping the monitor.
        plan_reach_margin_m: the planner's footholds must be reachable with every foot pushed
            this much farther from its hip [m]; 0.01. The monitor checks plain reachability.
        footholds: the footstep model's terrain and action settings.
        planner: the footstep planner's search settings; weight 3 (with the planning margins and
            the lateral footprint cost, weight 2 ran into the 2 s limit from every modular-rocks
            start; weight 3 plans them in 0.3-1.1 s). A search ends after 6000 expansions
            (``max_expansions``), a budget of work, so that the same seed gives the same crossing
            on any machine and under any load; the 30 s wall-clock limit is only a backstop (the
            5 s limit before cut searches at ~2000 to ~10 000 expansions, by the machine's speed and
            load). In rocks crossings the plans found took up to ~3000 expansions, and a search
            that has not found one by then rarely does (``docs/walking.md``).
        executor: step execution and controllers.
        recovery_incircle_radius_m: *our addition*: when neither the planning rules nor the
            monitor's find a plan from the measured stance (after a caught tip or a slip the feet
            can stand so that every support triangle's in-circle is already below 4 cm: no step
            can pass the rule), the same invocation searches once more with the monitor's rules
            but in-circles of at least this [m], and the monitor applies the same relaxed rule to
            that plan's first ``recovery_steps`` steps, after which the robot replans with the
            ordinary rules (reason ``"recovery_end"``); 0.03. ``None``: off (the crossing ends
            ``"stuck"``). Rocks crossings with the disturbances, 5 starts x 10 seeds per terrain:
            stuck 11 -> 2 of 100, reached 46 -> 52 (``docs/walking.md``).
        recovery_steps: how many steps of a recovery plan are taken before the replan; 2.
        front_slope_limit_rad: *our addition, off by default* to the monitor: a hind leg's step is
            refused (``"front_slope"``) when the front foot of the same side stands, measured, on
            a cell of the monitor's foothold map whose plane-fit slope exceeds this [rad]; the
            replan then starts with that front leg (it re-places the foot on a valid foothold),
            and the rule does not fire again before a step is taken. Modular rocks at the
            defaults: a hind step tips 3.4 % of the time with that front foot on slopes below
            0.3 rad, 9-13 % at 0.4-0.7 rad, 15-21 % above (``docs/walking.md``). Measured at 0.5
            and 0.6 rad: as many crossings reached, with 2-2.6x the replans. ``None``: off.
    """

    goal_radius_m: float = 0.05
    plan_goal_fraction: float = 0.5
    max_sim_time_s: float = 180.0
    max_planner_invocations: int = 40
    reach_check: bool = True
    dead_end_check: bool = False
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    plan_safety: SafetyConfig = field(default_factory=lambda: SafetyConfig(min_incircle_radius_m=0.042,
                                                                         max_diagonal_distance_m=0.33))
    plan_reach_margin_m: float = 0.01
    footholds: FootholdConfig = field(default_factory=FootholdConfig)
    planner: FootstepPlannerConfig = field(default_factory=lambda: FootstepPlannerConfig(
        weight=3.0, time_limit_s=30.0, max_expansions=6000))
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)
    recovery_incircle_radius_m: float | None = 0.03
    recovery_steps: int = 2
    front_slope_limit_rad: float | None = None

    def __post_init__(self) -> None:
        for name in ("goal_radius_m", "max_sim_time_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise InvalidInputError(name, "must be a positive number", v)
        f = self.plan_goal_fraction
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not 0.0 < f <= 1.0:
            raise InvalidInputError("plan_goal_fraction", "must be in (0, 1]", f)
        n = self.max_planner_invocations
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise InvalidInputError("max_planner_invocations", "must be an integer >= 1", n)
        r = self.recovery_incircle_radius_m
        if r is not None and (isinstance(r, bool) or not isinstance(r, (int, float)) or not math.isfinite(r) or r <= 0):
            raise InvalidInputError("recovery_incircle_radius_m", "must be a positive number [m] or None", r)
        k = self.recovery_steps
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise InvalidInputError("recovery_steps", "must be an integer >= 1", k)
        a = self.front_slope_limit_rad
        if a is not None and (isinstance(a, bool) or not isinstance(a, (int, float)) or not 0.0 < a < math.pi / 2):
            raise InvalidInputError("front_slope_limit_rad", "must be in (0, pi/2) [rad] or None", a)


@dataclass
class CrossingResult:
    """The outcome of a crossing (the CLI's JSON, issue 6 §6).

    Attributes:
        reached: the body centre ended within the goal radius without a fall.
        status: ``"reached"``, ``"fall"``, ``"no_plan"`` (no plan before the first step),
            ``"stuck"`` (a later plan failed), ``"time_limit"``, ``"invocation_limit"``.
        sim_time_s: execution time (backend time from the first step to the end) [s].
        planner_invocations: every call of the planner, the first included.
        planning_time_s: wall-clock time in the planner [s].
        steps: steps executed (ended ones included).
        falls: 0 or 1.
        speed_cm_s: straight-line start-to-goal distance over ``sim_time_s`` [cm/s].
        replans: why each replanning happened (``"start"``, ``"incircle"``, ``"diagonal"``,
            ``"unreachable"``, ``"plan_end"``, ...).
        control_time_s: wall-clock time in the controllers (for the real-time factor).
        backend_time_s: wall-clock time in the backend.
        fall_detail: what the fall looked like (:class:`stack.walk.falls.FallDetail`: ``kind``
            ``"tip"``, ``"graze"`` or ``"tilt"``, the phase, the centre of mass's margin, the body's
            errors, where the box touched); ``None`` without a fall.
    """

    reached: bool
    status: str
    sim_time_s: float
    planner_invocations: int
    planning_time_s: float
    steps: int
    falls: int
    speed_cm_s: float
    replans: list[str]
    final_distance_m: float
    control_time_s: float
    execution_wall_s: float
    step_outcomes: list[str]
    fall_reason: str = ""
    fall_detail: FallDetail | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "reached": bool(self.reached),
            "status": self.status,
            "sim_time_s": round(float(self.sim_time_s), 4),
            "planner_invocations": int(self.planner_invocations),
            "planning_time_s": round(float(self.planning_time_s), 4),
            "steps": int(self.steps),
            "falls": int(self.falls),
            "speed_cm_s": round(float(self.speed_cm_s), 3),
            "final_distance_m": round(float(self.final_distance_m), 4),
            "fall_reason": self.fall_reason or None,
            "fall_detail": None if self.fall_detail is None else self.fall_detail.as_dict(),
            "replans": list(self.replans),
            "step_outcomes": {k: self.step_outcomes.count(k) for k in sorted(set(self.step_outcomes))},
            "execution_wall_s": round(float(self.execution_wall_s), 3),
            "realtime_factor": round(float(self.sim_time_s / self.execution_wall_s), 2) if self.execution_wall_s > 0 else None,
        }


def cross_terrain(
    backend: QuadrupedBackend,
    heightmap: Heightmap | None,
    goal_xy: Any,
    *,
    config: CrossingConfig = CrossingConfig(),
    source: StepSource | None = None,
    recorder: Any = None,
) -> CrossingResult:
    """Walk from the backend's current state to ``goal_xy`` (thesis §3.4.1).

    The robot must already stand (``backend.reset`` at a standing start). ``source`` defaults to
    :class:`SequentialSource`; the step library plugs in here.
    """
    goal = np.asarray(goal_xy, dtype=np.float64).reshape(-1)
    if goal.shape != (2,) or not np.all(np.isfinite(goal)):
        raise InvalidInputError("goal_xy", "must be 2 finite numbers [m]", goal.tolist())
    if heightmap is not None and not bool(heightmap.contains(goal[None, :])[0]):
        raise InvalidInputError("goal_xy", "must lie on the terrain", goal.tolist())
    source = source if source is not None else SequentialSource()
    params = backend.params
    # the planner plans with margins (stricter safety rules, feet reachable with slack) so that a
    # plan survives the slips and rolling feet of execution; the monitor checks the thesis' rules
    # and plain reachability on the measured stance
    plan_footholds = replace(config.footholds, safety=config.plan_safety, reach_margin_m=config.plan_reach_margin_m)
    model = LittleDogFootstepModel(heightmap, goal, goal_radius_m=config.goal_radius_m * config.plan_goal_fraction,
                                   config=plan_footholds, params=params)
    monitor = LittleDogFootstepModel(heightmap, goal, goal_radius_m=config.goal_radius_m,
                                     config=replace(config.footholds, safety=config.safety, reach_margin_m=0.0),
                                     params=params)
    recovery_safety = None
    recovery_model = None
    if config.recovery_incircle_radius_m is not None:
        recovery_safety = replace(config.safety, min_incircle_radius_m=float(config.recovery_incircle_radius_m))
        recovery_model = LittleDogFootstepModel(heightmap, goal, goal_radius_m=config.goal_radius_m,
                                                config=replace(config.footholds, safety=recovery_safety, reach_margin_m=0.0),
                                                params=params)
    recovery_left = 0  # steps of a recovery plan still to take under the relaxed in-circle rule
    executor = StepExecutor(backend, heightmap, config=config.executor, recorder=recorder)
    state = backend.state()
    start_xy = state.body.position_in_world[:2].copy()
    t_start = state.time_s
    invocations = 0
    planning_time = 0.0
    steps = 0
    replans: list[str] = []
    outcomes: list[str] = []
    expected_leg = GAIT_ORDER[0] if not config.safety.gait_order else config.safety.gait_order[0]
    status = ""
    wall0 = time.perf_counter()
    planning_wall = 0.0
    pending_reason = "start"
    fall_detail: FallDetail | None = None
    front_checked = False  # the front-slope rule fired since the last step taken (it fires once)

    def at_goal(s) -> bool:
        return float(np.linalg.norm(s.body.position_in_world[:2] - goal)) <= config.goal_radius_m

    while True:
        if state.fallen:
            status = "fall"
            break
        if at_goal(state):
            status = "reached"
            break
        if state.time_s - t_start > config.max_sim_time_s:
            status = "time_limit"
            break
        stance = measured_stance(state, params)
        ask = pending_reason != "recovery_end" or not source.replan_after_recovery
        step = source.next_step(stance, expected_leg) if ask else None
        traj = None
        reason = pending_reason if step is None else ""
        front_leg = None  # the front leg to re-place first when the front-slope rule refused a step
        while step is not None:
            unsafe, traj = _unsafe_reason(stance, step, config, monitor, executor,
                                          safety=recovery_safety if recovery_left > 0 else None,
                                          front_slope=not front_checked)
            if not unsafe:
                break
            # the first rejected step's rule is the replan's reason; a library may offer the next
            # nearest step (StepLibraryConfig.candidates), a single plan has none
            if not reason and unsafe == REASON_FRONT_SLOPE:
                front_leg = step.leg - 2  # HL -> FL, HR -> FR
            reason = reason or unsafe
            source.unsafe(step, unsafe)
            step = source.next_step(stance, expected_leg)
        if step is None:
            if invocations >= config.max_planner_invocations:
                status = "invocation_limit"
                break
            replans.append(reason or "plan_end")
            p0 = time.perf_counter()
            gait = config.safety.gait_order
            k = gait.index(expected_leg)
            # every leg may start a replan (gait order from the expected one): after a slip the
            # gait's next leg may be stuck while another can step (thesis §3.4.1 replans from the
            # current stance)
            # (the robot's first plan, from the standing start, starts with the gait's first leg;
            # with a step library the first plan may come after library steps: any leg then)
            firsts = expected_leg if steps == 0 else tuple(gait[(k + j) % 4] for j in range(4))
            plan = None
            if front_leg is not None:
                # the rule refused a hind leg's step: re-place the front foot on the slope first
                front_checked = True
                plan = plan_footsteps(model, stance, front_leg, config.planner)
                if not plan.found:
                    plan = None
            if plan is None:
                plan = plan_footsteps(model, stance, firsts, config.planner)
            if not plan.found:
                # the measured stance itself may break the planner's margins (a slip, a rolled
                # foot, or at the start the settled stance with its motion-capture noise): the
                # same invocation searches again with the monitor's rules, so the robot can step
                # out of it (both searches count in the planning time)
                plan = plan_footsteps(monitor, stance, firsts, config.planner)
            recovery_left = 0
            if not plan.found and recovery_model is not None:
                # every support triangle may already break the in-circle rule: step out of it
                # under a relaxed rule, then plan again with the ordinary ones
                plan = plan_footsteps(recovery_model, stance, firsts, config.planner)
                if plan.found:
                    recovery_left = config.recovery_steps
            dt_plan = time.perf_counter() - p0
            planning_time += dt_plan
            planning_wall += dt_plan
            invocations += 1
            if recorder is not None:
                recorder.record_plan(time_s=state.time_s, planning_time_s=dt_plan, status=plan.status,
                                     steps=len(plan.legs), reason=replans[-1])
            if not plan.found or len(plan.legs) == 0:
                status = "no_plan" if steps == 0 else "stuck"
                break
            source.add_plan(plan)
            executor.hold()
            step = source.next_step(stance, expected_leg)
            if step is None:
                status = "stuck"
                break
            traj = None
            pending_reason = "plan_end"
        o = executor.execute(stance, step.leg, step.target, next_target=step.next_target, slow_factor=step.slow_factor,
                             trajectory=traj)
        steps += 1
        front_checked = False
        outcomes.append(o.outcome)
        source.step_done(step, o.outcome)
        if recorder is not None:
            recorder.record_step(leg=step.leg, stance=stance, target=step.target, start_time_s=o.start_time_s,
                                 end_time_s=o.end_time_s, outcome=o.outcome)
        state = o.state
        if o.outcome == OUTCOME_FALL:
            status = "fall"
            fall_detail = o.fall_detail
            break
        if recovery_left > 0:
            recovery_left -= 1
            if recovery_left == 0:
                pending_reason = "recovery_end"
        if o.outcome != OUTCOME_DONE:
            pending_reason = o.outcome
            source.rejected(step)
            executor.hold()
        expected_leg = next_leg(step.leg, config.safety.gait_order)

    sim_time = state.time_s - t_start
    distance = float(np.linalg.norm(goal - start_xy))
    reached = status == "reached"
    execution_wall = time.perf_counter() - wall0 - planning_wall
    return CrossingResult(
        reached=reached, status=status, sim_time_s=sim_time, planner_invocations=invocations,
        planning_time_s=planning_time, steps=steps, falls=int(status == "fall"),
        speed_cm_s=100.0 * distance / sim_time if sim_time > 0 else 0.0,
        replans=replans, final_distance_m=float(np.linalg.norm(state.body.position_in_world[:2] - goal)),
        control_time_s=executor.control_time_s, execution_wall_s=execution_wall, step_outcomes=outcomes,
        fall_reason=state.fall_reason if state.fallen else "", fall_detail=fall_detail,
    )


def front_slope_rad(stance: np.ndarray, leg: int, model: LittleDogFootstepModel) -> float:
    """The plane-fit slope [rad] of ``model``'s foothold map at the grid point nearest the front
    foot on the same side as hind ``leg`` (``stance``: measured foot centres, ``(4, 3)``); 0 off
    the map or near its border."""
    return float(model.slope_at(stance[leg - 2, :2])[0])


def _unsafe_reason(stance: np.ndarray, step: PlannedStep, config: CrossingConfig, model: Any,
                   executor: StepExecutor, *, safety: SafetyConfig | None = None,
                   front_slope: bool = True) -> tuple[str, Any]:
    """``("", trajectory)`` if the safety monitor passes ``step`` from the measured stance, else
    ``(rule broken, None)``. Reachability is tested on the step trajectory the executor would run
    (every leg's IK along it), not on nominal poses. ``safety``: the rules (default
    ``config.safety``; a recovery plan's relaxed in-circle). ``front_slope``: apply
    ``config.front_slope_limit_rad`` (off once it has fired before this step)."""
    verdict = check_step(stance, step.leg, step.target, config.safety if safety is None else safety)
    if not verdict.safe:
        return verdict.reason, None
    limit = config.front_slope_limit_rad
    if front_slope and limit is not None and step.leg in (HL, HR) and front_slope_rad(stance, step.leg, model) > limit:
        return REASON_FRONT_SLOPE, None
    if config.dead_end_check:
        after = stance.copy()
        after[step.leg] = step.target
        nxt = next_leg(step.leg, config.safety.gait_order)
        if not any(bool(np.any(model.candidates(after, leg)[2])) for leg in (nxt, *[g for g in range(4) if g != nxt])):
            return "dead_end", None
    if not config.reach_check:
        return "", None
    try:
        traj = executor.plan(stance, step.leg, step.target, next_target=step.next_target)
    except StackError:
        return "unreachable", None
    if not executor.reachable(traj):
        return "unreachable", None
    return "", traj
