"""Generalized policy iteration with informed-only policy updates (thesis §2.3.3), the goal-weight
flag, the computation measurement of §2.4 and the cache of solved mazes (docs/dp.md)."""

from __future__ import annotations

import itertools
import math
import zipfile
from types import SimpleNamespace

import numpy as np
import pytest

import stack.maze.dp_protocol as dp_protocol
from planners.dp import (
    BackupCounter,
    GeneralizedPolicyIteration,
    RegularGrid,
    action_values,
    build_transitions,
    generalized_policy_iteration,
    greedy_policy,
    informed_mask,
    policy_evaluation,
    successor_goal_weights,
    value_iteration,
    value_iteration_informed,
)
from stack.errors import InvalidInputError
from stack.maze.dp import DPGridConfig, MazeDPConfig, build_maze_dp
from stack.maze.dp_protocol import (
    CurvePoint,
    ProtocolConfig,
    cache_key,
    cache_path,
    run_protocol,
    solve_value_iteration,
)
from stack.maze.physics import STATUS_GOAL, STATUS_HOLE


# ============================================================ a generic 1-D chain
class _Chain:
    """x' = x + a on [0, 1]; the goal once x' >= 0.95 (status 1), a hole once x' < -0.01 (2)."""

    def step_batch(self, states, actions, *, dt_s=None):
        x = np.asarray(states, dtype=float) + np.broadcast_to(actions, np.shape(states))
        status = np.where(x[:, 0] >= 0.95, 1, np.where(x[:, 0] < -0.01, 2, 0)).astype(np.int8)
        return SimpleNamespace(states=x, status=status, t_s=np.full(len(x), 1.0))


CHAIN_GRID = RegularGrid(low=(0.0,), high=(1.0,), counts=(11,))  # nodes 0, 0.1, ..., 1.0


def chain(actions):
    return build_transitions(_Chain(), CHAIN_GRID, np.array(actions, dtype=float)[:, None], dt_s=1.0,
                             step_reward=-1.0, terminal_rewards={1: 100.0, 2: -100.0}, frac_dtype=np.float64)


def chain_successor(x: float, a: float) -> tuple[int, list[tuple[int, float]]]:
    """Hand model of the chain: (status, [(node, weight), ...])."""
    y = x + a
    if y >= 0.95:
        return 1, []
    if y < -0.01:
        return 2, []
    u = min(max(y / 0.1, 0.0), 10.0)
    if abs(u - round(u)) < 1e-9:
        return 0, [(int(round(u)), 1.0)]
    i = int(math.floor(u))
    return 0, [(i, 1.0 - (u - i)), (i + 1, u - i)]


