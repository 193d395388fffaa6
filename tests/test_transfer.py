"""Transfer through the intermediate policy (thesis §2.3.2; docs/features.md): the kd-tree
nearest-neighbour classifier reproduces the training policy on the training maze, and the
initial policy it gives a different maze is a valid, deterministic policy that reaches the goal
far more often than random policies."""

from __future__ import annotations

import numpy as np
import pytest

from stack.errors import InvalidInputError
from stack.maze import parse_maze
from stack.maze.dp import DPGridConfig, MazeDPConfig, build_maze_dp
from stack.maze.features import FeatureConfig, make_description
from stack.maze.geometry import MazeGeometry
from stack.maze.transfer import IntermediatePolicy, TransferConfig, initial_policy, training_nodes

#: 31 x 21 x 5 x 5 = 16,275 nodes on a 120 x 80 mm board: small enough for tests.
COARSE = MazeDPConfig(grid=DPGridConfig(position_resolution_m=0.004, velocity_resolution_m_s=0.025))
SWEEPS = 400


def make_maze(name, walls, holes, start, goal):
    return parse_maze(
        {
            "format": "stack-maze/1",
            "name": name,
            "board": {"width": 0.12, "height": 0.08},
            "walls": [{"from": list(a), "to": list(b), "thickness": t} for a, b, t in walls],
            "holes": [{"center": list(c), "radius": r} for c, r in holes],
            "start": list(start),
            "goal": {"center": list(goal[0]), "radius": goal[1]},
        }
    )


TRAIN = make_maze("train", [((0.06, 0.0), (0.06, 0.045), 0.004)], [((0.035, 0.06), 0.005), ((0.09, 0.035), 0.005)],
                  (0.015, 0.015), ((0.105, 0.015), 0.008))
#: A different layout: the wall hangs from the top, the holes elsewhere, start and goal at the top.
TEST = make_maze("test", [((0.05, 0.08), (0.05, 0.035), 0.004)], [((0.08, 0.02), 0.005), ((0.025, 0.03), 0.005)],
                 (0.015, 0.065), ((0.105, 0.065), 0.008))


@pytest.fixture(scope="module")
def solved_train():
    dp = build_maze_dp(TRAIN, COARSE)
    values = dp.value_iteration(sweeps=SWEEPS)
    return dp, values, dp.greedy_policy(values)


@pytest.fixture(scope="module")
def test_dp():
    return build_maze_dp(TEST, COARSE)


def test_training_nodes_are_legal_non_terminal_and_informed(solved_train):
    dp, values, _ = solved_train
    every = training_nodes(TRAIN, dp)
    informed = training_nodes(TRAIN, dp, values)
    assert set(informed) <= set(every) and 0 < informed.size < every.size
    assert np.all(values[informed] > 0)
    positions = dp.grid.nodes()[every, :2]
    geometry = MazeGeometry(TRAIN)
    assert geometry.is_legal(positions).all() and not geometry.in_goal(positions).any()
    mask = np.zeros(dp.n_states, dtype=bool)
    mask[::2] = True
    np.testing.assert_array_equal(training_nodes(TRAIN, dp, values, informed=mask), informed[informed % 2 == 0])
    with pytest.raises(InvalidInputError):
        training_nodes(TRAIN, dp, informed=mask.astype(int))
    excluded = np.setdiff1d(np.arange(dp.n_states), every)
    pos_x = dp.grid.nodes()[excluded, :2]
    assert not (geometry.is_legal(pos_x) & ~geometry.in_goal(pos_x)).any()


@pytest.mark.parametrize("name", ["velocity", "quadrant"])
def test_classifier_reproduces_the_training_policy_on_the_training_maze(solved_train, name):
    dp, values, policy = solved_train
    classifier = IntermediatePolicy(name)
    added = classifier.add_maze(TRAIN, dp, policy, values=values)
    nodes = training_nodes(TRAIN, dp, values)
    assert added == nodes.size == len(classifier) and classifier.n_mazes == 1
    description = make_description(name, TRAIN)
    states = dp.grid.nodes()[nodes]
    features = description.features(states)
    local, distance, index = classifier.query(features)
    assert np.all(distance == 0.0)  # exact nearest neighbour: every training node finds itself...
    back = description.to_global_actions(states, local, dp.actions)
    mismatch = np.flatnonzero(back != policy[nodes])
    # ... and its own action, unless another training node has the very same features.
    scaled = features * classifier.feature_weights
    for k in mismatch:
        assert np.array_equal(scaled[index[k]], scaled[k]) and index[k] != k
    assert mismatch.size <= 0.01 * nodes.size


