"""Continuous-state A* (thesis §3.3.1): finds paths, refuses unreachable goals, pruning and the
action multiplier behave as described, deterministic, budgets and limits respected."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from planners.astar import AStarConfig, AStarPlanner, action_grid
from planners.model import STATUS_FAILED, STATUS_GOAL, STATUS_RUNNING
from planners.problem import PlanningProblem
from stack.maze import parse_maze, registry
from stack.maze.physics import STATUS_HOLE, MazeModel
from stack.maze.planning import MazeAStarConfig, maze_astar, maze_problem


def resimulate(maze, result):
    """Replay the plan's actions through the model; return the states and final status."""
    model = MazeModel(maze)
    s = result.states[0]
    out = [s]
    status = 0
    for a, t0, t1 in zip(result.actions, result.times[:-1], result.times[1:]):
        r = model.step(s, a, dt_s=1 / 30)
        assert r.status != STATUS_HOLE
        s = r.state
        out.append(s)
        status = r.status
        assert r.t_s == pytest.approx(t1 - t0, abs=1e-12)
    return np.array(out), status


@pytest.mark.parametrize("name", registry.registered_mazes())
@pytest.mark.parametrize("multiplier", [True, False])
def test_astar_finds_a_valid_path_on_every_registered_maze(name, multiplier):
    maze = registry.load_registered(name)
    planner = maze_astar(maze, MazeAStarConfig(search=AStarConfig(use_multiplier=multiplier)))
    result = planner.plan(maze_problem(maze), budget=50_000, time_limit_s=120)
    assert result.found and result.stop_reason == "solved"
    assert result.states.shape == (result.actions.shape[0] + 1, 4)
    assert result.times[0] == 0 and np.all(np.diff(result.times) > 0)
    assert np.all(np.diff(result.times)[:-1] == pytest.approx(1 / 30))
    # Actions come from the 25-action grid of §3.3.1.
    grid = action_grid(np.full(2, -0.007), np.full(2, 0.007), 5)
    assert all(any(np.allclose(a, g) for g in grid) for a in result.actions)
    states, status = resimulate(maze, result)
    np.testing.assert_array_equal(states, result.states)
    assert status == STATUS_GOAL
    d = np.hypot(*(result.states[-1, 0:2] - np.array(maze.goal.center_m)))
    assert d <= maze.goal.radius_m + 1e-9
    # LaValle pruning: no two expansions of distinct nodes in one bin.
    assert result.info["closed_bins"] == result.expansions - result.info["re_expansions"]


def test_multiplier_is_much_cheaper_on_maze_b():
    maze = registry.load_registered("maze_b")
    problem = maze_problem(maze)
    on = maze_astar(maze, MazeAStarConfig(search=AStarConfig(use_multiplier=True))).plan(problem, budget=50_000, time_limit_s=120)
    off = maze_astar(maze, MazeAStarConfig(search=AStarConfig(use_multiplier=False))).plan(problem, budget=50_000, time_limit_s=120)
    assert on.found and off.found
    assert on.expansions * 10 <= off.expansions
    # With the multiplier, runs of one repeated action grow (1, 2, 3, ... periods).
    runs = np.diff(np.flatnonzero(np.r_[True, np.any(np.diff(on.actions, axis=0) != 0, axis=1), True]))
    assert runs.max() >= 3


WALLED = parse_maze(
    {
        "format": "stack-maze/1",
        "name": "walled",
        "board": {"width": 0.12, "height": 0.08},
        "walls": [{"from": [0.07, 0.0], "to": [0.07, 0.08], "thickness": 0.004}],
        "holes": [],
        "start": [0.02, 0.04],
        "goal": {"center": [0.10, 0.04], "radius": 0.01},
    }
)


def test_unreachable_goal_is_refused_within_the_budget():
    result = maze_astar(WALLED).plan(maze_problem(WALLED), budget=3000, time_limit_s=60)
    assert not result.found
    assert result.stop_reason in ("budget", "exhausted")
    assert result.expansions <= 3000
    assert result.states.shape == (0, 4)


