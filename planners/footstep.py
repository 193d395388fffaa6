"""Weighted A* over stances: a generic footstep planner (thesis §3.4.1, after Chestnutt [10]).

The state is the world positions of the four feet during stance (a ``(4, 3)`` array) and the
position of the next flight leg in a fixed gait sequence; an action moves that leg to one of a
few candidate footholds supplied by the domain (:class:`FootstepModel`), which also says which
candidates are valid (terrain, reachability, safety) and what extra terrain cost each carries.
A step costs ``step_cost`` plus that extra cost; the heuristic (domain-supplied, in the same
units) is inflated by ``weight``. Stepping a foot in place is an ordinary candidate (the domain
offers the current foothold), so a foot that cannot advance does not end the search.

Duplicate detection: states are binned (every foot coordinate rounded to ``position_bin_m``,
plus the gait index); the first expansion of a bin closes it (as the maze A*'s pruning,
:mod:`planners.astar`). Ties in ``f`` are broken by insertion order, so the search is
deterministic. The search stops with a plan, or when the open list is empty (``no_plan``), the
expansion budget is spent (``expansion_limit``) or the wall-clock limit is hit
(``time_limit``); failures return no steps — the caller decides what to do.

Generic: numpy only, no simulator, no ``stack`` import.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol, Sequence, runtime_checkable

import numpy as np

__all__ = [
    "FootstepModel",
    "FootstepPlannerConfig",
    "FootstepPlan",
    "FootstepInputError",
    "PLAN_STATUSES",
    "plan_footsteps",
]

#: ``found``: a plan reaching the goal; ``no_plan``: the search space was exhausted without one;
#: ``time_limit`` / ``expansion_limit``: the search was cut by its wall-clock or work budget.
PLAN_STATUSES = ("found", "no_plan", "time_limit", "expansion_limit")


class FootstepInputError(ValueError):
    """A bad argument or configuration value (planners/ cannot use ``stack.errors``; the fields
    mirror :class:`stack.errors.InvalidInputError`).

    Attributes:
        field: the offending field; reason: what is wrong; value: the offending value.
    """

    def __init__(self, field: str, reason: str, value: Any = None) -> None:
        self.field = field
        self.reason = reason
        self.value = value
        shown = "" if value is None else f" (got {value!r})"
        super().__init__(f"{field}: {reason}{shown}")


@runtime_checkable
class FootstepModel(Protocol):
    """What the planner needs from a domain.

    Attributes:
        gait_order: the fixed sequence of flight legs (leg indices 0-3).

    Methods:
        candidates(stance, leg): the footholds leg ``leg`` may step to from ``stance (4, 3)``:
            ``targets (K, 3)`` [m], ``costs (K,)`` extra cost beyond the unit step (>= 0, finite
            where valid) and ``valid (K,)`` bool. Offer the current foothold to allow stepping
            in place.
        at_goal(stance): whether the stance is at the goal.
        heuristic(stance): estimated cost to go (same units as the step cost; uninflated).

    Optionally ``heuristics(stances (K, 4, 3)) -> (K,)`` answers many stances at once (the planner
    uses it when present).
    """

    gait_order: tuple[int, ...]

    def candidates(self, stance: np.ndarray, leg: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...

    def at_goal(self, stance: np.ndarray) -> bool: ...

    def heuristic(self, stance: np.ndarray) -> float: ...


@dataclass(frozen=True, kw_only=True)
class FootstepPlannerConfig:
    """Parameters of :func:`plan_footsteps` (measurements behind the defaults: docs/footstep_planner.md).

    Attributes:
        weight: heuristic inflation (weighted A*); a found plan costs at most ``weight`` times
            the optimum when the heuristic is consistent. 2.0, as the maze A* (LittleDog
            crossings: 1.5 expanded up to 3.3x more nodes for 5-9 % cheaper plans; 3 expanded
            more, not fewer, for 18-45 % costlier plans; docs/footstep_planner.md).
        time_limit_s: wall-clock limit [s]; 2.0 (a LittleDog crossing of a rocks terrain plans in
            0.03-0.3 s; a search that has not succeeded by then rarely does).
        max_expansions: node expansions before giving up; 20 000.
        position_bin_m: duplicate-state grid [m] per foot coordinate; 0.01 (1 cm: finer than the
            displacement set's 2-3 cm spacing, coarse enough to merge near-identical stances).
        step_cost: cost of one step; 1.0 (the cost counts steps).
    """

    weight: float = 2.0
    time_limit_s: float = 2.0
    max_expansions: int = 20_000
    position_bin_m: float = 0.01
    step_cost: float = 1.0

    def __post_init__(self) -> None:
        for name in ("time_limit_s", "position_bin_m", "step_cost"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise FootstepInputError(name, "must be a positive finite number", value)
        w = self.weight
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(w) or w < 1.0:
            raise FootstepInputError("weight", "must be a finite number >= 1", w)
        m = self.max_expansions
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < 1:
            raise FootstepInputError("max_expansions", "must be a positive integer", m)


@dataclass(frozen=True, eq=False)
class FootstepPlan:
    """The planner's answer.

    Attributes:
        status: one of :data:`PLAN_STATUSES`.
        legs: ``(n,)`` int flight leg of each step (empty unless found).
        targets: ``(n, 3)`` footholds [m].
        stances: ``(n + 1, 4, 3)`` the stance before each step, then the final stance [m]
            (``(0, 4, 3)`` unless found).
        cost: total cost (``inf`` unless found).
        expansions: node expansions.
        generated: children pushed on the open list.
        planning_time_s: wall-clock time [s].
        info: search statistics (``nodes``, ``closed`` bins, ``open`` list size at the end).
    """

    status: str
    legs: np.ndarray
    targets: np.ndarray
    stances: np.ndarray
    cost: float
    expansions: int
    generated: int
    planning_time_s: float
    info: dict = field(default_factory=dict)

    @property
    def found(self) -> bool:
        return self.status == "found"

    @property
    def n_steps(self) -> int:
        return int(self.legs.shape[0])

    @property
    def in_place(self) -> np.ndarray:
        """``(n,)`` bool: steps that put the foot back where it was (stepped in place)."""
        if not self.found or self.n_steps == 0:
            return np.zeros(0, dtype=bool)
        before = self.stances[np.arange(self.n_steps), self.legs]
        return np.all(np.abs(before - self.targets) < 1e-12, axis=1)


def _as_stance(stance: Any) -> np.ndarray:
    s = np.array(stance, dtype=np.float64)
    if s.shape != (4, 3) or not np.all(np.isfinite(s)):
        raise FootstepInputError("start_stance", "must be 4 finite foot positions (4, 3) [m]", s.shape)
    return s


def plan_footsteps(model: FootstepModel, start_stance: Any, first_leg: int | Sequence[int],
                   config: FootstepPlannerConfig = FootstepPlannerConfig()) -> FootstepPlan:
    """Weighted A* from ``start_stance``; the first step moves ``first_leg`` and the flight legs
    then follow ``model.gait_order`` (thesis §3.4.1).

    ``first_leg`` may also be a sequence of legs: the search then starts from all of them at once
    (one root per leg, in the given order) and the plan begins with whichever leads to the
    cheapest plan found -- for a replan after a slip, when the gait's next leg may be stuck.

    Raises:
        FootstepInputError: a bad stance, leg or config, or a model answer of the wrong shape or
            with a negative / non-finite cost on a valid candidate.
    """
    t0 = time.perf_counter()
    if not isinstance(config, FootstepPlannerConfig):
        raise FootstepInputError("config", "must be a FootstepPlannerConfig", type(config).__name__)
    gait = tuple(int(i) for i in model.gait_order)
    if sorted(gait) != [0, 1, 2, 3]:
        raise FootstepInputError("model.gait_order", "must be a permutation of the legs 0-3", gait)
    firsts = (first_leg,) if isinstance(first_leg, (int, np.integer)) else tuple(first_leg) \
        if isinstance(first_leg, (tuple, list)) else (first_leg,)
    if not firsts or any(isinstance(f, bool) or not isinstance(f, (int, np.integer)) or int(f) not in gait
                         for f in firsts) or len(set(int(f) for f in firsts)) != len(firsts):
        raise FootstepInputError("first_leg", "must be a leg index 0-3 or a sequence of distinct ones", first_leg)
    start = _as_stance(start_stance)
    n_gait = len(gait)
    bin_m = float(config.position_bin_m)
    weight = float(config.weight)
    step_cost = float(config.step_cost)
    batch_h = getattr(model, "heuristics", None)

    def key_of(stance: np.ndarray, gait_index: int) -> bytes:
        return np.rint(stance / bin_m).astype(np.int64).tobytes() + bytes((gait_index,))

    # node table (Python lists: one append per child); nodes 0..len(firsts)-1 are the roots
    n_roots = len(firsts)
    stances: list[np.ndarray] = [start] * n_roots
    parents: list[int] = [-1] * n_roots
    gait_idx: list[int] = [gait.index(int(f)) for f in firsts]
    g_vals: list[float] = [0.0] * n_roots
    best_g: dict[bytes, float] = {key_of(start, gi): 0.0 for gi in gait_idx}
    closed: set[bytes] = set()
    h0 = float(model.heuristic(start))
    heap: list[tuple[float, int]] = [(weight * h0, i) for i in range(n_roots)]  # (f, node): insertion order
    heapq.heapify(heap)
    expansions = 0
    generated = 0
    goal = -1
    status = "no_plan"
    while heap:
        if time.perf_counter() - t0 > config.time_limit_s:
            status = "time_limit"
            break
        _, node = heapq.heappop(heap)
        s = stances[node]
        gi = gait_idx[node]
        key = key_of(s, gi)
        if key in closed:
            continue
        if model.at_goal(s):
            goal = node
            status = "found"
            break
        if expansions >= config.max_expansions:
            status = "expansion_limit"
            break
        closed.add(key)
        expansions += 1
        leg = gait[gi]
        targets, costs, valid = model.candidates(s, leg)
        targets = np.asarray(targets, dtype=np.float64)
        costs = np.asarray(costs, dtype=np.float64)
        valid = np.asarray(valid, dtype=bool)
        k = targets.shape[0] if targets.ndim == 2 else -1
        if targets.shape != (k, 3) or costs.shape != (k,) or valid.shape != (k,):
            raise FootstepInputError("model.candidates", "must return targets (K, 3), costs (K,), valid (K,)",
                                     (targets.shape, costs.shape, valid.shape))
        idx = np.flatnonzero(valid)
        if idx.size == 0:
            continue
        c = costs[idx]
        if not (np.all(np.isfinite(c)) and np.all(c >= 0.0)) or not np.all(np.isfinite(targets[idx])):
            raise FootstepInputError("model.candidates", "valid candidates need finite targets and costs >= 0",
                                     c.tolist())
        children = np.repeat(s[None], idx.size, axis=0)
        children[:, leg] = targets[idx]
        gj = (gi + 1) % n_gait
        g_child = g_vals[node] + step_cost + c
        if batch_h is not None:
            h = np.asarray(batch_h(children), dtype=np.float64).reshape(idx.size)
        else:
            h = np.array([float(model.heuristic(ch)) for ch in children])
        keys = np.rint(children / bin_m).astype(np.int64).reshape(idx.size, -1)
        tail = bytes((gj,))
        for j in range(idx.size):
            ck = keys[j].tobytes() + tail
            g = float(g_child[j])
            if ck in closed or g >= best_g.get(ck, math.inf):
                continue
            best_g[ck] = g
            stances.append(children[j])
            parents.append(node)
            gait_idx.append(gj)
            g_vals.append(g)
            heapq.heappush(heap, (g + weight * float(h[j]), len(stances) - 1))
            generated += 1
    elapsed = time.perf_counter() - t0
    info = {"nodes": len(stances), "closed": len(closed), "open": len(heap)}
    if goal < 0:
        return FootstepPlan(status=status, legs=np.zeros(0, dtype=np.int64), targets=np.zeros((0, 3)),
                            stances=np.zeros((0, 4, 3)), cost=math.inf, expansions=expansions,
                            generated=generated, planning_time_s=elapsed, info=info)
    chain = []
    n = goal
    while n >= 0:
        chain.append(n)
        n = parents[n]
    chain.reverse()
    path = np.stack([stances[i] for i in chain])
    legs = np.array([gait[gait_idx[i]] for i in chain[:-1]], dtype=np.int64)
    targets_out = path[1:][np.arange(len(legs)), legs] if len(legs) else np.zeros((0, 3))
    return FootstepPlan(status="found", legs=legs, targets=np.array(targets_out).reshape(-1, 3), stances=path,
                        cost=float(g_vals[goal]), expansions=expansions, generated=generated,
                        planning_time_s=elapsed, info=info)
