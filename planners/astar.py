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

Implementation: the open list (a binary heap ordered by ``(f, node number)``, i.e. ties broken by
insertion order), the closed bins (an open-addressing table keyed by each bin's integer vector, so
no two bins can collide), the node table and the stored trajectory rows are numpy arrays that
compiled (numba) kernels update in place. With a model that has ``rollout_batch`` and
:class:`~planners.grid_field.GridField` heuristic and cost fields, one expansion is one model call
plus kernels that apply the state box, the extra cost, the cut at the box, the heuristic and the
pruning and queue the children; a re-expansion with a halved multiplier reuses the first periods of
the node's previous rollout instead of simulating them again. Other models, functions or
subclasses that override the binning or heuristic take a general path through the same search.
The results are those of the plain-Python formulation (``tests/test_astar.py`` runs one as a
reference: same expansions, same plans).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numba as nb
import numpy as np

from planners.grid_field import GridField, field_value
from planners.model import STATUS_FAILED, STATUS_GOAL, STATUS_RUNNING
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


# ----------------------------------------------------------------------------------------------
# Compiled search internals. The open list, the closed bins and the node store live in numpy arrays
# that the kernels below update in place; Python calls one kernel to pop a node, the model once per
# expansion, and one or two kernels to turn the rollout into children. The results are identical
# to the plain-Python search (tests/test_astar.py runs a reference implementation against it).

# node table columns (int64): parent, action index, multiplier, first row, rows, goal flag
_PARENT, _ACTION, _MULT, _ROW0, _NROWS, _GOAL = range(6)
# node table columns (float64): g, duration of the node's segment [s]
_G, _SEGT = range(2)
# counters (int64): nodes, stored rows, heap size, closed bins
_N_NODES, _N_ROWS, _HEAP_SIZE, _N_CLOSED = range(4)
# what _pop_node found
_POP_EMPTY, _POP_GOAL, _POP_EXPAND, _POP_CANDIDATE = range(4)

_FNV_OFFSET = np.uint64(14695981039346656037)
_FNV_PRIME = np.uint64(1099511628211)


@nb.njit(cache=True)
def _heap_push(heap_f, heap_n, size, f, node):
    """Push ``(f, node)`` on the binary min-heap ordered by ``(f, node)``; returns the new size.

    Nodes are numbered in insertion order, so ``node`` is the insertion counter that breaks ties
    exactly as ``heapq`` on ``(f, counter, node)`` tuples does."""
    pos = size
    while pos > 0:
        up = (pos - 1) >> 1
        uf = heap_f[up]
        un = heap_n[up]
        if f < uf or (f == uf and node < un):
            heap_f[pos] = uf
            heap_n[pos] = un
            pos = up
        else:
            break
    heap_f[pos] = f
    heap_n[pos] = node
    return size + 1


@nb.njit(cache=True)
def _heap_pop(heap_f, heap_n, size):
    """Remove the smallest ``(f, node)``; returns ``(node, new size)`` (``size`` must be > 0)."""
    top = heap_n[0]
    size -= 1
    if size > 0:
        f = heap_f[size]
        node = heap_n[size]
        pos = 0
        while True:
            c = 2 * pos + 1
            if c >= size:
                break
            r = c + 1
            if r < size and (heap_f[r] < heap_f[c] or (heap_f[r] == heap_f[c] and heap_n[r] < heap_n[c])):
                c = r
            if heap_f[c] < f or (heap_f[c] == f and heap_n[c] < node):
                heap_f[pos] = heap_f[c]
                heap_n[pos] = heap_n[c]
                pos = c
            else:
                break
        heap_f[pos] = f
        heap_n[pos] = node
    return top, size


@nb.njit(cache=True)
def _bin_key(state, scale, key):
    """The pruning bin of ``state``: ``floor(state / scale)`` per dimension (as :meth:`AStarPlanner._bins`)."""
    for k in range(state.shape[0]):
        key[k] = np.int64(np.floor(state[k] / scale[k]))


