"""Entry point of the ``stack`` console script and ``python -m stack``.

Subcommands are grouped per domain: ``stack maze ...`` now; ``stack dog ...`` and
``stack terrain ...`` join later. Exit codes: 0 success, 2 bad input (one line on stderr, no
traceback), 3 no solution.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from stack.errors import StackError

__all__ = ["main", "build_parser", "CliUsageError"]


class CliUsageError(Exception):
    """A malformed command line (argparse), reported in one line with exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit code 2, no usage dump
        raise CliUsageError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="stack", description="Policies from libraries of stored behaviours (Stolle 2008).")
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    domains = parser.add_subparsers(dest="domain", metavar="DOMAIN", parser_class=_Parser)
    from stack.cli import maze as maze_cli

    maze_cli.register(domains)
    from stack.cli import terrain as terrain_cli  # `stack terrain ...` (stack/cli/terrain.py)
    terrain_cli.register(domains)
    from stack.cli import dog as dog_cli  # `stack dog ...` (stack/cli/dog.py)
    dog_cli.register(domains)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit code."""
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.version:
            from stack import __version__

            print(__version__)
            return 0
        handler = getattr(args, "handler", None)
        if handler is None:
            parser.print_help(sys.stderr)
            return 2
        return int(handler(args) or 0)
    except CliUsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except StackError as exc:
        print(f"error: {exc.one_line()}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