def test_budget_and_time_limit_stop_the_search():
    maze = registry.load_registered("maze_b")
    problem = maze_problem(maze)
    planner = maze_astar(maze, MazeAStarConfig(search=AStarConfig(use_multiplier=False)))
    r = planner.plan(problem, budget=10, time_limit_s=60)
    assert not r.found and r.stop_reason == "budget" and r.expansions == 10
    full = planner.plan(problem, budget=10_000_000, time_limit_s=600)
    assert full.found  # the whole search, for the number of expansions a plan needs
    # a limit far below the whole search's time on any machine (thousands of expansions; the
    # clock is read every AStarConfig.time_check_every = 64): cut early, as time_limit
    r = planner.plan(problem, budget=10_000_000, time_limit_s=0.001)
    assert not r.found and r.stop_reason == "time_limit" and r.plan_time_s < 5
    assert r.expansions < full.expansions / 4


def test_astar_is_deterministic():
    maze = registry.load_registered("maze_a")
    a = maze_astar(maze).plan(maze_problem(maze), budget=20_000, time_limit_s=60)
    b = maze_astar(maze).plan(maze_problem(maze), budget=20_000, time_limit_s=60)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.actions, b.actions)


# ----------------------------------------------- generic: the multiplier's halving rule
@dataclass
class _Step:
    states: np.ndarray
    status: np.ndarray
    t_s: np.ndarray


class CliffModel:
    """A 1-D double integrator along x (y, vy unused): running past x = 1 falls off a cliff;
    the goal disc is at x = 0.95. Long repeated actions overshoot, so the multiplier must halve."""

    def step_batch(self, states, actions, *, dt_s=None):
        dt = dt_s
        s = np.array(states, dtype=float)
        a = np.broadcast_to(actions, (s.shape[0], 2))
        s[:, 2] += a[:, 0] * dt
        s[:, 0] += s[:, 2] * dt
        status = np.full(s.shape[0], STATUS_RUNNING)
        status[np.abs(s[:, 0] - 0.95) <= 0.02] = STATUS_GOAL
        status[s[:, 0] > 1.0] = STATUS_FAILED
        return _Step(states=s, status=status, t_s=np.full(s.shape[0], dt))


def test_multiplier_halves_and_re_expands_when_no_successor_leads_on():
    problem = PlanningProblem(
        model=CliffModel(),
        start=np.array([0.0, 0.0, 0.0, 0.0]),
        goal_center=np.array([0.95, 0.0]),
        goal_radius=0.02,
        state_low=np.array([-2.0, -1.0, -5.0, -5.0]),
        state_high=np.array([2.0, 1.0, 5.0, 5.0]),
        action_low=np.array([-2.0, 0.0]),
        action_high=np.array([2.0, 0.0]),
        control_period_s=0.1,
    )
    planner = AStarPlanner(
        AStarConfig(levels_per_axis=3, travel_per_step_m=0.05, heuristic_inflation=3.0, bin_position_m=0.01,
                    bin_velocity_m_s=0.05, max_multiplier=64),
        goal_distance=lambda s: np.abs(0.95 - s[:, 0]),
    )
    result = planner.plan(problem, budget=5000, time_limit_s=30)
    assert result.found
    assert result.info["re_expansions"] >= 1
    assert result.states[-1, 0] == pytest.approx(0.95, abs=0.02)


class _StepOnly:
    """The maze model without its rollout_batch fast path."""

    def __init__(self, model):
        self.model = model

    def step_batch(self, states, actions, *, dt_s=None):
        return self.model.step_batch(states, actions, dt_s=dt_s)


def test_rollout_fast_path_gives_the_same_plan():
    maze = registry.load_registered("maze_b")
    planner = maze_astar(maze)
    fast = planner.plan(maze_problem(maze), budget=50_000, time_limit_s=60)
    slow = planner.plan(maze_problem(maze, model=_StepOnly(MazeModel(maze))), budget=50_000, time_limit_s=60)
    assert fast.found and slow.found and fast.expansions == slow.expansions
    np.testing.assert_array_equal(fast.states, slow.states)


