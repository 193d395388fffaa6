"""Dynamic programming on the maze (thesis §2.3, eqs. 2.1-2.2; docs/dp.md): multilinear
interpolation, value iteration and policy evaluation against a brute-force solver, the backup
counter, terminal rewards, greedy trials."""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planners.dp import (
    BackupCounter,
    GridValueFunction,
    PolicyTable,
    RegularGrid,
    action_values,
    corner_weights,
    greedy_policy,
    policy_evaluation,
    value_iteration,
)
from stack.errors import InvalidInputError
from stack.maze.dp import (
    DPGridConfig,
    DPRewardConfig,
    GridPolicy,
    MazeDPConfig,
    build_maze_dp,
    dp_actions,
    trial,
)
from stack.maze.physics import STATUS_GOAL, STATUS_HOLE, STATUS_RUNNING
from stack.maze.registry import load_registered

ROOT = Path(__file__).resolve().parents[1]


from _mazes import tiny_maze  # noqa: E402  (tests/ is on sys.path under pytest)


#: 7 x 5 x 3 x 3 = 315 nodes; a long step and a strong force so that successors move across
#: cells, hit the wall and fall into the hole or reach the goal within the step.
TINY_GRID = DPGridConfig(position_resolution_m=0.01, velocity_resolution_m_s=0.05)
TINY = MazeDPConfig(grid=TINY_GRID, dt_s=0.1, max_force_n=0.004, frac_dtype="float64")


@pytest.fixture(scope="module")
def tiny_dp():
    return build_maze_dp(tiny_maze(), TINY)


# ======================================================================= grid
def test_full_size_grid_has_nodes_at_both_ends_of_every_range():
    maze = load_registered("maze_a")
    grid = DPGridConfig().grid(maze)
    assert grid.counts == (97, 62, 9, 9)
    assert grid.n_nodes == 97 * 62 * 9 * 9 == 487_134
    axes = grid.axes()
    assert axes[0][0] == 0.0 and axes[0][-1] == maze.width_m
    assert axes[1][0] == 0.0 and axes[1][-1] == maze.height_m
    np.testing.assert_allclose(axes[2], np.linspace(-0.05, 0.05, 9), atol=1e-15)
    np.testing.assert_allclose(grid.spacing, [0.289 / 96, 0.184 / 61, 0.0125, 0.0125])
    assert DPGridConfig(x_range_m=(0.0064, 0.2826), y_range_m=(0.0064, 0.1776)).grid(maze).counts == (93, 58, 9, 9)


def test_grid_config_rejects_bad_values():
    with pytest.raises(InvalidInputError):
        DPGridConfig(position_resolution_m=0.0)
    with pytest.raises(InvalidInputError):
        DPGridConfig(velocity_range_m_s=(0.05, -0.05))
    with pytest.raises(InvalidInputError):
        MazeDPConfig(n_actions=16)


SMALL = RegularGrid(low=(0.1, -0.2, -0.05, 0.0), high=(0.4, 0.2, 0.05, 2.0), counts=(4, 3, 5, 3))


def test_interpolation_is_exact_at_every_node():
    rng = np.random.default_rng(0)
    values = rng.normal(size=SMALL.n_nodes) * 100
    np.testing.assert_array_equal(SMALL.interpolate(values, SMALL.nodes()), values)
    idx, w = SMALL.weights(SMALL.nodes())
    np.testing.assert_array_equal(np.sort(w, axis=1)[:, -1], 1.0)  # one node with weight 1


