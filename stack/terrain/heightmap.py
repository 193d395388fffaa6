"""Terrain heightmaps: the ``.npz`` exchange format, validation and vectorised queries.

A terrain is a heightmap (thesis §1.2.2: the LittleDog terrain boards were laser-scanned, so the
controllers work from a known map; §4.4 matches stored steps against local height patches,
fig. 4.4). The exchange format is what ``stack terrain build`` writes and what users bring from
their own scans; see ``docs/terrain.md``.

``heights[iy, ix]`` [m] is the surface height at the world point
``origin + resolution * (ix, iy)`` -- ``origin`` is the centre of cell ``[0, 0]``, x grows with
``ix`` (columns) and y with ``iy`` (rows), z is up.

The surface between the samples is **piecewise linear on triangles**: every grid square is cut
along its anti-diagonal, from ``(ix + 1, iy)`` to ``(ix, iy + 1)``. That is how Bullet triangulates
its heightfields (checked by ray casts, ``tests/test_terrain_pybullet.py``), and
:mod:`stack.terrain.mesh` builds the trimesh / FCL mesh from the same triangles, so heights and
normals queried here are exactly those of the PyBullet body, the trimesh mesh and the FCL BVH.
Normals are the (piecewise constant) triangle normals, pointing up.
"""

from __future__ import annotations

import hashlib
import io
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from stack._files import write_npz_atomic
from stack.errors import InvalidInputError

__all__ = [
    "TerrainFormatError",
    "Heightmap",
    "REQUIRED_KEYS",
    "MAX_CELLS",
    "load_heightmap",
    "save_heightmap",
    "heightmap_from_arrays",
]

#: Keys every heightmap ``.npz`` must hold (extra keys are ignored; ``name`` is read if present).
REQUIRED_KEYS = ("heights", "resolution", "origin")

#: Largest accepted heightmap (cells). 16.8 M cells is 134 MB of float64, far beyond a LittleDog
#: terrain (a 5-board row at 5 mm is ~80 k cells).
MAX_CELLS = 1 << 24


class TerrainFormatError(InvalidInputError):
    """A heightmap file or a ``stack-terrain/1`` spec is invalid (CLI exit code 2)."""


