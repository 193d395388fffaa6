"""``stack terrain ...``: build, show and check terrains (thesis §1.2.2; ``docs/terrain.md``).

Inputs are a ``stack-terrain/1`` spec (``.json``), a heightmap (``.npz``) or a registered terrain
name (``terrains/boards/<name>.json``, e.g. ``modular_rocks``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from stack.errors import InvalidInputError

__all__ = ["register", "resolve_terrain"]


def resolve_terrain(text: str):
    """``(heightmap, spec or None)`` from a spec file, a heightmap ``.npz`` or a registered name.

    A file is read as a heightmap when it ends in ``.npz`` or starts like a zip archive, as a spec
    otherwise.
    """
    from stack.terrain.heightmap import load_heightmap
    from stack.terrain.spec import build_heightmap, load_terrain_spec

    path = Path(text)
    if not path.exists() and path.suffix == "" and "/" not in text:
        from stack.terrain import registry

        spec = registry.load_registered(text)  # unknown names: an error listing the known ones
        return build_heightmap(spec), spec
    if path.suffix.lower() == ".npz" or _looks_like_zip(path):
        return load_heightmap(path), None
    spec = load_terrain_spec(path)
    return build_heightmap(spec), spec


def _looks_like_zip(path: Path) -> bool:
    try:
        with open(path, "rb") as handle:
            return handle.read(4) == b"PK\x03\x04"
    except OSError:
        return False


def _cmd_build(args: argparse.Namespace) -> int:
    from stack.terrain.heightmap import save_heightmap

    out = Path(args.out)
    if out.suffix.lower() != ".npz":
        raise InvalidInputError("--out", "must be a .npz file", str(out))
    heightmap, spec = resolve_terrain(args.spec)
    if spec is None:
        raise InvalidInputError("SPEC", "must be a stack-terrain/1 spec (.json) or a registered name, not a heightmap",
                                args.spec)
    save_heightmap(heightmap, out)
    print(f"wrote {out}: {heightmap.summary()}")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise InvalidInputError("--out", "must be a .png file", str(out))
    heightmap, spec = resolve_terrain(args.file)
    from stack.terrain.figures import save_heightmap_figure

    save_heightmap_figure(heightmap, out, spec=spec)
    print(f"wrote {out}")
    return 0


def _cmd_check(args: argparse.Namespace) -> int:
    heightmap, spec = resolve_terrain(args.file)
    if spec is not None:
        print(f"ok: {spec.summary()}; heights {heightmap.min_height_m:.4f} .. {heightmap.max_height_m:.4f} m")
    else:
        print(f"ok: {heightmap.summary()}")
    return 0


def _cmd_list(args: argparse.Namespace) -> int:
    from stack.terrain import registry

    for name in registry.registered_terrains():
        spec = registry.load_registered(name)
        print(f"{name}: {spec.description or spec.summary()}")
    return 0


def register(domains: argparse._SubParsersAction) -> None:
    terrain = domains.add_parser("terrain", help="quadruped terrains: boards and heightmaps (thesis §1.2.2)")
    commands = terrain.add_subparsers(dest="command", metavar="COMMAND", parser_class=type(terrain))
    terrain.set_defaults(handler=lambda args: (terrain.print_help(sys.stderr), 2)[1])

    p = commands.add_parser("build", help="rasterise a stack-terrain/1 spec into a heightmap .npz")
    p.add_argument("spec", help="spec file (.json) or a registered terrain name")
    p.add_argument("--out", required=True, help="output heightmap (.npz)")
    p.set_defaults(handler=_cmd_build)

    p = commands.add_parser("show", help="top-down height picture with a colour bar (PNG)")
    p.add_argument("file", help="spec (.json), heightmap (.npz) or a registered terrain name")
    p.add_argument("--out", required=True, help="output .png")
    p.set_defaults(handler=_cmd_show)

    p = commands.add_parser("check", help="validate a spec (.json) or a heightmap (.npz)")
    p.add_argument("file", help="spec (.json), heightmap (.npz) or a registered terrain name")
    p.set_defaults(handler=_cmd_check)

    p = commands.add_parser("list", help="the registered terrains (terrains/boards/)")
    p.set_defaults(handler=_cmd_list)
