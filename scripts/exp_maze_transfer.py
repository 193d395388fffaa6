"""Thesis figs. 2.3-2.7: transfer of value-function policies across mazes (§2.4-2.5).

A pool of 30 training and 10 test mazes from the random generator (settings of
``stack.maze.transfer_experiment.PoolSpec``); the training mazes solved by value iteration
(cached); for every test maze value iteration and transfer (generalized policy iteration from the
initial policy of a kd-tree intermediate policy) from 1, 2, 3, 5, 10 training mazes of two
training sequences, measured by the §2.4 protocol (200 sweeps, a trial, then 50 sweeps and a trial,
up to 1000). One test maze also gets the quadrant description (fig. 2.5), 25 actions (fig. 2.6) and
full-update fractions 0.1 %, 0.5 %, 2 %, 5 % (fig. 2.7). Every run writes its own result file under
``--work``/runs, so an interrupted run resumes where it stopped (run the same command again).

Writes under ``--out`` (default docs/results/): ``fig2_3_reward_curves.png``,
``fig2_4_relative_computation.png``, ``fig2_5_descriptions.png``, ``fig2_6_actions.png``,
``fig2_7_full_update_fraction.png`` and ``dp_transfer.json``.

    .venv/bin/python scripts/exp_maze_transfer.py [--quick] [--workers 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import queue
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from tqdm import tqdm

from stack.maze.dp import MazeDPConfig
from stack.maze.transfer_experiment import (
    DEFAULT_CACHE_DIR,
    TRAIN_COUNTS,
    ExperimentConfig,
    PoolSpec,
    RunSpec,
    ensure_pool,
    load_results,
    plan_tasks,
    policy_agreement,
    quick_config,
    relative_computation,
    run_task,
    solve_training_task,
    training_jobs,
)

#: What the thesis says (its figures are not in the text; these are the statements of §2.4-2.5).
THESIS = {
    "fig2_3": "curves start at -2100 (2100-step limit); transfer curves reach the goal with fewer backups "
              "than value iteration, final solution quality slightly lower",
    "fig2_4": "clear savings, growing with training mazes; the two training sequences give similar curves; "
              "more than ~5 mazes hardly helps (\u00a72.5)",
    "fig2_5": "results similar for both descriptions; quadrants slightly better with few mazes, losing the "
              "advantage with more",
    "fig2_6": "25 actions: significantly larger saving; bounded by the number of actions",
    "fig2_7": "0.1 %: less saving unless the initial policy is very good; best at 2 %, better than 0.5 %; "
              "5 %: reduced savings (each sweep costs more)",
}
TARGET = 0.3


# ----------------------------------------------------------------------------- workers
_PROGRESS: "queue.Queue | None" = None


def _init_worker(threads: int, progress) -> None:
    global _PROGRESS
    _PROGRESS = progress
    try:
        import numba

        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    except Exception:  # noqa: BLE001 - numba missing or a layer without set_num_threads: keep defaults
        pass


def _tick(*_args) -> None:
    if _PROGRESS is not None:
        _PROGRESS.put(1)


def _train_job(config, pool_dir, cache_dir, index, n_actions):
    out = solve_training_task(config, pool_dir, cache_dir, index, n_actions)
    _tick()
    return out


def _run_job(config, task, work_dir, pool_dir, cache_dir):
    t0 = time.perf_counter()
    docs = run_task(config, task, work_dir=work_dir, pool_dir=pool_dir, cache_dir=cache_dir, on_run=_tick)
    return len(docs), time.perf_counter() - t0


def _execute(jobs, workers: int, bar: tqdm, fn) -> list:
    """Run ``fn(*job)`` for every job, in ``workers`` processes (1: in this process); the bar
    advances on every tick the jobs report."""
    if workers <= 1:
        _init_worker(os.cpu_count() or 1, None)
        out = []
        global _PROGRESS
        q: queue.Queue = queue.Queue()
        _PROGRESS = q
        for job in jobs:
            out.append(fn(*job))
            while not q.empty():
                bar.update(q.get())
        _PROGRESS = None
        return out
    ctx = get_context("spawn")
    manager = ctx.Manager()
    progress = manager.Queue()
    threads = max(1, (os.cpu_count() or 1) // workers)
    out = []
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                             initargs=(threads, progress)) as pool:
        pending = {pool.submit(fn, *job) for job in jobs}
        while pending:
            done, pending = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            while True:
                try:
                    bar.update(progress.get_nowait())
                except queue.Empty:
                    break
            for f in done:
                out.append(f.result())
    manager.shutdown()
    return out


# ----------------------------------------------------------------------------- summary
def _rel_series(config, results, **kw) -> dict:
    return relative_computation(config, results, **kw)


def _quartiles(rel: dict, config: ExperimentConfig) -> list[list[float | None]]:
    lo, hi = [], []
    for j in range(len(config.train_counts)):
        vals = [m["transfer"][j]["relative"] for m in rel["per_maze"].values()
                if m["transfer"][j] is not None]
        lo.append(float(np.percentile(vals, 25)) if vals else None)
        hi.append(float(np.percentile(vals, 75)) if vals else None)
    return [lo, hi]


def _sweep_cost_ratio(n_states: int, n_actions: int, fraction: float) -> float:
    """Backups of one GPI sweep / one value-iteration sweep: (N + m A) / (N A)."""
    m = max(1, round(fraction * n_states)) if fraction > 0 else 0
    return (n_states + m * n_actions) / (n_states * n_actions)


def summarise(config: ExperimentConfig, results: dict[str, dict], pool, training: list[dict], out: Path,
              args, elapsed_s: float) -> dict:
    from stack.maze.transfer_figures import save_relative_computation, save_reward_curves

    t, s = config.figure_test, config.figure_sequence
    f0 = config.protocol.full_backup_fraction
    summary: dict = {
        "invocation": "scripts/exp_maze_transfer.py " + " ".join(sys.argv[1:]),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "elapsed_s_this_invocation": round(elapsed_s, 1),
        "config": {
            "pool": dataclasses.asdict(config.pool),
            "grid": dataclasses.asdict(config.grid),
            "protocol": dataclasses.asdict(config.protocol),
            "train_counts": list(config.train_counts),
            "sequences": [list(q) for q in config.sequences],
            "tests": list(config.tests),
            "figure_test": t,
            "figure_sequence": s,
            "fractions": list(config.fractions),
            "unsolved_rule": "a transfer run not solved within the sweep budget is charged the backups of the "
                             "whole budget (a lower bound of its cost); the count of such runs is reported",
        },
        "thesis": THESIS,
        "target": {"relative_computation_at_5_plus_mazes_9_actions": TARGET},
        "runs_done": len(results),
        "runs_total": len(config.runs()),
    }
    # Pool and value iteration.
    tests = []
    for i in config.tests:
        entry = next(e for e in pool.manifest["mazes"] if e["pool"] == "test" and e["index"] == i)
        vi = results.get(RunSpec(test=i, method="vi").run_id())
        tests.append({"index": i, "name": entry["name"], "seed": entry["seed"], "path_length_m": entry["path_length_m"],
                      "holes": entry["holes"], "walls": entry["walls"],
                      "vi": None if vi is None else {k: vi["result"][k] for k in
                                                     ("solved", "sweeps_to_solve", "backups_to_solve", "trial_reward",
                                                      "wall_time_s")}})
    summary["test_mazes"] = tests
    vi_sweeps = [e["vi"]["sweeps_to_solve"] for e in tests if e["vi"] and e["vi"]["solved"]]
    summary["vi_sweeps_to_solve"] = {"values": [e["vi"]["sweeps_to_solve"] if e["vi"] else None for e in tests],
                                     "median": float(np.median(vi_sweeps)) if vi_sweeps else None,
                                     "unsolved": sum(1 for e in tests if e["vi"] and not e["vi"]["solved"])}
    summary["training"] = training
    summary["train_path_lengths_m"] = [e["path_length_m"] for e in pool.manifest["mazes"] if e["pool"] == "train"]

    # Fig. 2.3.
    curves = {}
    vi = results.get(RunSpec(test=t, method="vi").run_id())
    if vi is not None:
        curves["value iteration"] = vi["result"]["curve"]
    for n in config.train_counts:
        d = results.get(RunSpec(test=t, method="transfer", sequence=s, n_train=n, full_backup_fraction=f0).run_id())
        if d is not None:
            curves[f"transfer, {n} training maze{'s' if n > 1 else ''}"] = d["result"]["curve"]
    summary["fig2_3"] = {"test": t, "sequence": s, "curves": curves}
    name = next(e["name"] for e in tests if e["index"] == t)
    save_reward_curves(curves, out / "fig2_3_reward_curves.png",
                       title=f"Fig. 2.3: test maze {name}, trial reward against value backups",
                       reference="thesis: " + THESIS["fig2_3"][:90] + "...")

    # Fig. 2.4.
    fig24 = {}
    series = {}
    for q in range(len(config.sequences)):
        rel = _rel_series(config, results, sequence=q)
        fig24[f"sequence_{q}"] = rel
        series[f"sequence {q} (trials greedy on values)"] = {
            "n_train": rel["n_train"], "values": rel["mean"], "style": "solid" if q == 0 else "dashed",
            "unsolved": rel["unsolved"], "band": _quartiles(rel, config) if q == 0 else None}
    for q in config.policy_trial_sequences:
        rel = _rel_series(config, results, sequence=q, gpi_trial="policy")
        fig24[f"sequence_{q}_policy_trials"] = rel
        series[f"sequence {q}, trials follow GPI's policy"] = {
            "n_train": rel["n_train"], "values": rel["mean"], "style": "dotted", "unsolved": rel["unsolved"],
            "color": "0.45"}
    summary["fig2_4"] = fig24
    n_states = vi["n_states"] if vi is not None else 0
    floors = {"GPI sweep / VI sweep (both solved at the same trial)": _sweep_cost_ratio(n_states, 9, f0)} \
        if n_states else {}
    save_relative_computation(series, out / "fig2_4_relative_computation.png", target=TARGET, floors=floors,
                              title=f"Fig. 2.4: relative computation, mean over {len(config.tests)} test mazes\n"
                                    "(band: quartiles over the mazes, sequence 0)")

    # Fig. 2.5-2.7 (one test maze).
    one = [t]
    fig25 = {d: _rel_series(config, results, features=d, sequence=s, tests=one) for d in ("velocity", "quadrant")}
    summary["fig2_5"] = {"test": t, **fig25}
    save_relative_computation(
        {f"{d}-aligned" if d == "velocity" else "goal-aligned quadrants": {"n_train": r["n_train"], "values": r["mean"],
                                                                           "unsolved": r["unsolved"]}
         for d, r in fig25.items()}, out / "fig2_5_descriptions.png",
        title=f"Fig. 2.5: two local state descriptions, test maze {name}")
    fig26 = {f"{a}_actions": _rel_series(config, results, n_actions=a, sequence=s, tests=one) for a in (9, 25)}
    summary["fig2_6"] = {"test": t, **fig26}
    fl26 = {}
    if n_states:
        fl26 = {f"GPI / VI sweep, {a} actions": _sweep_cost_ratio(n_states, a, f0) for a in (9, 25)}
    summary["fig2_6"]["sweep_cost_ratio"] = fl26
    save_relative_computation({f"{a} actions": {"n_train": r["n_train"], "values": r["mean"], "unsolved": r["unsolved"]}
                               for a, r in ((9, fig26["9_actions"]), (25, fig26["25_actions"]))},
                              out / "fig2_6_actions.png", floors=fl26,
                              title=f"Fig. 2.6: 9 and 25 actions, test maze {name}")
    fig27 = {f"{f:g}": _rel_series(config, results, fraction=f, sequence=s, tests=one) for f in config.fractions}
    summary["fig2_7"] = {"test": t, **fig27}
    save_relative_computation({f"{100 * float(f):g} % full updates": {"n_train": r["n_train"], "values": r["mean"],
                                                                      "unsolved": r["unsolved"]}
                               for f, r in fig27.items()}, out / "fig2_7_full_update_fraction.png",
                              floors={f"GPI / VI sweep at {100 * f:g} %": _sweep_cost_ratio(n_states, 9, f)
                                      for f in config.fractions} if n_states else None,
                              title=f"Fig. 2.7: fraction of full updates per sweep, test maze {name}")

    # How good the initial policies are (agreement with the test maze's own value-iteration policy).
    if not args.no_agreement:
        summary["initial_policy_agreement"] = [
            policy_agreement(config, pool, args.cache, test=t, features=d, sequence=s) for d in ("velocity", "quadrant")]

    # Target.
    main = fig24.get("sequence_0")
    checks = {}
    for label, rel in fig24.items():
        vals = [(n, m) for n, m in zip(rel["n_train"], rel["mean"]) if n >= 5 and m is not None]
        checks[label] = {"means_at_5_plus": vals, "holds": all(m <= TARGET for _, m in vals) if vals else None}
    summary["target"]["by_series"] = checks
    r9, r25 = fig26["9_actions"]["mean"], fig26["25_actions"]["mean"]
    summary["target"]["25_lower_than_9"] = [None if a is None or b is None else bool(b < a) for a, b in zip(r9, r25)]
    summary["target"]["holds"] = checks["sequence_0"]["holds"] if main else None
    # Times.
    walls = [d["result"]["wall_time_s"] for d in results.values()]
    qt = [d["initial_policy"]["query_time_s"] for d in results.values()
          if d.get("initial_policy") and not d["initial_policy"].get("from_cache")]
    summary["timings"] = {"protocol_wall_s_total": round(float(np.sum(walls)), 1) if walls else 0.0,
                          "initial_policy_query_s": {"n": len(qt), "median": float(np.median(qt)) if qt else None,
                                                     "max": float(np.max(qt)) if qt else None},
                          "training_solve_s": [x["solve_time_s"] for x in training]}
    (out / "dp_transfer.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary


def _print_summary(summary: dict, config: ExperimentConfig) -> None:
    print(f"runs done: {summary['runs_done']}/{summary['runs_total']}")
    print(f"value iteration, sweeps to solve per test maze: {summary['vi_sweeps_to_solve']['values']}")
    for label, rel in summary["fig2_4"].items():
        print(f"fig 2.4 {label}: mean relative computation {rel['mean']} (n = {rel['n_train']}; "
              f"unsolved {rel['unsolved']}; median {rel['median']})")
    for key in ("fig2_5", "fig2_6", "fig2_7"):
        parts = [f"{k}: {v['mean']}" for k, v in summary[key].items() if isinstance(v, dict) and "mean" in v]
        print(f"{key} (test {summary[key]['test']}): " + "; ".join(parts))
    for a in summary.get("initial_policy_agreement", []):
        print(f"initial policy = the test maze's own greedy action ({a['features']}, test {a['test']}): "
              f"{a['agreement']} of {a['nodes']} informed nodes (chance {a['chance']})")
    held = summary["target"]["holds"]
    print(f"target (<= {TARGET} at >= 5 training mazes, 9 actions): "
          f"{'n/a (no count >= 5)' if held is None else held}")


# ----------------------------------------------------------------------------- main
def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="coarse grid (6 mm, 25 mm/s), 2 test mazes, 1-3 training mazes, 2 fractions")
    parser.add_argument("--workers", type=int, default=1, help="processes (test mazes in parallel; default 1)")
    parser.add_argument("--out", default=None, help="figures and dp_transfer.json (default docs/results; "
                                                    "--quick: results/dp_transfer/quick_out)")
    parser.add_argument("--work", default=None, help="pool and per-run results (default results/dp_transfer/full; "
                                                     "--quick: results/dp_transfer/quick)")
    parser.add_argument("--cache", default=str(DEFAULT_CACHE_DIR), help="solved mazes and initial policies")
    parser.add_argument("--pool-seed", type=int, default=None)
    parser.add_argument("--difficulty", choices=("easy", "medium", "hard"), default=None)
    parser.add_argument("--min-path", type=float, default=None, help="goal-path minimum [m]")
    parser.add_argument("--max-path", type=float, default=None, help="goal-path maximum [m]")
    parser.add_argument("--tests", type=int, default=None, help="number of test mazes (default 10; quick 2)")
    parser.add_argument("--train-counts", type=int, nargs="+", default=None,
                        help=f"training counts (default {' '.join(map(str, TRAIN_COUNTS))})")
    parser.add_argument("--figure-test", type=int, default=None, help="test maze of figs. 2.3, 2.5-2.7 (default 0)")
    parser.add_argument("--max-sweeps", type=int, default=None, help="sweep budget (default 1000)")
    parser.add_argument("--train-sweeps", type=int, default=None,
                        help="value-iteration sweeps per training maze (default 1000; quick 600)")
    parser.add_argument("--no-agreement", action="store_true",
                        help="skip the initial-policy agreement diagnostic (solves the figure test maze by VI)")
    parser.add_argument("--summary-only", action="store_true", help="only redraw figures and JSON from the results")
    args = parser.parse_args()

    base = quick_config() if args.quick else ExperimentConfig()
    pool_kw = {k: v for k, v in (("seed", args.pool_seed), ("difficulty", args.difficulty),
                                 ("min_path_m", args.min_path), ("max_path_m", args.max_path)) if v is not None}
    n_tests = args.tests if args.tests is not None else len(base.tests)
    counts = tuple(args.train_counts) if args.train_counts else base.train_counts
    # Two sequences of max(counts) consecutive training mazes each.
    m = max(counts)
    pool_spec = dataclasses.replace(base.pool, **pool_kw, test=max(base.pool.test, n_tests),
                                    train=max(base.pool.train, 2 * m))
    protocol = base.protocol if args.max_sweeps is None else dataclasses.replace(
        base.protocol, max_sweeps=args.max_sweeps, initial_sweeps=min(base.protocol.initial_sweeps, args.max_sweeps))
    figure_test = args.figure_test if args.figure_test is not None else base.figure_test
    train_sweeps = args.train_sweeps if args.train_sweeps is not None else base.training_sweeps
    config = dataclasses.replace(base, pool=pool_spec, train_counts=counts, training_sweeps=train_sweeps,
                                 sequences=(tuple(range(0, m)), tuple(range(m, 2 * m))),
                                 tests=tuple(range(n_tests)), figure_test=figure_test, protocol=protocol)
    work = Path(args.work or ("results/dp_transfer/quick" if args.quick else "results/dp_transfer/full"))
    out = Path(args.out or ("results/dp_transfer/quick_out" if args.quick else "docs/results"))
    cache = Path(args.cache)
    pool_dir = work / "pool"
    t_start = time.perf_counter()
    print(f"pool: {dataclasses.asdict(config.pool)} -> {pool_dir}", flush=True)
    pool = ensure_pool(config.pool, pool_dir)
    print(f"pool ready ({time.perf_counter() - t_start:.1f} s): goal paths of the test mazes "
          f"{[round(e['path_length_m'], 3) for e in pool.manifest['mazes'] if e['pool'] == 'test']}", flush=True)
    tty = sys.stderr.isatty()
    jobs = training_jobs(config)
    training: list[dict] = []
    if not args.summary_only:
        with tqdm(total=len(jobs), desc="training mazes (VI)", unit="maze", disable=not tty) as bar:
            training = _execute([(config, pool_dir, cache, i, a) for i, a in jobs], args.workers, bar, _train_job)
        training.sort(key=lambda x: (x["n_actions"], x["index"]))
        print(f"training mazes solved: {sum(x['solved'] for x in training)}/{len(training)} "
              f"({time.perf_counter() - t_start:.1f} s)", flush=True)
        tasks, done = plan_tasks(config, work)
        total = done + sum(len(t.runs) for t in tasks)
        print(f"runs: {done} done, {total - done} to do in {len(tasks)} tasks", flush=True)
        with tqdm(total=total, initial=done, desc="runs", unit="run", disable=not tty) as bar:
            _execute([(config, task, work, pool_dir, cache) for task in tasks], args.workers, bar, _run_job)
    else:
        training = [solve_training_task(config, pool_dir, cache, i, a) for i, a in jobs]
    results = load_results(config, work)
    summary = summarise(config, results, pool, training, out, args, time.perf_counter() - t_start)
    _print_summary(summary, config)
    print(f"wrote {out}/fig2_3..fig2_7 PNGs and dp_transfer.json ({time.perf_counter() - t_start:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
