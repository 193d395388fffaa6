"""The model update of thesis §3.3.2: a maze model learned from observed state-action-state
change triplets, for planning on the (PyBullet stand-in of the) physical maze.

Thesis §3.3.2: "The model was updated by storing observed state-action-state change triplets.
During planning, a nearest-neighbor look up in state-action space is performed and if a nearby
tuplet is found, the stored state change is applied instead of computing the state evolution based
on the simulator. In this nearest-neighbor look up, the weights for position and velocity were the
same as for the policy look up [x100, x10] ... the weight in the distance metric for the actions is
1e6. The cutoff for switching over to the simulated model was a distance of 1." It "did not result
in significant improvements".

:class:`LearnedMazeModel` wraps the analytic :class:`~stack.maze.physics.MazeModel` and satisfies
the planners' :class:`~planners.model.BatchModel` protocol, so A* and OMPL plan on it through
``maze_problem(..., model=...)`` (or :func:`learned_problem` for its extended state). Three modes
(:attr:`LearnedModelConfig.mode`):

``"nearest"`` (the thesis, kept for comparison)
    nearest stored triplet in ``(x, y, dx, dy, fx, fy)`` with weights ``(100, 100, 10, 10, 1e6,
    1e6)``; within weighted distance 1 its *observed* state change replaces the simulator's.

``"actuator"`` (ours, the default)
    a grey-box correction of the simulator fitted to all stored triplets by least squares: the
    effective force is ``gain * F_act`` with ``F_act`` the output of a learned actuator (the
    command of ``latency`` periods ago, approached at a learned slew rate), friction and wall
    restitution are re-fitted too. The actuator has memory, so the model's state is *extended*
    with it: ``(x, y, dx, dy, u_x, u_y, q_1x, q_1y, ..., q_Lx, q_Ly)`` with ``u`` the force the
    board exerts at the start of the period [N] and ``q_1 .. q_L`` the commands still in the
    latency pipeline, oldest first [N]. A plan made on it knows that its next action acts only
    ``latency`` periods later and ramps in.

``"actuator+residual"``
    the actuator model plus the thesis' look-up applied to *residuals* (observed change minus
    the actuator model's prediction), averaged over the neighbours within the cutoff and shrunk
    towards zero by ``n / (n + residual_shrinkage)``: a single camera triplet's velocity change
    carries ~37 mm/s of noise, more than one period's change under the largest force (20 mm/s).

Why the thesis' version could not help and what does (measured in ``docs/model_update.md``): on
the stand-in plant the gap is *global* (a rolling sphere responds with 5/7 of the force, one
period late, ramping at the servo slew rate), while a single observed triplet is dominated by
camera noise and only matches planning queries that repeat its exact action in the same 1 cm /
0.1 m/s cell. Least squares over thousands of triplets averages the noise away and generalises
everywhere; the extended state lets the planner anticipate the latency.

Fitting details (:func:`fit_actuator`): the camera velocity is a backward finite difference of
noisy positions, so a one-period velocity change carries the second difference of the position
noise (~1.1 m/s^2 of apparent acceleration, twice the largest real one). A one-period regression
could not tell "one period of latency and a fast slew" from "no latency and a slow slew" (rms
differences of 1e-4 of the noise; the chosen latency flipped between 0 and 1 as data came in).
The fit therefore uses *windows* of ``fit_window_periods`` observed positions: within each, the
position is ``p_k + n dt v_k`` plus the response to the actuator's force, with the window's own
start position and velocity as nuisance parameters projected out, so only white position noise
remains and the timing of each response is seen over a third of a second. For each latency and
slew rate on a grid (the rate refined by a 1-D search) the gains and the friction deceleration
are linear least squares; the structure with the smallest residual wins (measured on this plant:
residual 0.50 mm, the camera noise, against 1.37 mm for the analytic model). The friction direction
is taken from positions three frames around each period. Windows touching ``wall_margin_m`` of a
wall or ``hole_margin_m`` of a hole are left out; the wall restitution and a tangential factor
are fitted afterwards on the samples whose predicted step hits a wall, by their 3-period
position error.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.spatial import cKDTree

from planners.astar import AStarPlanner
from planners.problem import PlanningProblem
from stack.errors import InvalidInputError
from stack.maze.geometry import MazeGeometry
from stack.maze.layout import Maze
from stack.maze.physics import STATUS_GOAL, STATUS_HOLE, STATUS_RUNNING, MazeModel, MazePhysicsConfig
from stack.maze.planning import MazePlanningConfig, maze_problem

__all__ = [
    "MODES",
    "LearnedModelConfig",
    "TripletSet",
    "ActuatorFit",
    "LearnedStepResult",
    "LearnedMazeModel",
    "fit_actuator",
    "wall_tangential_correction",
    "triplets_from_run",
    "learned_problem",
    "ExtendedStateAStar",
]

#: Model-update variants (see the module docstring).
MODES = ("nearest", "actuator", "actuator+residual")

_DEFAULT_RATES_N_PER_S = (0.01, 0.02, 0.03, 0.045, 0.06, 0.075, 0.09, 0.11, 0.14, 0.2, 0.3, 0.5, math.inf)
_DEFAULT_RESTITUTIONS = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)
_DEFAULT_TANGENTIAL = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
#: Bound on the extended (actuator) state columns in planning problems [N] (never binding).
_ACTUATOR_BOUND_N = 1.0

SOURCE_MODEL = 0  #: row stepped by the (fitted) simulator
SOURCE_NEAREST = 1  #: row's change taken from / corrected by stored triplets


@dataclass(frozen=True, kw_only=True)
class LearnedModelConfig:
    """Settings of :class:`LearnedMazeModel` (thesis §3.3.2; defaults in docs/model_update.md).

    Attributes:
        mode: ``"nearest"`` (thesis), ``"actuator"`` (fitted grey-box correction, extended state)
            or ``"actuator+residual"`` (plus nearest-neighbour residuals).
        position_weight: weight of ``x, y`` in the triplet look-up [1/m] (thesis: as the policy, 100).
        velocity_weight: weight of ``dx, dy`` [s/m] (thesis: 10).
        action_weight: weight of the action in the thesis look-up [1/N] (thesis: 1e6).
        cutoff: weighted distance beyond which the look-up falls back to the simulator (thesis: 1).
        control_period_s: period of the stored triplets [s]; look-ups apply only to steps of
            this length (A* always steps one period).
        min_fit_triplets: below this many periods covered by usable fitting windows (windows x
            stride) the actuator model is not fitted and the model equals the analytic simulator
            (80: about two runs; on the PyBullet plant two runs already give the latency, the
            gain to 0.01 and the slew rate to 5 %).
        latency_candidates: actuator latencies tried [control periods].
        rate_candidates_n_per_s: actuator slew rates tried [N/s] (``inf``: no rate limit); the
            best is refined by a bounded 1-D search on its log.
        wall_margin_m: samples whose ball centre is closer than this to a wall are left out of
            the actuator fit [m].
        hole_margin_m: samples closer than this to a hole rim are left out [m].
        min_speed_m_s: below this speed the friction direction is undefined; the friction term is
            dropped from those samples [m/s].
        fit_window_periods: length ``H`` of the windows of observed positions the actuator is
            fitted on [control periods] (10 = 1/3 s).
        fit_window_stride: spacing of consecutive windows [control periods].
        restitution_candidates: wall restitutions tried (the analytic 0.7 is among them).
        tangential_candidates: factors on the tangential velocity at a wall hit tried (the
            analytic model keeps it: 1.0); fitted jointly with the restitution.
        restitution_horizon: periods of the multi-step position error used to fit restitution.
        min_bounce_samples: fewer wall-hitting samples than this keep the simulator's restitution.
        residual_neighbours: neighbours averaged by ``"actuator+residual"``.
        residual_action_weight: weight of the effective force in the residual look-up [1/N]
            (1e3: 1 mN ~ 1 unit; the residual hardly depends on the action).
        residual_shrinkage: ``n0`` of the shrinkage ``n / (n + n0)`` of an average of ``n``
            noisy residuals.
    """

    mode: str = "actuator"
    position_weight: float = 100.0
    velocity_weight: float = 10.0
    action_weight: float = 1e6
    cutoff: float = 1.0
    control_period_s: float = 1.0 / 30.0
    min_fit_triplets: int = 80
    latency_candidates: tuple[int, ...] = (0, 1, 2, 3)
    rate_candidates_n_per_s: tuple[float, ...] = _DEFAULT_RATES_N_PER_S
    wall_margin_m: float = 0.004
    hole_margin_m: float = 0.003
    min_speed_m_s: float = 0.01
    fit_window_periods: int = 10
    fit_window_stride: int = 2
    restitution_candidates: tuple[float, ...] = _DEFAULT_RESTITUTIONS
    tangential_candidates: tuple[float, ...] = _DEFAULT_TANGENTIAL
    restitution_horizon: int = 3
    min_bounce_samples: int = 30
    residual_neighbours: int = 8
    residual_action_weight: float = 1e3
    residual_shrinkage: float = 4.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise InvalidInputError("mode", f"must be one of {MODES}", self.mode)
        for name in ("position_weight", "velocity_weight", "action_weight", "cutoff", "control_period_s",
                     "residual_action_weight"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidInputError(name, "must be a positive finite number", value)
        for name in ("wall_margin_m", "hole_margin_m", "min_speed_m_s", "residual_shrinkage"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise InvalidInputError(name, "must be a non-negative finite number", value)
        for name in ("min_fit_triplets", "restitution_horizon", "min_bounce_samples", "residual_neighbours",
                     "fit_window_periods", "fit_window_stride"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise InvalidInputError(name, "must be a positive integer", value)
        if not self.latency_candidates or any(not isinstance(k, int) or k < 0 for k in self.latency_candidates):
            raise InvalidInputError("latency_candidates", "must be non-negative integers", self.latency_candidates)
        if not self.rate_candidates_n_per_s or any(not r > 0 for r in self.rate_candidates_n_per_s):
            raise InvalidInputError("rate_candidates_n_per_s", "must be positive (inf allowed)",
                                    self.rate_candidates_n_per_s)
        if not self.restitution_candidates or any(not 0 <= e <= 1 for e in self.restitution_candidates):
            raise InvalidInputError("restitution_candidates", "must lie in [0, 1]", self.restitution_candidates)
        if not self.tangential_candidates or any(not 0 <= e <= 1 for e in self.tangential_candidates):
            raise InvalidInputError("tangential_candidates", "must lie in [0, 1]", self.tangential_candidates)

    @property
    def nearest_weights(self) -> np.ndarray:
        """Weights of the thesis look-up over ``(x, y, dx, dy, fx, fy)``."""
        p, v, a = self.position_weight, self.velocity_weight, self.action_weight
        return np.array([p, p, v, v, a, a])

    @property
    def residual_weights(self) -> np.ndarray:
        """Weights of the residual look-up over ``(x, y, dx, dy, F_x, F_y)``."""
        p, v, a = self.position_weight, self.velocity_weight, self.residual_action_weight
        return np.array([p, p, v, v, a, a])


@dataclass(frozen=True)
class TripletSet:
    """Observed one-period samples ``(state, action, state change, previous action)`` (§3.3.2).

    Rows are in recording order; ``runs`` labels the trial of each row. Consecutive rows of one
    run whose states chain (``states[k] + deltas[k] == states[k+1]``) form an *episode*, over which
    the actuator history is reconstructed. ``prev_actions`` is the command of the period before
    (zero at a reset: the servo pipeline starts level); NaN rows count as zero.
    """

    states: np.ndarray  # (N, 4) observed (x, y, dx, dy) [m, m/s]
    actions: np.ndarray  # (N, 2) command [N]
    deltas: np.ndarray  # (N, 4) observed change over one control period
    prev_actions: np.ndarray  # (N, 2) [N]
    runs: tuple[str | None, ...] = ()

    def __post_init__(self) -> None:
        s = np.asarray(self.states, dtype=np.float64).reshape(-1, 4)
        n = s.shape[0]
        a = np.asarray(self.actions, dtype=np.float64).reshape(n, 2)
        d = np.asarray(self.deltas, dtype=np.float64).reshape(n, 4)
        p = np.asarray(self.prev_actions, dtype=np.float64).reshape(n, 2)
        p = np.where(np.isfinite(p), p, 0.0)
        runs = tuple(self.runs) if len(self.runs) else (None,) * n
        if len(runs) != n:
            raise InvalidInputError("runs", f"must have {n} labels", len(runs))
        for name, arr in (("states", s), ("actions", a), ("deltas", d)):
            if not np.isfinite(arr).all():
                raise InvalidInputError(name, "must be finite")
        object.__setattr__(self, "states", s)
        object.__setattr__(self, "actions", a)
        object.__setattr__(self, "deltas", d)
        object.__setattr__(self, "prev_actions", p)
        object.__setattr__(self, "runs", runs)

    def __len__(self) -> int:
        return int(self.states.shape[0])

    @classmethod
    def empty(cls) -> "TripletSet":
        return cls(np.zeros((0, 4)), np.zeros((0, 2)), np.zeros((0, 4)), np.zeros((0, 2)), ())

    @classmethod
    def from_store(cls, triplets: Any) -> "TripletSet":
        """From :meth:`stack.store.BehaviorStore.triplets` (any object with ``states``,
        ``actions``, ``deltas``, ``prev_actions``, ``runs``)."""
        return cls(triplets.states, triplets.actions, triplets.deltas, triplets.prev_actions,
                   tuple(getattr(triplets, "runs", ())))

    def concat(self, other: "TripletSet") -> "TripletSet":
        return TripletSet(np.vstack([self.states, other.states]), np.vstack([self.actions, other.actions]),
                          np.vstack([self.deltas, other.deltas]), np.vstack([self.prev_actions, other.prev_actions]),
                          self.runs + other.runs)

    def episodes(self) -> list[np.ndarray]:
        """Row indices of each episode (maximal chains of consecutive rows of one run)."""
        n = len(self)
        if n == 0:
            return []
        nxt = self.states[:-1] + self.deltas[:-1]
        chained = np.all(np.abs(nxt - self.states[1:]) <= 1e-9 * (1.0 + np.abs(self.states[1:])), axis=1)
        same_run = np.array([a == b for a, b in zip(self.runs[:-1], self.runs[1:])], dtype=bool)
        breaks = np.flatnonzero(~(chained & same_run)) + 1
        return [np.arange(a, b) for a, b in zip(np.r_[0, breaks], np.r_[breaks, n])]


def triplets_from_run(observations: np.ndarray, actions: np.ndarray, times: np.ndarray | None = None, *,
                      control_period_s: float = 1.0 / 30.0, run: str | None = None,
                      terminal: bool = False) -> TripletSet:
    """Triplets of one run (observations ``(T+1, 4)``, commands ``(T, 2)``, times ``(T+1,)`` [s]):
    row ``k`` is ``(obs_k, a_k, obs_{k+1} - obs_k, a_{k-1})`` with ``a_{-1} = 0`` (the plant starts
    level). A final period cut short (``times`` shorter than a period), and with ``terminal`` (the
    run ended in the goal or a hole) the final period in any case, is dropped: it is not a free
    one-period change."""
    obs = np.asarray(observations, dtype=np.float64).reshape(-1, 4)
    act = np.asarray(actions, dtype=np.float64).reshape(-1, 2)
    if obs.shape[0] != act.shape[0] + 1:
        raise InvalidInputError("observations", f"must have one row more than actions ({act.shape[0] + 1})",
                                obs.shape[0])
    T = act.shape[0]
    if times is not None and T:
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        full = np.abs(np.diff(t) - control_period_s) <= 1e-6 * control_period_s + 1e-9
        # only a trailing short period is expected; keep the leading full run of periods
        T = int(np.argmin(full)) if not full.all() else T
    if terminal:
        T = min(T, act.shape[0] - 1)
    prev = np.vstack([np.zeros((1, 2)), act[: max(T - 1, 0)]])[:T]
    return TripletSet(obs[:T], act[:T], obs[1:T + 1] - obs[:T], prev, (run,) * T)


# ============================================================================ actuator


@dataclass(frozen=True)
class ActuatorFit:
    """What :func:`fit_actuator` learned from the triplets (all JSON-friendly via :meth:`as_dict`).

    Attributes:
        latency_periods: periods until a command becomes the actuator's target.
        rate_n_per_s: slew rate of the effective force [N/s] (``inf``: none).
        gain: per-axis ratio of the marble's acceleration to ``F/m`` (a rolling solid sphere: 5/7).
        friction_decel_m_s2: rolling-friction deceleration [m/s^2] (analytic model: 0.049).
        friction_coefficient: the simulator's ``mu`` that gives that deceleration.
        restitution: wall restitution of the fitted simulator (normal speed factor at a hit).
        wall_tangential: factor on the tangential velocity at a hit (analytic model: 1; the
            rolling marble loses some to wall friction and spin).
        samples: rows used for the actuator fit; bounce_samples: rows used for the restitution.
        rms_analytic_m, rms_fit_m: rms position residual [m] over the fitting windows, each
            window's start position and velocity fitted, of the analytic model and of the fit
            (0.5 mm camera noise alone gives ~0.5 mm).
        candidates: ``(latency, rate, rms)`` of every structure tried.
    """

    latency_periods: int
    rate_n_per_s: float
    gain: tuple[float, float]
    friction_decel_m_s2: float
    friction_coefficient: float
    restitution: float
    wall_tangential: float
    samples: int
    bounce_samples: int
    rms_analytic_m: float
    rms_fit_m: float
    candidates: tuple[tuple[int, float, float], ...] = field(default=(), repr=False)

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["rate_n_per_s"] = None if math.isinf(self.rate_n_per_s) else self.rate_n_per_s
        d["gain"] = list(self.gain)
        d["candidates"] = [[k, None if math.isinf(r) else r, e] for k, r, e in self.candidates]
        return d


def _servo_profiles(actions: list[np.ndarray], prev0: list[np.ndarray], latency: int, rate_step: float
                    ) -> list[np.ndarray]:
    """Mean effective force [N] over each period of each episode for one actuator structure.

    The actuator starts settled at the episode's previous command; the target of period ``k`` is
    the command of period ``k - latency``; the output moves toward it at ``rate_step`` N per period.
    """
    n_ep = len(actions)
    if n_ep == 0:
        return []
    lengths = np.array([a.shape[0] for a in actions])
    T = int(lengths.max())
    cmd = np.zeros((T + latency, n_ep, 2))
    for i, (a, p) in enumerate(zip(actions, prev0)):
        cmd[:latency, i] = p
        cmd[latency:latency + a.shape[0], i] = a
        cmd[latency + a.shape[0]:, i] = a[-1] if a.shape[0] else p
    u = np.array(prev0, dtype=np.float64).reshape(n_ep, 2)
    out = np.empty((T, n_ep, 2))
    for k in range(T):
        u, out[k] = _ramp(u, cmd[k], rate_step)
    return [out[: lengths[i], i] for i in range(n_ep)]


def _ramp(u: np.ndarray, target: np.ndarray, rate_step: float) -> tuple[np.ndarray, np.ndarray]:
    """One period of a rate-limited actuator: ``(u at the end, mean output over the period)``."""
    d = target - u
    if math.isinf(rate_step):
        return target.copy(), target.copy()
    step = np.clip(d, -rate_step, rate_step)
    frac = np.abs(d) / rate_step  # fraction of the period needed to reach the target
    mean = np.where(frac < 1.0, target - d * frac * 0.5, u + step * 0.5)
    return u + step, mean


@dataclass
class _Episodes:
    """Per-episode arrays for fitting: observed positions/velocities (T+1), commands (T)."""

    obs: list[np.ndarray]
    actions: list[np.ndarray]
    prev0: list[np.ndarray]
    rows: list[np.ndarray]


def _episodes(triplets: TripletSet) -> _Episodes:
    obs, acts, prev0, rows = [], [], [], []
    for idx in triplets.episodes():
        s = triplets.states[idx]
        o = np.vstack([s, s[-1:] + triplets.deltas[idx[-1:]]])
        obs.append(o)
        acts.append(triplets.actions[idx])
        prev0.append(triplets.prev_actions[idx[0]])
        rows.append(idx)
    return _Episodes(obs, acts, prev0, rows)


@dataclass
class _Windows:
    """Fitting windows of ``H`` periods inside episodes, away from walls and holes.

    Attributes:
        episode, start: where each window lies (episode index, first period ``k``).
        positions: observed positions ``(W, H+1, 2)`` [m] at periods ``k .. k+H``.
        direction: friction direction ``(W, H, 2)`` per period (unit, or zero when slow).
    """

    episode: np.ndarray
    start: np.ndarray
    positions: np.ndarray
    direction: np.ndarray

    def __len__(self) -> int:
        return int(self.start.shape[0])


def _windows(ep: _Episodes, geometry: MazeGeometry, config: LearnedModelConfig, dt: float) -> _Windows:
    H = config.fit_window_periods
    eps, starts, pos, dirs = [], [], [], []
    for e, o in enumerate(ep.obs):
        T = o.shape[0] - 1
        if T < H:
            continue
        p = o[:, 0:2]
        clear = geometry.wall_clearance(p)
        rim = geometry.closest_hole(p)[0]
        bad = ~((clear > config.wall_margin_m) & (rim > config.hole_margin_m))
        # a window k..k+H is usable when none of its H+1 points is near a wall or hole
        bad_count = np.concatenate([[0], np.cumsum(bad)])
        k = np.arange(0, T - H + 1, config.fit_window_stride)
        k = k[bad_count[k + H + 1] - bad_count[k] == 0]
        if k.size == 0:
            continue
        j = np.arange(T)
        lo, hi = np.clip(j - 3, 0, T), np.clip(j + 3, 0, T)
        chord = p[hi] - p[lo]
        length = np.linalg.norm(chord, axis=1)
        speed = length / np.maximum(hi - lo, 1) / dt
        direction = np.where((speed > config.min_speed_m_s)[:, None], chord / np.maximum(length, 1e-12)[:, None], 0.0)
        idx = k[:, None] + np.arange(H + 1)[None, :]
        eps.append(np.full(k.size, e))
        starts.append(k)
        pos.append(p[idx])
        dirs.append(direction[idx[:, :H]])
    if not starts:
        return _Windows(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, H + 1, 2)), np.zeros((0, H, 2)))
    return _Windows(np.concatenate(eps), np.concatenate(starts), np.vstack(pos), np.vstack(dirs))


def _window_operators(H: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``K (H+1, H)``: position response [m] to a unit acceleration in each period (from rest at
    the origin); ``P (H+1, H+1)``: the projection removing a start position and velocity."""
    n = np.arange(H + 1)[:, None]
    j = np.arange(H)[None, :]
    K = np.where(j < n, (n - j - 0.5) * dt * dt, 0.0)
    X = np.stack([np.ones(H + 1), np.arange(H + 1, dtype=np.float64)], axis=1)
    P = np.eye(H + 1) - X @ np.linalg.solve(X.T @ X, X.T)
    return K, P