@dataclass(frozen=True, eq=False, kw_only=True)
class Heightmap:
    """A validated terrain heightmap (thesis §1.2.2). Build with :func:`heightmap_from_arrays`,
    :func:`load_heightmap` or :func:`stack.terrain.spec.build_heightmap`.

    Attributes:
        heights_m: ``(ny, nx)`` float64, read-only; ``heights_m[iy, ix]`` [m].
        resolution_m: cell size [m].
        origin_in_world: world ``(x, y)`` of the centre of cell ``[0, 0]`` [m].
        name: optional label (the spec name for built terrains).
    """

    heights_m: np.ndarray
    resolution_m: float
    origin_in_world: tuple[float, float]
    name: str = ""

    def __post_init__(self) -> None:
        checked = _validate_arrays(self.heights_m, self.resolution_m, self.origin_in_world, source="")
        heights, resolution, origin = checked
        heights = np.array(heights, dtype=np.float64, copy=True)
        heights.setflags(write=False)
        object.__setattr__(self, "heights_m", heights)
        object.__setattr__(self, "resolution_m", resolution)
        object.__setattr__(self, "origin_in_world", origin)
        object.__setattr__(self, "name", str(self.name))

    # ------------------------------------------------------------------ geometry
    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``."""
        return self.heights_m.shape  # type: ignore[return-value]

    @property
    def nx(self) -> int:
        return int(self.heights_m.shape[1])

    @property
    def ny(self) -> int:
        return int(self.heights_m.shape[0])

    @property
    def x_m(self) -> np.ndarray:
        """World x of the cell columns ``(nx,)`` [m]."""
        return self.origin_in_world[0] + self.resolution_m * np.arange(self.nx)

    @property
    def y_m(self) -> np.ndarray:
        """World y of the cell rows ``(ny,)`` [m]."""
        return self.origin_in_world[1] + self.resolution_m * np.arange(self.ny)

    @property
    def bounds_in_world(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` of the sample points (the surface's domain) [m]."""
        x0, y0 = self.origin_in_world
        return (x0, y0, x0 + self.resolution_m * (self.nx - 1), y0 + self.resolution_m * (self.ny - 1))

    @property
    def size_m(self) -> tuple[float, float]:
        """Extent ``(x, y)`` of the surface's domain [m]."""
        return (self.resolution_m * (self.nx - 1), self.resolution_m * (self.ny - 1))

    @property
    def min_height_m(self) -> float:
        return float(self.heights_m.min())

    @property
    def max_height_m(self) -> float:
        return float(self.heights_m.max())

    def summary(self) -> str:
        label = f"{self.name}: " if self.name else ""
        sx, sy = self.size_m
        return (
            f"{label}{self.nx} x {self.ny} cells at {self.resolution_m * 1000:g} mm "
            f"({sx:.3f} x {sy:.3f} m), heights {self.min_height_m:.4f} .. {self.max_height_m:.4f} m"
        )

    def content_hash(self) -> str:
        """SHA-256 of the heights (float64, C order), resolution and origin."""
        digest = hashlib.sha256()
        digest.update(np.ascontiguousarray(self.heights_m, dtype="<f8").tobytes())
        digest.update(np.array([self.nx, self.ny], dtype="<i8").tobytes())
        digest.update(np.array([self.resolution_m, *self.origin_in_world], dtype="<f8").tobytes())
        return digest.hexdigest()

    # ------------------------------------------------------------------ queries
    def contains(self, points_in_world: Any) -> np.ndarray:
        """Whether the ``(..., 2)`` world points [m] (extra columns ignored) lie in the domain."""
        fx, fy = self._fractional(points_in_world)
        return (fx >= 0.0) & (fx <= self.nx - 1) & (fy >= 0.0) & (fy <= self.ny - 1)

    def height_at(self, points_in_world: Any, *, outside: float = math.nan) -> np.ndarray:
        """Surface height [m] at ``(..., 2)`` world points (x, y [m]; extra columns ignored).

        Exact on the triangulated surface (see the module docstring). Points outside the domain
        get ``outside`` (default NaN).
        """
        height, _, _ = self._interpolate(points_in_world, outside=outside, want_normal=False)
        return height

    def normal_at(self, points_in_world: Any, *, outside: float = math.nan) -> np.ndarray:
        """Unit upward surface normal ``(..., 3)`` at ``(..., 2)`` world points (the normal of the
        triangle under the point; on a shared edge, the lower-left triangle's)."""
        _, normal, _ = self._interpolate(points_in_world, outside=outside, want_normal=True)
        return normal

    def height_and_normal_at(self, points_in_world: Any, *, outside: float = math.nan) -> tuple[np.ndarray, np.ndarray]:
        """Both :meth:`height_at` and :meth:`normal_at` in one pass."""
        height, normal, _ = self._interpolate(points_in_world, outside=outside, want_normal=True)
        return height, normal

    def clearance_at(self, points_in_world: Any, *, outside: float = math.inf) -> np.ndarray:
        """Vertical clearance ``z - height(x, y)`` [m] of ``(..., 3)`` world points; negative below
        the surface (inside the terrain). Outside the domain: ``outside`` (default +inf)."""
        pts = np.asarray(points_in_world, dtype=np.float64)
        if pts.shape[-1] < 3:
            raise InvalidInputError("points_in_world", "must have shape (..., 3)", pts.shape)
        height = self.height_at(pts, outside=math.nan)
        return np.where(np.isnan(height), outside, pts[..., 2] - height)

    def height_patches(
        self,
        centers_in_world: Any,
        yaw_rad: Any = 0.0,
        *,
        half_size_m: float = 0.1,
        cells: int = 21,
        outside: float = math.nan,
    ) -> np.ndarray:
        """Local height patches around ``(K, 2)`` (or ``(2,)``) centres (thesis §4.4, fig. 4.4).

        Patch ``k`` samples a ``cells x cells`` grid spanning ``[-half_size_m, half_size_m]^2`` in a
        frame centred at ``centers_in_world[k]`` and turned by ``yaw_rad[k]`` (scalar or ``(K,)``);
        ``patch[k, j, i]`` is the height [m] at local ``(u_i, v_j)``, u along the yawed x axis.
        Returns ``(K, cells, cells)`` (or ``(cells, cells)`` for a single centre). Absolute heights:
        subtract the centre's height for a relative patch.
        """
        centers = np.asarray(centers_in_world, dtype=np.float64)
        single = centers.ndim == 1
        centers = np.atleast_2d(centers)
        if centers.shape[-1] < 2 or centers.ndim != 2:
            raise InvalidInputError("centers_in_world", "must have shape (K, 2) or (2,)", centers.shape)
        if not (isinstance(cells, (int, np.integer)) and cells >= 1):
            raise InvalidInputError("cells", "must be a positive integer", cells)
        if not (math.isfinite(half_size_m) and half_size_m >= 0.0):
            raise InvalidInputError("half_size_m", "must be a finite number >= 0", half_size_m)
        yaw = np.broadcast_to(np.asarray(yaw_rad, dtype=np.float64), (centers.shape[0],))
        local = np.linspace(-half_size_m, half_size_m, cells) if cells > 1 else np.zeros(1)
        u, v = np.meshgrid(local, local)  # [j, i]
        c, s = np.cos(yaw)[:, None, None], np.sin(yaw)[:, None, None]
        x = centers[:, 0, None, None] + c * u - s * v
        y = centers[:, 1, None, None] + s * u + c * v
        patches = self.height_at(np.stack([x, y], axis=-1), outside=outside)
        return patches[0] if single else patches

    def resampled(self, resolution_m: float) -> "Heightmap":
        """The surface sampled on a grid of ``resolution_m`` [m] over the same domain (for a
        coarser physics body). Cells are placed from the same origin; the domain may shrink by
        less than one new cell."""
        if not (isinstance(resolution_m, (int, float)) and math.isfinite(resolution_m) and resolution_m > 0):
            raise InvalidInputError("resolution_m", "must be a positive finite number", resolution_m)
        sx, sy = self.size_m
        nx = int(math.floor(sx / resolution_m + 1e-9)) + 1
        ny = int(math.floor(sy / resolution_m + 1e-9)) + 1
        if nx < 2 or ny < 2:
            raise InvalidInputError("resolution_m", "leaves fewer than 2 x 2 cells", resolution_m)
        x = self.origin_in_world[0] + resolution_m * np.arange(nx)
        y = self.origin_in_world[1] + resolution_m * np.arange(ny)
        X, Y = np.meshgrid(x, y)
        # Clamp the last samples into the domain against rounding.
        bx0, by0, bx1, by1 = self.bounds_in_world
        pts = np.stack([np.clip(X, bx0, bx1), np.clip(Y, by0, by1)], axis=-1)
        return Heightmap(heights_m=self.height_at(pts), resolution_m=float(resolution_m),
                         origin_in_world=self.origin_in_world, name=self.name)

    # ------------------------------------------------------------------ internals
    def _fractional(self, points_in_world: Any) -> tuple[np.ndarray, np.ndarray]:
        pts = np.asarray(points_in_world, dtype=np.float64)
        if pts.ndim == 0 or pts.shape[-1] < 2:
            raise InvalidInputError("points_in_world", "must have shape (..., 2)", pts.shape)
        fx = (pts[..., 0] - self.origin_in_world[0]) / self.resolution_m
        fy = (pts[..., 1] - self.origin_in_world[1]) / self.resolution_m
        return fx, fy

    def _interpolate(self, points_in_world: Any, *, outside: float, want_normal: bool):
        fx, fy = self._fractional(points_in_world)
        nx, ny = self.nx, self.ny
        inside = (fx >= 0.0) & (fx <= nx - 1) & (fy >= 0.0) & (fy <= ny - 1)
        # NaN coordinates are "outside"; keep the index arithmetic finite.
        fxs = np.where(inside, fx, 0.0)
        fys = np.where(inside, fy, 0.0)
        ix = np.minimum(np.floor(fxs).astype(np.intp), nx - 2)
        iy = np.minimum(np.floor(fys).astype(np.intp), ny - 2)
        tx = fxs - ix
        ty = fys - iy
        H = self.heights_m
        h00 = H[iy, ix]
        h10 = H[iy, ix + 1]
        h01 = H[iy + 1, ix]
        h11 = H[iy + 1, ix + 1]
        lower = (tx + ty) <= 1.0  # triangle (00, 10, 01); else (10, 11, 01)
        dhdx_cells = np.where(lower, h10 - h00, h11 - h01)
        dhdy_cells = np.where(lower, h01 - h00, h11 - h10)
        height = np.where(
            lower,
            h00 + tx * (h10 - h00) + ty * (h01 - h00),
            h11 + (1.0 - tx) * (h01 - h11) + (1.0 - ty) * (h10 - h11),
        )
        height = np.where(inside, height, outside)
        normal = None
        if want_normal:
            gx = dhdx_cells / self.resolution_m
            gy = dhdy_cells / self.resolution_m
            inv = 1.0 / np.sqrt(gx * gx + gy * gy + 1.0)
            normal = np.stack([-gx * inv, -gy * inv, inv], axis=-1)
            normal = np.where(inside[..., None], normal, outside)
        return height, normal, inside


