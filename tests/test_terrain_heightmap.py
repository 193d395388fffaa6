"""The heightmap exchange format (.npz) and the vectorised height / normal / patch queries."""

from __future__ import annotations

import io
import math
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from stack.errors import InvalidInputError
from stack.terrain.heightmap import (
    MAX_CELLS,
    Heightmap,
    TerrainFormatError,
    heightmap_from_arrays,
    load_heightmap,
    save_heightmap,
)


def plane_map(a=0.02, gx=0.1, gy=-0.05, shape=(30, 40), res=0.01, origin=(-0.2, 0.3)) -> Heightmap:
    """Samples of the plane z = a + gx (x - x0) + gy (y - y0): the triangulated surface is that plane."""
    ny, nx = shape
    x = origin[0] + res * np.arange(nx)
    y = origin[1] + res * np.arange(ny)
    X, Y = np.meshgrid(x, y)
    return Heightmap(heights_m=a + gx * (X - origin[0]) + gy * (Y - origin[1]), resolution_m=res, origin_in_world=origin)


def write_npz(path: Path, **arrays) -> Path:
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)
    return path


VALID = dict(heights=np.zeros((3, 4)), resolution=np.float64(0.01), origin=np.array([0.0, 0.0]))


# --------------------------------------------------------------------------- format
def test_save_load_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    hm = Heightmap(heights_m=rng.normal(0, 0.03, (17, 23)), resolution_m=0.004, origin_in_world=(1.5, -2.0), name="scan")
    path = save_heightmap(hm, tmp_path / "a.npz")
    back = load_heightmap(path)
    assert np.array_equal(back.heights_m, hm.heights_m)
    assert (back.resolution_m, back.origin_in_world, back.name) == (0.004, (1.5, -2.0), "scan")
    assert back.content_hash() == hm.content_hash()
    with np.load(path) as raw:  # the documented keys and shapes
        assert raw["heights"].shape == (17, 23) and raw["resolution"].shape == () and raw["origin"].shape == (2,)


def test_a_user_file_with_only_the_three_keys_and_extras_loads(tmp_path):
    path = write_npz(tmp_path / "scan.npz", heights=np.ones((2, 2), dtype=np.float32), resolution=np.array([0.02]),
                     origin=np.array([1, 2]), scanner=np.array([7]))
    hm = load_heightmap(path)
    assert hm.heights_m.dtype == np.float64 and hm.resolution_m == 0.02 and hm.origin_in_world == (1.0, 2.0)
    assert hm.name == ""


def test_the_heights_are_read_only_copies():
    h = np.zeros((3, 3))
    hm = heightmap_from_arrays(h, 0.1, (0, 0))
    h[0, 0] = 5.0
    assert hm.heights_m[0, 0] == 0.0
    with pytest.raises(ValueError):
        hm.heights_m[0, 0] = 1.0


@pytest.mark.parametrize(
    "changes, field, reason",
    [
        (dict(heights=None), "heights", "required key is missing"),
        (dict(resolution=None), "resolution", "required key is missing"),
        (dict(origin=None), "origin", "required key is missing"),
        (dict(heights=np.zeros(5)), "heights", "2-D"),
        (dict(heights=np.zeros((2, 2, 2))), "heights", "2-D"),
        (dict(heights=np.zeros((1, 5))), "heights", "2 x 2"),
        (dict(heights=np.array([[0.0, np.nan], [0.0, 0.0]])), "heights", "finite"),
        (dict(heights=np.array([[0.0, np.inf], [0.0, 0.0]])), "heights", "finite"),
        (dict(heights=np.zeros((2, 2), dtype=bool)), "heights", "real numbers"),
        (dict(heights=np.zeros((2, 2), dtype=complex)), "heights", "real numbers"),
        (dict(heights=np.array([["a", "b"], ["c", "d"]])), "heights", "real numbers"),
        (dict(resolution=np.float64(0.0)), "resolution", "positive"),
        (dict(resolution=np.float64(-0.01)), "resolution", "positive"),
        (dict(resolution=np.float64(np.nan)), "resolution", "finite"),
        (dict(resolution=np.array([0.01, 0.02])), "resolution", "scalar"),
        (dict(resolution=np.array("0.01")), "resolution", "real numbers"),
        (dict(origin=np.array([0.0, 0.0, 0.0])), "origin", "shape (2,)"),
        (dict(origin=np.array([0.0, np.nan])), "origin", "finite"),
        (dict(origin=np.float64(0.0)), "origin", "shape (2,)"),
    ],
)
def test_malformed_files_name_the_field(tmp_path, changes, field, reason):
    arrays = {**VALID, **changes}
    path = write_npz(tmp_path / "bad.npz", **{k: v for k, v in arrays.items() if v is not None})
    with pytest.raises(TerrainFormatError) as info:
        load_heightmap(path)
    err = info.value
    assert err.field == field and reason in err.reason, err.message
    assert isinstance(err, InvalidInputError) and str(path) in err.one_line()
    assert "\n" not in err.one_line()


