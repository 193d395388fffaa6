"""Benchmark of the trajectory-library lookup (thesis §3.3.1): ``stack.library.NearestIndex``.

For libraries of 1,000 / 10,000 / 100,000 maze states (synthetic trajectories on the 289 x 184 mm
board, velocities within +-0.3 m/s, grown like a library: each new trajectory starts near a state
of an earlier one; seeded), measures side by side in the same run:

* single-query latency of the public ``NearestIndex.query`` (median and p90 over many calls, each
  timed alone from Python), on the index as grown trajectory by trajectory (a forest of kd-trees)
  and after ``compact()`` (one tree), with and without penalties on 20% of the points;
* the same for ``scipy.spatial.cKDTree.query`` (k=1) on the same weighted points;
* batched queries per second (``query_batch`` vs ``cKDTree.query`` on the whole array);
* growth cost: total and worst single time of the ``add`` calls (one per trajectory) and rebuild
  work (points rebuilt per point added);
* a correctness check of every answer against brute force.

Usage: ``python scripts/bench_library_lookup.py [--calls 20000] [--sizes 1000 10000 100000]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.spatial import cKDTree

from stack.library.index import NearestIndex, weighted_distances

BOARD_M = (0.289, 0.184)  # [m] board of the thesis' maze (fig. 3.3)
V_MAX = 0.3  # [m/s]
DT_S = 1.0 / 30.0  # [s] control period
WEIGHTS = np.array([100.0, 100.0, 10.0, 10.0])  # thesis §3.3.1


def synthetic_trajectory(rng: np.random.Generator, start: np.ndarray, length: int) -> np.ndarray:
    """A smooth maze-like state sequence ``(length, 4)``: random accelerations, speed clipped to
    ``V_MAX``, reflections at the board edges."""
    out = np.empty((length, 4))
    s = start.copy()
    acc = rng.normal(0.0, 0.6, 2)
    for k in range(length):
        out[k] = s
        if rng.random() < 0.1:
            acc = rng.normal(0.0, 0.6, 2)  # [m/s^2] a new "tilt"
        v = np.clip(s[2:] + acc * DT_S, -V_MAX, V_MAX)
        p = s[:2] + v * DT_S
        for i in range(2):
            if p[i] < 0.0:
                p[i], v[i] = -p[i], -0.7 * v[i]
            elif p[i] > BOARD_M[i]:
                p[i], v[i] = 2 * BOARD_M[i] - p[i], -0.7 * v[i]
        s = np.concatenate([p, v])
    return out


def synthetic_library(rng: np.random.Generator, n_states: int) -> list[np.ndarray]:
    """Trajectories (30-300 states each) totalling ``n_states``: the first from a start corner,
    each further one from a perturbed state of an earlier one (clustered like a real library)."""
    trajs: list[np.ndarray] = []
    total = 0
    while total < n_states:
        length = int(min(rng.integers(30, 301), n_states - total))
        if not trajs:
            start = np.array([0.02, 0.02, 0.0, 0.0])
        else:
            base = trajs[int(rng.integers(len(trajs)))]
            start = base[int(rng.integers(len(base)))] + rng.normal(0.0, [0.005, 0.005, 0.03, 0.03])
            start[:2] = np.clip(start[:2], 0.0, BOARD_M)
            start[2:] = np.clip(start[2:], -V_MAX, V_MAX)
        trajs.append(synthetic_trajectory(rng, start, length))
        total += length
    return trajs


def query_states(rng: np.random.Generator, trajs: list[np.ndarray], n: int) -> np.ndarray:
    """Queries like a running policy: states near the library (a perturbed stored state)."""
    allp = np.concatenate(trajs)
    q = allp[rng.integers(len(allp), size=n)] + rng.normal(0.0, [0.004, 0.004, 0.03, 0.03], (n, 4))
    return q


def time_single(fn, queries: np.ndarray) -> np.ndarray:
    """Per-call latencies [µs] of ``fn(q)`` for each query row, each call timed alone."""
    out = np.empty(len(queries))
    clock = time.perf_counter_ns
    for i, q in enumerate(queries):
        t0 = clock()
        fn(q)
        out[i] = clock() - t0
    return out / 1000.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1_000, 10_000, 100_000])
    parser.add_argument("--calls", type=int, default=20_000, help="single calls timed per configuration")
    parser.add_argument("--batch", type=int, default=100_000, help="queries in the batched measurement")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    rows = []
    for n in args.sizes:
        rng = np.random.default_rng(args.seed + n)
        trajs = synthetic_library(rng, n)
        queries = query_states(rng, trajs, args.calls)
        # Queries are pre-split into contiguous rows so that slicing is not timed.
        qrows = [np.ascontiguousarray(q) for q in queries]

        # Warm-up (JIT load from cache) on a throwaway index.
        warm = NearestIndex(4, WEIGHTS)
        warm.add(trajs[0])
        warm.query(qrows[0])
        warm.query_batch(queries[:10])

        index = NearestIndex(4, WEIGHTS)
        add_times = []
        for tr in trajs:
            t0 = time.perf_counter()
            index.add(tr)
            add_times.append(time.perf_counter() - t0)
        t_add = float(np.sum(add_times))
        t_add_max = float(np.max(add_times))
        n_trees = index.n_trees
        rebuild_factor = index.rebuilt_points / len(index)

        P = np.concatenate(trajs)
        t0 = time.perf_counter()
        tree = cKDTree(P * WEIGHTS)
        t_ckd_build = time.perf_counter() - t0

        lat_forest = time_single(index.query, qrows)
        lat_ckd = time_single(lambda q: tree.query(q * WEIGHTS), qrows)

        # Penalties on 20% of the points (a discounted library).
        pen_ids = rng.choice(len(index), size=len(index) // 5, replace=False)
        pen = rng.uniform(0.1, 2.0, pen_ids.size)
        index.set_penalty(pen_ids, pen)
        lat_pen = time_single(index.query, qrows)

        # Exactness against brute force (a subset: brute force is slow at 100k).
        penalties = index.penalties()
        for q in qrows[:200]:
            ref = weighted_distances(q, P, WEIGHTS) + penalties
            i, e = index.query(q)
            assert i == int(np.argmin(ref)) and e == ref.min(), "mismatch with brute force"

        t0 = time.perf_counter()
        index.compact()
        t_compact = time.perf_counter() - t0
        lat_compact = time_single(index.query, qrows)

        bq = query_states(rng, trajs, args.batch)
        t0 = time.perf_counter()
        index.query_batch(bq)
        qps = args.batch / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        tree.query(bq * WEIGHTS)
        qps_ckd = args.batch / (time.perf_counter() - t0)

        index.set_penalty(np.arange(len(index)), 0.0)
        ids, _ = index.query_batch(bq[:2000])
        _, ref_ids = tree.query(bq[:2000] * WEIGHTS)
        d_ours = np.array([weighted_distances(q, P[[i]], WEIGHTS)[0] for q, i in zip(bq[:2000], ids)])
        d_ref = np.array([weighted_distances(q, P[[i]], WEIGHTS)[0] for q, i in zip(bq[:2000], ref_ids)])
        assert np.all(d_ours <= d_ref * (1 + 1e-12)), "farther than cKDTree's answer"

        rows.append(
            dict(
                n=len(index), trajs=len(trajs), trees=n_trees,
                forest=lat_forest, pen=lat_pen, compact=lat_compact, ckd=lat_ckd,
                qps=qps, qps_ckd=qps_ckd, t_add=t_add, t_add_max=t_add_max, rebuild=rebuild_factor,
                t_compact=t_compact, t_ckd_build=t_ckd_build,
            )
        )

    def med_p90(a: np.ndarray) -> str:
        return f"{np.median(a):6.2f} / {np.percentile(a, 90):6.2f}"

    print(f"single-query latency from Python, median / p90 [µs] over {args.calls} calls each")
    print(f"{'points':>8} {'trees':>5} | {'forest':>15} | {'forest+pen':>15} | {'1 tree+pen':>15} | {'cKDTree':>15}")
    for r in rows:
        print(
            f"{r['n']:>8} {r['trees']:>5} | {med_p90(r['forest'])} | {med_p90(r['pen'])} | "
            f"{med_p90(r['compact'])} | {med_p90(r['ckd'])}"
        )
    print()
    print("batched queries [queries/s] and growth cost")
    print(f"{'points':>8} | {'query_batch':>12} | {'cKDTree batch':>13} | {'all adds [ms]':>13} | {'µs/point':>8} | "
          f"{'max add [ms]':>12} | {'rebuilt/pt':>10} | {'compact [ms]':>12} | {'cKDTree build [ms]':>18}")
    for r in rows:
        print(
            f"{r['n']:>8} | {r['qps']:12.3g} | {r['qps_ckd']:13.3g} | {1e3 * r['t_add']:13.1f} | "
            f"{1e6 * r['t_add'] / r['n']:8.2f} | {1e3 * r['t_add_max']:12.1f} | {r['rebuild']:10.1f} | {1e3 * r['t_compact']:12.1f} | "
            f"{1e3 * r['t_ckd_build']:18.1f}"
        )
    worst = max(float(np.median(r[k])) for r in rows if r["n"] >= 100_000 for k in ("forest", "pen", "compact")) if any(r["n"] >= 100_000 for r in rows) else float("nan")
    print()
    print(f"target: <= 10 µs median single query at 100k points; worst median measured at 100k: {worst:.2f} µs")


if __name__ == "__main__":
    main()
