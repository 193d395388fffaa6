"""Benchmark of dynamic programming on the maze (issue 4 §1; thesis §2.3; docs/dp.md).

Prints, for the full-size grid (97 x 62 x 9 x 9 = 487,134 nodes on maze A, 9 actions):

- the machine's memory bandwidth (numpy copy; numba parallel stream triad and read on large arrays);
- the model build time (every node stepped under every action by the simulator at 1/60 s);
- value-iteration sweep time and backups per second for three representations of the
  successors' interpolation: scipy CSR (one float64 matrix per action, the plain prototype), the
  explicit fused form (16 int32 node indices + 16 float32 weights per (state, action), one numba
  pass that gathers and maxes over actions), and the compact fused form the library uses (cell
  base int32 + 4 float32 in-cell fractions, weights recomputed in the kernel);
- policy-evaluation sweep time; the streamed bytes per sweep and the fraction of the measured
  bandwidth they use; peak memory (max RSS).

Target: >= 30 M backups/s (the scipy-sparse prototype: about 24 M). Record results in docs/dp.md.
Timings are medians (and bests) of single sweeps; the machine is shared, so run it when idle: with
the other core busy, the two-thread sweeps fall to about the one-thread speed.

    .venv/bin/python scripts/bench_dp.py [--maze maze_a] [--actions 9] [--quick] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time

import numba as nb
import numpy as np

from planners.dp import PolicyTable, greedy_policy, policy_evaluation, value_iteration
from stack.cli.maze import resolve_maze
from stack.maze.dp import DPGridConfig, MazeDPConfig, build_maze_dp


def max_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


# ----------------------------------------------------------------- bandwidth
@nb.njit(parallel=True, cache=True)
def _triad(a, b, c, s):
    for i in nb.prange(a.shape[0]):
        a[i] = b[i] + s * c[i]


@nb.njit(parallel=True, fastmath=True, cache=True)
def _read(b):
    t = 0.0
    for i in nb.prange(b.shape[0]):
        t += b[i]
    return t


def memory_bandwidth(mb_per_array: int, repeats: int = 5) -> dict:
    """Best-of GB/s: numpy copy (read + write bytes), numba triad (3 arrays' bytes; the write
    allocate is not counted), numba parallel read."""
    n = mb_per_array * 2**20 // 8
    a, b, c = np.zeros(n), np.ones(n), np.ones(n)
    _triad(a, b, c, 2.0)
    _read(b)
    best = [np.inf, np.inf, np.inf]
    for _ in range(repeats):
        t = time.perf_counter()
        np.copyto(a, b)
        best[0] = min(best[0], time.perf_counter() - t)
        t = time.perf_counter()
        _triad(a, b, c, 2.0)
        best[1] = min(best[1], time.perf_counter() - t)
        t = time.perf_counter()
        _read(b)
        best[2] = min(best[2], time.perf_counter() - t)
    nbytes = n * 8
    return {"array_mb": mb_per_array, "copy_gb_s": 2 * nbytes / best[0] / 1e9,
            "triad_gb_s": 3 * nbytes / best[1] / 1e9, "read_gb_s": nbytes / best[2] / 1e9}


# ------------------------------------------------ explicit-index fused variant
@nb.njit(parallel=True, cache=True)
def _vi_explicit(idx, w, rew, V, out):
    n, n_actions, k = idx.shape
    for s in nb.prange(n):
        best = -np.inf
        for a in range(n_actions):
            q = np.float64(rew[s, a])
            for c in range(k):
                q += np.float64(w[s, a, c]) * V[idx[s, a, c]]
            if q > best:
                best = q
        out[s] = best


def explicit_tables(transitions):
    """(N, A, 16) int32 node indices, (N, A, 16) float32 weights (zero when terminal), (N, A)
    float32 rewards."""
    n, n_actions = transitions.n_states, transitions.n_actions
    k = 2**transitions.grid.ndim
    idx = np.empty((n, n_actions, k), dtype=np.int32)
    w = np.empty((n, n_actions, k), dtype=np.float32)
    for a in range(n_actions):
        _, i, ww = transitions.successor_weights(a)
        idx[:, a] = i
        w[:, a] = ww
    return idx, w, transitions.rewards().astype(np.float32)


def time_sweeps(fn, sweeps: int) -> tuple[float, float]:
    """Median and best time of one sweep over ``sweeps`` timed sweeps (after one warm-up)."""
    fn()
    times = []
    for _ in range(sweeps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)), float(np.min(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maze", default="maze_a", help="maze file or registered name (default maze_a)")
    parser.add_argument("--actions", type=int, default=9, choices=(9, 25))
    parser.add_argument("--quick", action="store_true", help="a smaller grid (6 mm, 25 mm/s), fewer sweeps")
    parser.add_argument("--position-resolution", type=float, default=None, help="[m] (default 0.003)")
    parser.add_argument("--velocity-resolution", type=float, default=None, help="[m/s] (default 0.0125)")
    parser.add_argument("--sweeps", type=int, default=None, help="timed sweeps per variant (default 20, quick 10)")
    parser.add_argument("--bandwidth-mb", type=int, default=None, help="MB per array of the bandwidth test (default 1024, quick 256)")
    parser.add_argument("--no-sparse", action="store_true", help="skip the scipy CSR baseline")
    parser.add_argument("--no-explicit", action="store_true", help="skip the explicit-index fused variant")
    parser.add_argument("--json", default=None, help="also write the numbers to this JSON file")
    args = parser.parse_args()

    pos_res = args.position_resolution or (0.006 if args.quick else 0.003)
    vel_res = args.velocity_resolution or (0.025 if args.quick else 0.0125)
    sweeps = args.sweeps or (10 if args.quick else 20)
    bw_mb = args.bandwidth_mb or (256 if args.quick else 1024)
    maze = resolve_maze(args.maze)
    cfg = MazeDPConfig(grid=DPGridConfig(position_resolution_m=pos_res, velocity_resolution_m_s=vel_res),
                       n_actions=args.actions)
    report: dict = {"machine": {"processor": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                                "numba_threads": nb.get_num_threads(), "python": platform.python_version()},
                    "maze": maze.name}
    print(f"machine: {report['machine']['processor']}, {os.cpu_count()} cores, numba threads "
          f"{nb.get_num_threads()}, Python {platform.python_version()}")

    rss0 = max_rss_mb()

    # Build twice: the first run includes loading (or compiling) the simulator's kernel.
    first = build_maze_dp(maze, cfg)
    report["first_build_s"] = first.build_time_s
    del first
    dp = build_maze_dp(maze, cfg)
    tr = dp.transitions
    n, n_actions = tr.n_states, tr.n_actions
    backups = n * n_actions
    rss_build = max_rss_mb()
    report["grid"] = {"counts": list(dp.grid.counts), "states": n, "actions": n_actions,
                      "spacing": dp.grid.spacing.tolist()}
    report["build_s"] = dp.build_time_s
    print(f"grid: {' x '.join(map(str, dp.grid.counts))} = {n:,} states, {n_actions} actions "
          f"({backups:,} backups per sweep); spacing {dp.grid.spacing[0] * 1e3:.4f} x "
          f"{dp.grid.spacing[1] * 1e3:.4f} mm, {dp.grid.spacing[2] * 1e3:.2f} mm/s")
    print(f"model build: {dp.build_time_s:.2f} s ({backups / dp.build_time_s / 1e6:.2f} M simulator steps/s); "
          f"first build in this process {report['first_build_s']:.2f} s; transitions {tr.nbytes / 1e6:.1f} MB; "
          f"max RSS {rss_build:.0f} MB (before the build {rss0:.0f} MB)")

    v = np.zeros(n)
    v = value_iteration(tr, v, sweeps=50)  # a non-trivial value function to sweep on
    out = np.empty(n)
    variants = {}

    # compact fused (the library's)
    med, best = time_sweeps(lambda: value_iteration(tr, v), sweeps)
    streamed = tr.nbytes + n * 8  # transitions read + values written (V itself stays in cache)
    variants["fused_compact"] = {"sweep_s": med, "best_sweep_s": best, "backups_per_s": backups / med,
                                 "bytes_per_backup": tr.nbytes / backups, "streamed_mb": streamed / 1e6}

    threads = nb.get_num_threads()
    nb.set_num_threads(1)
    med, best = time_sweeps(lambda: value_iteration(tr, v), max(3, sweeps // 2))
    nb.set_num_threads(threads)
    variants["fused_compact_1thread"] = {"sweep_s": med, "best_sweep_s": best, "backups_per_s": backups / med,
                                         "bytes_per_backup": tr.nbytes / backups, "streamed_mb": streamed / 1e6}

    policy = greedy_policy(tr, v)[0]
    t = time.perf_counter()
    table = PolicyTable(tr, policy)
    table_s = time.perf_counter() - t
    t = time.perf_counter()
    table = PolicyTable(tr, policy)
    table_s = min(table_s, time.perf_counter() - t)
    med, best = time_sweeps(lambda: policy_evaluation(tr, table, v), sweeps)
    report["policy_evaluation"] = {"sweep_s": med, "best_sweep_s": best, "backups_per_s": n / med,
                                   "policy_table_s": table_s}
    rss_fused = max_rss_mb()

    if not args.no_explicit:
        idx, w, rew = explicit_tables(tr)
        _vi_explicit(idx, w, rew, v, out)
        np.testing.assert_allclose(out, value_iteration(tr, v), rtol=0, atol=1e-3)
        med, best = time_sweeps(lambda: _vi_explicit(idx, w, rew, v, out), sweeps)
        nbytes = idx.nbytes + w.nbytes + rew.nbytes
        variants["fused_explicit"] = {"sweep_s": med, "best_sweep_s": best, "backups_per_s": backups / med,
                                      "bytes_per_backup": nbytes / backups, "streamed_mb": (nbytes + n * 8) / 1e6}
        del idx, w, rew

    if not args.no_sparse:
        t = time.perf_counter()
        mats, _ = tr.sparse_backend()
        sparse_build = time.perf_counter() - t
        nbytes = sum(m.data.nbytes + m.indices.nbytes + m.indptr.nbytes for m in mats) + n_actions * n * 8
        med, best = time_sweeps(lambda: value_iteration(tr, v, backend="sparse"), max(3, sweeps // 4))
        variants["scipy_csr"] = {"sweep_s": med, "best_sweep_s": best, "backups_per_s": backups / med,
                                 "bytes_per_backup": nbytes / backups, "streamed_mb": nbytes / 1e6,
                                 "matrix_build_s": sparse_build}
    report["value_iteration"] = variants

    report["max_rss_mb"] = {"before_build": rss0, "after_build": rss_build, "after_fused": rss_fused,
                            "after_baselines": max_rss_mb()}

    # Last, so that its large arrays do not inflate the peak memory measured above.
    bw = memory_bandwidth(bw_mb)
    report["bandwidth"] = bw
    print(f"memory bandwidth ({bw_mb} MB arrays): copy {bw['copy_gb_s']:.1f} GB/s, triad {bw['triad_gb_s']:.1f} GB/s, "
          f"parallel read {bw['read_gb_s']:.1f} GB/s")

    read_bw = bw["read_gb_s"]
    print(f"value iteration, one synchronous sweep (median of {sweeps}; the target is >= 30 M backups/s):")
    names = {"scipy_csr": "scipy CSR per action (float64)", "fused_explicit": "fused, 16 int32 idx + 16 float32 w",
             "fused_compact": "fused, cell base + 4 float32 fractions",
             "fused_compact_1thread": "  the same on one thread"}
    for key in ("scipy_csr", "fused_explicit", "fused_compact", "fused_compact_1thread"):
        if key not in variants:
            continue
        r = variants[key]
        gbs = r["streamed_mb"] / 1e3 / r["sweep_s"]
        print(f"  {names[key]:40s} {r['sweep_s'] * 1e3:7.1f} ms (best {r['best_sweep_s'] * 1e3:6.1f})  "
              f"{r['backups_per_s'] / 1e6:6.1f} M backups/s  "
              f"{r['bytes_per_backup']:6.1f} B/backup  {gbs:5.1f} GB/s streamed = {gbs / read_bw:5.1%} of the "
              f"parallel read bandwidth (bound {read_bw * 1e9 / r['bytes_per_backup'] / 1e6:,.0f} M backups/s)")
        r["streamed_gb_s"] = gbs
    pe = report["policy_evaluation"]
    print(f"policy evaluation: {pe['sweep_s'] * 1e3:.2f} ms per sweep (best {pe['best_sweep_s'] * 1e3:.2f}; "
          f"{pe['backups_per_s'] / 1e6:.1f} M backups/s); "
          f"gathering the policy's table {table_s * 1e3:.1f} ms")
    print(f"peak memory (max RSS): {rss_build:.0f} MB after the build, {rss_fused:.0f} MB after the library's "
          f"sweeps, {report['max_rss_mb']['after_baselines']:.0f} MB after the baselines' tables")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2)
            fh.write("\n")


if __name__ == "__main__":
    sys.exit(main())