def test_truncation_at_the_speed_bound_same_plan_on_both_paths_and_within_bounds():
    """With ``truncate_at_bounds`` a multiplied action is cut at its last period inside the state
    box; the step-by-step and rollout paths agree, and the plan respects the speed bound."""
    from planners.astar import AStarConfig
    from stack.maze.planning import MazeAStarConfig, MazePlanningConfig

    maze = registry.load_registered("maze_a")
    planning = MazePlanningConfig(max_speed_m_s=0.15)
    planner = maze_astar(maze, MazeAStarConfig(search=AStarConfig(truncate_at_bounds=True)))
    fast = planner.plan(maze_problem(maze, config=planning), budget=50_000, time_limit_s=60)
    slow = planner.plan(maze_problem(maze, model=_StepOnly(MazeModel(maze)), config=planning), budget=50_000,
                        time_limit_s=60)
    assert fast.found and slow.found and fast.expansions == slow.expansions
    np.testing.assert_array_equal(fast.states, slow.states)
    assert np.abs(fast.states[:, 2:4]).max() <= 0.15 + 1e-12
    plain = maze_astar(maze, MazeAStarConfig(search=AStarConfig(truncate_at_bounds=False))).plan(
        maze_problem(maze, config=planning), budget=50_000, time_limit_s=60)
    assert plain.found
    # cutting instead of discarding keeps more multiplied successors: fewer expansions
    assert fast.expansions < plain.expansions


# ------------------------------------------- the compiled search against a plain-Python reference
def _reference_plan(planner, problem, budget, bins=None):
    """The A* of thesis §3.3.1 in its plain-Python formulation (tuple bins in a set, ``heapq`` on
    ``(f, counter, node)``, one copied segment per child, numpy post-processing of each rollout):
    the implementation ``AStarPlanner`` had before its search moved into compiled kernels. Used
    to pin the compiled search's results (expansions, plans, statistics) for fixed queries.
    ``bins``: a subclass's binning function (default: the planner config's position/velocity bins)."""
    import heapq

    cfg = planner.config
    dt = problem.control_period_s
    actions = action_grid(problem.action_low, problem.action_high, cfg.levels_per_axis)
    n = actions.shape[0]
    lo, hi = problem.state_low, problem.state_high
    model = problem.model

    def heuristic(states):
        d = np.asarray(planner.goal_distance(states), dtype=np.float64)
        return cfg.heuristic_inflation * d / cfg.travel_per_step_m

    def base_bins(states):
        scaled = np.empty_like(states)
        scaled[:, 0:2] = states[:, 0:2] / cfg.bin_position_m
        scaled[:, 2:] = states[:, 2:] / cfg.bin_velocity_m_s
        return [tuple(row) for row in np.floor(scaled).astype(np.int64).tolist()]

    bins = bins if bins is not None else base_bins

    def expand_steps(state, m):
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
            nxt, st = result.states, np.asarray(result.status)
            out = ((nxt < lo) | (nxt > hi)).any(axis=1) & (st != STATUS_GOAL)
            if cfg.truncate_at_bounds and j > 0:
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
            step_cost = np.full(idx.size, cfg.step_cost)
            if planner.extra_cost is not None:
                step_cost = step_cost + np.asarray(planner.extra_cost(nxt), dtype=np.float64)
                st = np.where(np.isinf(step_cost) & (st != STATUS_GOAL), STATUS_FAILED, st)
            cost[idx] += step_cost
            status[idx] = st
            alive[idx] = st == 0
        return trail, n_steps, status, duration, cost

    def expand_rollout(state, m):
        trail, st_model, duration, n_steps = model.rollout_batch(np.repeat(state[None, :], n, axis=0), actions, m,
                                                                dt_s=dt)
        n_steps = np.asarray(n_steps, dtype=np.int64)
        status = np.asarray(st_model, dtype=np.int64).copy()
        valid = np.arange(m)[:, None] < n_steps[None, :]
        last = np.zeros((m, n), dtype=bool)
        last[n_steps - 1, np.arange(n)] = True
        goal_step = last & (status == STATUS_GOAL)[None, :]
        flat = trail.reshape(m * n, -1)
        bad = ((flat < lo) | (flat > hi)).any(axis=1).reshape(m, n)
        step_cost = np.full((m, n), cfg.step_cost)
        if planner.extra_cost is not None:
            extra = np.asarray(planner.extra_cost(flat), dtype=np.float64).reshape(m, n)
            step_cost = step_cost + extra
            bad |= np.isinf(extra)
        bad &= valid & ~goal_step
        if cfg.truncate_at_bounds:
            out = (((flat < lo) | (flat > hi)).any(axis=1).reshape(m, n)) & valid & ~goal_step
            first_out = np.where(out.any(axis=0), out.argmax(axis=0), m)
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

    expand = expand_rollout if hasattr(model, "rollout_batch") else expand_steps
    parent, action_of, segment = [-1], [-1], [problem.start[None, :].copy()]
    g_cost, mult, is_goal, seg_time = [0.0], [1], [False], [0.0]
    counter = 0
    queue = [(float(heuristic(problem.start[None, :])[0]), counter, 0)]
    closed = set()
    expansions = re_expansions = pruned = generated = 0
    stop_reason, goal_node = "exhausted", -1
    while queue:
        if expansions >= budget:
            stop_reason = "budget"
            break
        _, _, node = heapq.heappop(queue)
        if is_goal[node]:
            goal_node, stop_reason = node, "solved"
            break
        state = segment[node][-1]
        bin_key = bins(state[None, :])[0]
        if bin_key in closed:
            continue
        closed.add(bin_key)
        m = mult[node] if cfg.use_multiplier else 1
        while True:
            expansions += 1
            trail, n_steps, status, duration, cost = expand(state, m)
            generated += n
            ok = np.flatnonzero(status != STATUS_FAILED)
            leads_on = False
            if ok.size:
                ends = trail[n_steps[ok] - 1, ok, :]
                keys, heur = bins(ends), heuristic(ends)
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
                    counter += 1
                    heapq.heappush(queue, (g + (0.0 if goal else float(heur[j])), counter, child))
            if leads_on or m <= 1 or not cfg.use_multiplier or expansions >= budget:
                break
            m //= 2
            re_expansions += 1
    info = {"generated": generated, "pruned": pruned, "re_expansions": re_expansions, "closed_bins": len(closed),
            "nodes": len(parent), "use_multiplier": cfg.use_multiplier}
    if goal_node < 0:
        return dict(found=False, expansions=expansions, stop_reason=stop_reason, info=info)
    chain = []
    k = goal_node
    while k > 0:
        chain.append(k)
        k = parent[k]
    states, acts, times = [problem.start], [], [0.0]
    for k in reversed(chain):
        rows = segment[k]
        for j in range(rows.shape[0]):
            states.append(rows[j])
            acts.append(actions[action_of[k]])
            last = j == rows.shape[0] - 1
            times.append(times[-1] + (seg_time[k] - dt * (rows.shape[0] - 1) if last else dt))
    return dict(found=True, expansions=expansions, stop_reason="solved", info=info, states=np.array(states),
                actions=np.array(acts), times=np.array(times))


