"""Thesis figs. 3.4, 3.5 and 3.7: learning curves of trajectory libraries on mazes A and B.

For each maze and each library policy (``--policies``: ``feedback``, the nearest stored action
plus its local LQR correction, and ``nearest``, the thesis' plain lookup), ``--sequences``
sequences of starts (maze A 100, maze B 150 by default), each from an empty library stored in its
own SQLite file, on the analytic simulator with speed-scaled force noise. The figures show the
first policy; the second is drawn as a dashed mean in fig. 3.4. Writes under ``--out`` (default
docs/results/):

* ``fig3_4_learning_curves.png`` — successes per 10 starts, every sequence and the mean;
* ``fig3_5_library_<maze>.png`` — the library of the first sequence after several starts;
* ``fig3_7_trace_<maze>.png`` — a successful run with the actions of the nearest library entries
  drawn where they were planned;
* ``maze_learning.json`` — all numbers: successes per run, per 10 starts, the mean over the
  sequences of starts 21-30 (target >= 9.5), the worst sequence, library sizes, planning time, per
  policy; and how often the first planned trajectory alone succeeds at the same noise, open-loop
  and with its feedback gains.

    .venv/bin/python scripts/exp_maze_learning.py [--quick] [--mazes maze_a maze_b] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from stack.maze import registry
from stack.maze.defaults import POLICIES
from stack.maze.experiment import learning_components, open_loop_success, run_sequence
from stack.maze.figures import save_maze_figure
from stack.maze.learning import DEFAULT_NOISE_SCALE as DEFAULT_LEARN_NOISE
from stack.maze.learning_figures import per_ten, save_learning_curves, save_library_evolution

THESIS = {"maze_a": "9-10 of 10 almost at once", "maze_b": "about 8 of 10 once trained"}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mazes", nargs="+", default=["maze_a", "maze_b"])
    parser.add_argument("--sequences", type=int, default=3)
    parser.add_argument("--runs-a", type=int, default=100, help="starts per sequence on maze A")
    parser.add_argument("--runs-b", type=int, default=150, help="starts per sequence on maze B")
    parser.add_argument("--noise", type=float, default=DEFAULT_LEARN_NOISE, help="force-noise scale [N per m/s]")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--open-loop-trials", type=int, default=20)
    parser.add_argument("--policies", nargs="+", choices=POLICIES, default=list(POLICIES),
                        help="library policies to run (figures show the first)")
    parser.add_argument("--quick", action="store_true", help="maze A only, 1 sequence of 30 starts")
    parser.add_argument("--out", default=None, help="default docs/results (results/learning_quick with --quick)")
    parser.add_argument("--work", default="results/learning", help="where the library files go")
    args = parser.parse_args()
    if args.quick:
        args.mazes, args.sequences, args.runs_a, args.runs_b, args.open_loop_trials = ["maze_a"], 1, 30, 30, 5
        args.policies = args.policies[:1]
    out = Path(args.out or ("results/learning_quick" if args.quick else "docs/results"))
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    summary: dict = {"noise_scale": args.noise, "sequences": args.sequences, "seed": args.seed,
                     "machine": f"{platform.machine()}, Python {platform.python_version()}", "mazes": {}}
    curves: dict[str, dict] = {p: {} for p in args.policies}
    primary = args.policies[0]
    total = sum((args.runs_a if m == "maze_a" else args.runs_b) * args.sequences * len(args.policies) for m in args.mazes)
    with tqdm(total=total, unit="start", disable=not sys.stderr.isatty()) as progress:
        for name in args.mazes:
            maze = registry.load_registered(name)
            runs = args.runs_a if name == "maze_a" else args.runs_b
            entry: dict = {"runs": runs, "thesis": THESIS.get(name, ""), "policies": {}}
            for policy in args.policies:
                sequences, first_snapshots, trace_record = [], None, None
                for k in range(args.sequences):
                    seq, snaps, records = run_sequence(
                        maze, runs=runs, noise=args.noise, seed=args.seed + 1000 * k, policy=policy,
                        library_path=work / f"{name}_{policy}_seq{k}.sqlite",
                        snapshot_at={1, 5, 10, 30, runs} if (k == 0 and policy == primary) else set(), progress=progress,
                    )
                    sequences.append(seq)
                    if k == 0:
                        first_snapshots = snaps
                        wins = [r for r in records if r.success]
                        trace_record = wins[-1] if wins else records[-1]
                blocks = np.array([per_ten(s["successes"]) for s in sequences])
                third = blocks[:, 2] if blocks.shape[1] >= 3 else np.array([np.nan])
                entry["policies"][policy] = {
                    "per_ten_mean": blocks.mean(axis=0).round(3).tolist(),
                    "starts_21_30_mean": float(third.mean()),
                    "starts_21_30_worst": float(third.min()),
                    "final_10_mean": float(blocks[:, -1].mean()),
                    "sequences": sequences,
                }
                curves[policy][name] = [s["successes"] for s in sequences]
                if policy == primary:
                    if first_snapshots:
                        save_library_evolution(maze, first_snapshots, out / f"fig3_5_library_{name}.png")
                    if trace_record is not None:
                        save_maze_figure(maze, out / f"fig3_7_trace_{name}.png", trace=trace_record.trace,
                                         title=f"{name}: run {trace_record.run + 1} ({trace_record.outcome}), "
                                               f"library of {trace_record.library_trajectories} trajectories")
            ol_planner, ol_config = learning_components(maze, seed=args.seed)
            entry["open_loop_first_plan"] = open_loop_success(maze, ol_planner, ol_config, args.noise,
                                                              trials=args.open_loop_trials, seed=args.seed + 77)
            summary["mazes"][name] = entry
    others = [p for p in args.policies if p != primary]
    save_learning_curves(curves[primary], out / "fig3_4_learning_curves.png", reference=THESIS,
                         baseline=curves[others[0]] if others else None,
                         baseline_label=f"{others[0]} policy (mean)" if others else "")
    (out / "maze_learning.json").write_text(json.dumps(summary, indent=1) + "\n")
    for name, entry in summary["mazes"].items():
        for policy, s in entry["policies"].items():
            print(f"{name}, {policy} policy: successes per 10 starts (mean of {args.sequences}): {s['per_ten_mean']}")
            print(f"  starts 21-30: mean {s['starts_21_30_mean']:.2f} / 10, worst sequence "
                  f"{s['starts_21_30_worst']:.0f} (target >= 9.5); thesis: {entry['thesis']}")
            print(f"  libraries: {[q['trajectories'] for q in s['sequences']]} trajectories, "
                  f"{[q['pairs'] for q in s['sequences']]} pairs")
        ol = entry["open_loop_first_plan"]
        print(f"  first plan alone at the same noise: open-loop {ol['successes']}/{ol['trials']}, "
              f"with its feedback gains {ol['with_feedback']}/{ol['trials']}")
    print(f"wrote {out}/fig3_4_learning_curves.png, fig3_5_library_*.png, fig3_7_trace_*.png, maze_learning.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