@nb.njit(cache=True)
def _closed_slot(keys, used, key):
    """Open-addressing lookup of the bin ``key`` (all its integers are compared: no collisions).
    Returns ``slot >= 0`` where it is stored, or ``-(free slot) - 1`` when it is not stored."""
    h = _FNV_OFFSET
    for k in range(key.shape[0]):
        h = (h ^ np.uint64(key[k])) * _FNV_PRIME
    h ^= h >> np.uint64(29)
    mask = np.uint64(used.shape[0] - 1)
    i = np.int64(h & mask)
    d = key.shape[0]
    while used[i]:
        same = True
        for k in range(d):
            if keys[i, k] != key[k]:
                same = False
                break
        if same:
            return i
        i = (i + 1) & (used.shape[0] - 1)
    return -i - 1


@nb.njit(cache=True)
def _closed_rehash(keys, used, new_keys, new_used):
    for i in range(used.shape[0]):
        if used[i]:
            slot = -_closed_slot(new_keys, new_used, keys[i]) - 1
            new_used[slot] = 1
            new_keys[slot] = keys[i]


@nb.njit(cache=True)
def _pop_node(heap_f, heap_n, meta, nodes_i, rows, closed_keys, closed_used, scale, key, use_closed, starts):
    """Pop nodes until one is a goal (``_POP_GOAL``) or its end state's bin is not closed yet (the
    bin is closed, ``_POP_EXPAND``); ``_POP_EMPTY`` when the open list runs out. Without
    ``use_closed`` every non-goal node is returned as ``_POP_CANDIDATE`` (the caller bins it).
    For a node to expand, every row of ``starts`` gets its end state."""
    while meta[_HEAP_SIZE] > 0:
        node, meta[_HEAP_SIZE] = _heap_pop(heap_f, heap_n, meta[_HEAP_SIZE])
        if nodes_i[node, _GOAL]:
            return _POP_GOAL, node
        state = rows[nodes_i[node, _ROW0] + nodes_i[node, _NROWS] - 1]
        if use_closed:
            _bin_key(state, scale, key)
            slot = _closed_slot(closed_keys, closed_used, key)
            if slot >= 0:
                continue  # another path already expanded this bin: truncate
            slot = -slot - 1
            closed_used[slot] = 1
            closed_keys[slot] = key
            meta[_N_CLOSED] += 1
        for i in range(starts.shape[0]):
            starts[i] = state
        return (_POP_EXPAND if use_closed else _POP_CANDIDATE), node
    return _POP_EMPTY, -1


@nb.njit(cache=True)
def _periods_last_dt(steps_m, status_m, duration_m, m, dt):
    """Whether a rollout of ``m`` periods agrees with "a period without an event lasts ``dt``":
    1 = its rows that ran all ``m`` periods report the duration ``dt + dt + ...`` (``m`` terms,
    the model's own summation order), 0 = no such row, -1 = a row contradicts it."""
    full = 0.0
    for _ in range(m):
        full += dt
    seen = 0
    for i in range(steps_m.shape[0]):
        if steps_m[i] == m and status_m[i] == STATUS_RUNNING:
            if duration_m[i] != full:
                return -1
            seen = 1
    return seen


@nb.njit(cache=True)
def _rollout_prefix(steps_m, status_m, duration_m, m, dt, steps, status, duration):
    """The result of a rollout of ``m`` periods derived from a longer one from the same state: a
    deterministic model's first ``m`` periods are the same, rows whose event came within them keep
    it, and a row still running after ``m`` periods gets ``m`` periods lasting ``dt + dt + ...``
    (valid when :func:`_periods_last_dt` holds for the model)."""
    part = 0.0
    for _ in range(m):
        part += dt
    for i in range(steps_m.shape[0]):
        if steps_m[i] > m:
            steps[i] = m
            status[i] = STATUS_RUNNING
            duration[i] = part
        else:
            steps[i] = steps_m[i]
            status[i] = status_m[i]
            duration[i] = duration_m[i]


