"""The ``stack-terrain/1`` spec: LittleDog-style terrain boards composed into a heightmap.

The LittleDog programme's terrains were assembled from boards about 0.61 x 0.61 m (2 ft) laid in a
row (thesis §1.2.2, figs. 3.8, 4.7, 4.14): flat boards, modular rocks, truncated rocks, slopes, and
for chapter 4 a large gap and a tall barrier. A spec lists boards with a pose (centre position,
yaw), a size, an elevation, a seed and type parameters; :func:`build_heightmap` rasterises them,
deterministically from the seeds, into a :class:`~stack.terrain.heightmap.Heightmap`. Format and
defaults: ``docs/terrain.md``.

Board frame: ``u`` along the board's yawed x axis, ``v`` along its y axis, origin at the board centre;
the board covers ``|u| <= size[0]/2, |v| <= size[1]/2``. A board's surface height is
``elevation + relief(u, v)``. Boards are painted in list order (later boards overwrite earlier ones
where they overlap); cells no board covers get the spec's ``floor`` height.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from stack._files import write_text_atomic
from stack._jsondoc import DocumentContext, canonical_sha256, json_type, read_json_file
from stack.terrain.heightmap import MAX_CELLS, Heightmap, TerrainFormatError

__all__ = [
    "FORMAT_TAG",
    "BOARD_SIZE_M",
    "DEFAULT_RESOLUTION_M",
    "MAX_RELIEF_M",
    "MAX_ELEVATION_M",
    "MAX_DEPTH_M",
    "BOARD_TYPES",
    "FlatParams",
    "RocksParams",
    "TruncatedRocksParams",
    "SlopeParams",
    "StepParams",
    "GapParams",
    "BarrierParams",
    "BoardSpec",
    "TerrainSpec",
    "parse_terrain_spec",
    "load_terrain_spec",
    "save_terrain_spec",
    "build_heightmap",
    "board_cells",
    "terrain_spec_to_dict",
    "board_relief",
    "rock_field",
]

FORMAT_TAG = "stack-terrain/1"
#: LittleDog board edge: 2 ft [m].
BOARD_SIZE_M = 0.61
#: Default heightmap cell [m] (a 0.61 m board is 123 x 123 samples).
DEFAULT_RESOLUTION_M = 0.005
#: Largest feature height above a board's surface (rocks, steps, slopes, barriers) [m]. The
#: LittleDog programme's target obstacle was 10.7 cm; the registered terrains stay below that.
MAX_RELIEF_M = 0.12
#: Largest |elevation| of a board and |floor| [m] (raised parts, §4.5.2).
MAX_ELEVATION_M = 0.15
#: Deepest trench or pit below a board's surface (gaps, §4.5.2) [m].
MAX_DEPTH_M = 0.25
#: Resolution limits [m].
MIN_RESOLUTION_M = 0.001
MAX_RESOLUTION_M = 0.05
#: Largest board edge [m].
MAX_BOARD_EDGE_M = 5.0


def _p(json_key: str, kind: str, default: Any, doc: str, **limits: Any) -> Any:
    """A documented parameter: ``kind`` is number | range | pair | choice."""
    return field(default=default, metadata={"json": json_key, "kind": kind, "doc": doc, **limits})


# --------------------------------------------------------------------------- parameters
@dataclass(frozen=True, kw_only=True)
class FlatParams:
    """A flat board: its surface is at its elevation."""


@dataclass(frozen=True, kw_only=True)
class RocksParams:
    """Modular rocks (thesis §3.4.3, table 3.1a): rounded rocks on a jittered grid.

    Each rock is an elliptic cap ``height * (1 - q)^exponent`` with ``q`` the squared elliptic
    radius (0 at the centre, 1 at the rim); overlapping rocks take the maximum. Rock centres keep
    their footprint inside the board. Everything random comes from the board's seed.
    """

    spacing_m: float = _p("spacing", "number", 0.055, "mean distance between rock centres [m]", gt=0.005, le=1.0)
    radius_m: tuple[float, float] = _p("radius", "range", (0.025, 0.04), "rock footprint radius range [m]", gt=0.0, le=0.3)
    height_m: tuple[float, float] = _p("height", "range", (0.02, 0.07), "rock height range [m]", gt=0.0, le=MAX_RELIEF_M)
    aspect: tuple[float, float] = _p("aspect", "range", (0.7, 1.0), "minor / major axis ratio range", gt=0.0, le=1.0)
    jitter: float = _p("jitter", "number", 0.5, "centre jitter as a fraction of the spacing", ge=0.0, le=1.0)
    exponent: float = _p("exponent", "number", 0.6, "cap profile exponent (0.5 ellipsoid, 1 paraboloid)", ge=0.1, le=3.0)


@dataclass(frozen=True, kw_only=True)
class TruncatedRocksParams(RocksParams):
    """Truncated rocks (thesis table 3.1b): modular rocks with their tops cut flat at ``cap``."""

    height_m: tuple[float, float] = _p("height", "range", (0.03, 0.08), "rock height range before the cut [m]", gt=0.0, le=MAX_RELIEF_M)
    cap_m: float = _p("cap", "number", 0.045, "height of the flat cut [m]", gt=0.0, le=MAX_RELIEF_M)


@dataclass(frozen=True, kw_only=True)
class SlopeParams:
    """Slopes (thesis table 3.1c): a plane or a ridge / valley across the board.

    ``ramp``: ``rise * (u / size_u + 1/2)``, from 0 at the board's -u edge to ``rise`` at +u.
    ``ridge``: ``rise * (1 - |2 u / size_u|)``, apex at the centre line. ``valley``: ``rise * |2 u / size_u|``.
    Plus ``cross_rise * (v / size_v + 1/2)`` across the board.
    """

    rise_m: float = _p("rise", "number", 0.06, "height gained along u [m] (negative: down)", ge=-MAX_RELIEF_M, le=MAX_RELIEF_M)
    cross_rise_m: float = _p("cross_rise", "number", 0.0, "height gained along v [m]", ge=-MAX_RELIEF_M, le=MAX_RELIEF_M)
    shape: str = _p("shape", "choice", "ramp", "ramp | ridge | valley", choices=("ramp", "ridge", "valley"))


@dataclass(frozen=True, kw_only=True)
class StepParams:
    """A step / mesa: a raised (or, with a negative height, sunken) rectangle on the board."""

    height_m: float = _p("height", "number", 0.05, "top above the board surface [m] (negative: a pit)", ge=-MAX_DEPTH_M, le=MAX_RELIEF_M)
    top_size_m: tuple[float, float] = _p("top_size", "pair", (0.3, 0.3), "top rectangle (u, v) [m]", gt=0.0, le=MAX_BOARD_EDGE_M)
    offset_m: tuple[float, float] = _p("offset", "pair", (0.0, 0.0), "top centre in the board frame (u, v) [m]", ge=-MAX_BOARD_EDGE_M, le=MAX_BOARD_EDGE_M)
    edge_m: float = _p("edge", "number", 0.0, "width of the chamfer around the top [m] (0: vertical)", ge=0.0, le=1.0)


@dataclass(frozen=True, kw_only=True)
class GapParams:
    """A gap (thesis §4.5.2, fig. 4.14): a trench across the board (along v)."""

    width_m: float = _p("width", "number", 0.15, "trench width along u [m]", gt=0.0, le=MAX_BOARD_EDGE_M)
    depth_m: float = _p("depth", "number", 0.1, "trench depth below the board surface [m]", gt=0.0, le=MAX_DEPTH_M)
    offset_m: float = _p("offset", "number", 0.0, "trench centre line at this u [m]", ge=-MAX_BOARD_EDGE_M, le=MAX_BOARD_EDGE_M)


@dataclass(frozen=True, kw_only=True)
class BarrierParams:
    """A barrier across the board (along v) (thesis §4.5.2, appendix E: the tall barrier).

    Cross-section in ``d = |u - offset|``: ``jersey`` is piecewise linear through
    ``(base_width/2, 0)``, ``(base_width/2 - toe_run, toe_height)``, ``(top_width/2, height)`` with a
    flat top (a scaled New-Jersey barrier: a shallow toe, then a steep face); ``trapezoid`` goes
    straight from ``(base_width/2, 0)`` to ``(top_width/2, height)``; ``box`` is ``height`` for
    ``d <= top_width/2``.
    """

    height_m: float = _p("height", "number", 0.1, "barrier height [m]", gt=0.0, le=MAX_RELIEF_M)
    base_width_m: float = _p("base_width", "number", 0.14, "width at the foot [m]", gt=0.0, le=1.0)
    top_width_m: float = _p("top_width", "number", 0.04, "width of the flat top [m]", gt=0.0, le=1.0)
    profile: str = _p("profile", "choice", "jersey", "jersey | trapezoid | box", choices=("jersey", "trapezoid", "box"))
    toe_height_m: float = _p("toe_height", "number", 0.025, "jersey: height of the slope break [m]", gt=0.0, le=MAX_RELIEF_M)
    toe_run_m: float = _p("toe_run", "number", 0.025, "jersey: horizontal run of the toe [m]", gt=0.0, le=1.0)
    offset_m: float = _p("offset", "number", 0.0, "centre line at this u [m]", ge=-MAX_BOARD_EDGE_M, le=MAX_BOARD_EDGE_M)


#: Board type -> its parameter class.
BOARD_TYPES: dict[str, type] = {
    "flat": FlatParams,
    "modular_rocks": RocksParams,
    "truncated_rocks": TruncatedRocksParams,
    "slope": SlopeParams,
    "step": StepParams,
    "gap": GapParams,
    "barrier": BarrierParams,
}

#: Board types whose relief uses the seed.
RANDOM_TYPES = frozenset({"modular_rocks", "truncated_rocks"})


# --------------------------------------------------------------------------- spec dataclasses
@dataclass(frozen=True, kw_only=True)
class BoardSpec:
    """One board: type, pose, size, elevation, seed and type parameters (see the module docstring)."""

    type: str
    position_in_world: tuple[float, float]  # [m] board centre
    yaw_deg: float = 0.0  # [deg] board u axis from world x, counter-clockwise
    size_m: tuple[float, float] = (BOARD_SIZE_M, BOARD_SIZE_M)  # [m] along (u, v)
    elevation_m: float = 0.0  # [m] board surface height
    seed: int = 0  # seeds the board's numpy Generator (rocks)
    params: Any = field(default_factory=FlatParams)

    @property
    def yaw_rad(self) -> float:
        return math.radians(self.yaw_deg)

    def corners_in_world(self) -> np.ndarray:
        """``(4, 2)`` board corners [m], counter-clockwise from (-u, -v)."""
        hu, hv = 0.5 * self.size_m[0], 0.5 * self.size_m[1]
        local = np.array([[-hu, -hv], [hu, -hv], [hu, hv], [-hu, hv]])
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        rot = np.array([[c, -s], [s, c]])
        return local @ rot.T + np.asarray(self.position_in_world)

    def to_local(self, x_m: np.ndarray, y_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World ``(x, y)`` [m] to board ``(u, v)`` [m]."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        dx = x_m - self.position_in_world[0]
        dy = y_m - self.position_in_world[1]
        return c * dx + s * dy, -s * dx + c * dy


@dataclass(frozen=True, kw_only=True)
class TerrainSpec:
    """A validated ``stack-terrain/1`` document. Build with :func:`parse_terrain_spec`."""

    name: str
    boards: tuple[BoardSpec, ...]
    resolution_m: float = DEFAULT_RESOLUTION_M  # [m] heightmap cell
    floor_m: float = 0.0  # [m] height where no board lies
    margin_m: float = 0.0  # [m] floor band around the boards' bounding box
    extent_in_world: tuple[tuple[float, float], tuple[float, float]] | None = None  # [m] ((x0, y0), (x1, y1))
    description: str = ""

    def domain_in_world(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` [m] the heightmap covers (before snapping to cells)."""
        if self.extent_in_world is not None:
            (x0, y0), (x1, y1) = self.extent_in_world
            return (x0, y0, x1, y1)
        corners = np.concatenate([b.corners_in_world() for b in self.boards])
        lo = corners.min(axis=0) - self.margin_m
        hi = corners.max(axis=0) + self.margin_m
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))

    def grid_shape(self) -> tuple[int, int]:
        """``(ny, nx)`` of the heightmap this spec builds."""
        x0, y0, x1, y1 = self.domain_in_world()
        nx = int(math.floor((x1 - x0) / self.resolution_m + 1e-9)) + 1
        ny = int(math.floor((y1 - y0) / self.resolution_m + 1e-9)) + 1
        return ny, nx

    def to_dict(self) -> dict[str, Any]:
        return terrain_spec_to_dict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2) + "\n"

    def content_hash(self) -> str:
        """SHA-256 of the canonical JSON (all defaults explicit), independent of file formatting."""
        return canonical_sha256(self.to_dict())

    def summary(self) -> str:
        ny, nx = self.grid_shape()
        kinds = ", ".join(b.type for b in self.boards)
        return f"{self.name} ({len(self.boards)} boards: {kinds}; {nx} x {ny} cells at {self.resolution_m * 1000:g} mm)"


