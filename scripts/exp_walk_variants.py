"""Walking variants side by side: the same crossings with the default settings and with named
changes, compared crossing by crossing (the "measured and not kept" tables of ``docs/walking.md``).

Every variant walks the same crossings (terrain x start x seed; sequential execution with
replanning, thesis §3.4.1). A seed fixes the slips, patches and noise, so a crossing differs
between variants only through the change. Prints per terrain and variant: reached, falls by kind
(``stack.walk.falls``), other failures, planner invocations, speed; and, against the baseline on
the same crossings, how many the variant won and lost, with an exact two-sided sign test on those
discordant pairs (is the difference more than the spread of single crossings?).

    .venv/bin/python scripts/exp_walk_variants.py
        --variant NAME PATH=VALUE [PATH=VALUE ...] [--variant ...]
        [--terrains modular_rocks] [--start-y 0.22 0.24 ... 0.41] [--seeds 0 1 ... 9]
        [--disturbances standard|heavy|off] [--workers 2] [--out results/walk_variants] [--reuse JSON]

``PATH`` is a dotted field of :class:`stack.walk.crossing.CrossingConfig` (e.g.
``executor.timing.max_foot_speed_m_s``, ``footholds.lateral_cost``, ``planner.weight``) or
``backend.FIELD`` of :class:`stack.dog.pybullet_backend.PyBulletBackendConfig` (e.g.
``backend.slip_rate_per_s``); ``VALUE`` is JSON (``0.7``, ``true``, ``null``, ``[0.03, 0.06]``
becomes a tuple) or else a plain string (``executor.body_controller=I``). The default crossings
are the calibration set of ``docs/walking.md``: modular rocks, 10 starts x seeds 0-9. A bad
variant is refused before anything runs (exit 2, one line naming it). ``--reuse`` takes the
crossings an earlier run made with the same changes (e.g. the baseline) from its
``walk_variants.json`` when the code they depend on (:data:`CODE_PATHS`) is the same and clean.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
for _path in (ROOT, ROOT / "scripts"):
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))

from exp_dog_crossings import GOAL_Y, GOALS_X, START_X  # noqa: E402 - the crossings' layout, shared

#: The ten start rows of the calibration runs (``docs/walking.md``, "Disturbances").
START_Y = (0.22, 0.24, 0.26, 0.28, 0.305, 0.33, 0.35, 0.37, 0.39, 0.41)
BASELINE = "baseline"
BACKEND_PREFIX = "backend."


class VariantError(ValueError):
    """A variant that names no field or gives a value its config refuses."""


def parse_value(text: str) -> Any:
    """JSON, lists as tuples (the configs' sequences are tuples); anything else a plain string."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        return text
    return _tuples(value)


def _tuples(v: Any) -> Any:
    return tuple(_tuples(x) for x in v) if isinstance(v, list) else v


def set_path(obj: Any, path: str, value: Any, *, full: str | None = None) -> Any:
    """A copy of the frozen dataclass ``obj`` with the dotted field ``path`` set to ``value``
    (each level rebuilt with :func:`dataclasses.replace`, so every config validates its fields).
    ``full``: the path as the user wrote it, for the error message."""
    full = full or path
    head, _, rest = path.partition(".")
    if not dataclasses.is_dataclass(obj) or head not in {f.name for f in dataclasses.fields(obj)}:
        raise VariantError(f"{full}: {type(obj).__name__} has no field {head!r}")
    current = getattr(obj, head)
    if not rest:
        if dataclasses.is_dataclass(current):
            raise VariantError(f"{full}: is a group of settings ({type(current).__name__}); set one of its fields")
        optional = "None" in str(next(f.type for f in dataclasses.fields(obj) if f.name == head))
        if not (value is None and optional) and current is not None and not _same_kind(current, value):
            raise VariantError(f"{full}={value!r}: must be like the default {current!r}"
                               + (" or null" if optional else ""))
    try:
        new = set_path(current, rest, value, full=full) if rest else value
        return dataclasses.replace(obj, **{head: new})
    except VariantError:
        raise
    except Exception as exc:  # the config's own validation (InvalidInputError, TypeError)
        raise VariantError(f"{full}={value!r}: {exc}") from None


def _same_kind(default: Any, value: Any) -> bool:
    """Whether ``value`` may replace ``default`` (numbers for numbers, bools for bools, ...; a
    field whose default is ``None`` takes anything its config accepts)."""
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(default, bool) and isinstance(value, bool)
    if isinstance(default, (int, float)):
        return isinstance(value, (int, float))
    if isinstance(default, tuple):
        return isinstance(value, tuple)
    return isinstance(value, type(default)) or value is None


def build_configs(overrides: dict[str, Any], seed: int, disturbances: str) -> tuple[Any, Any]:
    """``(CrossingConfig, PyBulletBackendConfig)`` with a variant's overrides applied."""
    from stack.walk.crossing import CrossingConfig
    from stack.walk.run import default_backend_config

    config = CrossingConfig()
    backend = default_backend_config(seed, disturbances=disturbances)
    for path, value in overrides.items():
        if path.startswith(BACKEND_PREFIX):
            backend = set_path(backend, path[len(BACKEND_PREFIX):], value, full=path)
        else:
            config = set_path(config, path, value)
    return config, backend


def parse_changes(changes: list[str], *, disturbances: str, base: dict[str, Any] | None = None) -> dict[str, Any]:
    """``PATH=VALUE`` strings as overrides (added to a copy of ``base``), checked by building the
    configs once. Raises :class:`VariantError` naming the bad change."""
    overrides = dict(base or {})
    for change in changes:
        path, eq, text = change.partition("=")
        if not eq or not path:
            raise VariantError(f"{change!r} is not PATH=VALUE")
        overrides[path] = parse_value(text)
    build_configs(overrides, 0, disturbances)
    return overrides


def _one(job: tuple[str, dict[str, Any], str, float, int, str]) -> dict[str, Any]:
    name, overrides, terrain, start_y, seed, disturbances = job
    from stack.terrain.registry import load_registered_heightmap
    from stack.walk.run import run_crossing

    config, backend = build_configs(overrides, seed, disturbances)
    hm = load_registered_heightmap(terrain)
    summary, _ = run_crossing(hm, start=(START_X, start_y, 0.0), goal_xy=(GOALS_X.get(terrain, 2.1), GOAL_Y),
                              seed=seed, config=config, backend_config=backend, record=False, terrain_name=terrain)
    return {"variant": name, "terrain": terrain, "start_y": start_y, "seed": seed, **summary}


def sign_test_p(won: int, lost: int) -> float:
    """Exact two-sided sign test on ``won + lost`` discordant pairs (1.0 when there are none)."""
    n = won + lost
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(won, lost) + 1)) / 2.0 ** n
    return min(1.0, 2.0 * tail)