def _assert_same_as_reference(result, ref):
    assert result.found == ref["found"]
    assert result.expansions == ref["expansions"]
    assert result.stop_reason == ref["stop_reason"]
    assert result.info == ref["info"]
    if ref["found"]:
        np.testing.assert_array_equal(result.states, ref["states"])
        np.testing.assert_array_equal(result.actions, ref["actions"])
        np.testing.assert_array_equal(result.times, ref["times"])


class _Wrapped:
    """A field seen only as a callable (forces the planner's general path)."""

    def __init__(self, f):
        self.f = f

    def __call__(self, states):
        return self.f(states)


@pytest.mark.parametrize(
    "name, speed, weight, multiplier, inflation, along",
    [
        ("maze_a", 0.15, 4e-4, True, 2.0, None),  # the learning setups, from the maze start
        ("maze_b", 0.15, 1e-4, True, 2.0, None),
        ("maze_a", 0.3, 1e-4, True, 2.0, None),  # many re-expansions (halved multipliers)
        ("maze_b", 0.3, 1e-4, True, 2.0, None),
        ("maze_b", 0.3, 1e-4, True, 4.0, None),
        ("maze_b", 0.2, 1e-4, True, 1.5, 0.6),  # from a state along a first plan, weaker heuristics
        ("maze_a", 0.2, 1e-4, True, 1.0, 0.3),
        ("maze_b", 0.2, 1e-4, False, 1.5, 0.8),
    ],
)
def test_search_matches_the_plain_python_reference(name, speed, weight, multiplier, inflation, along):
    """The compiled search (fused rollout path, and the general path with the same fields as
    plain callables and a model without ``rollout_batch``) gives exactly the reference's
    expansions, statistics, states, actions and times."""
    from stack.maze.planning import MazePlanningConfig

    maze = registry.load_registered(name)
    planning = MazePlanningConfig(max_speed_m_s=speed)
    planner = maze_astar(maze, MazeAStarConfig(search=AStarConfig(use_multiplier=multiplier,
                                                                  heuristic_inflation=inflation),
                                               hole_cost_weight_m2=weight))
    start = None
    if along is not None:  # the state at that fraction of a default plan, slowed down
        first = maze_astar(maze).plan(maze_problem(maze, config=planning), budget=50_000, time_limit_s=60)
        start = first.states[int(along * (first.states.shape[0] - 1))].copy()
        start[2:4] *= 0.5
    problem = maze_problem(maze, start=start, config=planning)
    ref = _reference_plan(planner, problem, 50_000)
    assert ref["found"]
    fast = planner.plan(problem, budget=50_000, time_limit_s=120)
    _assert_same_as_reference(fast, ref)
    general = AStarPlanner(planner.config, goal_distance=_Wrapped(planner.goal_distance),
                           extra_cost=_Wrapped(planner.extra_cost))
    assert not general._fused_path(problem.model) and planner._fused_path(problem.model)
    _assert_same_as_reference(general.plan(problem, budget=50_000, time_limit_s=120), ref)
    if multiplier and speed == 0.3 and inflation == 2.0:  # the step-by-step model on both sides
        slow_problem = maze_problem(maze, start=start, config=planning, model=_StepOnly(MazeModel(maze)))
        _assert_same_as_reference(planner.plan(slow_problem, budget=50_000, time_limit_s=120),
                                  _reference_plan(planner, slow_problem, 50_000))


