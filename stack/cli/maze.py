"""``stack maze ...``: check, show, simulate, generate and pool (thesis §1.2.1, §2.4).

Every command that writes or reads a trajectory does so behind ``--trace FILE``
(the ``stack-trace/1`` ``.npz`` format of :mod:`stack.maze.trace`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from stack.cli._args import integer, number
from stack.errors import InvalidInputError
from stack.maze.defaults import DEFAULT_NOISE_SCALE as DEFAULT_LEARN_NOISE

__all__ = ["register", "resolve_maze"]


# ----------------------------------------------------------------------------- helpers
def _finite_float(name: str):
    return number(name)


def _positive_float(name: str):
    return number(name, low=0.0, low_open=True)


def _nonnegative_float(name: str):
    return number(name, low=0.0)


def _count(name: str, minimum: int = 0):
    return integer(name, minimum)


def resolve_maze(text: str):
    """Load a maze from a file path, or from a registered layout name such as ``maze_a``."""
    from stack.maze.layout import load_maze

    path = Path(text)
    if not path.exists() and path.suffix == "" and "/" not in text:
        from stack.maze import registry

        if text in registry.registered_mazes():
            return registry.load_registered(text)
    return load_maze(path)


def _emit_json(obj: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps(obj, sort_keys=False) + "\n")


# ----------------------------------------------------------------------------- commands
def _cmd_check(args: argparse.Namespace) -> int:
    maze = resolve_maze(args.file)
    print(f"ok: {maze.name} ({len(maze.walls)} walls, {len(maze.holes)} holes)")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    from stack.maze.trace import load_trace

    maze = resolve_maze(args.file)
    trace = load_trace(args.trace) if args.trace else None
    if trace is not None and trace.maze_hash and trace.maze_hash != maze.content_hash():
        raise InvalidInputError(
            "--trace", f"was recorded on maze {trace.maze_name!r}, not on {maze.name!r}", str(args.trace)
        )
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise InvalidInputError("--out", "must be a .png file", str(out))
    from stack.maze.figures import save_maze_figure

    save_maze_figure(maze, out, trace=trace)
    print(f"wrote {out}")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from stack.maze.rollout import constant_force_policy, run_episode
    from stack.maze.trace import save_trace

    maze = resolve_maze(args.file)
    force = np.array(args.force, dtype=np.float64)
    plant = _make_plant(maze, plant=args.plant, noise=args.noise, seed=args.seed, gui=args.gui)
    try:
        trace = run_episode(plant, constant_force_policy(force), max_time_s=args.seconds)
    finally:
        plant.close()
    if args.trace:
        save_trace(trace, args.trace)
    result = {
        "maze": maze.name,
        "plant": args.plant,
        "force_n": [float(force[0]), float(force[1])],
        "outcome": trace.outcome,
        "t": float(trace.t[-1]),
        "state": [float(v) for v in trace.states[-1]],
        "bounces": int(trace.bounces),
        "steps": int(trace.actions.shape[0]),
    }
    if args.trace:
        result["trace"] = str(args.trace)
    if args.json:
        _emit_json(result)
    else:
        x, y, dx, dy = result["state"]
        print(
            f"{result['outcome']} at t = {result['t']:.3f} s: position ({x * 1000:.1f}, {y * 1000:.1f}) mm, "
            f"velocity ({dx * 1000:.1f}, {dy * 1000:.1f}) mm/s, {result['bounces']} bounces"
        )
    return 0


def _make_plant(maze, *, plant: str, noise: float, seed: int, gui: bool):
    if plant == "model":
        if gui:
            raise InvalidInputError("--gui", "only applies to --plant pybullet")
        from stack.maze.model_plant import ModelPlant, ModelPlantConfig
        from stack.maze.physics import MazePhysicsConfig

        return ModelPlant(
            maze, ModelPlantConfig(physics=MazePhysicsConfig(noise_scale=noise), seed=seed)
        )
    from stack.maze.pybullet_plant import PyBulletMazePlant, PyBulletPlantConfig

    return PyBulletMazePlant(maze, PyBulletPlantConfig(seed=seed, gui=gui, force_noise_scale=noise))


def _cmd_generate(args: argparse.Namespace) -> int:
    from stack.maze.generator import GeneratorConfig, generate_maze
    from stack.maze.layout import save_maze

    config = GeneratorConfig(seed=args.seed, difficulty=args.difficulty)
    name = args.name or f"generated_{args.difficulty}_{args.seed}"
    maze = generate_maze(config, name=name)
    out = Path(args.out)
    save_maze(maze, out)
    print(f"wrote {out}: {maze.name} ({len(maze.walls)} walls, {len(maze.holes)} holes)")
    return 0


def _cmd_pool(args: argparse.Namespace) -> int:
    from stack.maze.generator import generate_pool

    paths = generate_pool(
        train=args.train,
        test=args.test,
        seed=args.seed,
        out_dir=Path(args.out),
        difficulty=args.difficulty,
        overwrite=args.overwrite,
    )
    print(f"wrote {len(paths)} mazes to {args.out} ({args.train} train, {args.test} test)")
    return 0


def make_planner(maze, *, planner: str, use_multiplier: bool = True):
    """The planner named on the command line, configured for ``maze``."""
    if planner == "astar":
        from planners.astar import AStarConfig
        from stack.maze.planning import MazeAStarConfig, maze_astar

        return maze_astar(maze, MazeAStarConfig(search=AStarConfig(use_multiplier=use_multiplier)))
    if not use_multiplier:
        raise InvalidInputError("--no-multiplier", "only applies to --planner astar")
    from planners.ompl_wrapper import TUNED_CONFIGS, OmplPlanner

    return OmplPlanner(TUNED_CONFIGS[planner])


def _cmd_plan(args: argparse.Namespace) -> int:
    from stack.maze.planning import maze_problem
    from stack.maze.trace import Trace, save_trace

    maze = resolve_maze(args.file)
    planner = make_planner(maze, planner=args.planner, use_multiplier=not args.no_multiplier)
    problem = maze_problem(maze)
    result = planner.plan(problem, budget=args.budget, time_limit_s=args.time_limit, seed=args.seed)
    out = {
        "maze": maze.name,
        "planner": args.planner,
        "found": bool(result.found),
        "duration_s": float(result.duration_s) if result.found else None,
        "plan_time_s": float(result.plan_time_s),
        "expansions": int(result.expansions),
        "states": int(result.states.shape[0]),
        "stop_reason": result.stop_reason,
        "budget": int(args.budget),
        "seed": int(args.seed),
    }
    if args.trace and result.found:
        save_trace(
            Trace(t=result.times, states=result.states, actions=result.actions, outcome="goal",
                  maze_name=maze.name, maze_hash=maze.content_hash()),
            args.trace,
        )
        out["trace"] = str(args.trace)
    if args.json:
        _emit_json(out)
    elif result.found:
        print(f"found a {out['duration_s']:.2f} s trajectory ({out['states']} states) with {args.planner} in "
              f"{out['plan_time_s']:.2f} s, {out['expansions']} expansions")
    else:
        print(f"no solution with {args.planner}: {result.stop_reason} after {out['expansions']} expansions, "
              f"{out['plan_time_s']:.2f} s", file=sys.stderr)
    return 0 if result.found else 3




def _cmd_learn(args: argparse.Namespace) -> int:
    from stack.library.policy import TrajectoryLibrary
    from dataclasses import replace

    from stack.maze.learning import LibraryLearner
    from stack.maze.library_store import StoreSink, load_library, open_maze_store

    from stack.maze.experiment import learning_components

    maze = resolve_maze(args.file)
    planner, config = learning_components(maze, policy=args.policy)
    if args.planner != "astar":
        planner = make_planner(maze, planner=args.planner)
    store = None
    sink = None
    library = TrajectoryLibrary()
    if args.library:
        store = open_maze_store(args.library, maze)
        library, ids = load_library(store)
        sink = StoreSink(store, ids)
    if args.noise is None:
        args.noise = DEFAULT_LEARN_NOISE if args.plant == "model" else 0.0
    # Continuing a library draws fresh randomness: the seed is combined with the library's size.
    seed = int(np.random.SeedSequence([args.seed, library.n_trajectories]).generate_state(1)[0])
    plant = _make_plant(maze, plant=args.plant, noise=args.noise, seed=seed, gui=False)
    try:
        if args.model_update:
            from stack.maze.hardware_learning import make_model_update_learner

            if store is None:
                raise InvalidInputError("--model-update", "needs --library (the observed triplets are stored there)")
            learner = make_model_update_learner(maze, plant, seed=seed, store=store, library=library, sink=sink,
                                                planner=planner, learning_config=replace(config, seed=seed))
        else:
            learner = LibraryLearner(maze, plant, planner, library, replace(config, seed=seed), sink=sink)
        records = []
        progress = _progress(args.runs, enabled=not args.json)
        for _ in range(args.runs):
            records.append(learner.run())
            progress.update(1)
        progress.close()
    finally:
        plant.close()
        if store is not None:
            store.close()
    successes = [int(r.success) for r in records]
    out = {
        "maze": maze.name,
        "planner": args.planner,
        "plant": args.plant,
        "noise": args.noise,
        "runs": args.runs,
        "successes": successes,
        "library_pairs": int(library.n_pairs),
        "trajectories": int(library.n_trajectories),
        "plan_time_s": float(learner.plan_time_s),
        "plans": int(learner.plans_attempted),
        "outcomes": [r.outcome for r in records],
        "model_update": bool(args.model_update),
        "policy": args.policy,
    }
    if args.library:
        out["library"] = str(args.library)
    if args.json:
        _emit_json(out)
    else:
        per10 = [sum(successes[i : i + 10]) for i in range(0, len(successes), 10)]
        print(f"{maze.name}: {sum(successes)}/{len(successes)} successes; per 10 starts: {per10}")
        print(f"library: {out['trajectories']} trajectories, {out['library_pairs']} state-action pairs; "
              f"planning {out['plan_time_s']:.1f} s over {out['plans']} plans")
    return 0


def _progress(total: int, *, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, unit="run", disable=not enabled or not sys.stderr.isatty(), leave=False)


def _cmd_library_info(args: argparse.Namespace) -> int:
    from stack.store import format_info, library_info

    info = library_info(args.library)
    if args.json:
        _emit_json(info)
    else:
        print(format_info(info))
    return 0


# ----------------------------------------------------------------------------- parser
def register(domains: argparse._SubParsersAction) -> None:
    maze = domains.add_parser("maze", help="the marble maze (thesis §1.2.1)")
    commands = maze.add_subparsers(dest="command", metavar="COMMAND", parser_class=type(maze))
    maze.set_defaults(handler=lambda args: (maze.print_help(sys.stderr), 2)[1])

    p = commands.add_parser("check", help="validate a stack-maze/1 file")
    p.add_argument("file", help="maze file (or a registered name such as maze_a)")
    p.set_defaults(handler=_cmd_check)

    p = commands.add_parser("show", help="draw a maze (and optionally a trace) to a PNG")
    p.add_argument("file", help="maze file (or a registered name)")
    p.add_argument("--out", required=True, help="output .png")
    p.add_argument("--trace", help="a stack-trace/1 .npz to draw (positions and action arrows)")
    p.set_defaults(handler=_cmd_show)

    p = commands.add_parser("simulate", help="hold a constant force and report the outcome")
    p.add_argument("file", help="maze file (or a registered name)")
    p.add_argument("--force", nargs=2, type=_finite_float("--force"), required=True, metavar=("FX", "FY"),
                   help="force [N] held throughout")
    p.add_argument("--seconds", type=_positive_float("--seconds"), required=True, help="time limit [s]")
    p.add_argument("--plant", choices=("model", "pybullet"), default="model")
    p.add_argument("--noise", type=_nonnegative_float("--noise"), default=0.0,
                   help="force-noise scale [N per m/s of speed] (default 0)")
    p.add_argument("--seed", type=_count("--seed"), default=0)
    p.add_argument("--trace", help="write the roll-out as a stack-trace/1 .npz")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--gui", action="store_true", help="PyBullet GUI (with --plant pybullet)")
    p.set_defaults(handler=_cmd_simulate)

    p = commands.add_parser("plan", help="plan a trajectory from the start to the goal (thesis §3.3.1)")
    p.add_argument("file", help="maze file (or a registered name)")
    p.add_argument("--planner", choices=("astar", "rrt", "est", "kpiece"), default="astar")
    p.add_argument("--no-multiplier", action="store_true", help="A* without the action multiplier")
    p.add_argument("--budget", type=_count("--budget", 1), default=200_000,
                   help="work budget: A* node expansions / OMPL iterations (default 200000)")
    p.add_argument("--time-limit", type=_positive_float("--time-limit"), default=60.0,
                   help="wall-clock safety limit [s] (default 60)")
    p.add_argument("--seed", type=_count("--seed"), default=0)
    p.add_argument("--trace", help="write the plan as a stack-trace/1 .npz")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(handler=_cmd_plan)

    p = commands.add_parser("learn", help="grow a trajectory library over N starts (thesis §3.3)")
    p.add_argument("file", help="maze file (or a registered name)")
    p.add_argument("--runs", type=_count("--runs", 1), required=True)
    p.add_argument("--planner", choices=("astar", "rrt", "est", "kpiece"), default="astar")
    p.add_argument("--plant", choices=("model", "pybullet"), default="model")
    p.add_argument("--noise", type=_nonnegative_float("--noise"), default=None,
                   help=f"force-noise scale [N per m/s] (default {DEFAULT_LEARN_NOISE}, the fig. 3.4 level, on the "
                        "model plant; 0 on the PyBullet plant, which has its own fixed camera and servo gaps)")
    p.add_argument("--seed", type=_count("--seed"), default=0)
    p.add_argument("--library", help="SQLite library file: created, or continued when it exists")
    p.add_argument("--model-update", action="store_true",
                   help="learn a model correction from observed triplets and plan on it (§3.3.2; docs/model_update.md)")
    p.add_argument("--policy", choices=("feedback", "nearest"), default="feedback",
                   help="feedback: nearest stored action plus its local LQR correction (default); nearest: the "
                        "thesis' plain nearest-neighbour action (docs/library_policy.md)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(handler=_cmd_learn)

    library = commands.add_parser("library", help="stored trajectory libraries")
    library_commands = library.add_subparsers(dest="library_command", metavar="COMMAND", parser_class=type(maze))
    library.set_defaults(handler=lambda args: (library.print_help(sys.stderr), 2)[1])
    p = library_commands.add_parser("info", help="summarise a library file")
    p.add_argument("library", help="library file")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=_cmd_library_info)

    p = commands.add_parser("generate", help="a random maze with a reachable goal (thesis §2.4)")
    p.add_argument("--seed", type=_count("--seed"), required=True)
    p.add_argument("--out", required=True, help="output maze file (.json)")
    p.add_argument("--difficulty", choices=("easy", "medium", "hard"), default="medium")
    p.add_argument("--name", help="maze name (default generated_<difficulty>_<seed>)")
    p.set_defaults(handler=_cmd_generate)

    p = commands.add_parser("pool", help="training and test pools of random mazes (thesis §2.4)")
    p.add_argument("--train", type=_count("--train"), default=30)
    p.add_argument("--test", type=_count("--test"), default=10)
    p.add_argument("--seed", type=_count("--seed"), required=True)
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--difficulty", choices=("easy", "medium", "hard"), default="medium")
    p.add_argument("--overwrite", action="store_true", help="replace an existing pool in --out")
    p.set_defaults(handler=_cmd_pool)

    from stack.cli import maze_dp  # `stack maze dp` (thesis ch. 2; stack/cli/maze_dp.py)

    maze_dp.register(commands)