# --------------------------------------------------------------------------- validation
def _fail(field: str, reason: str, value: Any = None, source: str = "") -> TerrainFormatError:
    return TerrainFormatError(field, reason, value, source=source)


def _real_array(value: Any, field: str, source: str) -> np.ndarray:
    try:
        array = np.asarray(value)
    except Exception:  # noqa: BLE001 - anything array-like that numpy rejects
        raise _fail(field, "must be a numeric array", type(value).__name__, source) from None
    # dtype kinds: signed / unsigned integers and floats only (numpy counts timedelta64 as an
    # integer subtype, and bool is excluded on purpose)
    if array.dtype.kind not in "iuf":
        raise _fail(field, f"must hold real numbers, not dtype {array.dtype}", None, source)
    return array


def _validate_arrays(heights: Any, resolution: Any, origin: Any, *, source: str) -> tuple[np.ndarray, float, tuple[float, float]]:
    """Check the three exchange-format fields; returns ``(heights float64, resolution, origin)``."""
    h = _real_array(heights, "heights", source)
    if h.ndim != 2:
        raise _fail("heights", f"must be a 2-D array heights[iy, ix], got {h.ndim}-D", h.shape, source)
    if h.shape[0] < 2 or h.shape[1] < 2:
        raise _fail("heights", "needs at least 2 x 2 cells", h.shape, source)
    if h.size > MAX_CELLS:
        raise _fail("heights", f"has more than {MAX_CELLS} cells", h.shape, source)
    h = h.astype(np.float64, copy=False)
    if not np.isfinite(h).all():
        bad = np.argwhere(~np.isfinite(h))[0]
        raise _fail("heights", f"must be finite; first bad value at [iy={bad[0]}, ix={bad[1]}]",
                    float(h[bad[0], bad[1]]), source)

    r = _real_array(resolution, "resolution", source)
    if r.size != 1 or r.ndim > 1:
        raise _fail("resolution", "must be a scalar [m per cell]", r.shape, source)
    res = float(r.reshape(()))
    if not math.isfinite(res):
        raise _fail("resolution", "must be finite", res, source)
    if not res > 0.0:
        raise _fail("resolution", "must be positive [m per cell]", res, source)

    o = _real_array(origin, "origin", source)
    if o.shape != (2,):
        raise _fail("origin", "must be [x, y] (shape (2,)) [m]", o.shape, source)
    o = o.astype(np.float64)
    if not np.isfinite(o).all():
        raise _fail("origin", "must be finite", o.tolist(), source)
    return h, res, (float(o[0]), float(o[1]))


