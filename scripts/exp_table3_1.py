"""Thesis Table 3.1: sequential execution with replanning against the step library (§3.4.3).

Each part starts from an empty library that accumulates over that part's starts (thesis §3.4.3):
(a) modular rocks, 5 starts; (b) truncated rocks, 3 starts; (c) slopes, 4 starts; (d) modular
rocks, 5 starts chosen far apart. Both modes use the same safety monitor, the walking
disturbances and the same seeds. Per start: planner invocations, execution time, planning time,
reached, fell; sums with the thesis' numbers beside; ``table3_1.json`` and ``table3_1.md``.

    .venv/bin/python scripts/exp_table3_1.py [--parts a b c d] [--seeds 0 1 2] [--workers 2]
        [--disturbances standard|heavy] [--candidates K [--fallback-same-leg]] [--dead-end-check]
        [--set PATH=VALUE ...] [--library-set FIELD=VALUE ...] [--out docs/results] [--quick]

``--set``: walking settings changed in both modes, as ``scripts/exp_walk_variants.py`` takes them
(a dotted field of ``CrossingConfig``, e.g. ``footholds.interior_cost=0.3``, or ``backend.FIELD``).
``--library-set``: fields of ``StepLibraryConfig`` for the library mode (e.g. ``candidates=8``).

``--quick``: part (c) with its first two starts, one seed, flat ground, 0.4 m (smoke test).
Results and status: ``docs/step_library.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for _path in (ROOT, ROOT / "scripts"):
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))

GOAL_Y = 0.305
#: part -> (terrain, goal x, starts (x, y, yaw [rad])): similar starts for a-c, far apart for d.
PARTS = {
    "a": ("modular_rocks", 2.1, [(0.30, 0.285, 0.0), (0.30, 0.295, 0.0), (0.30, 0.305, 0.0), (0.30, 0.315, 0.0),
                                 (0.30, 0.325, 0.0)]),
    "b": ("truncated_rocks", 2.1, [(0.30, 0.295, 0.0), (0.30, 0.305, 0.0), (0.30, 0.315, 0.0)]),
    "c": ("slopes", 2.1, [(0.30, 0.290, 0.0), (0.30, 0.300, 0.0), (0.30, 0.310, 0.0), (0.30, 0.320, 0.0)]),
    "d": ("modular_rocks", 2.1, [(0.25, 0.20, 0.0), (0.35, 0.41, 0.0), (0.30, 0.305, 0.0), (0.25, 0.40, 0.0),
                                 (0.35, 0.21, 0.0)]),
}
#: Thesis Table 3.1 sums: (sequential invocations, time [s], library invocations, time [s]).
THESIS = {"a": (16, 130.9, 7, 122.6), "b": (13, 90.1, 7, 83.4), "c": (20, 98.4, 10, 98.5), "d": (20, 145.4, 11, 119.4)}


def _run_part(job: tuple[str, int, bool, str, dict, str | None, str, dict, tuple[str, ...]]) -> list[dict]:
    part, seed, quick, workdir, library_fields, figure_path, disturbances, overrides, modes = job
    from exp_walk_variants import build_configs
    from stack.terrain.registry import load_registered_heightmap
    from stack.walk.run import run_crossing
    from stack.walk.step_library import StepLibraryConfig, open_library_source

    terrain, goal_x, starts = PARTS[part]
    if quick:
        terrain, goal_x, starts = "flat", 0.7, starts[:2]
    hm = load_registered_heightmap(terrain)
    rows = []
    for mode in modes:
        lib_path = Path(workdir) / f"table3_1_{part}_seed{seed}.sqlite"
        if lib_path.exists():
            lib_path.unlink()
        for k, start in enumerate(starts):
            source = None
            if mode == "library":
                source = open_library_source(lib_path, heightmap=hm, terrain_name=terrain, goal_xy=(goal_x, GOAL_Y),
                                             goal_radius_m=0.05, config=StepLibraryConfig(**library_fields))
            config, backend = build_configs(overrides, seed + 1000 * k, "off" if quick else disturbances)
            try:
                summary, _ = run_crossing(hm, start=start, goal_xy=(goal_x, GOAL_Y), seed=seed + 1000 * k,
                                          config=config, backend_config=backend,
                                          source=source, record=False, terrain_name=terrain)
            finally:
                steps = len(source.library) if source is not None else None
                if source is not None:
                    source.close()
            rows.append({"part": part, "terrain": terrain, "mode": mode, "seed": seed, "start_index": k + 1,
                         "start": list(start), "library_steps": steps, **summary})
            if mode == "library" and figure_path and k == len(starts) - 1:
                from stack.walk.figures import save_step_library_figure

                # fig. 3.9: the library after the part's last start
                save_step_library_figure(source.library, figure_path, hm.resampled(0.01), goal_xy=(goal_x, GOAL_Y))
    return rows


def library_changes(changes: list[str], *, base: dict | None = None) -> dict:
    """``FIELD=VALUE`` strings as :class:`~stack.walk.step_library.StepLibraryConfig` fields (added
    to a copy of ``base``), checked by building the config once. Raises ValueError naming the bad
    change (an unknown field, a value the config refuses)."""
    import dataclasses

    from exp_walk_variants import parse_value
    from stack.errors import StackError
    from stack.walk.step_library import StepLibraryConfig

    names = {f.name for f in dataclasses.fields(StepLibraryConfig)}
    fields = dict(base or {})
    for change in changes:
        name, eq, text = change.partition("=")
        if not eq or name not in names:
            raise ValueError(f"{change!r}: not FIELD=VALUE with a StepLibraryConfig field ({', '.join(sorted(names))})")
        fields[name] = parse_value(text)
    try:
        StepLibraryConfig(**fields)
    except StackError as exc:
        raise ValueError(str(exc)) from None
    return fields


def _over_seeds(rs: list[dict], per_seed: list[dict]) -> dict:
    """The issue's target figures for one part: mean invocations over the seeds and their ratio
    (sequential / library), the worst seed's ratio, and execution time over the starts that both
    modes reached (the fair time comparison: a crossing that falls early is short)."""
    seq = [s["sequential"]["invocations"] for s in per_seed]
    lib = [s["library"]["invocations"] for s in per_seed]
    mean_seq, mean_lib = sum(seq) / len(seq), sum(lib) / len(lib)
    ratio = mean_seq / mean_lib if mean_lib > 0 else None
    worst = min((a / b if b > 0 else float("inf")) for a, b in zip(seq, lib))
    pairs = [(a, b) for a in rs if a["mode"] == "sequential" and a["reached"]
             for b in rs if b["mode"] == "library" and b["reached"] and b["seed"] == a["seed"] and b["start_index"] == a["start_index"]]
    t_seq = sum(a["sim_time_s"] for a, _ in pairs)
    t_lib = sum(b["sim_time_s"] for _, b in pairs)
    text = (f"Over the seeds: invocations {mean_seq:.1f} -> {mean_lib:.1f} per seed"
            + (f" ({ratio:.2f}x fewer; worst seed {worst:.2f}x)" if ratio is not None else "")
            + f"; execution time over the {len(pairs)} starts both modes reached: {t_seq:.1f} s -> {t_lib:.1f} s.")
    return {"mean_invocations_sequential": mean_seq, "mean_invocations_library": mean_lib, "ratio": ratio,
            "worst_seed_ratio": worst, "both_reached": len(pairs), "time_both_reached_sequential_s": round(t_seq, 1),
            "time_both_reached_library_s": round(t_lib, 1), "text": text}


def _table(rows: list[dict], parts: list[str]) -> tuple[str, dict]:
    lines, sums = [], {}
    for part in parts:
        rs = [r for r in rows if r["part"] == part]
        if not rs:
            continue
        seeds = sorted({r["seed"] for r in rs})
        lines.append(f"\n### ({part}) {rs[0]['terrain']}\n")
        lines.append("| seed | start | sequential: invocations | time [s] | planning [s] | result | library: invocations | time [s] | planning [s] | result |")
        lines.append("| --- | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: | --- |")
        per_seed = []
        for seed in seeds:
            seq = [r for r in rs if r["seed"] == seed and r["mode"] == "sequential"]
            lib = [r for r in rs if r["seed"] == seed and r["mode"] == "library"]
            for a, b in zip(seq, lib):
                lines.append(f"| {seed} | {a['start_index']} | {a['planner_invocations']} | {a['sim_time_s']:.1f} | "
                             f"{a['planning_time_s']:.2f} | {a['status']} | {b['planner_invocations']} | "
                             f"{b['sim_time_s']:.1f} | {b['planning_time_s']:.2f} | {b['status']} |")
            s = {m: {"invocations": sum(r["planner_invocations"] for r in g), "time_s": round(sum(r["sim_time_s"] for r in g), 1),
                     "planning_s": round(sum(r["planning_time_s"] for r in g), 2), "reached": sum(r["reached"] for r in g),
                     "falls": sum(r["falls"] for r in g), "starts": len(g)} for m, g in (("sequential", seq), ("library", lib))}
            per_seed.append(s)
            lines.append(f"| {seed} | **sum** | **{s['sequential']['invocations']}** | **{s['sequential']['time_s']}** | "
                         f"{s['sequential']['planning_s']} | {s['sequential']['reached']} reached, {s['sequential']['falls']} falls | "
                         f"**{s['library']['invocations']}** | **{s['library']['time_s']}** | {s['library']['planning_s']} | "
                         f"{s['library']['reached']} reached, {s['library']['falls']} falls |")
        t = THESIS[part]
        lines.append(f"\nThesis sums: sequential {t[0]} invocations, {t[1]} s; library {t[2]} invocations, {t[3]} s.")
        overall = _over_seeds(rs, per_seed)
        lines.append(f"\n{overall['text']}")
        sums[part] = per_seed
        sums[f"{part}_over_seeds"] = {k: v for k, v in overall.items() if k != "text"}
    return "\n".join(lines) + "\n", sums


def _parser() -> argparse.ArgumentParser:
    from stack.dog.disturbances import DISTURBANCE_PRESETS
    from stack.walk.step_library import StepLibraryConfig

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", nargs="+", default=["a", "b", "c", "d"], choices=sorted(PARTS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--max-distance", type=float, default=None,
                        help="library steps farther than this (sum of foot distances) [m] are not taken (default: any)")
    parser.add_argument("--max-foot-distance", type=float, default=None,
                        help="only library steps with every foot within this of the current stance [m] (default: any)")
    parser.add_argument("--gait-mismatch", type=float, default=0.0,
                        help="added to the distance of library steps of another leg than the gait's next [m] (default 0)")
    parser.add_argument("--candidates", type=int, default=StepLibraryConfig().candidates,
                        help="library steps the safety monitor may reject from one stance before the robot plans "
                             "(default: StepLibraryConfig's)")
    parser.add_argument("--fallback-same-leg", action="store_true",
                        help="after a rejected step, offer only steps of the gait's next leg")
    parser.add_argument("--dead-end-check", action="store_true",
                        help="both modes: refuse a step after which no leg has a valid next step (CrossingConfig.dead_end_check)")
    parser.add_argument("--disturbances", choices=tuple(DISTURBANCE_PRESETS), default="standard",
                        help="the walking disturbances (docs/walking.md; default: standard)")
    parser.add_argument("--set", nargs="+", default=[], metavar="PATH=VALUE", dest="changes",
                        help="walking settings for both modes, as exp_walk_variants.py takes them "
                             "(e.g. footholds.interior_cost=0.3)")
    parser.add_argument("--library-set", nargs="+", default=[], metavar="FIELD=VALUE", dest="library_changes",
                        help="StepLibraryConfig fields for the library mode (e.g. lookup_after_recovery=true)")
    parser.add_argument("--sequential-from", type=Path, default=None, metavar="JSON",
                        help="take the sequential rows from an earlier run's table3_1.json (same disturbances, --set "
                             "and --quick) and run only the library mode: for changes that touch the library alone")
    parser.add_argument("--quick", action="store_true")
    return parser


def sequential_rows(path: Path, *, parts: list[str], seeds: list[int], disturbances: str, overrides: dict,
                    quick: bool) -> list[dict]:
    """The sequential rows of an earlier run for ``parts`` x ``seeds``. Raises ValueError naming
    what does not match (disturbances, walking settings, --quick) or what is missing."""
    try:
        data = json.loads(Path(path).read_text())
        settings = data.get("settings")
        if settings is None:  # a run from before the settings were recorded: its command line
            old = _parser().parse_args(str(data["command"]).split()[1:])
            settings = {"disturbances": old.disturbances, "quick": old.quick,
                        "overrides": {"dead_end_check": True} if old.dead_end_check else {}}
            from exp_walk_variants import parse_changes

            settings["overrides"] = parse_changes(old.changes, disturbances=old.disturbances, base=settings["overrides"])
        runs = data["runs"]
    except (OSError, KeyError, TypeError, json.JSONDecodeError, SystemExit) as exc:
        raise ValueError(f"{path}: not a table3_1.json ({exc})") from None
    for name, mine in (("disturbances", disturbances), ("quick", quick), ("overrides", overrides)):
        theirs = settings.get(name)
        if name == "overrides":
            theirs = {k: tuple(v) if isinstance(v, list) else v for k, v in (theirs or {}).items()}
        if theirs != mine:
            raise ValueError(f"{path}: its {name} {theirs!r} differ from this run's {mine!r}")
    rows = []
    for part in parts:
        for seed in seeds:
            got = [r for r in runs if r["mode"] == "sequential" and r["part"] == part and r["seed"] == seed]
            if len(got) != (2 if quick else len(PARTS[part][2])):
                raise ValueError(f"{path}: no sequential rows for part {part} seed {seed}")
            rows += sorted(got, key=lambda r: r["start_index"])
    return rows


def main() -> int:
    from exp_walk_variants import VariantError, parse_changes

    args = _parser().parse_args()
    if args.workers < 1 or any(s < 0 for s in args.seeds) or args.candidates < 1:
        print("error: --workers and --candidates must be >= 1 and seeds >= 0", file=sys.stderr)
        return 2
    try:
        library_fields = library_changes(args.library_changes, base=dict(
            max_distance_m=args.max_distance, max_foot_distance_m=args.max_foot_distance,
            gait_mismatch_m=args.gait_mismatch, candidates=args.candidates, fallback_same_leg=args.fallback_same_leg))
    except ValueError as exc:
        print(f"error: --library-set {exc}", file=sys.stderr)
        return 2
    try:
        overrides = parse_changes(args.changes, disturbances=args.disturbances,
                                  base={"dead_end_check": True} if args.dead_end_check else None)
    except VariantError as exc:
        print(f"error: --set {exc}", file=sys.stderr)
        return 2
    if args.quick:
        args.parts, args.seeds = ["c"], [0]
    reused: list[dict] = []
    if args.sequential_from is not None:
        try:
            reused = sequential_rows(args.sequential_from, parts=args.parts, seeds=args.seeds,
                                     disturbances=args.disturbances, overrides=overrides, quick=args.quick)
        except ValueError as exc:
            print(f"error: --sequential-from {exc}", file=sys.stderr)
            return 2
    modes = ("library",) if args.sequential_from is not None else ("sequential", "library")
    out = args.out or (ROOT / ("results/table3_1_quick" if args.quick else "docs/results"))
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as workdir:
        fig_part = args.parts[0] if args.quick else "d"
        jobs = [(p, s, args.quick, workdir, library_fields,
                 str(out / "fig3_9_step_library.png") if (p == fig_part and s == args.seeds[0]) else None,
                 args.disturbances, overrides, modes)
                for p in args.parts for s in args.seeds]
        if args.workers == 1 or len(jobs) == 1:
            results = list(map(_run_part, jobs))
        else:
            with ProcessPoolExecutor(max_workers=args.workers) as pool:
                results = list(pool.map(_run_part, jobs))
    rows = reused + [r for part_rows in results for r in part_rows]
    text, sums = _table(rows, args.parts)
    header = (f"# Table 3.1 (thesis §3.4.3): sequential execution vs the step library\n\n"
              f"`{' '.join(['scripts/exp_table3_1.py', *sys.argv[1:]])}`, {time.strftime('%Y-%m-%d')}, "
              f"{time.perf_counter() - t0:.0f} s wall. Execution time excludes planning (the robot holds its stance "
              f"while it plans). Falls are counted, not dropped. Disturbances: {args.disturbances}."
              + (f" Sequential rows from `{args.sequential_from}` (only the library mode ran)." if reused else "")
              + "\n")
    (out / "table3_1.md").write_text(header + text)
    settings = {"disturbances": args.disturbances, "quick": args.quick, "overrides": overrides,
                "library": library_fields,
                "sequential_from": str(args.sequential_from) if args.sequential_from is not None else None}
    (out / "table3_1.json").write_text(json.dumps({"command": " ".join(sys.argv), "settings": settings, "sums": sums,
                                                   "runs": rows}, indent=1) + "\n")
    print(header + text)
    print(f"wrote {out / 'table3_1.md'} and {out / 'table3_1.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
