"""The trajectory-library lookup (thesis §3.3.1): exact penalised nearest neighbour, the library of
state-action pairs, segment discounts, and the library policy on the analytic plant."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from stack.errors import InvalidInputError
from stack.library import (
    IndexConfig,
    LibraryConfig,
    LibraryPolicy,
    NearestIndex,
    TrajectoryLibrary,
    weighted_distances,
)
from stack.maze.model_plant import ModelPlant
from stack.maze.plant import MazeObservation, Outcome
from stack.maze.registry import load_registered
from stack.maze.rollout import constant_force_policy, run_episode
from stack.maze.trace import Trace

W4 = np.array([100.0, 100.0, 10.0, 10.0])


def brute(x: np.ndarray, points: np.ndarray, weights: np.ndarray, penalties: np.ndarray) -> tuple[int, float]:
    """Reference: argmin of the effective distance, lowest id on ties (np.argmin = first)."""
    eff = weighted_distances(x, points, weights) + penalties
    i = int(np.argmin(eff))
    return i, float(eff[i])


def check_all(index: NearestIndex, points: np.ndarray, weights: np.ndarray, penalties: np.ndarray, queries: np.ndarray) -> None:
    ids, dists = index.query_batch(queries)
    for q, bid, bd in zip(queries, ids, dists):
        ref = brute(q, points, weights, penalties)
        assert index.query(q) == ref
        assert (int(bid), float(bd)) == ref


# ============================================================================ NearestIndex


@pytest.mark.parametrize("seed", range(6))
def test_random_data_with_penalties_matches_brute_force_exactly(seed):
    rng = np.random.default_rng(seed)
    dim = int(rng.integers(1, 6))
    w = rng.uniform(0.1, 10.0, dim)
    index = NearestIndex(dim, w, config=IndexConfig(leaf_size=int(rng.integers(1, 10))))
    chunks = [rng.normal(0.0, 1.0, (int(rng.integers(1, 400)), dim)) for _ in range(int(rng.integers(1, 6)))]
    for c in chunks:
        index.add(c)
    P = np.concatenate(chunks)
    pen = np.where(rng.random(len(P)) < 0.4, rng.uniform(0.0, 1.5, len(P)), 0.0)
    index.set_penalty(np.arange(len(P)), pen)
    Q = np.vstack([rng.normal(0.0, 1.5, (150, dim)), P[rng.integers(len(P), size=50)]])
    check_all(index, P, w, pen, Q)
    np.testing.assert_array_equal(index.penalties(), pen)
    np.testing.assert_array_equal(index.points(), P)


def test_duplicates_and_ties_go_to_the_lowest_id():
    index = NearestIndex(2, [1.0, 1.0])
    P = np.array([[1.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [2.0, 0.0], [0.0, 0.0]] * 20)
    index.add(P)
    assert index.query([0.0, 0.0]) == (1, 0.0)
    assert index.query([1.0, 0.0]) == (0, 0.0)
    assert index.query([0.5, 0.0]) == (0, 0.5)  # (1, 0) and (0, 0) are equally far: id 0 < id 1
    # Penalised ties: point 1 at distance 0 with penalty 1 ties with point 0 at distance 1.
    zeros = np.flatnonzero((P == 0.0).all(axis=1))
    index.set_penalty(zeros, 1.0)
    pen = np.zeros(len(P))
    pen[zeros] = 1.0
    assert index.query([0.0, 0.0]) == (0, 1.0)
    check_all(index, P, np.ones(2), pen, np.array([[0.0, 0.0], [0.5, 0.0], [-0.5, 0.0]]))
    index.set_penalty(np.arange(len(P)), 0.0)
    pen[:] = 0.0
    index.set_penalty(np.arange(6, len(P)), 0.25)  # later duplicates handicapped; earliest win
    pen[6:] = 0.25
    check_all(index, P, np.ones(2), pen, np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.0], [2.0, 0.0], [9.0, 9.0]]))


def test_all_points_identical():
    index = NearestIndex(4, W4, config=IndexConfig(leaf_size=2))
    index.add(np.tile([0.1, 0.1, 0.0, 0.0], (500, 1)))
    assert index.query([0.1, 0.1, 0.0, 0.0]) == (0, 0.0)
    index.add_penalty(np.arange(10), 0.1)
    assert index.query([0.1, 0.1, 0.0, 0.0]) == (10, 0.0)
    i, d = index.query([0.2, 0.1, 0.0, 0.0])
    assert i == 10 and d == pytest.approx(10.0)


def test_one_point_and_far_queries():
    index = NearestIndex(3, [1.0, 2.0, 3.0])
    index.add([1.0, 2.0, 3.0])
    assert index.query([1.0, 2.0, 3.0]) == (0, 0.0)
    far = np.array([1e9, -1e9, 1e9])
    assert index.query(far) == (0, weighted_distances(far, np.array([[1.0, 2.0, 3.0]]), np.array([1.0, 2.0, 3.0]))[0])
    index.set_penalty(0, 2.5)
    assert index.query([1.0, 2.0, 3.0]) == (0, 2.5)
    rng = np.random.default_rng(1)
    P = rng.uniform(0.0, 1.0, (3000, 3))
    index2 = NearestIndex(3, [1.0, 2.0, 3.0])
    index2.add(P)
    far = np.array([[1e6, 1e6, 1e6], [-1e6, 0.5, 0.5], [0.5, 1e8, -1e8], [1e150, 0.0, 0.0]])
    check_all(index2, P, np.array([1.0, 2.0, 3.0]), np.zeros(len(P)), far)


@pytest.mark.parametrize("ratio", [2.0, 4.0])
def test_incremental_adds_across_rebuilds(ratio):
    rng = np.random.default_rng(7)
    index = NearestIndex(4, W4, config=IndexConfig(leaf_size=3, merge_ratio=ratio, initial_capacity=4))
    P = np.zeros((0, 4))
    pen = np.zeros(0)
    for step in range(120):
        m = int(rng.choice([1, 1, 2, 5, 17, 40]))
        new = np.column_stack([rng.uniform(0, 0.289, m), rng.uniform(0, 0.184, m), rng.uniform(-0.3, 0.3, (m, 2))])
        if step % 7 == 3:
            new[: m // 2 + 1] = P[rng.integers(len(P), size=m // 2 + 1)] if len(P) else new[: m // 2 + 1]
        ids = index.add(new)
        np.testing.assert_array_equal(ids, np.arange(len(P), len(P) + m))
        P = np.vstack([P, new])
        pen = np.append(pen, np.zeros(m))
        if step % 5 == 0:  # penalties must survive later merges (points are permuted inside trees)
            sel = rng.integers(len(P), size=3)
            vals = rng.uniform(0.0, 1.0, 3)
            index.add_penalty(sel, vals)
            np.add.at(pen, sel, vals)
        assert index.n_trees <= math.log2(len(P)) + 1
        Q = np.vstack([P[rng.integers(len(P), size=4)] + rng.normal(0, 0.002, (4, 4)), rng.uniform(-0.1, 0.4, (2, 4))])
        check_all(index, P, W4, pen, Q)
    np.testing.assert_allclose(index.penalties(), pen, rtol=0, atol=1e-12)
    index.compact()
    assert index.n_trees == 1
    check_all(index, P, W4, index.penalties(), rng.uniform(-0.1, 0.4, (50, 4)))


def test_penalties_can_decrease_and_repeated_ids():
    rng = np.random.default_rng(3)
    P = rng.uniform(0.0, 1.0, (800, 2))
    index = NearestIndex(2, [1.0, 1.0], config=IndexConfig(leaf_size=4))
    index.add(P)
    index.set_penalty(np.arange(800), 5.0)
    index.set_penalty([10, 10, 20], [3.0, 0.0, 0.0])  # last value of a repeated id wins
    pen = np.full(800, 5.0)
    pen[[10, 20]] = 0.0
    check_all(index, P, np.ones(2), pen, rng.uniform(-0.5, 1.5, (60, 2)))
    index.add_penalty([30, 30], 0.5)  # accumulates
    assert index.penalties([30])[0] == 6.0
    pen[30] = 6.0
    assert index.query(P[10]) == (10, 0.0)
    check_all(index, P, np.ones(2), pen, P[[10, 20, 30, 40]])


def test_additive_penalty_semantics():
    """Effective distance = weighted Euclidean + penalty: the discounted point loses to any
    alternative less than ``penalty`` further away, also at a query lying on it."""
    index = NearestIndex(1, [100.0])
    index.add([[0.0], [0.01]])  # weighted: 0 and 1
    index.set_penalty(0, 0.5)
    assert index.query([0.0]) == (0, 0.5)  # alternative is 1 away > 0.5
    index.set_penalty(0, 1.5)
    assert index.query([0.0]) == (1, 1.0)
    i, d = index.query([-0.05])  # far side: plain 5 + 1.5 vs 6
    assert (i, d) == (1, 6.0)


def test_errors():
    with pytest.raises(InvalidInputError):
        NearestIndex(0)
    with pytest.raises(InvalidInputError):
        NearestIndex(2, [1.0, -1.0])
    with pytest.raises(InvalidInputError):
        NearestIndex(2, [1.0])
    with pytest.raises(InvalidInputError):
        IndexConfig(merge_ratio=1.5)
    index = NearestIndex(2)
    with pytest.raises(InvalidInputError):
        index.query([0.0, 0.0])  # empty
    with pytest.raises(InvalidInputError):
        index.add([[0.0, np.nan]])
    with pytest.raises(InvalidInputError):
        index.add(np.zeros((3, 3)))
    assert index.add(np.zeros((0, 2))).shape == (0,)
    index.add([[0.0, 0.0], [1.0, 1.0]])
    with pytest.raises(InvalidInputError):
        index.query([0.0, np.inf])
    with pytest.raises(InvalidInputError):
        index.query([0.0, 0.0, 0.0])
    with pytest.raises(InvalidInputError):
        index.query_batch([[0.0, np.nan]])
    with pytest.raises(InvalidInputError):
        index.set_penalty([0], -1.0)
    with pytest.raises(InvalidInputError):
        index.set_penalty([2], 1.0)
    with pytest.raises(InvalidInputError):
        index.add_penalty([0], np.inf)
    with pytest.raises(InvalidInputError):
        index.set_penalty([0, 1], [1.0, 2.0, 3.0])
    assert index.query(np.array([0.2, 0.2], dtype=np.float32))[0] == 0
    assert index.query([[0.9, 0.9]])[0] == 1  # (1, dim) accepted
    ro = np.array([0.9, 0.9])
    ro.flags.writeable = False
    assert index.query(ro)[0] == 1
    assert index.query(np.array([[0.9, 5.0], [0.9, 0.9]])[:, 0])[0] == 1  # non-contiguous view
    ids, d = index.query_batch(np.zeros((0, 2)))
    assert ids.shape == (0,) and d.shape == (0,)


coords = st.sampled_from([0.0, 0.5, 1.0, 1.5, -1.0, 2.0]) | st.floats(-3.0, 3.0, allow_nan=False, width=32)
pens = st.sampled_from([0.0, 0.0, 0.5, 1.0]) | st.floats(0.0, 2.0, allow_nan=False, width=32)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    data=st.data(),
    dim=st.integers(1, 4),
    leaf=st.integers(1, 9),
    ratio=st.sampled_from([2.0, 3.0, 8.0]),
)
def test_property_exact_under_penalties(data, dim, leaf, ratio):
    batches = data.draw(st.lists(st.integers(1, 60), min_size=1, max_size=6))
    weights = data.draw(hnp.arrays(np.float64, dim, elements=st.sampled_from([1.0, 0.5, 2.0, 10.0, 100.0])))
    index = NearestIndex(dim, weights, config=IndexConfig(leaf_size=leaf, merge_ratio=ratio, initial_capacity=2))
    chunks = []
    for m in batches:
        chunk = data.draw(hnp.arrays(np.float64, (m, dim), elements=coords))
        index.add(chunk)
        chunks.append(chunk)
    P = np.concatenate(chunks)
    pen = data.draw(hnp.arrays(np.float64, len(P), elements=pens))
    index.set_penalty(np.arange(len(P)), pen)
    Q = data.draw(hnp.arrays(np.float64, (8, dim), elements=coords))
    Q = np.vstack([Q, P[: min(4, len(P))]])
    check_all(index, P, weights, pen, Q)


# ============================================================================ TrajectoryLibrary


def straight(n: int, start: tuple[float, float], v: tuple[float, float], a0: float) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n + 1) / 30.0
    s = np.column_stack([start[0] + v[0] * t, start[1] + v[1] * t, np.full(n + 1, v[0]), np.full(n + 1, v[1])])
    a = np.column_stack([np.full(n, a0) + np.arange(n) * 1e-5, np.full(n, -a0)])
    return s, a


def test_library_pairs_and_mapping():
    lib = TrajectoryLibrary()
    s0, a0 = straight(10, (0.02, 0.02), (0.1, 0.0), 0.001)
    s1, a1 = straight(5, (0.02, 0.10), (0.0, -0.05), 0.002)
    assert lib.add_trajectory(s0, a0, label="first") == 0
    assert lib.add_trajectory(s1, a1, times=np.linspace(1.0, 2.0, 6), label="second") == 1
    assert len(lib) == lib.n_pairs == 15  # final states skipped
    assert lib.n_trajectories == 2
    assert lib.pair_of(1, 0) == 10 and lib.pair_info(12) == (1, 2)
    pairs = lib.pairs()
    np.testing.assert_array_equal(pairs.states, np.vstack([s0[:-1], s1[:-1]]))
    np.testing.assert_array_equal(pairs.actions, np.vstack([a0, a1]))
    np.testing.assert_array_equal(pairs.trajectory_ids, [0] * 10 + [1] * 5)
    np.testing.assert_array_equal(pairs.segments, list(range(10)) + list(range(5)))
    np.testing.assert_allclose(pairs.times[10:], np.linspace(1.0, 2.0, 6)[:-1])
    np.testing.assert_array_equal(pairs.penalties, np.zeros(15))
    np.testing.assert_array_equal(lib.trajectory(1).pairs, np.arange(10, 15))
    assert lib.trajectory(0).label == "first"
    np.testing.assert_array_equal(lib.weights, W4)

    lib2 = TrajectoryLibrary(config=LibraryConfig(include_final_state=True))
    lib2.add_trajectory(s0, a0)
    assert len(lib2) == 11
    np.testing.assert_array_equal(lib2.pairs().actions[10], a0[-1])
    assert lib2.pair_info(10) == (0, 10)

    with pytest.raises(InvalidInputError):
        lib.add_trajectory(s0, a0[:-1])
    with pytest.raises(InvalidInputError):
        lib.add_trajectory(s0[:1], np.zeros((0, 2)))
    with pytest.raises(InvalidInputError):
        lib.add_trajectory(s0, a0, times=np.zeros(3))
    with pytest.raises(InvalidInputError):
        lib.pair_of(0, 10)
    with pytest.raises(InvalidInputError):
        TrajectoryLibrary().lookup([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(InvalidInputError):
        LibraryConfig(position_weight=0.0)


def random_library(seed: int, n_traj: int = 6) -> TrajectoryLibrary:
    rng = np.random.default_rng(seed)
    lib = TrajectoryLibrary()
    for k in range(n_traj):
        T = int(rng.integers(5, 60))
        s = np.column_stack([rng.uniform(0, 0.289, T + 1), rng.uniform(0, 0.184, T + 1), rng.uniform(-0.3, 0.3, (T + 1, 2))])
        a = rng.uniform(-0.007, 0.007, (T, 2))
        lib.add_trajectory(s, a, label=f"random {k}")
    return lib


def test_policy_returns_the_planned_action_of_the_nearest_stored_state():
    lib = random_library(0)
    pairs = lib.pairs()
    rng = np.random.default_rng(1)
    policy = LibraryPolicy(lib)
    Q = np.column_stack([rng.uniform(0, 0.289, 300), rng.uniform(0, 0.184, 300), rng.uniform(-0.3, 0.3, (300, 2))])
    for k, q in enumerate(Q):
        d = np.sqrt((((q - pairs.states) * W4) ** 2).sum(axis=1))
        j = int(np.argmin(d))
        force = policy(MazeObservation(t_s=k / 30.0, state=q, status=Outcome.RUNNING))
        np.testing.assert_array_equal(force, pairs.actions[j])
        look = policy.last_lookup
        assert look.pair == j and look.plain_distance == pytest.approx(d[j], rel=1e-12)
        assert (look.trajectory_id, look.segment) == lib.pair_info(j)
        np.testing.assert_array_equal(look.position, pairs.states[j, :2])
        np.testing.assert_array_equal(look.stored_state, pairs.states[j])
    assert len(policy.history) == 300
    np.testing.assert_array_equal(lib.actions_for(Q), np.array([h.action for h in policy.history]))
    batch = lib.lookup_batch(Q)
    np.testing.assert_array_equal(batch.pairs, [h.pair for h in policy.history])
    np.testing.assert_array_equal(policy.action_origins(), pairs.states[batch.pairs, :2])
    arrays = policy.history_arrays()
    assert arrays["queries"].shape == (300, 4) and arrays["t_s"][-1] == pytest.approx(299 / 30.0)
    used = policy.used_pairs()
    assert len(used) == len(set(used.tolist())) == len(set(batch.pairs.tolist()))
    assert policy.used_pairs(last=1)[0] == batch.pairs[-1]
    assert set(policy.used_pairs(since_t_s=290 / 30.0).tolist()) == set(batch.pairs[290:].tolist())
    policy.reset()
    assert policy.history == [] and policy.last_lookup is None


@settings(max_examples=60, deadline=None)
@given(gap=st.floats(0.01, 3.0), delta=st.floats(-0.5, 0.5), seed=st.integers(0, 10_000))
def test_discount_makes_the_neighbour_win_exactly_when_the_penalised_distance_says_so(gap, delta, seed):
    rng = np.random.default_rng(seed)
    lib = TrajectoryLibrary()
    s0 = np.array([[0.10, 0.10, 0.05, 0.0], [0.11, 0.10, 0.05, 0.0]])
    lib.add_trajectory(s0, [[0.001, 0.0]], label="discounted")
    # The neighbour: a state `gap` further in weighted units (along a random direction).
    direction = rng.normal(size=4)
    direction /= np.linalg.norm(direction)
    s1 = s0[0] + direction * gap / W4
    lib.add_trajectory(np.vstack([s1, s1 + 0.001]), [[-0.002, 0.003]], label="neighbour")
    q = s0[0] + rng.normal(0.0, 0.05, 4) / W4
    d0 = weighted_distances(q, s0[:1], W4)[0]
    d1 = weighted_distances(q, s1[None], W4)[0]
    amount = max(0.0, d1 - d0 + delta)
    discounted = lib.discount_segments([lib.pair_of(0, 0), lib.pair_of(0, 0)], amount)
    np.testing.assert_array_equal(discounted, [0])
    assert lib.penalties([0])[0] == amount  # distinct pairs are discounted once
    look = lib.lookup(q)
    expected = 0 if d0 + amount <= d1 else 1  # tie: lowest pair id (0)
    assert look.pair == expected
    assert look.distance == min(d0 + amount, d1)
    np.testing.assert_array_equal(lib.action_for(q), [0.001, 0.0] if expected == 0 else [-0.002, 0.003])


def test_default_discount_accumulates():
    lib = random_library(2)
    lib.discount_segments([3, 4, 4])
    lib.discount_segments([4])
    pen = lib.penalties()
    assert pen[3] == 0.5 and pen[4] == 1.0 and pen.sum() == 1.5
    lib.set_penalties([4], 0.0)
    assert lib.penalties([4])[0] == 0.0
    with pytest.raises(InvalidInputError):
        lib.discount_segments([1], -1.0)
    with pytest.raises(InvalidInputError):
        lib.discount_segments([len(lib)])


def test_growing_library_between_episodes_is_seen_by_the_policy():
    lib = random_library(4, n_traj=1)
    policy = LibraryPolicy(lib)
    s, a = straight(20, (0.2, 0.1), (0.0, 0.05), 0.004)
    lib.add_trajectory(s, a)
    assert lib.lookup(s[3]).trajectory_id == 1
    np.testing.assert_array_equal(policy(MazeObservation(0.0, s[3], Outcome.RUNNING)), a[3])


def test_library_policy_reproduces_a_recorded_trajectory_on_the_model_plant():
    maze = load_registered("maze_a")
    plant = ModelPlant(maze)  # noise_scale = 0: deterministic
    assert plant.config.physics.noise_scale == 0.0
    # A hand-made trajectory: a seeded open-loop sequence of the thesis' 25 discrete forces.
    rng = np.random.default_rng(3)
    levels = np.array([-0.007, -0.0035, 0.0, 0.0035, 0.007])
    sequence = np.repeat(rng.choice(levels, size=(100, 2)), 4, axis=0)
    calls = iter(sequence)
    recorded = run_episode(plant, lambda observation: next(calls), max_time_s=5.0)
    assert recorded.actions.shape[0] >= 30
    assert len(set(map(tuple, recorded.actions))) > 3

    lib = TrajectoryLibrary()
    lib.add_trace(recorded, label="open loop")
    assert len(lib) == recorded.actions.shape[0]
    policy = LibraryPolicy(lib)
    replay = run_episode(plant, policy, max_time_s=5.0)
    assert replay.outcome == recorded.outcome
    np.testing.assert_array_equal(replay.actions, recorded.actions)
    np.testing.assert_array_equal(replay.states, recorded.states)
    arrays = policy.history_arrays()
    np.testing.assert_array_equal(arrays["segments"], np.arange(len(recorded.actions)))
    np.testing.assert_array_equal(arrays["plain_distances"], 0.0)
    # The lookups give the trace's action origins (fig. 3.7).
    trace = Trace(t=replay.t, states=replay.states, actions=replay.actions, outcome=replay.outcome,
                  action_origins=policy.action_origins())
    np.testing.assert_array_equal(trace.origins, recorded.states[:-1, :2])

    # A constant-force trajectory, too.
    const = run_episode(plant, constant_force_policy(np.array([0.004, 0.0025])), max_time_s=2.0)
    lib2 = TrajectoryLibrary()
    lib2.add_trace(const)
    again = run_episode(plant, LibraryPolicy(lib2), max_time_s=2.0)
    np.testing.assert_array_equal(again.actions, const.actions)
    np.testing.assert_array_equal(again.states, const.states)