def test_interpolation_hand_computed_4d():
    grid = RegularGrid(low=(0.0, 1.0, -1.0, 10.0), high=(2.0, 3.0, 1.0, 14.0), counts=(2, 2, 2, 2))
    # Fractions (0.25, 0.5, 0.1, 0.8) inside the single cell.
    p = np.array([[0.5, 2.0, -0.8, 13.2]])
    corner_up = np.zeros(16)
    corner_up[-1] = 1.0  # only node (1, 1, 1, 1) is 1: the value is t0 t1 t2 t3
    assert grid.interpolate(corner_up, p)[0] == pytest.approx(0.25 * 0.5 * 0.1 * 0.8, abs=1e-15)
    # V = flat index = 8 i0 + 4 i1 + 2 i2 + i3: affine in the node indices.
    assert grid.interpolate(np.arange(16.0), p)[0] == pytest.approx(8 * 0.25 + 4 * 0.5 + 2 * 0.1 + 0.8, abs=1e-14)
    # A general hand-written 16-term sum.
    rng = np.random.default_rng(1)
    values = rng.normal(size=16)
    t = (0.25, 0.5, 0.1, 0.8)
    expected = 0.0
    for bits in itertools.product((0, 1), repeat=4):
        w = math.prod(tj if b else 1.0 - tj for b, tj in zip(bits, t))
        expected += w * values[np.ravel_multi_index(bits, (2, 2, 2, 2))]
    assert grid.interpolate(values, p)[0] == pytest.approx(expected, abs=1e-14)


def test_interpolation_is_linear_between_nodes():
    rng = np.random.default_rng(2)
    nodes = SMALL.nodes()
    coeff = np.array([3.0, -2.0, 50.0, 0.7])
    affine = nodes @ coeff + 5.0
    pts = rng.uniform(SMALL.low_array, SMALL.high_array, (500, 4))
    np.testing.assert_allclose(SMALL.interpolate(affine, pts), pts @ coeff + 5.0, atol=1e-12)
    # Multilinear functions are reproduced exactly too (products of distinct coordinates).
    multi = nodes[:, 0] * nodes[:, 1] * nodes[:, 2] * nodes[:, 3] + nodes[:, 0] * nodes[:, 3]
    np.testing.assert_allclose(SMALL.interpolate(multi, pts), pts[:, 0] * pts[:, 1] * pts[:, 2] * pts[:, 3]
                               + pts[:, 0] * pts[:, 3], atol=1e-12)
    # Along a segment between two neighbouring nodes: linear in the parameter.
    values = rng.normal(size=SMALL.n_nodes)
    a, b = nodes[SMALL.strides[0] + 7], nodes[SMALL.strides[0] + 7 + SMALL.strides[2]]
    lam = np.linspace(0, 1, 11)
    seg = SMALL.interpolate(values, a + lam[:, None] * (b - a))
    va, vb = values[SMALL.strides[0] + 7], values[SMALL.strides[0] + 7 + SMALL.strides[2]]
    np.testing.assert_allclose(seg, va + lam * (vb - va), atol=1e-12)


def test_weights_sum_to_one_and_clamp_at_the_edges():
    rng = np.random.default_rng(3)
    pts = rng.uniform(SMALL.low_array - 1.0, SMALL.high_array + 1.0, (1000, 4))
    idx, w = SMALL.weights(pts)
    assert idx.shape == (1000, 16) and (idx >= 0).all() and (idx < SMALL.n_nodes).all()
    assert (w >= 0).all()
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-14)
    values = rng.normal(size=SMALL.n_nodes)
    clamped = np.clip(pts, SMALL.low_array, SMALL.high_array)
    np.testing.assert_array_equal(SMALL.interpolate(values, pts), SMALL.interpolate(values, clamped))
    # The upper corner of the box is the last node exactly.
    assert SMALL.interpolate(values, SMALL.high_array + 5.0)[0] == values[-1]
    np.testing.assert_allclose(corner_weights(np.array([[0.3, 0.6]])), [[0.7 * 0.4, 0.3 * 0.4, 0.7 * 0.6, 0.3 * 0.6]])


class _Chain:
    """A generic 1-D model (no maze): x' = x + a, goal once x' >= 0.95."""

    def step_batch(self, states, actions, *, dt_s=None):
        from types import SimpleNamespace

        x = np.asarray(states, dtype=float) + np.broadcast_to(actions, np.shape(states))
        status = np.where(x[:, 0] >= 0.95, 1, 0).astype(np.int8)
        return SimpleNamespace(states=x, status=status, t_s=np.full(len(x), 1.0))