def _window_fit(win: _Windows, forces: np.ndarray, mass: float, dt: float) -> tuple[np.ndarray, float]:
    """Least squares of the windows' observed positions on the actuator forces ``(W, H, 2)`` [N]:
    ``p_{k+n} = p_k + n dt v_k + dt^2 sum_{j<n} (n - j - 1/2) (g F_j / m - c d_j)`` per axis, with
    each window's own start position and velocity as nuisance parameters (projected out: the
    camera's velocity is never used, its noise is the differenced position noise). Returns
    ``(gx, gy, c)`` and the rms position residual [m]."""
    W, H = forces.shape[0], forces.shape[1]
    K, P = _window_operators(H, dt)
    PK = P @ K
    y = np.einsum("nm,wmc->wnc", P, win.positions)
    z = np.einsum("nj,wjc->wnc", PK, forces / mass)
    d = np.einsum("nj,wjc->wnc", PK, win.direction)
    A = np.zeros((2 * W * (H + 1), 3))
    half = W * (H + 1)
    A[:half, 0] = z[:, :, 0].ravel()
    A[half:, 1] = z[:, :, 1].ravel()
    A[:half, 2] = -d[:, :, 0].ravel()
    A[half:, 2] = -d[:, :, 1].ravel()
    b = np.concatenate([y[:, :, 0].ravel(), y[:, :, 1].ravel()])
    coef, *_ = np.linalg.lstsq(A, b, rcond=None)
    dof = max(H + 1 - 2, 1) / (H + 1)  # each window spends 2 of its H+1 points per axis on the nuisance
    rms = float(np.sqrt(np.mean((A @ coef - b) ** 2) / dof))
    return coef, rms


