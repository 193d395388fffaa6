"""Local linear feedback along stored trajectories: time-varying LQR gains (thesis §3.2–3.3.1).

The thesis' library policy applies the planned action of the nearest stored state as it is
(§3.3.1). Its earlier trajectory libraries [1, 2] were built with DDP, which gives each stored
state a *local linear policy* ``u = u_k - K_k (x - x_k)``, and §3.3.1 names DDP as the way to
locally optimise A*'s trajectories. This module computes such gains for an A* (or OMPL) trajectory
without changing the trajectory: the dynamics are linearised along it by central finite
differences of a deterministic :class:`~planners.model.BatchModel` (the analytic maze simulator)
and a finite-horizon discrete Riccati recursion gives one gain per segment. The library stores
the gains beside the actions; :class:`~stack.library.policy.LibraryPolicy` with feedback adds the
correction of the nearest pair and clips the force to the action bounds. Measured effect and
defaults: ``docs/library_policy.md`` ("Local feedback").

State ``(x, y, dx, dy)`` [m, m/s], action ``(fx, fy)`` [N]. Quadratic costs per step
``e' Q e + v' R v`` with ``e`` the state error and ``v`` the force correction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planners.model import STATUS_RUNNING, BatchModel
from stack.errors import InvalidInputError

__all__ = ["FeedbackConfig", "linearize_along", "tvlqr_gains", "trajectory_gains"]


@dataclass(frozen=True, kw_only=True)
class FeedbackConfig:
    """Costs and differencing steps of the local feedback gains.

    Attributes:
        q_position: state-error cost of ``x`` and ``y`` [1/m^2]. 1e4 = the library metric's
            position weight (100 /m) squared: 1 cm of error costs 1.
        q_velocity: cost of ``dx`` and ``dy`` errors [s^2/m^2]; 1e2 = the velocity weight (10 s/m)
            squared: 0.1 m/s costs 1.
        r_force: cost of the force correction [1/N^2]; 3e3 makes a correction of about 0.018 N
            cost 1, so a 1 cm error asks for a few mN (the A* forces are at most 0.007 N).
        terminal_scale: the final state's cost is ``terminal_scale * Q``.
        max_force_n: per-axis bound of the corrected force [N] (the planners' action bound).
        position_step_m, velocity_step_m_s, force_step_n: central-difference steps.
    """

    q_position: float = 1e4
    q_velocity: float = 1e2
    r_force: float = 3e3
    terminal_scale: float = 1.0
    max_force_n: float = 0.007
    position_step_m: float = 1e-4
    velocity_step_m_s: float = 1e-3
    force_step_n: float = 1e-4

    def __post_init__(self) -> None:
        for name in ("q_position", "q_velocity", "r_force", "max_force_n", "position_step_m",
                     "velocity_step_m_s", "force_step_n"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
                raise InvalidInputError(name, "must be a positive finite number", value)
        if isinstance(self.terminal_scale, bool) or not (math.isfinite(self.terminal_scale) and self.terminal_scale >= 0):
            raise InvalidInputError("terminal_scale", "must be a non-negative finite number", self.terminal_scale)

    @property
    def Q(self) -> np.ndarray:
        """``(4, 4)`` state-error cost."""
        return np.diag([self.q_position, self.q_position, self.q_velocity, self.q_velocity]).astype(np.float64)

    @property
    def R(self) -> np.ndarray:
        """``(2, 2)`` force-correction cost."""
        return self.r_force * np.eye(2)


def linearize_along(
    model: BatchModel,
    states: np.ndarray,
    actions: np.ndarray,
    *,
    dt_s: float,
    config: FeedbackConfig | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Jacobians ``A_k = d x_{k+1} / d x_k`` ``(T, 4, 4)`` and ``B_k = d x_{k+1} / d u_k``
    ``(T, 4, 2)`` of ``model`` along a trajectory, by central differences in one batched call.

    A segment whose perturbed successors are not all still running (one reaches the goal or a
    hole: the successor is then the state at the event, not after ``dt_s``) has no usable
    difference; it takes the Jacobians of the nearest valid segment. Returns ``(A, B, valid)``
    with ``valid (T,)`` marking the segments differenced directly. No valid segment at all: the
    Jacobians are zero (and so the gains will be).
    """
    cfg = config if config is not None else FeedbackConfig()
    s = np.asarray(states, dtype=np.float64)
    a = np.asarray(actions, dtype=np.float64)
    if s.ndim != 2 or s.shape[1] != 4 or a.ndim != 2 or a.shape != (s.shape[0] - 1, 2) or a.shape[0] < 1:
        raise InvalidInputError("states/actions", "must have shapes (T+1, 4) and (T, 2) with T >= 1", (s.shape, a.shape))
    T = a.shape[0]
    eps_x = np.array([cfg.position_step_m, cfg.position_step_m, cfg.velocity_step_m_s, cfg.velocity_step_m_s])
    eps_u = cfg.force_step_n
    # 12 perturbed samples per segment: +-x_i (8), +-u_j (4).
    dx = np.zeros((12, 4))
    du = np.zeros((12, 2))
    for i in range(4):
        dx[2 * i, i], dx[2 * i + 1, i] = eps_x[i], -eps_x[i]
    for j in range(2):
        du[8 + 2 * j, j], du[9 + 2 * j, j] = eps_u, -eps_u
    X = (s[:T, None, :] + dx[None]).reshape(-1, 4)
    U = (a[:, None, :] + du[None]).reshape(-1, 2)
    step = model.step_batch(X, U, dt_s=dt_s)
    nxt = np.asarray(step.states, dtype=np.float64).reshape(T, 12, 4)
    valid = np.all(np.asarray(step.status).reshape(T, 12) == STATUS_RUNNING, axis=1)
    A = np.empty((T, 4, 4))
    B = np.empty((T, 4, 2))
    for i in range(4):
        A[:, :, i] = (nxt[:, 2 * i] - nxt[:, 2 * i + 1]) / (2.0 * eps_x[i])
    for j in range(2):
        B[:, :, j] = (nxt[:, 8 + 2 * j] - nxt[:, 9 + 2 * j]) / (2.0 * eps_u)
    if not valid.all():
        good = np.flatnonzero(valid)
        if good.size == 0:
            return np.zeros_like(A), np.zeros_like(B), valid
        bad = np.flatnonzero(~valid)
        pos = np.searchsorted(good, bad).clip(0, good.size - 1)
        left = good[np.maximum(pos - 1, 0)]
        right = good[pos]
        nearest = np.where(np.abs(bad - left) <= np.abs(right - bad), left, right)
        A[bad] = A[nearest]
        B[bad] = B[nearest]
    return A, B, valid


def tvlqr_gains(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, Q_final: np.ndarray) -> np.ndarray:
    """Finite-horizon discrete LQR gains ``K (T, m, n)`` for ``e_{k+1} = A_k e_k + B_k v_k``,
    cost ``sum_k (e_k' Q e_k + v_k' R v_k) + e_T' Q_final e_T``; optimal ``v_k = -K_k e_k``."""
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    T, n, m = B.shape
    P = np.array(Q_final, dtype=np.float64)
    K = np.empty((T, m, n))
    for k in range(T - 1, -1, -1):
        Ak, Bk = A[k], B[k]
        BtP = Bk.T @ P
        K[k] = np.linalg.solve(R + BtP @ Bk, BtP @ Ak)
        P = Q + Ak.T @ P @ (Ak - Bk @ K[k])
        P = 0.5 * (P + P.T)
    return K


def trajectory_gains(
    model: BatchModel,
    states: np.ndarray,
    actions: np.ndarray,
    *,
    dt_s: float,
    config: FeedbackConfig | None = None,
) -> np.ndarray:
    """Local feedback gains ``(T, 2, 4)`` of one trajectory: ``u = u_k - K_k (x - x_k)``."""
    cfg = config if config is not None else FeedbackConfig()
    A, B, _ = linearize_along(model, states, actions, dt_s=dt_s, config=cfg)
    return tvlqr_gains(A, B, cfg.Q, cfg.R, cfg.terminal_scale * cfg.Q)