@nb.njit(cache=True)
def _post_rollout(trail, steps_m, status_m, duration_m, m, lo, hi, step_cost, dt, truncate,
                  has_extra, ex_values, ex_res, ex_x0, ex_y0, gd_values, gd_res, gd_x0, gd_y0,
                  inflation, travel, n_steps, status, duration, cost, h):
    """:meth:`AStarPlanner._expand_rollout` plus the heuristic of the end states, fused, for grid
    fields (bit-identical: the same operations in the same order). Writes per action the periods
    kept, the status (the box, an infinite extra cost and the cut at the box applied), the
    duration, the summed step cost and, for children that are neither failed nor goals, the
    heuristic ``inflation * goal_distance / travel`` at the end state."""
    n = trail.shape[1]
    d = trail.shape[2]
    for i in range(n):
        ns = steps_m[i]
        st = np.int64(status_m[i])
        dur = duration_m[i]
        c = 0.0
        failed = False
        for k in range(ns):
            goal_step = k == ns - 1 and st == STATUS_GOAL
            out = False
            for j in range(d):
                v = trail[k, i, j]
                if v < lo[j] or v > hi[j]:
                    out = True
                    break
            sc = step_cost
            inf_extra = False
            if has_extra:
                ex = np.float64(field_value(ex_values, ex_res, ex_x0, ex_y0, trail[k, i, 0], trail[k, i, 1]))
                sc = step_cost + ex
                inf_extra = np.isinf(ex)
            if (out or inf_extra) and not goal_step:
                # the first bad period: cut here if it left the box after >= 1 period, else fail
                if truncate and out and k >= 1:
                    ns = k
                    st = STATUS_RUNNING
                    dur = k * dt
                else:
                    failed = True
                break
            c += sc
        n_steps[i] = ns
        duration[i] = dur
        cost[i] = c
        status[i] = STATUS_FAILED if failed else st
        h[i] = 0.0
        if not failed and st != STATUS_GOAL:
            g = np.float64(field_value(gd_values, gd_res, gd_x0, gd_y0, trail[ns - 1, i, 0], trail[ns - 1, i, 1]))
            h[i] = inflation * g / travel


@nb.njit(cache=True)
def _add_children(trail, n_steps, status, duration, cost, h, skip, node, m, max_multiplier,
                  nodes_i, nodes_f, rows, heap_f, heap_n, meta, closed_keys, closed_used, scale, key,
                  use_closed):
    """Store and queue the children of ``node`` (one per action that did not fail and whose end
    state's bin is not closed; goals are never pruned). Without ``use_closed`` the caller's
    ``skip`` mask says which children are pruned. Returns ``(leads_on, pruned)``."""
    pruned = 0
    leads_on = False
    g0 = nodes_f[node, _G]
    d = trail.shape[2]
    for i in range(trail.shape[1]):
        st = status[i]
        if st == STATUS_FAILED:
            continue
        goal = st == STATUS_GOAL
        ns = n_steps[i]
        if not goal:
            if use_closed:
                _bin_key(trail[ns - 1, i], scale, key)
                if _closed_slot(closed_keys, closed_used, key) >= 0:
                    pruned += 1
                    continue
            elif skip[i]:
                pruned += 1
                continue
        leads_on = True
        child = meta[_N_NODES]
        meta[_N_NODES] = child + 1
        r0 = meta[_N_ROWS]
        meta[_N_ROWS] = r0 + ns
        for k in range(ns):
            for j in range(d):
                rows[r0 + k, j] = trail[k, i, j]
        nodes_i[child, _PARENT] = node
        nodes_i[child, _ACTION] = i
        nodes_i[child, _MULT] = min(ns + 1 if ns < m else m + 1, max_multiplier)
        nodes_i[child, _ROW0] = r0
        nodes_i[child, _NROWS] = ns
        nodes_i[child, _GOAL] = 1 if goal else 0
        g = g0 + cost[i]
        nodes_f[child, _G] = g
        nodes_f[child, _SEGT] = duration[i]
        f = g + (0.0 if goal else h[i])
        meta[_HEAP_SIZE] = _heap_push(heap_f, heap_n, meta[_HEAP_SIZE], f, child)
    return leads_on, pruned


