"""Continuous-state A* with LaValle pruning and the action multiplier (thesis §3.3.1).

* Actions: a discrete grid over the problem's action box (default 5 levels per axis: ±0.007 N at
  0.0035 N resolution for the maze, 25 choices).
* Cost per control period: a constant plus an extra state cost supplied by the domain (for the
  maze: inversely proportional to the squared distance to the closest hole).
* Heuristic: ``inflation * goal_distance(position) / travel_per_step`` — the position-only
  grid-search distance to the goal divided by an estimate of the distance the marble travels
  towards the goal in one step, i.e. an estimate of the number of steps to go, inflated.
* Pruning (LaValle [28], thesis fig. 3.2): states are binned (3 mm, 12.5 mm/s); a path is
  truncated when it lands in the bin of an already expanded state. Trajectories stay continuous.
* Action multiplier: a queued node carries a multiplier m; expanding it applies each action m
  times and gives the children m + 1; when none of its successors leads on (all invalid or
  pruned) m is halved and the node re-expanded. ``use_multiplier=False`` keeps m = 1.

The planner is generic: it needs a :class:`~planners.model.BatchModel`, a goal-distance function
and an extra-cost function over states; it imports no simulator.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from planners.model import STATUS_FAILED, STATUS_GOAL
from planners.problem import Planner, PlanningProblem, PlanResult

__all__ = ["AStarConfig", "AStarPlanner", "action_grid"]

#: ``f(states (N, d)) -> (N,)``: a per-state quantity (goal distance [m], extra cost [steps]).
StateFunction = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True, kw_only=True)
class AStarConfig:
    """Parameters of :class:`AStarPlanner` (defaults: thesis §3.3.1 where it gives a number).

    Attributes:
        levels_per_axis: discrete action levels per axis over the action box (5: -0.007, -0.0035,
            0, 0.0035, 0.007 N for the maze; 25 actions).
        step_cost: cost of one control period (the thesis' "constant cost per time step").
        heuristic_inflation: factor on the heuristic (> 1 inflates it, thesis [36]).
        travel_per_step_m: estimate of the distance [m] the marble travels towards the goal in
            one control period (0.1 m/s x 1/30 s); the heuristic is goal distance / this.
        bin_position_m: pruning bin size in position [m] (3 mm).
        bin_velocity_m_s: pruning bin size in velocity [m/s] (12.5 mm/s).
        use_multiplier: the action multiplier (switch off to measure its effect).
        max_multiplier: cap on the multiplier (keeps one expansion's reach bounded).
        truncate_at_bounds: a multiplied action whose path leaves the state box (e.g. the plans'
            speed bound) after at least one period is cut at its last period inside the box
            (the child then carries multiplier ``periods + 1``) instead of being discarded;
            without it a speed bound discards most multiplied successors of a fast node
            (measured in docs/benchmarks.md; ``False`` = the behaviour fig. 3.6 was measured with).
        time_check_every: expansions between wall-clock checks.
    """

    levels_per_axis: int = 5
    step_cost: float = 1.0
    heuristic_inflation: float = 2.0
    travel_per_step_m: float = 0.1 / 30.0
    bin_position_m: float = 0.003
    bin_velocity_m_s: float = 0.0125
    use_multiplier: bool = True
    max_multiplier: int = 16
    truncate_at_bounds: bool = True
    time_check_every: int = 64

    def __post_init__(self) -> None:
        if not (isinstance(self.levels_per_axis, int) and self.levels_per_axis >= 2):
            raise ValueError("levels_per_axis must be an integer >= 2")
        for name in ("step_cost", "heuristic_inflation", "travel_per_step_m", "bin_position_m", "bin_velocity_m_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive")
        if not (isinstance(self.max_multiplier, int) and self.max_multiplier >= 1):
            raise ValueError("max_multiplier must be an integer >= 1")


def action_grid(low: np.ndarray, high: np.ndarray, levels_per_axis: int) -> np.ndarray:
    """All combinations of ``levels_per_axis`` evenly spaced values per axis, ``(levels^k, k)``."""
    axes = [np.linspace(lo, hi, levels_per_axis) for lo, hi in zip(low, high)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


class AStarPlanner(Planner):
    """Inflated-heuristic continuous-state A* (thesis §3.3.1).

    Args:
        config: search parameters.
        goal_distance: position-only distance to the goal [m] for states ``(N, d)``; ``inf`` for
            positions the grid search cannot connect to the goal.
        extra_cost: additional cost per control period evaluated at the state reached (e.g. the
            hole-proximity cost); ``inf`` forbids the state; ``None`` for none.
    """

    name = "astar"

    def __init__(
        self,
        config: AStarConfig | None = None,
        *,
        goal_distance: StateFunction,
        extra_cost: StateFunction | None = None,
    ) -> None:
        self.config = config if config is not None else AStarConfig()
        self.goal_distance = goal_distance
        self.extra_cost = extra_cost

    # ------------------------------------------------------------------ helpers
    def _heuristic(self, states: np.ndarray) -> np.ndarray:
        cfg = self.config
        d = np.asarray(self.goal_distance(states), dtype=np.float64)
        return cfg.heuristic_inflation * d / cfg.travel_per_step_m

    def _bins(self, states: np.ndarray) -> list[tuple[int, ...]]:
        cfg = self.config
        scaled = np.empty_like(states)
        scaled[:, 0:2] = states[:, 0:2] / cfg.bin_position_m
        scaled[:, 2:] = states[:, 2:] / cfg.bin_velocity_m_s
        keys = np.floor(scaled).astype(np.int64)
        return [tuple(row) for row in keys.tolist()]

    # --------------------------------------------------------------------- plan
    def plan(self, problem: PlanningProblem, *, budget: int, time_limit_s: float, seed: int = 0) -> PlanResult:
        """Search from ``problem.start``; ``budget`` = node expansions (re-expansions count)."""
        if not (isinstance(budget, int) and budget >= 1):
            raise ValueError("budget must be a positive integer (node expansions)")
        if not (math.isfinite(time_limit_s) and time_limit_s > 0):
            raise ValueError("time_limit_s must be positive")
        del seed  # A* is deterministic: ties are broken by insertion order.
        cfg = self.config
        t_start = time.perf_counter()
        dt = problem.control_period_s
        actions = action_grid(problem.action_low, problem.action_high, cfg.levels_per_axis)
        n_actions = actions.shape[0]
        lo, hi = problem.state_low, problem.state_high
        model = problem.model

        # Node storage (parallel lists): parent, action index, multiplier, g, and the states of
        # each control period from the parent to the node (m rows, or fewer when the goal ended it).
        parent: list[int] = [-1]
        action_of: list[int] = [-1]
        segment: list[np.ndarray] = [problem.start[None, :].copy()]
        g_cost: list[float] = [0.0]
        mult: list[int] = [1]
        is_goal: list[bool] = [False]
        seg_time: list[float] = [0.0]  # duration of the node's segment [s]

        h0 = float(self._heuristic(problem.start[None, :])[0])
        counter = 0
        queue: list[tuple[float, int, int]] = [(h0, counter, 0)]
        closed: set[tuple[int, ...]] = set()
        expansions = 0
        re_expansions = 0
        pruned = 0
        generated = 0
        stop_reason = "exhausted"
        goal_node = -1

        while queue:
            if expansions >= budget:
                stop_reason = "budget"
                break
            if expansions % cfg.time_check_every == 0 and time.perf_counter() - t_start > time_limit_s:
                stop_reason = "time_limit"
                break
            _, _, node = heapq.heappop(queue)
            if is_goal[node]:
                goal_node = node
                stop_reason = "solved"
                break
            state = segment[node][-1]
            bin_key = self._bins(state[None, :])[0]
            if bin_key in closed:
                continue  # another path already expanded this bin: truncate
            closed.add(bin_key)

            m = mult[node] if cfg.use_multiplier else 1
            while True:
                expansions += 1
                trail, n_steps, status, duration, cost = self._expand(model, state, actions, m, dt, lo, hi)
                generated += n_actions
                ok = np.flatnonzero(status != STATUS_FAILED)
                leads_on = False
                if ok.size:
                    ends = trail[n_steps[ok] - 1, ok, :]
                    keys = self._bins(ends)
                    heur = self._heuristic(ends)
                    for j, a_idx in enumerate(ok.tolist()):
                        goal = status[a_idx] == STATUS_GOAL
                        if not goal and keys[j] in closed:
                            pruned += 1
                            continue
                        leads_on = True
                        child = len(parent)
                        parent.append(node)
                        action_of.append(a_idx)
                        segment.append(trail[: n_steps[a_idx], a_idx, :].copy())
                        g = g_cost[node] + float(cost[a_idx])
                        g_cost.append(g)
                        mult.append(min(int(n_steps[a_idx]) + 1 if n_steps[a_idx] < m else m + 1, cfg.max_multiplier))
                        is_goal.append(bool(goal))
                        seg_time.append(float(duration[a_idx]))
                        h = 0.0 if goal else float(heur[j])
                        counter += 1
                        heapq.heappush(queue, (g + h, counter, child))
                if leads_on or m <= 1 or not cfg.use_multiplier or expansions >= budget:
                    break
                m //= 2  # none of the successors leads on: halve the multiplier and re-expand
                re_expansions += 1

        plan_time = time.perf_counter() - t_start
        info = {
            "generated": generated,
            "pruned": pruned,
            "re_expansions": re_expansions,
            "closed_bins": len(closed),
            "nodes": len(parent),
            "use_multiplier": cfg.use_multiplier,
        }
        if goal_node < 0:
            return PlanResult.not_found(
                state_dim=problem.state_dim, action_dim=problem.action_dim, expansions=expansions,
                plan_time_s=plan_time, stop_reason=stop_reason, planner=self.name, info=info,
            )
        # Reconstruct: walk back, then expand each node's segment into control periods.
        chain = []
        n = goal_node
        while n > 0:
            chain.append(n)
            n = parent[n]
        chain.reverse()
        states = [problem.start]
        acts = []
        times = [0.0]
        for n in chain:
            rows = segment[n]
            a = actions[action_of[n]]
            k = rows.shape[0]
            for j in range(k):
                states.append(rows[j])
                acts.append(a)
                last = j == k - 1
                times.append(times[-1] + (seg_time[n] - dt * (k - 1) if last else dt))
        return PlanResult(
            found=True,
            states=np.array(states),
            actions=np.array(acts),
            times=np.array(times),
            expansions=expansions,
            plan_time_s=plan_time,
            stop_reason="solved",
            planner=self.name,
            info=info,
        )

    def _expand(self, model, state, actions, m, dt, lo, hi):
        """Apply every action ``m`` times from ``state``. Returns ``trail (m, n, d)`` (the state
        after each period), ``n_steps (n,)`` periods actually simulated (fewer when an event ended
        the action early), ``status (n,)``, ``duration_s (n,)`` and ``cost (n,)`` per action."""
        n = actions.shape[0]
        if hasattr(model, "rollout_batch"):
            return self._expand_rollout(model, state, actions, m, dt, lo, hi)
        cur = np.repeat(state[None, :], n, axis=0)
        alive = np.ones(n, dtype=bool)
        status = np.zeros(n, dtype=np.int64)
        trail = np.empty((m, n, state.shape[0]))
        n_steps = np.zeros(n, dtype=np.int64)
        duration = np.zeros(n)
        cost = np.zeros(n)
        for j in range(m):
            idx = np.flatnonzero(alive)
            if idx.size == 0:
                break
            result = model.step_batch(cur[idx], actions[idx], dt_s=dt)
            nxt = result.states
            st = np.asarray(result.status)
            out = ((nxt < lo) | (nxt > hi)).any(axis=1) & (st != STATUS_GOAL)
            if self.config.truncate_at_bounds and j > 0:
                # cut here: keep the periods so far (status stays running), drop this one
                alive[idx[out]] = False
                keep = ~out
                idx, nxt, st = idx[keep], nxt[keep], st[keep]
                t_step = np.asarray(result.t_s)[keep]
            else:
                st = np.where(out, STATUS_FAILED, st)
                t_step = np.asarray(result.t_s)
            cur[idx] = nxt
            trail[j, idx] = nxt
            n_steps[idx] += 1
            duration[idx] += t_step
            step_cost = np.full(idx.size, self.config.step_cost)
            if self.extra_cost is not None:
                step_cost = step_cost + np.asarray(self.extra_cost(nxt), dtype=np.float64)
                # An infinite extra cost marks a forbidden state (e.g. too close to a hole).
                st = np.where(np.isinf(step_cost) & (st != STATUS_GOAL), STATUS_FAILED, st)
            cost[idx] += step_cost
            status[idx] = st
            alive[idx] = st == 0
        return trail, n_steps, status, duration, cost

    def _expand_rollout(self, model, state, actions, m, dt, lo, hi):
        """:meth:`_expand` for models with ``rollout_batch`` (all m periods in one call); gives
        the same result as the step-by-step loop."""
        n = actions.shape[0]
        trail, st_model, duration, n_steps = model.rollout_batch(np.repeat(state[None, :], n, axis=0), actions, m,
                                                                dt_s=dt)
        n_steps = np.asarray(n_steps, dtype=np.int64)
        status = np.asarray(st_model, dtype=np.int64).copy()
        valid = np.arange(m)[:, None] < n_steps[None, :]  # (m, n) periods actually simulated
        last = np.zeros((m, n), dtype=bool)
        last[n_steps - 1, np.arange(n)] = True
        goal_step = last & (status == STATUS_GOAL)[None, :]
        flat = trail.reshape(m * n, -1)
        bad = ((flat < lo) | (flat > hi)).any(axis=1).reshape(m, n)
        step_cost = np.full((m, n), self.config.step_cost)
        if self.extra_cost is not None:
            extra = np.asarray(self.extra_cost(flat), dtype=np.float64).reshape(m, n)
            step_cost = step_cost + extra
            bad |= np.isinf(extra)
        bad &= valid & ~goal_step
        if self.config.truncate_at_bounds:
            out = (((flat < lo) | (flat > hi)).any(axis=1).reshape(m, n)) & valid & ~goal_step
            first_out = np.where(out.any(axis=0), out.argmax(axis=0), m)
            # cut at the first period outside the box when at least one period came before it and
            # nothing failed (hole, forbidden state) before the cut
            first_bad = np.where(bad.any(axis=0), bad.argmax(axis=0), m)
            cut = (first_out < n_steps) & (first_out >= 1) & (first_bad >= first_out)
            if cut.any():
                n_steps = np.where(cut, first_out, n_steps)
                status = np.where(cut, 0, status)
                duration = np.where(cut, first_out * dt, duration)
                valid = np.arange(m)[:, None] < n_steps[None, :]
                bad &= valid
        status = np.where(bad.any(axis=0), STATUS_FAILED, status)
        cost = np.where(valid, step_cost, 0.0).sum(axis=0)
        return trail, n_steps, status, duration, cost