def test_unsolved_and_budget_runs_match_the_reference():
    planner = maze_astar(WALLED)
    problem = maze_problem(WALLED)
    for budget in (1, 7, 3000):
        _assert_same_as_reference(planner.plan(problem, budget=budget, time_limit_s=60),
                                  _reference_plan(planner, problem, budget))


def test_generic_model_matches_the_reference():
    """A non-maze model (no rollout_batch), a plain-function heuristic and no extra cost."""
    problem = PlanningProblem(
        model=CliffModel(), start=np.array([0.0, 0.0, 0.0, 0.0]), goal_center=np.array([0.95, 0.0]),
        goal_radius=0.02, state_low=np.array([-2.0, -1.0, -5.0, -5.0]), state_high=np.array([2.0, 1.0, 5.0, 5.0]),
        action_low=np.array([-2.0, 0.0]), action_high=np.array([2.0, 0.0]), control_period_s=0.1,
    )
    planner = AStarPlanner(
        AStarConfig(levels_per_axis=3, travel_per_step_m=0.05, heuristic_inflation=3.0, bin_position_m=0.01,
                    bin_velocity_m_s=0.05, max_multiplier=64),
        goal_distance=lambda s: np.abs(0.95 - s[:, 0]),
    )
    ref = _reference_plan(planner, problem, 5000)
    assert ref["found"] and ref["info"]["re_expansions"] >= 1
    _assert_same_as_reference(planner.plan(problem, budget=5000, time_limit_s=30), ref)


def test_a_subclass_with_its_own_bins_keeps_them():
    """A subclass overriding ``_bins`` (e.g. stack.maze.learned_model.ExtendedStateAStar) prunes
    with its own bins (the closed set then lives in Python), exactly as the reference does."""

    class CoarseBins(AStarPlanner):  # 1 cm, 1 cm/s
        def _bins(self, states):
            return [tuple(k) for k in np.floor(np.asarray(states) / 0.01).astype(np.int64).tolist()]

    class SameBins(AStarPlanner):  # the base bins, through the hook
        def _bins(self, states):
            return AStarPlanner._bins(self, states)

    maze = registry.load_registered("maze_b")
    base = maze_astar(maze)
    problem = maze_problem(maze)
    for cls in (CoarseBins, SameBins):
        planner = cls(base.config, goal_distance=base.goal_distance, extra_cost=base.extra_cost)
        ref = _reference_plan(planner, problem, 50_000, bins=planner._bins)
        assert ref["found"]
        _assert_same_as_reference(planner.plan(problem, budget=50_000, time_limit_s=60), ref)
    assert ref["info"] == _reference_plan(base, problem, 50_000)["info"]