def test_generic_layer_on_a_one_dimensional_chain():
    from planners.dp import build_transitions

    grid = RegularGrid(low=(0.0,), high=(1.0,), counts=(11,))
    tr = build_transitions(_Chain(), grid, np.array([[-0.1], [0.1]]), dt_s=1.0, step_reward=-1.0,
                           terminal_rewards={1: 100.0})
    v, policy = value_iteration(tr, np.zeros(11), sweeps=20, return_policy=True)
    np.testing.assert_allclose(v[:10], 100.0 - (10 - np.arange(10)), rtol=0, atol=1e-12)
    assert v[10] == 99.0 and (policy == 1).all()
    np.testing.assert_allclose(value_iteration(tr, np.zeros(11), sweeps=20, backend="sparse"), v, atol=1e-12)
    np.testing.assert_allclose(policy_evaluation(tr, np.ones(11, dtype=int), np.zeros(11), sweeps=20), v, atol=1e-12)
    with pytest.raises(ValueError):
        build_transitions(_Chain(), grid, np.array([[0.1]]), dt_s=1.0, terminal_rewards={})


# ================================================================= brute force
def brute_interpolate(grid: RegularGrid, values: list[float], p) -> float:
    """Independent multilinear interpolation: plain loops over the 16 corners, clamping."""
    idx0, frac = [], []
    for j in range(4):
        lo, hi, n = grid.low[j], grid.high[j], grid.counts[j]
        h = (hi - lo) / (n - 1)
        u = min(max((p[j] - lo) / h, 0.0), n - 1.0)
        if abs(u - round(u)) < 1e-12:  # the same snapping of rounding noise as planners.dp
            u = float(round(u))
        i = min(int(math.floor(u)), n - 2)
        idx0.append(i)
        frac.append(u - i)
    total = 0.0
    for bits in itertools.product((0, 1), repeat=4):
        w = 1.0
        for b, t in zip(bits, frac):
            w *= t if b else 1.0 - t
        flat = np.ravel_multi_index(tuple(i + b for i, b in zip(idx0, bits)), grid.counts)
        total += w * values[flat]
    return total


def brute_successors(dp):
    """(state, action) -> (status, next state) with the model's single-step API."""
    nodes = dp.grid.nodes()
    out = {}
    for s in range(dp.n_states):
        for a in range(dp.n_actions):
            r = dp.model.step(nodes[s], dp.actions[a], dt_s=dp.config.dt_s)
            out[s, a] = (int(r.status), r.state.tolist())
    return out


def brute_q(dp, succ, values, s, a):
    rew = dp.config.rewards
    status, nxt = succ[s, a]
    if status == STATUS_GOAL:
        return rew.step_reward + rew.goal_reward
    if status == STATUS_HOLE:
        return rew.step_reward + rew.hole_reward
    return rew.step_reward + brute_interpolate(dp.grid, values, nxt)


def brute_value_iteration(dp, succ, sweeps):
    values = [0.0] * dp.n_states
    for _ in range(sweeps):
        values = [max(brute_q(dp, succ, values, s, a) for a in range(dp.n_actions)) for s in range(dp.n_states)]
    return np.array(values)


def brute_policy_evaluation(dp, succ, policy, sweeps):
    values = [0.0] * dp.n_states
    for _ in range(sweeps):
        values = [brute_q(dp, succ, values, s, int(policy[s])) for s in range(dp.n_states)]
    return np.array(values)


@pytest.fixture(scope="module")
def tiny_succ(tiny_dp):
    return brute_successors(tiny_dp)


def test_tiny_problem_exercises_every_kind_of_transition(tiny_dp):
    st = tiny_dp.transitions.status
    assert tiny_dp.grid.counts == (7, 5, 3, 3)
    assert (st == STATUS_RUNNING).any() and (st == STATUS_GOAL).any() and (st == STATUS_HOLE).any()


