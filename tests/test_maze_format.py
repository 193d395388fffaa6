"""The stack-maze/1 loader: validation, errors naming the field, property-based malformed input."""

from __future__ import annotations

import copy
import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stack.errors import MazeFormatError
from stack.maze import load_maze, parse_maze

VALID = {
    "format": "stack-maze/1",
    "name": "maze_a",
    "board": {"width": 0.289, "height": 0.184},
    "ball": {"radius": 0.0064, "mass": 0.0084},
    "walls": [{"from": [0.10, 0.0], "to": [0.10, 0.12], "thickness": 0.005}],
    "holes": [{"center": [0.05, 0.14], "radius": 0.008}],
    "start": [0.02, 0.02],
    "goal": {"center": [0.26, 0.16], "radius": 0.012},
}


def doc(**changes):
    d = copy.deepcopy(VALID)
    d.update(changes)
    return d


def test_the_issue_example_loads_and_round_trips():
    maze = parse_maze(VALID)
    assert maze.summary() == "maze_a (1 walls, 1 holes)"
    assert parse_maze(maze.to_dict()) == maze
    assert parse_maze(json.loads(maze.to_json())).content_hash() == maze.content_hash()


def test_ball_is_optional_with_the_documented_defaults():
    d = doc()
    del d["ball"]
    maze = parse_maze(d)
    assert (maze.ball.radius_m, maze.ball.mass_kg) == (0.0064, 0.0084)


def test_empty_walls_and_holes_are_allowed():
    assert parse_maze(doc(walls=[], holes=[])).summary() == "maze_a (0 walls, 0 holes)"


@pytest.mark.parametrize(
    "mutate, field, reason",
    [
        (lambda d: d.update(format="stack-maze/2"), "format", "must be"),
        (lambda d: d.pop("goal"), "goal", "missing"),
        (lambda d: d.update(extra=1), "extra", "unknown key"),
        (lambda d: d["board"].update(depth=1), "board.depth", "unknown key"),
        (lambda d: d["board"].update(width=True), "board.width", "must be a number"),
        (lambda d: d["board"].update(width=-0.2), "board.width", "positive"),
        (lambda d: d["board"].update(width="0.2"), "board.width", "must be a number"),
        (lambda d: d["ball"].update(radius=0), "ball.radius", "positive"),
        (lambda d: d["walls"][0].update(thickness=float("nan")), "walls[0].thickness", "finite"),
        (lambda d: d["walls"][0].update(to=[0.1]), "walls[0].to", "two numbers"),
        (lambda d: d["walls"][0].update(to=[0.1, 0.5]), "walls[0].to", "on the board"),
        (lambda d: d["holes"][0].pop("radius"), "holes[0].radius", "missing"),
        (lambda d: d["holes"][0].update(center=[0.05, False]), "holes[0].center[1]", "must be a number"),
        (lambda d: d.update(walls={}), "walls", "must be a list"),
        (lambda d: d.update(start=[0.5, 0.02]), "start", "on the board"),
        (lambda d: d.update(start=[0.10, 0.05]), "start", "not a legal ball position"),
        (lambda d: d.update(start=[0.003, 0.05]), "start", "not a legal ball position"),
        (lambda d: d.update(start=[0.05, 0.142]), "start", "inside holes[0]"),
        (lambda d: d["goal"].update(center=[0.1, 0.1]), "goal.center", "not a legal ball position"),
        (lambda d: d["goal"].update(center=[0.05, 0.14]), "goal.center", "inside holes[0]"),
        (lambda d: d["goal"].update(radius=float("inf")), "goal.radius", "finite"),
        (lambda d: d.update(name=""), "name", "non-empty"),
        (lambda d: d.update(name=3), "name", "non-empty"),
    ],
)
def test_invalid_documents_name_the_field(mutate, field, reason):
    d = doc()
    mutate(d)
    with pytest.raises(MazeFormatError) as info:
        parse_maze(d, source="x.json")
    err = info.value
    assert err.field == field
    assert reason in str(err)
    assert str(err).startswith("x.json: ")
    assert "\n" not in err.one_line()


def test_load_maze_reports_file_problems(tmp_path):
    with pytest.raises(MazeFormatError, match="no such file"):
        load_maze(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    with pytest.raises(MazeFormatError, match="invalid JSON at line 1"):
        load_maze(bad)
    nan = tmp_path / "nan.json"
    nan.write_text(json.dumps(VALID).replace("0.289", "NaN"))
    with pytest.raises(MazeFormatError, match="NaN"):
        load_maze(nan)
    with pytest.raises(MazeFormatError, match="directory"):
        load_maze(tmp_path)


# ------------------------------------------------------------------ property-based
json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-5, 5) | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=4),
    lambda children: st.lists(children, max_size=3) | st.dictionaries(st.text(max_size=6), children, max_size=3),
    max_leaves=12,
)


@settings(max_examples=400, deadline=None)
@given(json_values)
def test_arbitrary_json_is_rejected_cleanly(value):
    with pytest.raises(MazeFormatError):
        parse_maze(value)


def _paths(obj, prefix=()):
    """Every (container, key) location inside a document."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield obj, k
            yield from _paths(v)
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield obj, i
            yield from _paths(v)


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_mutated_documents_either_load_or_raise_a_maze_format_error(data):
    d = doc()
    locations = list(_paths(d))
    container, key = data.draw(st.sampled_from(locations))
    action = data.draw(st.sampled_from(["replace", "delete", "add"]))
    if action == "replace":
        container[key] = data.draw(json_values)
    elif action == "delete":
        del container[key]
    elif isinstance(container, dict):
        container[data.draw(st.text(min_size=1, max_size=6))] = data.draw(json_values)
    else:
        container.append(data.draw(json_values))
    try:
        maze = parse_maze(d)
    except MazeFormatError as err:
        assert err.field and err.reason
        assert "\n" not in err.one_line()
        return
    # Whatever loaded is fully valid: finite positive sizes, legal start, round trip.
    assert maze.width_m > 0 and maze.height_m > 0
    assert all(math.isfinite(w.thickness_m) and w.thickness_m > 0 for w in maze.walls)
    assert parse_maze(maze.to_dict()) == maze


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(["board", "ball", "goal"]), st.sampled_from([True, False]))
def test_booleans_are_not_numbers(section, flag):
    d = doc()
    key = next(iter(d[section]))
    if section == "goal":
        key = "radius"
    d[section][key] = flag
    with pytest.raises(MazeFormatError, match="boolean"):
        parse_maze(d)