def _grown(array: np.ndarray, need: int) -> np.ndarray:
    """``array`` with room for at least ``need`` rows (doubling), its contents kept."""
    if need <= array.shape[0]:
        return array
    new = np.empty((max(need, 2 * array.shape[0]),) + array.shape[1:], dtype=array.dtype)
    new[: array.shape[0]] = array
    return new


class _SearchStore:
    """The node table, stored trajectory rows, open list and closed bins of one search."""

    def __init__(self, d: int, nodes: int = 1024, rows: int = 4096, closed: int = 1024) -> None:
        # (rows past the counters are never read before they are written)
        self.nodes_i = np.empty((nodes, 6), dtype=np.int64)
        self.nodes_f = np.empty((nodes, 2))
        self.rows = np.empty((rows, d))
        self.heap_f = np.empty(nodes)
        self.heap_n = np.empty(nodes, dtype=np.int64)
        self.meta = np.zeros(4, dtype=np.int64)
        self.closed_keys = np.empty((closed, d), dtype=np.int64)
        self.closed_used = np.zeros(closed, dtype=np.uint8)
        self.key = np.empty(d, dtype=np.int64)

    def reserve(self, nodes: int, rows: int) -> None:
        """Room for ``nodes`` more nodes with ``rows`` more stored rows."""
        need = int(self.meta[_N_NODES]) + nodes
        if need > self.nodes_i.shape[0]:
            self.nodes_i = _grown(self.nodes_i, need)
            self.nodes_f = _grown(self.nodes_f, need)
            self.heap_f = _grown(self.heap_f, need)
            self.heap_n = _grown(self.heap_n, need)
        self.rows = _grown(self.rows, int(self.meta[_N_ROWS]) + rows)

    def reserve_closed(self) -> None:
        """Keep the closed table at most half full (room for one more bin)."""
        if 2 * (int(self.meta[_N_CLOSED]) + 1) > self.closed_used.shape[0]:
            size = 2 * self.closed_used.shape[0]
            keys = np.empty((size, self.closed_keys.shape[1]), dtype=np.int64)
            used = np.zeros(size, dtype=np.uint8)
            _closed_rehash(self.closed_keys, self.closed_used, keys, used)
            self.closed_keys, self.closed_used = keys, used


