"""The stack-terrain/1 spec: validation naming the field, board generators, registered terrains."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stack.terrain import registry
from stack.terrain.heightmap import TerrainFormatError
from stack.terrain.spec import (
    BOARD_SIZE_M,
    BOARD_TYPES,
    MAX_RELIEF_M,
    board_cells,
    build_heightmap,
    load_terrain_spec,
    parse_terrain_spec,
    rock_field,
    save_terrain_spec,
)

VALID = {
    "format": "stack-terrain/1",
    "name": "two",
    "resolution": 0.005,
    "boards": [
        {"type": "flat", "position": [0.305, 0.305]},
        {"type": "modular_rocks", "position": [0.915, 0.305], "yaw_deg": 90, "seed": 4, "params": {"height": [0.02, 0.05]}},
    ],
}

#: The LittleDog programme's obstacle target [m]: registered terrains stay below it.
TARGET_OBSTACLE_M = 0.107


def doc(**changes):
    d = copy.deepcopy(VALID)
    d.update(changes)
    return d


def single(kind, *, res=0.005, **board):
    return parse_terrain_spec({"format": "stack-terrain/1", "name": kind, "resolution": res,
                               "boards": [{"type": kind, "position": [0.305, 0.305], **board}]})


# --------------------------------------------------------------------------- parsing
def test_the_example_parses_and_round_trips(tmp_path):
    spec = parse_terrain_spec(VALID)
    assert spec.summary().startswith("two (2 boards: flat, modular_rocks; 245 x 123 cells")
    assert parse_terrain_spec(spec.to_dict()) == spec
    path = save_terrain_spec(spec, tmp_path / "t.json")
    assert load_terrain_spec(path).content_hash() == spec.content_hash()
    assert spec.boards[1].params.height_m == (0.02, 0.05) and spec.boards[1].params.spacing_m == 0.055
    assert spec.boards[0].size_m == (BOARD_SIZE_M, BOARD_SIZE_M)


@pytest.mark.parametrize(
    "mutate, field, reason",
    [
        (lambda d: d.update(format="stack-terrain/2"), "format", "must be"),
        (lambda d: d.pop("boards"), "boards", "missing"),
        (lambda d: d.update(boards=[]), "boards", "at least one"),
        (lambda d: d.update(boards={}), "boards", "must be a list"),
        (lambda d: d.update(extra=1), "extra", "unknown key"),
        (lambda d: d.update(name=""), "name", "non-empty"),
        (lambda d: d.update(resolution=0.0), "resolution", ">="),
        (lambda d: d.update(resolution=True), "resolution", "must be a number"),
        (lambda d: d.update(resolution=0.002, extent={"min": [0, 0], "max": [30, 30]}), "resolution", "more than"),
        (lambda d: d.update(floor=-1.0), "floor", ">="),
        (lambda d: d.update(extent={"min": [0, 0]}), "extent.max", "missing"),
        (lambda d: d.update(extent={"min": [0, 0], "max": [0.001, 1]}), "extent.max", "one cell"),
        (lambda d: d["boards"][0].update(type="lava"), "boards[0].type", "must be one of"),
        (lambda d: d["boards"][0].pop("position"), "boards[0].position", "missing"),
        (lambda d: d["boards"][0].update(position=[0.3]), "boards[0].position", "two numbers"),
        (lambda d: d["boards"][0].update(position=[0.3, "0"]), "boards[0].position[1]", "must be a number"),
        (lambda d: d["boards"][0].update(size=[0.61, 0.0]), "boards[0].size[1]", "> 0"),
        (lambda d: d["boards"][0].update(elevation=0.5), "boards[0].elevation", "<="),
        (lambda d: d["boards"][0].update(yaw_deg=float("nan")), "boards[0].yaw_deg", "finite"),
        (lambda d: d["boards"][0].update(seed=-1), "boards[0].seed", "integer"),
        (lambda d: d["boards"][0].update(seed=1.5), "boards[0].seed", "integer"),
        (lambda d: d["boards"][0].update(seed=True), "boards[0].seed", "integer"),
        (lambda d: d["boards"][0].update(params={"height": 1}), "boards[0].params.height", "unknown key"),
        (lambda d: d["boards"][0].update(params=[]), "boards[0].params", "must be an object"),
        (lambda d: d["boards"][1]["params"].update(height=[0.05, 0.02]), "boards[1].params.height", "min <= max"),
        (lambda d: d["boards"][1]["params"].update(height=[0.02, 0.2]), "boards[1].params.height[1]", "<="),
        (lambda d: d["boards"][1]["params"].update(spacing=0), "boards[1].params.spacing", ">"),
        (lambda d: d["boards"][1].update(bogus=0), "boards[1].bogus", "unknown key"),
        (lambda d: d["boards"][1].update(type="barrier", params={"profile": "wall"}), "boards[1].params.profile", "one of"),
        (lambda d: d["boards"][1].update(type="barrier", params={"toe_height": 0.2}), "boards[1].params.toe_height", "<="),
        (lambda d: d["boards"][1].update(type="barrier", params={"height": 0.05, "toe_height": 0.06}),
         "boards[1].params.toe_height", "below the barrier"),
        (lambda d: d["boards"][1].update(type="barrier", params={"top_width": 0.2}), "boards[1].params.top_width", "base_width"),
        (lambda d: d["boards"][1].update(type="barrier", params={"toe_run": 0.06}), "boards[1].params.toe_run", "top_width"),
        (lambda d: d["boards"][1].update(type="truncated_rocks", params={"cap": 0.1}), "boards[1].params.cap", "above every rock"),
        (lambda d: d["boards"][1].update(type="gap", params={"depth": 0.3}), "boards[1].params.depth", "<="),
        (lambda d: d["boards"][1].update(type="slope", params={"rise": 0.2}), "boards[1].params.rise", "<="),
        (lambda d: d["boards"][1].update(type="step", params={"top_size": [0.1]}), "boards[1].params.top_size", "two numbers"),
    ],
)
def test_invalid_specs_name_the_field(mutate, field, reason):
    d = doc()
    mutate(d)
    with pytest.raises(TerrainFormatError) as info:
        parse_terrain_spec(d)
    assert info.value.field == field and reason in info.value.reason, info.value.message


def test_file_errors(tmp_path):
    with pytest.raises(TerrainFormatError, match="no such file"):
        load_terrain_spec(tmp_path / "none.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "stack-terrain/1", "name": "x", "resolution": NaN, "boards": []}')
    with pytest.raises(TerrainFormatError, match="NaN is not a valid JSON number"):
        load_terrain_spec(bad)
    bad.write_text("{")
    with pytest.raises(TerrainFormatError, match="invalid JSON at line 1"):
        load_terrain_spec(bad)
    bad.write_bytes(b"\xff\xfe")
    with pytest.raises(TerrainFormatError, match="cannot be read"):
        load_terrain_spec(bad)


_json = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-10, 10), st.floats(-2, 2), st.text(max_size=5)),
    lambda children: st.one_of(st.lists(children, max_size=3), st.dictionaries(st.text(max_size=8), children, max_size=3)),
    max_leaves=10,
)


@settings(max_examples=200, deadline=None)
@given(path=st.lists(st.one_of(st.integers(0, 3), st.sampled_from(["boards", "params", "position", "size", "height",
                                                                    "type", "seed", "resolution", "extent", "yaw_deg"])),
                     min_size=1, max_size=4), value=_json)
def test_mutated_specs_parse_or_fail_cleanly(path, value):
    d = doc()
    target = d
    for key in path[:-1]:
        try:
            target = target[key]
        except (KeyError, IndexError, TypeError):
            break
    try:
        target[path[-1]] = value
    except (TypeError, IndexError):
        pass
    try:
        spec = parse_terrain_spec(d)
    except TerrainFormatError as err:
        assert "\n" not in err.one_line()
        return
    assert parse_terrain_spec(spec.to_dict()) == spec
    ny, nx = spec.grid_shape()
    if nx * ny <= 300_000:
        assert np.isfinite(build_heightmap(spec).heights_m).all()


# --------------------------------------------------------------------------- generators
def test_flat_board_and_floor():
    spec = parse_terrain_spec({"format": "stack-terrain/1", "name": "f", "floor": -0.05, "margin": 0.1,
                               "boards": [{"type": "flat", "position": [0, 0], "elevation": 0.02}]})
    hm = build_heightmap(spec)
    assert hm.origin_in_world == (-0.405, -0.405) and hm.shape == (163, 163)
    on = board_cells(spec, hm)[0]
    assert np.all(hm.heights_m[on] == 0.02) and np.all(hm.heights_m[~on] == -0.05)
    assert on.sum() == 123 * 123


def test_rocks_respect_their_ranges_and_the_seed():
    spec = single("modular_rocks", seed=7)
    hm = build_heightmap(spec)
    params = spec.boards[0].params
    rocks = rock_field(params, spec.boards[0].size_m, 7)
    assert len(rocks) == 11 * 11
    assert rocks[:, 5].min() >= 0.02 and rocks[:, 5].max() <= 0.07
    assert np.all(np.abs(rocks[:, :2]) + rocks[:, 2:3] <= 0.305 + 1e-12)  # footprints on the board
    assert hm.min_height_m == 0.0 and 0.06 < hm.max_height_m <= 0.07
    assert np.array_equal(build_heightmap(single("modular_rocks", seed=7)).heights_m, hm.heights_m)
    assert not np.array_equal(build_heightmap(single("modular_rocks", seed=8)).heights_m, hm.heights_m)
    # The rocks do not depend on the resolution: the tallest rock's top is found at 2.5 mm too.
    fine = build_heightmap(single("modular_rocks", seed=7, res=0.0025))
    assert abs(fine.max_height_m - rocks[:, 5].max()) < 1e-3
    assert np.abs(fine.height_at(np.c_[fine.x_m[::2], np.full(fine.nx, 0.305)[::2]])
                  - hm.height_at(np.c_[fine.x_m[::2], np.full(fine.nx, 0.305)[::2]])).mean() < 0.01


def test_truncated_rocks_are_cut_flat():
    hm = build_heightmap(single("truncated_rocks", seed=3))
    assert hm.max_height_m == pytest.approx(0.045)
    assert (hm.heights_m == 0.045).mean() > 0.1  # a good part of the board is flat rock tops


@pytest.mark.parametrize("shape, expect", [("ramp", lambda t: 0.06 * t), ("ridge", lambda t: 0.06 * (1 - abs(2 * t - 1))),
                                           ("valley", lambda t: 0.06 * abs(2 * t - 1))])
def test_slopes(shape, expect):
    hm = build_heightmap(single("slope", yaw_deg=90, params={"rise": 0.06, "cross_rise": 0.01, "shape": shape}))
    # Yawed 90 deg: u runs along world y, v along -x.
    for x, y in [(0.1, 0.05), (0.305, 0.305), (0.5, 0.55), (0.2, 0.6)]:
        t = y / 0.61
        cross = 0.01 * ((0.305 - x) / 0.61 + 0.5)
        assert hm.height_at([x, y]) == pytest.approx(expect(t) + cross, abs=1e-9)


def test_step_gap_and_barrier_profiles():
    step = build_heightmap(single("step", params={"height": 0.05, "top_size": [0.2, 0.1], "offset": [0.1, 0.0], "edge": 0.02}))
    assert step.height_at([0.405, 0.305]) == pytest.approx(0.05)
    assert step.height_at([0.515, 0.305]) == pytest.approx(0.025)  # half-way down the chamfer
    assert step.height_at([0.1, 0.305]) == 0.0
    gap = build_heightmap(single("gap", elevation=0.02, params={"width": 0.1, "depth": 0.08, "offset": -0.1}))
    assert gap.height_at([0.205, 0.3]) == pytest.approx(-0.06) and gap.height_at([0.4, 0.3]) == pytest.approx(0.02)
    jersey = build_heightmap(single("barrier", params={"height": 0.1, "base_width": 0.14, "top_width": 0.04,
                                                       "toe_height": 0.025, "toe_run": 0.025}))
    for d, z in [(0.0, 0.1), (0.02, 0.1), (0.045, 0.025), (0.07, 0.0), (0.1, 0.0), (0.0575, 0.0125), (0.0325, 0.0625)]:
        assert jersey.height_at([0.305 + d, 0.3]) == pytest.approx(z, abs=1e-9), d
    box = build_heightmap(single("barrier", params={"profile": "box", "top_width": 0.05, "height": 0.08}))
    assert box.height_at([0.305 + 0.02, 0.3]) == pytest.approx(0.08) and box.height_at([0.305 + 0.04, 0.3]) == 0.0


def test_yaw_and_painting_order():
    base = {"format": "stack-terrain/1", "name": "o", "margin": 0.05, "boards": [
        {"type": "flat", "position": [0, 0], "elevation": 0.01},
        {"type": "flat", "position": [0.2, 0], "elevation": 0.03, "yaw_deg": 45, "size": [0.2, 0.2]}]}
    hm = build_heightmap(parse_terrain_spec(base))
    assert hm.height_at([0.2, 0.0]) == 0.03 and hm.height_at([0.2 + 0.13, 0.0]) == 0.03  # corner of the turned board
    assert hm.height_at([0.2 + 0.1, 0.1]) == 0.01  # outside the turned square, on the first board
    base["boards"].reverse()
    assert build_heightmap(parse_terrain_spec(base)).height_at([0.2, 0.0]) == 0.01


# --------------------------------------------------------------------------- registered terrains
THESIS_TERRAINS = {
    "modular_rocks", "truncated_rocks", "slopes",  # §3.4.3, table 3.1
    "matching_a", "matching_b", "matching_a_modified_end",  # §4.4.2
    "gap", "gap_rotated_boards", "gap_raised", "barrier", "barrier_changed", "barrier_raised",  # §4.5.2
}


def test_the_thesis_terrains_are_registered():
    names = set(registry.registered_terrains())
    assert THESIS_TERRAINS <= names and {"rocks_board", "flat", "board_gallery"} <= names
    with pytest.raises(Exception, match="unknown terrain"):
        registry.terrain_path("lava")


@pytest.mark.parametrize("name", registry.registered_terrains())
def test_registered_terrain_invariants(name):
    path = registry.terrain_path(name)
    spec = load_terrain_spec(path)
    assert spec.name == name and spec.description
    assert parse_terrain_spec(json.loads(spec.to_json())) == spec
    hm = build_heightmap(spec)
    assert np.isfinite(hm.heights_m).all()
    assert -0.25 <= hm.min_height_m and hm.max_height_m <= 0.15 + MAX_RELIEF_M
    assert hm.content_hash() == build_heightmap(load_terrain_spec(path)).content_hash()  # deterministic
    # Obstacles: no feature rises more than the programme's 10.7 cm above its board, nor above the
    # highest neighbouring board level; boards are LittleDog-sized.
    for board, cells in zip(spec.boards, board_cells(spec, hm)):
        assert board.size_m == (BOARD_SIZE_M, BOARD_SIZE_M)
        if cells.any():
            assert hm.heights_m[cells].max() - board.elevation_m <= TARGET_OBSTACLE_M + 1e-12, board
    levels = [b.elevation_m for b in spec.boards] + [spec.floor_m]
    assert hm.max_height_m - min(levels) <= 0.15
    assert hm.resolution_m == 0.005


def test_modified_terrains_differ_where_the_thesis_says():
    a = build_heightmap(registry.load_registered("matching_a"))
    m = build_heightmap(registry.load_registered("matching_a_modified_end"))
    assert a.shape == m.shape
    changed = np.any(a.heights_m != m.heights_m, axis=0)
    assert not changed[: 3 * 122].any() and changed[3 * 122 + 1:].any()  # only the last board changed
    gap, rotated = (build_heightmap(registry.load_registered(n)) for n in ("gap", "gap_rotated_boards"))
    assert gap.min_height_m == rotated.min_height_m == -0.1 and gap.max_height_m == rotated.max_height_m == 0.0
    raised = registry.load_registered("gap_raised")
    assert [b.elevation_m for b in raised.boards] == [0.0, 0.04, 0.0]
    kinds = {b.params.profile for b in registry.load_registered("barrier_changed").boards if b.type == "barrier"}
    assert kinds == {"box", "trapezoid"}
    assert math.isclose(build_heightmap(registry.load_registered("barrier_raised")).max_height_m, 0.13)
    assert set(BOARD_TYPES) == {b.type for b in registry.load_registered("board_gallery").boards}