def _window_forces(win: _Windows, profiles: list[np.ndarray], H: int) -> np.ndarray:
    """The actuator's mean force of every period of every window ``(W, H, 2)`` [N]."""
    out = np.empty((len(win), H, 2))
    for e in np.unique(win.episode):
        rows = np.flatnonzero(win.episode == e)
        idx = win.start[rows][:, None] + np.arange(H)[None, :]
        out[rows] = profiles[int(e)][idx]
    return out


def fit_actuator(triplets: TripletSet, maze: Maze, config: LearnedModelConfig | None = None, *,
                 physics: MazePhysicsConfig | None = None) -> ActuatorFit | None:
    """Fit the actuator model (latency, slew rate, per-axis gain, friction; then the wall
    restitution and tangential factor) to the triplets by least squares on windows of observed
    positions (module docstring); ``None`` with fewer than ``config.min_fit_triplets`` periods in
    usable windows."""
    cfg = config if config is not None else LearnedModelConfig()
    phys = physics if physics is not None else MazePhysicsConfig()
    dt, g, mass, H = cfg.control_period_s, phys.gravity_m_s2, maze.ball.mass_kg, cfg.fit_window_periods
    ep = _episodes(triplets)
    win = _windows(ep, MazeGeometry(maze), cfg, dt)
    n = len(win) * cfg.fit_window_stride
    if n < cfg.min_fit_triplets or len(win) < 3:
        return None

    def rms_of(latency: int, rate: float) -> tuple[float, np.ndarray]:
        prof = _servo_profiles(ep.actions, ep.prev0, latency, rate * dt)
        coef, rms = _window_fit(win, _window_forces(win, prof, H), mass, dt)
        return rms, coef

    candidates = []
    best = None
    for latency in cfg.latency_candidates:
        for rate in cfg.rate_candidates_n_per_s:
            rms, coef = rms_of(latency, float(rate))
            candidates.append((int(latency), float(rate), rms))
            if best is None or rms < best[0]:
                best = (rms, int(latency), float(rate), coef)
    assert best is not None
    rms, latency, rate, coef = best
    finite = sorted(r for r in cfg.rate_candidates_n_per_s if math.isfinite(r))
    if math.isfinite(rate) and len(finite) >= 2:  # refine the rate between its grid neighbours
        i = finite.index(rate)
        lo, hi = math.log(finite[max(i - 1, 0)]), math.log(finite[min(i + 1, len(finite) - 1)])
        res = minimize_scalar(lambda x: rms_of(latency, math.exp(x))[0], bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-3})
        if res.fun < rms:
            rate = float(math.exp(res.x))
            rms, coef = rms_of(latency, rate)
    # the analytic model on the same windows: no latency, no slew, gain 1, its friction
    prof0 = _servo_profiles(ep.actions, ep.prev0, 0, math.inf)
    K, P = _window_operators(H, dt)
    accel0 = _window_forces(win, prof0, H) / mass - phys.friction_coefficient * g * win.direction
    resid0 = np.einsum("nm,wmc->wnc", P, win.positions - np.einsum("nj,wjc->wnc", K, accel0))
    rms0 = float(np.sqrt(np.mean(resid0 ** 2) / (max(H - 1, 1) / (H + 1))))
    gain = (float(coef[0]), float(coef[1]))
    decel = max(float(coef[2]), 0.0)
    fit = ActuatorFit(latency_periods=latency, rate_n_per_s=rate, gain=gain, friction_decel_m_s2=decel,
                      friction_coefficient=decel / g, restitution=phys.restitution, wall_tangential=1.0, samples=n,
                      bounce_samples=0, rms_analytic_m=rms0, rms_fit_m=rms, candidates=tuple(candidates))
    return _fit_restitution(fit, ep, maze, cfg, phys)


