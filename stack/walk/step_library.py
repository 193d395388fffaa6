"""A library of footsteps instead of replanning (thesis §3.4.2).

Every plan's steps go into the library, each indexed by the world positions of the four feet at
its start. After each step (and at start-up) the robot takes the step whose start is nearest by
the **sum of the four feet's Euclidean distances**; only when that step is unsafe or unreachable
does it stop, plan, and add the new plan (earlier plans stay usable).

Experience (§3.4.2): a step selected again while it is among the last few steps taken is
executed more slowly; a step selected more than a set number of times in one trial gets a
penalty added to its distance, chosen so that from the same state the second-best step wins.

The library persists in the store of stored behaviours (``docs/store.md``, domain ``dog``, kind
``step``), bound to one terrain (name and content hash) and one goal region: every step keeps
its start stance, leg, foothold (touch-down), lift-off point, the planned time series of joint
angles and body pose, and the goal it was planned for. A plan's steps are appended in one
transaction, so crossings from many starts accumulate across runs and processes.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Collection, Mapping

import numpy as np

from stack.errors import InvalidInputError
from stack.walk.crossing import PlannedStep, StepSource
from stack.walk.executor import OUTCOME_DONE

__all__ = [
    "StepLibraryConfig",
    "StepLibrary",
    "LibrarySource",
    "stance_distances",
    "open_step_store",
    "open_library_source",
    "load_step_library",
    "append_plan_to_store",
    "planned_step_data",
    "STEP_PLANNER_LABEL",
]

#: Two stances (or a foothold and a foot) this close in every coordinate are the same [m].
_SAME_STANCE_M = 1e-6

#: The ``planner`` label of steps from the footstep planner in the store.
STEP_PLANNER_LABEL = "footstep"


def stance_distances(stances: np.ndarray, stance: np.ndarray) -> np.ndarray:
    """``(N,)`` sum over the four feet of the Euclidean distance [m] between ``stance (4, 3)``
    and each of ``stances (N, 4, 3)`` (thesis §3.4.2's lookup metric)."""
    d = np.asarray(stances, dtype=np.float64) - np.asarray(stance, dtype=np.float64)[None]
    return np.sqrt(np.einsum("nfk,nfk->nf", d, d)).sum(axis=1)


@dataclass(frozen=True, kw_only=True)
class StepLibraryConfig:
    """The library's experience rules (thesis §3.4.2; the thesis gives no numbers).

    Attributes:
        recent_window: how many of the last steps taken are remembered; a step selected again
            while among them is slowed down; 3.
        slow_factor: a slowed-down step takes this many times its planned duration; 1.5.
        max_selections: a step selected more than this many times in one trial gets a penalty; 2.
        penalty_margin_m: the penalty exceeds the gap to the second-best step by this [m]; 0.005.
        kdtree_min_steps: from this many steps on, the lookup prunes with a kd-tree (exact, see
            :meth:`StepLibrary.nearest`); 512.
        max_distance_m: *not in the thesis*: a nearest step whose start is farther than this
            (sum of the four foot distances) [m] is not taken: the robot plans instead; ``None``
            (default): the thesis' rule, any nearest step that passes the safety monitor.
        max_foot_distance_m: *not in the thesis*: only steps whose start has every foot within
            this of the current one [m] are candidates (the sum of distances lets a step whose
            start assumes one foot already moved win when the others match well); ``None``
            (default): no such limit.
        gait_mismatch_m: *not in the thesis*: added to the distance of steps whose flight leg is
            not the one the gait sequence expects next [m]; 0 (default: the thesis' lookup).
        candidates: *not in the thesis*: how many steps, nearest first, the safety monitor may
            reject from one stance before the robot plans; 1 (default): the thesis' rule, plan as
            soon as the nearest step is unsafe or unreachable.
        fallback_same_leg: *not in the thesis*: once a step was rejected from a stance, offer
            only steps of the leg the gait sequence expects next (with ``candidates`` > 1; other
            legs' steps from other plans led into stances without a plan); False.
        other_legs_after_incircle: *not in the thesis*: once the safety monitor rejected a step
            for the in-circle of its support triangle (no step of that leg can pass from the
            stance), offer the nearest steps of the other legs (with ``candidates`` > 1; this
            overrides ``fallback_same_leg`` at that stance); False.
        candidates_after_early_end: *not in the thesis*: how many steps the monitor may reject
            from the stance right after a step that ended early (a caught tip, no touch-down);
            ``None`` (default): ``candidates``. The stored steps of the next legs assume the
            early-ended foot reached its target (traced: a hind foot put down 8.6 cm short, the
            library took the plan's next two steps, and no plan existed from the stance they
            left; ``docs/step_library.md``).
        lookup_after_recovery: after the steps of a recovery plan (``CrossingConfig.
            recovery_incircle_radius_m``, our addition) look up the library with the ordinary
            safety monitor before planning (thesis §3.4.2: plan only when the selected step is
            unsafe); False: plan at once, as sequential execution does.
        skip_in_place: never select a step that puts its foot back where it was when its plan's
            next step starts from the same stance (thesis §3.4.3: "sometimes it is not possible to
            move a foot forward so it is stepped in place. In such a case, the trajectory library
            can skip a step"); True. Both steps' starts are the same, so the lookup ties; with the
            tie to the in-place step, that step stayed the nearest after it was taken and was
            taken again, slowed down, until its penalty let the next one win (three in-place steps
            where the plan had one). False: the in-place step wins the tie.
    """

    recent_window: int = 3
    slow_factor: float = 1.5
    max_selections: int = 2
    penalty_margin_m: float = 0.005
    kdtree_min_steps: int = 512
    max_distance_m: float | None = None
    max_foot_distance_m: float | None = None
    gait_mismatch_m: float = 0.0
    candidates: int = 1
    fallback_same_leg: bool = False
    other_legs_after_incircle: bool = False
    candidates_after_early_end: int | None = None
    lookup_after_recovery: bool = False
    skip_in_place: bool = True

    def __post_init__(self) -> None:
        for name, low in (("recent_window", 0), ("max_selections", 1), ("kdtree_min_steps", 1), ("candidates", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise InvalidInputError(name, f"must be an integer >= {low}", v)
        v = self.candidates_after_early_end
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
            raise InvalidInputError("candidates_after_early_end", "must be an integer >= 1 or None", v)
        for name in ("fallback_same_leg", "other_legs_after_incircle", "lookup_after_recovery", "skip_in_place"):
            if not isinstance(getattr(self, name), bool):
                raise InvalidInputError(name, "must be true or false", getattr(self, name))
        v = self.slow_factor
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 1.0:
            raise InvalidInputError("slow_factor", "must be a number >= 1", v)
        v = self.penalty_margin_m
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0.0:
            raise InvalidInputError("penalty_margin_m", "must be a positive number [m]", v)
        v = self.gait_mismatch_m
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0.0:
            raise InvalidInputError("gait_mismatch_m", "must be a number >= 0 [m]", v)
        v = self.max_foot_distance_m
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0.0):
            raise InvalidInputError("max_foot_distance_m", "must be a positive number [m] or None", v)
        v = self.max_distance_m
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0.0):
            raise InvalidInputError("max_distance_m", "must be a positive number [m] or None", v)


class StepLibrary:
    """Steps indexed by their start stance, with the §3.4.2 selection rules.

    Arrays (``N`` steps): ``stances (N, 4, 3)`` start stances [m], ``legs (N,)``, ``targets
    (N, 3)`` footholds [m], ``next_targets (N, 3)`` the plan's following foothold (NaN at a plan's
    end), ``plan_ids (N,)``, ``behavior_ids (N,)`` (store ids, -1 if not stored), ``penalties
    (N,)`` [m] (per trial), ``in_place (N,)`` bool: steps that put their foot back where it was
    while their plan's next step starts from the same stance (skipped with
    ``config.skip_in_place``).
    """

    def __init__(self, config: StepLibraryConfig = StepLibraryConfig()) -> None:
        self.config = config
        self.stances = np.zeros((0, 4, 3))
        self.legs = np.zeros(0, dtype=np.int64)
        self.targets = np.zeros((0, 3))
        self.next_targets = np.zeros((0, 3))
        self.plan_ids = np.zeros(0, dtype=np.int64)
        self.behavior_ids = np.zeros(0, dtype=np.int64)
        self.penalties = np.zeros(0)
        self.in_place = np.zeros(0, dtype=bool)
        self._tree = None
        self._tree_n = 0
        self._last_gap: float | None = None
        self.new_trial()

    def __len__(self) -> int:
        return int(self.legs.shape[0])

    # ------------------------------------------------------------------ contents
    def add_steps(self, stances: Any, legs: Any, targets: Any, *, next_targets: Any = None, plan_id: int = 0,
                  behavior_ids: Any = None) -> np.ndarray:
        """Append steps, consecutive steps of one plan in plan order; returns their indices."""
        s = np.asarray(stances, dtype=np.float64).reshape(-1, 4, 3)
        k = s.shape[0]
        lg = np.asarray(legs, dtype=np.int64).reshape(k)
        t = np.asarray(targets, dtype=np.float64).reshape(k, 3)
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(t))):
            raise InvalidInputError("steps", "stances and targets must be finite [m]")
        if np.any((lg < 0) | (lg > 3)):
            raise InvalidInputError("legs", "must be leg indices 0-3", lg.tolist())
        nt = np.full((k, 3), np.nan) if next_targets is None else np.asarray(next_targets, dtype=np.float64).reshape(k, 3)
        bids = np.full(k, -1, dtype=np.int64) if behavior_ids is None else np.asarray(behavior_ids, dtype=np.int64).reshape(k)
        n0 = len(self)
        self.stances = np.concatenate([self.stances, s])
        self.legs = np.concatenate([self.legs, lg])
        self.targets = np.concatenate([self.targets, t])
        self.next_targets = np.concatenate([self.next_targets, nt])
        self.plan_ids = np.concatenate([self.plan_ids, np.full(k, int(plan_id), dtype=np.int64)])
        self.behavior_ids = np.concatenate([self.behavior_ids, bids])
        self.penalties = np.concatenate([self.penalties, np.zeros(k)])
        self.counts = np.concatenate([self.counts, np.zeros(k, dtype=np.int64)])
        # a step in place: its foothold is where its foot already stands, and the plan's next
        # step starts from the same stance (the lookup cannot tell them apart)
        moved = np.linalg.norm(t - s[np.arange(k), lg], axis=1)
        same_next = np.zeros(k, dtype=bool)
        if k > 1:
            same_next[:-1] = np.abs(s[1:] - s[:-1]).reshape(k - 1, 12).max(axis=1) <= _SAME_STANCE_M
        self.in_place = np.concatenate([self.in_place, (moved <= _SAME_STANCE_M) & same_next])
        return np.arange(n0, n0 + k)

    def add_plan(self, plan: Any, *, plan_id: int | None = None, behavior_ids: Any = None) -> np.ndarray:
        """Append the steps of a :class:`planners.footstep.FootstepPlan` (start stance of step i =
        ``plan.stances[i]``)."""
        n = len(plan.legs)
        if n == 0:
            return np.zeros(0, dtype=np.int64)
        targets = np.asarray(plan.targets, dtype=np.float64)
        nxt = np.full((n, 3), np.nan)
        nxt[:-1] = targets[1:]
        pid = (int(self.plan_ids.max()) + 1 if len(self) else 0) if plan_id is None else plan_id
        return self.add_steps(np.asarray(plan.stances)[:n], plan.legs, targets, next_targets=nxt, plan_id=pid,
                              behavior_ids=behavior_ids)

    # ------------------------------------------------------------------ lookup
    def distances(self, stance: Any, expected_leg: int | None = None,
                  only_leg: int | Collection[int] | None = None) -> np.ndarray:
        """``(N,)`` lookup values: sum of foot distances [m] plus each step's penalty (``inf`` for
        skipped steps in place, for steps with a foot farther than ``max_foot_distance_m``, and
        for steps of another flight leg than ``only_leg`` (one leg or several) when it is given)."""
        d = self.stances - np.asarray(stance, dtype=np.float64)[None]
        per_foot = np.sqrt(np.einsum("nfk,nfk->nf", d, d))
        values = per_foot.sum(axis=1) + self._offsets()
        if self.config.max_foot_distance_m is not None:
            values = np.where(per_foot.max(axis=1) <= self.config.max_foot_distance_m, values, np.inf)
        if expected_leg is not None and self.config.gait_mismatch_m > 0.0:
            values = values + np.where(self.legs == int(expected_leg), 0.0, self.config.gait_mismatch_m)
        if only_leg is not None:
            legs = [int(only_leg)] if isinstance(only_leg, (int, np.integer)) else [int(v) for v in only_leg]
            values = np.where(np.isin(self.legs, legs), values, np.inf)
        return values

    def nearest(self, stance: Any, k: int = 2, expected_leg: int | None = None,
                only_leg: int | Collection[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The ``k`` best steps from ``stance``: ``(indices, values)``, values ascending, ties to
        the lower index. Exact: with a kd-tree over the 12-D stances (from ``kdtree_min_steps``
        steps), since the sum of the four foot distances is at least the 12-D Euclidean distance
        and penalties are ≥ 0, every step that can beat the k-th best of the 12-D nearest
        candidates lies within that value in 12-D; only those are evaluated exactly."""
        s = np.asarray(stance, dtype=np.float64)
        n = len(self)
        if n == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        k = min(k, n)
        if (n < self.config.kdtree_min_steps or self.config.max_foot_distance_m is not None
                or (expected_leg is not None and self.config.gait_mismatch_m > 0.0) or only_leg is not None):
            values = self.distances(s, expected_leg, only_leg)
            order = np.lexsort((np.arange(n), values))[:k]
            return order, values[order]
        tree = self._kdtree()
        q = s.reshape(12)
        _, cand = tree.query(q, k=min(n, max(8, 4 * k)))
        cand = np.atleast_1d(cand)
        vals = stance_distances(self.stances[cand], s) + self._offsets(cand)
        bound = float(np.sort(vals)[k - 1])
        if not math.isfinite(bound):  # fewer than k usable steps among the candidates: look at all
            values = self.distances(s)
            order = np.lexsort((np.arange(n), values))[:k]
            return order, values[order]
        inside = np.asarray(tree.query_ball_point(q, r=bound * (1 + 1e-12) + 1e-15), dtype=np.int64)
        inside = np.union1d(inside, cand)
        values = stance_distances(self.stances[inside], s) + self._offsets(inside)
        order = np.lexsort((inside, values))[:k]
        return inside[order], values[order]

    def _offsets(self, idx: np.ndarray | None = None) -> np.ndarray:
        """What the lookup adds to the distance of steps ``idx`` (all: ``None``) [m]: the
        penalties, ``inf`` for skipped steps in place."""
        sel = slice(None) if idx is None else idx
        off = self.penalties[sel]
        if self.config.skip_in_place:
            off = np.where(self.in_place[sel], np.inf, off)
        return off

    def _kdtree(self):
        if self._tree is None or self._tree_n != len(self):
            from scipy.spatial import cKDTree

            self._tree = cKDTree(self.stances.reshape(-1, 12))
            self._tree_n = len(self)
        return self._tree

    # ------------------------------------------------------------------ experience (§3.4.2)
    def new_trial(self) -> None:
        """Forget the per-trial experience (selection counts, penalties, recent steps)."""
        self.counts = np.zeros(len(self), dtype=np.int64) if hasattr(self, "legs") else np.zeros(0, dtype=np.int64)
        self.penalties = np.zeros(len(self))
        self.recent: deque[int] = deque(maxlen=max(1, self.config.recent_window))

    def select(self, stance: Any, *, record: bool = True, expected_leg: int | None = None,
               exclude: Collection[int] = (),
               only_leg: int | Collection[int] | None = None) -> tuple[int, float, float] | None:
        """Select the step to take from ``stance``: ``(index, slow_factor, value)`` or None when the
        library is empty (or the nearest step is beyond ``max_distance_m``). The step is slowed
        down if it is among the last ``recent_window`` steps taken. ``record``: count it as taken
        now (:meth:`record_taken`); the crossing's source records a step only once it has passed
        the safety monitor and been executed. ``exclude``: steps not to select (the ones the
        safety monitor rejected from this stance); the best of the others is selected."""
        skip = set(int(i) for i in exclude)
        idx, vals = self.nearest(stance, k=2 + len(skip), expected_leg=expected_leg, only_leg=only_leg)
        if skip:
            keep = np.array([int(i) not in skip for i in idx], dtype=bool)
            idx, vals = idx[keep], vals[keep]
        if len(idx) == 0:
            return None
        if not np.isfinite(vals[0]):
            return None
        if self.config.max_distance_m is not None and float(vals[0]) > self.config.max_distance_m:
            return None
        i = int(idx[0])
        slow = self.config.slow_factor if (self.config.recent_window > 0 and i in self.recent) else 1.0
        self._last_gap = float(vals[1] - vals[0]) if len(idx) > 1 and np.isfinite(vals[1]) else None
        if record:
            self.record_taken(i, self._last_gap)
        return i, slow, float(vals[0])

    def record_taken(self, index: int, gap_m: float | None) -> None:
        """Step ``index`` was taken: count it, remember it among the recent steps, and once it has
        been taken more than ``max_selections`` times in this trial add a penalty of ``gap_m``
        (its lead over the second-best step at the stance it was selected from) plus
        ``penalty_margin_m``, so that from there the second-best step wins next time (§3.4.2).
        With no second-best step (a library of one step) the penalty is infinite: the step is
        out for the rest of the trial and the robot plans instead of repeating it."""
        self.counts[index] += 1
        if self.counts[index] > self.config.max_selections:
            self.penalties[index] += math.inf if gap_m is None else gap_m + self.config.penalty_margin_m
        self.recent.append(int(index))

    def step(self, index: int) -> PlannedStep:
        nt = self.next_targets[index]
        return PlannedStep(leg=int(self.legs[index]), target=self.targets[index].copy(),
                           next_target=None if np.any(np.isnan(nt)) else nt.copy(), key=int(index))


class LibrarySource(StepSource):
    """The step library as the crossing's step source (thesis §3.4.2).

    ``store`` (optional, a :class:`~stack.store.BehaviorStore` of domain ``dog``): new plans are
    appended to it; ``step_data(plan) -> list of array dicts`` gives each step's stored arrays
    (the planned time series); without it only stance, leg, lift-off and touch-down are stored.
    """

    def __init__(self, library: StepLibrary | None = None, *, store: Any = None,
                 step_data: Callable[[Any], list[Mapping[str, np.ndarray]]] | None = None,
                 goal: Mapping[str, Any] | None = None) -> None:
        self.library = library if library is not None else StepLibrary()
        self.store = store
        self.step_data = step_data
        self.goal = dict(goal) if goal is not None else {}
        self.selections: list[int] = []
        self.plans_added = 0
        self._pending: tuple[int, float | None] | None = None
        self._unsafe: list[int] = []  # steps the safety monitor rejected from the current stance
        self._blocked_legs: set[int] = set()  # legs whose support triangle failed the in-circle rule here
        self._early_end = False  # the last step taken ended early (a caught tip, no touch-down)

    @property
    def replan_after_recovery(self) -> bool:  # type: ignore[override]
        """Plan at once after a recovery plan's steps unless ``config.lookup_after_recovery``."""
        return not self.library.config.lookup_after_recovery

    def next_step(self, stance: np.ndarray, expected_leg: int) -> PlannedStep | None:
        """The nearest step from ``stance`` that the safety monitor has not rejected from it (at
        most ``config.candidates`` are offered per stance; then None: plan)."""
        cfg = self.library.config
        limit = cfg.candidates
        if self._early_end and cfg.candidates_after_early_end is not None:
            limit = cfg.candidates_after_early_end
        if len(self._unsafe) >= limit:
            return None
        only: int | tuple[int, ...] | None = expected_leg if (self._unsafe and cfg.fallback_same_leg) else None
        if self._blocked_legs and cfg.other_legs_after_incircle:
            # the support triangle of a rejected leg is too small for any of its steps: offer the
            # other legs' steps (sequential execution's replan starts with another leg there)
            only = tuple(v for v in range(4) if v not in self._blocked_legs)
        got = self.library.select(stance, record=False, expected_leg=expected_leg, exclude=self._unsafe, only_leg=only)
        if got is None:
            return None
        i, slow, _ = got
        self._pending = (i, self.library._last_gap)
        self.selections.append(i)
        st = self.library.step(i)
        return PlannedStep(leg=st.leg, target=st.target, next_target=st.next_target, key=i, slow_factor=slow)

    def _new_stance(self, *, early_end: bool) -> None:
        """Forget what the monitor rejected from the last stance (a step was taken or a plan added)."""
        self._unsafe.clear()
        self._blocked_legs.clear()
        self._early_end = early_end

    def unsafe(self, step: PlannedStep, reason: str = "") -> None:
        """The safety monitor rejected ``step`` from the current stance: the next lookup from it
        skips it (until a step is executed or a plan added). ``reason`` ``"incircle"``: the support
        triangle of the step's leg is too small, so no step of that leg can pass from here."""
        self._unsafe.append(int(step.key))
        if reason == "incircle":
            self._blocked_legs.add(int(step.leg))

    def step_done(self, step: PlannedStep, outcome: str) -> None:
        """An executed step counts as taken (a step the safety monitor rejected does not)."""
        self._new_stance(early_end=outcome != OUTCOME_DONE)
        pending = getattr(self, "_pending", None)
        if pending is not None and pending[0] == step.key:
            self.library.record_taken(*pending)
        self._pending = None

    def add_plan(self, plan: Any) -> None:
        bids = None
        if self.store is not None:
            bids = append_plan_to_store(self.store, plan, step_data=self.step_data, goal=self.goal)
        self.library.add_plan(plan, behavior_ids=bids)
        self.plans_added += 1
        self._new_stance(early_end=False)
        # the new plan's first step starts exactly at this stance: it must win the next lookup
        # even where a penalty sits on an older step; clear the recent memory of old steps so the
        # fresh step is not slowed down.
        self.library.recent.clear()

    def close(self) -> None:
        if self.store is not None:
            self.store.close()
            self.store = None


# --------------------------------------------------------------------------- persistence
def open_step_store(path: str | Path, *, terrain_name: str, terrain_hash: str, goal_xy: Any, goal_radius_m: float,
                    create: bool = True):
    """Open (or create) the step library file bound to one terrain and one goal region.

    Raises:
        stack.store.StoreBindingError: the file serves another terrain or goal (one line naming
            the difference; the file is left untouched).
    """
    from stack.store import BehaviorStore

    gx, gy = (float(v) for v in goal_xy)
    goal = {"center_m": [round(gx, 6), round(gy, 6)], "radius_m": round(float(goal_radius_m), 6)}
    binding = dict(domain="dog", layout_name=terrain_name, layout_hash=terrain_hash, goal=goal)
    if create:
        return BehaviorStore.open_or_create(path, **binding)
    return BehaviorStore.open(path, **binding)


def load_step_library(store: Any, config: StepLibraryConfig = StepLibraryConfig()) -> StepLibrary:
    """A :class:`StepLibrary` with every step of ``store`` (plans keep their ids and order)."""
    lib = StepLibrary(config)
    rows = list(store.behaviors("step", names=("stance", "touchdown", "leg", "next_target", "has_next")))
    if not rows:
        return lib
    stances = np.stack([r.arrays["stance"] for r in rows])
    targets = np.stack([r.arrays["touchdown"] for r in rows])
    legs = np.array([int(r.arrays["leg"][0]) for r in rows])
    nxt = np.stack([r.arrays["next_target"] if bool(r.arrays["has_next"][0]) else np.full(3, np.nan) for r in rows])
    plan_ids = np.array([int(r.meta.get("plan", 0)) for r in rows])
    for pid in np.unique(plan_ids):
        m = plan_ids == pid
        lib.add_steps(stances[m], legs[m], targets[m], next_targets=nxt[m], plan_id=int(pid),
                      behavior_ids=np.array([r.id for r, k in zip(rows, m) if k]))
    return lib


def append_plan_to_store(store: Any, plan: Any, *, step_data: Callable[[Any], list[Mapping[str, np.ndarray]]] | None = None,
                         goal: Mapping[str, Any] | None = None, origin: str = "replan") -> list[int]:
    """Append a plan's steps to ``store`` in one transaction; returns their behaviour ids."""
    n = len(plan.legs)
    if n == 0:
        return []
    extra = step_data(plan) if step_data is not None else [{} for _ in range(n)]
    existing = [b.meta.get("plan", 0) for b in store.behaviors("step", names=("leg",))]
    plan_id = (max(existing) + 1) if existing else 0
    targets = np.asarray(plan.targets, dtype=np.float64)
    items = []
    for i in range(n):
        stance = np.asarray(plan.stances[i], dtype=np.float64)
        leg = int(plan.legs[i])
        has_next = i + 1 < n
        nxt = targets[i + 1] if has_next else targets[i]  # the store keeps finite arrays only
        arrays = {"stance": stance, "liftoff": stance[leg], "touchdown": targets[i], "leg": np.array([leg]),
                  "next_target": nxt, "has_next": np.array([has_next]), **extra[i]}
        items.append(dict(kind="step", planner=STEP_PLANNER_LABEL, origin=origin, arrays=arrays,
                          meta={"plan": plan_id, "index": i, "goal": dict(goal or {})}))
    return store.add_behaviors(items)


def planned_step_data(heightmap: Any, plan: Any, *, body_start: Any, config: Any = None,
                      dt_s: float = 0.01) -> list[dict[str, np.ndarray]]:
    """The stored time series of each step of ``plan`` (chapter 4 needs them): the appendix A
    trajectories of the plan's steps chained from ``body_start`` (each starts where the last
    ended, with its velocity), sampled every ``dt_s``: ``times (T,)`` [s], ``joint_angles (T, 12)``
    [rad] (0 where a leg is out of reach, see ``reachable``), ``body_pose (T, 7)`` [m, xyzw],
    ``feet (T, 4, 3)`` [m], ``reachable (T, 4)``, ``in_flight (T,)``."""
    from stack.walk.executor import ExecutorConfig
    from stack.walk.step_trajectory import plan_step

    cfg = config if config is not None else ExecutorConfig()
    out = []
    body, v0 = body_start, None
    n = len(plan.legs)
    targets = np.asarray(plan.targets, dtype=np.float64)
    for i in range(n):
        nxt = targets[i + 1] if i + 1 < n else None
        traj = plan_step(heightmap, np.asarray(plan.stances[i]), int(plan.legs[i]), targets[i], body_start=body,
                         next_target=nxt, body_config=cfg.body_targets, timing=cfg.timing, body_start_velocity_m_s=v0)
        d = traj.sample(dt_s)
        q = np.where(np.isfinite(d["joint_angles"]), d["joint_angles"], 0.0)
        out.append({"times": d["times_s"], "joint_angles": q,
                    "body_pose": np.column_stack([d["body_positions_in_world"], d["body_quaternions_xyzw"]]),
                    "feet": d["feet_in_world"], "reachable": d["reachable"], "in_flight": d["in_flight"]})
        body = traj.body_pose_at(traj.duration_s)
        v0 = np.asarray(traj.body_end_velocity_m_s)
    return out


def open_library_source(path: str | Path, *, heightmap: Any, terrain_name: str, goal_xy: Any, goal_radius_m: float,
                        config: StepLibraryConfig = StepLibraryConfig(), body_start: Any = None) -> LibrarySource:
    """The step library at ``path`` as a crossing's step source: opened (or created) for this
    terrain (name and content hash) and goal region, its steps loaded, new plans appended with
    their planned time series (:func:`planned_step_data`).

    Raises:
        stack.store.StoreBindingError: the file serves another terrain or goal.
    """
    store = open_step_store(path, terrain_name=terrain_name, terrain_hash=heightmap.content_hash(),
                            goal_xy=goal_xy, goal_radius_m=goal_radius_m)
    try:
        library = load_step_library(store, config)
    except BaseException:
        store.close()
        raise
    gx, gy = (float(v) for v in goal_xy)
    source = LibrarySource(library, store=store, goal={"xy_m": [gx, gy], "radius_m": float(goal_radius_m)})
    state = {"body": body_start}

    def step_data(plan: Any) -> list[dict[str, np.ndarray]]:
        from stack.dog.model import BodyPose
        from stack.walk.body_targets import body_rotation_from_feet

        body = state["body"]
        if body is None:
            s0 = np.asarray(plan.stances[0])
            centre = s0.mean(axis=0)
            body = BodyPose.from_rotation([centre[0], centre[1], centre[2] + 0.1354], body_rotation_from_feet(s0, int(plan.legs[0])))
        return planned_step_data(heightmap, plan, body_start=body)

    source.step_data = step_data
    return source
