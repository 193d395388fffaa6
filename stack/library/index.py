"""Exact nearest-neighbour lookup over weighted points with per-point penalties (thesis §3.3.1).

The trajectory-library policy maps the current state to the planned action of the *nearest* stored
state under a weighted Euclidean distance, and discounted trajectory segments must look "further
away" than they are. This module is the generic part: points in ``R^dim``, one positive weight per
coordinate, one non-negative penalty per point, and an **exact** lookup of

    effective_i(x) = ||w * (x - p_i)||_2 + penalty_i

(``*`` elementwise). Ties on the effective distance go to the lowest id.

Why an *additive* penalty (and not ``d * (1 + penalty)``): "discounting increases the distance of
these segments" should mean the same thing wherever the query is. A multiplicative penalty does
nothing where it matters most: at a query lying *on* a discounted segment (``d ~ 0``) the segment
still wins against every alternative, however heavily discounted, so a policy that failed along a
segment keeps replaying it when the marble retraces the failed states; and it scales the handicap
with the range, making a far-away discounted point far more handicapped than a near one. With the
additive form the penalty is a distance in the same (weighted, dimensionless) units as the metric:
a discounted point loses to every alternative that is less than ``penalty`` further away, at every
range, and a large enough penalty removes a point's influence completely. Penalties are ``>= 0``,
so ``effective >= plain distance``, which keeps a kd-tree search exact (below).

Data structure (details in ``docs/library_policy.md``):

* points are stored pre-multiplied by the weights, so the metric is plain Euclidean;
* a **forest of static kd-trees** (median splits on the widest coordinate, tight bounding boxes,
  leaves of ``leaf_size`` points), Bentley–Saxe style: every :meth:`NearestIndex.add` builds a tree
  over the new points and merges it with the newest trees while those are less than
  ``merge_ratio`` times its size. Tree sizes thus shrink geometrically (at most ``log2 n + 1``
  trees, 2-4 at 100,000 points) and every point is rebuilt ``O(log n)`` times: amortised ``O(log^2 n)`` per point, with no
  brute-force buffer that grows with the library;
* each node keeps the bounding box of its points, the minimum penalty and the minimum id below it.

Exactness: a node is skipped only when ``box_distance + min_penalty > best`` (or equal with a
minimum id above the best id). Every point in the node has ``plain >= box_distance`` and
``penalty >= min_penalty``, and these inequalities survive floating-point rounding because the
box distance is computed with the same operations in the same order on coordinate gaps that are
never larger than the point's own (rounding is monotone). So no point that could be better (or
equal with a lower id) is ever skipped: the result equals a brute-force scan bit for bit.

Single queries are one call into a numba-compiled kernel; at 100,000 points a query costs a few
microseconds from Python (``scripts/bench_library_lookup.py``), where one
``scipy.spatial.cKDTree.query`` costs 12–24 µs of call overhead alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np

from stack.errors import InvalidInputError

__all__ = ["IndexConfig", "Neighbour", "NearestIndex", "weighted_distances"]

# Columns of the integer node table ``nint``.
_START, _END, _LEFT, _RIGHT, _PARENT, _MINID = 0, 1, 2, 3, 4, 5
_NINT = 6
_MAX_TREES = 64  # merge_ratio >= 2 keeps the forest at <= log2(n) + 1 trees
_STACK = 160  # search stack entries per tree (depth of a median-split tree is <= log2(n) + 1)


@dataclass(frozen=True, kw_only=True)
class IndexConfig:
    """Configuration of :class:`NearestIndex`.

    Attributes:
        leaf_size: maximum number of points in a kd-tree leaf (scanned linearly). 8 measured best
            for 4-D maze states (``scripts/bench_library_lookup.py``).
        merge_ratio: an :meth:`NearestIndex.add` merges its new tree with the newest existing tree
            while that tree holds fewer than ``merge_ratio`` times the points of the merged one.
            Must be ``>= 2`` (keeps at most ``log_ratio n + 1`` trees); larger values mean fewer
            trees (faster queries) and more rebuild work per added point. 4 measured best at
            100,000 points: 2-4 trees, each point rebuilt ~9 times in total.
        initial_capacity: initial number of point slots (arrays grow by doubling).
    """

    leaf_size: int = 8
    merge_ratio: float = 4.0
    initial_capacity: int = 1024

    def __post_init__(self) -> None:
        if not (isinstance(self.leaf_size, int) and 1 <= self.leaf_size <= 4096):
            raise InvalidInputError("leaf_size", "must be an integer in [1, 4096]", self.leaf_size)
        if not (isinstance(self.merge_ratio, (int, float)) and math.isfinite(self.merge_ratio) and self.merge_ratio >= 2.0):
            raise InvalidInputError("merge_ratio", "must be a finite number >= 2", self.merge_ratio)
        if not (isinstance(self.initial_capacity, int) and self.initial_capacity >= 1):
            raise InvalidInputError("initial_capacity", "must be a positive integer", self.initial_capacity)


class Neighbour(NamedTuple):
    """One lookup result.

    Attributes:
        id: id of the nearest point (as returned by :meth:`NearestIndex.add`).
        distance: effective distance ``plain_distance + penalty`` (weighted units).
        plain_distance: weighted Euclidean distance without the penalty.
        penalty: the point's penalty.
    """

    id: int
    distance: float
    plain_distance: float
    penalty: float


def weighted_distances(x: np.ndarray, points: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Reference weighted Euclidean distances ``||w * (x - p_i)||`` (numpy, no index).

    Computed with the same floating-point operations, in the same order, as the index kernel
    (weighted coordinates first, then squared gaps summed over the coordinates in order), so the
    results agree with :meth:`NearestIndex.query` bit for bit. Used by tests and benchmarks.
    """
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    pw = np.asarray(points, dtype=np.float64).reshape(-1, w.shape[0]) * w
    qw = np.asarray(x, dtype=np.float64).reshape(-1) * w
    d2 = np.zeros(pw.shape[0])
    for k in range(w.shape[0]):
        gap = qw[k] - pw[:, k]
        d2 = d2 + gap * gap
    return np.sqrt(d2)