def _fit_restitution(fit: ActuatorFit, ep: _Episodes, maze: Maze, cfg: LearnedModelConfig,
                     phys: MazePhysicsConfig) -> ActuatorFit:
    """Pick the wall restitution and tangential factor minimising the ``restitution_horizon``-
    period position error of rollouts (with the fitted actuator) from observed states whose first
    step hits a wall."""
    H = cfg.restitution_horizon
    dt = cfg.control_period_s
    prof = _servo_profiles(ep.actions, ep.prev0, fit.latency_periods, fit.rate_n_per_s * dt)
    starts, forces, targets = [], [], []
    for o, f in zip(ep.obs, prof):
        T = f.shape[0]
        if T < H:
            continue
        k = np.arange(T - H + 1)
        starts.append(o[k])
        forces.append(np.stack([f[k + j] for j in range(H)], axis=1))  # (n, H, 2)
        targets.append(o[k + H, 0:2])
    if not starts:
        return fit
    s0, F, target = np.vstack(starts), np.vstack(forces), np.vstack(targets)
    F = F * np.asarray(fit.gain)[None, None, :]
    probe = MazeModel(maze, dataclasses.replace(phys, friction_coefficient=fit.friction_coefficient))
    first = probe.step_batch(s0, F[:, 0], dt_s=dt)
    hit = (first.bounces > 0) & (first.status == STATUS_RUNNING)
    if int(hit.sum()) < cfg.min_bounce_samples:
        return dataclasses.replace(fit, bounce_samples=int(hit.sum()))
    s0, F, target = s0[hit], F[hit], target[hit]
    best = None
    mass = maze.ball.mass_kg
    for e in cfg.restitution_candidates:
        model = MazeModel(maze, dataclasses.replace(phys, friction_coefficient=fit.friction_coefficient,
                                                    restitution=float(e)))
        for kt in cfg.tangential_candidates:
            s = s0.copy()
            alive = np.ones(s.shape[0], dtype=bool)
            for j in range(H):
                r = model.step_batch(s, F[:, j], dt_s=dt)
                nxt = wall_tangential_correction(s, F[:, j], r.states, r.bounces, r.status, float(kt), mass, dt)
                s = np.where(alive[:, None], nxt, s)
                alive &= r.status == STATUS_RUNNING
            err = float(np.mean(np.sum((s[:, 0:2] - target) ** 2, axis=1)))
            if best is None or err < best[0]:
                best = (err, float(e), float(kt))
    assert best is not None
    return dataclasses.replace(fit, restitution=best[1], wall_tangential=best[2], bounce_samples=int(hit.sum()))