def heightmap_from_arrays(heights: Any, resolution: Any, origin: Any, *, name: str = "", source: str = "") -> Heightmap:
    """Validate raw exchange-format values and build a :class:`Heightmap`.

    Raises:
        TerrainFormatError: naming ``heights``, ``resolution`` or ``origin``.
    """
    h, r, o = _validate_arrays(heights, resolution, origin, source=source)
    return Heightmap(heights_m=h, resolution_m=r, origin_in_world=o, name=name)


# --------------------------------------------------------------------------- files
def load_heightmap(path: str | Path) -> Heightmap:
    """Read and validate a heightmap ``.npz`` (keys ``heights``, ``resolution``, ``origin``).

    Raises:
        TerrainFormatError: missing/unreadable/corrupt file (field ``file``), a missing key (field
            ``<key>``), or an invalid value (see :func:`heightmap_from_arrays`). Never anything else.
    """
    path = Path(path)
    source = str(path)
    if not path.exists():
        raise _fail("file", "no such file", None, source)
    if path.is_dir():
        raise _fail("file", "is a directory, not a heightmap file", None, source)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise _fail("file", f"cannot be read ({exc.__class__.__name__})", None, source) from None
    return _load_npz_bytes(raw, source)


def _load_npz_bytes(raw: bytes, source: str) -> Heightmap:
    if not zipfile.is_zipfile(io.BytesIO(raw)):
        kind = "a single .npy array" if raw[:6] == b"\x93NUMPY" else "not a zip archive"
        raise _fail("file", f"is not a heightmap .npz ({kind})", None, source)
    values: dict[str, Any] = {}
    try:
        with np.load(io.BytesIO(raw), allow_pickle=False) as archive:
            keys = set(archive.files)
            for key in REQUIRED_KEYS:
                if key not in keys:
                    present = ", ".join(sorted(keys)) or "none"
                    raise _fail(key, f"required key is missing (present: {present})", None, source)
            for key in (*REQUIRED_KEYS, "name"):
                if key in keys:
                    try:
                        values[key] = archive[key]
                    except TerrainFormatError:
                        raise
                    except Exception as exc:  # noqa: BLE001 - corrupt member: any decoder error
                        if isinstance(exc, ValueError) and "allow_pickle" in str(exc):
                            raise _fail(key, "is an object array (pickled data is not accepted)", None, source) from None
                        raise _fail(key, f"is corrupt and cannot be read ({_brief(exc)})", None, source) from None
    except TerrainFormatError:
        raise
    except Exception as exc:  # noqa: BLE001 - a damaged archive raises many kinds of errors
        raise _fail("file", f"corrupt .npz archive ({_brief(exc)})", None, source) from None
    name = ""
    if "name" in values:
        n = values["name"]
        if isinstance(n, np.ndarray) and n.dtype.kind == "U" and n.size == 1:
            name = str(n.reshape(()))
    return heightmap_from_arrays(values["heights"], values["resolution"], values["origin"], name=name, source=source)


def _brief(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if len(text) > 80:
        text = text[:77] + "..."
    return f"{exc.__class__.__name__}: {text}" if text else exc.__class__.__name__


def save_heightmap(heightmap: Heightmap, path: str | Path) -> Path:
    """Write ``heightmap`` as a compressed ``.npz`` (atomically: temp file, then rename).

    Keys: ``heights`` (float64 ``(ny, nx)``), ``resolution`` (0-d), ``origin`` (``(2,)``) and
    ``name`` (0-d string, optional for readers).
    """
    return write_npz_atomic(
        path,
        heights=np.asarray(heightmap.heights_m, dtype=np.float64),
        resolution=np.float64(heightmap.resolution_m),
        origin=np.asarray(heightmap.origin_in_world, dtype=np.float64),
        name=np.str_(heightmap.name),
    )