def summarise(rows: list[dict[str, Any]], variants: list[str]) -> tuple[str, dict[str, Any]]:
    """The comparison table (markdown) and its numbers, per terrain and variant."""
    from stack.walk.falls import FALL_KINDS

    lines, data = [], {}
    for terrain in dict.fromkeys(r["terrain"] for r in rows):
        by = {v: {(r["start_y"], r["seed"]): r for r in rows if r["terrain"] == terrain and r["variant"] == v}
              for v in variants}
        base = by[BASELINE]
        lines += [f"### {terrain}", "",
                  "| variant | reached | falls: " + " / ".join(FALL_KINDS) + " | not reached, no fall | "
                  "invocations (mean) | speed of reached [cm/s] | vs baseline: won / lost | sign test p |",
                  "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: |"]
        data[terrain] = {}
        for v in variants:
            rs = list(by[v].values())
            reached = [r for r in rs if r["reached"]]
            kinds = [sum(1 for r in rs if (r.get("fall_detail") or {}).get("kind") == k) for k in FALL_KINDS]
            other = sum(1 for r in rs if not r["reached"] and not r["falls"])
            inv = sum(r["planner_invocations"] for r in rs) / len(rs)
            speed = sum(r["speed_cm_s"] for r in reached) / len(reached) if reached else float("nan")
            won = sum(1 for k, r in by[v].items() if r["reached"] and not base[k]["reached"])
            lost = sum(1 for k, r in by[v].items() if not r["reached"] and base[k]["reached"])
            p = sign_test_p(won, lost)
            data[terrain][v] = {"crossings": len(rs), "reached": len(reached), "falls_by_kind": dict(zip(FALL_KINDS, kinds)),
                                "not_reached_without_fall": other, "mean_planner_invocations": round(inv, 2),
                                "mean_speed_reached_cm_s": round(speed, 2) if reached else None,
                                "won": won, "lost": lost, "sign_test_p": round(p, 4)}
            vs = "-" if v == BASELINE else f"{won} / {lost}"
            ps = "-" if v == BASELINE else f"{p:.3f}"
            lines.append(f"| {v} | {len(reached)} / {len(rs)} | {' / '.join(map(str, kinds))} | {other} | {inv:.2f} | "
                         f"{speed:.2f} | {vs} | {ps} |")
        lines.append("")
    return "\n".join(lines), data


#: What a crossing's outcome depends on: the library, the planners, the robot and terrain data.
CODE_PATHS = ("stack", "planners", "urdf", "terrains", "pyproject.toml")