# --------------------------------------------------------------------------- parsing
_TOP_REQUIRED = ("format", "name", "boards")
_TOP_ALLOWED = set(_TOP_REQUIRED) | {"description", "resolution", "floor", "margin", "extent"}
_BOARD_REQUIRED = ("type", "position")
_BOARD_ALLOWED = set(_BOARD_REQUIRED) | {"yaw_deg", "size", "elevation", "seed", "params"}


class _Ctx(DocumentContext):
    def __init__(self, source: str) -> None:
        super().__init__(TerrainFormatError, source)


_json_type = json_type


def _mapping(ctx: _Ctx, value: Any, name: str) -> Mapping[str, Any]:
    return ctx.mapping(value, name)


def _keys(ctx: _Ctx, obj: Mapping[str, Any], name: str, required: tuple[str, ...], allowed: set[str]) -> None:
    ctx.keys(obj, name, required, allowed)


def _number(ctx: _Ctx, value: Any, name: str, **limits: Any) -> float:
    return ctx.number(value, name, **limits)


def _pair(ctx: _Ctx, value: Any, name: str, **limits: Any) -> tuple[float, float]:
    return ctx.pair(value, name, **limits)


def _parse_params(ctx: _Ctx, cls: type, doc: Any, name: str) -> Any:
    doc = _mapping(ctx, {} if doc is None else doc, name)
    spec_fields = {f.metadata["json"]: f for f in fields(cls)}
    _keys(ctx, doc, name, (), set(spec_fields))
    values: dict[str, Any] = {}
    for key, f in spec_fields.items():
        if key not in doc:
            continue
        meta = f.metadata
        limits = {k: meta[k] for k in ("gt", "ge", "lt", "le") if k in meta}
        where = f"{name}.{key}"
        kind = meta["kind"]
        if kind == "number":
            values[f.name] = _number(ctx, doc[key], where, **limits)
        elif kind == "pair":
            values[f.name] = _pair(ctx, doc[key], where, **limits)
        elif kind == "range":
            lo, hi = _pair(ctx, doc[key], where, **limits)
            if lo > hi:
                raise ctx.fail(where, "must be [min, max] with min <= max", list(doc[key]))
            values[f.name] = (lo, hi)
        elif kind == "choice":
            if doc[key] not in meta["choices"]:
                raise ctx.fail(where, f"must be one of {', '.join(meta['choices'])}", doc[key])
            values[f.name] = doc[key]
        else:  # pragma: no cover - programming error
            raise AssertionError(kind)
    params = cls(**values)
    _check_params(ctx, params, name)
    return params