# ============================================================================ kernels
# Arrays shared by the kernels (n points, m nodes, dim coordinates):
#   pts  (cap, dim)      weighted coordinates in *slot* order (each tree permutes its slot range)
#   pid  (cap,)          id of the point in each slot
#   spen (cap,)          penalty of the point in each slot
#   slot (cap,)          slot of each id
#   leaf (cap,)          leaf node of each slot
#   nbox (ncap, 2dim+1)  node bounding box lo[0:dim], hi[dim:2dim], minimum penalty [2dim]
#   nint (ncap, 6)       node start, end (slot range), left, right (-1 for leaves), parent, min id
#   roots (64,)          root node of each tree, biggest (oldest) first


@nb.njit(cache=True, inline="always")
def _swap(pts, pid, spen, i, j):
    for k in range(pts.shape[1]):
        t = pts[i, k]
        pts[i, k] = pts[j, k]
        pts[j, k] = t
    t_id = pid[i]
    pid[i] = pid[j]
    pid[j] = t_id
    t_p = spen[i]
    spen[i] = spen[j]
    spen[j] = t_p


@nb.njit(cache=True)
def _select(pts, pid, spen, lo, hi, kth, dim):
    """Quickselect on coordinate ``dim`` of slots ``[lo, hi)``: afterwards slot ``kth`` holds the
    kth smallest value, slots before it are ``<=`` and slots after it ``>=`` (Hoare partition,
    median-of-three pivot; deterministic)."""
    left = lo
    right = hi - 1
    while right > left:
        mid = (left + right) >> 1
        a = pts[left, dim]
        b = pts[mid, dim]
        c = pts[right, dim]
        if a > b:
            a, b = b, a
        if b > c:
            b = c
        if a > b:
            b = a
        pivot = b
        i = left
        j = right
        while i <= j:
            while pts[i, dim] < pivot:
                i += 1
            while pts[j, dim] > pivot:
                j -= 1
            if i <= j:
                _swap(pts, pid, spen, i, j)
                i += 1
                j -= 1
        if kth <= j:
            right = j
        elif kth >= i:
            left = i
        else:
            break