def wall_tangential_correction(states: np.ndarray, force: np.ndarray, nxt: np.ndarray, bounces: np.ndarray,
                               status: np.ndarray, factor: float, mass: float, dt: float) -> np.ndarray:
    """Scale the tangential part of the outgoing velocity of steps that hit a wall by ``factor``.

    The analytic simulator keeps the tangential velocity at a hit; the wall direction is taken
    from the impulse, ``v_out - (v_in + F/m dt)`` (along the wall normal for a single hit). Only
    the velocity is changed (the position error this leaves within the step is < 0.5 mm)."""
    out = np.array(nxt, copy=True)
    if factor == 1.0:
        return out
    rows = np.flatnonzero((np.asarray(bounces) > 0) & (np.asarray(status) == STATUS_RUNNING))
    if rows.size == 0:
        return out
    v_out = out[rows, 2:4]
    impulse = v_out - (states[rows, 2:4] + force[rows] / mass * dt)
    norm = np.linalg.norm(impulse, axis=1)
    ok = norm > 1e-9
    n_hat = impulse[ok] / norm[ok, None]
    v = v_out[ok]
    v_n = np.sum(v * n_hat, axis=1)[:, None] * n_hat
    out[rows[ok], 2:4] = v_n + factor * (v - v_n)
    return out