def test_goal_weight_propagation_on_a_chain_by_hand():
    tr = chain([0.15, -0.15])  # right moves half-way between nodes, left too
    right = np.zeros(11, dtype=np.int32)
    # Always right: nodes 8, 9, 10 reach the goal in one step; node 7 lands at 0.85, half-way
    # between nodes 8 and 9; node i lands half-way between i + 1 and i + 2.
    g = [np.zeros(11)]
    for _ in range(4):
        gpi = GeneralizedPolicyIteration(tr, right, goal_weight=g[-1], rng=0, full_backup_fraction=0.0)
        gpi.run(1)
        g.append(gpi.goal_weight.copy())
    np.testing.assert_allclose(g[1], rtol=0, atol=1e-12, desired=[0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1])
    np.testing.assert_allclose(g[2], rtol=0, atol=1e-12, desired=[0, 0, 0, 0, 0, 0, 0.5, 1, 1, 1, 1])
    np.testing.assert_allclose(g[3], rtol=0, atol=1e-12, desired=[0, 0, 0, 0, 0.25, 0.75, 1, 1, 1, 1, 1])
    np.testing.assert_allclose(g[4], rtol=0, atol=1e-12, desired=[0, 0, 0.125, 0.5, 0.875, 1, 1, 1, 1, 1, 1])
    np.testing.assert_array_equal(informed_mask(g[3]) * 1, [0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1])
    np.testing.assert_array_equal(informed_mask(g[3], 0.2) * 1, [0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1])
    # Always left: nodes 0 and 1 fall into the hole (weight 0), the others inherit the zeros.
    left = np.ones(11, dtype=np.int32)
    gl = GeneralizedPolicyIteration(tr, left, goal_weight=np.ones(11), rng=0, full_backup_fraction=0.0)
    gl.run(1)
    np.testing.assert_array_equal(gl.goal_weight, [0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1])
    gl.run(1)
    np.testing.assert_allclose(gl.goal_weight, rtol=0, atol=1e-12, desired=[0, 0, 0, 0.5, 1, 1, 1, 1, 1, 1, 1])
    gl.run(30)
    np.testing.assert_array_equal(gl.goal_weight, np.zeros(11))
    # The per-transition helper: terminal goal 1, hole 0, interpolation in between.
    gw = successor_goal_weights(tr, g[3], np.array([9, 0, 3, 3]), np.array([0, 1, 0, 1]))
    np.testing.assert_allclose(gw, rtol=0, atol=1e-12, desired=[1.0, 0.0, 0.5 * 0.25 + 0.5 * 0.75, 0.5 * 0.0 + 0.5 * 0.0])


def brute_chain_informed_vi(tr_actions, sweeps):
    """Value iteration with goal weights by plain loops over the hand model."""
    v, g = [0.0] * 11, [0.0] * 11
    xs = [0.1 * i for i in range(11)]
    for _ in range(sweeps):
        nv, ng = [], []
        for i, x in enumerate(xs):
            best, best_g = -math.inf, 0.0
            for a in tr_actions:
                status, corners = chain_successor(x, a)
                if status == 1:
                    q, gq = -1.0 + 100.0, 1.0
                elif status == 2:
                    q, gq = -1.0 - 100.0, 0.0
                else:
                    q = -1.0 + sum(w * v[n] for n, w in corners)
                    gq = sum(w * g[n] for n, w in corners)
                if q > best:
                    best, best_g = q, gq
            nv.append(best)
            ng.append(best_g)
        v, g = nv, ng
    return np.array(v), np.array(g)