@nb.njit(cache=True)
def _fill_node(pts, pid, spen, nbox, nint, node, start, end, parent):
    """Set the range, parent, bounding box, minimum penalty and minimum id of ``node``."""
    dim = pts.shape[1]
    nint[node, _START] = start
    nint[node, _END] = end
    nint[node, _LEFT] = -1
    nint[node, _RIGHT] = -1
    nint[node, _PARENT] = parent
    for k in range(dim):
        nbox[node, k] = np.inf
        nbox[node, dim + k] = -np.inf
    minpen = np.inf
    minid = np.iinfo(np.int64).max
    for s in range(start, end):
        for k in range(dim):
            v = pts[s, k]
            if v < nbox[node, k]:
                nbox[node, k] = v
            if v > nbox[node, dim + k]:
                nbox[node, dim + k] = v
        if spen[s] < minpen:
            minpen = spen[s]
        if pid[s] < minid:
            minid = pid[s]
    nbox[node, 2 * dim] = minpen
    nint[node, _MINID] = minid


@nb.njit(cache=True)
def _build(pts, pid, spen, slot, leaf, nbox, nint, start, end, node0, leaf_size):
    """Build one kd-tree over slots ``[start, end)`` with nodes from ``node0``; returns the next
    free node index. Permutes the slot range, then updates ``slot`` and ``leaf``."""
    dim = pts.shape[1]
    stack = np.empty(_STACK, dtype=np.int64)
    top = 0
    _fill_node(pts, pid, spen, nbox, nint, node0, start, end, -1)
    nxt = node0 + 1
    stack[top] = node0
    top += 1
    while top > 0:
        top -= 1
        node = stack[top]
        s = nint[node, _START]
        e = nint[node, _END]
        if e - s <= leaf_size:
            for i in range(s, e):
                leaf[i] = node
            continue
        best_k = 0
        best_w = -1.0
        for k in range(dim):
            w = nbox[node, dim + k] - nbox[node, k]
            if w > best_w:
                best_w = w
                best_k = k
        mid = s + (e - s) // 2
        _select(pts, pid, spen, s, e, mid, best_k)
        left = nxt
        right = nxt + 1
        nxt += 2
        _fill_node(pts, pid, spen, nbox, nint, left, s, mid, node)
        _fill_node(pts, pid, spen, nbox, nint, right, mid, e, node)
        nint[node, _LEFT] = left
        nint[node, _RIGHT] = right
        stack[top] = right
        stack[top + 1] = left
        top += 2
    for i in range(start, end):
        slot[pid[i]] = i
    return nxt


@nb.njit(cache=True, inline="always")
def _box_bound(qw, nbox, node, dim):
    """Lower bound of the effective distance of every point below ``node``."""
    d2 = 0.0
    for k in range(dim):
        g = nbox[node, k] - qw[k]
        if g <= 0.0:
            g = qw[k] - nbox[node, dim + k]
            if g < 0.0:
                g = 0.0
        d2 += g * g
    return math.sqrt(d2) + nbox[node, 2 * dim]


