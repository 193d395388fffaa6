"""Knowledge transfer between mazes through a local-feature policy (thesis §2.3.2; issue 4 §3).

The *intermediate policy* is a nearest-neighbour classifier on a kd-tree from local features
(:mod:`stack.maze.features`) to local actions. It is filled from the solved policies of training
mazes: for every training node of a maze, the node's local features and its greedy action
relativised to the node's local frame. An *initial policy* for a new maze queries the classifier
with every grid node's local features and maps the local action back to the nearest global
discrete action (§2.3.2: "an initial policy based on global coordinates is created using the
classifier by iterating over states of the new maze"), to be refined by dynamic programming
(§2.3.3).

Which nodes train the classifier (:func:`training_nodes`): nodes at legal ball positions
(clearance from every wall >= 0, outside every hole), outside the goal disc (terminal), and, when
the values are given, whose value exceeds ``informed_value_threshold`` (default 0: with the
default rewards, -1 per step and +1000 at the goal, a node has a positive value only when the
goal's value has reached it; nodes the goal has not informed have values <= 0 and a meaningless
greedy action). Optionally a seeded random subsample of at most ``max_samples_per_maze`` of them.

Feature scaling (the kd-tree's metric is Euclidean): features whose unit is m/s (the speed, the
velocity components) are divided by ``velocity_scale_m_s`` (default 0.05 m/s, the DP grid's speed
limit per axis) so that they span about the same range as the dimensionless unit and squashed
vectors (|.| <= 1); ``velocity_scale_m_s=None`` keeps them in m/s (where they hardly count).

Deterministic: the tree is built from the samples in the order they were added and its queries
are exact (approximate with ``eps > 0``, still deterministic); the only randomness is the optional
subsample, from ``seed``. See ``docs/features.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from planners.dp import RegularGrid
from stack.errors import InvalidInputError
from stack.maze.dp import MazeDP
from stack.maze.features import FeatureConfig, LocalDescription, make_description
from stack.maze.geometry import MazeGeometry
from stack.maze.layout import Maze

__all__ = ["TransferConfig", "IntermediatePolicy", "training_nodes", "initial_policy", "UNIT_OR_ZERO_FEATURES"]

#: Feature groups that are, in every row, either a unit vector or exactly zero (by description):
#: the velocity description's goal direction is zero where the goal is unreachable. Queries whose
#: group is zero are answered exactly in the other features (see :meth:`IntermediatePolicy.query`).
UNIT_OR_ZERO_FEATURES: dict[str, tuple[str, ...]] = {"velocity": ("goal_forward", "goal_right")}


@dataclass(frozen=True, kw_only=True)
class TransferConfig:
    """Parameters of the intermediate policy.

    Attributes:
        velocity_scale_m_s: features in m/s are divided by this [m/s] before the nearest-neighbour
            search (0.05: the DP grid's speed limit); ``None``: unscaled.
        informed_value_threshold: training nodes need a value above this (0: informed by the
            goal under the default rewards); only used when values are given.
        max_samples_per_maze: at most this many training nodes per maze, a uniform random
            subsample drawn with ``seed`` (``None``: all; the thesis kept all, ~350,000 per maze).
        seed: seed of that subsample (per maze: ``SeedSequence([seed, maze number])``).
        leafsize: kd-tree leaf size.
        balanced_tree: split at medians (``True``) or sliding midpoints (``False``, the default:
            1.2-1.6x faster queries on these clustered features, same answers).
        eps: approximate search: the neighbour returned is at most ``1 + eps`` times farther
            than the nearest (0: exact, the default; an exact match is always found). Measured
            on maze A -> maze B (one training maze, 242k samples): ``eps=0.5`` is 2.5x (velocity)
            to 4.9x (quadrant) faster and returns the exact neighbour's action for 98 % / 96 %
            of the queries.
        workers: threads of a batch query (1: the machine is shared; -1: all cores).
    """

    velocity_scale_m_s: float | None = 0.05
    informed_value_threshold: float = 0.0
    max_samples_per_maze: int | None = None
    seed: int = 0
    leafsize: int = 16
    balanced_tree: bool = False
    eps: float = 0.0
    workers: int = 1

    def __post_init__(self) -> None:
        v = self.velocity_scale_m_s
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0)):
            raise InvalidInputError("velocity_scale_m_s", "must be a positive finite number or None", v)
        t = self.informed_value_threshold
        if isinstance(t, bool) or not isinstance(t, (int, float)) or math.isnan(t):
            raise InvalidInputError("informed_value_threshold", "must be a number", t)
        m = self.max_samples_per_maze
        if m is not None and (isinstance(m, bool) or not isinstance(m, int) or m < 1):
            raise InvalidInputError("max_samples_per_maze", "must be a positive integer or None", m)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InvalidInputError("seed", "must be a non-negative integer", self.seed)
        if isinstance(self.leafsize, bool) or not isinstance(self.leafsize, int) or self.leafsize < 1:
            raise InvalidInputError("leafsize", "must be a positive integer", self.leafsize)
        if not isinstance(self.balanced_tree, bool):
            raise InvalidInputError("balanced_tree", "must be a bool", self.balanced_tree)
        e = self.eps
        if isinstance(e, bool) or not isinstance(e, (int, float)) or not (math.isfinite(e) and e >= 0):
            raise InvalidInputError("eps", "must be a non-negative finite number", e)
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers == 0 or self.workers < -1:
            raise InvalidInputError("workers", "must be a positive integer or -1", self.workers)


def _check_problem(maze: Maze, mdp: MazeDP) -> None:
    if not isinstance(maze, Maze):
        raise InvalidInputError("maze", "must be a Maze", type(maze).__name__)
    if not isinstance(mdp, MazeDP):
        raise InvalidInputError("mdp", "must be a MazeDP", type(mdp).__name__)
    if mdp.maze is not maze and mdp.maze.content_hash() != maze.content_hash():
        raise InvalidInputError("mdp", f"was built for maze {mdp.maze.name!r}, not {maze.name!r}")


def _node_array(values: np.ndarray, n_states: int, name: str) -> np.ndarray:
    a = np.asarray(values).reshape(-1)
    if a.shape[0] != n_states:
        raise InvalidInputError(name, f"must have one entry per grid node ({n_states})", a.shape)
    return a


def _grid_training_nodes(maze: Maze, grid: RegularGrid, values: np.ndarray | None, informed_value_threshold: float,
                         informed: np.ndarray | None) -> np.ndarray:
    axes = grid.axes()
    # Positions are the (x, y) grid; evaluate the geometry once per position.
    xx, yy = np.meshgrid(axes[0], axes[1], indexing="ij")
    positions = np.stack([xx.ravel(), yy.ravel()], axis=1)
    geometry = MazeGeometry(maze)
    ok_position = geometry.is_legal(positions) & ~geometry.in_goal(positions)
    per_position = grid.counts[2] * grid.counts[3]
    ok = np.repeat(ok_position, per_position)
    if values is not None:
        v = _node_array(values, grid.n_nodes, "values").astype(np.float64)
        ok &= np.isfinite(v) & (v > informed_value_threshold)
    if informed is not None:
        mask = _node_array(informed, grid.n_nodes, "informed")
        if mask.dtype != np.bool_:
            raise InvalidInputError("informed", "must be a boolean mask", mask.dtype)
        ok &= mask
    return np.flatnonzero(ok)


def training_nodes(maze: Maze, mdp: MazeDP, values: np.ndarray | None = None, *,
                   informed_value_threshold: float = 0.0, informed: np.ndarray | None = None) -> np.ndarray:
    """Flat indices of the grid nodes that train the classifier: legal ball positions (no wall
    overlap, outside every hole), outside the goal disc, with ``values > threshold`` when
    ``values`` are given and ``informed`` True when that boolean mask ``(n_states,)`` is given
    (e.g. ``goal_weight >= 0.5`` from :meth:`stack.maze.dp.MazeDP.value_iteration_informed`;
    see the module docstring)."""
    _check_problem(maze, mdp)
    return _grid_training_nodes(maze, mdp.grid, values, informed_value_threshold, informed)


class IntermediatePolicy:
    """The intermediate policy of thesis §2.3.2: exact nearest neighbour (``scipy.spatial.cKDTree``)
    from (scaled) local features to local actions ``(forward, right)`` [N].

    Args:
        description: the local description's name (``"velocity"`` or ``"quadrant"``).
        features: its :class:`~stack.maze.features.FeatureConfig` (the same for every maze).
        config: the :class:`TransferConfig`.
    """

    def __init__(self, description: str = "velocity", *, features: FeatureConfig | None = None,
                 config: TransferConfig | None = None) -> None:
        self.description_name = str(description)
        self.feature_config = features if features is not None else FeatureConfig()
        self.config = config if config is not None else TransferConfig()
        if not isinstance(self.config, TransferConfig):
            raise InvalidInputError("config", "must be a TransferConfig", type(self.config).__name__)
        self._features: list[np.ndarray] = []
        self._actions: list[np.ndarray] = []
        self._tree: cKDTree | None = None
        self._all_actions: np.ndarray | None = None
        self._weights: np.ndarray | None = None
        self._group: np.ndarray | None = None  # columns of the unit-or-zero group (scaled space)
        self._reduced: list[tuple[cKDTree, np.ndarray, float]] | None = None
        self.n_mazes = 0

    # ------------------------------------------------------------------ building
    def describe(self, maze: Maze) -> LocalDescription:
        """This classifier's local description of ``maze``."""
        d = make_description(self.description_name, maze, self.feature_config)
        if self._weights is None:
            scale = self.config.velocity_scale_m_s
            self._weights = np.array([1.0 / scale if (u == "m/s" and scale is not None) else 1.0
                                      for u in d.feature_units])
            names = UNIT_OR_ZERO_FEATURES.get(self.description_name, ())
            if names and all(n in d.feature_names for n in names):
                self._group = np.array([d.feature_names.index(n) for n in names])
        return d

    @property
    def feature_weights(self) -> np.ndarray | None:
        """Per-feature factors applied before the search (``None`` until the first description)."""
        return None if self._weights is None else self._weights.copy()

    def add(self, features: np.ndarray, local_actions_n: np.ndarray) -> None:
        """Add samples: unscaled local features ``(N, d)`` and local forces ``(N, 2)`` [N]."""
        f = np.asarray(features, dtype=np.float64)
        a = np.asarray(local_actions_n, dtype=np.float64)
        if self._weights is None:
            raise InvalidInputError("features", "call describe() (or add_maze) first to fix the feature layout")
        if f.ndim != 2 or f.shape[1] != self._weights.shape[0]:
            raise InvalidInputError("features", f"must have shape (N, {self._weights.shape[0]})", f.shape)
        if a.shape != (f.shape[0], 2):
            raise InvalidInputError("local_actions_n", f"must have shape ({f.shape[0]}, 2)", a.shape)
        if not (np.isfinite(f).all() and np.isfinite(a).all()):
            raise InvalidInputError("features", "features and actions must be finite")
        self._features.append(f * self._weights)
        self._actions.append(a)
        self._tree = None
        self._reduced = None

    def add_maze(self, maze: Maze, mdp: MazeDP, policy: np.ndarray, *, values: np.ndarray | None = None,
                 informed: np.ndarray | None = None) -> int:
        """Add a solved maze: its :class:`~stack.maze.dp.MazeDP`, the policy (action index per
        grid node, e.g. ``mdp.greedy_policy(values)``) and, to keep only informed nodes, the values
        and/or an ``informed`` boolean mask over the nodes (:func:`training_nodes`). Returns the
        number of samples added."""
        _check_problem(maze, mdp)
        return self.add_solution(maze, mdp.grid, mdp.actions, policy, values=values, informed=informed)

    def add_solution(self, maze: Maze, grid: RegularGrid, actions_n: np.ndarray, policy: np.ndarray, *,
                     values: np.ndarray | None = None, informed: np.ndarray | None = None) -> int:
        """:meth:`add_maze` without the DP problem: the maze's state ``grid``, the discrete action
        set ``actions_n (A, 2)`` [N] the ``policy`` indexes, and the same optional filters (for a
        cached solution, :class:`stack.maze.dp_protocol.ViSolution`, whose transitions are not
        needed). Returns the number of samples added."""
        if not isinstance(maze, Maze):
            raise InvalidInputError("maze", "must be a Maze", type(maze).__name__)
        if not isinstance(grid, RegularGrid):
            raise InvalidInputError("grid", "must be a RegularGrid", type(grid).__name__)
        acts = np.asarray(actions_n, dtype=np.float64)
        if acts.ndim != 2 or acts.shape[1] != 2 or acts.shape[0] < 1:
            raise InvalidInputError("actions_n", "must have shape (A, 2)", acts.shape)
        pi = _node_array(policy, grid.n_nodes, "policy")
        if not np.issubdtype(pi.dtype, np.integer) or pi.min(initial=0) < 0 or pi.max(initial=0) >= acts.shape[0]:
            raise InvalidInputError("policy", f"must hold action indices in [0, {acts.shape[0]})")
        nodes = _grid_training_nodes(maze, grid, values, self.config.informed_value_threshold, informed)
        m = self.config.max_samples_per_maze
        if m is not None and nodes.size > m:
            rng = np.random.default_rng(np.random.SeedSequence([self.config.seed, self.n_mazes]))
            nodes = np.sort(rng.choice(nodes, size=m, replace=False))
        description = self.describe(maze)
        states = grid.nodes()[nodes]
        self.add(description.features(states), description.to_local(states, acts[pi[nodes]]))
        self.n_mazes += 1
        return int(nodes.size)

    def __len__(self) -> int:
        return int(sum(f.shape[0] for f in self._features))

    def _build(self) -> cKDTree:
        if self._tree is None:
            if not self._features:
                raise InvalidInputError("classifier", "is empty: add a training maze first")
            data = np.concatenate(self._features)
            self._all_actions = np.concatenate(self._actions)
            self._tree = cKDTree(data, leafsize=self.config.leafsize, balanced_tree=self.config.balanced_tree)
            self._reduced = self._build_reduced(data)
        return self._tree

    def _build_reduced(self, data: np.ndarray) -> list[tuple[cKDTree, np.ndarray, float]]:
        """For queries whose unit-or-zero group is zero: trees over the other features, one per
        class of samples (group zero: constant 0; group a unit vector: constant ``|g|^2``); empty
        when the samples do not have that structure."""
        if self._group is None:
            return []
        g2 = np.einsum("ij,ij->i", data[:, self._group], data[:, self._group])
        zero = g2 == 0.0
        if (~zero).any():
            c = float(g2[~zero][0])
            if not np.all(np.abs(g2[~zero] - c) <= 1e-12 * max(c, 1.0)):
                return []  # not unit-or-zero: no shortcut
        keep = np.setdiff1d(np.arange(data.shape[1]), self._group)
        classes = []
        for mask, const in ((zero, 0.0), (~zero, float(g2[~zero][0]) if (~zero).any() else 0.0)):
            if mask.any():
                rows = np.flatnonzero(mask)
                tree = cKDTree(data[rows][:, keep], leafsize=self.config.leafsize,
                               balanced_tree=self.config.balanced_tree)
                classes.append((tree, rows, const))
        return classes

    # ------------------------------------------------------------------ querying
    def query(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest training sample of each unscaled feature row ``(N, d)``: its local action
        ``(N, 2)`` [N], the distance in the scaled feature space ``(N,)`` and its sample index.

        Exact (``eps=0``). Rows whose unit-or-zero group (:data:`UNIT_OR_ZERO_FEATURES`: the
        velocity description's goal direction, zero where the goal is unreachable) is zero are far
        from every sample with a goal direction, which makes the kd-tree search visit most of the
        tree (~3 ms a query instead of ~30 µs). For them the group adds the same ``|g|^2`` (1 for a
        unit vector, 0 for a zero one) to the squared distance to every sample of a class, so the
        nearest sample is found in the other features with one tree per class and the classes
        compared by ``d^2 + |g|^2`` (ties: the lower sample index): the same nearest neighbour, up
        to rounding of ``|g|^2 = 1`` (1e-16)."""
        tree = self._build()
        f = np.asarray(features, dtype=np.float64)
        if f.ndim != 2 or f.shape[1] != self._weights.shape[0]:
            raise InvalidInputError("features", f"must have shape (N, {self._weights.shape[0]})", f.shape)
        q = f * self._weights
        n = q.shape[0]
        distance = np.empty(n)
        index = np.empty(n, dtype=np.int64)
        zero_group = np.zeros(n, dtype=bool)
        if self._reduced:
            zero_group = ~np.any(q[:, self._group] != 0.0, axis=1)
        rest = ~zero_group
        if rest.any():
            d, i = tree.query(q[rest], k=1, eps=self.config.eps, workers=self.config.workers)
            distance[rest], index[rest] = d, i
        if zero_group.any():
            keep = np.setdiff1d(np.arange(q.shape[1]), self._group)
            qz = q[zero_group][:, keep]
            best_d2 = np.full(qz.shape[0], np.inf)
            best_i = np.full(qz.shape[0], np.iinfo(np.int64).max)
            for sub, rows, const in self._reduced:
                d, i = sub.query(qz, k=1, eps=self.config.eps, workers=self.config.workers)
                d2 = np.asarray(d) ** 2 + const
                gi = rows[np.asarray(i, dtype=np.int64)]
                better = (d2 < best_d2) | ((d2 == best_d2) & (gi < best_i))
                best_d2 = np.where(better, d2, best_d2)
                best_i = np.where(better, gi, best_i)
            distance[zero_group], index[zero_group] = np.sqrt(best_d2), best_i
        return self._all_actions[index], distance, index


def initial_policy(maze: Maze, mdp: MazeDP, classifier: IntermediatePolicy,
                   description: LocalDescription | str | None = None) -> np.ndarray:
    """Action index ``(n_states,)`` (into ``mdp.actions``) for every grid node of ``maze``: the
    classifier's local action for the node's local features, mapped back to the nearest global
    discrete action (thesis §2.3.2). ``description``: the classifier's own (default), its name,
    or a :class:`~stack.maze.features.LocalDescription` of ``maze`` with the same name."""
    _check_problem(maze, mdp)
    if not isinstance(classifier, IntermediatePolicy):
        raise InvalidInputError("classifier", "must be an IntermediatePolicy", type(classifier).__name__)
    if description is None:
        desc = classifier.describe(maze)
    elif isinstance(description, str):
        if description != classifier.description_name:
            raise InvalidInputError("description", f"the classifier holds {classifier.description_name!r} features",
                                    description)
        desc = classifier.describe(maze)
    elif isinstance(description, LocalDescription):
        if description.name != classifier.description_name:
            raise InvalidInputError("description", f"the classifier holds {classifier.description_name!r} features",
                                    description.name)
        if description.config != classifier.feature_config:
            raise InvalidInputError("description", "has a different FeatureConfig from the classifier's")
        if description.maze is not maze and description.maze.content_hash() != maze.content_hash():
            raise InvalidInputError("description", f"describes maze {description.maze.name!r}, not {maze.name!r}")
        desc = description
    else:
        raise InvalidInputError("description", "must be None, a name or a LocalDescription", type(description).__name__)
    states = mdp.grid.nodes()
    local, _, _ = classifier.query(desc.features(states))
    return desc.to_global_actions(states, local, mdp.actions)