@pytest.mark.parametrize("name", ["velocity", "quadrant"])
def test_initial_policy_on_a_new_maze_is_valid_deterministic_and_better_than_random(solved_train, test_dp, name):
    dp, values, policy = solved_train
    classifier = IntermediatePolicy(name)
    classifier.add_maze(TRAIN, dp, policy, values=values)
    pi = initial_policy(TEST, test_dp, classifier)
    assert pi.shape == (test_dp.n_states,) and np.issubdtype(pi.dtype, np.integer)
    assert pi.min() >= 0 and pi.max() < test_dp.n_actions
    np.testing.assert_array_equal(pi, initial_policy(TEST, test_dp, classifier, name))
    assert len(np.unique(pi)) > 3  # not a constant policy
    # Trials on the new maze from a spread of starts at rest, against random node policies.
    nodes = training_nodes(TEST, test_dp)
    starts = test_dp.grid.nodes()[nodes]
    starts = starts[(starts[:, 2] == 0) & (starts[:, 3] == 0)][::11]
    rng = np.random.default_rng(0)
    randoms = [rng.integers(0, test_dp.n_actions, test_dp.n_states) for _ in range(2)]

    def successes(p):
        return sum(test_dp.trial(policy=p, start=s, max_steps=500).solved for s in starts)

    transferred = successes(pi)
    random_best = max(successes(p) for p in randoms)
    assert transferred >= 0.6 * len(starts)
    assert transferred > 2 * random_best
    # ... and from the maze's own start.
    assert test_dp.trial(policy=pi, max_steps=1000).solved


def test_more_training_mazes_accumulate(solved_train, test_dp):
    dp, values, policy = solved_train
    classifier = IntermediatePolicy("velocity")
    n1 = classifier.add_maze(TRAIN, dp, policy, values=values)
    vt = test_dp.value_iteration(sweeps=SWEEPS)
    n2 = classifier.add_maze(TEST, test_dp, test_dp.greedy_policy(vt), values=vt)
    assert len(classifier) == n1 + n2 and classifier.n_mazes == 2
    # With the test maze itself in the classifier, the initial policy is its own greedy policy
    # at every informed training node (up to identical features).
    pi = initial_policy(TEST, test_dp, classifier)
    nodes = training_nodes(TEST, test_dp, vt)
    assert np.mean(pi[nodes] == test_dp.greedy_policy(vt)[nodes]) > 0.99


def test_subsampling_is_seeded(solved_train):
    dp, values, policy = solved_train
    cfg = TransferConfig(max_samples_per_maze=500, seed=3)
    a, b = IntermediatePolicy(config=cfg), IntermediatePolicy(config=cfg)
    c = IntermediatePolicy(config=TransferConfig(max_samples_per_maze=500, seed=4))
    for clf in (a, b, c):
        assert clf.add_maze(TRAIN, dp, policy, values=values) == 500
    probe = make_description("velocity", TRAIN).features(dp.grid.nodes()[:2000])
    np.testing.assert_array_equal(a.query(probe)[2], b.query(probe)[2])
    assert not np.array_equal(a.query(probe)[0], c.query(probe)[0])


def test_feature_scaling(solved_train):
    dp, values, policy = solved_train
    scaled = IntermediatePolicy("velocity")
    raw = IntermediatePolicy("velocity", config=TransferConfig(velocity_scale_m_s=None))
    for clf in (scaled, raw):
        clf.add_maze(TRAIN, dp, policy, values=values)
    np.testing.assert_allclose(scaled.feature_weights, [20.0, 1, 1, 1, 1, 1, 1])
    np.testing.assert_allclose(raw.feature_weights, np.ones(7))
    quadrant = IntermediatePolicy("quadrant")
    quadrant.describe(TRAIN)
    np.testing.assert_allclose(quadrant.feature_weights, [20.0, 20.0] + [1.0] * 8)


def test_bad_inputs(solved_train, test_dp):
    dp, values, policy = solved_train
    with pytest.raises(InvalidInputError) as err:
        initial_policy(TEST, test_dp, IntermediatePolicy("velocity"))
    assert err.value.field == "classifier"
    clf = IntermediatePolicy("velocity")
    with pytest.raises(InvalidInputError) as err:
        clf.add_maze(TEST, dp, policy)  # the DP of another maze
    assert err.value.field == "mdp"
    with pytest.raises(InvalidInputError) as err:
        clf.add_maze(TRAIN, dp, policy[:-1])
    assert err.value.field == "policy"
    with pytest.raises(InvalidInputError):
        clf.add_maze(TRAIN, dp, policy + 100)
    clf.add_maze(TRAIN, dp, policy, values=values)
    with pytest.raises(InvalidInputError) as err:
        initial_policy(TEST, test_dp, clf, "quadrant")
    assert err.value.field == "description"
    with pytest.raises(InvalidInputError):
        initial_policy(TEST, test_dp, clf, make_description("velocity", TRAIN))
    with pytest.raises(InvalidInputError):
        initial_policy(TEST, test_dp, clf, make_description("velocity", TEST, FeatureConfig(squash_scale_m=0.02)))
    for bad in ({"velocity_scale_m_s": 0.0}, {"max_samples_per_maze": 0}, {"seed": -1}, {"workers": 0}):
        with pytest.raises(InvalidInputError):
            TransferConfig(**bad)