def _commit() -> str | None:
    """The version of :data:`CODE_PATHS` (their git object ids), ``+dirty`` when the working tree
    changes any of them (``None`` outside git): a docs or scripts commit keeps it."""
    import subprocess

    try:
        ids = [subprocess.run(["git", "rev-parse", f"HEAD:{path}"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip() for path in CODE_PATHS]
        dirty = subprocess.run(["git", "status", "--porcelain", "--", *CODE_PATHS], cwd=ROOT, capture_output=True,
                               text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    import hashlib

    return hashlib.sha1(" ".join(ids).encode()).hexdigest()[:16] + ("+dirty" if dirty else "")


def _crossing_key(overrides: dict[str, Any], terrain: str, start_y: float, seed: int) -> str:
    """What identifies a crossing across runs: its changes, terrain, start and seed."""
    return json.dumps([overrides, terrain, round(float(start_y), 6), int(seed)], sort_keys=True)


def _job_key(job: tuple) -> str:
    _, overrides, terrain, start_y, seed, _ = job
    return _crossing_key(overrides, terrain, start_y, seed)


def reusable_rows(previous: dict[str, Any], *, commit: str | None, disturbances: str) -> dict[str, dict[str, Any]]:
    """The crossings of an earlier run that can stand for this run's (same clean code version, same
    disturbances), keyed by their changes, terrain, start and seed; renamed to this run's
    variant names where the changes match. Nothing when the code or the disturbances differ."""
    if commit is None or commit.endswith("+dirty") or previous.get("code_version") != commit \
            or previous.get("disturbances") != disturbances:
        return {}
    changes = previous["variants"]
    return {_crossing_key(changes[row["variant"]], row["terrain"], row["start_y"], row["seed"]): row
            for row in previous["crossings"]}


def main(argv: list[str] | None = None) -> int:
    from stack.dog.disturbances import DISTURBANCE_CHOICES

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", nargs="+", action="append", default=[], metavar=("NAME", "PATH=VALUE"),
                        help="a named variant and its changes (repeatable)")
    parser.add_argument("--terrains", nargs="+", default=["modular_rocks"], choices=sorted(GOALS_X))
    parser.add_argument("--start-y", nargs="+", type=float, default=list(START_Y))
    parser.add_argument("--seeds", nargs="+", type=int, default=list(range(10)))
    parser.add_argument("--disturbances", choices=DISTURBANCE_CHOICES, default="standard",
                        help="the walking disturbances (docs/walking.md; default: standard)")
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "walk_variants")
    parser.add_argument("--reuse", type=Path, default=None, metavar="JSON",
                        help="take the crossings an earlier walk_variants.json ran with the same changes and "
                             "disturbances, on the same code (stack, planners, urdf, terrains), instead of running "
                             "them again")
    args = parser.parse_args(argv)
    if args.workers < 1 or any(s < 0 for s in args.seeds):
        print("error: --workers must be >= 1 and seeds >= 0", file=sys.stderr)
        return 2
    variants: dict[str, dict[str, Any]] = {BASELINE: {}}
    for spec in args.variant:
        name, changes = spec[0], spec[1:]
        if name in variants or "=" in name:
            print(f"error: --variant {name}: the name must be new and come before its PATH=VALUE changes", file=sys.stderr)
            return 2
        try:
            variants[name] = parse_changes(changes, disturbances=args.disturbances)
        except VariantError as exc:
            print(f"error: --variant {name}: {exc}", file=sys.stderr)
            return 2
    commit = _commit()
    reused = {}
    if args.reuse is not None:
        try:
            reused = reusable_rows(json.loads(args.reuse.read_text()), commit=commit, disturbances=args.disturbances)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            print(f"error: --reuse {args.reuse}: not a walk_variants.json of this code ({exc})", file=sys.stderr)
            return 2
    jobs = [(v, ov, t, y, s, args.disturbances) for t in args.terrains for s in args.seeds for y in args.start_y
            for v, ov in variants.items()]
    t0 = time.perf_counter()
    rows = [{**reused[_job_key(j)], "variant": j[0]} for j in jobs if _job_key(j) in reused]
    jobs = [j for j in jobs if _job_key(j) not in reused]
    if args.reuse is not None:
        print(f"reused {len(rows)} crossings from {args.reuse}, running {len(jobs)}", flush=True)
    pool = None if args.workers == 1 or len(jobs) == 1 else ProcessPoolExecutor(max_workers=args.workers)
    try:
        for r in (pool.map(_one, jobs) if pool is not None else map(_one, jobs)):
            rows.append(r)
            print(f"{r['variant']:>12s} {r['terrain']:16s} y={r['start_y']:.3f} seed {r['seed']}: {r['status']:10s} "
                  f"{r['planner_invocations']} plans"
                  + (f", {r['speed_cm_s']:.1f} cm/s" if r["status"] == "reached" else ""), flush=True)
    finally:
        if pool is not None:
            pool.shutdown()
    text, data = summarise(rows, list(variants))
    header = (f"# Walking variants\n\n`{' '.join(['scripts/exp_walk_variants.py', *(argv if argv is not None else sys.argv[1:])])}`, "
              f"{time.strftime('%Y-%m-%d')}, {time.perf_counter() - t0:.0f} s wall, disturbances {args.disturbances}.\n\n"
              + "".join(f"- `{v}`: " + (", ".join(f"`{p}={json.dumps(x)}`" for p, x in ov.items()) or "the defaults") + "\n"
                        for v, ov in variants.items()) + "\n")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "walk_variants.md").write_text(header + text)
    (args.out / "walk_variants.json").write_text(json.dumps({"code_version": commit, "disturbances": args.disturbances,
                                                             "variants": variants, "summary": data, "crossings": rows},
                                                            indent=1) + "\n")
    print(header + text)
    print(f"wrote {args.out / 'walk_variants.md'} and {args.out / 'walk_variants.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