# ============================================================================ the model


@dataclass(frozen=True)
class LearnedStepResult:
    """Result of :meth:`LearnedMazeModel.step_batch` (the planners' ``BatchStep``)."""

    states: np.ndarray  # (N, d) next states (extended when the model is)
    status: np.ndarray  # (N,) int8: 0 running, 1 goal, 2 hole
    t_s: np.ndarray  # (N,) [s]
    bounces: np.ndarray  # (N,) int32 wall hits of the simulated step (0 for look-up rows)
    source: np.ndarray  # (N,) int8: SOURCE_MODEL or SOURCE_NEAREST


class LearnedMazeModel:
    """The analytic maze model updated from observed triplets (thesis §3.3.2).

    With no triplets (or too few to fit) it *is* the analytic :class:`MazeModel`: ``step_batch``
    returns that model's result bit for bit and :attr:`state_dim` is 4.

    Args:
        maze: the layout.
        physics: the analytic model's parameters (noise-free).
        config: the update's settings.
        triplets: initial samples (e.g. ``TripletSet.from_store(store.triplets())``).

    State: ``(x, y, dx, dy)`` for ``"nearest"`` and for an actuator without memory; otherwise the
    extended ``(x, y, dx, dy, u, q_1, ..., q_L)`` (module docstring). ``step_batch`` also accepts
    4-column states from an extended model: the actuator is then taken as settled on the action
    (the steady-state response, no latency).
    """

    def __init__(self, maze: Maze, physics: MazePhysicsConfig | None = None,
                 config: LearnedModelConfig | None = None, *, triplets: TripletSet | None = None) -> None:
        self.maze = maze
        self.physics = physics if physics is not None else MazePhysicsConfig()
        if self.physics.noise_scale > 0:
            raise InvalidInputError("physics.noise_scale", "a planning model must be noise-free", self.physics.noise_scale)
        self.config = config if config is not None else LearnedModelConfig()
        self.base = MazeModel(maze, self.physics)
        self._geometry = MazeGeometry(maze)
        self.triplets = TripletSet.empty()
        self.fit: ActuatorFit | None = None
        self._fitted: MazeModel | None = None
        self._tree: cKDTree | None = None
        self._values: np.ndarray = np.zeros((0, 4))
        self.updates = 0
        if triplets is not None and len(triplets):
            self.update(triplets)

    # ------------------------------------------------------------ properties
    @property
    def dt_s(self) -> float:
        return self.config.control_period_s

    @property
    def latency_periods(self) -> int:
        """Fitted actuator latency [periods] (0 without a fit)."""
        return self.fit.latency_periods if self.fit is not None else 0

    @property
    def extended(self) -> bool:
        """Whether states carry the actuator (fitted, with latency or a finite slew rate)."""
        f = self.fit
        return f is not None and (f.latency_periods > 0 or math.isfinite(f.rate_n_per_s))

    @property
    def state_dim(self) -> int:
        return 4 + 2 + 2 * self.latency_periods if self.extended else 4

    @property
    def n_triplets(self) -> int:
        return len(self.triplets)

    # ---------------------------------------------------------------- update
    def add(self, triplets: TripletSet) -> None:
        """Append samples and refit (:meth:`update` with all samples so far)."""
        self.update(self.triplets.concat(triplets))

    def update(self, triplets: TripletSet) -> None:
        """Replace the samples by ``triplets`` and rebuild the model from them."""
        self.triplets = triplets
        self.updates += 1
        cfg = self.config
        self.fit, self._fitted, self._tree, self._values = None, None, None, np.zeros((0, 4))
        if cfg.mode == "nearest":
            if len(triplets):
                keys = np.hstack([triplets.states, triplets.actions]) * cfg.nearest_weights
                self._tree = cKDTree(keys)
                self._values = triplets.deltas.copy()
            return
        self.fit = fit_actuator(triplets, self.maze, cfg, physics=self.physics)
        if self.fit is None:
            return
        self._fitted = MazeModel(self.maze, dataclasses.replace(
            self.physics, friction_coefficient=self.fit.friction_coefficient, restitution=self.fit.restitution))
        if cfg.mode == "actuator+residual":
            self._build_residuals()

    def adopt_fit(self, fit: ActuatorFit) -> None:
        """Use an actuator fit learned elsewhere (e.g. on another layout: the actuator belongs to
        the robot, not to the maze); the stored triplets and look-up data are cleared."""
        if self.config.mode == "nearest":
            raise InvalidInputError("mode", "the thesis look-up has no actuator fit", self.config.mode)
        self.triplets, self._tree, self._values = TripletSet.empty(), None, np.zeros((0, 4))
        self.fit = fit
        self._fitted = MazeModel(self.maze, dataclasses.replace(
            self.physics, friction_coefficient=fit.friction_coefficient, restitution=fit.restitution))
        self.updates += 1

    def _build_residuals(self) -> None:
        """Residuals (observed change minus the actuator model's) of every sample, for look-up."""
        cfg = self.config
        keys, values = [], []
        for idx in self.triplets.episodes():
            acts = self.triplets.actions[idx]
            ext = self._episode_states(self.triplets.states[idx], acts, self.triplets.prev_actions[idx[0]])
            r = self._step_actuator(ext, acts, cfg.control_period_s)
            ok = r.status == STATUS_RUNNING
            pred = r.states[:, 0:4] - ext[:, 0:4]
            keys.append(np.hstack([self.triplets.states[idx], r.force])[ok])
            values.append((self.triplets.deltas[idx] - pred)[ok])
        if keys:
            k = np.vstack(keys)
            if k.shape[0]:
                self._tree = cKDTree(k * cfg.residual_weights)
                self._values = np.vstack(values)

    # ----------------------------------------------------- extended state
    def actuator_state(self, past_actions: np.ndarray | None = None) -> np.ndarray:
        """The actuator part ``(u, q_1..q_L)`` [N] after the commands ``past_actions (k, 2)`` sent
        since a reset (the board starts level); empty for a 4-dimensional model."""
        if not self.extended:
            return np.zeros(0)
        assert self.fit is not None
        L = self.fit.latency_periods
        a = np.zeros((0, 2)) if past_actions is None else np.asarray(past_actions, dtype=np.float64).reshape(-1, 2)
        cmd = np.vstack([np.zeros((L, 2)), a])
        u = np.zeros((1, 2))
        rate = self.fit.rate_n_per_s * self.config.control_period_s
        for k in range(a.shape[0]):
            u, _ = _ramp(u, cmd[k][None, :], rate)
        pending = cmd[cmd.shape[0] - L:] if L else np.zeros((0, 2))
        return np.concatenate([u.reshape(2), pending.reshape(-1)])

    def augment(self, state: np.ndarray, past_actions: np.ndarray | None = None) -> np.ndarray:
        """``state (4,)`` extended with :meth:`actuator_state` (unchanged for a 4-d model)."""
        s = np.asarray(state, dtype=np.float64).reshape(-1)[0:4]
        return np.concatenate([s, self.actuator_state(past_actions)])

    def _episode_states(self, states: np.ndarray, actions: np.ndarray, prev0: np.ndarray) -> np.ndarray:
        """Extended states along an episode, the actuator settled at ``prev0`` before it."""
        assert self.fit is not None
        if not self.extended:
            return states.copy()
        L = self.fit.latency_periods
        rate = self.fit.rate_n_per_s * self.config.control_period_s
        T = states.shape[0]
        cmd = np.vstack([np.repeat(np.asarray(prev0).reshape(1, 2), L, axis=0), actions])
        out = np.empty((T, self.state_dim))
        out[:, 0:4] = states
        u = np.asarray(prev0, dtype=np.float64).reshape(1, 2)
        for k in range(T):
            out[k, 4:6] = u
            out[k, 6:] = cmd[k:k + L].reshape(-1)
            u, _ = _ramp(u, cmd[k][None, :], rate)
        return out

    # ------------------------------------------------------------------ step
    def step_batch(self, states: np.ndarray, actions: np.ndarray, *, dt_s: float | None = None) -> LearnedStepResult:
        """One control period from ``states (N, d)`` under commands ``actions (N, 2)`` or ``(2,)``
        [N] (the planners' protocol); ``d`` is :attr:`state_dim` (or 4, see the class docstring)."""
        s = np.asarray(states, dtype=np.float64)
        if s.ndim != 2:
            raise InvalidInputError("states", "must have shape (N, d)", s.shape)
        a = np.asarray(actions, dtype=np.float64)
        if a.shape == (2,):
            a = np.broadcast_to(a, (s.shape[0], 2))
        dt = self.base.dt_s if dt_s is None else float(dt_s)
        if self.config.mode == "nearest":
            return self._step_nearest(s, a, dt)
        if self.fit is None:
            if s.shape[1] != 4:
                raise InvalidInputError("states", "this model has no actuator state: must have shape (N, 4)", s.shape)
            r = self.base.step_batch(s, a, dt_s=dt_s)
            return LearnedStepResult(r.states, r.status, r.t_s, r.bounces, np.zeros(s.shape[0], dtype=np.int8))
        if s.shape[1] == 4 and self.extended:
            settled = np.hstack([s, a, np.tile(a, (1, self.latency_periods))])
            r = self._step_actuator(settled, a, dt)
            result = LearnedStepResult(r.states[:, 0:4], r.status, r.t_s, r.bounces, r.source)
            force, s4 = r.force, s
        elif s.shape[1] != self.state_dim:
            raise InvalidInputError("states", f"must have shape (N, {self.state_dim}) or (N, 4)", s.shape)
        else:
            r = self._step_actuator(s, a, dt)
            result = LearnedStepResult(r.states, r.status, r.t_s, r.bounces, r.source)
            force, s4 = r.force, s[:, 0:4]
        if self.config.mode == "actuator+residual" and self._tree is not None and self._same_period(dt):
            result = self._apply_residuals(s4, force, result)
        return result

    def _same_period(self, dt: float) -> bool:
        return abs(dt - self.config.control_period_s) <= 1e-9

    def _step_actuator(self, s: np.ndarray, a: np.ndarray, dt: float) -> "_ActuatorStep":
        """The fitted simulator under the actuator's mean force; ``s`` extended (or 4-d when the
        fitted actuator has no memory)."""
        fit, model = self.fit, self._fitted
        assert fit is not None and model is not None
        if self.extended:
            L = fit.latency_periods
            u = s[:, 4:6]
            target = s[:, 6:8] if L else a
            u_end, mean = _ramp(u, target, fit.rate_n_per_s * dt)
        else:
            mean = a
        force = np.ascontiguousarray(mean * np.asarray(fit.gain)[None, :])
        s4 = np.ascontiguousarray(s[:, 0:4])
        r = model.step_batch(s4, force, dt_s=dt)
        moved = wall_tangential_correction(s4, force, r.states, r.bounces, r.status, fit.wall_tangential,
                                           self.maze.ball.mass_kg, dt)
        if self.extended:
            pending = np.hstack([s[:, 8:], a]) if L else np.zeros((s.shape[0], 0))
            nxt = np.hstack([moved, u_end, pending])
        else:
            nxt = moved
        return _ActuatorStep(nxt, r.status, r.t_s, r.bounces, np.zeros(s.shape[0], dtype=np.int8), mean)

    def _lookup_ok(self, states4: np.ndarray, moved: np.ndarray, result_status: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Status of look-up endpoints: ``(usable, status)``; an endpoint inside a wall is not
        usable (the simulator keeps the row), one in a hole is ``hole``, in the goal ``goal``."""
        pos = moved[:, 0:2]
        usable = self._geometry.wall_clearance(pos) >= 0.0
        status = np.full(pos.shape[0], STATUS_RUNNING, dtype=np.int8)
        status[self._geometry.hole_containing(pos) >= 0] = STATUS_HOLE
        status[self._geometry.in_goal(pos) & (status == STATUS_RUNNING)] = STATUS_GOAL
        return usable, status

    def _step_nearest(self, s: np.ndarray, a: np.ndarray, dt: float) -> LearnedStepResult:
        """Thesis §3.3.2: the stored change of the nearest triplet within the cutoff, else the simulator."""
        if s.shape[1] != 4:
            raise InvalidInputError("states", "must have shape (N, 4)", s.shape)
        r = self.base.step_batch(s, a, dt_s=dt)
        states, status, t_s = r.states.copy(), np.asarray(r.status).copy(), np.asarray(r.t_s).copy()
        bounces = np.asarray(r.bounces).copy()
        source = np.zeros(s.shape[0], dtype=np.int8)
        if self._tree is not None and self._same_period(dt) and s.shape[0]:
            keys = np.hstack([s, a]) * self.config.nearest_weights
            dist, idx = self._tree.query(keys, k=1, distance_upper_bound=self.config.cutoff)
            hit = np.isfinite(dist)
            if hit.any():
                moved = s[hit] + self._values[idx[hit]]
                usable, st = self._lookup_ok(s[hit], moved, status[hit])
                rows = np.flatnonzero(hit)[usable]
                states[rows] = moved[usable]
                status[rows] = st[usable]
                t_s[rows] = dt
                bounces[rows] = 0
                source[rows] = SOURCE_NEAREST
        return LearnedStepResult(states, status, t_s, bounces, source)

    def _apply_residuals(self, s4: np.ndarray, force: np.ndarray, result: LearnedStepResult) -> LearnedStepResult:
        """Add the shrunk mean residual of the neighbours within the cutoff to running rows."""
        cfg = self.config
        assert self._tree is not None
        run = np.flatnonzero(np.asarray(result.status) == STATUS_RUNNING)
        if run.size == 0:
            return result
        keys = np.hstack([s4[run], force[run]]) * cfg.residual_weights
        k = min(cfg.residual_neighbours, self._values.shape[0])
        dist, idx = self._tree.query(keys, k=k, distance_upper_bound=cfg.cutoff)
        dist, idx = dist.reshape(run.size, k), idx.reshape(run.size, k)
        found = np.isfinite(dist)
        n = found.sum(axis=1)
        has = n > 0
        if not has.any():
            return result
        safe = np.where(found, idx, 0)
        total = np.where(found[:, :, None], self._values[safe], 0.0).sum(axis=1)
        mean = total / np.maximum(n, 1)[:, None]
        shrunk = mean * (n / (n + cfg.residual_shrinkage))[:, None]
        rows = run[has]
        states = np.array(result.states, copy=True)
        moved = states[rows, 0:4] + shrunk[has]
        usable, st = self._lookup_ok(s4[rows], moved, np.asarray(result.status)[rows])
        rows, moved, st = rows[usable], moved[usable], st[usable]
        states[rows, 0:4] = moved
        status = np.asarray(result.status).copy()
        status[rows] = st
        source = result.source.copy()
        source[rows] = SOURCE_NEAREST
        return LearnedStepResult(states, status, result.t_s, result.bounces, source)

    # -------------------------------------------------------------- reporting
    def describe(self) -> dict:
        """What the update learned (JSON-friendly)."""
        out: dict[str, Any] = {"mode": self.config.mode, "triplets": self.n_triplets, "updates": self.updates,
                               "state_dim": self.state_dim}
        if self.fit is not None:
            out["actuator"] = self.fit.as_dict()
        if self.config.mode != "actuator":
            out["lookup_points"] = int(self._values.shape[0])
        return out


@dataclass(frozen=True)
class _ActuatorStep:
    states: np.ndarray
    status: np.ndarray
    t_s: np.ndarray
    bounces: np.ndarray
    source: np.ndarray
    force: np.ndarray  # (N, 2) mean actuator output over the period [N] (before the gain)


# ============================================================================ planning


def learned_problem(maze: Maze, model: LearnedMazeModel, *, start: np.ndarray | None = None,
                    config: MazePlanningConfig | None = None) -> PlanningProblem:
    """The planning query of :func:`stack.maze.planning.maze_problem` on ``model``; ``start`` may
    be extended (:meth:`LearnedMazeModel.augment`) or 4-d (extended with a level, idle actuator).
    The actuator columns get loose bounds (+-1 N), so only position and velocity bound the search."""
    s = None if start is None else np.asarray(start, dtype=np.float64).reshape(-1)
    base = maze_problem(maze, start=None if s is None else s[0:4], config=config, model=model)
    d = model.state_dim
    if d == 4:
        return base
    full = s if s is not None and s.shape[0] == d else model.augment(base.start)
    extra = d - 4
    return dataclasses.replace(
        base, start=np.concatenate([base.start, full[4:]]),
        state_low=np.concatenate([base.state_low, np.full(extra, -_ACTUATOR_BOUND_N)]),
        state_high=np.concatenate([base.state_high, np.full(extra, _ACTUATOR_BOUND_N)]),
    )


class ExtendedStateAStar(AStarPlanner):
    """The maze A* (thesis §3.3.1) for extended states.

    Pruning bins are those of the maze state ``(x, y, dx, dy)`` (3 mm, 12.5 mm/s) plus the
    commands still in the latency pipeline, rounded to ``pending_bin_n`` (the 0.0035 N action
    resolution: one bin per action level). The pending commands must be part of the key: with a
    latency, no action changes the next state, so with position-velocity bins alone every child
    of a slow node lands in its parent's bin and is pruned (a plan from rest is then impossible).
    The actuator output ``u`` is left out of the key (it follows from the commands). The
    goal-distance heuristic and the hole cost read positions only.

    Args:
        pending_columns: index of the first pending-command column (6 for the layout of
            :class:`LearnedMazeModel`); columns before it beyond 4 are not binned.
        pending_bin_n: bin size of the pending commands [N].
        (others as :class:`~planners.astar.AStarPlanner`)
    """

    def __init__(self, config=None, *, goal_distance, extra_cost=None, pending_columns: int = 6,
                 pending_bin_n: float = 0.0035) -> None:
        super().__init__(config, goal_distance=goal_distance, extra_cost=extra_cost)
        if not (pending_bin_n > 0 and math.isfinite(pending_bin_n)):
            raise InvalidInputError("pending_bin_n", "must be a positive number", pending_bin_n)
        self.pending_columns = int(pending_columns)
        self.pending_bin_n = float(pending_bin_n)

    @classmethod
    def from_planner(cls, planner: AStarPlanner, **kwargs: Any) -> "ExtendedStateAStar":
        """The same search (config, heuristic field, extra cost) as ``planner``."""
        return cls(planner.config, goal_distance=planner.goal_distance, extra_cost=planner.extra_cost, **kwargs)

    def _bins(self, states: np.ndarray) -> list[tuple[int, ...]]:
        states = np.asarray(states)
        keys = super()._bins(states[:, 0:4])
        if states.shape[1] <= self.pending_columns:
            return keys
        q = np.floor(states[:, self.pending_columns:] / self.pending_bin_n + 0.5).astype(np.int64)
        return [k + tuple(row) for k, row in zip(keys, q.tolist())]