def _check_params(ctx: _Ctx, params: Any, name: str) -> None:
    """Constraints between parameters of one board type."""
    if isinstance(params, TruncatedRocksParams) and params.cap_m > params.height_m[1]:
        raise ctx.fail(f"{name}.cap", "is above every rock (must be <= the largest rock height)", params.cap_m)
    if isinstance(params, BarrierParams):
        if params.top_width_m > params.base_width_m:
            raise ctx.fail(f"{name}.top_width", "must be <= base_width", params.top_width_m)
        if params.profile == "jersey":
            if params.toe_height_m >= params.height_m:
                raise ctx.fail(f"{name}.toe_height", "must be below the barrier height", params.toe_height_m)
            if params.toe_run_m >= 0.5 * (params.base_width_m - params.top_width_m):
                raise ctx.fail(f"{name}.toe_run", "must be < (base_width - top_width) / 2", params.toe_run_m)


def parse_terrain_spec(document: Any, *, source: str = "") -> TerrainSpec:
    """Validate a decoded ``stack-terrain/1`` document and return the :class:`TerrainSpec`.

    Raises:
        TerrainFormatError: naming the offending field (e.g. ``boards[2].params.height[1]``).
    """
    ctx = _Ctx(source)
    doc = _mapping(ctx, document, "document")
    _keys(ctx, doc, "", _TOP_REQUIRED, _TOP_ALLOWED)
    if doc["format"] != FORMAT_TAG:
        raise ctx.fail("format", f"must be {FORMAT_TAG!r}", doc["format"])
    name = doc["name"]
    if not isinstance(name, str) or not name.strip():
        raise ctx.fail("name", "must be a non-empty string", name)
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise ctx.fail("description", f"must be a string, not {_json_type(description)}", description)
    resolution = _number(ctx, doc.get("resolution", DEFAULT_RESOLUTION_M), "resolution",
                         ge=MIN_RESOLUTION_M, le=MAX_RESOLUTION_M)
    floor = _number(ctx, doc.get("floor", 0.0), "floor", ge=-MAX_DEPTH_M, le=MAX_ELEVATION_M)
    margin = _number(ctx, doc.get("margin", 0.0), "margin", ge=0.0, le=MAX_BOARD_EDGE_M)
    extent = None
    if "extent" in doc:
        ext = _mapping(ctx, doc["extent"], "extent")
        _keys(ctx, ext, "extent", ("min", "max"), {"min", "max"})
        lo = _pair(ctx, ext["min"], "extent.min")
        hi = _pair(ctx, ext["max"], "extent.max")
        if not (hi[0] - lo[0] >= resolution and hi[1] - lo[1] >= resolution):
            raise ctx.fail("extent.max", "must exceed extent.min by at least one cell in x and y", list(hi))
        extent = (lo, hi)

    boards_doc = doc["boards"]
    if not isinstance(boards_doc, list):
        raise ctx.fail("boards", f"must be a list, not {_json_type(boards_doc)}", boards_doc)
    if not boards_doc:
        raise ctx.fail("boards", "must list at least one board")
    boards = []
    for i, board_doc in enumerate(boards_doc):
        where = f"boards[{i}]"
        board_doc = _mapping(ctx, board_doc, where)
        _keys(ctx, board_doc, where, _BOARD_REQUIRED, _BOARD_ALLOWED)
        kind = board_doc["type"]
        if not isinstance(kind, str) or kind not in BOARD_TYPES:
            raise ctx.fail(f"{where}.type", f"must be one of {', '.join(BOARD_TYPES)}", kind)
        position = _pair(ctx, board_doc["position"], f"{where}.position", ge=-100.0, le=100.0)
        yaw = _number(ctx, board_doc.get("yaw_deg", 0.0), f"{where}.yaw_deg", ge=-360.0, le=360.0)
        size = _pair(ctx, board_doc.get("size", [BOARD_SIZE_M, BOARD_SIZE_M]), f"{where}.size",
                     gt=0.0, le=MAX_BOARD_EDGE_M)
        elevation = _number(ctx, board_doc.get("elevation", 0.0), f"{where}.elevation",
                            ge=-MAX_ELEVATION_M, le=MAX_ELEVATION_M)
        seed = board_doc.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
            raise ctx.fail(f"{where}.seed", "must be an integer in [0, 2^63)", seed)
        params = _parse_params(ctx, BOARD_TYPES[kind], board_doc.get("params"), f"{where}.params")
        boards.append(BoardSpec(type=kind, position_in_world=position, yaw_deg=yaw, size_m=size,
                                elevation_m=elevation, seed=seed, params=params))

    spec = TerrainSpec(name=name, boards=tuple(boards), resolution_m=resolution, floor_m=floor, margin_m=margin,
                       extent_in_world=extent, description=description)
    ny, nx = spec.grid_shape()
    if nx * ny > MAX_CELLS:
        raise ctx.fail("resolution", f"gives {nx} x {ny} cells, more than {MAX_CELLS}", resolution)
    if nx < 2 or ny < 2:
        raise ctx.fail("resolution", f"gives only {nx} x {ny} cells (need at least 2 x 2)", resolution)
    return spec


