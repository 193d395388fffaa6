"""The behaviour store (stack.store): round trips, binding, corrupt files, kill -9, concurrency.

Thesis §3.3.1 (trajectory library, segment discounts), §3.3.2 (model-update triplets), §3.4.2
(step library). The crash and concurrency tests run real subprocesses on a real SQLite file.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from stack.errors import InvalidInputError
from stack.store import (
    APPLICATION_ID,
    SCHEMA_VERSION,
    BehaviorStore,
    StoreBindingError,
    StoreBusyError,
    StoreError,
    StoreFormatError,
    format_info,
    library_info,
    maze_binding,
)

ROOT = Path(__file__).resolve().parents[1]
HASH_A = "1a2b3c4d" * 8
HASH_B = "5e6f7a8b" * 8
GOAL = {"center_m": [0.262, 0.16], "radius_m": 0.012}
BINDING = dict(domain="maze", layout_name="maze_a", layout_hash=HASH_A, goal=GOAL)


def trajectory(rng: np.random.Generator, T: int) -> dict[str, np.ndarray]:
    return {
        "states": rng.normal(size=(T + 1, 4)),
        "actions": rng.uniform(-0.007, 0.007, size=(T, 2)),
        "times": np.arange(T + 1) / 30.0,
    }


def snapshot(path: Path) -> tuple[bytes, int, list[str]]:
    """Bytes, mtime and the directory listing: what 'the file is unchanged' means."""
    return path.read_bytes(), path.stat().st_mtime_ns, sorted(os.listdir(path.parent))


def make_store(path: Path, n: int = 3, seed: int = 0) -> list[int]:
    rng = np.random.default_rng(seed)
    with BehaviorStore.create(path, **BINDING) as store:
        return [
            store.add_behavior(kind="trajectory", planner="astar", origin="initial", arrays=trajectory(rng, 20 + k))
            for k in range(n)
        ]


def assert_one_line_store_error(excinfo: pytest.ExceptionInfo, *, path: Path, contains: str) -> None:
    err = excinfo.value
    assert isinstance(err, StoreError) and isinstance(err, InvalidInputError) and err.exit_code == 2
    text = str(err)
    assert "\n" not in text and err.one_line() == text
    assert str(path) in text, text
    assert contains in text, text


# --------------------------------------------------------------------------- round trips


def test_round_trip_is_bit_exact_with_metadata_and_extra_arrays(tmp_path):
    path = tmp_path / "lib.sqlite"
    rng = np.random.default_rng(1)
    arrays = trajectory(rng, 40)
    arrays["states"][0] = [-0.0, 5e-324, np.finfo(float).max, -np.finfo(float).tiny]  # edge floats
    extra = {
        "action_origins": rng.normal(size=(40, 2)).astype(np.float32),  # widened to float64 exactly
        "bounces": np.arange(40, dtype=np.int32),
        "in_contact": rng.random(41) > 0.5,
        "scalar": np.float64(np.pi),
        "empty": np.zeros((0, 3)),
    }
    meta = {"cost": 12.5, "start": [0.05, 0.04, 0.0, 0.0], "planner_cfg": {"eps": 2.0, "ok": True, "note": None}}
    with BehaviorStore.create(path, **BINDING) as store:
        bid = store.add_behavior(
            kind="trajectory", planner="astar", origin="initial", arrays={**arrays, **extra}, meta=meta
        )
        bid2 = store.add_behavior(kind="trajectory", planner="rrt", origin="after_failure", arrays=trajectory(rng, 5))
    with BehaviorStore.open(path, **BINDING, readonly=True) as store:
        assert store.count() == 2 and store.ids() == [bid, bid2] and len(store) == 2
        got = store.get(bid)
        assert (got.kind, got.planner, got.origin, got.meta) == ("trajectory", "astar", "initial", meta)
        assert got.n_states == 41 and got.n_segments == 40 and got.created_at.endswith("Z")
        for name, value in {**arrays, **extra}.items():
            want = np.asarray(value)
            stored = got.arrays[name]
            assert stored.shape == want.shape, name
            if want.dtype.kind == "f":
                assert stored.dtype == np.float64 and stored.tobytes() == want.astype(np.float64).tobytes(), name
            else:
                assert np.array_equal(stored, want) and stored.dtype.kind == want.dtype.kind, name
        assert not got.arrays["states"].flags.writeable  # the library is read-only data
        assert [b.id for b in store.behaviors()] == [bid, bid2]
        assert [b.origin for b in store.behaviors(origin="after_failure")] == ["after_failure"]
        subset = store.get(bid, names=["states"])
        assert set(subset.arrays) == {"states"}
        assert store.binding.goal == GOAL and store.layout_hash == HASH_A and store.readonly


def test_many_behaviors_iterate_in_chunks_and_ints_become_floats(tmp_path):
    path = tmp_path / "lib.sqlite"
    with BehaviorStore.create(path, **BINDING) as store:
        ids = [
            store.add_behavior(
                kind="trajectory",
                planner="astar",
                origin="random_near_path",
                arrays={"states": np.full((3, 4), k), "actions": np.zeros((2, 2), int), "times": [0, 1, 2]},
            )
            for k in range(70)  # more than one read chunk (64)
        ]
        seen = list(store.behaviors("trajectory"))
        assert [b.id for b in seen] == ids
        assert all(b.arrays["states"].dtype == np.float64 and b.arrays["states"][0, 0] == k for k, b in enumerate(seen))
        assert store.info()["states"] == 210 and store.info()["pairs"] == 140


def test_discounts_accumulate_and_set(tmp_path):
    path = tmp_path / "lib.sqlite"
    a, b, _ = make_store(path)
    with BehaviorStore.open(path, **BINDING) as store:
        assert store.add_discount(a, 3, 1.0) == 1.0
        assert store.add_discount(a, 3, 0.25) == 1.25
        assert store.add_discounts([(a, 3), (a, 4), (b, 0), (b, 0)], 1.0) == 4
        store.set_discount(b, 7, 0.5)
    with BehaviorStore.open(path, readonly=True) as store:
        assert store.discounts() == {(a, 3): 2.25, (a, 4): 1.0, (b, 0): 2.0, (b, 7): 0.5}
        assert store.discounts(b) == {(b, 0): 2.0, (b, 7): 0.5}
        arr = store.discount_array(a)
        assert arr.shape == (20,) and arr[3] == 2.25 and arr[4] == 1.0 and arr.sum() == 3.25
        info = store.info()
        assert info["discounted_segments"] == 4 and info["discount_total"] == 5.75 and info["discount_max"] == 2.25


def test_triplets_round_trip(tmp_path):
    path = tmp_path / "lib.sqlite"
    make_store(path, n=1)
    rng = np.random.default_rng(2)
    s, d = rng.normal(size=(7, 4)), rng.normal(size=(7, 4))
    a, p = rng.normal(size=(7, 2)) * 1e-3, rng.normal(size=(7, 2))
    with BehaviorStore.open(path, **BINDING) as store:
        assert store.add_triplets(s, a, d, p, run="trial-1") == 7
        assert store.add_triplets(s[0], a[0], d[0]) == 1  # one sample as 1-D vectors, no previous action
        assert store.add_triplets(np.zeros((0, 4)), np.zeros((0, 2)), np.zeros((0, 4))) == 0
    with BehaviorStore.open(path, readonly=True) as store:
        tr = store.triplets()
        assert len(tr) == 8 and tr.runs == ("trial-1",) * 7 + (None,)
        assert tr.states.tobytes() == np.vstack([s, s[:1]]).tobytes()
        assert tr.actions.tobytes() == np.vstack([a, a[:1]]).tobytes()
        assert tr.deltas.tobytes() == np.vstack([d, d[:1]]).tobytes()
        assert tr.prev_actions[:7].tobytes() == p.tobytes() and np.isnan(tr.prev_actions[7]).all()
        assert len(store.triplets(run="trial-1")) == 7
        assert store.info()["triplets"] == 8


def test_dog_library_takes_arbitrary_arrays_and_checks_known_shapes(tmp_path):
    path = tmp_path / "dog.sqlite"
    rng = np.random.default_rng(3)
    step = {
        "times": np.linspace(0.0, 1.2, 25),
        "joint_angles": rng.normal(size=(25, 12)),
        "body_pose": rng.normal(size=(25, 7)),
        "stance": rng.normal(size=(4, 3)),
        "liftoff": rng.normal(size=3),
        "touchdown": rng.normal(size=3),
        "swept_volume": rng.normal(size=(10, 10)),
        "stance_legs": np.array([True, True, False, True]),
    }
    goal = {"position_m": [2.0, 0.0], "radius_m": 0.1}
    with BehaviorStore.create(path, domain="dog", layout_name="modular_rocks", layout_hash=HASH_B, goal=goal) as store:
        bid = store.add_behavior(
            kind="step", planner="footstep", origin="demonstration", arrays=step, meta={"leg": "FL"}
        )
        with pytest.raises(StoreError) as excinfo:
            short = {**step, "body_pose": np.zeros((24, 7))}
            store.add_behavior(kind="step", planner="footstep", origin="replan", arrays=short)
        assert excinfo.value.field == "arrays.body_pose" and "T=24" in str(excinfo.value)
        with pytest.raises(StoreError):
            store.add_behavior(kind="trajectory", planner="x", origin="replan", arrays=step)
        store.add_triplets(rng.normal(size=(3, 24)), rng.normal(size=(3, 12)), rng.normal(size=(3, 24)))
        with pytest.raises(StoreError) as excinfo:  # dims fixed by the first insert
            store.add_triplets(rng.normal(size=(3, 20)), rng.normal(size=(3, 12)), rng.normal(size=(3, 20)))
        assert excinfo.value.field == "states"
        store.add_discount(bid, 0, 1.0)
        with pytest.raises(StoreError):
            store.add_discount(bid, 1, 1.0)  # a step has a single segment
    with BehaviorStore.open(path, domain="dog", layout_hash=HASH_B, goal=goal, readonly=True) as store:
        got = store.get(bid)
        assert all(np.array_equal(got.arrays[k], np.asarray(v)) for k, v in step.items())
        assert store.triplets().states.shape == (3, 24)
        assert store.info()["pairs"] == 1


def test_add_behaviors_is_one_transaction_all_or_none(tmp_path):
    path = tmp_path / "many.sqlite"
    rng = np.random.default_rng(5)
    with BehaviorStore.create(path, **BINDING) as store:
        items = [dict(kind="trajectory", planner="astar", origin="initial", arrays=trajectory(rng, 5 + k),
                      meta={"k": k}) for k in range(4)]
        ids = store.add_behaviors(items)
        assert ids == sorted(ids) and len(set(ids)) == 4 and len(store) == 4
        bad = [*items[:2], dict(kind="trajectory", planner="astar", origin="initial",
                                arrays={**trajectory(rng, 5), "times": np.zeros(6)})]
        with pytest.raises(StoreError) as excinfo:
            store.add_behaviors(bad)
        assert excinfo.value.field.startswith("items[2].arrays.times"), excinfo.value.field
        assert len(store) == 4  # nothing of the refused batch was written
        with pytest.raises(StoreError) as excinfo:
            store.add_behaviors([{"kind": "trajectory"}])
        assert excinfo.value.field == "items[0]"
    with BehaviorStore.open(path, **BINDING, readonly=True) as store:
        got = [store.get(i) for i in ids]
        assert [g.meta["k"] for g in got] == [0, 1, 2, 3]
        assert all(np.array_equal(g.arrays["states"], it["arrays"]["states"]) for g, it in zip(got, items))


def test_info_library_info_and_format_info(tmp_path):
    path = tmp_path / "lib.sqlite"
    ids = make_store(path, n=2)
    with BehaviorStore.open(path) as store:
        arrays = trajectory(np.random.default_rng(5), 4)
        store.add_behavior(kind="trajectory", planner="rrt", origin="no_progress", arrays=arrays)
        store.add_discount(ids[0], 0, 1.0)
        store.add_triplets(np.zeros((2, 4)), np.zeros((2, 2)), np.zeros((2, 4)), run="r1")
    info = library_info(path)
    assert info["domain"] == "maze" and info["layout_name"] == "maze_a" and info["layout_hash"] == HASH_A
    assert info["goal"] == GOAL and info["schema_version"] == SCHEMA_VERSION
    assert info["behaviors"] == 3 and info["behaviors_by_kind"] == {"trajectory": 3}
    assert info["behaviors_by_origin"] == {"initial": 2, "no_progress": 1}
    assert info["planners"] == {"astar": 2, "rrt": 1}
    assert info["states"] == 21 + 22 + 5 and info["pairs"] == 20 + 21 + 4
    assert info["triplets"] == 2 and info["discounted_segments"] == 1
    assert info["file_size_bytes"] == path.stat().st_size and info["created_at"].endswith("Z")
    text = format_info(info)
    needles = ("maze_a", "1a2b3c4d1a2b…", "3 trajectories", "astar (2)", "48 (45 state-action pairs)", "triplets   2")
    for needle in needles:
        assert needle in text, (needle, text)
    json.dumps(info)  # plain data, printable as JSON by the CLI


def test_maze_binding_from_a_registered_maze(tmp_path):
    from stack.maze import registry

    maze = registry.load_registered("maze_a")
    binding = maze_binding(maze)
    assert binding["layout_hash"] == maze.content_hash() and binding["layout_name"] == maze.name
    path = tmp_path / "a.sqlite"
    BehaviorStore.create(path, **binding).close()
    BehaviorStore.open(path, **binding).close()
    other = registry.load_registered("maze_b")
    with pytest.raises(StoreBindingError) as excinfo:
        BehaviorStore.open(path, **maze_binding(other))
    text = str(excinfo.value)
    assert "library was built for maze 'maze_a' (hash " in text and "not 'maze_b'" in text


# --------------------------------------------------------------------------- refusals


@pytest.mark.parametrize(
    "changes, field, needle",
    [
        (
            dict(layout_hash=HASH_B),
            "layout_hash",
            "built for maze 'maze_a' (hash 1a2b3c4d1a2b…), not this version of it (hash 5e6f",
        ),
        (dict(layout_name="maze_b", layout_hash=HASH_B), "layout_hash", "not 'maze_b' (hash 5e6f7a8b5e6f…)"),
        (dict(layout_name="maze_b"), "layout_name", "not 'maze_b'"),
        (dict(domain="dog"), "domain", "library was built for domain 'maze', not 'dog'"),
        (dict(goal={"center_m": [0.262, 0.17], "radius_m": 0.012}), "goal", '"center_m":[0.262,0.17]'),
    ],
)
@pytest.mark.parametrize("readonly", [False, True])
def test_binding_refusals_leave_the_file_unchanged(tmp_path, changes, field, needle, readonly):
    path = tmp_path / "lib.sqlite"
    make_store(path)
    before = snapshot(path)
    with pytest.raises(StoreBindingError) as excinfo:
        BehaviorStore.open(path, **{**BINDING, **changes}, readonly=readonly)
    assert excinfo.value.field == field
    assert_one_line_store_error(excinfo, path=path, contains=needle)
    assert snapshot(path) == before


def test_binding_refusal_names_every_difference(tmp_path):
    path = tmp_path / "lib.sqlite"
    make_store(path)
    with pytest.raises(StoreBindingError) as excinfo:
        BehaviorStore.open(path, domain="dog", layout_hash=HASH_B, goal={"x": 1})
    text = str(excinfo.value)
    assert "domain 'maze'" in text and "hash 1a2b3c4d1a2b…" in text and 'goal {"center_m"' in text


def _unrelated_db(path: Path) -> None:
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE people (name TEXT)")
    conn.execute("INSERT INTO people VALUES ('ada')")
    conn.commit()
    conn.close()


def _bump_schema(path: Path) -> None:
    make_store(path)
    conn = sqlite3.connect(path)
    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    conn.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION + 1),))
    conn.commit()
    conn.close()


def _bump_meta_only(path: Path) -> None:
    make_store(path)
    conn = sqlite3.connect(path)
    conn.execute("UPDATE meta SET value = '7' WHERE key = 'schema_version'")
    conn.commit()
    conn.close()


def _tagged_but_empty(path: Path) -> None:  # right header tag, no tables
    conn = sqlite3.connect(path)
    conn.execute(f"PRAGMA application_id = {APPLICATION_ID}")
    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
    conn.execute("CREATE TABLE meta (key TEXT, value TEXT)")
    conn.commit()
    conn.close()


def _truncate(fraction: float):
    def make(path: Path) -> None:
        make_store(path, n=30)
        data = path.read_bytes()
        path.write_bytes(data[: int(len(data) * fraction)])

    return make


def _flip_page(path: Path) -> None:  # garbage in the middle of a b-tree page
    make_store(path, n=30)
    data = bytearray(path.read_bytes())
    rng = np.random.default_rng(7)
    data[4096 * 3 : 4096 * 3 + 512] = rng.bytes(512)
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    "make, needle",
    [
        (lambda p: p.write_bytes(np.random.default_rng(0).bytes(4096)), "not an SQLite database"),
        (lambda p: p.write_bytes(b""), "the file is empty"),
        (lambda p: p.write_text("hello\n"), "not an SQLite database"),
        (_unrelated_db, "an SQLite database of another application"),
        (_bump_schema, f"schema version {SCHEMA_VERSION + 1}; this code reads version {SCHEMA_VERSION}"),
        (_bump_meta_only, "meta.schema_version is '7'"),
        (_tagged_but_empty, "table 'behaviors' is missing"),
        (_truncate(0.5), "damaged: truncated"),
        (_truncate(0.01), "damaged: truncated"),
        (_truncate(0.0006), "truncated SQLite header"),
        (_flip_page, "damaged"),
    ],
    ids=[
        "random", "empty", "text", "unrelated-sqlite", "schema+1", "meta-version",
        "no-tables", "half", "one-page", "header-cut", "garbage-page",
    ],
)
def test_corrupt_or_foreign_files_are_refused_untouched(tmp_path, make, needle):
    path = tmp_path / "lib.sqlite"
    make(path)
    before = snapshot(path)
    for kwargs in ({}, {"readonly": True}, BINDING):
        with pytest.raises(StoreFormatError) as excinfo:
            BehaviorStore.open(path, **kwargs)
        assert_one_line_store_error(excinfo, path=path, contains=needle)
    with pytest.raises(StoreFormatError):
        library_info(path)
    assert snapshot(path) == before


def test_missing_path_directory_and_existing_file(tmp_path):
    with pytest.raises(StoreFormatError, match="no such file"):
        BehaviorStore.open(tmp_path / "nope.sqlite")
    with pytest.raises(StoreFormatError, match="not a regular file"):
        BehaviorStore.open(tmp_path)
    path = tmp_path / "lib.sqlite"
    make_store(path, n=2)
    before = snapshot(path)
    with pytest.raises(StoreError, match="already exists"):
        BehaviorStore.create(path, **BINDING)
    assert snapshot(path) == before
    with pytest.raises(StoreError, match="directory does not exist"):
        BehaviorStore.create(tmp_path / "no" / "lib.sqlite", **BINDING)
    with BehaviorStore.create(path, **{**BINDING, "layout_hash": HASH_B}, overwrite=True) as store:
        assert store.count() == 0 and store.layout_hash == HASH_B
    assert sorted(os.listdir(tmp_path)) == ["lib.sqlite"]  # no temporary files left behind
    with BehaviorStore.open_or_create(tmp_path / "new.sqlite", **BINDING) as store:
        arrays = trajectory(np.random.default_rng(0), 3)
        store.add_behavior(kind="trajectory", planner="p", origin="initial", arrays=arrays)
    with BehaviorStore.open_or_create(tmp_path / "new.sqlite", **BINDING) as store:
        assert store.count() == 1


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(domain="cat"), "domain"),
        (dict(layout_name=""), "layout_name"),
        (dict(layout_hash="has space"), "layout_hash"),
        (dict(goal=[1, 2]), "goal"),
        (dict(goal={"radius_m": float("nan")}), "goal.radius_m"),
    ],
)
def test_create_validates_the_binding_and_writes_nothing(tmp_path, kwargs, field):
    with pytest.raises(StoreError) as excinfo:
        BehaviorStore.create(tmp_path / "lib.sqlite", **{**BINDING, **kwargs})
    assert excinfo.value.field == field
    assert os.listdir(tmp_path) == []


def _bad_calls(rng: np.random.Generator) -> list[tuple[dict, str]]:
    good = trajectory(rng, 10)
    nan_states = good["states"].copy()
    nan_states[4, 2] = np.nan
    return [
        (dict(arrays={**good, "states": nan_states}), "arrays.states[4, 2]"),
        (dict(arrays={**good, "actions": np.full((10, 2), np.inf)}), "arrays.actions[0, 0]"),
        (dict(arrays={**good, "states": good["states"][:, :3]}), "arrays.states"),
        (dict(arrays={**good, "actions": good["actions"][:9]}), "arrays.actions"),
        (dict(arrays={**good, "times": good["times"][:10]}), "arrays.times"),
        (dict(arrays={**good, "times": good["times"][::-1].copy()}), "arrays.times[1]"),
        (dict(arrays={k: v for k, v in good.items() if k != "actions"}), "arrays.actions"),
        (dict(arrays={"states": np.zeros((1, 4)), "actions": np.zeros((0, 2)), "times": np.zeros(1)}), "arrays.states"),
        (dict(arrays={**good, "bad name": np.zeros(2)}), "arrays"),
        (dict(arrays={**good, "labels": np.array(["a", "b"])}), "arrays.labels"),
        (dict(arrays={**good, "ragged": [[1.0], [1.0, 2.0]]}), "arrays.ragged"),
        (dict(arrays={**good, "extra": np.array([1.0, np.nan])}), "arrays.extra[1]"),
        (dict(arrays=[1, 2]), "arrays"),
        (dict(arrays={}), "arrays"),
        (dict(kind="step"), "kind"),
        (dict(planner=""), "planner"),
        (dict(planner="a\nb"), "planner"),
        (dict(origin="After Failure"), "origin"),
        (dict(meta=[1]), "meta"),
        (dict(meta={"cost": float("inf")}), "meta.cost"),
        (dict(meta={1: "x"}), "meta"),
        (dict(meta={"x": object()}), "meta.x"),
    ]


def test_validation_errors_name_the_field_and_write_nothing(tmp_path):
    path = tmp_path / "lib.sqlite"
    ids = make_store(path, n=2)
    before = snapshot(path)
    rng = np.random.default_rng(4)
    base = dict(kind="trajectory", planner="astar", origin="initial", arrays=trajectory(rng, 10), meta={})
    with BehaviorStore.open(path, **BINDING) as store:
        for changes, field in _bad_calls(rng):
            with pytest.raises(StoreError) as excinfo:
                store.add_behavior(**{**base, **changes})
            assert excinfo.value.field == field, (changes.keys(), str(excinfo.value))
            assert "\n" not in str(excinfo.value)
        bad_discounts = [
            (lambda: store.add_discount(999, 0, 1.0), "behavior_id"),
            (lambda: store.add_discount(ids[0], 20, 1.0), "segment"),
            (lambda: store.add_discount(ids[0], -1, 1.0), "segment"),
            (lambda: store.add_discount(ids[0], 0, float("nan")), "amount"),
            (lambda: store.add_discount(ids[0], 0, -1.0), "amount"),
            (lambda: store.add_discount(ids[0], True, 1.0), "segment"),
            (lambda: store.add_discounts([(ids[0], 0), (ids[1], 99)], 1.0), "segment"),
            (lambda: store.add_discounts([(ids[0],)], 1.0), "segments[0]"),
            (lambda: store.set_discount(ids[0], 0, float("inf")), "value"),
            (lambda: store.add_triplets(np.zeros((3, 4)), np.zeros((2, 2)), np.zeros((3, 4))), "actions"),
            (lambda: store.add_triplets(np.zeros((3, 3)), np.zeros((3, 2)), np.zeros((3, 3))), "states"),
            (lambda: store.add_triplets(np.zeros((3, 4)), np.zeros((3, 2)), np.zeros((3, 2))), "deltas"),
            (lambda: store.add_triplets(np.full((3, 4), np.nan), np.zeros((3, 2)), np.zeros((3, 4))), "states[0, 0]"),
            (lambda: store.add_triplets(np.zeros((1, 4)), np.zeros((1, 2)), np.zeros((1, 4)), run="a\nb"), "run"),
            (lambda: store.get(12345), "behavior_id"),
        ]
        for call, field in bad_discounts:
            with pytest.raises(StoreError) as excinfo:
                call()
            assert excinfo.value.field == field, str(excinfo.value)
        assert store.count() == 2 and store.discounts() == {} and len(store.triplets()) == 0
    assert snapshot(path)[0] == before[0]  # not one byte written


def test_readonly_and_closed_stores_refuse_writes(tmp_path):
    path = tmp_path / "lib.sqlite"
    ids = make_store(path, n=1)
    before = snapshot(path)
    store = BehaviorStore.open(path, readonly=True)
    with pytest.raises(StoreError, match="read-only"):
        store.add_discount(ids[0], 0, 1.0)
    with pytest.raises(StoreError, match="read-only"):
        arrays = trajectory(np.random.default_rng(0), 3)
        store.add_behavior(kind="trajectory", planner="a", origin="initial", arrays=arrays)
    store.close()
    store.close()
    with pytest.raises(StoreError, match="closed"):
        store.count()
    assert snapshot(path) == before


def test_a_writer_waits_for_the_lock_then_gives_up_cleanly(tmp_path):
    path = tmp_path / "lib.sqlite"
    ids = make_store(path, n=1)
    other = sqlite3.connect(path, isolation_level=None)
    other.execute("BEGIN IMMEDIATE")  # another process holds the write lock
    try:
        with BehaviorStore.open(path, busy_timeout_s=0.2) as store:
            started = time.monotonic()
            with pytest.raises(StoreBusyError) as excinfo:
                store.add_discount(ids[0], 0, 1.0)
            assert time.monotonic() - started >= 0.15 and "locked by another process" in str(excinfo.value)
    finally:
        other.execute("ROLLBACK")
        other.close()
    with BehaviorStore.open(path) as store:
        assert store.discounts() == {}
        assert store.add_discount(ids[0], 0, 1.0) == 1.0


def test_damaged_blob_is_reported_on_read(tmp_path):
    path = tmp_path / "lib.sqlite"
    ids = make_store(path, n=2)
    conn = sqlite3.connect(path)
    conn.execute(
        "UPDATE behavior_arrays SET data = zeroblob(length(data)) WHERE behavior_id = ? AND name = 'states'", (ids[1],)
    )
    conn.commit()
    conn.close()
    with BehaviorStore.open(path, readonly=True) as store:
        store.get(ids[0])
        with pytest.raises(StoreFormatError) as excinfo:
            list(store.behaviors())
        assert excinfo.value.field == f"behaviors[{ids[1]}].arrays.states" and "CRC-32" in str(excinfo.value)


# --------------------------------------------------------------------------- crash safety

WORKER = r"""
import sys, numpy as np
from stack.store import BehaviorStore
import os, time
path, tag, n, T0 = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
go = sys.argv[5] if len(sys.argv) > 5 else None
pause_s = float(sys.argv[6]) if len(sys.argv) > 6 else 0.0  # "planning time" between commits
BINDING = dict(domain="maze", layout_name="maze_a", layout_hash="1a2b3c4d" * 8,
               goal={"center_m": [0.262, 0.16], "radius_m": 0.012})
