"""A library of maze trajectories used as a policy by nearest-neighbour lookup (thesis §3.3.1).

"We store a mapping from each state on any trajectory to the planned action of that state. During
execution, we perform a nearest-neighbor look up into this mapping using the current state to
determine the action to perform." (§3.3.1)

* A trajectory is ``states (T+1, 4)`` ``(x, y, dx, dy)`` [m, m/s], ``actions (T, 2)`` forces
  ``(fx, fy)`` [N] (``actions[k]`` is held from ``states[k]`` to ``states[k+1]``), ``times (T+1,)``
  [s] and a label saying where it came from (planner, start state, trial...).
* Every state with its planned action becomes one **pair** (= one trajectory *segment*): pair ids
  are consecutive over the library; pair -> ``(trajectory id, segment k)``. The final state of a
  trajectory has no planned action and is **skipped** by default (for a trajectory that reached
  the goal it is the goal itself, where the policy stops anyway); ``include_final_state=True``
  stores it too, with the last planned action repeated (its segment index is then ``T``).
* Distance: weighted Euclidean, positions x100 [1/m], velocities x10 [s/m] (thesis: "distances
  around 1 for reasonably close data points"), plus the pair's discount penalty.
* Local feedback (optional, ``docs/library_policy.md``): a trajectory may carry one gain
  ``K_k (2, 4)`` per segment (:mod:`stack.library.feedback`); a :class:`LibraryPolicy` with
  ``feedback=True`` then returns ``clip(u_k - K_k (x - x_k))`` for the nearest pair ``k``.
  Trajectories without gains have zero gains (the plain thesis policy).
* Discounts (§3.3.1, "an additional discount parameter to each trajectory segment"): after a failed
  trial the segments the policy selected are discounted, which *adds* ``amount`` (default 0.5, in
  weighted-distance units: 5 mm of position or 0.05 m/s of velocity) to their distance in the
  lookup. Additive, not multiplicative, so that a discounted segment also loses near its own
  states (see :mod:`stack.library.index` and ``docs/library_policy.md``).

:class:`LibraryPolicy` is a :data:`stack.maze.rollout.Policy` (observation -> force) and records
every lookup (pair, trajectory, segment, distance, the stored state whose action was used: fig. 3.7
draws each action at the position it was planned for).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from stack.errors import InvalidInputError
from stack.library.index import IndexConfig, NearestIndex
from stack.maze.plant import MazeObservation
from stack.maze.trace import Trace

__all__ = [
    "DEFAULT_CONTROL_PERIOD_S",
    "LibraryConfig",
    "StoredTrajectory",
    "LibraryPairs",
    "Lookup",
    "BatchLookup",
    "TrajectoryLibrary",
    "LibraryPolicy",
]

#: Spacing of the default ``times`` of a trajectory given without them [s] (camera rate, §1.2.1).
DEFAULT_CONTROL_PERIOD_S = 1.0 / 30.0


@dataclass(frozen=True, kw_only=True)
class LibraryConfig:
    """Configuration of :class:`TrajectoryLibrary` (thesis §3.3.1).

    Attributes:
        position_weight: weight of ``x`` and ``y`` in the distance [1/m] (thesis: 100, "a
            reasonable neighborhood for positions is about 0.01m").
        velocity_weight: weight of ``dx`` and ``dy`` [s/m] (thesis: 10, "typical velocities are
            around 0.1m/s").
        discount: default amount added to a segment's penalty by
            :meth:`TrajectoryLibrary.discount_segments`, in weighted-distance units (0.5 = 5 mm of
            position or 0.05 m/s of velocity): a discounted segment loses to every alternative
            less than this much further away; repeated discounts accumulate.
        include_final_state: store each trajectory's final state too, with the last planned
            action repeated (default: skip it, it has no planned action).
        index: configuration of the underlying :class:`~stack.library.index.NearestIndex`.
    """

    position_weight: float = 100.0
    velocity_weight: float = 10.0
    discount: float = 0.5
    include_final_state: bool = False
    index: IndexConfig = field(default_factory=IndexConfig)

    def __post_init__(self) -> None:
        for name in ("position_weight", "velocity_weight"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidInputError(name, "must be a positive finite number", value)
        if not (isinstance(self.discount, (int, float)) and math.isfinite(self.discount) and self.discount >= 0):
            raise InvalidInputError("discount", "must be a non-negative finite number", self.discount)
        if not isinstance(self.include_final_state, bool):
            raise InvalidInputError("include_final_state", "must be a bool", self.include_final_state)

    @property
    def weights(self) -> np.ndarray:
        """Per-coordinate weights of ``(x, y, dx, dy)``: ``(wp, wp, wv, wv)``."""
        wp, wv = float(self.position_weight), float(self.velocity_weight)
        return np.array([wp, wp, wv, wv])


@dataclass(frozen=True)
class StoredTrajectory:
    """One trajectory of the library (arrays are read-only copies).

    Attributes:
        trajectory_id: its id in the library (0, 1, ... in the order added).
        states: ``(T+1, 4)`` ``(x, y, dx, dy)`` [m, m/s].
        actions: ``(T, 2)`` planned forces [N]; ``actions[k]`` is held from ``states[k]``.
        times: ``(T+1,)`` [s].
        label: where it came from (free text, e.g. ``"astar from start"``, ``"trial 7 failure"``).
        first_pair: pair id of its segment 0; its pairs are ``first_pair .. first_pair + n_pairs - 1``.
        n_pairs: ``T`` (``T + 1`` with ``include_final_state``).
        gains: ``(T, 2, 4)`` local feedback gains [N/m, N s/m], or ``None``.
    """

    trajectory_id: int
    states: np.ndarray
    actions: np.ndarray
    times: np.ndarray
    label: str
    first_pair: int
    n_pairs: int
    gains: np.ndarray | None = None

    @property
    def pairs(self) -> np.ndarray:
        """Pair ids of this trajectory's segments, in segment order."""
        return np.arange(self.first_pair, self.first_pair + self.n_pairs, dtype=np.int64)


@dataclass(frozen=True)
class LibraryPairs:
    """All state-action pairs of a library, for plotting (thesis fig. 3.5) and analysis.

    Attributes (``n`` pairs, indexed by pair id):
        states: ``(n, 4)`` stored states [m, m/s].
        actions: ``(n, 2)`` planned actions [N].
        trajectory_ids: ``(n,)`` trajectory of each pair.
        segments: ``(n,)`` segment (state) index within its trajectory.
        times: ``(n,)`` time of the state within its trajectory [s].
        penalties: ``(n,)`` current discount penalties (weighted-distance units).
    """

    states: np.ndarray
    actions: np.ndarray
    trajectory_ids: np.ndarray
    segments: np.ndarray
    times: np.ndarray
    penalties: np.ndarray

    @property
    def positions(self) -> np.ndarray:
        """``(n, 2)`` positions [m] of the stored states."""
        return self.states[:, 0:2]


@dataclass(frozen=True)
class Lookup:
    """One nearest-neighbour lookup of the library.

    Attributes:
        pair: the selected pair (segment) id.
        trajectory_id: its trajectory.
        segment: its segment index within the trajectory.
        distance: effective distance (weighted distance + penalty).
        plain_distance: weighted Euclidean distance without the penalty.
        penalty: the pair's discount penalty at lookup time.
        query: the state looked up ``(4,)`` [m, m/s].
        stored_state: the stored state of the pair ``(4,)`` [m, m/s].
        action: the planned action ``(2,)`` [N] of the pair.
        t_s: observation time [s] (``nan`` for lookups outside a policy).
        gain: the pair's local feedback gain ``(2, 4)`` (zeros when its trajectory has none).
    """

    pair: int
    trajectory_id: int
    segment: int
    distance: float
    plain_distance: float
    penalty: float
    query: np.ndarray
    stored_state: np.ndarray
    action: np.ndarray
    t_s: float = math.nan
    gain: np.ndarray | None = None

    @property
    def position(self) -> np.ndarray:
        """Where the action was planned: the stored state's position ``(2,)`` [m] (fig. 3.7)."""
        return self.stored_state[0:2]


@dataclass(frozen=True)
class BatchLookup:
    """Lookups of ``N`` states at once (arrays of length ``N``; see :class:`Lookup`)."""

    pairs: np.ndarray
    trajectory_ids: np.ndarray
    segments: np.ndarray
    distances: np.ndarray
    plain_distances: np.ndarray
    actions: np.ndarray


class _Column:
    """A growable numpy array (amortised O(1) append of blocks)."""

    def __init__(self, shape: tuple[int, ...], dtype: type) -> None:
        self._a = np.empty((64,) + shape, dtype=dtype)
        self.n = 0

    def extend(self, block: np.ndarray) -> None:
        m = block.shape[0]
        if self.n + m > self._a.shape[0]:
            out = np.empty((max(self.n + m, 2 * self._a.shape[0]),) + self._a.shape[1:], dtype=self._a.dtype)
            out[: self.n] = self._a[: self.n]
            self._a = out
        self._a[self.n : self.n + m] = block
        self.n += m

    @property
    def view(self) -> np.ndarray:
        return self._a[: self.n]


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.flags.writeable = False
    return a


class TrajectoryLibrary:
    """A growing library of maze trajectories and its state -> action lookup (thesis §3.3.1).

    Args:
        config: weights, default discount, final-state handling (:class:`LibraryConfig`).
    """

    def __init__(self, *, config: LibraryConfig | None = None) -> None:
        self.config = config if config is not None else LibraryConfig()
        self._index = NearestIndex(4, self.config.weights, config=self.config.index)
        self._trajectories: list[StoredTrajectory] = []
        self._actions = _Column((2,), np.float64)
        self._traj_of = _Column((), np.int64)
        self._seg_of = _Column((), np.int64)
        self._time_of = _Column((), np.float64)
        self._gains = _Column((2, 4), np.float64)

    # ------------------------------------------------------------------ contents
    @property
    def weights(self) -> np.ndarray:
        """Weights of ``(x, y, dx, dy)`` in the distance ``(wp, wp, wv, wv)``."""
        return self._index.weights

    @property
    def index(self) -> NearestIndex:
        """The underlying index (ids = pair ids). Do not add points to it directly."""
        return self._index

    def __len__(self) -> int:
        return self._index.size

    @property
    def n_pairs(self) -> int:
        """Number of state-action pairs (segments)."""
        return self._index.size

    @property
    def n_trajectories(self) -> int:
        return len(self._trajectories)

    @property
    def trajectories(self) -> tuple[StoredTrajectory, ...]:
        """The stored trajectories, by id."""
        return tuple(self._trajectories)

    def trajectory(self, trajectory_id: int) -> StoredTrajectory:
        """The trajectory with id ``trajectory_id``."""
        if isinstance(trajectory_id, bool) or not isinstance(trajectory_id, (int, np.integer)) or not (
            0 <= int(trajectory_id) < len(self._trajectories)
        ):
            raise InvalidInputError("trajectory_id", f"must be an id in [0, {len(self._trajectories)})", trajectory_id)
        return self._trajectories[int(trajectory_id)]

    def pair_of(self, trajectory_id: int, segment: int) -> int:
        """Pair id of segment ``segment`` of trajectory ``trajectory_id``."""
        traj = self.trajectory(trajectory_id)
        if isinstance(segment, bool) or not isinstance(segment, (int, np.integer)) or not (0 <= int(segment) < traj.n_pairs):
            raise InvalidInputError("segment", f"must be a segment index in [0, {traj.n_pairs})", segment)
        return traj.first_pair + int(segment)

    def pair_info(self, pair: int) -> tuple[int, int]:
        """``(trajectory id, segment)`` of pair ``pair``."""
        p = int(self._pair_ids(pair, "pair")[0])
        return int(self._traj_of.view[p]), int(self._seg_of.view[p])

    def pairs(self) -> LibraryPairs:
        """All pairs (copies), indexed by pair id: states, actions, trajectory ids, segments,
        times, penalties — e.g. to draw the library with its actions (fig. 3.5)."""
        return LibraryPairs(
            states=self._index.points(),
            actions=self._actions.view.copy(),
            trajectory_ids=self._traj_of.view.copy(),
            segments=self._seg_of.view.copy(),
            times=self._time_of.view.copy(),
            penalties=self._index.penalties(),
        )

    # ------------------------------------------------------------------ growth
    def add_trajectory(
        self,
        states: object,
        actions: object,
        *,
        times: object | None = None,
        label: str = "",
        gains: object | None = None,
    ) -> int:
        """Store a trajectory; returns its id.

        Args:
            states: ``(T+1, 4)`` ``(x, y, dx, dy)`` [m, m/s], ``T >= 1``.
            actions: ``(T, 2)`` planned forces [N].
            times: ``(T+1,)`` non-decreasing [s]; default ``k / 30``.
            label: origin of the trajectory (free text).
            gains: ``(T, 2, 4)`` local feedback gains (:mod:`stack.library.feedback`), or None.
        """
        s = np.asarray(states, dtype=np.float64)
        a = np.asarray(actions, dtype=np.float64)
        if s.ndim != 2 or s.shape[1] != 4 or s.shape[0] < 2:
            raise InvalidInputError("states", "must have shape (T+1, 4) with T >= 1", s.shape)
        T = s.shape[0] - 1
        if a.ndim == 1 and a.shape == (2,) and T == 1:
            a = a.reshape(1, 2)
        if a.shape != (T, 2):
            raise InvalidInputError("actions", f"must have shape ({T}, 2): one action per state but the last", a.shape)
        if not np.all(np.isfinite(s)):
            raise InvalidInputError("states", "must be finite")
        if not np.all(np.isfinite(a)):
            raise InvalidInputError("actions", "must be finite")
        if times is None:
            t = np.arange(T + 1, dtype=np.float64) * DEFAULT_CONTROL_PERIOD_S
        else:
            t = np.asarray(times, dtype=np.float64).reshape(-1)
            if t.shape != (T + 1,):
                raise InvalidInputError("times", f"must have shape ({T + 1},): one time per state", t.shape)
            if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
                raise InvalidInputError("times", "must be finite and non-decreasing")
        if not isinstance(label, str):
            raise InvalidInputError("label", "must be a string", label)
        if gains is not None:
            g = np.asarray(gains, dtype=np.float64)
            if g.shape != (T, 2, 4):
                raise InvalidInputError("gains", f"must have shape ({T}, 2, 4): one gain per action", g.shape)
            if not np.all(np.isfinite(g)):
                raise InvalidInputError("gains", "must be finite")
        else:
            g = None

        n_pairs = T + 1 if self.config.include_final_state else T
        pair_actions = np.vstack([a, a[-1:]]) if self.config.include_final_state else a
        tid = len(self._trajectories)
        first = int(self._index.add(s[:n_pairs])[0])
        self._actions.extend(pair_actions)
        self._traj_of.extend(np.full(n_pairs, tid, dtype=np.int64))
        self._seg_of.extend(np.arange(n_pairs, dtype=np.int64))
        self._time_of.extend(t[:n_pairs])
        pair_gains = np.zeros((n_pairs, 2, 4)) if g is None else (np.concatenate([g, g[-1:]]) if n_pairs > T else g)
        self._gains.extend(pair_gains)
        self._trajectories.append(
            StoredTrajectory(
                trajectory_id=tid, states=_frozen(s), actions=_frozen(a), times=_frozen(t), label=label,
                first_pair=first, n_pairs=n_pairs, gains=None if g is None else _frozen(g),
            )
        )
        return tid

    def set_gains(self, trajectory_id: int, gains: object | None) -> None:
        """Give trajectory ``trajectory_id`` local feedback gains ``(T, 2, 4)`` (``None``: remove
        them), e.g. for a library loaded from a file written without them."""
        traj = self.trajectory(trajectory_id)
        T = traj.actions.shape[0]
        if gains is None:
            g = None
            pair_gains = np.zeros((traj.n_pairs, 2, 4))
        else:
            g = np.asarray(gains, dtype=np.float64)
            if g.shape != (T, 2, 4) or not np.all(np.isfinite(g)):
                raise InvalidInputError("gains", f"must be finite with shape ({T}, 2, 4)", g.shape)
            pair_gains = np.concatenate([g, g[-1:]]) if traj.n_pairs > T else g
        self._gains.view[traj.first_pair : traj.first_pair + traj.n_pairs] = pair_gains
        self._trajectories[traj.trajectory_id] = replace(traj, gains=None if g is None else _frozen(g))

    def add_trace(self, trace: Trace, *, label: str = "") -> int:
        """Store the states (true states when recorded), actions and times of a recorded
        :class:`~stack.maze.trace.Trace`; returns the trajectory id."""
        if not isinstance(trace, Trace):
            raise InvalidInputError("trace", "must be a stack.maze.trace.Trace", type(trace).__name__)
        return self.add_trajectory(trace.states, trace.actions, times=trace.t, label=label or trace.maze_name)

    # ------------------------------------------------------------------ discounts
    def discount_segments(self, pairs: object, amount: float | None = None) -> np.ndarray:
        """Discount segments (§3.3.1): add ``amount`` (default ``config.discount``) to the penalty
        of each *distinct* pair in ``pairs``. Returns the distinct pair ids discounted."""
        amt = self.config.discount if amount is None else amount
        if isinstance(amt, bool) or not isinstance(amt, (int, float, np.floating, np.integer)) or not (
            math.isfinite(float(amt)) and float(amt) >= 0
        ):
            raise InvalidInputError("amount", "must be a non-negative finite number", amount)
        ids = np.unique(self._pair_ids(pairs, "pairs"))
        if ids.size:
            self._index.add_penalty(ids, float(amt))
        return ids

    def set_penalties(self, pairs: object, values: object) -> None:
        """Set the discount penalties of ``pairs`` (e.g. ``0`` to forget discounts)."""
        self._index.set_penalty(self._pair_ids(pairs, "pairs"), values)

    def penalties(self, pairs: object | None = None) -> np.ndarray:
        """Current penalties of all pairs (by pair id) or of ``pairs``."""
        return self._index.penalties(None if pairs is None else self._pair_ids(pairs, "pairs"))

    def _pair_ids(self, pairs: object, field_name: str) -> np.ndarray:
        arr = np.asarray(pairs)
        if arr.ndim == 0:
            arr = arr.reshape(1)
        if arr.size == 0:
            return np.zeros(0, dtype=np.int64)
        if arr.ndim != 1 or arr.dtype.kind not in "iu":
            raise InvalidInputError(field_name, "must be integer pair ids", pairs)
        arr = arr.astype(np.int64)
        if arr.min() < 0 or arr.max() >= len(self):
            raise InvalidInputError(field_name, f"pair ids must lie in [0, {len(self)})", pairs)
        return arr

    # ------------------------------------------------------------------ lookups
    def _require_pairs(self) -> None:
        if len(self) == 0:
            raise InvalidInputError("library", "is empty: add a trajectory first")

    def lookup(self, state: object, *, t_s: float = math.nan) -> Lookup:
        """The pair nearest to ``state`` ``(4,)`` [m, m/s] and its planned action."""
        self._require_pairs()
        q = np.array(state, dtype=np.float64).reshape(-1)
        if q.shape != (4,):
            raise InvalidInputError("state", "must be four numbers (x, y, dx, dy)", q.shape)
        nb = self._index.lookup(q)
        p = nb.id
        return Lookup(
            pair=p,
            trajectory_id=int(self._traj_of.view[p]),
            segment=int(self._seg_of.view[p]),
            distance=nb.distance,
            plain_distance=nb.plain_distance,
            penalty=nb.penalty,
            query=q,
            stored_state=self._index.points(p)[0],
            action=self._actions.view[p].copy(),
            t_s=float(t_s),
            gain=self._gains.view[p].copy(),
        )

    def action_for(self, state: object) -> np.ndarray:
        """The planned action ``(2,)`` [N] of the pair nearest to ``state``."""
        self._require_pairs()
        p, _ = self._index.query(state)
        return self._actions.view[p].copy()

    def lookup_batch(self, states: object) -> BatchLookup:
        """Lookups of ``states (N, 4)`` at once."""
        self._require_pairs()
        S = np.asarray(states, dtype=np.float64)
        if S.ndim != 2 or S.shape[1] != 4:
            raise InvalidInputError("states", "must have shape (N, 4)", S.shape)
        ids, eff, plain = self._index.query_batch(S, return_plain=True)
        return BatchLookup(
            pairs=ids,
            trajectory_ids=self._traj_of.view[ids].copy(),
            segments=self._seg_of.view[ids].copy(),
            distances=eff,
            plain_distances=plain,
            actions=self._actions.view[ids].copy(),
        )

    def actions_for(self, states: object) -> np.ndarray:
        """Planned actions ``(N, 2)`` [N] of the pairs nearest to ``states (N, 4)``."""
        return self.lookup_batch(states).actions


class LibraryPolicy:
    """The trajectory library as a policy: observation -> planned action of the nearest pair.

    Uses ``observation.state`` (what the controller sees). With ``feedback=True`` the action is the
    nearest pair's planned action plus its local linear correction, ``u_k - K_k (x - x_k)``,
    clipped per axis to ``[-max_force_n, max_force_n]`` (:mod:`stack.library.feedback`); pairs
    without gains give their planned action unchanged. Every call is recorded in
    :attr:`history` (and the latest in :attr:`last_lookup`) so that, after a failed trial, the
    segments selected leading up to the failure can be discounted
    (``library.discount_segments(policy.used_pairs())``, §3.3.1). The library may grow between
    (or during) episodes; the policy always looks up its current contents.

    Args:
        library: the library to look up.
        record: keep the full :attr:`history` (``last_lookup`` is always kept).
        feedback: add the nearest pair's local feedback correction.
        max_force_n: per-axis bound of the corrected force [N] (used with ``feedback``).
    """

    def __init__(self, library: TrajectoryLibrary, *, record: bool = True, feedback: bool = False,
                 max_force_n: float = 0.007) -> None:
        if not isinstance(library, TrajectoryLibrary):
            raise InvalidInputError("library", "must be a TrajectoryLibrary", type(library).__name__)
        if not isinstance(feedback, bool):
            raise InvalidInputError("feedback", "must be a bool", feedback)
        if isinstance(max_force_n, bool) or not (math.isfinite(max_force_n) and max_force_n > 0):
            raise InvalidInputError("max_force_n", "must be a positive finite number", max_force_n)
        self.library = library
        self.record = bool(record)
        self.feedback = feedback
        self.max_force_n = float(max_force_n)
        self.history: list[Lookup] = []
        self.last_lookup: Lookup | None = None

    def __call__(self, observation: MazeObservation) -> np.ndarray:
        look = self.library.lookup(observation.state, t_s=observation.t_s)
        self.last_lookup = look
        if self.record:
            self.history.append(look)
        if not self.feedback:
            return look.action.copy()
        correction = look.gain @ (look.query - look.stored_state)
        return np.clip(look.action - correction, -self.max_force_n, self.max_force_n)

    def reset(self) -> None:
        """Forget the recorded lookups (call between episodes)."""
        self.history.clear()
        self.last_lookup = None

    def used_pairs(self, *, since_t_s: float | None = None, last: int | None = None) -> np.ndarray:
        """Distinct pairs selected in the recorded calls, in order of first use: all of them, those
        at observation times ``>= since_t_s`` [s], and/or only those of the ``last`` calls."""
        hist = self.history
        if last is not None:
            if isinstance(last, bool) or not isinstance(last, (int, np.integer)) or last < 0:
                raise InvalidInputError("last", "must be a non-negative integer", last)
            hist = hist[len(hist) - int(last):] if last else []
        if since_t_s is not None:
            hist = [h for h in hist if h.t_s >= since_t_s]
        seen: dict[int, None] = {}
        for h in hist:
            seen.setdefault(h.pair, None)
        return np.fromiter(seen, dtype=np.int64, count=len(seen))

    def action_origins(self) -> np.ndarray:
        """``(calls, 2)`` positions [m] at which each returned action was planned (the stored
        states' positions), for :class:`~stack.maze.trace.Trace` ``action_origins`` (fig. 3.7)."""
        if not self.history:
            return np.zeros((0, 2))
        return np.array([h.position for h in self.history])

    def history_arrays(self) -> dict[str, np.ndarray]:
        """The recorded calls as arrays: ``t_s``, ``pairs``, ``trajectory_ids``, ``segments``,
        ``distances``, ``plain_distances``, ``queries (n, 4)``, ``stored_states (n, 4)``,
        ``actions (n, 2)``."""
        h = self.history
        return {
            "t_s": np.array([x.t_s for x in h], dtype=np.float64),
            "pairs": np.array([x.pair for x in h], dtype=np.int64),
            "trajectory_ids": np.array([x.trajectory_id for x in h], dtype=np.int64),
            "segments": np.array([x.segment for x in h], dtype=np.int64),
            "distances": np.array([x.distance for x in h], dtype=np.float64),
            "plain_distances": np.array([x.plain_distance for x in h], dtype=np.float64),
            "queries": np.array([x.query for x in h], dtype=np.float64).reshape(-1, 4),
            "stored_states": np.array([x.stored_state for x in h], dtype=np.float64).reshape(-1, 4),
            "actions": np.array([x.action for x in h], dtype=np.float64).reshape(-1, 2),
        }