def test_value_iteration_matches_brute_force(tiny_dp, tiny_succ):
    sweeps = 12
    expected = brute_value_iteration(tiny_dp, tiny_succ, sweeps)
    assert expected.max() > 0  # the goal's value has spread
    for backend in ("fused", "sparse"):
        got = value_iteration(tiny_dp.transitions, np.zeros(tiny_dp.n_states), sweeps=sweeps, backend=backend)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    # Sweeps compose: 5 then 7 equals 12, and the input values are left alone.
    v5 = tiny_dp.value_iteration(sweeps=5)
    kept = v5.copy()
    for backend in ("fused", "sparse"):
        np.testing.assert_allclose(tiny_dp.value_iteration(v5, sweeps=7, backend=backend), expected, rtol=0, atol=1e-9)
        out = tiny_dp.value_iteration(v5, sweeps=0, backend=backend)
        assert out is not v5 and np.array_equal(out, v5)
        tiny_dp.policy_evaluation(np.zeros(tiny_dp.n_states, dtype=int), v5, sweeps=2, backend=backend)
    np.testing.assert_array_equal(v5, kept)


def test_policy_evaluation_matches_brute_force(tiny_dp, tiny_succ):
    rng = np.random.default_rng(4)
    policy = rng.integers(0, tiny_dp.n_actions, tiny_dp.n_states)
    expected = brute_policy_evaluation(tiny_dp, tiny_succ, policy, 9)
    for backend in ("fused", "sparse"):
        got = policy_evaluation(tiny_dp.transitions, policy, np.zeros(tiny_dp.n_states), sweeps=9, backend=backend)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    table = PolicyTable(tiny_dp.transitions, policy)
    np.testing.assert_allclose(policy_evaluation(tiny_dp.transitions, table, np.zeros(tiny_dp.n_states), sweeps=9),
                               expected, rtol=0, atol=1e-9)


def test_greedy_policy_and_action_values_match_brute_force(tiny_dp, tiny_succ):
    values = tiny_dp.value_iteration(sweeps=6)
    q = action_values(tiny_dp.transitions, values)
    bq = np.array([[brute_q(tiny_dp, tiny_succ, list(values), s, a) for a in range(tiny_dp.n_actions)]
                   for s in range(tiny_dp.n_states)])
    np.testing.assert_allclose(q, bq, rtol=0, atol=1e-9)
    policy, vmax = greedy_policy(tiny_dp.transitions, values)
    np.testing.assert_array_equal(vmax, q.max(axis=1))
    np.testing.assert_array_equal(policy, q.argmax(axis=1))
    v, pol = value_iteration(tiny_dp.transitions, values, sweeps=1, return_policy=True)
    np.testing.assert_array_equal(pol, policy)
    np.testing.assert_array_equal(v, vmax)


def test_policy_table_updates_in_place(tiny_dp):
    rng = np.random.default_rng(5)
    n, a = tiny_dp.n_states, tiny_dp.n_actions
    policy = rng.integers(0, a, n)
    table = PolicyTable(tiny_dp.transitions, policy)
    rows = rng.choice(n, 40, replace=False)
    new = rng.integers(0, a, 40)
    table.set_actions(rows, new)
    policy[rows] = new
    fresh = PolicyTable(tiny_dp.transitions, policy)
    np.testing.assert_array_equal(table.policy, policy)
    np.testing.assert_array_equal(table.base, fresh.base)
    np.testing.assert_array_equal(table.frac, fresh.frac)
    with pytest.raises(ValueError):
        table.set_actions([0], [a])


def test_float32_fractions_agree_with_float64(tiny_dp):
    t32 = tiny_dp.transitions.with_frac_dtype(np.float32)
    assert t32.frac.dtype == np.float32 and t32.nbytes < tiny_dp.transitions.nbytes
    v64 = value_iteration(tiny_dp.transitions, np.zeros(tiny_dp.n_states), sweeps=10)
    v32 = value_iteration(t32, np.zeros(tiny_dp.n_states), sweeps=10)
    np.testing.assert_allclose(v32, v64, rtol=0, atol=1e-3)


