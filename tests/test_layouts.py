"""Invariants of every registered maze layout (dm_control style), and maze A vs maze B
(thesis §3.3.2, fig. 3.3). Measures: ``stack.maze.generator.route_metrics``, documented in
``docs/maze_layouts.md``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stack.errors import InvalidInputError
from stack.maze.generator import goal_path, route_metrics
from stack.maze.geometry import MazeGeometry
from stack.maze.layout import load_maze
from stack.maze.registry import MAZES_DIR, load_registered, maze_path, registered_mazes

BALL_DIAMETER_M = 2 * 0.0064
MAZES = registered_mazes()


def test_registry_lists_the_two_layouts():
    assert MAZES == sorted(MAZES)
    assert {"maze_a", "maze_b"} <= set(MAZES)
    assert maze_path("maze_a") == MAZES_DIR / "maze_a.json"


def test_unknown_name_names_the_field_and_the_known_mazes():
    with pytest.raises(InvalidInputError) as info:
        load_registered("maze_z")
    assert info.value.field == "maze"
    assert "maze_a" in str(info.value) and "maze_b" in str(info.value)


@pytest.mark.parametrize("name", MAZES)
def test_loads_and_is_a_thesis_sized_board(name):
    maze = load_registered(name)
    assert maze.name == name
    assert maze.width_m == pytest.approx(0.289) and maze.height_m == pytest.approx(0.184)
    assert maze.ball.radius_m == pytest.approx(0.0064) and maze.ball.mass_kg == pytest.approx(0.0084)
    # Round trip: the file is exactly what save_maze writes.
    assert maze_path(name).read_text(encoding="utf-8") == maze.to_json()
    assert json.loads(maze_path(name).read_text())["format"] == "stack-maze/1"


@pytest.mark.parametrize("name", MAZES)
def test_holes_can_swallow_the_ball_and_walls_are_typical(name):
    maze = load_registered(name)
    for hole in maze.holes:
        assert maze.ball.radius_m < hole.radius_m <= 0.010
    for wall in maze.walls:
        assert 0.003 <= wall.thickness_m <= 0.008


@pytest.mark.parametrize("name", MAZES)
def test_start_and_goal_are_legal_and_clear(name):
    maze = load_registered(name)
    geometry = MazeGeometry(maze)
    points = np.array([maze.start_m, maze.goal.center_m])
    assert geometry.is_legal(points).all()
    # A few ball radii from every hole rim: not lost at the start, goal not next to a hole.
    rim, _, _ = geometry.closest_hole(points)
    assert (rim >= 3 * maze.ball.radius_m).all()
    assert not geometry.in_goal(points[:1])[0]


@pytest.mark.parametrize("name", MAZES)
def test_goal_reachable_with_clearance_beside_holes(name):
    maze = load_registered(name)
    path = goal_path(maze, resolution_m=0.002, hole_margin_m=0.003)
    assert path is not None
    assert 0.15 <= path.length_m <= 1.0
    geometry = MazeGeometry(maze)
    assert geometry.is_legal(path.points_m).all()
    # >= 2.5 mm between every hole rim and the whole route is possible (drivable under noise).
    metrics = route_metrics(maze)
    assert metrics.hole_bottleneck_m >= 0.0025


def test_maze_b_is_an_advanced_board():
    metrics = route_metrics(load_registered("maze_b"))
    assert metrics.holes >= 20
    assert metrics.holes_near_route >= 20  # rims within 20 mm of the route
    # A passage no wider than three ball diameters (38.4 mm) on the route, and one that every
    # route must pass.
    assert metrics.narrowest_passage_m <= 3 * BALL_DIAMETER_M
    assert metrics.bottleneck_gap_m <= 3 * BALL_DIAMETER_M
    # The route passes close to holes, but not too close to drive.
    assert 0.0025 <= metrics.hole_bottleneck_m <= 0.010


def test_maze_a_is_a_beginner_board():
    maze = load_registered("maze_a")
    metrics = route_metrics(maze)
    assert 6 <= metrics.holes <= 10
    assert len(maze.walls) <= 8
    assert metrics.narrowest_passage_m > 3 * BALL_DIAMETER_M
    assert metrics.hole_bottleneck_m >= 0.015


def test_maze_a_is_easier_than_maze_b():
    a = route_metrics(load_registered("maze_a"))
    b = route_metrics(load_registered("maze_b"))
    assert a.holes < b.holes
    assert a.holes_near_route < b.holes_near_route
    assert a.hole_bottleneck_m > b.hole_bottleneck_m
    assert a.min_hole_clearance_m > b.min_hole_clearance_m
    assert a.narrowest_passage_m > b.narrowest_passage_m
    assert a.length_m < b.length_m


def test_passage_width_of_a_straight_corridor():
    # The measure on a known corridor: two walls 30 mm apart (surface to surface).
    from stack.maze.generator import passage_widths
    from stack.maze.layout import parse_maze

    doc = {
        "format": "stack-maze/1",
        "name": "corridor",
        "board": {"width": 0.2, "height": 0.1},
        "walls": [
            {"from": [0.02, 0.0325], "to": [0.18, 0.0325], "thickness": 0.005},
            {"from": [0.02, 0.0675], "to": [0.18, 0.0675], "thickness": 0.005},
        ],
        "holes": [],
        "start": [0.01, 0.05],
        "goal": {"center": [0.19, 0.05], "radius": 0.008},
    }
    maze = parse_maze(doc)
    xs = np.linspace(0.05, 0.15, 11)
    widths = passage_widths(maze, np.stack([xs, np.full_like(xs, 0.051)], axis=1))
    assert widths == pytest.approx(np.full(11, 0.030), abs=1e-6)


def test_a_registered_file_is_loadable_by_path():
    for name in MAZES:
        assert load_maze(maze_path(name)).content_hash() == load_registered(name).content_hash()