class AStarPlanner(Planner):
    """Inflated-heuristic continuous-state A* (thesis §3.3.1).

    Args:
        config: search parameters.
        goal_distance: position-only distance to the goal [m] for states ``(N, d)``; ``inf`` for
            positions the grid search cannot connect to the goal.
        extra_cost: additional cost per control period evaluated at the state reached (e.g. the
            hole-proximity cost); ``inf`` forbids the state; ``None`` for none.

    Speed: with a model that has ``rollout_batch`` and both functions
    :class:`~planners.grid_field.GridField` instances (the maze), an expansion is one model call
    plus compiled kernels for the bounds, costs, heuristic, pruning bins and open list; any other
    model or functions (or a subclass overriding ``_bins``, ``_heuristic`` or ``_expand``) take
    the general path, which calls them from Python. Both give the same search.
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
        self._action_cache: tuple | None = None

    def _actions(self, problem: PlanningProblem) -> np.ndarray:
        """The action grid of ``problem`` (read-only; kept for the next query with the same box)."""
        key = (problem.action_low.tobytes(), problem.action_high.tobytes(), self.config.levels_per_axis)
        cache = getattr(self, "_action_cache", None)
        if cache is None or cache[0] != key:
            grid = action_grid(problem.action_low, problem.action_high, self.config.levels_per_axis)
            grid = np.ascontiguousarray(grid)
            grid.flags.writeable = False
            self._action_cache = (key, grid)
        return self._action_cache[1]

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

    def _fused_path(self, model) -> bool:
        """Whether expansions can run through the fused kernel (see the class docstring)."""
        cls = type(self)
        fields = [self.goal_distance] + ([] if self.extra_cost is None else [self.extra_cost])
        return (
            hasattr(model, "rollout_batch")
            and all(type(f) is GridField and np.ndim(f.values) == 2 for f in fields)
            and cls._expand is AStarPlanner._expand
            and cls._expand_rollout is AStarPlanner._expand_rollout
            and cls._heuristic is AStarPlanner._heuristic
        )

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
        dt = float(problem.control_period_s)
        actions = self._actions(problem)
        n_actions = actions.shape[0]
        lo, hi = problem.state_low, problem.state_high
        model = problem.model
        d = problem.state_dim
        fused = self._fused_path(model)
        use_closed = type(self)._bins is AStarPlanner._bins  # else: the subclass's bins, in Python
        closed_py: set = set()
        scale = np.empty(d)
        scale[0:2] = cfg.bin_position_m
        scale[2:] = cfg.bin_velocity_m_s
        use_mult = cfg.use_multiplier

        # Node 0 = the start; node k's segment = the states after each control period from its
        # parent (m rows, or fewer when the goal or the cut at the box ended it).
        store = _SearchStore(d)
        store.rows[0] = problem.start
        store.nodes_i[0] = (-1, -1, 1, 0, 1, 0)
        store.meta[_N_NODES] = 1
        store.meta[_N_ROWS] = 1
        h0 = float(self._heuristic(problem.start[None, :])[0])
        store.meta[_HEAP_SIZE] = _heap_push(store.heap_f, store.heap_n, 0, h0, 0)

        # per-expansion buffers
        starts = np.empty((n_actions, d))
        n_steps = np.zeros(n_actions, dtype=np.int64)
        status = np.zeros(n_actions, dtype=np.int64)
        duration = np.zeros(n_actions)
        cost = np.zeros(n_actions)
        h = np.zeros(n_actions)
        skip = np.zeros(n_actions, dtype=np.bool_)
        if fused:
            gd = self.goal_distance
            gd_args = (gd.values, float(gd.resolution_m), float(gd.origin_m[0]), float(gd.origin_m[1]))
            ex = self.extra_cost
            ex_args = ((ex.values, float(ex.resolution_m), float(ex.origin_m[0]), float(ex.origin_m[1]))
                       if ex is not None else (np.zeros((1, 1)), 1.0, 0.0, 0.0))
            # > 0: reuse rollout prefixes (a rollout confirmed that periods without an event last
            # dt); 0: not known yet (checked on each rollout); < 0: contradicted, never reuse
            periods_last_dt = 0
            steps_p = np.zeros(n_actions, dtype=np.int64)
            status_p = np.zeros(n_actions, dtype=np.int8)
            duration_p = np.zeros(n_actions)

        expansions = 0
        re_expansions = 0
        pruned = 0
        generated = 0
        stop_reason = "exhausted"
        goal_node = -1

        while True:
            if store.meta[_HEAP_SIZE] == 0:
                stop_reason = "exhausted"
                break
            if expansions >= budget:
                stop_reason = "budget"
                break
            if expansions % cfg.time_check_every == 0 and time.perf_counter() - t_start > time_limit_s:
                stop_reason = "time_limit"
                break
            store.reserve_closed()
            code, node = _pop_node(store.heap_f, store.heap_n, store.meta, store.nodes_i, store.rows,
                                   store.closed_keys, store.closed_used, scale, store.key, use_closed, starts)
            while code == _POP_CANDIDATE:  # a subclass's own bins: the closed set lives in Python
                bin_key = self._bins(starts[0:1])[0]
                if bin_key not in closed_py:
                    closed_py.add(bin_key)
                    code = _POP_EXPAND
                    break
                code, node = _pop_node(store.heap_f, store.heap_n, store.meta, store.nodes_i, store.rows,
                                       store.closed_keys, store.closed_used, scale, store.key, use_closed,
                                       starts)
            if code == _POP_EMPTY:
                stop_reason = "exhausted"
                break
            if code == _POP_GOAL:
                goal_node = int(node)
                stop_reason = "solved"
                break
            node = int(node)
            state = starts[0]  # (the node's end state)
            m = int(store.nodes_i[node, _MULT]) if use_mult else 1
            full = None  # this node's rollout: a re-expansion (m halved) reuses its first m periods
            while True:
                expansions += 1
                if fused:
                    if full is not None and periods_last_dt > 0:
                        trail = full[0]
                        _rollout_prefix(full[1], full[2], full[3], m, dt, steps_p, status_p, duration_p)
                        rollout = (steps_p, status_p, duration_p)
                    else:
                        # (a copy: the buffer must survive a model that writes into its input)
                        trail, st_model, dur_model, steps_model = model.rollout_batch(starts.copy(), actions, m,
                                                                                      dt_s=dt)
                        rollout = (np.asarray(steps_model), np.asarray(st_model), np.asarray(dur_model))
                        full = (trail, *rollout)
                        if periods_last_dt == 0:
                            periods_last_dt = _periods_last_dt(*rollout, m, dt)
                    _post_rollout(trail, *rollout, m, lo, hi, float(cfg.step_cost), dt,
                                  cfg.truncate_at_bounds, ex is not None, *ex_args, *gd_args,
                                  float(cfg.heuristic_inflation), float(cfg.travel_per_step_m),
                                  n_steps, status, duration, cost, h)
                else:
                    trail, ns_, st_, dur_, cost_ = self._expand(model, state, actions, m, dt, lo, hi)
                    n_steps[:], status[:], duration[:], cost[:] = ns_, st_, dur_, cost_
                    ok = np.flatnonzero(status != STATUS_FAILED)
                    if ok.size:
                        h[ok] = self._heuristic(trail[n_steps[ok] - 1, ok, :])
                if not use_closed:  # the subclass's bins decide which children are pruned
                    ok = np.flatnonzero(status != STATUS_FAILED)
                    if ok.size:
                        keys = self._bins(trail[n_steps[ok] - 1, ok, :])
                        for j, a_idx in enumerate(ok.tolist()):
                            skip[a_idx] = status[a_idx] != STATUS_GOAL and keys[j] in closed_py
                generated += n_actions
                store.reserve(n_actions, n_actions * m)
                leads_on, n_pruned = _add_children(
                    trail, n_steps, status, duration, cost, h, skip, node, m, cfg.max_multiplier,
                    store.nodes_i, store.nodes_f, store.rows, store.heap_f, store.heap_n, store.meta,
                    store.closed_keys, store.closed_used, scale, store.key, use_closed)
                pruned += n_pruned
                if leads_on or m <= 1 or not use_mult or expansions >= budget:
                    break
                m //= 2  # none of the successors leads on: halve the multiplier and re-expand
                re_expansions += 1

        plan_time = time.perf_counter() - t_start
        info = {
            "generated": generated,
            "pruned": pruned,
            "re_expansions": re_expansions,
            "closed_bins": int(store.meta[_N_CLOSED]) if use_closed else len(closed_py),
            "nodes": int(store.meta[_N_NODES]),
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
            n = int(store.nodes_i[n, _PARENT])
        chain = np.array(chain[::-1], dtype=np.int64)
        row0 = store.nodes_i[chain, _ROW0]
        k = store.nodes_i[chain, _NROWS]
        ends = np.cumsum(k)
        offsets = np.arange(int(ends[-1])) - np.repeat(ends - k, k)
        rows = store.rows[np.repeat(row0, k) + offsets]
        # each period lasts dt except the last of a segment, which gets the rest of its duration
        step_t = np.full(rows.shape[0], dt)
        step_t[ends - 1] = store.nodes_f[chain, _SEGT] - dt * (k - 1)
        return PlanResult(
            found=True,
            states=np.concatenate([problem.start[None, :], rows]),
            actions=actions[np.repeat(store.nodes_i[chain, _ACTION], k)],
            times=np.concatenate([[0.0], np.cumsum(step_t)]),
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