# ==================================================================== counter
def test_backup_counter(tiny_dp):
    n, a = tiny_dp.n_states, tiny_dp.n_actions
    c = BackupCounter()
    v = value_iteration(tiny_dp.transitions, np.zeros(n), sweeps=3, counter=c)
    assert c.count == n * a * 3
    policy = greedy_policy(tiny_dp.transitions, v)[0]  # extraction is not counted
    assert c.count == n * a * 3
    policy_evaluation(tiny_dp.transitions, policy, v, sweeps=4, counter=c)
    assert c.count == n * a * 3 + n * 4
    tiny_dp.policy_evaluation(policy, v, sweeps=2, counter=c, backend="sparse")
    assert c.count == n * a * 3 + n * 6
    action_values(tiny_dp.transitions, v, np.array([0, 5, 9]), counter=c)  # full backups, kept or not
    assert c.count == n * a * 3 + n * 6 + 3 * a
    assert c.add(10) == n * a * 3 + n * 6 + 3 * a + 10 and int(c) == c.count
    with pytest.raises(ValueError):
        c.add(-1)
    value_iteration(tiny_dp.transitions, v, sweeps=0, counter=c)
    assert c.count == n * a * 3 + n * 6 + 3 * a + 10
    c.reset()
    assert c.count == 0


# ==================================================================== rewards
def test_terminal_rewards_are_applied_without_bootstrapping():
    maze = tiny_maze()
    cfg = MazeDPConfig(grid=TINY_GRID, dt_s=0.1, max_force_n=0.004, frac_dtype="float64",
                       rewards=DPRewardConfig(step_reward=-2.0, goal_reward=500.0, hole_reward=-700.0))
    dp = build_maze_dp(maze, cfg)
    st = dp.transitions.status
    rewards = dp.transitions.rewards()
    np.testing.assert_array_equal(rewards[st == STATUS_GOAL], 498.0)
    np.testing.assert_array_equal(rewards[st == STATUS_HOLE], -702.0)
    np.testing.assert_array_equal(rewards[st == STATUS_RUNNING], -2.0)
    # Terminal transitions ignore the successor's value: huge values elsewhere do not leak in.
    v = np.full(dp.n_states, 1e6)
    q = action_values(dp.transitions, v)
    np.testing.assert_array_equal(q[st == STATUS_GOAL], 498.0)
    np.testing.assert_array_equal(q[st == STATUS_HOLE], -702.0)
    # Nodes inside the goal disc (every action terminal at t = 0) are worth the goal reward.
    nodes = dp.grid.nodes()
    in_goal = np.hypot(nodes[:, 0] - 0.05, nodes[:, 1] - 0.03) <= 0.008
    in_hole = np.hypot(nodes[:, 0] - 0.04, nodes[:, 1] - 0.01) <= 0.005
    assert in_goal.any() and in_hole.any()
    v1 = dp.value_iteration(sweeps=3)
    np.testing.assert_array_equal(v1[in_goal], 498.0)
    np.testing.assert_array_equal(v1[in_hole], -702.0)


def test_values_are_positive_next_to_the_goal():
    # No hole, no wall, 1/60 s steps, the thesis' forces: the values near the goal become positive
    # and decrease away from it.
    maze = tiny_maze(holes=(), walls=())
    cfg = MazeDPConfig(grid=DPGridConfig(position_resolution_m=0.005, velocity_resolution_m_s=0.025))
    dp = build_maze_dp(maze, cfg)
    v = dp.value_iteration(sweeps=60)
    nodes = dp.grid.nodes()
    d = np.hypot(nodes[:, 0] - 0.05, nodes[:, 1] - 0.03)
    rest = (nodes[:, 2] == 0) & (nodes[:, 3] == 0)
    near = (d > 0.008) & (d < 0.013)
    assert (v[near] > 0).all()
    # At rest: close to 1000 minus a handful of steps next to the goal, less farther away.
    assert ((v[near & rest] > 900) & (v[near & rest] < 1000)).all()
    assert v[(d > 0.04) & rest].max() < v[near & rest].min()
    assert v[in_goal := d <= 0.008].min() == 999.0 and in_goal.any()


