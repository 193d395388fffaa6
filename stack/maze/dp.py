"""Dynamic programming on the marble maze (thesis §2.3): the grid, the actions, the rewards, the
transition model and greedy-policy trials.

The generic algorithms (grid, multilinear interpolation, value iteration, policy evaluation,
backup counting) are in :mod:`planners.dp`; this module sets them up for a maze:

- a uniform grid over ``(x, y, dx, dy)``: 3 mm in position over the board, 12.5 mm/s in velocity
  over -50..+50 mm/s, nodes at both ends of every range (97 x 62 x 9 x 9 = 487,134 nodes on a
  289 x 184 mm board; :class:`DPGridConfig`);
- 9 actions (each axis -0.001475, 0, +0.001475 N) or 25 (five levels per axis over the same
  range; :func:`dp_actions`);
- the analytic simulator, noise-free, at 1/60 s, as the model;
- rewards: -1 per step, +1000 on reaching the goal and -1000 on falling into a hole, both terminal
  (:class:`DPRewardConfig`);
- generalized policy iteration (§2.3.3, :meth:`MazeDP.gpi`) with the goal as the informed status.

The §2.4 measurement protocol and the cache of solved training mazes are in
:mod:`stack.maze.dp_protocol`.

See ``docs/dp.md``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from planners.dp import (
    DEFAULT_FULL_BACKUP_FRACTION,
    DEFAULT_INFORMED_THRESHOLD,
    BackupCounter,
    GeneralizedPolicyIteration,
    GridTransitions,
    GridValueFunction,
    RegularGrid,
    action_values,
    build_transitions,
    greedy_policy,
    policy_evaluation,
    value_iteration,
    value_iteration_informed,
)
from stack.errors import InvalidInputError
from stack.maze.layout import Maze
from stack.maze.physics import STATUS_GOAL, STATUS_HOLE, STATUS_NAMES, STATUS_RUNNING, MazeModel, MazePhysicsConfig

__all__ = [
    "DPGridConfig",
    "DPRewardConfig",
    "MazeDPConfig",
    "MazeDP",
    "GridPolicy",
    "TrialResult",
    "dp_actions",
    "dp_grid",
    "build_maze_dp",
    "trial",
    "DEFAULT_MAX_FORCE_N",
    "DEFAULT_DT_S",
    "TRIAL_MAX_STEPS",
]

#: Largest force per axis of the DP action set [N] (thesis §2.3).
DEFAULT_MAX_FORCE_N = 0.001475
#: DP time step [s] (thesis §2.3: "Time was discretized to 1/60th of a second").
DEFAULT_DT_S = 1.0 / 60.0
#: Step limit of a trial (thesis §2.4, fig. 2.3: a trial cut at 2100 steps scores -2100).
TRIAL_MAX_STEPS = 2100


def _positive(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise InvalidInputError(name, "must be a positive finite number", value)


def _range(name: str, value) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise InvalidInputError(name, "must be a pair (low, high)", value) from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise InvalidInputError(name, "must be finite with low < high", value)
    return lo, hi


@dataclass(frozen=True, kw_only=True)
class DPGridConfig:
    """The state grid over ``(x, y, dx, dy)``.

    Every range gets nodes at both of its ends, ``round(span / resolution) + 1`` of them, so the
    actual spacing is the resolution adjusted to divide the range evenly (3.0104 mm in x and
    3.0164 mm in y on a 289 x 184 mm board; 12.5 mm/s exactly in velocity).

    Attributes:
        position_resolution_m: requested node spacing in x and y [m] (thesis: 3 mm).
        velocity_resolution_m_s: requested node spacing in dx and dy [m/s] (thesis: 12.5 mm/s).
        velocity_range_m_s: ``(low, high)`` of both velocity axes [m/s] (thesis: -50..+50 mm/s);
            successor velocities outside it are clamped to it for interpolation.
        x_range_m, y_range_m: ``(low, high)`` position ranges [m]; ``None``: the whole board,
            ``[0, width]`` and ``[0, height]`` (nodes closer than a ball radius to an edge are
            states "inside the edge wall": the model pushes them out first).
    """

    position_resolution_m: float = 0.003
    velocity_resolution_m_s: float = 0.0125
    velocity_range_m_s: tuple[float, float] = (-0.05, 0.05)
    x_range_m: tuple[float, float] | None = None
    y_range_m: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        _positive("position_resolution_m", self.position_resolution_m)
        _positive("velocity_resolution_m_s", self.velocity_resolution_m_s)
        object.__setattr__(self, "velocity_range_m_s", _range("velocity_range_m_s", self.velocity_range_m_s))
        for name in ("x_range_m", "y_range_m"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _range(name, getattr(self, name)))

    def grid(self, maze: Maze) -> RegularGrid:
        """The :class:`~planners.dp.RegularGrid` for ``maze``."""
        x = self.x_range_m if self.x_range_m is not None else (0.0, maze.width_m)
        y = self.y_range_m if self.y_range_m is not None else (0.0, maze.height_m)
        v = self.velocity_range_m_s
        p, dv = self.position_resolution_m, self.velocity_resolution_m_s
        return RegularGrid.from_resolution((x[0], y[0], v[0], v[0]), (x[1], y[1], v[1], v[1]), (p, p, dv, dv))


@dataclass(frozen=True, kw_only=True)
class DPRewardConfig:
    """Rewards (thesis §2.3 gives only their signs; the values match :class:`MazeEnvConfig`).

    Attributes:
        step_reward: reward of every step, terminal ones included (-1: a trial cut at 2100
            steps scores -2100).
        goal_reward: extra terminal reward when the step reaches the goal.
        hole_reward: extra terminal reward when the step falls into a hole.
    """

    step_reward: float = -1.0
    goal_reward: float = 1000.0
    hole_reward: float = -1000.0

    def __post_init__(self) -> None:
        for name in ("step_reward", "goal_reward", "hole_reward"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InvalidInputError(name, "must be a finite number", value)

    @property
    def terminal_rewards(self) -> dict[int, float]:
        return {STATUS_GOAL: float(self.goal_reward), STATUS_HOLE: float(self.hole_reward)}

    def reward_table(self) -> np.ndarray:
        """Full reward of a step by status (running, goal, hole)."""
        return np.array([self.step_reward, self.step_reward + self.goal_reward, self.step_reward + self.hole_reward])


@dataclass(frozen=True, kw_only=True)
class MazeDPConfig:
    """Everything that defines a maze DP problem.

    Attributes:
        grid: the state grid.
        rewards: the rewards.
        n_actions: 9 (three force levels per axis, the default) or 25 (five, §2.5).
        max_force_n: the largest force per axis [N]; the levels are evenly spaced in
            ``[-max_force_n, +max_force_n]``.
        dt_s: model step [s].
        physics: simulator parameters other than the step (noise must be 0: the DP model is
            deterministic); ``None``: the defaults.
        frac_dtype: ``"float32"`` (default, half the memory traffic) or ``"float64"`` storage of
            the successors' in-cell fractions.
    """

    grid: DPGridConfig = field(default_factory=DPGridConfig)
    rewards: DPRewardConfig = field(default_factory=DPRewardConfig)
    n_actions: int = 9
    max_force_n: float = DEFAULT_MAX_FORCE_N
    dt_s: float = DEFAULT_DT_S
    physics: MazePhysicsConfig | None = None
    frac_dtype: str = "float32"

    def __post_init__(self) -> None:
        if self.n_actions not in (9, 25):
            raise InvalidInputError("n_actions", "must be 9 or 25", self.n_actions)
        _positive("max_force_n", self.max_force_n)
        _positive("dt_s", self.dt_s)
        if self.physics is not None and self.physics.noise_scale != 0:
            raise InvalidInputError("physics.noise_scale", "the DP model is noise-free: must be 0", self.physics.noise_scale)
        if self.frac_dtype not in ("float32", "float64"):
            raise InvalidInputError("frac_dtype", "must be 'float32' or 'float64'", self.frac_dtype)

    def physics_config(self) -> MazePhysicsConfig:
        base = self.physics if self.physics is not None else MazePhysicsConfig()
        return dataclasses.replace(base, dt_s=self.dt_s)

    def actions(self) -> np.ndarray:
        return dp_actions(self.n_actions, max_force_n=self.max_force_n)


def dp_actions(n_actions: int = 9, *, max_force_n: float = DEFAULT_MAX_FORCE_N) -> np.ndarray:
    """The discrete force set ``(n_actions, 2)`` [N]: ``L = sqrt(n_actions)`` evenly spaced levels
    per axis over ``[-max_force_n, max_force_n]``; action ``i * L + j`` is ``(level_i, level_j)``
    (so the zero force is the middle action: index 4 of 9, 12 of 25)."""
    levels_per_axis = math.isqrt(int(n_actions))
    if levels_per_axis**2 != n_actions or levels_per_axis < 2:
        raise InvalidInputError("n_actions", "must be a square of an integer >= 2 (9 or 25)", n_actions)
    levels = np.linspace(-max_force_n, max_force_n, levels_per_axis)
    fx, fy = np.meshgrid(levels, levels, indexing="ij")
    return np.column_stack([fx.ravel(), fy.ravel()])


def dp_grid(maze: Maze, config: DPGridConfig | None = None) -> RegularGrid:
    """The DP state grid of ``maze`` (see :class:`DPGridConfig`)."""
    return (config if config is not None else DPGridConfig()).grid(maze)


# ============================================================================ problem
@dataclass(frozen=True, eq=False)
class MazeDP:
    """A maze's DP problem: the grid, the model and the successors of every (node, action).

    Build with :func:`build_maze_dp`. Values are flat arrays over the grid nodes (C order over
    ``(x, y, dx, dy)``); :meth:`initial_values` gives zeros.
    """

    maze: Maze
    config: MazeDPConfig
    grid: RegularGrid
    actions: np.ndarray
    model: MazeModel
    transitions: GridTransitions
    build_time_s: float

    @property
    def n_states(self) -> int:
        return self.transitions.n_states

    @property
    def n_actions(self) -> int:
        return self.transitions.n_actions

    def initial_values(self) -> np.ndarray:
        return np.zeros(self.n_states)

    def value_iteration(self, values: np.ndarray | None = None, *, sweeps: int = 1,
                        counter: BackupCounter | None = None, backend: str = "fused") -> np.ndarray:
        """``sweeps`` value-iteration sweeps from ``values`` (zeros when None)."""
        v = self.initial_values() if values is None else values
        return value_iteration(self.transitions, v, sweeps=sweeps, counter=counter, backend=backend)

    def policy_evaluation(self, policy: np.ndarray, values: np.ndarray | None = None, *, sweeps: int = 1,
                          counter: BackupCounter | None = None, backend: str = "fused") -> np.ndarray:
        """``sweeps`` policy-evaluation sweeps of ``policy`` (action indices per node)."""
        v = self.initial_values() if values is None else values
        return policy_evaluation(self.transitions, policy, v, sweeps=sweeps, counter=counter, backend=backend)

    def value_iteration_informed(self, values: np.ndarray | None = None, goal_weight: np.ndarray | None = None, *,
                                 sweeps: int = 1, counter: BackupCounter | None = None
                                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Value iteration that also propagates the goal weight (reaching the goal: 1, a hole: 0;
        :func:`planners.dp.value_iteration_informed`). Returns ``(values, goal_weight, policy)``."""
        v = self.initial_values() if values is None else values
        return value_iteration_informed(self.transitions, v, goal_weight, sweeps=sweeps, counter=counter,
                                        informed_statuses=(STATUS_GOAL,))

    def gpi(self, policy: np.ndarray, values: np.ndarray | None = None, goal_weight: np.ndarray | None = None, *,
            rng: np.random.Generator | int, full_backup_fraction: float = DEFAULT_FULL_BACKUP_FRACTION,
            informed_threshold: float = DEFAULT_INFORMED_THRESHOLD) -> GeneralizedPolicyIteration:
        """Generalized policy iteration (thesis §2.3.3) from ``policy`` (action indices per node)
        and ``values`` (zeros when None); call ``.run(sweeps, counter=...)`` on the result. The goal
        is informed, holes are not (:class:`planners.dp.GeneralizedPolicyIteration`)."""
        for name, value in (("full_backup_fraction", full_backup_fraction), ("informed_threshold", informed_threshold)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InvalidInputError(name, "must be a finite number", value)
        if not 0.0 <= full_backup_fraction <= 1.0:
            raise InvalidInputError("full_backup_fraction", "must be in [0, 1]", full_backup_fraction)
        if not 0.0 < informed_threshold <= 1.0:
            raise InvalidInputError("informed_threshold", "must be in (0, 1]", informed_threshold)
        if not isinstance(rng, np.random.Generator) and (isinstance(rng, bool) or not isinstance(rng, (int, np.integer))
                                                         or rng < 0):
            raise InvalidInputError("rng", "must be a numpy.random.Generator or a non-negative integer seed", rng)
        pi = np.asarray(policy)
        if pi.shape != (self.n_states,) or not np.issubdtype(pi.dtype, np.integer) or (
                pi.size and (pi.min() < 0 or pi.max() >= self.n_actions)):
            raise InvalidInputError("policy", f"must be ({self.n_states},) integer action indices in "
                                    f"[0, {self.n_actions})", pi.shape)
        if values is not None and np.shape(values) != (self.n_states,):
            raise InvalidInputError("values", f"must have shape ({self.n_states},)", np.shape(values))
        return GeneralizedPolicyIteration(self.transitions, pi, values, goal_weight, rng=rng,
                                          full_backup_fraction=float(full_backup_fraction),
                                          informed_threshold=float(informed_threshold),
                                          informed_statuses=(STATUS_GOAL,))

    def greedy_policy(self, values: np.ndarray) -> np.ndarray:
        """Greedy action index per node (not counted as backups)."""
        return greedy_policy(self.transitions, values)[0]

    def action_values(self, values: np.ndarray, states: np.ndarray | None = None, *,
                      counter: BackupCounter | None = None) -> np.ndarray:
        return action_values(self.transitions, values, states, counter=counter)

    def value_function(self, values: np.ndarray) -> GridValueFunction:
        return GridValueFunction(self.grid, values)

    def trial(self, values: np.ndarray | None = None, *, policy: np.ndarray | None = None,
              max_steps: int = TRIAL_MAX_STEPS, start: np.ndarray | None = None, clamp_velocity: bool = True,
              record: bool = False) -> "TrialResult":
        """A greedy trial on this problem's model (see :func:`trial`): with ``values``, the action
        maximising ``r + V(s')``; with ``policy``, the nearest node's action."""
        if (values is None) == (policy is None):
            raise InvalidInputError("values/policy", "give exactly one")
        controller = self.value_function(values) if values is not None else GridPolicy(self.grid, policy)
        return trial(self.maze, controller, config=self.config, max_steps=max_steps, start=start,
                     model=self.model, clamp_velocity=clamp_velocity, record=record)


def build_maze_dp(maze: Maze, config: MazeDPConfig | None = None) -> MazeDP:
    """Grid ``maze``, step every node under every action with the noise-free simulator at
    ``config.dt_s`` and store the successors (:func:`planners.dp.build_transitions`)."""
    cfg = config if config is not None else MazeDPConfig()
    t0 = time.perf_counter()
    grid = cfg.grid.grid(maze)
    model = MazeModel(maze, cfg.physics_config())
    actions = cfg.actions()
    transitions = build_transitions(
        model, grid, actions, dt_s=cfg.dt_s, step_reward=cfg.rewards.step_reward,
        terminal_rewards=cfg.rewards.terminal_rewards, frac_dtype=np.dtype(cfg.frac_dtype),
    )
    return MazeDP(maze=maze, config=cfg, grid=grid, actions=actions, model=model, transitions=transitions,
                  build_time_s=time.perf_counter() - t0)


# ============================================================================= trials
@dataclass(frozen=True, eq=False)
class GridPolicy:
    """An action index per grid node; at a continuous state the nearest node's action."""

    grid: RegularGrid
    actions: np.ndarray

    def __post_init__(self) -> None:
        a = np.ascontiguousarray(self.actions, dtype=np.int64).reshape(-1)
        if a.shape[0] != self.grid.n_nodes:
            raise InvalidInputError("policy", f"must have {self.grid.n_nodes} entries", a.shape)
        object.__setattr__(self, "actions", a)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return self.actions[self.grid.nearest_node(points)]


@dataclass(frozen=True)
class TrialResult:
    """One greedy trial.

    Attributes:
        reward: total reward (``-steps`` plus the terminal reward, if any).
        outcome: ``"goal"``, ``"hole"`` or ``"timeout"``.
        steps: steps taken.
        states: ``(steps + 1, 4)`` visited states when recorded, else only the start and the end.
        actions: ``(steps,)`` action indices when recorded, else empty.
    """

    reward: float
    outcome: str
    steps: int
    states: np.ndarray
    actions: np.ndarray

    @property
    def solved(self) -> bool:
        return self.outcome == "goal"


def trial(
    maze: Maze,
    controller: GridValueFunction | GridPolicy,
    *,
    config: MazeDPConfig | None = None,
    max_steps: int = TRIAL_MAX_STEPS,
    start: np.ndarray | None = None,
    model: MazeModel | None = None,
    clamp_velocity: bool = True,
    record: bool = False,
) -> TrialResult:
    """Run the marble from ``start`` (the maze's start at rest by default) on the noise-free
    analytic model at ``config.dt_s`` for at most ``max_steps`` steps.

    ``clamp_velocity`` (default): after every step the velocity is clamped to the grid's velocity
    range (``config.grid.velocity_range_m_s``, thesis: "speeds between -50mm/s to +50mm/s ... were
    allowed"), so the trial runs the same dynamics the DP's model describes (successors' velocities
    are clamped there for interpolation). Without it the greedy policy, which sees no value beyond
    the velocity edge, accelerates the marble far past 50 mm/s and the one-step lookahead no longer
    predicts it (on maze A it falls into a hole even after value iteration has converged).

    With a :class:`~planners.dp.GridValueFunction` the action is the one maximising
    ``r(s, a) + V(s(a))`` (the reward alone for a terminal step; ties to the lowest index), the
    thesis' "best action with respect to the expected reward based on the current estimate of the
    value function" (§2.4); with a :class:`GridPolicy`, the nearest node's action. The reward is
    ``config.rewards`` summed over the steps, so a trial cut at 2100 steps scores -2100.
    """
    cfg = config if config is not None else MazeDPConfig()
    if not (isinstance(max_steps, int) and max_steps >= 0):
        raise InvalidInputError("max_steps", "must be a non-negative integer", max_steps)
    mdl = model if model is not None else MazeModel(maze, cfg.physics_config())
    actions = cfg.actions()
    n_actions = actions.shape[0]
    rtab = cfg.rewards.reward_table()
    state = np.array(maze.start_state if start is None else start, dtype=np.float64).reshape(4)
    by_value = isinstance(controller, GridValueFunction)
    if not by_value and not isinstance(controller, GridPolicy):
        raise InvalidInputError("controller", "must be a GridValueFunction or a GridPolicy", type(controller).__name__)
    visited = [state.copy()]
    chosen: list[int] = []
    total = 0.0
    outcome = "timeout"
    steps = 0
    dt = cfg.dt_s
    v_low, v_high = cfg.grid.velocity_range_m_s
    for _ in range(max_steps):
        if by_value:
            res = mdl.step_batch(np.broadcast_to(state, (n_actions, 4)), actions, dt_s=dt)
            status = res.status.astype(np.int64)
            q = rtab[status] + np.where(status == STATUS_RUNNING, controller(res.states), 0.0)
            a = int(np.argmax(q))
            nxt, st = res.states[a], int(status[a])
        else:
            a = int(controller(state[None, :])[0])
            res = mdl.step(state, actions[a], dt_s=dt)
            nxt, st = res.state, int(res.status)
        total += float(rtab[st])
        steps += 1
        state = np.array(nxt, dtype=np.float64)
        if clamp_velocity and st == STATUS_RUNNING:
            np.clip(state[2:], v_low, v_high, out=state[2:])
        if record:
            visited.append(state.copy())
            chosen.append(a)
        if st != STATUS_RUNNING:
            outcome = STATUS_NAMES[st]
            break
    if not record:
        visited.append(state.copy())
    return TrialResult(reward=total, outcome=outcome, steps=steps, states=np.array(visited),
                       actions=np.array(chosen, dtype=np.int64))
