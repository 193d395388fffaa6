"""``stack maze dp MAZE``: the §2.4 computation measurement of value iteration or of transfer
(thesis ch. 2; docs/dp_transfer.md).

``--method vi`` runs value iteration from zeros under the protocol (200 sweeps, a greedy trial,
then 50 sweeps and a trial up to 1000 sweeps); ``--method transfer`` solves the ``--train`` mazes
by value iteration (1000 sweeps, cached under ``--cache``), fills the intermediate policy with
them, queries it for an initial policy of MAZE (cached too) and runs generalized policy iteration
from it under the same protocol. Exit codes: 0 solved, 3 not solved within the budget (the JSON
object is still printed, with ``solved: false``), 2 bad arguments or files.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from stack.cli._args import integer, number, seed
from stack.errors import InvalidInputError

__all__ = ["register"]


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--full-update-fraction must be a number, got {text!r}") from None
    if not (math.isfinite(value) and 0.0 < value <= 1.0):
        raise argparse.ArgumentTypeError(f"--full-update-fraction must be in (0, 1], got {text!r}")
    return value


def _positive(name: str):
    return number(name, low=0.0, low_open=True)


_seed = seed
_sweeps = integer("sweeps", 1)


def _grid_config(args: argparse.Namespace):
    from stack.maze.dp import DPGridConfig
    from stack.maze.transfer_experiment import COARSE_GRID

    base = COARSE_GRID if args.grid == "coarse" else DPGridConfig()
    kw = {}
    if args.position_resolution is not None:
        kw["position_resolution_m"] = args.position_resolution
    if args.velocity_resolution is not None:
        kw["velocity_resolution_m_s"] = args.velocity_resolution
    return DPGridConfig(position_resolution_m=kw.get("position_resolution_m", base.position_resolution_m),
                        velocity_resolution_m_s=kw.get("velocity_resolution_m_s", base.velocity_resolution_m_s),
                        velocity_range_m_s=base.velocity_range_m_s)


def _cmd_dp(args: argparse.Namespace) -> int:
    from stack.cli.maze import _emit_json, resolve_maze

    if args.method == "transfer" and not args.train:
        raise InvalidInputError("--train", "--method transfer needs at least one training maze")
    if args.method == "vi" and args.train:
        raise InvalidInputError("--train", "only applies to --method transfer")
    maze = resolve_maze(args.maze)
    train = [resolve_maze(t) for t in (args.train or [])]
    # The DP stack (numba kernels, scipy) only once the inputs are known to be good.
    from stack.maze.dp import MazeDPConfig, build_maze_dp
    from stack.maze.dp_protocol import ProtocolConfig
    from stack.maze.transfer_experiment import measure, solve_training_set, transferred_policy

    dp_config = MazeDPConfig(grid=_grid_config(args), n_actions=args.actions)
    protocol = ProtocolConfig(full_backup_fraction=args.full_update_fraction, seed=args.seed, gpi_trial=args.trial,
                              max_sweeps=args.max_sweeps, initial_sweeps=min(200, args.max_sweeps))
    cache = None if args.no_cache else Path(args.cache)
    t0 = time.perf_counter()
    dp = build_maze_dp(maze, dp_config)
    out: dict = {"maze": maze.name, "method": args.method, "n_states": dp.n_states, "n_actions": dp.n_actions}
    if args.method == "transfer":
        solutions = solve_training_set(train, dp_config, cache_dir=cache, sweeps=args.train_sweeps)
        policy, info = transferred_policy(maze, dp, train, features=args.features, solutions=solutions,
                                          cache_dir=None if cache is None else cache / "policies",
                                          sweeps=args.train_sweeps)
        result = measure(dp, "transfer", protocol=protocol, initial_policy=policy)
        out.update({
            "train": [m.name for m in train],
            "features": args.features,
            "full_update_fraction": args.full_update_fraction,
            "seed": args.seed,
            "trial": args.trial,
            "train_sweeps": args.train_sweeps,
            "training_solved": [s.solved for s in solutions],
            "training_from_cache": [s.from_cache for s in solutions],
            "initial_policy": info,
        })
    else:
        result = measure(dp, "vi", protocol=protocol)
    s = result.summary()
    out.update({
        "solved": s["solved"],
        "backups_to_solve": s["backups_to_solve"],
        "sweeps_to_solve": s["sweeps_to_solve"],
        "trial_reward": s["trial_reward"],
        "trial_outcome": s["trial_outcome"],
        "trial_steps": s["trial_steps"],
        "total_backups": s["total_backups"],
        "total_sweeps": s["total_sweeps"],
        "curve": s["curve"],
        "wall_time_s": round(time.perf_counter() - t0, 3),
    })
    if "gpi_stats" in s:
        out["gpi_stats"] = s["gpi_stats"]
    if args.json:
        _emit_json(out)
    elif out["solved"]:
        print(f"{maze.name}: {args.method} solved after {out['sweeps_to_solve']} sweeps, "
              f"{out['backups_to_solve']:,} backups; trial reward {out['trial_reward']:g} ({out['trial_outcome']}, "
              f"{out['trial_steps']} steps)")
    else:
        print(f"{maze.name}: {args.method} not solved within {out['total_sweeps']} sweeps "
              f"({out['total_backups']:,} backups); last trial {out['trial_outcome']}, reward {out['trial_reward']:g}",
              file=sys.stderr)
    return 0 if out["solved"] else 3


def register(commands: argparse._SubParsersAction) -> None:
    """Add ``dp`` to the ``stack maze`` subcommands."""
    p = commands.add_parser("dp", help="value iteration or transfer under the §2.4 protocol (thesis ch. 2)")
    p.add_argument("maze", help="maze file (or a registered name such as maze_a)")
    p.add_argument("--method", choices=("vi", "transfer"), default="vi",
                   help="vi: value iteration from zeros; transfer: GPI from a policy transferred from --train")
    p.add_argument("--train", nargs="+", metavar="MAZE_FILE", help="training mazes (files or registered names)")
    p.add_argument("--features", choices=("velocity", "quadrant"), default="velocity",
                   help="local state description (§2.3.1 velocity-aligned, §2.5 goal-aligned quadrants)")
    p.add_argument("--actions", type=int, choices=(9, 25), default=9, help="discrete actions (§2.3: 9; §2.5: 25)")
    p.add_argument("--full-update-fraction", type=_fraction, default=0.005, metavar="F",
                   help="GPI: fraction of states given a full backup per sweep, in (0, 1] (default 0.005)")
    p.add_argument("--seed", type=_seed, default=0, help="GPI: seed of the full-backup state draws")
    p.add_argument("--trial", choices=("values", "policy"), default="values",
                   help="GPI trials: greedy on the values (thesis §2.4, default) or GPI's current policy")
    p.add_argument("--grid", choices=("full", "coarse"), default="full",
                   help="full: 3 mm, 12.5 mm/s (thesis); coarse: 6 mm, 25 mm/s (tests, quick looks)")
    p.add_argument("--position-resolution", type=_positive("--position-resolution"), metavar="M",
                   help="override the grid's position resolution [m]")
    p.add_argument("--velocity-resolution", type=_positive("--velocity-resolution"), metavar="M_S",
                   help="override the grid's velocity resolution [m/s]")
    p.add_argument("--max-sweeps", type=_sweeps, default=1000, metavar="K",
                   help="sweep budget (thesis: 1000)")
    p.add_argument("--train-sweeps", type=_sweeps, default=1000, metavar="K",
                   help="value-iteration sweeps that solve each training maze (default 1000)")
    p.add_argument("--cache", default="results/dp_cache",
                   help="cache of solved training mazes and initial policies (default results/dp_cache)")
    p.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(handler=_cmd_dp)