# ===================================================================== actions
def test_action_sets():
    a9 = dp_actions(9)
    assert a9.shape == (9, 2) and set(np.unique(a9)) == {-0.001475, 0.0, 0.001475}
    np.testing.assert_array_equal(a9[4], [0.0, 0.0])
    a25 = dp_actions(25)
    assert a25.shape == (25, 2)
    np.testing.assert_allclose(np.unique(a25), [-0.001475, -0.0007375, 0.0, 0.0007375, 0.001475])
    np.testing.assert_array_equal(a25[12], [0.0, 0.0])
    dp = build_maze_dp(tiny_maze(), MazeDPConfig(grid=TINY_GRID, n_actions=25))
    assert dp.n_actions == 25 and dp.transitions.base.shape == (315, 25)


# ====================================================================== trials
def test_greedy_trial_reaches_the_goal_and_scores_it():
    maze = tiny_maze(holes=(), walls=())
    cfg = MazeDPConfig(grid=DPGridConfig(position_resolution_m=0.005, velocity_resolution_m_s=0.025))
    dp = build_maze_dp(maze, cfg)
    v = dp.value_iteration(sweeps=150)
    result = dp.trial(v, record=True)
    assert result.outcome == "goal" and result.solved
    assert result.reward == 1000.0 - result.steps
    assert result.states.shape == (result.steps + 1, 4) and result.actions.shape == (result.steps,)
    same = trial(maze, GridValueFunction(dp.grid, v), config=cfg)
    assert (same.reward, same.outcome, same.steps) == (result.reward, result.outcome, result.steps)
    np.testing.assert_array_equal(same.states[-1], result.states[-1])
    # The greedy policy on the nodes, applied at the nearest node, also works here.
    by_policy = dp.trial(policy=dp.greedy_policy(v))
    assert by_policy.outcome == "goal"
    assert np.abs(result.states[:, 2:]).max() <= 0.05  # clamped to the grid's velocity range
    # Cut trials score -1 per step.
    cut = trial(maze, GridPolicy(dp.grid, np.full(dp.n_states, 4)), config=cfg, max_steps=30)
    assert (cut.outcome, cut.reward, cut.steps) == ("timeout", -30.0, 30)


def test_trial_clamps_velocities_to_the_grid_range_unless_told_not_to():
    maze = tiny_maze(holes=(), walls=())
    cfg = MazeDPConfig(grid=TINY_GRID)
    push_x = GridPolicy(cfg.grid.grid(maze), np.full(315, 7))  # action 7 = levels (2, 1) = (+F, 0)
    free = trial(maze, push_x, config=cfg, max_steps=25, clamp_velocity=False, record=True)
    clamped = trial(maze, push_x, config=cfg, max_steps=25, record=True)
    assert free.outcome == clamped.outcome == "timeout"
    assert free.states[-1, 2] > 0.051 and np.isclose(clamped.states[-1, 2], 0.05)
    assert clamped.states[:, 2].max() <= 0.05


def test_trial_into_a_hole_scores_the_hole():
    maze = tiny_maze(walls=())
    cfg = MazeDPConfig(grid=TINY_GRID)
    dp = build_maze_dp(maze, cfg)
    # Push straight down (action 3 = levels (1, 0) = (0, -F)) from just above the hole.
    result = trial(maze, GridPolicy(dp.grid, np.full(dp.n_states, 3)), config=cfg,
                   start=np.array([0.04, 0.022, 0.0, -0.05]), max_steps=200)
    assert result.outcome == "hole"
    assert result.reward == -1000.0 - result.steps


# ===================================================================== script
def test_bench_dp_script_runs_small():
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "bench_dp.py"), "--position-resolution", "0.012",
         "--velocity-resolution", "0.025", "--sweeps", "3", "--bandwidth-mb", "16", "--no-sparse"],
        capture_output=True, text=True, cwd=ROOT, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "backups/s" in proc.stdout and "memory bandwidth" in proc.stdout