@pytest.mark.parametrize("acts", [[0.15, -0.15], [0.05, -0.1], [-0.3, 0.05, 0.25]])
def test_value_iteration_propagates_the_goal_weight_like_brute_force(acts):
    tr = chain(acts)
    for sweeps in (1, 3, 7, 40):
        v, g, policy = value_iteration_informed(tr, np.zeros(11), sweeps=sweeps)
        bv, bg = brute_chain_informed_vi(acts, sweeps)
        np.testing.assert_allclose(v, bv, rtol=0, atol=1e-12)
        np.testing.assert_allclose(g, bg, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(v, value_iteration(tr, np.zeros(11), sweeps=sweeps))
    # A successor half a cell away includes the state itself: a boolean "all corners informed" flag
    # would never turn on there, the goal weight converges to 1 geometrically.
    if acts[0] == 0.05:
        assert g[5] > 0.99 and (g < 1.0).any()


# ======================================================================== tiny maze
from _mazes import tiny_maze  # noqa: E402  (tests/ is on sys.path under pytest)


#: 7 x 5 x 3 x 3 = 315 nodes; long steps and strong forces so successors cross cells.
TINY = MazeDPConfig(grid=DPGridConfig(position_resolution_m=0.01, velocity_resolution_m_s=0.05), dt_s=0.1,
                    max_force_n=0.004, frac_dtype="float64")


@pytest.fixture(scope="module")
def tiny_dp():
    return build_maze_dp(tiny_maze(), TINY)


@pytest.fixture(scope="module")
def open_dp():
    """The tiny maze without hole or wall: every node can reach the goal."""
    return build_maze_dp(tiny_maze(holes=(), walls=()), TINY)


def brute_gpi(dp, policy, values, goal_weight, rng, fraction, threshold, sweeps):
    """Plain-loop GPI: explicit 16-corner stencils, the same random states (sorted draws)."""
    tr = dp.transitions
    n, n_act = dp.n_states, dp.n_actions
    rtab = tr.reward_table
    stencils = {a: tr.successor_weights(a) for a in range(n_act)}

    def q_and_g(v, g, s, a):
        running, idx, w = stencils[a]
        b = tr.base[s, a]
        if b < 0:
            return rtab[-b], (1.0 if -b == STATUS_GOAL else 0.0)
        return rtab[0] + float(np.dot(w[s], v[idx[s]])), float(np.dot(w[s], g[idx[s]]))

    pi, v, g = list(policy), np.array(values, float), np.array(goal_weight, float)
    m = max(1, round(fraction * n))
    changed = rejected = 0
    for _ in range(sweeps):
        nv, ng = np.empty(n), np.empty(n)
        for s in range(n):
            nv[s], ng[s] = q_and_g(v, g, s, pi[s])
        for s in np.sort(rng.choice(n, m, replace=False)):
            qs = [q_and_g(v, g, s, a) for a in range(n_act)]
            best = pi[s]
            for a in range(n_act):
                if qs[a][0] > qs[best][0]:
                    best = a
            if best == pi[s]:
                continue
            if qs[best][1] >= threshold:
                pi[s], nv[s], ng[s] = best, qs[best][0], qs[best][1]
                changed += 1
            else:
                rejected += 1
        v, g = nv, ng
    return v, np.array(pi), g, changed, rejected


def test_gpi_matches_a_brute_force_implementation(tiny_dp):
    rng = np.random.default_rng(7)
    n = tiny_dp.n_states
    policy = rng.integers(0, tiny_dp.n_actions, n)
    values = rng.normal(0, 50, n)
    g0 = rng.uniform(0, 1, n) * (rng.random(n) < 0.5)
    v, pi, g, stats = generalized_policy_iteration(tiny_dp.transitions, policy, values, sweeps=12,
                                                   rng=np.random.default_rng(3), full_backup_fraction=0.1,
                                                   goal_weight=g0)
    bv, bpi, bg, changed, rejected = brute_gpi(tiny_dp, policy, values, g0, np.random.default_rng(3), 0.1, 0.5, 12)
    np.testing.assert_allclose(v, bv, rtol=0, atol=1e-9)
    np.testing.assert_allclose(g, bg, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(pi, bpi)
    assert (stats.changed, stats.rejected) == (changed, rejected)
    assert changed > 0 and rejected > 0


def test_gpi_rejects_a_better_looking_action_into_an_uninformed_region():
    # Chain, always right (the goal); the left half holds huge uninformed values (a bait).
    tr = chain([0.1, -0.1])
    right = np.zeros(11, dtype=np.int32)
    bait = np.where(np.arange(11) <= 4, 1e4 + 100.0 * (5 - np.arange(11)), 0.0)  # rising to the left
    gpi = GeneralizedPolicyIteration(tr, right, bait, rng=0, full_backup_fraction=1.0)
    gpi.run(1)
    # Nodes 1..5 see -1 + 1e4 to their left: better looking but uninformed, so rejected.
    assert gpi.stats.rejected == 5 and gpi.stats.changed == 0
    np.testing.assert_array_equal(gpi.policy, right)
    gpi.run(30)
    np.testing.assert_array_equal(gpi.policy, right)
    np.testing.assert_allclose(gpi.values, 100.0 - (10 - np.arange(11)).clip(1, None), atol=1e-12)
    assert gpi.informed.all()
    # Control: the same bait marked as informed is taken (so the filter is what rejected it).
    fooled = GeneralizedPolicyIteration(tr, right, bait, np.where(bait > 0, 1.0, 0.0), rng=0,
                                        full_backup_fraction=1.0)
    fooled.run(1)
    assert fooled.stats.changed == 5 and (fooled.policy[1:6] == 1).all()


def test_gpi_never_switches_to_an_uninformed_successor_on_a_maze(tiny_dp):
    tr = tiny_dp.transitions
    n = tiny_dp.n_states
    rng = np.random.default_rng(11)
    nodes = tiny_dp.grid.nodes()
    values = np.where(nodes[:, 0] < 0.025, 5e3, 0.0)  # a bait on the left, uninformed
    gpi = GeneralizedPolicyIteration(tr, rng.integers(0, tiny_dp.n_actions, n), values, rng=5,
                                     full_backup_fraction=0.3)
    checked = 0
    for _ in range(25):
        old_pi, old_v, old_g = gpi.policy.copy(), gpi.values.copy(), gpi.goal_weight.copy()
        gpi.run(1)
        moved = np.flatnonzero(gpi.policy != old_pi)
        if moved.size:
            new = gpi.policy[moved]
            gw = successor_goal_weights(tr, old_g, moved, new)
            assert (gw >= 0.5).all()
            q = action_values(tr, old_v, moved)
            assert (q[np.arange(moved.size), new] > q[np.arange(moved.size), old_pi[moved]]).all()
            np.testing.assert_allclose(gpi.values[moved], q[np.arange(moved.size), new], atol=1e-9)
            checked += moved.size
    assert checked > 0 and gpi.stats.rejected > 0
    # Nodes inside the goal are informed, nodes inside the hole are not.
    d_goal = np.hypot(nodes[:, 0] - 0.05, nodes[:, 1] - 0.03)
    d_hole = np.hypot(nodes[:, 0] - 0.04, nodes[:, 1] - 0.01)
    assert (gpi.goal_weight[d_goal <= 0.008] == 1.0).all() and (gpi.goal_weight[d_hole <= 0.005] == 0.0).all()


def test_gpi_from_the_optimal_policy_stays_optimal(open_dp):
    tr = open_dp.transitions
    n = open_dp.n_states
    v_star, g_star, _ = value_iteration_informed(tr, np.zeros(n), sweeps=400)
    assert np.array_equal(value_iteration(tr, v_star, sweeps=1), v_star)  # converged
    assert informed_mask(g_star).all()
    pi_star, _ = greedy_policy(tr, v_star)
    # From zeros: the values become VI's and the policy stays greedy with respect to them.
    v, pi, g, stats = generalized_policy_iteration(tr, pi_star, sweeps=400, rng=1, full_backup_fraction=0.1)
    np.testing.assert_allclose(v, v_star, rtol=0, atol=1e-9)
    q = action_values(tr, v_star)
    np.testing.assert_allclose(q[np.arange(n), pi], q.max(axis=1), rtol=0, atol=1e-9)
    assert stats.full_backups > 0
    # Warm-started at the fixed point nothing moves.
    gpi = GeneralizedPolicyIteration(tr, pi_star, v_star, g_star, rng=2, full_backup_fraction=0.5)
    gpi.run(20)
    np.testing.assert_array_equal(gpi.policy, pi_star)
    np.testing.assert_allclose(gpi.values, v_star, rtol=0, atol=1e-12)
    assert gpi.stats.changed == 0


# ===================================================================== backup counts
def test_gpi_backup_counter_is_exact(tiny_dp):
    tr = tiny_dp.transitions
    n, a = tiny_dp.n_states, tiny_dp.n_actions
    rng = np.random.default_rng(0)
    policy = rng.integers(0, a, n)
    c = BackupCounter(17)
    gpi = GeneralizedPolicyIteration(tr, policy, rng=4, full_backup_fraction=0.05)
    m = round(0.05 * n)
    assert gpi.n_full_per_sweep == m == 16 and gpi.backups_per_sweep == n + m * a
    gpi.run(3, counter=c)
    gpi.run(0, counter=c)
    gpi.run(5, counter=c)
    assert c.count == 17 + 8 * (n + m * a)
    s = gpi.stats
    assert s.sweeps == 8 and s.full_backups == 8 * m
    assert s.changed + s.rejected + s.kept == s.full_backups and s.rejected > 0  # rejected ones counted too
    # No full backups: pure policy evaluation, N per sweep, same values as policy_evaluation.
    c0 = BackupCounter()
    v, _, _, _ = generalized_policy_iteration(tr, policy, sweeps=6, rng=0, full_backup_fraction=0.0, counter=c0)
    assert c0.count == 6 * n
    np.testing.assert_array_equal(v, policy_evaluation(tr, policy, np.zeros(n), sweeps=6))
    # A positive fraction below one state still does one full backup per sweep.
    assert GeneralizedPolicyIteration(tr, policy, rng=0, full_backup_fraction=1e-9).n_full_per_sweep == 1
    c1 = BackupCounter()
    value_iteration_informed(tr, np.zeros(n), sweeps=4, counter=c1)
    assert c1.count == 4 * n * a


def test_gpi_arguments_are_checked(tiny_dp):
    tr = tiny_dp.transitions
    pi = np.zeros(tiny_dp.n_states, dtype=int)
    with pytest.raises(ValueError):
        GeneralizedPolicyIteration(tr, pi, rng=None)  # no global RNG
    with pytest.raises(ValueError):
        GeneralizedPolicyIteration(tr, pi, rng=0, full_backup_fraction=1.5)
    with pytest.raises(ValueError):
        GeneralizedPolicyIteration(tr, pi, rng=0, informed_threshold=0.0)
    with pytest.raises(ValueError):
        GeneralizedPolicyIteration(tr, pi, rng=0, goal_weight=np.full(tiny_dp.n_states, 2.0))
    with pytest.raises(InvalidInputError):
        tiny_dp.gpi(np.full(tiny_dp.n_states, 9), rng=0)
    with pytest.raises(InvalidInputError):
        tiny_dp.gpi(pi, rng=0, full_backup_fraction=-0.1)
    with pytest.raises(InvalidInputError):
        tiny_dp.gpi(pi, rng=None)
    # The same seed gives the same run.
    a = tiny_dp.gpi(pi, rng=np.random.default_rng(5), full_backup_fraction=0.2)
    b = tiny_dp.gpi(pi, rng=5, full_backup_fraction=0.2)
    a.run(10)
    b.run(10)
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.policy, b.policy)


# ========================================================================== protocol
def test_protocol_schedule_defaults():
    cfg = ProtocolConfig()
    assert (cfg.initial_sweeps, cfg.sweeps_between_trials, cfg.max_sweeps, cfg.trial_max_steps) == (200, 50, 1000, 2100)
    assert cfg.trial_points() == list(range(200, 1001, 50)) and len(cfg.trial_points()) == 17
    assert cfg.full_backup_fraction == 0.005 and cfg.seed == 0
    with pytest.raises(InvalidInputError):
        ProtocolConfig(max_sweeps=100)
    with pytest.raises(InvalidInputError):
        ProtocolConfig(sweeps_between_trials=0)
    with pytest.raises(InvalidInputError):
        ProtocolConfig(gpi_trial="lookahead")


def test_protocol_value_iteration_on_the_default_schedule(tiny_dp):
    n, a = tiny_dp.n_states, tiny_dp.n_actions
    r = run_protocol(tiny_dp, "vi")
    assert [p.sweeps for p in r.curve] == list(range(200, 1001, 50))
    assert [p.backups for p in r.curve] == [n * a * k for k in range(200, 1001, 50)]
    assert all(isinstance(p, CurvePoint) and len(p) == 3 for p in r.curve)
    assert r.solved and r.sweeps_to_solve == 200 and r.backups_to_solve == n * a * 200
    assert r.trial_outcome == "goal" and r.trial_reward == 1000 - r.trial_steps == r.curve[0].trial_reward
    assert r.total_backups == n * a * 1000 and r.total_sweeps == 1000
    np.testing.assert_array_equal(r.values, tiny_dp.value_iteration(sweeps=1000))
    short = run_protocol(tiny_dp, "vi", config=ProtocolConfig(stop_when_solved=True))
    assert len(short.curve) == 1 and short.backups_to_solve == r.backups_to_solve


def test_protocol_backups_to_solve_is_the_count_at_the_first_successful_trial(tiny_dp):
    n, a = tiny_dp.n_states, tiny_dp.n_actions
    cfg = ProtocolConfig(initial_sweeps=1, sweeps_between_trials=1, max_sweeps=12, trial_max_steps=300)
    r = run_protocol(tiny_dp, "vi", config=cfg)
    assert [p.sweeps for p in r.curve] == list(range(1, 13))
    goal = [p.trial_reward > 0 for p in r.curve]  # a goal scores 1000 - steps > 0, others < 0
    first = goal.index(True)
    assert first > 0, "the early trials should fail on this maze"
    assert r.solved and r.sweeps_to_solve == r.curve[first].sweeps == first + 1
    assert r.backups_to_solve == r.curve[first].backups == n * a * (first + 1)
    # The same trial points with GPI: N + m A backups per sweep.
    pi = tiny_dp.greedy_policy(tiny_dp.value_iteration(sweeps=40))
    g = run_protocol(tiny_dp, "gpi", initial_policy=pi, config=cfg)
    per = n + round(0.005 * n) * a
    assert [p.backups for p in g.curve] == [per * k for k in range(1, 13)]
    assert g.solved and g.backups_to_solve == g.curve[g.sweeps_to_solve - 1].backups
    assert g.policy is not None and g.gpi_stats.sweeps == 12
    assert r.summary()["backups_to_solve"] == r.backups_to_solve
    with pytest.raises(InvalidInputError):
        run_protocol(tiny_dp, "gpi", config=cfg)  # no initial policy
    with pytest.raises(InvalidInputError):
        run_protocol(tiny_dp, "pi", config=cfg)


def test_protocol_reports_an_unsolved_maze(tiny_dp):
    cfg = ProtocolConfig(initial_sweeps=0, sweeps_between_trials=1, max_sweeps=2, trial_max_steps=50)
    r = run_protocol(tiny_dp, "vi", config=cfg)
    assert not r.solved and r.backups_to_solve is None and r.sweeps_to_solve is None
    assert [p.sweeps for p in r.curve] == [0, 1, 2] and r.curve[0].backups == 0
    assert r.trial_reward == r.curve[-1].trial_reward < 0


# ============================================================================= cache
def test_cache_round_trip(tmp_path):
    maze = tiny_maze()
    first = solve_value_iteration(maze, dp_config=TINY, sweeps=60, cache_dir=tmp_path)
    assert not first.from_cache and first.path == cache_path(tmp_path, maze, TINY, sweeps=60) and first.path.exists()
    assert first.solved and first.values.shape == first.policy.shape == (315,)
    second = solve_value_iteration(maze, dp_config=TINY, sweeps=60, cache_dir=tmp_path)
    assert second.from_cache
    for name in ("values", "policy", "goal_weight"):
        np.testing.assert_array_equal(getattr(second, name), getattr(first, name))
    assert (second.trial_reward, second.trial_outcome, second.trial_steps) == (
        first.trial_reward, first.trial_outcome, first.trial_steps)
    dp = build_maze_dp(maze, TINY)
    np.testing.assert_array_equal(first.values, dp.value_iteration(sweeps=60))
    np.testing.assert_array_equal(first.policy, dp.greedy_policy(first.values))
    # Other sweeps, another config or another maze: another file.
    assert cache_path(tmp_path, maze, TINY, sweeps=61) != first.path
    other_cfg = MazeDPConfig(grid=TINY.grid, dt_s=0.1, max_force_n=0.003, frac_dtype="float64")
    assert cache_path(tmp_path, maze, other_cfg, sweeps=60) != first.path
    assert cache_path(tmp_path, tiny_maze(holes=()), TINY, sweeps=60) != first.path
    assert '"sweeps":60' in cache_key(maze, TINY, sweeps=60)
    assert [p.name for p in tmp_path.iterdir()] == [first.path.name]  # no temporary left


def _corrupt_variants(path):
    good = path.read_bytes()
    yield "truncated", good[: len(good) // 2]
    yield "garbage", b"not a zip file at all"
    flipped = bytearray(good)
    flipped[len(good) // 2] ^= 0xFF
    yield "bit flip", bytes(flipped)
    yield "empty", b""


def test_corrupt_cache_files_are_recomputed_or_refused(tmp_path):
    maze = tiny_maze()
    ref = solve_value_iteration(maze, dp_config=TINY, sweeps=30, cache_dir=tmp_path)
    good = ref.path.read_bytes()
    for name, data in _corrupt_variants(ref.path):
        ref.path.write_bytes(data)
        with pytest.raises(InvalidInputError) as err:
            solve_value_iteration(maze, dp_config=TINY, sweeps=30, cache_dir=tmp_path, on_corrupt="raise")
        assert err.value.field == "cache_file" and "corrupt" in err.value.reason, name
        again = solve_value_iteration(maze, dp_config=TINY, sweeps=30, cache_dir=tmp_path)
        assert not again.from_cache, name
        np.testing.assert_array_equal(again.values, ref.values)
        assert solve_value_iteration(maze, dp_config=TINY, sweeps=30, cache_dir=tmp_path).from_cache, name
    # A valid file of another key (e.g. copied over) is not taken for this one.
    other = solve_value_iteration(maze, dp_config=TINY, sweeps=31, cache_dir=tmp_path)
    ref.path.write_bytes(other.path.read_bytes())
    with pytest.raises(InvalidInputError):
        solve_value_iteration(maze, dp_config=TINY, sweeps=30, cache_dir=tmp_path, on_corrupt="raise")
    # Same arrays, tampered values: the checksum catches what the zip CRC of a rewritten file does not.
    ref.path.write_bytes(good)
    with np.load(ref.path) as z:
        entries = {k: z[k] for k in z.files}
    entries["values"] = entries["values"] + 1.0
    with open(ref.path, "wb") as f:
        np.savez(f, **entries)
    with pytest.raises(InvalidInputError):
        solve_value_iteration(maze, dp_config=TINY, sweeps=30, cache_dir=tmp_path, on_corrupt="raise")


def test_cache_writes_are_atomic(tmp_path, monkeypatch):
    maze = tiny_maze()
    ref = solve_value_iteration(maze, dp_config=TINY, sweeps=20, cache_dir=tmp_path)
    good = ref.path.read_bytes()
    ref.path.write_bytes(b"broken")

    def crash(file, **arrays):  # the process dies half-way through writing the new file
        file.write(b"PK\x03\x04 partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(dp_protocol.np, "savez", crash)
    with pytest.raises(KeyboardInterrupt):
        solve_value_iteration(maze, dp_config=TINY, sweeps=20, cache_dir=tmp_path)
    assert ref.path.read_bytes() == b"broken"  # the old file untouched, never a half-written one
    assert [p.name for p in tmp_path.iterdir()] == [ref.path.name]  # the temporary is removed
    monkeypatch.undo()
    fixed = solve_value_iteration(maze, dp_config=TINY, sweeps=20, cache_dir=tmp_path)
    assert not fixed.from_cache and ref.path.read_bytes() != b"broken"
    np.testing.assert_array_equal(fixed.values, ref.values)
    assert len(good) > 0 and zipfile.is_zipfile(ref.path)