def load_terrain_spec(path: str | Path) -> TerrainSpec:
    """Read and validate a ``stack-terrain/1`` JSON file.

    Raises:
        TerrainFormatError: unreadable file, invalid JSON or an invalid field.
    """
    document, source = read_json_file(path, TerrainFormatError, "a terrain spec")
    return parse_terrain_spec(document, source=source)


def _params_to_dict(params: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in fields(params):
        value = getattr(params, f.name)
        out[f.metadata["json"]] = list(value) if isinstance(value, tuple) else value
    return out


def terrain_spec_to_dict(spec: TerrainSpec) -> dict[str, Any]:
    """The ``stack-terrain/1`` document of a spec (every default explicit)."""
    doc: dict[str, Any] = {"format": FORMAT_TAG, "name": spec.name}
    if spec.description:
        doc["description"] = spec.description
    doc.update(resolution=spec.resolution_m, floor=spec.floor_m, margin=spec.margin_m)
    if spec.extent_in_world is not None:
        doc["extent"] = {"min": list(spec.extent_in_world[0]), "max": list(spec.extent_in_world[1])}
    doc["boards"] = [
        {
            "type": b.type,
            "position": list(b.position_in_world),
            "yaw_deg": b.yaw_deg,
            "size": list(b.size_m),
            "elevation": b.elevation_m,
            "seed": b.seed,
            "params": _params_to_dict(b.params),
        }
        for b in spec.boards
    ]
    return doc


def save_terrain_spec(spec: TerrainSpec, path: str | Path) -> Path:
    """Write a spec as JSON (atomically)."""
    return write_text_atomic(path, spec.to_json())


# --------------------------------------------------------------------------- generators
def rock_field(params: RocksParams, size_m: tuple[float, float], seed: int) -> np.ndarray:
    """The rocks of a board: ``(R, 6)`` rows ``u, v, radius, minor/major, angle, height`` [m, m, m, -, rad, m].

    Independent of the resolution: the same seed gives the same rocks at any cell size.
    """
    rng = np.random.default_rng(seed)
    su, sv = size_m
    nu = max(1, int(round(su / params.spacing_m)))
    nv = max(1, int(round(sv / params.spacing_m)))
    iu, iv = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    n = nu * nv
    u = ((iu.ravel() + 0.5) / nu - 0.5) * su
    v = ((iv.ravel() + 0.5) / nv - 0.5) * sv
    jitter = params.jitter * params.spacing_m
    u = u + jitter * rng.uniform(-0.5, 0.5, n)
    v = v + jitter * rng.uniform(-0.5, 0.5, n)
    radius = rng.uniform(*params.radius_m, n)
    aspect = rng.uniform(*params.aspect, n)
    angle = rng.uniform(0.0, math.pi, n)
    height = rng.uniform(*params.height_m, n)
    # Keep each footprint on the board (the major radius inside both edges where possible).
    u = np.clip(u, -0.5 * su + np.minimum(radius, 0.5 * su), 0.5 * su - np.minimum(radius, 0.5 * su))
    v = np.clip(v, -0.5 * sv + np.minimum(radius, 0.5 * sv), 0.5 * sv - np.minimum(radius, 0.5 * sv))
    return np.stack([u, v, radius, aspect, angle, height], axis=1)


def _rocks_relief(params: RocksParams, u: np.ndarray, v: np.ndarray, size_m: tuple[float, float], seed: int) -> np.ndarray:
    relief = np.zeros_like(u)
    for ru, rv, radius, aspect, angle, height in rock_field(params, size_m, seed):
        du, dv = u - ru, v - rv
        near = (np.abs(du) <= radius) & (np.abs(dv) <= radius)
        if not near.any():
            continue
        c, s = math.cos(angle), math.sin(angle)
        a = (c * du[near] + s * dv[near]) / radius
        b = (-s * du[near] + c * dv[near]) / (radius * aspect)
        q = a * a + b * b
        cap = height * np.power(np.clip(1.0 - q, 0.0, None), params.exponent)
        relief[near] = np.maximum(relief[near], cap)
    if isinstance(params, TruncatedRocksParams):
        relief = np.minimum(relief, params.cap_m)
    return relief


def _slope_relief(params: SlopeParams, u: np.ndarray, v: np.ndarray, size_m: tuple[float, float]) -> np.ndarray:
    su, sv = size_m
    t = np.clip(u / su + 0.5, 0.0, 1.0)
    if params.shape == "ramp":
        along = params.rise_m * t
    elif params.shape == "ridge":
        along = params.rise_m * (1.0 - np.abs(2.0 * t - 1.0))
    else:
        along = params.rise_m * np.abs(2.0 * t - 1.0)
    return along + params.cross_rise_m * np.clip(v / sv + 0.5, 0.0, 1.0)


def _step_relief(params: StepParams, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    w, d = params.top_size_m
    ou, ov = params.offset_m
    outside = np.maximum(np.abs(u - ou) - 0.5 * w, np.abs(v - ov) - 0.5 * d)  # <= 0 on the top
    if params.edge_m > 0.0:
        frac = np.clip(1.0 - outside / params.edge_m, 0.0, 1.0)
    else:
        frac = (outside <= 1e-12).astype(np.float64)
    return params.height_m * frac


def _gap_relief(params: GapParams, u: np.ndarray) -> np.ndarray:
    return np.where(np.abs(u - params.offset_m) <= 0.5 * params.width_m + 1e-12, -params.depth_m, 0.0)


def _barrier_relief(params: BarrierParams, u: np.ndarray) -> np.ndarray:
    d = np.abs(u - params.offset_m)
    hb, ht, h = 0.5 * params.base_width_m, 0.5 * params.top_width_m, params.height_m
    if params.profile == "box":
        return np.where(d <= ht + 1e-12, h, 0.0)
    if params.profile == "trapezoid":
        xs, zs = [ht, hb], [h, 0.0]
    else:
        toe = hb - params.toe_run_m
        xs, zs = [ht, toe, hb], [h, params.toe_height_m, 0.0]
    return np.interp(d, xs, zs, left=h, right=0.0)


def board_relief(board: BoardSpec, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Height above the board's elevation [m] at board-frame points ``(u, v)`` [m]."""
    params = board.params
    if board.type == "flat":
        return np.zeros_like(u)
    if board.type in RANDOM_TYPES:
        return _rocks_relief(params, u, v, board.size_m, board.seed)
    if board.type == "slope":
        return _slope_relief(params, u, v, board.size_m)
    if board.type == "step":
        return _step_relief(params, u, v)
    if board.type == "gap":
        return _gap_relief(params, u)
    if board.type == "barrier":
        return _barrier_relief(params, u)
    raise AssertionError(board.type)  # pragma: no cover - parse_terrain_spec checks the type


_EDGE_TOLERANCE_M = 1e-9


def build_heightmap(spec: TerrainSpec) -> Heightmap:
    """Rasterise a spec into a :class:`Heightmap` (deterministic: same spec, same heights).

    Cell ``[0, 0]`` is at the lower-left corner of :meth:`TerrainSpec.domain_in_world`; a cell belongs
    to a board when its centre lies on the board (edges included); later boards win.
    """
    x0, y0, _, _ = spec.domain_in_world()
    ny, nx = spec.grid_shape()
    res = spec.resolution_m
    X, Y = np.meshgrid(x0 + res * np.arange(nx), y0 + res * np.arange(ny))
    heights = np.full((ny, nx), spec.floor_m, dtype=np.float64)
    for board in spec.boards:
        u, v = board.to_local(X, Y)
        on = (np.abs(u) <= 0.5 * board.size_m[0] + _EDGE_TOLERANCE_M) & (np.abs(v) <= 0.5 * board.size_m[1] + _EDGE_TOLERANCE_M)
        if not on.any():
            continue
        heights[on] = board.elevation_m + board_relief(board, u[on], v[on])
    return Heightmap(heights_m=heights, resolution_m=res, origin_in_world=(x0, y0), name=spec.name)


def board_cells(spec: TerrainSpec, heightmap: Heightmap) -> list[np.ndarray]:
    """For each board, the boolean ``(ny, nx)`` mask of cells it finally owns (after painting)."""
    X, Y = np.meshgrid(heightmap.x_m, heightmap.y_m)
    owner = np.full(heightmap.shape, -1, dtype=np.intp)
    for i, board in enumerate(spec.boards):
        u, v = board.to_local(X, Y)
        on = (np.abs(u) <= 0.5 * board.size_m[0] + _EDGE_TOLERANCE_M) & (np.abs(v) <= 0.5 * board.size_m[1] + _EDGE_TOLERANCE_M)
        owner[on] = i
    return [owner == i for i in range(len(spec.boards))]

