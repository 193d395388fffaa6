"""Thesis fig. 3.6 on the PyBullet stand-in for the physical maze: library learning on maze A
without and with the model update of §3.3.2.

Every sequence starts from an empty library on :class:`PyBulletMazePlant` at its fixed defaults
(rolling sphere, one period of servo latency, 1 rad/s slew, camera noise) and plans with the
experiments' A* (``stack.maze.experiment.learning_components``). Conditions:

* ``analytic`` — the thesis' first hardware experiment: plans on the analytic simulator only;
* ``thesis_nearest`` — the thesis' model update: nearest stored triplet in state-action space
  (weights 100, 10, 1e6; cutoff 1) replaces the simulator's step;
* ``actuator`` — ours: a grey-box correction (latency, slew rate, gain, friction, wall
  restitution) fitted by least squares to all stored triplets, planned with the actuator state;
* ablations: ``actuator_no_latency`` (gain, friction and walls only, no actuator memory),
  ``actuator_no_replan`` (the trajectories planned before the first fit are kept as they are),
  ``actuator_residual`` (plus nearest-neighbour residuals).

In the update conditions every run's triplets go to the library file's ``triplets`` table and the
model is refitted after every run. Writes ``fig3_6_pybullet_learning.png`` and
``maze_pybullet_learning.json`` under ``--out`` (default docs/results; results/hardware_quick with
``--quick``) and the library files under ``--work``.

    .venv/bin/python scripts/exp_maze_hardware.py [--quick] [--sequences 3] [--runs 100] [--jobs 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from tqdm import tqdm

from stack.maze import registry
from stack.maze.hardware_learning import HardwareSequenceConfig, ModelUpdateConfig, run_hardware_sequence
from stack.maze.learned_model import LearnedModelConfig
from stack.maze.learning_figures import per_ten

MAZE = "maze_a"
THESIS = "hardware, simulator only: 'successfully navigated the marble to the goal in half the runs'"
#: The plant's true values (docs/pybullet_plant.md), for comparison with what the update learned.
PLANT_TRUTH = {"gain": 5.0 / 7.0, "latency_periods": 1, "rate_n_per_s": 0.0084 * 9.81 * 1.0,
               "rolling_decel_m_s2": 0.011}

CONDITIONS: dict[str, dict] = {
    "analytic": {"model_update": False},
    "thesis_nearest": {"model_update": True, "model": {"mode": "nearest"}},
    "actuator": {"model_update": True, "model": {"mode": "actuator"}},
    "actuator_no_latency": {"model_update": True,
                            "model": {"mode": "actuator", "latency_candidates": (0,), "rate_candidates_n_per_s": (math.inf,)}},
    "actuator_no_replan": {"model_update": True, "model": {"mode": "actuator"}, "update": {"replan_on_first_fit": False}},
    "actuator_residual": {"model_update": True, "model": {"mode": "actuator+residual"}},
}
DEFAULT_CONDITIONS = ["analytic", "thesis_nearest", "actuator", "actuator_no_latency", "actuator_no_replan"]
LABELS = {
    "analytic": "no model update (analytic model)",
    "thesis_nearest": "thesis update: nearest triplet",
    "actuator": "model update: fitted actuator (ours)",
    "actuator_no_latency": "ablation: gain/friction/walls, no latency",
    "actuator_no_replan": "ablation: no re-plan at first fit",
    "actuator_residual": "ours + nearest residuals",
}
COLORS = {"analytic": "#b2182b", "thesis_nearest": "#ef8a62", "actuator": "#2166ac",
          "actuator_no_latency": "#999999", "actuator_no_replan": "#67a9cf", "actuator_residual": "#1b7837"}


def sequence_config(condition: str, *, runs: int, seed: int) -> HardwareSequenceConfig:
    spec = CONDITIONS[condition]
    return HardwareSequenceConfig(runs=runs, seed=seed, model_update=spec["model_update"],
                                  model_config=LearnedModelConfig(**spec.get("model", {})),
                                  update=ModelUpdateConfig(**spec.get("update", {})))


def run_one(condition: str, runs: int, seed: int, work: str, progress=None) -> tuple[str, dict]:
    maze = registry.load_registered(MAZE)
    path = Path(work) / f"{MAZE}_{condition}_seed{seed}.sqlite"
    out = run_hardware_sequence(maze, sequence_config(condition, runs=runs, seed=seed), library_path=path,
                                progress=progress)
    return condition, out


def summarise(sequences: list[dict], runs: int) -> dict:
    blocks = np.array([per_ten(s["successes"]) for s in sequences])
    after = blocks[:, 2:] if blocks.shape[1] > 2 else blocks
    after_mean = after.mean(axis=1)
    last2 = blocks[:, -2:].mean(axis=1)
    return {
        "per_ten_mean": blocks.mean(axis=0).round(3).tolist(),
        "per_ten": blocks.tolist(),
        "after_learning_per_ten": {"starts": f"21-{runs}", "per_sequence": after_mean.round(3).tolist(),
                                   "mean": round(float(after_mean.mean()), 3), "worst": round(float(after_mean.min()), 3)},
        "last_20_per_ten": {"per_sequence": last2.round(3).tolist(), "mean": round(float(last2.mean()), 3),
                            "worst": round(float(last2.min()), 3)},
        "first_10_mean": round(float(blocks[:, 0].mean()), 3),
        "success_rate": round(float(np.mean([np.mean(s["successes"]) for s in sequences])), 4),
        "library_trajectories_final": [s["trajectories"] for s in sequences],
        "library_pairs_final": [s["pairs"] for s in sequences],
        "triplets_final": [s.get("stored_triplets") for s in sequences],
        "plan_time_s": [s["plan_time_s"] for s in sequences],
        "wall_s": [s["wall_s"] for s in sequences],
    }


def save_figure(results: dict, path: Path, *, runs: int) -> Path:
    fig = Figure(figsize=(11.5, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 2, 1)
    for name, r in results.items():
        blocks = np.array(r["summary"]["per_ten"])
        x = (np.arange(blocks.shape[1]) + 1) * 10
        if name in ("analytic", "actuator"):
            for b in blocks:
                ax.plot(x, b, color=COLORS[name], linewidth=0.8, alpha=0.35)
        main = name in ("analytic", "actuator", "thesis_nearest")
        ax.plot(x, blocks.mean(axis=0), color=COLORS[name], linewidth=2.2 if main else 1.3,
                linestyle="-" if main else "--", marker="o", markersize=3,
                label=f"{LABELS[name]}: {r['summary']['after_learning_per_ten']['mean']:.1f}")
    ax.axhline(5, color="black", linestyle=":", linewidth=1)
    ax.text(0.02, 0.515, "thesis fig. 3.6: half the runs", fontsize=7, transform=ax.transAxes)
    ax.set_ylim(-0.3, 10.3)
    ax.set_xlabel("starts")
    ax.set_ylabel("successes in 10 starts")
    n_seq = len(next(iter(results.values()))["sequences"])
    ax.set_title(f"maze A on the PyBullet plant: mean of {n_seq} sequences (legend: starts 21-{runs})", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6.5, loc="lower right")

    ax2 = fig.add_subplot(1, 2, 2)
    if "actuator" in results:
        latencies: dict[int, int] = {}
        for k, seq in enumerate(results["actuator"]["sequences"]):
            hist = seq.get("fit_history", [])
            starts = np.array([i + 1 for i, h in enumerate(hist) if h])
            if starts.size == 0:
                continue
            gx = np.array([h["gain"][0] for h in hist if h])
            gy = np.array([h["gain"][1] for h in hist if h])
            rate = np.array([np.nan if h["rate_n_per_s"] is None else h["rate_n_per_s"] for h in hist if h])
            lab = k == 0
            ax2.plot(starts, gx, color="#2166ac", linewidth=1, label="gain x" if lab else None)
            ax2.plot(starts, gy, color="#67a9cf", linewidth=1, label="gain y" if lab else None)
            ax2.plot(starts, rate / PLANT_TRUTH["rate_n_per_s"], color="#1b7837", linewidth=1,
                     label="slew rate / plant's" if lab else None)
            for h in hist:
                if h:
                    latencies[h["latency"]] = latencies.get(h["latency"], 0) + 1
        ax2.axhline(PLANT_TRUTH["gain"], color="#2166ac", linestyle=":", linewidth=1)
        ax2.text(runs * 0.55, PLANT_TRUTH["gain"] - 0.08, "5/7 (rolling sphere)", fontsize=7)
        ax2.axhline(1.0, color="black", linestyle=":", linewidth=0.8)
        ax2.set_ylim(0.4, 1.3)
        ax2.set_xlabel("starts")
        ax2.set_title("what the update learned (every sequence; dotted: the plant's values)", fontsize=9)
        total = sum(latencies.values())
        text = ", ".join(f"{k}: {v / total:.0%}" for k, v in sorted(latencies.items()))
        ax2.text(0.02, 0.04, f"latency chosen [periods] (share of all fits): {text}; plant: 1",
                 transform=ax2.transAxes, fontsize=7.5)
        ax2.set_ylabel("gain; slew rate / plant's (m g x 1 rad/s)")
        ax2.grid(alpha=0.3)
        ax2.legend(fontsize=7, loc="upper right")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    return path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--conditions", nargs="+", default=DEFAULT_CONDITIONS, choices=list(CONDITIONS))
    parser.add_argument("--sequences", type=int, default=3)
    parser.add_argument("--runs", type=int, default=None, help="starts per sequence (default 100; --quick 30)")
    parser.add_argument("--seed", type=int, default=0, help="sequence k uses seed + 1000 k")
    parser.add_argument("--jobs", type=int, default=1, help="sequences run in parallel processes")
    parser.add_argument("--quick", action="store_true",
                        help="1 sequence of 30 starts (unless --runs): analytic, thesis_nearest and actuator (< 2 min)")
    parser.add_argument("--out", default=None, help="default docs/results (results/hardware_quick with --quick)")
    parser.add_argument("--work", default=None, help="library files (default results/hardware[_quick])")
    parser.add_argument("--replot", action="store_true", help="redraw the figure from the JSON under --out")
    args = parser.parse_args()
    if args.replot:
        out = Path(args.out or "docs/results")
        summary = json.loads((out / "maze_pybullet_learning.json").read_text())
        path = save_figure(summary["conditions"], out / "fig3_6_pybullet_learning.png", runs=summary["runs"])
        print(f"wrote {path}")
        return 0
    if args.runs is None:
        args.runs = 30 if args.quick else 100
    if args.quick:
        args.sequences = 1
        args.conditions = [c for c in args.conditions if c in ("analytic", "thesis_nearest", "actuator")]
    if args.runs < 1:
        parser.error("--runs must be at least 1")
    out = Path(args.out or ("results/hardware_quick" if args.quick else "docs/results"))
    work = Path(args.work or ("results/hardware_quick" if args.quick else "results/hardware"))
    work.mkdir(parents=True, exist_ok=True)
    seeds = [args.seed + 1000 * k for k in range(args.sequences)]
    jobs = [(c, s) for c in args.conditions for s in seeds]
    collected: dict[str, dict[int, dict]] = {c: {} for c in args.conditions}
    t0 = time.perf_counter()
    with tqdm(total=len(jobs) * args.runs, unit="start", disable=not sys.stderr.isatty()) as progress:
        if args.jobs <= 1:
            for c, s in jobs:
                progress.set_description(f"{c} seed {s}")
                _, res = run_one(c, args.runs, s, str(work), progress=lambda: progress.update(1))
                collected[c][s] = res
        else:
            with ProcessPoolExecutor(max_workers=args.jobs) as pool:
                futures = {pool.submit(run_one, c, args.runs, s, str(work)): (c, s) for c, s in jobs}
                for fut in as_completed(futures):
                    c, s = futures[fut]
                    collected[c][s] = fut.result()[1]
                    progress.update(args.runs)
    results = {}
    for c in args.conditions:
        sequences = [collected[c][s] for s in seeds]
        results[c] = {"label": LABELS[c], "config": _jsonable(dataclasses.asdict(sequence_config(c, runs=args.runs, seed=0))),
                      "summary": summarise(sequences, args.runs), "sequences": sequences}
    summary = {
        "maze": MAZE,
        "plant": "PyBulletMazePlant, PyBulletPlantConfig defaults (seed = sequence seed)",
        "runs": args.runs,
        "seeds": seeds,
        "thesis": THESIS,
        "target": "model update: >= 8 of 10 (mean over sequences of starts 21-end); worst sequence reported",
        "plant_truth_for_comparison": PLANT_TRUTH,
        "machine": f"{platform.machine()}, Python {platform.python_version()}",
        "wall_s": round(time.perf_counter() - t0, 1),
        "conditions": results,
    }
    out.mkdir(parents=True, exist_ok=True)
    save_figure(results, out / "fig3_6_pybullet_learning.png", runs=args.runs)
    (out / "maze_pybullet_learning.json").write_text(json.dumps(summary, indent=1) + "\n")
    for c, r in results.items():
        s = r["summary"]
        a = s["after_learning_per_ten"]
        print(f"{c}: successes per 10 starts (mean of {args.sequences}): {s['per_ten_mean']}")
        print(f"  starts {a['starts']}: mean {a['mean']:.2f} / 10, worst sequence {a['worst']:.2f}; "
              f"last 20: mean {s['last_20_per_ten']['mean']:.2f}; libraries {s['library_trajectories_final']} "
              f"trajectories, triplets {s['triplets_final']}")
        fits = [q["model"].get("actuator") for q in r["sequences"] if q.get("model")]
        for f in fits:
            if f:
                slew = "none" if f["rate_n_per_s"] is None else f"{f['rate_n_per_s']:.4f} N/s"
                print(f"  learned: latency {f['latency_periods']}, slew {slew}, gain "
                      f"({f['gain'][0]:.3f}, {f['gain'][1]:.3f}), rolling decel {f['friction_decel_m_s2']:.4f} m/s^2, "
                      f"restitution {f['restitution']}, tangential {f['wall_tangential']}")
    print(f"wrote {out}/fig3_6_pybullet_learning.png and maze_pybullet_learning.json ({summary['wall_s']} s)")
    return 0


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, float) and math.isinf(obj):
        return None
    return obj


if __name__ == "__main__":
    raise SystemExit(main())
