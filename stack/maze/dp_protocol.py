"""The computation measurement of thesis §2.4 and a disk cache of solved training mazes.

**Protocol** (:func:`run_protocol`): from the initial values (value iteration) or from an initial
policy (generalized policy iteration, §2.3.3), do 200 dynamic-programming sweeps, then a trial
(2100-step limit) with the greedy policy (GPI: its current policy), then alternately 50 more
sweeps and a trial, up to 1000 sweeps. The computation of a method is the number of value backups
(:class:`planners.dp.BackupCounter`) done before its first successful trial; the trial rewards
against the backups are the curve of fig. 2.3. All the numbers are :class:`ProtocolConfig`
fields.

**Cache** (:func:`solve_value_iteration`): value iteration of a (training) maze for a fixed number
of sweeps, its greedy policy, goal weights and a trial, stored as ``.npz`` under a caller-given
directory, keyed by the maze's content hash and the DP configuration, written atomically and
checked on load (corrupt files are recomputed, or refused with ``on_corrupt="raise"``).

See ``docs/dp.md``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from planners.dp import (
    DEFAULT_FULL_BACKUP_FRACTION,
    DEFAULT_INFORMED_THRESHOLD,
    BackupCounter,
    GPIStats,
    RegularGrid,
    greedy_policy,
)
from stack._files import write_npz_atomic
from stack.errors import InvalidInputError
from stack.maze.dp import TRIAL_MAX_STEPS, MazeDP, MazeDPConfig, TrialResult, build_maze_dp
from stack.maze.layout import Maze

__all__ = [
    "ProtocolConfig",
    "CurvePoint",
    "ProtocolResult",
    "run_protocol",
    "ViSolution",
    "solve_value_iteration",
    "cache_key",
    "cache_path",
    "CACHE_FORMAT",
    "METHODS",
]

#: The two methods of the protocol: value iteration from the initial values, GPI from a policy.
METHODS = ("vi", "gpi")
#: Format tag of the cache files (bump it when the stored content or its meaning changes).
CACHE_FORMAT = "stack-vi-solution/1"


def _int_field(name: str, value, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InvalidInputError(name, f"must be an integer >= {minimum}", value)


# ============================================================================ protocol
@dataclass(frozen=True, kw_only=True)
class ProtocolConfig:
    """The §2.4 measurement schedule and the GPI settings.

    Attributes:
        initial_sweeps: sweeps before the first trial (thesis: 200).
        sweeps_between_trials: sweeps between later trials (thesis: 50).
        max_sweeps: total sweep budget (thesis: 1000); trials happen after
            ``initial_sweeps + k * sweeps_between_trials <= max_sweeps`` sweeps (200, 250, ...,
            1000: 17 trials).
        trial_max_steps: step limit of a trial (thesis: 2100 steps, so a cut trial scores -2100).
        full_backup_fraction: GPI: fraction of the states given a full backup per sweep (0.005).
        informed_threshold: GPI: goal weight from which a successor is informed (0.5; see
            ``docs/dp.md``).
        seed: GPI: seed of the ``numpy.random.Generator`` that draws the full-backup states.
        gpi_trial: GPI trials are greedy on GPI's values, ``"values"`` (default; the one-step
            lookahead value iteration's trials use, thesis §2.4: "the best action with respect to
            the expected reward based on the current estimate of the value function"), or follow
            its current policy, ``"policy"`` (the nearest node's action).
        stop_when_solved: stop after the first successful trial (the measurement needs no more;
            default False: the whole curve of fig. 2.3).
    """

    initial_sweeps: int = 200
    sweeps_between_trials: int = 50
    max_sweeps: int = 1000
    trial_max_steps: int = TRIAL_MAX_STEPS
    full_backup_fraction: float = DEFAULT_FULL_BACKUP_FRACTION
    informed_threshold: float = DEFAULT_INFORMED_THRESHOLD
    seed: int = 0
    gpi_trial: str = "values"
    stop_when_solved: bool = False

    def __post_init__(self) -> None:
        _int_field("initial_sweeps", self.initial_sweeps, 0)
        _int_field("sweeps_between_trials", self.sweeps_between_trials, 1)
        _int_field("max_sweeps", self.max_sweeps, 0)
        _int_field("trial_max_steps", self.trial_max_steps, 1)
        _int_field("seed", self.seed, 0)
        if self.max_sweeps < self.initial_sweeps:
            raise InvalidInputError("max_sweeps", f"must be >= initial_sweeps ({self.initial_sweeps})", self.max_sweeps)
        f = self.full_backup_fraction
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not (0.0 <= f <= 1.0):
            raise InvalidInputError("full_backup_fraction", "must be a number in [0, 1]", f)
        t = self.informed_threshold
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not (0.0 < t <= 1.0):
            raise InvalidInputError("informed_threshold", "must be a number in (0, 1]", t)
        if self.gpi_trial not in ("policy", "values"):
            raise InvalidInputError("gpi_trial", "must be 'policy' or 'values'", self.gpi_trial)
        if not isinstance(self.stop_when_solved, bool):
            raise InvalidInputError("stop_when_solved", "must be a bool", self.stop_when_solved)

    def trial_points(self) -> list[int]:
        """Sweep counts after which a trial is run: 200, 250, ..., 1000 by default."""
        return list(range(self.initial_sweeps, self.max_sweeps + 1, self.sweeps_between_trials))


class CurvePoint(NamedTuple):
    """One trial of the protocol (a point of fig. 2.3)."""

    backups: int  # value backups done before the trial
    sweeps: int  # sweeps done before the trial
    trial_reward: float  # the trial's total reward (-2100 for a cut trial)


@dataclass(frozen=True, eq=False)
class ProtocolResult:
    """The outcome of :func:`run_protocol`.

    Attributes:
        method: ``"vi"`` or ``"gpi"``.
        solved: a trial reached the goal within the sweep budget.
        backups_to_solve: backups done before the first successful trial (None if unsolved): the
            thesis' measure of computation.
        sweeps_to_solve: sweeps done before it (None if unsolved).
        trial_reward: reward of the first successful trial, else of the last trial.
        trial_outcome, trial_steps: ``"goal"`` / ``"hole"`` / ``"timeout"`` and the steps of that
            trial.
        curve: one :class:`CurvePoint` ``(backups, sweeps, trial_reward)`` per trial.
        total_backups, total_sweeps: at the end of the run.
        wall_time_s: the whole run; dp_time_s of it in sweeps, trial_time_s in trials.
        values: the final values ``(N,)``.
        policy: GPI's final policy ``(N,)`` (None for value iteration).
        gpi_stats: GPI's full-backup statistics (None for value iteration).
    """

    method: str
    solved: bool
    backups_to_solve: int | None
    sweeps_to_solve: int | None
    trial_reward: float
    trial_outcome: str
    trial_steps: int
    curve: tuple[CurvePoint, ...]
    total_backups: int
    total_sweeps: int
    wall_time_s: float
    dp_time_s: float
    trial_time_s: float
    values: np.ndarray
    policy: np.ndarray | None = None
    gpi_stats: GPIStats | None = None

    def summary(self) -> dict:
        """JSON-ready fields (no arrays)."""
        out = {
            "method": self.method,
            "solved": self.solved,
            "backups_to_solve": self.backups_to_solve,
            "sweeps_to_solve": self.sweeps_to_solve,
            "trial_reward": self.trial_reward,
            "trial_outcome": self.trial_outcome,
            "trial_steps": self.trial_steps,
            "curve": [list(p) for p in self.curve],
            "total_backups": self.total_backups,
            "total_sweeps": self.total_sweeps,
            "wall_time_s": round(self.wall_time_s, 3),
            "dp_time_s": round(self.dp_time_s, 3),
            "trial_time_s": round(self.trial_time_s, 3),
        }
        if self.gpi_stats is not None:
            out["gpi_stats"] = dataclasses.asdict(self.gpi_stats)
        return out


def _as_problem(problem: Maze | MazeDP, dp_config: MazeDPConfig | None) -> MazeDP:
    if isinstance(problem, MazeDP):
        if dp_config is not None and dp_config != problem.config:
            raise InvalidInputError("dp_config", "differs from the given MazeDP's config; pass one of them")
        return problem
    if isinstance(problem, Maze):
        return build_maze_dp(problem, dp_config)
    raise InvalidInputError("problem", "must be a Maze or a MazeDP", type(problem).__name__)


def run_protocol(
    problem: Maze | MazeDP,
    method: str = "vi",
    *,
    initial_policy: np.ndarray | None = None,
    initial_values: np.ndarray | None = None,
    config: ProtocolConfig | None = None,
    dp_config: MazeDPConfig | None = None,
) -> ProtocolResult:
    """Measure the computation of ``method`` on a maze as thesis §2.4.

    Args:
        problem: a built :class:`~stack.maze.dp.MazeDP`, or a maze (built with ``dp_config``).
        method: ``"vi"``: value iteration (eq. 2.1) from ``initial_values`` (zeros when None),
            trials with the greedy one-step lookahead on the values; ``"gpi"``: generalized policy
            iteration (§2.3.3) from ``initial_policy`` (required, ``(N,)`` action indices) and
            ``initial_values`` (zeros when None), trials with its current policy (or its values,
            ``config.gpi_trial``).
        config: the schedule and the GPI settings (:class:`ProtocolConfig`).

    Backups are counted exactly (``N * A`` per VI sweep; ``N`` per GPI sweep plus ``A`` per full
    backup, rejected ones included); trials and the greedy choices inside them are not counted.
    """
    cfg = config if config is not None else ProtocolConfig()
    if method not in METHODS:
        raise InvalidInputError("method", f"must be one of {', '.join(METHODS)}", method)
    dp = _as_problem(problem, dp_config)
    n = dp.n_states
    if initial_values is not None and np.shape(initial_values) != (n,):
        raise InvalidInputError("initial_values", f"must have shape ({n},)", np.shape(initial_values))
    values = dp.initial_values() if initial_values is None else np.array(initial_values, dtype=np.float64)
    if not np.isfinite(values).all():
        raise InvalidInputError("initial_values", "must be finite")
    gpi = None
    if method == "gpi":
        if initial_policy is None:
            raise InvalidInputError("initial_policy", "GPI needs an initial policy")
        gpi = dp.gpi(initial_policy, values, rng=np.random.default_rng(cfg.seed),
                     full_backup_fraction=cfg.full_backup_fraction, informed_threshold=cfg.informed_threshold)
    elif initial_policy is not None:
        raise InvalidInputError("initial_policy", "only GPI takes an initial policy")

    counter = BackupCounter()
    curve: list[CurvePoint] = []
    first: tuple[int, int, TrialResult] | None = None
    last: TrialResult | None = None
    done = 0
    dp_time = trial_time = 0.0
    t_start = time.perf_counter()
    for point in cfg.trial_points():
        t0 = time.perf_counter()
        k = point - done
        if gpi is not None:
            gpi.run(k, counter=counter)
        else:
            values = dp.value_iteration(values, sweeps=k, counter=counter)
        done = point
        t1 = time.perf_counter()
        dp_time += t1 - t0
        if gpi is not None and cfg.gpi_trial == "policy":
            result = dp.trial(policy=gpi.policy, max_steps=cfg.trial_max_steps)
        else:
            result = dp.trial(gpi.values if gpi is not None else values, max_steps=cfg.trial_max_steps)
        trial_time += time.perf_counter() - t1
        curve.append(CurvePoint(counter.count, done, float(result.reward)))
        last = result
        if result.solved and first is None:
            first = (counter.count, done, result)
            if cfg.stop_when_solved:
                break
    shown = first[2] if first is not None else last
    return ProtocolResult(
        method=method,
        solved=first is not None,
        backups_to_solve=first[0] if first is not None else None,
        sweeps_to_solve=first[1] if first is not None else None,
        trial_reward=float(shown.reward) if shown is not None else float("nan"),
        trial_outcome=shown.outcome if shown is not None else "none",
        trial_steps=int(shown.steps) if shown is not None else 0,
        curve=tuple(curve),
        total_backups=counter.count,
        total_sweeps=done,
        wall_time_s=time.perf_counter() - t_start,
        dp_time_s=dp_time,
        trial_time_s=trial_time,
        values=(gpi.values.copy() if gpi is not None else values),
        policy=(gpi.policy.copy() if gpi is not None else None),
        gpi_stats=(gpi.stats if gpi is not None else None),
    )


# =============================================================================== cache
@dataclass(frozen=True, eq=False)
class ViSolution:
    """A maze solved by value iteration from zeros (:func:`solve_value_iteration`).

    Attributes:
        maze_hash: the maze's content hash (SHA-256 of its canonical JSON).
        key: the canonical JSON of everything the solution depends on (format, maze hash, DP
            config with the resolved physics, sweeps).
        grid: the state grid (node ``i`` of the arrays is ``grid.nodes()[i]``).
        sweeps: value-iteration sweeps done.
        values: ``(N,)`` float64 values after ``sweeps`` sweeps.
        policy: ``(N,)`` int32 greedy action per node (ties: the lowest index).
        goal_weight: ``(N,)`` float64 goal weights (``planners.dp.value_iteration_informed``;
            ``>= 0.5``: the node's value has come from the goal).
        trial_reward, trial_outcome, trial_steps: a greedy trial (one-step lookahead on the
            values) from the maze's start.
        solve_time_s: time of the solve when it was computed (also when loaded from the cache).
        from_cache: loaded from the cache rather than computed in this call.
        path: the cache file (None without a cache).
    """

    maze_hash: str
    key: str
    grid: RegularGrid
    sweeps: int
    values: np.ndarray
    policy: np.ndarray
    goal_weight: np.ndarray
    trial_reward: float
    trial_outcome: str
    trial_steps: int
    solve_time_s: float
    from_cache: bool
    path: Path | None = None

    @property
    def solved(self) -> bool:
        """The greedy trial reached the goal."""
        return self.trial_outcome == "goal"


def cache_key(maze: Maze, dp_config: MazeDPConfig | None = None, *, sweeps: int = 1000) -> str:
    """Canonical JSON of what a VI solution depends on: the cache format, the maze's content
    hash, the DP config (with the physics resolved to the actual simulator parameters) and the
    sweep count. (Changes of the simulator's code are not part of it: bump :data:`CACHE_FORMAT`
    or clear the cache.)"""
    cfg = dp_config if dp_config is not None else MazeDPConfig()
    d = dataclasses.asdict(cfg)
    d["physics"] = dataclasses.asdict(cfg.physics_config())
    return json.dumps({"format": CACHE_FORMAT, "maze": maze.content_hash(), "dp": d, "sweeps": int(sweeps),
                       "initial_values": "zeros"}, sort_keys=True, separators=(",", ":"))


def cache_path(cache_dir: str | Path, maze: Maze, dp_config: MazeDPConfig | None = None, *,
               sweeps: int = 1000) -> Path:
    """``<cache_dir>/vi_<maze hash 16>_<key hash 16>.npz``."""
    key = cache_key(maze, dp_config, sweeps=sweeps)
    key_hash = hashlib.sha256(key.encode("utf-8")).hexdigest()
    return Path(cache_dir) / f"vi_{maze.content_hash()[:16]}_{key_hash[:16]}.npz"


_ARRAYS = ("values", "policy", "goal_weight")


def _digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in _ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(a.tobytes())
    return h.hexdigest()


class _Corrupt(Exception):
    pass


def _load(path: Path, key: str, n: int) -> tuple[dict[str, np.ndarray], dict]:
    """Load and verify a cache file; raises :class:`_Corrupt` with the reason."""
    try:
        with np.load(path, allow_pickle=False) as z:
            names = set(z.files)
            if not {"key", "meta", *_ARRAYS} <= names:
                raise _Corrupt(f"missing entries (has {sorted(names)})")
            stored_key = str(z["key"][()])
            meta = json.loads(str(z["meta"][()]))
            arrays = {name: z[name] for name in _ARRAYS}
    except _Corrupt:
        raise
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise _Corrupt(f"unreadable ({type(exc).__name__}: {exc})") from None
    if stored_key != key:
        raise _Corrupt("its key differs from the requested one")
    expected = {"values": np.float64, "policy": np.int32, "goal_weight": np.float64}
    for name, dtype in expected.items():
        a = arrays[name]
        if a.shape != (n,) or a.dtype != dtype:
            raise _Corrupt(f"{name} has shape {a.shape} and dtype {a.dtype}, expected ({n},) {np.dtype(dtype)}")
    if meta.get("sha256") != _digest(arrays):
        raise _Corrupt("checksum mismatch")
    for name in ("trial_reward", "trial_outcome", "trial_steps", "solve_time_s"):
        if name not in meta:
            raise _Corrupt(f"metadata lacks {name}")
    return arrays, meta


def _write_atomic(path: Path, key: str, arrays: dict[str, np.ndarray], meta: dict) -> None:
    """The solution archive, written atomically (:func:`stack._files.write_npz_atomic`)."""
    write_npz_atomic(path, compressed=False, key=np.array(key), meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)


def solve_value_iteration(
    maze: Maze,
    *,
    dp_config: MazeDPConfig | None = None,
    sweeps: int = 1000,
    cache_dir: str | Path | None = None,
    dp: MazeDP | None = None,
    on_corrupt: str = "recompute",
    trial_max_steps: int = TRIAL_MAX_STEPS,
) -> ViSolution:
    """Solve ``maze`` by ``sweeps`` value-iteration sweeps from zeros (with the goal weights,
    :meth:`MazeDP.value_iteration_informed`), extract the greedy policy and run a greedy trial;
    with ``cache_dir``, load the solution from / store it in ``cache_path(cache_dir, ...)``.

    A cached solution is returned without building the DP problem (~0.05 s instead of 20-30 s on
    the full grid). The file is verified on load (readable ``.npz``, the same key, shapes,
    dtypes and a SHA-256 of the arrays); a file that fails is recomputed and atomically replaced
    (``on_corrupt="recompute"``, the default) or refused (``on_corrupt="raise"``:
    :class:`~stack.errors.InvalidInputError` naming the file and the reason).

    Args:
        dp: an already built problem for ``maze`` and ``dp_config`` (saves the build on a miss).
        sweeps: value-iteration sweeps (1000 = the protocol's budget; maze A's values have
            converged after ~550).
    """
    cfg = dp_config if dp_config is not None else (dp.config if dp is not None else MazeDPConfig())
    _int_field("sweeps", sweeps, 1)
    if on_corrupt not in ("recompute", "raise"):
        raise InvalidInputError("on_corrupt", "must be 'recompute' or 'raise'", on_corrupt)
    if dp is not None and (dp.config != cfg or dp.maze.content_hash() != maze.content_hash()):
        raise InvalidInputError("dp", "was built for another maze or DP config")
    key = cache_key(maze, cfg, sweeps=sweeps)
    grid = cfg.grid.grid(maze)
    maze_hash = maze.content_hash()
    path = cache_path(cache_dir, maze, cfg, sweeps=sweeps) if cache_dir is not None else None
    if path is not None and path.exists():
        try:
            arrays, meta = _load(path, key, grid.n_nodes)
        except _Corrupt as exc:
            if on_corrupt == "raise":
                raise InvalidInputError("cache_file", f"corrupt value-iteration cache file ({exc}); delete it "
                                        "or recompute with on_corrupt='recompute'", str(path)) from None
        else:
            return ViSolution(maze_hash=maze_hash, key=key, grid=grid, sweeps=int(sweeps), values=arrays["values"],
                              policy=arrays["policy"], goal_weight=arrays["goal_weight"],
                              trial_reward=float(meta["trial_reward"]), trial_outcome=str(meta["trial_outcome"]),
                              trial_steps=int(meta["trial_steps"]), solve_time_s=float(meta["solve_time_s"]),
                              from_cache=True, path=path)
    t0 = time.perf_counter()
    problem = dp if dp is not None else build_maze_dp(maze, cfg)
    values, goal_weight, _ = problem.value_iteration_informed(sweeps=sweeps)
    policy, _ = greedy_policy(problem.transitions, values)  # the greedy policy of the final values
    result = problem.trial(values, max_steps=trial_max_steps)
    solve_time = time.perf_counter() - t0
    arrays = {"values": np.ascontiguousarray(values, dtype=np.float64),
              "policy": np.ascontiguousarray(policy, dtype=np.int32),
              "goal_weight": np.ascontiguousarray(goal_weight, dtype=np.float64)}
    meta = {"sha256": _digest(arrays), "trial_reward": float(result.reward), "trial_outcome": result.outcome,
            "trial_steps": int(result.steps), "solve_time_s": solve_time, "maze_name": maze.name,
            "n_states": int(grid.n_nodes), "n_actions": int(problem.n_actions)}
    if path is not None:
        _write_atomic(path, key, arrays, meta)
    return ViSolution(maze_hash=maze_hash, key=key, grid=grid, sweeps=int(sweeps), values=arrays["values"],
                      policy=arrays["policy"], goal_weight=arrays["goal_weight"], trial_reward=float(result.reward),
                      trial_outcome=result.outcome, trial_steps=int(result.steps), solve_time_s=solve_time,
                      from_cache=False, path=path)