@nb.njit(cache=True, inline="always")
def _search(qw, pts, pid, spen, nbox, nint, roots, ntrees, stack_n, stack_b):
    """Exact penalised nearest neighbour of the weighted query ``qw`` over the forest.
    Returns ``(id, effective, plain)``."""
    dim = qw.shape[0]
    best = np.inf
    best_id = np.iinfo(np.int64).max
    best_plain = np.inf
    for t in range(ntrees):
        root = roots[t]
        b = _box_bound(qw, nbox, root, dim)
        if b > best or (b == best and nint[root, _MINID] > best_id):
            continue
        stack_n[0] = root
        stack_b[0] = b
        top = 1
        while top > 0:
            top -= 1
            node = stack_n[top]
            b = stack_b[top]
            if b > best or (b == best and nint[node, _MINID] > best_id):
                continue
            left = nint[node, _LEFT]
            if left < 0:
                for s in range(nint[node, _START], nint[node, _END]):
                    d2 = 0.0
                    for k in range(dim):
                        g = qw[k] - pts[s, k]
                        d2 += g * g
                    d = math.sqrt(d2)
                    e = d + spen[s]
                    if e < best or (e == best and pid[s] < best_id):
                        best = e
                        best_id = pid[s]
                        best_plain = d
                continue
            right = nint[node, _RIGHT]
            bl = _box_bound(qw, nbox, left, dim)
            br = _box_bound(qw, nbox, right, dim)
            # Push the farther child first so that the nearer one is searched first.
            if bl <= br:
                if br < best or (br == best and nint[right, _MINID] < best_id):
                    stack_n[top] = right
                    stack_b[top] = br
                    top += 1
                if bl < best or (bl == best and nint[left, _MINID] < best_id):
                    stack_n[top] = left
                    stack_b[top] = bl
                    top += 1
            else:
                if bl < best or (bl == best and nint[left, _MINID] < best_id):
                    stack_n[top] = left
                    stack_b[top] = bl
                    top += 1
                if br < best or (br == best and nint[right, _MINID] < best_id):
                    stack_n[top] = right
                    stack_b[top] = br
                    top += 1
    return best_id, best, best_plain


@nb.njit(cache=True)
def _query_one(x, w, pts, pid, spen, nbox, nint, roots, ntrees):
    """One query from Python. Returns ``(-1, nan, nan)`` for a non-finite ``x``."""
    dim = x.shape[0]
    qw = np.empty(dim)
    for k in range(dim):
        v = x[k]
        if not math.isfinite(v):
            return -1, np.nan, np.nan
        qw[k] = v * w[k]
    stack_n = np.empty(_STACK, dtype=np.int64)
    stack_b = np.empty(_STACK)
    return _search(qw, pts, pid, spen, nbox, nint, roots, ntrees, stack_n, stack_b)


@nb.njit(cache=True)
def _query_many(X, w, pts, pid, spen, nbox, nint, roots, ntrees, out_id, out_eff, out_plain):
    """Queries ``X[i]``; returns False (and computes nothing) if any coordinate is non-finite."""
    n, dim = X.shape
    for i in range(n):
        for k in range(dim):
            if not math.isfinite(X[i, k]):
                return False
    qw = np.empty(dim)
    stack_n = np.empty(_STACK, dtype=np.int64)
    stack_b = np.empty(_STACK)
    for i in range(n):
        for k in range(dim):
            qw[k] = X[i, k] * w[k]
        a, b, c = _search(qw, pts, pid, spen, nbox, nint, roots, ntrees, stack_n, stack_b)
        out_id[i] = a
        out_eff[i] = b
        out_plain[i] = c
    return True


@nb.njit(cache=True)
def _update_penalties(ids, values, add, slot, spen, leaf, nbox, nint):
    """``penalty[ids] = values`` (or ``+=`` when ``add``, accumulating repeated ids) and refresh the
    minimum penalty of every node on the path from each point's leaf to its root."""
    col = nbox.shape[1] - 1
    for i in range(ids.shape[0]):
        s = slot[ids[i]]
        if add:
            spen[s] += values[i]
        else:
            spen[s] = values[i]
        node = leaf[s]
        while node >= 0:
            left = nint[node, _LEFT]
            if left < 0:
                m = np.inf
                for j in range(nint[node, _START], nint[node, _END]):
                    if spen[j] < m:
                        m = spen[j]
            else:
                m = min(nbox[left, col], nbox[nint[node, _RIGHT], col])
            nbox[node, col] = m
            node = nint[node, _PARENT]


# ============================================================================ index