def arrays(tag, i):
    rng = np.random.default_rng([sum(map(ord, tag)), i])
    T = T0 + 37 * (i % 7)
    return {"states": rng.normal(size=(T + 1, 4)), "actions": rng.normal(size=(T, 2)),
            "times": np.arange(T + 1) / 30.0, "noise": rng.normal(size=(T, 8))}
with BehaviorStore.open(path, **BINDING) as store:
    if go:  # start together with the other writer
        print("ready", flush=True)
        while not os.path.exists(go):
            time.sleep(0.001)
    last = None
    for i in range(n):
        bid = store.add_behavior(kind="trajectory", planner="worker-" + tag, origin="after_failure",
                                 arrays=arrays(tag, i), meta={"tag": tag, "i": i})
        if last is not None:
            store.add_discount(last, 0, 1.0)
        store.add_triplets(np.full((5, 4), i, float), np.zeros((5, 2)), np.ones((5, 4)), run=tag)
        last = bid
        print(bid, tag, i, flush=True)
        time.sleep(pause_s)
"""


def expected_arrays(tag: str, i: int, T0: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng([sum(map(ord, tag)), i])
    T = T0 + 37 * (i % 7)
    return {
        "states": rng.normal(size=(T + 1, 4)),
        "actions": rng.normal(size=(T, 2)),
        "times": np.arange(T + 1) / 30.0,
        "noise": rng.normal(size=(T, 8)),
    }


def start_worker(
    path: Path, tag: str, n: int, T0: int, go: Path | None = None, pause_s: float = 0.0
) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.Popen(
        [sys.executable, "-c", WORKER, str(path), tag, str(n), str(T0), *([str(go), str(pause_s)] if go else [])],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )


def parse_committed(lines: list[str]) -> dict[int, tuple[str, int]]:
    out = {}
    for line in lines:
        if line.endswith("\n") and line != "ready\n":  # a line cut by the kill is not a confirmation
            bid, tag, i = line.split()
            out[int(bid)] = (tag, int(i))
    return out


def check_library(path: Path, confirmed: dict[int, tuple[str, int]], T0: int) -> int:
    """Every confirmed id present and bit-exact; every stored behaviour intact; file sound."""
    with BehaviorStore.open(path, **BINDING, readonly=True) as store:
        assert store.integrity_check() == ["ok"]
        stored = {b.id: b for b in store.behaviors()}
        assert set(confirmed) <= set(stored), sorted(set(confirmed) - set(stored))
        for bid, b in stored.items():
            tag, i = b.meta["tag"], b.meta["i"]
            if bid in confirmed:
                assert confirmed[bid] == (tag, i)
            want = expected_arrays(tag, i, T0)
            assert set(b.arrays) == set(want)
            assert all(b.arrays[k].tobytes() == v.tobytes() for k, v in want.items()), bid
        assert len(store.triplets()) % 5 == 0  # triplet batches are all-or-nothing
        return len(stored)


def needs_rollback(path: Path) -> bool:
    """Whether SQLite sees a hot journal (an interrupted transaction), asked without writing."""
    conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        conn.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()
        return False
    except sqlite3.OperationalError as exc:
        assert getattr(exc, "sqlite_errorname", "SQLITE_READONLY_ROLLBACK") == "SQLITE_READONLY_ROLLBACK", exc
        return True
    finally:
        conn.close()


def test_kill_9_at_random_moments_loses_nothing_committed(tmp_path):
    path = tmp_path / "lib.sqlite"
    BehaviorStore.create(path, **BINDING).close()
    rng = np.random.default_rng(int(os.environ.get("STORE_KILL_SEED", "20080101")))
    T0 = 400
    confirmed: dict[int, tuple[str, int]] = {}
    journals = hot = 0
    for round_ in range(int(os.environ.get("STORE_KILL_ROUNDS", "6"))):
        proc = start_worker(path, f"k{round_}", 10_000, T0)
        lines: list[str] = []
        wait_for = int(rng.integers(1, 6))
        while len(lines) < wait_for:
            line = proc.stdout.readline()
            assert line, proc.stderr.read()
            lines.append(line)
        time.sleep(float(rng.uniform(0.0, 0.03)))
        proc.send_signal(signal.SIGKILL)
        out, _ = proc.communicate(timeout=30)
        assert proc.returncode == -signal.SIGKILL
        lines += out.splitlines(keepends=True)
        confirmed.update(parse_committed(lines))
        journals += Path(str(path) + "-journal").exists()
        hot += needs_rollback(path)
        total = check_library(path, confirmed, T0)
        assert total >= len(confirmed)
    # A journal left by the last kill is either hot (rolled back by the open above) or empty and
    # harmless; the next commit of a writer removes it.
    with BehaviorStore.open(path, **BINDING) as store:
        store.add_discount(min(confirmed), 0, 1.0)
    assert not Path(str(path) + "-journal").exists()
    print(f"{len(confirmed)} confirmed trajectories; {journals} kills left a journal, {hot} of them hot (rolled back)")


def test_interrupted_transaction_with_a_hot_journal_is_rolled_back(tmp_path):
    """A writer killed while its pages are already in the file: the next open rolls it back."""
    path = tmp_path / "lib.sqlite"
    ids = make_store(path, n=5)
    code = (
        "import sqlite3, sys, time\n"
        "c = sqlite3.connect(sys.argv[1], isolation_level=None)\n"
        "c.execute('PRAGMA cache_size=2')\n"  # spill dirty pages into the file before commit
        "c.execute('BEGIN IMMEDIATE')\n"
        "c.execute('UPDATE behavior_arrays SET data = zeroblob(length(data))')\n"
        "c.execute(\"UPDATE meta SET value = 'x' WHERE key = 'domain'\")\n"
        "print('ready', flush=True)\n"
        "time.sleep(60)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code, str(path)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline() == "ready\n"
    proc.kill()
    proc.wait()
    assert Path(str(path) + "-journal").exists()
    with BehaviorStore.open(path, **BINDING, readonly=True) as store:
        assert store.ids() == ids and store.integrity_check() == ["ok"]
        assert all(b.arrays["states"].any() for b in store.behaviors())
    assert not Path(str(path) + "-journal").exists()


@pytest.mark.parametrize("pause_s", [0.0, 0.01], ids=["back-to-back", "with-planning-pauses"])
def test_two_processes_append_concurrently(tmp_path, pause_s):
    path = tmp_path / "lib.sqlite"
    BehaviorStore.create(path, **BINDING).close()
    T0, n = 30, 40
    go = tmp_path / "go"
    # Writers pause 10 ms between trajectories (planning time); SQLite's busy handler is a
    # polling sleep, not a queue, so a writer committing back to back could starve the other.
    procs = [start_worker(path, tag, n, T0, go, pause_s=pause_s) for tag in ("left", "right")]
    for p in procs:
        assert p.stdout.readline() == "ready\n", p.stderr.read()
    go.touch()
    counts: list[int] = []
    stop = threading.Event()

    def reader() -> None:  # a third party reading while both write
        with BehaviorStore.open(path, readonly=True) as store:
            while not stop.is_set():
                counts.append(store.count())
                for _ in store.behaviors(names=["times"]):
                    pass
                time.sleep(0.005)

    thread = threading.Thread(target=reader)
    thread.start()
    outputs = [p.communicate(timeout=120) for p in procs]
    stop.set()
    thread.join()
    for p, (out, err) in zip(procs, outputs):
        assert p.returncode == 0, err
    confirmed = parse_committed([line for out, _ in outputs for line in out.splitlines(keepends=True)])
    assert len(confirmed) == 2 * n
    assert sorted(confirmed.values()) == sorted((tag, i) for tag in ("left", "right") for i in range(n))
    order = [confirmed[bid][0] for bid in sorted(confirmed)]
    switches = sum(a != b for a, b in zip(order, order[1:]))
    if pause_s > 0:
        assert switches >= 2, "the two writers did not interleave"
    print(f"{2 * n} trajectories from two writers, {switches} switches between them, {len(counts)} reads meanwhile")
    assert check_library(path, confirmed, T0) == 2 * n
    assert counts == sorted(counts) and counts[-1] <= 2 * n
    info = library_info(path)
    assert info["triplets"] == 2 * n * 5 and info["discounted_segments"] == 2 * (n - 1)
    assert info["planners"] == {"worker-left": n, "worker-right": n}
