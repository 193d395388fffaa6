"""Dynamic programming on a regular grid with multilinear interpolation (thesis §2.3, eqs. 2.1-2.2).

Generic: a :class:`RegularGrid` over a box of a ``d``-dimensional state space (``d <= 4`` for the
fused kernels), a finite action set, and any deterministic :class:`~planners.model.BatchModel`.
The value function lives on the grid nodes and is multilinearly interpolated between the
``2**d`` nodes around a point (Davies [13]); points outside the box are clamped to it.

**Transitions** (:class:`GridTransitions`, built once by :func:`build_transitions`): every node is
stepped under every action by the model; a successor that is still running is stored in a *fused*
form, the flat index of the lower corner of its grid cell (``int32``) plus its ``d`` fractional
coordinates inside that cell (``float32`` by default, ``float64`` optionally). The ``2**d`` node
indices are ``base + corner_offsets`` and the weights are products of the fractions, so neither is
stored: 20 bytes per (state, action) in 4-D instead of 16 x (4 + 8) = 192 bytes for explicit
indices and float64 weights (:meth:`GridTransitions.sparse_matrices` builds those, one CSR matrix
per action, as the reference backend). A transition the model reports as terminal (goal, failure,
inside the step) stores ``base = -status`` and is not bootstrapped: its backup is the reward alone.

**Rewards**: ``step_reward`` for every step, plus ``terminal_rewards[status]`` on a terminal step.

**Sweeps** (:func:`value_iteration`, eq. 2.1; :func:`policy_evaluation`, eq. 2.2) are synchronous:
every state is updated from the previous sweep's values. The fused kernels (numba, parallel over
states) interpolate, add the reward and take the max over actions in one pass.

**Backups** are counted by a :class:`BackupCounter`: one state evaluated under one action is one
backup, so a value-iteration sweep adds ``n_states * n_actions``, a policy-evaluation sweep
``n_states`` and :func:`action_values` on ``m`` states ``m * n_actions``. See ``docs/dp.md``.

**Generalized policy iteration** (:class:`GeneralizedPolicyIteration`, §2.3.3): policy-evaluation
sweeps on the current policy; in a small random fraction of the states a full backup (eq. 2.1)
whose policy change is accepted only where the new action's successor is *informed*, i.e. its
value has come from the goal. The flag is carried as a *goal weight* ``G`` in [0, 1] propagated
with the values: 1 for a transition into the goal, 0 into a hole, and at an interpolated successor
the same multilinear interpolation of the corners' ``G`` as of their values (the share of the
successor's value that traces back to the goal rather than to the initial values or a hole);
informed means ``G >= informed_threshold`` (default 0.5). :func:`value_iteration_informed`
propagates ``G`` along value iteration's maximising action.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numba as nb
import numpy as np
import scipy.sparse as sp

from planners.model import STATUS_GOAL, STATUS_RUNNING, BatchModel

__all__ = [
    "RegularGrid",
    "BackupCounter",
    "GridTransitions",
    "GridValueFunction",
    "build_transitions",
    "value_iteration",
    "policy_evaluation",
    "greedy_policy",
    "action_values",
    "PolicyTable",
    "corner_weights",
    "MAX_FUSED_DIM",
    "successor_goal_weights",
    "informed_mask",
    "value_iteration_informed",
    "GPIStats",
    "GeneralizedPolicyIteration",
    "generalized_policy_iteration",
    "DEFAULT_FULL_BACKUP_FRACTION",
    "DEFAULT_INFORMED_THRESHOLD",
]

#: The fused kernels handle grids of up to this many dimensions (lower ones are padded).
MAX_FUSED_DIM = 4

# A grid coordinate within this distance (in cells) of an integer is snapped to it, so a point
# computed as ``low + k * spacing`` interpolates exactly the node ``k`` despite rounding.
_SNAP_CELLS = 1e-12

# Kernel floating-point flags: only FMA contraction (``a + t * (b - a)`` becomes one fused
# multiply-add; ~8 % faster sweeps); no reassociation, no finite-math assumptions (``-inf`` is used).
_FP = {"contract"}


# =========================================================================== grid
@dataclass(frozen=True)
class RegularGrid:
    """A regular grid with nodes at both ends of every range.

    Node ``k`` of dimension ``j`` is at ``low[j] + k * spacing[j]`` with
    ``spacing[j] = (high[j] - low[j]) / (counts[j] - 1)``, so the first node is at ``low`` and the
    last exactly at ``high``. Flat node indices are C order (the last dimension varies fastest).

    Attributes:
        low, high: box bounds per dimension (tuples of floats, ``low < high``).
        counts: nodes per dimension (each ``>= 2``).
    """

    low: tuple[float, ...]
    high: tuple[float, ...]
    counts: tuple[int, ...]

    def __post_init__(self) -> None:
        low = tuple(float(v) for v in np.asarray(self.low, dtype=np.float64).reshape(-1))
        high = tuple(float(v) for v in np.asarray(self.high, dtype=np.float64).reshape(-1))
        counts = tuple(int(v) for v in np.asarray(self.counts).reshape(-1))
        if not (len(low) == len(high) == len(counts) >= 1):
            raise ValueError("low, high and counts must have one common length >= 1")
        for lo, hi, n in zip(low, high, counts):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"grid bounds must be finite with low < high, got ({lo}, {hi})")
            if n < 2:
                raise ValueError(f"every dimension needs at least 2 nodes, got {n}")
        if math.prod(counts) >= 2**31:
            raise ValueError("too many nodes for int32 indices")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)
        object.__setattr__(self, "counts", counts)

    @classmethod
    def from_resolution(cls, low: Sequence[float], high: Sequence[float], resolution: Sequence[float]) -> "RegularGrid":
        """Nodes at both ends of every range, ``round(span / resolution) + 1`` of them (at least 2),
        so the spacing is the requested resolution adjusted to divide the range evenly."""
        low_a = np.asarray(low, dtype=np.float64)
        high_a = np.asarray(high, dtype=np.float64)
        res = np.asarray(resolution, dtype=np.float64)
        if low_a.shape != high_a.shape or low_a.shape != res.shape or not (res > 0).all():
            raise ValueError("low, high and resolution must match in shape and resolution be positive")
        counts = np.maximum(2, np.rint((high_a - low_a) / res).astype(np.int64) + 1)
        return cls(tuple(low_a), tuple(high_a), tuple(int(c) for c in counts))

    # ------------------------------------------------------------------ shape
    @property
    def ndim(self) -> int:
        return len(self.counts)

    @property
    def shape(self) -> tuple[int, ...]:
        return self.counts

    @property
    def n_nodes(self) -> int:
        return int(math.prod(self.counts))

    @property
    def low_array(self) -> np.ndarray:
        return np.array(self.low)

    @property
    def high_array(self) -> np.ndarray:
        return np.array(self.high)

    @property
    def spacing(self) -> np.ndarray:
        return (self.high_array - self.low_array) / (np.array(self.counts) - 1)

    @property
    def strides(self) -> np.ndarray:
        """Flat-index stride of each dimension (C order), int64."""
        s = np.ones(self.ndim, dtype=np.int64)
        for j in range(self.ndim - 2, -1, -1):
            s[j] = s[j + 1] * self.counts[j + 1]
        return s

    @property
    def corner_offsets(self) -> np.ndarray:
        """``(2**d,)`` flat offsets of the cell corners from its lower corner; corner ``c`` is
        one node up in dimension ``j`` when bit ``j`` of ``c`` is set."""
        c = np.arange(2**self.ndim)
        bits = (c[:, None] >> np.arange(self.ndim)[None, :]) & 1
        return (bits * self.strides[None, :]).sum(axis=1)

    def axes(self) -> list[np.ndarray]:
        """Node coordinates per dimension (the last one exactly ``high``)."""
        out = []
        for lo, hi, n in zip(self.low, self.high, self.counts):
            h = (hi - lo) / (n - 1)
            a = lo + h * np.arange(n, dtype=np.float64)
            a[-1] = hi
            out.append(a)
        return out

    def nodes(self) -> np.ndarray:
        """All node coordinates ``(n_nodes, d)`` in flat-index order."""
        mesh = np.meshgrid(*self.axes(), indexing="ij")
        return np.stack([m.reshape(-1) for m in mesh], axis=1)

    def nearest_node(self, points: np.ndarray) -> np.ndarray:
        """Flat index of the node nearest to each point ``(N, d)`` (clamped to the box)."""
        p = self._points(points)
        u = np.clip((p - self.low_array) / self.spacing, 0.0, np.array(self.counts) - 1.0)
        i = np.rint(u).astype(np.int64)
        return i @ self.strides

    # ---------------------------------------------------------- interpolation
    def _points(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64)
        if p.ndim == 1:
            p = p[None, :]
        if p.ndim != 2 or p.shape[1] != self.ndim:
            raise ValueError(f"points must have shape (N, {self.ndim})")
        return p

    def locate(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cell of each point ``(N, d)``: ``base (N,)`` int64, the flat index of the cell's lower
        corner, and ``frac (N, d)`` in ``[0, 1]``, the position inside the cell. Points outside the
        box are clamped to it; the upper boundary belongs to the last cell (``frac = 1``)."""
        p = self._points(points)
        n = np.array(self.counts)
        u = (p - self.low_array) / self.spacing
        np.clip(u, 0.0, n - 1.0, out=u)
        r = np.rint(u)
        snap = np.abs(u - r) < _SNAP_CELLS
        u[snap] = r[snap]
        i = np.minimum(np.floor(u).astype(np.int64), n - 2)
        frac = u - i
        return i @ self.strides, frac

    def weights(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Multilinear interpolation stencil: node indices ``(N, 2**d)`` int64 and weights
        ``(N, 2**d)`` (non-negative, summing to 1) for every point."""
        base, frac = self.locate(points)
        return base[:, None] + self.corner_offsets[None, :], corner_weights(frac)

    def interpolate(self, values: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Multilinear interpolation of node ``values (n_nodes,)`` at ``points (N, d)``."""
        v = np.asarray(values, dtype=np.float64).reshape(-1)
        if v.shape[0] != self.n_nodes:
            raise ValueError(f"values must have {self.n_nodes} entries")
        idx, w = self.weights(points)
        return (v[idx] * w).sum(axis=1)


def corner_weights(frac: np.ndarray) -> np.ndarray:
    """Weights ``(N, 2**d)`` of the cell corners from fractions ``(N, d)``; corner ``c`` takes
    ``frac[j]`` in dimension ``j`` when bit ``j`` of ``c`` is set and ``1 - frac[j]`` otherwise."""
    frac = np.asarray(frac, dtype=np.float64)
    n, d = frac.shape
    w = np.ones((n, 1))
    for j in range(d):
        t = frac[:, j : j + 1]
        w = np.concatenate([w * (1.0 - t), w * t], axis=1)  # the "up" half of dimension j at +2**j
    return w


# ====================================================================== counter
class BackupCounter:
    """Running count of value backups (one state evaluated under one action = one backup).

    Sweeps add to it when passed as ``counter=``; other algorithms (e.g. the full backups of
    generalized policy iteration, including ones whose policy change is rejected) call :meth:`add`.
    """

    __slots__ = ("count",)

    def __init__(self, count: int = 0) -> None:
        self.count = int(count)

    def add(self, n: int) -> int:
        """Add ``n >= 0`` backups; returns the new total."""
        n = int(n)
        if n < 0:
            raise ValueError("backup counts only grow")
        self.count += n
        return self.count

    def reset(self) -> None:
        self.count = 0

    def __int__(self) -> int:
        return self.count

    def __repr__(self) -> str:
        return f"BackupCounter({self.count})"


# ================================================================== transitions
@dataclass(frozen=True, eq=False)
class GridTransitions:
    """Successors of every grid node under every action, in fused form.

    Attributes:
        grid: the state grid.
        actions: ``(A, k)`` the actions, in index order.
        base: ``(N, A)`` int32; ``>= 0``: flat index of the lower corner of the successor's cell
            (running); ``< 0``: ``-status`` of a terminal transition (not bootstrapped).
        frac: ``(N, A, 4)`` float32 or float64; the successor's fractions inside its cell, padded
            with zeros beyond the grid's dimension (unused where ``base < 0``).
        reward_table: ``(S,)`` float64; ``reward_table[status]`` is the full reward of a
            transition ending with ``status`` (``reward_table[0] = step_reward``).
        dt_s: the model step used.
    """

    grid: RegularGrid
    actions: np.ndarray
    base: np.ndarray
    frac: np.ndarray
    reward_table: np.ndarray
    dt_s: float

    @property
    def n_states(self) -> int:
        return self.base.shape[0]

    @property
    def n_actions(self) -> int:
        return self.base.shape[1]

    @property
    def nbytes(self) -> int:
        return int(self.base.nbytes + self.frac.nbytes)

    @property
    def status(self) -> np.ndarray:
        """``(N, A)`` int8 status of each transition (0 running)."""
        return np.where(self.base < 0, -self.base, 0).astype(np.int8)

    def rewards(self) -> np.ndarray:
        """``(N, A)`` reward of each transition."""
        return self.reward_table[self.status]

    def padded_strides(self) -> np.ndarray:
        """``(4,)`` int64 strides, zero for padding dimensions."""
        s = np.zeros(MAX_FUSED_DIM, dtype=np.int64)
        s[: self.grid.ndim] = self.grid.strides
        return s

    def successor_weights(self, action: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For one action: ``running (N,)`` bool, node indices ``(N, 2**d)`` and weights
        ``(N, 2**d)`` float64 (zero rows where not running)."""
        b = self.base[:, action].astype(np.int64)
        running = b >= 0
        d = self.grid.ndim
        w = corner_weights(self.frac[:, action, :d].astype(np.float64))
        w[~running] = 0.0
        idx = np.where(running, b, 0)[:, None] + self.grid.corner_offsets[None, :]
        return running, idx, w

    def sparse_matrices(self) -> list[sp.csr_matrix]:
        """One ``(N, N)`` CSR matrix per action: row ``s`` holds the interpolation weights of the
        successor of ``s`` (empty for terminal transitions). The reference / baseline backend."""
        out = []
        n = self.n_states
        k = 2**self.grid.ndim
        for a in range(self.n_actions):
            running, idx, w = self.successor_weights(a)
            indptr = np.zeros(n + 1, dtype=np.int64)
            np.cumsum(running.astype(np.int64) * k, out=indptr[1:])
            m = sp.csr_matrix((w[running].ravel(), idx[running].ravel().astype(np.int32), indptr), shape=(n, n))
            out.append(m)
        return out

    def sparse_backend(self) -> tuple[list[sp.csr_matrix], np.ndarray]:
        """The matrices of :meth:`sparse_matrices` and the rewards ``(A, N)``, built on first use
        and kept on this object."""
        cached = self.__dict__.get("_sparse")
        if cached is None:
            cached = (self.sparse_matrices(), np.ascontiguousarray(self.rewards().T))
            object.__setattr__(self, "_sparse", cached)
        return cached

    def with_frac_dtype(self, dtype) -> "GridTransitions":
        """The same transitions with fractions stored as ``dtype`` (float32 or float64)."""
        return GridTransitions(grid=self.grid, actions=self.actions, base=self.base,
                               frac=np.ascontiguousarray(self.frac, dtype=dtype),
                               reward_table=self.reward_table, dt_s=self.dt_s)


def build_transitions(
    model: BatchModel,
    grid: RegularGrid,
    actions: np.ndarray,
    *,
    dt_s: float,
    step_reward: float = -1.0,
    terminal_rewards: Mapping[int, float],
    frac_dtype=np.float32,
    chunk_states: int = 1 << 18,
) -> GridTransitions:
    """Step every grid node under every action with ``model`` (deterministic) and store the
    successors' cells (see :class:`GridTransitions`).

    Args:
        model: ``step_batch(states (N, d), actions (N, k)) -> states, status, t_s``.
        grid: the state grid (``d <= 4``).
        actions: ``(A, k)`` actions.
        dt_s: model step [s].
        step_reward: reward of every step.
        terminal_rewards: extra reward per terminal status code (every non-running status the
            model may report must be present).
        frac_dtype: ``np.float32`` (default, 16 bytes per transition in 4-D) or ``np.float64``.
        chunk_states: states per model call (bounds the temporary memory).
    """
    d = grid.ndim
    if d > MAX_FUSED_DIM:
        raise ValueError(f"grids of up to {MAX_FUSED_DIM} dimensions are supported, got {d}")
    acts = np.atleast_2d(np.asarray(actions, dtype=np.float64))
    n_actions = acts.shape[0]
    if n_actions < 1:
        raise ValueError("need at least one action")
    statuses = sorted(int(s) for s in terminal_rewards)
    if any(s <= STATUS_RUNNING for s in statuses):
        raise ValueError("terminal statuses must be positive codes")
    table = np.full((max(statuses, default=0) + 1,), np.nan)
    table[0] = float(step_reward)
    for s, r in terminal_rewards.items():
        table[int(s)] = float(step_reward) + float(r)
    n = grid.n_nodes
    base = np.empty((n, n_actions), dtype=np.int32)
    frac = np.zeros((n, n_actions, MAX_FUSED_DIM), dtype=frac_dtype)
    nodes = grid.nodes()
    for start in range(0, n, chunk_states):
        stop = min(n, start + chunk_states)
        states = nodes[start:stop]
        for a in range(n_actions):
            result = model.step_batch(states, acts[a], dt_s=dt_s)
            status = np.asarray(result.status).astype(np.int64)
            bad = (status != STATUS_RUNNING) & ~np.isin(status, statuses)
            if bad.any():
                raise ValueError(f"model reported status {int(status[bad][0])} without a terminal reward")
            b, f = grid.locate(np.asarray(result.states))
            base[start:stop, a] = np.where(status == STATUS_RUNNING, b, -status)
            f[status != STATUS_RUNNING] = 0.0
            frac[start:stop, a, :d] = f
    return GridTransitions(grid=grid, actions=acts, base=base, frac=frac, reward_table=table, dt_s=float(dt_s))


# ===================================================================== kernels
@nb.njit(cache=True, inline="always", fastmath=_FP)
def _lerp2(V, b, su, sv, tu, tv):
    a0 = V[b]
    a1 = V[b + sv]
    a2 = V[b + su]
    a3 = V[b + su + sv]
    l0 = a0 + tv * (a1 - a0)
    l1 = a2 + tv * (a3 - a2)
    return l0 + tu * (l1 - l0)


@nb.njit(cache=True, inline="always", fastmath=_FP)
def _interp4(V, b, s0, s1, s2, s3, t0, t1, t2, t3):
    """Multilinear interpolation in the 4-D cell with lower corner ``b`` (15 lerps)."""
    c00 = _lerp2(V, b, s2, s3, t2, t3)
    c01 = _lerp2(V, b + s1, s2, s3, t2, t3)
    c10 = _lerp2(V, b + s0, s2, s3, t2, t3)
    c11 = _lerp2(V, b + s0 + s1, s2, s3, t2, t3)
    c0 = c00 + t1 * (c01 - c00)
    c1 = c10 + t1 * (c11 - c10)
    return c0 + t0 * (c1 - c0)


@nb.njit(cache=True, inline="always", fastmath=_FP)
def _q(V, base, frac, rtab, s, a, s0, s1, s2, s3):
    b = base[s, a]
    if b < 0:
        return rtab[-b]
    return rtab[0] + _interp4(
        V, np.int64(b), s0, s1, s2, s3,
        np.float64(frac[s, a, 0]), np.float64(frac[s, a, 1]), np.float64(frac[s, a, 2]), np.float64(frac[s, a, 3]),
    )


# Each kernel has a serial body over a range of rows and a parallel driver over chunks of rows.
# Small problems run serially: a parallel launch costs ~10 us on an idle machine and milliseconds
# when the other core is busy (the OpenMP hand-off waits for a time slice).
_PARALLEL_MIN_WORK = 1 << 17  # backups (or rows) per call
_CHUNK_ROWS = 4096


@nb.njit(cache=True, fastmath=_FP)
def _vi_rows(base, frac, rtab, strides, V, out, lo, hi):
    n_actions = base.shape[1]
    s0, s1, s2, s3 = strides[0], strides[1], strides[2], strides[3]
    for s in range(lo, hi):
        best = -np.inf
        for a in range(n_actions):
            q = _q(V, base, frac, rtab, s, a, s0, s1, s2, s3)
            if q > best:
                best = q
        out[s] = best


@nb.njit(cache=True, fastmath=_FP)
def _vi_rows_policy(base, frac, rtab, strides, V, out, policy, lo, hi):
    # A separate kernel: tracking the argmax costs ~15 % (data-dependent branches).
    n_actions = base.shape[1]
    s0, s1, s2, s3 = strides[0], strides[1], strides[2], strides[3]
    for s in range(lo, hi):
        best = -np.inf
        besta = 0
        for a in range(n_actions):
            q = _q(V, base, frac, rtab, s, a, s0, s1, s2, s3)
            if q > best:
                best = q
                besta = a
        out[s] = best
        policy[s] = besta


@nb.njit(cache=True, parallel=True)
def _vi_par(base, frac, rtab, strides, V, out, chunk):
    n = base.shape[0]
    for c in nb.prange((n + chunk - 1) // chunk):
        _vi_rows(base, frac, rtab, strides, V, out, c * chunk, min(n, (c + 1) * chunk))


@nb.njit(cache=True, parallel=True)
def _vi_par_policy(base, frac, rtab, strides, V, out, policy, chunk):
    n = base.shape[0]
    for c in nb.prange((n + chunk - 1) // chunk):
        _vi_rows_policy(base, frac, rtab, strides, V, out, policy, c * chunk, min(n, (c + 1) * chunk))


def _vi_sweep(base, frac, rtab, strides, V, out, policy, want_policy) -> None:
    """One synchronous max-over-actions sweep: ``out[s] = max_a q(s, a)`` (and, when
    ``want_policy``, the argmax into ``policy``)."""
    n = base.shape[0]
    parallel = n * base.shape[1] >= _PARALLEL_MIN_WORK
    if want_policy:
        if parallel:
            _vi_par_policy(base, frac, rtab, strides, V, out, policy, _CHUNK_ROWS)
        else:
            _vi_rows_policy(base, frac, rtab, strides, V, out, policy, 0, n)
    elif parallel:
        _vi_par(base, frac, rtab, strides, V, out, _CHUNK_ROWS)
    else:
        _vi_rows(base, frac, rtab, strides, V, out, 0, n)


@nb.njit(cache=True, fastmath=_FP)
def _pe_rows(pbase, pfrac, rtab, strides, V, out, lo, hi):
    s0, s1, s2, s3 = strides[0], strides[1], strides[2], strides[3]
    for s in range(lo, hi):
        b = pbase[s]
        if b < 0:
            out[s] = rtab[-b]
        else:
            out[s] = rtab[0] + _interp4(
                V, np.int64(b), s0, s1, s2, s3,
                np.float64(pfrac[s, 0]), np.float64(pfrac[s, 1]), np.float64(pfrac[s, 2]), np.float64(pfrac[s, 3]),
            )


@nb.njit(cache=True, parallel=True)
def _pe_par(pbase, pfrac, rtab, strides, V, out, chunk):
    n = pbase.shape[0]
    for c in nb.prange((n + chunk - 1) // chunk):
        _pe_rows(pbase, pfrac, rtab, strides, V, out, c * chunk, min(n, (c + 1) * chunk))


def _pe_sweep(pbase, pfrac, rtab, strides, V, out) -> None:
    """One synchronous policy-evaluation sweep over a policy's gathered table."""
    n = pbase.shape[0]
    if n >= _PARALLEL_MIN_WORK:
        _pe_par(pbase, pfrac, rtab, strides, V, out, _CHUNK_ROWS)
    else:
        _pe_rows(pbase, pfrac, rtab, strides, V, out, 0, n)


@nb.njit(cache=True)
def _extract_rows(base, frac, rows, pi, pbase, pfrac, lo, hi):
    for i in range(lo, hi):
        s = rows[i]
        a = pi[i]
        pbase[s] = base[s, a]
        for j in range(4):
            pfrac[s, j] = frac[s, a, j]


@nb.njit(cache=True, parallel=True)
def _extract_par(base, frac, rows, pi, pbase, pfrac, chunk):
    m = rows.shape[0]
    for c in nb.prange((m + chunk - 1) // chunk):
        _extract_rows(base, frac, rows, pi, pbase, pfrac, c * chunk, min(m, (c + 1) * chunk))


def _extract_policy(base, frac, rows, pi, pbase, pfrac) -> None:
    """``pbase[rows[i]] = base[rows[i], pi[i]]`` and the same for the fractions."""
    m = rows.shape[0]
    if m >= _PARALLEL_MIN_WORK:
        _extract_par(base, frac, rows, pi, pbase, pfrac, _CHUNK_ROWS)
    else:
        _extract_rows(base, frac, rows, pi, pbase, pfrac, 0, m)


@nb.njit(cache=True, fastmath=_FP)
def _q_rows_range(base, frac, rtab, strides, rows, V, out, lo, hi):
    n_actions = base.shape[1]
    s0, s1, s2, s3 = strides[0], strides[1], strides[2], strides[3]
    for i in range(lo, hi):
        s = rows[i]
        for a in range(n_actions):
            out[i, a] = _q(V, base, frac, rtab, s, a, s0, s1, s2, s3)


@nb.njit(cache=True, parallel=True)
def _q_rows_par(base, frac, rtab, strides, rows, V, out, chunk):
    m = rows.shape[0]
    for c in nb.prange((m + chunk - 1) // chunk):
        _q_rows_range(base, frac, rtab, strides, rows, V, out, c * chunk, min(m, (c + 1) * chunk))


def _q_rows(base, frac, rtab, strides, rows, V, out) -> None:
    """``out[i, a] = q(rows[i], a)`` for every action."""
    m = rows.shape[0]
    if m * base.shape[1] >= _PARALLEL_MIN_WORK:
        _q_rows_par(base, frac, rtab, strides, rows, V, out, _CHUNK_ROWS)
    else:
        _q_rows_range(base, frac, rtab, strides, rows, V, out, 0, m)


class PolicyTable:
    """The transitions of one policy, gathered into contiguous arrays for policy evaluation
    (``(N,)`` bases and ``(N, 4)`` fractions: a sweep streams 20 bytes per state instead of picking
    them out of the ``(N, A)`` tables). :meth:`set_actions` changes the policy in some states in
    place (generalized policy iteration).

    Attributes:
        transitions: the full transitions.
        policy: ``(N,)`` int32 action index per state (read-only view; use :meth:`set_actions`).
    """

    def __init__(self, transitions: GridTransitions, policy: np.ndarray) -> None:
        self.transitions = transitions
        pi = self._check(transitions, policy, transitions.n_states)
        n = transitions.n_states
        self._policy = pi.copy()
        self.base = np.empty(n, dtype=np.int32)
        self.frac = np.empty((n, MAX_FUSED_DIM), dtype=transitions.frac.dtype)
        _extract_policy(transitions.base, transitions.frac, np.arange(n, dtype=np.int64), self._policy,
                        self.base, self.frac)

    @staticmethod
    def _check(transitions: GridTransitions, actions: np.ndarray, n: int) -> np.ndarray:
        a = np.ascontiguousarray(actions, dtype=np.int32).reshape(-1)
        if a.shape != (n,) or (a.size and (a.min() < 0 or a.max() >= transitions.n_actions)):
            raise ValueError(f"policy must be ({n},) action indices in [0, {transitions.n_actions})")
        return a

    @property
    def policy(self) -> np.ndarray:
        view = self._policy.view()
        view.flags.writeable = False
        return view

    def set_actions(self, states: np.ndarray, actions: np.ndarray) -> None:
        """Set ``policy[states] = actions`` (flat state indices, action indices)."""
        rows = np.ascontiguousarray(states, dtype=np.int64).reshape(-1)
        if rows.size and (rows.min() < 0 or rows.max() >= self.transitions.n_states):
            raise ValueError("state indices out of range")
        acts = self._check(self.transitions, np.broadcast_to(actions, rows.shape), rows.shape[0])
        self._policy[rows] = acts
        _extract_policy(self.transitions.base, self.transitions.frac, rows, acts, self.base, self.frac)


# ==================================================================== sweeps
_BACKENDS = ("fused", "sparse")


def _check_values(transitions: GridTransitions, values: np.ndarray) -> np.ndarray:
    v = np.ascontiguousarray(values, dtype=np.float64)
    if v.shape != (transitions.n_states,):
        raise ValueError(f"values must have shape ({transitions.n_states},)")
    return v


def value_iteration(
    transitions: GridTransitions,
    values: np.ndarray,
    *,
    sweeps: int = 1,
    counter: BackupCounter | None = None,
    backend: str = "fused",
    return_policy: bool = False,
):
    """``sweeps`` synchronous value-iteration sweeps (eq. 2.1):
    ``V'(s) = max_a [r(s, a) + V(s(a))]`` with ``V(s(a))`` interpolated (terminal transitions: the
    reward alone). Returns the new values (the input is not modified), and with
    ``return_policy`` also the greedy action ``(N,)`` int32 of the last sweep (ties: lowest index).

    ``backend``: ``"fused"`` (numba kernel over the fused transitions, the default) or ``"sparse"``
    (one scipy CSR product per action, the reference). Adds ``N * A * sweeps`` to ``counter``.
    """
    if backend not in _BACKENDS:
        raise ValueError(f"backend must be one of {_BACKENDS}")
    sweeps = int(sweeps)
    if sweeps < 0:
        raise ValueError("sweeps must be >= 0")
    v = _check_values(transitions, values)
    policy = np.zeros(transitions.n_states, dtype=np.int32)
    if backend == "fused":
        # Ping-pong between two fresh buffers; the caller's array is only read (first sweep).
        buffers = [np.empty_like(v), np.empty_like(v) if sweeps > 1 else None]
        strides = transitions.padded_strides()
        for k in range(sweeps):
            out = buffers[k % 2]
            want = return_policy and k == sweeps - 1
            _vi_sweep(transitions.base, transitions.frac, transitions.reward_table, strides, v, out, policy, want)
            v = out
    else:
        mats, rewards = transitions.sparse_backend()
        for k in range(sweeps):
            q = np.empty((transitions.n_actions, transitions.n_states))
            for a, m in enumerate(mats):
                np.add(rewards[a], m @ v, out=q[a])
            v = q.max(axis=0)
            if return_policy and k == sweeps - 1:
                policy = q.argmax(axis=0).astype(np.int32)
    if sweeps == 0:
        v = v.copy()
    if counter is not None:
        counter.add(transitions.n_states * transitions.n_actions * sweeps)
    if return_policy:
        if sweeps == 0:
            policy, _ = greedy_policy(transitions, v)
        return v, policy
    return v


def policy_evaluation(
    transitions: GridTransitions,
    policy: "np.ndarray | PolicyTable",
    values: np.ndarray,
    *,
    sweeps: int = 1,
    counter: BackupCounter | None = None,
    backend: str = "fused",
) -> np.ndarray:
    """``sweeps`` synchronous policy-evaluation sweeps (eq. 2.2):
    ``V'(s) = r(s, pi(s)) + V(s(pi(s)))``. ``policy``: ``(N,)`` action indices, or a
    :class:`PolicyTable` (reuse one across calls to skip the gathering pass). Returns the new
    values; adds ``N * sweeps`` to ``counter``."""
    if backend not in _BACKENDS:
        raise ValueError(f"backend must be one of {_BACKENDS}")
    sweeps = int(sweeps)
    if sweeps < 0:
        raise ValueError("sweeps must be >= 0")
    if isinstance(policy, PolicyTable):
        if policy.transitions is not transitions:
            raise ValueError("the policy table belongs to other transitions")
        table = policy
        pi = policy.policy
    else:
        table = None
        pi = PolicyTable._check(transitions, policy, transitions.n_states)
    v = _check_values(transitions, values)
    if backend == "fused":
        if sweeps > 0:
            table = table if table is not None else PolicyTable(transitions, pi)
            buffers = [np.empty_like(v), np.empty_like(v) if sweeps > 1 else None]
            strides = transitions.padded_strides()
            for k in range(sweeps):
                out = buffers[k % 2]
                _pe_sweep(table.base, table.frac, transitions.reward_table, strides, v, out)
                v = out
    else:
        mats, rewards = transitions.sparse_backend()
        rows = [np.flatnonzero(pi == a) for a in range(transitions.n_actions)]
        sub = [mats[a][r] for a, r in enumerate(rows)]
        for _ in range(sweeps):
            new = np.empty_like(v)
            for a, r in enumerate(rows):
                new[r] = rewards[a][r] + sub[a] @ v
            v = new
    if sweeps == 0:
        v = v.copy()
    if counter is not None:
        counter.add(transitions.n_states * sweeps)
    return v


def action_values(
    transitions: GridTransitions,
    values: np.ndarray,
    states: np.ndarray | None = None,
    *,
    counter: BackupCounter | None = None,
) -> np.ndarray:
    """Full backups ``Q(s, a) = r(s, a) + V(s(a))`` for ``states`` (flat indices; all when None):
    ``(M, A)``. Adds ``M * A`` to ``counter`` (whatever the caller then does with them)."""
    v = _check_values(transitions, values)
    rows = np.arange(transitions.n_states) if states is None else np.asarray(states, dtype=np.int64).reshape(-1)
    if rows.size and (rows.min() < 0 or rows.max() >= transitions.n_states):
        raise ValueError("state indices out of range")
    out = np.empty((rows.shape[0], transitions.n_actions))
    _q_rows(transitions.base, transitions.frac, transitions.reward_table, transitions.padded_strides(),
            np.ascontiguousarray(rows), v, out)
    if counter is not None:
        counter.add(rows.shape[0] * transitions.n_actions)
    return out


def greedy_policy(
    transitions: GridTransitions, values: np.ndarray, *, counter: BackupCounter | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Greedy policy extraction: ``argmax_a [r(s, a) + V(s(a))]`` per state (ties: lowest action
    index) and the maximum. Not counted unless ``counter`` is given (then ``N * A``)."""
    v = _check_values(transitions, values)
    out = np.empty_like(v)
    policy = np.empty(transitions.n_states, dtype=np.int32)
    _vi_sweep(transitions.base, transitions.frac, transitions.reward_table, transitions.padded_strides(),
              v, out, policy, True)
    if counter is not None:
        counter.add(transitions.n_states * transitions.n_actions)
    return policy, out


# ============================================================== value function
@dataclass(frozen=True, eq=False)
class GridValueFunction:
    """Node values on a grid, callable on points ``(N, d)`` (multilinear, clamped)."""

    grid: RegularGrid
    values: np.ndarray

    def __post_init__(self) -> None:
        v = np.ascontiguousarray(self.values, dtype=np.float64).reshape(-1)
        if v.shape[0] != self.grid.n_nodes:
            raise ValueError(f"values must have {self.grid.n_nodes} entries")
        object.__setattr__(self, "values", v)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return self.grid.interpolate(self.values, points)



# ==================================================== informed flags and generalized policy iteration
#: Fraction of the states given a full backup in every sweep of GPI (issue 4: 0.5 %).
DEFAULT_FULL_BACKUP_FRACTION = 0.005
#: A state is informed when at least this much of its value's weight has come from the goal.
DEFAULT_INFORMED_THRESHOLD = 0.5
# Goal weights are compared with ``threshold * (1 - _INFORMED_RTOL)`` (rounding noise).
_INFORMED_RTOL = 1e-9


@nb.njit(cache=True, inline="always", fastmath=_FP)
def _gw(G, gtab, base, frac, s, a, s0, s1, s2, s3):
    """Goal weight of the successor of ``(s, a)``: ``gtab[status]`` for a terminal transition
    (1 goal, 0 hole), else the multilinear interpolation of the node goal weights ``G``."""
    b = base[s, a]
    if b < 0:
        return gtab[-b]
    return _interp4(
        G, np.int64(b), s0, s1, s2, s3,
        np.float64(frac[s, a, 0]), np.float64(frac[s, a, 1]), np.float64(frac[s, a, 2]), np.float64(frac[s, a, 3]),
    )


@nb.njit(cache=True, fastmath=_FP)
def _pe_gw_rows(pbase, pfrac, rtab, gtab, strides, V, G, out, out_g, lo, hi):
    s0, s1, s2, s3 = strides[0], strides[1], strides[2], strides[3]
    for s in range(lo, hi):
        b = pbase[s]
        if b < 0:
            out[s] = rtab[-b]
            out_g[s] = gtab[-b]
        else:
            bb = np.int64(b)
            t0, t1 = np.float64(pfrac[s, 0]), np.float64(pfrac[s, 1])
            t2, t3 = np.float64(pfrac[s, 2]), np.float64(pfrac[s, 3])
            out[s] = rtab[0] + _interp4(V, bb, s0, s1, s2, s3, t0, t1, t2, t3)
            out_g[s] = _interp4(G, bb, s0, s1, s2, s3, t0, t1, t2, t3)


@nb.njit(cache=True, parallel=True)
def _pe_gw_par(pbase, pfrac, rtab, gtab, strides, V, G, out, out_g, chunk):
    n = pbase.shape[0]
    for c in nb.prange((n + chunk - 1) // chunk):
        _pe_gw_rows(pbase, pfrac, rtab, gtab, strides, V, G, out, out_g, c * chunk, min(n, (c + 1) * chunk))


def _pe_gw_sweep(pbase, pfrac, rtab, gtab, strides, V, G, out, out_g) -> None:
    """One synchronous policy-evaluation sweep that also propagates the goal weights."""
    n = pbase.shape[0]
    if n >= _PARALLEL_MIN_WORK:
        _pe_gw_par(pbase, pfrac, rtab, gtab, strides, V, G, out, out_g, _CHUNK_ROWS)
    else:
        _pe_gw_rows(pbase, pfrac, rtab, gtab, strides, V, G, out, out_g, 0, n)


@nb.njit(cache=True, fastmath=_FP)
def _vi_gw_rows(base, frac, rtab, gtab, strides, V, G, out, out_g, policy, lo, hi):
    n_actions = base.shape[1]
    s0, s1, s2, s3 = strides[0], strides[1], strides[2], strides[3]
    for s in range(lo, hi):
        best = -np.inf
        besta = 0
        for a in range(n_actions):
            q = _q(V, base, frac, rtab, s, a, s0, s1, s2, s3)
            if q > best:
                best = q
                besta = a
        out[s] = best
        policy[s] = besta
        out_g[s] = _gw(G, gtab, base, frac, s, besta, s0, s1, s2, s3)


@nb.njit(cache=True, parallel=True)
def _vi_gw_par(base, frac, rtab, gtab, strides, V, G, out, out_g, policy, chunk):
    n = base.shape[0]
    for c in nb.prange((n + chunk - 1) // chunk):
        _vi_gw_rows(base, frac, rtab, gtab, strides, V, G, out, out_g, policy, c * chunk, min(n, (c + 1) * chunk))


def _vi_gw_sweep(base, frac, rtab, gtab, strides, V, G, out, out_g, policy) -> None:
    n = base.shape[0]
    if n * base.shape[1] >= _PARALLEL_MIN_WORK:
        _vi_gw_par(base, frac, rtab, gtab, strides, V, G, out, out_g, policy, _CHUNK_ROWS)
    else:
        _vi_gw_rows(base, frac, rtab, gtab, strides, V, G, out, out_g, policy, 0, n)


@nb.njit(cache=True, fastmath=_FP)
def _gw_rows(base, frac, gtab, strides, G, rows, acts, out):
    s0, s1, s2, s3 = strides[0], strides[1], strides[2], strides[3]
    for i in range(rows.shape[0]):
        out[i] = _gw(G, gtab, base, frac, rows[i], acts[i], s0, s1, s2, s3)


# Outcome codes of a GPI full backup.
_KEPT, _CHANGED, _REJECTED = 0, 1, 2


@nb.njit(cache=True, fastmath=_FP)
def _gpi_full_rows(base, frac, rtab, gtab, strides, V, G, rows, policy, pbase, pfrac, out, out_g, gmin, codes):
    """Full backups (eq. 2.1, from the same ``V`` as the sweep) in ``rows``. The maximising action
    (ties: the current one) replaces the current action only when its successor's goal weight is
    ``>= gmin``; then the state takes that backup's value and goal weight."""
    n_actions = base.shape[1]
    s0, s1, s2, s3 = strides[0], strides[1], strides[2], strides[3]
    for i in range(rows.shape[0]):
        s = rows[i]
        cur = policy[s]
        best = _q(V, base, frac, rtab, s, cur, s0, s1, s2, s3)
        besta = cur
        for a in range(n_actions):
            if a != cur:
                q = _q(V, base, frac, rtab, s, a, s0, s1, s2, s3)
                if q > best:
                    best = q
                    besta = a
        if besta == cur:
            codes[i] = _KEPT
            continue
        g = _gw(G, gtab, base, frac, s, besta, s0, s1, s2, s3)
        if g >= gmin:
            policy[s] = besta
            pbase[s] = base[s, besta]
            for j in range(4):
                pfrac[s, j] = frac[s, besta, j]
            out[s] = best
            out_g[s] = g
            codes[i] = _CHANGED
        else:
            codes[i] = _REJECTED


def _check_threshold(threshold: float) -> float:
    t = float(threshold)
    if not (0.0 < t <= 1.0):
        raise ValueError(f"informed_threshold must be in (0, 1], got {t}")
    return t * (1.0 - _INFORMED_RTOL)


def _goal_table(transitions: GridTransitions, informed_statuses: Sequence[int]) -> np.ndarray:
    """``(S,)``: goal weight 1 for the terminal statuses that count as informed (the goal), 0 else."""
    gtab = np.zeros(transitions.reward_table.shape[0])
    for st in informed_statuses:
        st = int(st)
        if not 0 < st < gtab.shape[0]:
            raise ValueError(f"informed status {st} is not a terminal status of these transitions")
        gtab[st] = 1.0
    return gtab


def _initial_goal_weight(transitions: GridTransitions, goal_weight: np.ndarray | None) -> np.ndarray:
    n = transitions.n_states
    if goal_weight is None:
        return np.zeros(n)
    g = np.asarray(goal_weight).reshape(-1)
    if g.shape != (n,):
        raise ValueError(f"goal_weight must have shape ({n},)")
    g = np.ascontiguousarray(g, dtype=np.float64)
    if not ((g >= 0.0) & (g <= 1.0)).all():
        raise ValueError("goal weights must be in [0, 1]")
    return g.copy()


def successor_goal_weights(
    transitions: GridTransitions,
    goal_weight: np.ndarray,
    states: np.ndarray,
    actions: np.ndarray,
    *,
    informed_statuses: Sequence[int] = (STATUS_GOAL,),
) -> np.ndarray:
    """Goal weight ``(M,)`` of the successor of each ``(states[i], actions[i])`` given the node goal
    weights ``goal_weight (N,)`` (bool flags are taken as 0/1): 1 for a terminal transition whose
    status is in ``informed_statuses`` (the goal), 0 for another terminal one (a hole), else the
    multilinear interpolation of the node goal weights (the weight that the successor's
    interpolated value puts on goal-derived values). Not a backup (nothing is counted)."""
    gtab = _goal_table(transitions, informed_statuses)
    g = _initial_goal_weight(transitions, goal_weight)
    rows = np.ascontiguousarray(states, dtype=np.int64).reshape(-1)
    acts = np.ascontiguousarray(np.broadcast_to(actions, rows.shape), dtype=np.int64)
    if rows.size and (rows.min() < 0 or rows.max() >= transitions.n_states):
        raise ValueError("state indices out of range")
    if acts.size and (acts.min() < 0 or acts.max() >= transitions.n_actions):
        raise ValueError("action indices out of range")
    out = np.empty(rows.shape[0])
    _gw_rows(transitions.base, transitions.frac, gtab, transitions.padded_strides(), g, rows, acts, out)
    return out


def informed_mask(goal_weight: np.ndarray, threshold: float = DEFAULT_INFORMED_THRESHOLD) -> np.ndarray:
    """The informed flag: ``goal_weight >= threshold`` (relative tolerance 1e-9), ``(N,)`` bool."""
    return np.asarray(goal_weight) >= _check_threshold(threshold)


def value_iteration_informed(
    transitions: GridTransitions,
    values: np.ndarray,
    goal_weight: np.ndarray | None = None,
    *,
    sweeps: int = 1,
    counter: BackupCounter | None = None,
    informed_statuses: Sequence[int] = (STATUS_GOAL,),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value iteration (eq. 2.1, synchronous; the same values as :func:`value_iteration`) that
    also propagates the goal weight along the maximising action (ties: lowest index):
    ``G'(s) = G(s(a*))`` (:func:`successor_goal_weights`). ``goal_weight``: the initial node
    weights (None: zeros, nothing informed). Returns ``(values, goal_weight, policy)`` of the last
    sweep (``sweeps == 0``: copies of the inputs and the greedy policy); :func:`informed_mask` turns
    the weights into flags. A diagnostic: a sweep takes ~1.5x as long as a plain one. Adds
    ``N * A * sweeps`` to ``counter``."""
    sweeps = int(sweeps)
    if sweeps < 0:
        raise ValueError("sweeps must be >= 0")
    gtab = _goal_table(transitions, informed_statuses)
    v = _check_values(transitions, values)
    g = _initial_goal_weight(transitions, goal_weight)
    if sweeps == 0:
        return v.copy(), g, greedy_policy(transitions, v)[0]
    strides = transitions.padded_strides()
    policy = np.empty(transitions.n_states, dtype=np.int32)
    vb = [np.empty_like(v), np.empty_like(v)]
    gb = [np.empty_like(g), np.empty_like(g)]
    for k in range(sweeps):
        out, out_g = vb[k % 2], gb[k % 2]
        _vi_gw_sweep(transitions.base, transitions.frac, transitions.reward_table, gtab, strides, v, g,
                     out, out_g, policy)
        v, g = out, out_g
    if counter is not None:
        counter.add(transitions.n_states * transitions.n_actions * sweeps)
    return v, g, policy


@dataclass(frozen=True)
class GPIStats:
    """What the full backups of generalized policy iteration did (cumulative).

    Attributes:
        sweeps: policy-evaluation sweeps done.
        full_backups: states given a full backup (each ``n_actions`` backups).
        changed: full backups that changed the policy (the better action's successor informed).
        rejected: full backups whose better action led to an uninformed successor (policy kept).
        kept: full backups where the current action was already the best (ties included).
    """

    sweeps: int = 0
    full_backups: int = 0
    changed: int = 0
    rejected: int = 0
    kept: int = 0


class GeneralizedPolicyIteration:
    """Generalized policy iteration with informed-only policy updates (thesis §2.3.3).

    Every sweep (synchronous, from the previous sweep's values ``V`` and goal weights ``G``):

    1. policy evaluation (eq. 2.2) of the current policy in every state,
       ``V'(s) = r(s, pi(s)) + V(s(pi(s)))``, and the goal weight of that successor,
       ``G'(s) = G(s(pi(s)))`` (:func:`successor_goal_weights`: 1 at the goal, 0 at a hole, at an
       interpolated successor the interpolation of the corners' weights);
    2. full backups (eq. 2.1, from the same ``V``) in ``round(full_backup_fraction * N)`` states
       (at least one if the fraction is positive), drawn without replacement from ``rng``. The
       maximising action ``a*`` (ties: the current action) replaces ``pi(s)`` only if its
       successor is *informed*, ``G(s(a*)) >= informed_threshold``; then
       ``V'(s) = r(s, a*) + V(s(a*))`` and ``G'(s) = G(s(a*))``. Otherwise the change is
       rejected and the state keeps its action and its policy-evaluation value.

    Backups (:class:`BackupCounter`): ``N`` per sweep for the evaluation plus ``n_actions`` per
    full backup, rejected ones included. States whose value never came from the goal keep
    uninformed values (``-k`` after ``k`` sweeps from zeros): "we do not compute the value of
    states that cannot reach the goal".

    Args:
        transitions: the problem.
        policy: ``(N,)`` initial action indices (copied).
        values: ``(N,)`` initial values (None: zeros; copied).
        goal_weight: ``(N,)`` initial goal weights in [0, 1] (None: zeros, nothing informed).
        rng: a ``numpy.random.Generator`` or an integer seed for one (the random states).
        full_backup_fraction: fraction of the states given a full backup per sweep, in [0, 1].
        informed_threshold: in (0, 1]; the goal weight from which a successor is informed.
        informed_statuses: terminal statuses that are informed (default: the goal).
    """

    def __init__(
        self,
        transitions: GridTransitions,
        policy: np.ndarray,
        values: np.ndarray | None = None,
        goal_weight: np.ndarray | None = None,
        *,
        rng: np.random.Generator | int,
        full_backup_fraction: float = DEFAULT_FULL_BACKUP_FRACTION,
        informed_threshold: float = DEFAULT_INFORMED_THRESHOLD,
        informed_statuses: Sequence[int] = (STATUS_GOAL,),
    ) -> None:
        if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
            rng = np.random.default_rng(int(rng))
        if not isinstance(rng, np.random.Generator):
            raise ValueError("rng must be a numpy.random.Generator or an integer seed")
        f = float(full_backup_fraction)
        if not (0.0 <= f <= 1.0):
            raise ValueError(f"full_backup_fraction must be in [0, 1], got {f}")
        self.transitions = transitions
        self.rng = rng
        self.full_backup_fraction = f
        self.informed_threshold = float(informed_threshold)
        self._gmin = _check_threshold(informed_threshold)
        self._gtab = _goal_table(transitions, informed_statuses)
        n = transitions.n_states
        self.table = PolicyTable(transitions, policy)
        v = np.zeros(n) if values is None else _check_values(transitions, values).copy()
        self._v = [v, np.empty(n)]
        self._g = [_initial_goal_weight(transitions, goal_weight), np.empty(n)]
        self._cur = 0
        self.n_full_per_sweep = 0 if f == 0.0 else max(1, int(round(f * n)))
        self._codes = np.empty(self.n_full_per_sweep, dtype=np.int8)
        self._stats = np.zeros(5, dtype=np.int64)  # sweeps, full, changed, rejected, kept

    # ------------------------------------------------------------------ state
    @property
    def values(self) -> np.ndarray:
        """The current values ``(N,)`` (a read-only view; copy to keep)."""
        view = self._v[self._cur].view()
        view.flags.writeable = False
        return view

    @property
    def goal_weight(self) -> np.ndarray:
        """The current goal weights ``(N,)`` in [0, 1] (a read-only view)."""
        view = self._g[self._cur].view()
        view.flags.writeable = False
        return view

    @property
    def informed(self) -> np.ndarray:
        """The current informed flags ``(N,)`` bool, ``goal_weight >= informed_threshold``."""
        return self._g[self._cur] >= self._gmin

    @property
    def policy(self) -> np.ndarray:
        """The current policy ``(N,)`` int32 (a read-only view)."""
        return self.table.policy

    @property
    def stats(self) -> GPIStats:
        return GPIStats(*(int(x) for x in self._stats))

    @property
    def backups_per_sweep(self) -> int:
        """``N + n_full_per_sweep * A``."""
        return self.transitions.n_states + self.n_full_per_sweep * self.transitions.n_actions

    # ----------------------------------------------------------------- sweeps
    def run(self, sweeps: int = 1, *, counter: BackupCounter | None = None) -> np.ndarray:
        """Do ``sweeps`` sweeps; returns the current values (read-only view). Adds
        ``sweeps * backups_per_sweep`` to ``counter``."""
        sweeps = int(sweeps)
        if sweeps < 0:
            raise ValueError("sweeps must be >= 0")
        tr = self.transitions
        n = tr.n_states
        strides = tr.padded_strides()
        table = self.table
        m = self.n_full_per_sweep
        for _ in range(sweeps):
            v, g = self._v[self._cur], self._g[self._cur]
            out, out_g = self._v[1 - self._cur], self._g[1 - self._cur]
            _pe_gw_sweep(table.base, table.frac, tr.reward_table, self._gtab, strides, v, g, out, out_g)
            if m:
                rows = np.sort(self.rng.choice(n, m, replace=False)).astype(np.int64)
                _gpi_full_rows(tr.base, tr.frac, tr.reward_table, self._gtab, strides, v, g, rows,
                               table._policy, table.base, table.frac, out, out_g, self._gmin, self._codes)
                counts = np.bincount(self._codes, minlength=3)
                self._stats[1] += m
                self._stats[2] += counts[_CHANGED]
                self._stats[3] += counts[_REJECTED]
                self._stats[4] += counts[_KEPT]
            self._stats[0] += 1
            self._cur = 1 - self._cur
            if counter is not None:
                counter.add(n + m * tr.n_actions)
        return self.values


def generalized_policy_iteration(
    transitions: GridTransitions,
    policy: np.ndarray,
    values: np.ndarray | None = None,
    *,
    sweeps: int,
    rng: np.random.Generator | int,
    counter: BackupCounter | None = None,
    full_backup_fraction: float = DEFAULT_FULL_BACKUP_FRACTION,
    informed_threshold: float = DEFAULT_INFORMED_THRESHOLD,
    goal_weight: np.ndarray | None = None,
    informed_statuses: Sequence[int] = (STATUS_GOAL,),
) -> tuple[np.ndarray, np.ndarray, np.ndarray, GPIStats]:
    """``sweeps`` sweeps of :class:`GeneralizedPolicyIteration` from ``policy`` (and ``values``,
    zeros when None). Returns ``(values, policy, goal_weight, stats)`` (new arrays)."""
    gpi = GeneralizedPolicyIteration(transitions, policy, values, goal_weight, rng=rng,
                                     full_backup_fraction=full_backup_fraction,
                                     informed_threshold=informed_threshold, informed_statuses=informed_statuses)
    gpi.run(sweeps, counter=counter)
    return gpi.values.copy(), gpi.policy.copy(), gpi.goal_weight.copy(), gpi.stats