def _as_ids(ids: object, n: int, field: str) -> np.ndarray:
    arr = np.asarray(ids)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise InvalidInputError(field, "must be one id or a 1-D sequence of ids", arr.shape)
    if arr.size == 0:
        return np.zeros(0, dtype=np.int64)
    if arr.dtype.kind not in "iu":
        if arr.dtype.kind == "f" and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
            arr = arr.astype(np.int64)
        else:
            raise InvalidInputError(field, "must be integer ids", ids)
    arr = arr.astype(np.int64)
    if arr.min() < 0 or arr.max() >= n:
        raise InvalidInputError(field, f"ids must lie in [0, {n})", ids)
    return np.ascontiguousarray(arr)


class NearestIndex:
    """Exact nearest neighbour under ``||w * (x - p)|| + penalty`` over a growing set of points.

    Args:
        dim: number of coordinates.
        weights: one positive finite weight per coordinate (default all ones). For maze states
            ``(x, y, dx, dy)`` the thesis uses ``(100, 100, 10, 10)`` [1/m, 1/m, s/m, s/m] (§3.3.1).
        config: see :class:`IndexConfig`.

    Ids are consecutive integers from 0 in the order points were added. Penalties start at 0.
    """

    def __init__(self, dim: int, weights: object = None, *, config: IndexConfig | None = None) -> None:
        if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or not (1 <= int(dim) <= 64):
            raise InvalidInputError("dim", "must be an integer in [1, 64]", dim)
        self._dim = int(dim)
        if weights is None:
            w = np.ones(self._dim)
        else:
            w = np.asarray(weights, dtype=np.float64).reshape(-1)
            if w.shape != (self._dim,) or not np.all(np.isfinite(w)) or not np.all(w > 0):
                raise InvalidInputError("weights", f"must be {self._dim} positive finite numbers", weights)
        self._w = np.ascontiguousarray(w.copy())
        self._w.flags.writeable = False
        self.config = config if config is not None else IndexConfig()
        cap = self.config.initial_capacity
        self._n = 0
        self._raw = np.empty((cap, self._dim))
        self._pts = np.empty((cap, self._dim))
        self._pid = np.empty(cap, dtype=np.int64)
        self._spen = np.empty(cap)
        self._slot = np.empty(cap, dtype=np.int64)
        self._leaf = np.empty(cap, dtype=np.int64)
        ncap = 2 * cap
        self._nnodes = 0
        self._nbox = np.empty((ncap, 2 * self._dim + 1))
        self._nint = np.empty((ncap, _NINT), dtype=np.int64)
        self._roots = np.zeros(_MAX_TREES, dtype=np.int64)
        # Per tree (oldest first): first slot, first node, number of points.
        self._trees: list[tuple[int, int, int]] = []
        self._rebuilt_points = 0

    # ------------------------------------------------------------------ properties
    @property
    def dim(self) -> int:
        """Number of coordinates."""
        return self._dim

    @property
    def weights(self) -> np.ndarray:
        """The per-coordinate weights (read-only copy)."""
        return self._w.copy()

    def __len__(self) -> int:
        return self._n

    @property
    def size(self) -> int:
        """Number of points."""
        return self._n

    @property
    def n_trees(self) -> int:
        """Number of kd-trees in the forest (at most ``log2(size) + 1``)."""
        return len(self._trees)

    @property
    def rebuilt_points(self) -> int:
        """Total number of point insertions into tree builds so far (rebuild work counter)."""
        return self._rebuilt_points

    def points(self, ids: object = None) -> np.ndarray:
        """The (unweighted) points, by id: all ``(size, dim)`` or those of ``ids``."""
        if ids is None:
            return self._raw[: self._n].copy()
        return self._raw[_as_ids(ids, self._n, "ids")].copy()

    def penalties(self, ids: object = None) -> np.ndarray:
        """The penalties, by id: all ``(size,)`` or those of ``ids``."""
        idx = np.arange(self._n) if ids is None else _as_ids(ids, self._n, "ids")
        return self._spen[self._slot[idx]].copy()

    # ------------------------------------------------------------------ growth
    def add(self, points: object) -> np.ndarray:
        """Add points ``(n, dim)`` (or one point ``(dim,)``); returns their ids ``(n,)`` (int64).

        Builds a kd-tree over the new points and merges it with the newest trees while they are
        smaller than ``merge_ratio`` times its size: amortised ``O(log^2 n)`` work per point.
        """
        p = np.asarray(points, dtype=np.float64)
        if p.ndim == 1 and p.shape[0] == self._dim:
            p = p.reshape(1, self._dim)
        if p.ndim != 2 or p.shape[1] != self._dim:
            raise InvalidInputError("points", f"must have shape (n, {self._dim})", p.shape)
        if not np.all(np.isfinite(p)):
            raise InvalidInputError("points", "must be finite")
        m = p.shape[0]
        start = self._n
        if m == 0:
            return np.zeros(0, dtype=np.int64)
        self._reserve(start + m)
        end = start + m
        ids = np.arange(start, end, dtype=np.int64)
        self._raw[start:end] = p
        self._pts[start:end] = p * self._w
        self._pid[start:end] = ids
        self._spen[start:end] = 0.0
        self._n = end
        # Merge with the newest trees while they are small compared with the merged tree.
        first_slot = start
        first_node = self._nnodes
        ratio = self.config.merge_ratio
        while self._trees and self._trees[-1][2] < ratio * (end - first_slot):
            first_slot, first_node, _ = self._trees.pop()
        self._build_tree(first_slot, end, first_node)
        return ids

    def compact(self) -> None:
        """Rebuild everything into a single kd-tree (optional; queries are then slightly faster)."""
        if len(self._trees) > 1:
            self._trees.clear()
            self._build_tree(0, self._n, 0)

    def _build_tree(self, first_slot: int, end: int, first_node: int) -> None:
        need = first_node + 2 * (end - first_slot)
        if need > self._nbox.shape[0]:
            ncap = max(need, 2 * self._nbox.shape[0])
            self._nbox = _grow(self._nbox, ncap)
            self._nint = _grow(self._nint, ncap)
        self._nnodes = int(
            _build(
                self._pts, self._pid, self._spen, self._slot, self._leaf, self._nbox, self._nint,
                first_slot, end, first_node, self.config.leaf_size,
            )
        )
        self._trees.append((first_slot, first_node, end - first_slot))
        self._rebuilt_points += end - first_slot
        for t, (_, node, _) in enumerate(self._trees):
            self._roots[t] = node

    def _reserve(self, n: int) -> None:
        cap = self._pts.shape[0]
        if n <= cap:
            return
        cap = max(n, 2 * cap)
        self._raw = _grow(self._raw, cap)
        self._pts = _grow(self._pts, cap)
        self._pid = _grow(self._pid, cap)
        self._spen = _grow(self._spen, cap)
        self._slot = _grow(self._slot, cap)
        self._leaf = _grow(self._leaf, cap)

    # ------------------------------------------------------------------ penalties
    def set_penalty(self, ids: object, values: object) -> None:
        """Set ``penalty[ids] = values`` (scalar or one per id; finite, ``>= 0``; a repeated id
        takes its last value). Penalties are in the weighted distance units."""
        idx, vals = self._penalty_args(ids, values)
        if idx.size:
            _update_penalties(idx, vals, False, self._slot, self._spen, self._leaf, self._nbox, self._nint)

    def add_penalty(self, ids: object, values: object) -> None:
        """Increase ``penalty[ids]`` by ``values`` (scalar or one per id; finite, ``>= 0``); a
        repeated id is increased once per occurrence (like ``numpy.add.at``)."""
        idx, vals = self._penalty_args(ids, values)
        if idx.size:
            if not np.all(np.isfinite(self._spen[self._slot[idx]] + vals)):
                raise InvalidInputError("values", "the resulting penalties must stay finite", values)
            _update_penalties(idx, vals, True, self._slot, self._spen, self._leaf, self._nbox, self._nint)

    def _penalty_args(self, ids: object, values: object) -> tuple[np.ndarray, np.ndarray]:
        idx = _as_ids(ids, self._n, "ids")
        vals = np.asarray(values, dtype=np.float64)
        if vals.ndim == 0:
            vals = np.full(idx.shape[0], float(vals))
        vals = vals.reshape(-1)
        if vals.shape[0] != idx.shape[0]:
            raise InvalidInputError("values", f"must be a scalar or one value per id ({idx.shape[0]})", vals.shape)
        if not np.all(np.isfinite(vals)) or np.any(vals < 0):
            raise InvalidInputError("values", "penalties must be finite and >= 0", values)
        return idx, np.ascontiguousarray(vals)

    # ------------------------------------------------------------------ queries
    def query(self, x: object) -> tuple[int, float]:
        """Nearest point to ``x`` (``(dim,)``): ``(id, effective distance)``.

        Effective distance = ``||w * (x - p_id)|| + penalty_id``; ties go to the lowest id.
        """
        q = x if type(x) is np.ndarray and x.dtype == np.float64 and x.flags.c_contiguous else np.ascontiguousarray(x, dtype=np.float64)
        if q.shape != (self._dim,):
            q = self._check_shape(q)
        if self._n == 0:
            raise InvalidInputError("index", "is empty: add points before querying")
        if not q.flags.writeable:
            q = q.copy()
        i, e, _ = _query_one(q, self._w, self._pts, self._pid, self._spen, self._nbox, self._nint, self._roots, len(self._trees))
        if i < 0:
            raise InvalidInputError("x", "must be finite", x)
        return i, e

    def lookup(self, x: object) -> Neighbour:
        """Like :meth:`query`, also returning the plain distance and the penalty."""
        q = np.array(x, dtype=np.float64)
        if q.shape != (self._dim,):
            q = self._check_shape(q)
        if self._n == 0:
            raise InvalidInputError("index", "is empty: add points before querying")
        i, e, d = _query_one(q, self._w, self._pts, self._pid, self._spen, self._nbox, self._nint, self._roots, len(self._trees))
        if i < 0:
            raise InvalidInputError("x", "must be finite", x)
        return Neighbour(int(i), float(e), float(d), float(self._spen[self._slot[i]]))

    def query_batch(self, X: object, *, return_plain: bool = False) -> tuple[np.ndarray, ...]:
        """Nearest points to each row of ``X`` (``(N, dim)``): ``(ids (N,), distances (N,))``
        (effective distances), plus the plain distances when ``return_plain``."""
        Q = np.array(X, dtype=np.float64, order="C")
        if Q.ndim == 1 and Q.shape[0] == self._dim:
            Q = Q.reshape(1, self._dim)
        if Q.ndim != 2 or Q.shape[1] != self._dim:
            raise InvalidInputError("X", f"must have shape (N, {self._dim})", Q.shape)
        n = Q.shape[0]
        ids = np.empty(n, dtype=np.int64)
        eff = np.empty(n)
        plain = np.empty(n)
        if n:
            if self._n == 0:
                raise InvalidInputError("index", "is empty: add points before querying")
            ok = _query_many(Q, self._w, self._pts, self._pid, self._spen, self._nbox, self._nint, self._roots, len(self._trees), ids, eff, plain)
            if not ok:
                raise InvalidInputError("X", "must be finite")
        return (ids, eff, plain) if return_plain else (ids, eff)

    def _check_shape(self, q: np.ndarray) -> np.ndarray:
        if q.size == self._dim and q.ndim == 2 and 1 in q.shape:
            return np.ascontiguousarray(q.reshape(self._dim))
        raise InvalidInputError("x", f"must have shape ({self._dim},)", q.shape)


def _grow(a: np.ndarray, n: int) -> np.ndarray:
    out = np.empty((n,) + a.shape[1:], dtype=a.dtype)
    out[: a.shape[0]] = a
    return out