def test_files_that_are_not_heightmaps(tmp_path):
    cases = {
        "missing.npz": None,
        "text.npz": b"heights = 1\n",
        "empty.npz": b"",
        "single.npz": "npy",
        "pickled.npz": "pickle",
        "truncated.npz": "truncated",
    }
    good = tmp_path / "good.npz"
    write_npz(good, **VALID)
    for name, content in cases.items():
        path = tmp_path / name
        if content == "npy":
            np.save(open(path, "wb"), np.zeros((2, 2)))
        elif content == "pickle":
            write_npz(path, heights=np.array([{"a": 1}], dtype=object), resolution=VALID["resolution"], origin=VALID["origin"])
        elif content == "truncated":
            path.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])
        elif content is not None:
            path.write_bytes(content)
        with pytest.raises(TerrainFormatError) as info:
            load_heightmap(path)
        assert info.value.field in ("file", "heights"), (name, info.value.message)
    with pytest.raises(TerrainFormatError, match="directory"):
        load_heightmap(tmp_path)


def test_too_many_cells_is_refused():
    with pytest.raises(TerrainFormatError, match="more than"):
        heightmap_from_arrays(np.broadcast_to(np.float32(0), (MAX_CELLS // 1000 + 1, 1001)), 0.01, (0, 0))


# Property-based: any array values, any byte corruption: a valid heightmap or TerrainFormatError.
_any_array = st.one_of(
    hnp.arrays(dtype=hnp.scalar_dtypes(), shape=hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4)),
    hnp.arrays(dtype=np.float64, shape=st.tuples(st.integers(0, 4), st.integers(0, 4)),
               elements=st.floats(allow_nan=True, allow_infinity=True)),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(heights=_any_array, resolution=_any_array, origin=_any_array, drop=st.sets(st.sampled_from(["heights", "resolution", "origin"])))
def test_arbitrary_arrays_load_or_fail_cleanly(tmp_path, heights, resolution, origin, drop):
    arrays = {"heights": heights, "resolution": resolution, "origin": origin}
    for key in drop:
        del arrays[key]
    path = write_npz(tmp_path / "h.npz", **arrays)
    try:
        hm = load_heightmap(path)
    except TerrainFormatError as err:
        assert err.field in ("heights", "resolution", "origin", "file")
        return
    assert not drop
    assert hm.heights_m.ndim == 2 and min(hm.shape) >= 2 and np.isfinite(hm.heights_m).all()
    assert hm.resolution_m > 0 and math.isfinite(hm.resolution_m) and all(map(math.isfinite, hm.origin_in_world))


_GOOD = io.BytesIO()
np.savez_compressed(_GOOD, heights=np.arange(12.0).reshape(3, 4) / 100, resolution=np.float64(0.01), origin=np.zeros(2))
_GOOD_BYTES = _GOOD.getvalue()


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edits=st.lists(st.tuples(st.integers(0, len(_GOOD_BYTES) - 1), st.integers(0, 255)), min_size=1, max_size=8),
       cut=st.one_of(st.none(), st.integers(0, len(_GOOD_BYTES))))
def test_corrupted_files_load_or_fail_cleanly(tmp_path, edits, cut):
    raw = bytearray(_GOOD_BYTES)
    for position, byte in edits:
        raw[position] = byte
    if cut is not None:
        raw = raw[:cut]
    path = tmp_path / "c.npz"
    path.write_bytes(bytes(raw))
    try:
        hm = load_heightmap(path)
    except TerrainFormatError as err:
        assert "\n" not in err.one_line()
        return
    assert np.isfinite(hm.heights_m).all() and hm.resolution_m > 0


def test_a_corrupt_member_is_reported_not_raised_raw(tmp_path):
    raw = bytearray(_GOOD_BYTES)
    with zipfile.ZipFile(io.BytesIO(_GOOD_BYTES)) as z:
        info = z.getinfo("heights.npy")
    name_len, extra_len = struct.unpack("<HH", bytes(raw[info.header_offset + 26:info.header_offset + 30]))
    start = info.header_offset + 30 + name_len + extra_len + info.compress_size // 2
    raw[start:start + 4] = bytes(255 - b for b in raw[start:start + 4])  # damage heights.npy's deflate data
    path = tmp_path / "c.npz"
    path.write_bytes(bytes(raw))
    with pytest.raises(TerrainFormatError) as err:
        load_heightmap(path)
    assert err.value.field in ("heights", "file")


# --------------------------------------------------------------------------- queries
def test_height_and_normal_are_exact_on_a_plane():
    hm = plane_map()
    rng = np.random.default_rng(1)
    x0, y0, x1, y1 = hm.bounds_in_world
    pts = rng.uniform([x0, y0], [x1, y1], (5000, 2))
    expected = 0.02 + 0.1 * (pts[:, 0] - x0) - 0.05 * (pts[:, 1] - y0)
    assert np.abs(hm.height_at(pts) - expected).max() < 1e-12
    n = np.array([-0.1, 0.05, 1.0]) / np.linalg.norm([-0.1, 0.05, 1.0])
    assert np.abs(hm.normal_at(pts) - n).max() < 1e-12
    h, normal = hm.height_and_normal_at(pts.reshape(50, 100, 2))
    assert h.shape == (50, 100) and normal.shape == (50, 100, 3)


def test_samples_are_interpolated_on_the_anti_diagonal_triangles():
    # One square: corners 00=0, 10=1, 01=1, 11=0. Cut 10-01 (anti-diagonal): the centre is at 1,
    # the main diagonal would give 0.
    hm = heightmap_from_arrays(np.array([[0.0, 1.0], [1.0, 0.0]]), 1.0, (0.0, 0.0))
    assert hm.height_at([0.5, 0.5]) == pytest.approx(1.0)
    assert hm.height_at([0.25, 0.25]) == pytest.approx(0.5)
    assert hm.height_at([0.75, 0.75]) == pytest.approx(0.5)
    assert hm.height_at([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]).tolist() == [0.0, 1.0, 1.0, 0.0]
    assert np.allclose(hm.normal_at([0.2, 0.2]), np.array([-1.0, -1.0, 1.0]) / math.sqrt(3))
    assert np.allclose(hm.normal_at([0.8, 0.8]), np.array([1.0, 1.0, 1.0]) / math.sqrt(3))


def test_points_outside_the_domain():
    hm = plane_map()
    x0, y0, x1, y1 = hm.bounds_in_world
    pts = np.array([[x0 - 1e-6, y0], [x1, y1], [x1 + 1e-6, y0], [np.nan, y0], [x0, y1 + 0.1]])
    assert hm.contains(pts).tolist() == [False, True, False, False, False]
    h = hm.height_at(pts)
    assert np.isnan(h[[0, 2, 3, 4]]).all() and np.isfinite(h[1])
    assert hm.height_at(pts, outside=-1.0)[0] == -1.0
    assert np.isnan(hm.normal_at(pts)[0]).all()
    assert hm.clearance_at([[x0 - 1, y0, 0.0]])[0] == math.inf
    with pytest.raises(InvalidInputError):
        hm.height_at([1.0])


def test_patches_are_rotated_samples():
    hm = plane_map(gx=0.2, gy=0.0)
    centre = np.array([0.0, 0.45])
    flat = hm.height_patches(centre, 0.0, half_size_m=0.05, cells=11)
    assert flat.shape == (11, 11)
    # u along x: the patch rises along its columns by 0.2 * 0.01 per cell, constant along rows
    assert np.allclose(np.diff(flat, axis=1), 0.2 * 0.01) and np.allclose(np.diff(flat, axis=0), 0.0)
    turned = hm.height_patches(centre, math.pi / 2, half_size_m=0.05, cells=11)
    assert np.allclose(np.diff(turned, axis=0), -0.2 * 0.01) and np.allclose(np.diff(turned, axis=1), 0.0)
    batch = hm.height_patches(np.stack([centre, centre + 0.01]), np.array([0.0, math.pi / 2]), half_size_m=0.05, cells=11)
    assert batch.shape == (2, 11, 11) and np.allclose(batch[0], flat)
    assert flat[5, 5] == pytest.approx(float(hm.height_at(centre)))


def test_resampling_keeps_the_surface():
    hm = plane_map()
    coarse = hm.resampled(0.02)
    assert coarse.resolution_m == 0.02 and coarse.nx == 20 and coarse.ny == 15
    pts = np.random.default_rng(2).uniform([-0.19, 0.31], [0.17, 0.57], (100, 2))
    assert np.abs(coarse.height_at(pts) - hm.height_at(pts)).max() < 1e-12


def test_time_and_bool_dtypes_are_not_numbers():
    """numpy counts timedelta64 as an integer subtype: a NaT resolution must still be refused
    with the one-line error (found by the property test above)."""
    from stack.terrain.heightmap import TerrainFormatError, heightmap_from_arrays

    for bad in (np.array("NaT", dtype="timedelta64[Y]"), np.array(True), np.array("2026-01-01", dtype="datetime64[D]")):
        with pytest.raises(TerrainFormatError, match="resolution: must hold real numbers"):
            heightmap_from_arrays(np.zeros((2, 2)), bad, np.zeros(2))
