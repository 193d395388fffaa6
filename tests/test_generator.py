"""The random maze generator and pools (thesis §2.4: 30 training + 10 test mazes)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stack.errors import InvalidInputError, NoSolutionError, StackError
from stack.maze.generator import (
    DIFFICULTIES,
    GeneratorConfig,
    MazeGenerationError,
    generate_maze,
    generate_maze_with_stats,
    generate_pool,
    goal_path,
)
from stack.maze.geometry import MazeGeometry
from stack.maze.layout import load_maze, parse_maze


def _check_maze(maze, config: GeneratorConfig) -> None:
    # (a) the loader accepts its own document
    again = parse_maze(json.loads(maze.to_json()))
    assert again.content_hash() == maze.content_hash()
    assert maze.width_m == config.width_m and maze.height_m == config.height_m
    geometry = MazeGeometry(maze)
    points = np.array([maze.start_m, maze.goal.center_m])
    assert geometry.is_legal(points).all()
    # start and goal clear of holes by a few ball radii
    rim, _, _ = geometry.closest_hole(points)
    assert (rim >= config.start_goal_hole_clearance_m - 1e-9).all()
    # (b) reachable and (c) path length in bounds
    path = goal_path(maze, resolution_m=config.resolution_m, hole_margin_m=config.hole_margin_m)
    assert path is not None
    assert config.min_path_m <= path.length_m <= config.max_path_m
    lo, hi = config.profile.holes
    assert lo <= len(maze.holes) <= hi
    assert all(h.radius_m == config.hole_radius_m for h in maze.holes)


@pytest.mark.parametrize("difficulty", DIFFICULTIES)
@pytest.mark.parametrize("seed", range(15))
def test_generated_mazes_are_valid(seed, difficulty):
    config = GeneratorConfig(seed=seed, difficulty=difficulty)
    _check_maze(generate_maze(config), config)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(min_value=0, max_value=2**63 - 1), difficulty=st.sampled_from(DIFFICULTIES))
def test_any_seed_gives_a_valid_maze(seed, difficulty):
    config = GeneratorConfig(seed=seed, difficulty=difficulty)
    _check_maze(generate_maze(config), config)


def test_same_seed_same_json_and_different_seeds_differ():
    a = generate_maze(GeneratorConfig(seed=7, difficulty="hard"), name="m")
    b = generate_maze(GeneratorConfig(seed=7, difficulty="hard"), name="m")
    c = generate_maze(GeneratorConfig(seed=8, difficulty="hard"), name="m")
    assert a.to_json() == b.to_json()
    assert a.to_json() != c.to_json()


def test_difficulty_orders_hole_counts_and_passages():
    counts = {d: np.mean([len(generate_maze(GeneratorConfig(seed=s, difficulty=d)).holes) for s in range(5)])
              for d in DIFFICULTIES}
    assert counts["easy"] < counts["medium"] < counts["hard"]


def test_default_name_and_stats():
    result = generate_maze_with_stats(GeneratorConfig(seed=3, difficulty="easy"))
    assert result.maze.name == "generated_easy_3"
    assert result.attempts >= 1
    assert result.path_length_m == pytest.approx(goal_path(result.maze).length_m)


def test_impossible_bounds_exhaust_the_attempts():
    config = GeneratorConfig(seed=0, min_path_m=5.0, max_path_m=6.0, max_attempts=3)
    with pytest.raises(MazeGenerationError) as info:
        generate_maze(config)
    assert isinstance(info.value, NoSolutionError) and isinstance(info.value, StackError)
    assert info.value.attempts == 3
    assert "3 attempts" in str(info.value)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"difficulty": "brutal"}, "difficulty"),
        ({"seed": -1}, "seed"),
        ({"min_path_m": 0.5, "max_path_m": 0.4}, "max_path_m"),
        ({"hole_radius_m": 0.005}, "hole_radius_m"),
        ({"max_attempts": 0}, "max_attempts"),
        ({"width_m": 0.0}, "width_m"),
    ],
)
def test_bad_config_is_refused(kwargs, field):
    with pytest.raises(InvalidInputError) as info:
        GeneratorConfig(**kwargs)
    assert info.value.field == field


def test_config_is_keyword_only_and_frozen():
    with pytest.raises(TypeError):
        GeneratorConfig(1)  # type: ignore[misc]
    config = GeneratorConfig()
    with pytest.raises(AttributeError):
        config.seed = 3  # type: ignore[misc]
    assert (config.width_m, config.height_m, config.max_path_m) == (0.289, 0.184, 0.40)


def test_small_pool_names_and_reproducibility(tmp_path):
    paths = generate_pool(train=3, test=2, seed=11, out_dir=tmp_path / "p", difficulty="easy")
    names = [p.name for p in paths]
    assert names == ["train_00.json", "train_01.json", "train_02.json", "test_00.json", "test_01.json"]
    assert sorted(q.name for q in (tmp_path / "p").iterdir()) == sorted(names + ["pool.json"])
    mazes = [load_maze(p) for p in paths]
    assert [m.name for m in mazes] == [
        "pool11_train_00", "pool11_train_01", "pool11_train_02", "pool11_test_00", "pool11_test_01"
    ]
    assert len({m.content_hash() for m in mazes}) == 5
    manifest = json.loads((tmp_path / "p" / "pool.json").read_text())
    assert manifest["seed"] == 11 and manifest["difficulty"] == "easy"
    assert (manifest["train"], manifest["test"]) == (3, 2)
    for entry, maze in zip(manifest["mazes"], mazes):
        assert entry["content_hash"] == maze.content_hash()
        assert 0.15 <= entry["path_length_m"] <= 0.40
        # Each pool maze can be regenerated on its own from its recorded seed.
        alone = generate_maze(GeneratorConfig(seed=entry["seed"], difficulty="easy"), name=entry["name"])
        assert alone.to_json() == maze.to_json()

    other = generate_pool(train=3, test=2, seed=11, out_dir=tmp_path / "q", difficulty="easy")
    for p, q in zip(paths, other):
        assert p.read_bytes() == q.read_bytes()
    assert (tmp_path / "p" / "pool.json").read_bytes() == (tmp_path / "q" / "pool.json").read_bytes()

    # Test mazes do not depend on the number of training mazes.
    fewer = generate_pool(train=1, test=2, seed=11, out_dir=tmp_path / "r", difficulty="easy")
    assert fewer[-1].read_bytes() == paths[-1].read_bytes()


def test_pool_refuses_to_overwrite_different_content(tmp_path):
    out = tmp_path / "pool"
    generate_pool(train=2, test=1, seed=1, out_dir=out, difficulty="easy")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    # Same pool again: accepted, nothing changes.
    generate_pool(train=2, test=1, seed=1, out_dir=out, difficulty="easy")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    with pytest.raises(InvalidInputError) as info:
        generate_pool(train=2, test=1, seed=2, out_dir=out, difficulty="easy")
    assert info.value.field == "out_dir"
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # overwrite=True replaces the pool and removes stale maze files.
    generate_pool(train=1, test=1, seed=2, out_dir=out, difficulty="easy", overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == ["pool.json", "test_00.json", "train_00.json"]
    assert json.loads((out / "pool.json").read_text())["seed"] == 2


def test_pool_refuses_a_foreign_non_empty_directory(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(InvalidInputError):
        generate_pool(train=1, test=1, seed=0, out_dir=tmp_path)
    generate_pool(train=1, test=1, seed=0, out_dir=tmp_path, overwrite=True)
    assert (tmp_path / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("kwargs", [{"train": -1}, {"train": 0, "test": 0}, {"seed": -3}, {"difficulty": "x"}])
def test_pool_bad_arguments(tmp_path, kwargs):
    args = {"train": 1, "test": 1, "seed": 0, "out_dir": tmp_path / "x"}
    args.update(kwargs)
    with pytest.raises(InvalidInputError):
        generate_pool(**args)


def test_full_thesis_pool(tmp_path):
    paths = generate_pool(seed=2008, out_dir=tmp_path)
    assert len(paths) == 40
    assert [p.name for p in paths[:30]] == [f"train_{i:02d}.json" for i in range(30)]
    assert [p.name for p in paths[30:]] == [f"test_{i:02d}.json" for i in range(10)]
    manifest = json.loads((tmp_path / "pool.json").read_text())
    assert len(manifest["mazes"]) == 40
    assert all(0.15 <= e["path_length_m"] <= 0.40 for e in manifest["mazes"])