def test_fused_expansion_kernel_equals_the_numpy_post_processing():
    """Per expansion, the fused kernel gives bit-for-bit the periods, status, duration and cost
    of ``_expand_rollout`` and the heuristic of ``_heuristic`` (random states, multipliers up to
    16, with and without the cut at the box, with a forbidden zone around the holes)."""
    from planners import astar as A
    from stack.maze.planning import MazePlanningConfig

    maze = registry.load_registered("maze_b")
    rng = np.random.default_rng(3)
    for keep_out, truncate in ((0.0, True), (0.004, True), (0.004, False)):
        planner = maze_astar(maze, MazeAStarConfig(search=AStarConfig(truncate_at_bounds=truncate),
                                                   hole_keep_out_m=keep_out))
        problem = maze_problem(maze, config=MazePlanningConfig(max_speed_m_s=0.2))
        actions = action_grid(problem.action_low, problem.action_high, 5)
        gd, ex = planner.goal_distance, planner.extra_cost
        n = actions.shape[0]
        for _ in range(60):
            m = int(rng.integers(1, 17))
            state = np.array([rng.uniform(0.01, maze.width_m - 0.01), rng.uniform(0.01, maze.height_m - 0.01),
                              *rng.uniform(-0.2, 0.2, 2)])
            trail, ns, st, dur, cost = planner._expand_rollout(problem.model, state, actions, m, 1 / 30,
                                                               problem.state_low, problem.state_high)
            tr, st_m, dur_m, steps_m = problem.model.rollout_batch(np.repeat(state[None], n, 0), actions, m,
                                                                   dt_s=1 / 30)
            out = [np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64), np.zeros(n), np.zeros(n), np.zeros(n)]
            A._post_rollout(tr, steps_m.astype(np.int64), st_m.astype(np.int8), dur_m, m, problem.state_low,
                            problem.state_high, 1.0, 1 / 30, truncate, True, ex.values, ex.resolution_m, 0.0, 0.0,
                            gd.values, gd.resolution_m, 0.0, 0.0, 2.0, 0.1 / 30, *out)
            np.testing.assert_array_equal(out[1], st)
            live = st != STATUS_FAILED
            np.testing.assert_array_equal(out[0][live], ns[live])
            np.testing.assert_array_equal(out[2][live], dur[live])
            np.testing.assert_array_equal(out[3][live], cost[live])
            run = live & (st != STATUS_GOAL)
            ends = trail[ns[run] - 1, np.flatnonzero(run)]
            np.testing.assert_array_equal(out[4][run], planner._heuristic(ends))


def test_grid_field_compiled_lookup_equals_numpy():
    from planners.grid_field import GridField

    rng = np.random.default_rng(0)
    for dtype in (np.float64, np.float32):
        field = GridField(values=rng.random((50, 40)).astype(dtype), resolution_m=0.002, origin_m=(0.001, -0.003))
        pts = rng.uniform(-0.02, 0.13, (20_000, 4))
        pts[:5000, 0] = np.arange(5000) * 0.001 - 1.0 + 0.001  # exact half-cell ties, far outside
        pts[5000:10000, 1] = rng.integers(-10, 100, 5000) * 0.001 - 0.003
        got = field(pts)
        assert got.dtype == dtype
        np.testing.assert_array_equal(got, field.lookup_numpy(pts))


def test_open_list_pops_in_heapq_order():
    import heapq

    from planners import astar as A

    rng = np.random.default_rng(1)
    f_values = rng.integers(0, 20, 3000).astype(float)  # many ties: broken by insertion order
    f_values[::7] = np.inf
    heap_f, heap_n = np.empty(3000), np.empty(3000, dtype=np.int64)
    size, ref, got = 0, [], []
    for i, f in enumerate(f_values):
        size = A._heap_push(heap_f, heap_n, size, f, i)
        heapq.heappush(ref, (f, i))
        if i % 3 == 2:
            node, size = A._heap_pop(heap_f, heap_n, size)
            got.append(node)
            ref_node = heapq.heappop(ref)[1]
            assert node == ref_node
    while size:
        node, size = A._heap_pop(heap_f, heap_n, size)
        assert node == heapq.heappop(ref)[1]
    assert not ref


def test_re_expansions_reuse_the_rollout_prefix():
    """A re-expansion with a halved multiplier takes its periods from the node's previous rollout
    (no new model call); the plan is the reference's (checked above for this query)."""
    from stack.maze.planning import MazePlanningConfig

    class Counting(MazeModel):
        calls = 0

        def rollout_batch(self, *args, **kw):
            Counting.calls += 1
            return super().rollout_batch(*args, **kw)

    maze = registry.load_registered("maze_b")
    problem = maze_problem(maze, config=MazePlanningConfig(max_speed_m_s=0.3), model=Counting(maze))
    result = maze_astar(maze).plan(problem, budget=50_000, time_limit_s=60)
    assert result.found and result.info["re_expansions"] > 10
    assert Counting.calls < result.expansions
    assert Counting.calls >= result.expansions - result.info["re_expansions"]
