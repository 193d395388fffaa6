"""The `stack maze ...` command-line contract (exit codes, one-line errors, JSON output)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stack.maze import registry
from stack.maze.trace import load_trace

ROOT = Path(__file__).resolve().parents[1]
STACK = [sys.executable, "-m", "stack"]


def run(*args, check_rc=None):
    proc = subprocess.run([*STACK, *map(str, args)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    if check_rc is not None:
        assert proc.returncode == check_rc, (proc.returncode, proc.stdout, proc.stderr)
    return proc


def assert_one_line_error(proc, rc=2):
    assert proc.returncode == rc, (proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert lines[0].startswith("error: ")
    return lines[0]


def test_console_script_and_module_agree():
    exe = Path(sys.executable).parent / "stack"
    a = subprocess.run([str(exe), "maze", "check", "maze_a"], capture_output=True, text=True, timeout=120)
    b = run("maze", "check", "maze_a")
    assert a.returncode == b.returncode == 0
    assert a.stdout == b.stdout == "ok: maze_a (5 walls, 8 holes)\n"


@pytest.mark.parametrize("name", registry.registered_mazes())
def test_check_every_registered_file(name):
    maze = registry.load_registered(name)
    proc = run("maze", "check", registry.maze_path(name), check_rc=0)
    assert proc.stdout == f"ok: {name} ({len(maze.walls)} walls, {len(maze.holes)} holes)\n"


def test_check_invalid_files(tmp_path):
    doc = json.loads(registry.maze_path("maze_a").read_text())
    doc["walls"][1]["thickness"] = True
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    line = assert_one_line_error(run("maze", "check", bad))
    assert "walls[1].thickness" in line and "boolean" in line
    assert_one_line_error(run("maze", "check", tmp_path / "nope.json"))
    (tmp_path / "garbage.json").write_text("[1, 2")
    assert "invalid JSON" in assert_one_line_error(run("maze", "check", tmp_path / "garbage.json"))


def test_bad_arguments_exit_2_with_one_line():
    assert_one_line_error(run("maze", "simulate", "maze_a", "--force", "0.001", "x", "--seconds", "1"))
    assert_one_line_error(run("maze", "simulate", "maze_a", "--force", "0.001", "0", "--seconds", "-1"))
    assert_one_line_error(run("maze", "simulate", "maze_a", "--force", "0.001", "0"))
    assert_one_line_error(run("maze", "simulate", "maze_a", "--force", "0", "0", "--seconds", "1", "--plant", "real"))
    assert_one_line_error(run("maze", "nonsense"))
    assert_one_line_error(run("maze", "show", "maze_a", "--out", "x.jpg"))


def test_simulate_json_timeout_hole_and_goal(tmp_path):
    # Timeout: a force below friction never moves the marble.
    out = json.loads(run("maze", "simulate", "maze_a", "--force", "0.0003", "0", "--seconds", "1", "--json", check_rc=0).stdout)
    assert out["outcome"] == "timeout" and out["t"] == pytest.approx(1.0)
    maze = registry.load_registered("maze_a")
    assert out["state"] == pytest.approx([*maze.start_m, 0.0, 0.0])
    assert out["bounces"] == 0
    # Goal on an empty board under a constant force: closed-form arrival time.
    doc = {
        "format": "stack-maze/1", "name": "open", "board": {"width": 0.289, "height": 0.184},
        "walls": [], "holes": [], "start": [0.02, 0.09], "goal": {"center": [0.2, 0.09], "radius": 0.01},
    }
    path = tmp_path / "open.json"
    path.write_text(json.dumps(doc))
    trace_file = tmp_path / "t.npz"
    out = json.loads(run("maze", "simulate", path, "--force", "0.002", "0", "--seconds", "5", "--json", "--trace", trace_file, check_rc=0).stdout)
    acc = (0.002 - 0.005 * 9.81 * 0.0084) / 0.0084
    assert out["outcome"] == "goal"
    assert out["t"] == pytest.approx(math.sqrt(2 * (0.19 - 0.02) / acc), abs=1e-9)
    assert out["state"][0] == pytest.approx(0.19, abs=1e-9)
    trace = load_trace(trace_file)
    assert trace.outcome == "goal" and trace.t[-1] == pytest.approx(out["t"])
    # Hole: drive into maze B's holes.
    out = json.loads(run("maze", "simulate", "maze_b", "--force", "0.004", "0", "--seconds", "10", "--json", check_rc=0).stdout)
    assert out["outcome"] == "hole"
    mb = registry.load_registered("maze_b")
    d = np.hypot(mb.holes_array[:, 0] - out["state"][0], mb.holes_array[:, 1] - out["state"][1]) - mb.holes_array[:, 2]
    assert d.min() == pytest.approx(0.0, abs=1e-9)  # reported on the hole's rim, where it happened


def test_simulate_noise_is_seeded():
    args = ("maze", "simulate", "maze_a", "--force", "0.003", "0.002", "--seconds", "2", "--noise", "0.05", "--json")
    a = json.loads(run(*args, "--seed", "3", check_rc=0).stdout)
    b = json.loads(run(*args, "--seed", "3", check_rc=0).stdout)
    c = json.loads(run(*args, "--seed", "4", check_rc=0).stdout)
    assert a == b and a["state"] != c["state"]


def test_show_with_and_without_trace(tmp_path):
    run("maze", "show", "maze_a", "--out", tmp_path / "a.png", check_rc=0)
    assert (tmp_path / "a.png").stat().st_size > 10_000
    trace_file = tmp_path / "t.npz"
    run("maze", "simulate", "maze_a", "--force", "0.004", "0.004", "--seconds", "1", "--trace", trace_file, check_rc=0)
    run("maze", "show", "maze_a", "--out", tmp_path / "b.png", "--trace", trace_file, check_rc=0)
    assert (tmp_path / "b.png").stat().st_size > 10_000
    line = assert_one_line_error(run("maze", "show", "maze_b", "--out", tmp_path / "c.png", "--trace", trace_file))
    assert "maze_a" in line
    assert not (tmp_path / "c.png").exists()


def test_generate_and_pool_are_reproducible(tmp_path):
    run("maze", "generate", "--seed", "7", "--out", tmp_path / "g1.json", check_rc=0)
    run("maze", "generate", "--seed", "7", "--out", tmp_path / "g2.json", check_rc=0)
    assert (tmp_path / "g1.json").read_bytes() == (tmp_path / "g2.json").read_bytes()
    run("maze", "check", tmp_path / "g1.json", check_rc=0)
    run("maze", "pool", "--train", "3", "--test", "2", "--seed", "1", "--out", tmp_path / "pool", check_rc=0)
    names = sorted(p.name for p in (tmp_path / "pool").glob("*.json"))
    assert names == ["pool.json", "test_00.json", "test_01.json", "train_00.json", "train_01.json", "train_02.json"]
    # A different pool into the same directory is refused, and nothing is changed.
    before = {p.name: p.read_bytes() for p in (tmp_path / "pool").iterdir()}
    assert_one_line_error(run("maze", "pool", "--train", "3", "--test", "2", "--seed", "2", "--out", tmp_path / "pool"))
    assert {p.name: p.read_bytes() for p in (tmp_path / "pool").iterdir()} == before


def test_simulate_on_the_pybullet_plant_prints_only_json():
    proc = run("maze", "simulate", "maze_a", "--force", "0.004", "0.002", "--seconds", "1.5", "--plant", "pybullet",
               "--json", "--seed", "2", check_rc=0)
    assert proc.stderr == ""
    lines = proc.stdout.splitlines()
    assert len(lines) == 1
    out = json.loads(lines[0])
    assert out["plant"] == "pybullet" and out["outcome"] in ("timeout", "hole", "goal")
    assert len(out["state"]) == 4 and all(math.isfinite(v) for v in out["state"])
    again = json.loads(run("maze", "simulate", "maze_a", "--force", "0.004", "0.002", "--seconds", "1.5", "--plant",
                           "pybullet", "--json", "--seed", "2", check_rc=0).stdout)
    assert again == out  # same seed, same result


def test_plan_json_contract(tmp_path):
    out = json.loads(run("maze", "plan", "maze_a", "--json", "--trace", tmp_path / "p.npz", check_rc=0).stdout)
    assert out["found"] is True and out["duration_s"] > 0 and out["expansions"] > 0 and out["states"] > 1
    assert out["plan_time_s"] >= 0
    trace = load_trace(tmp_path / "p.npz")
    assert trace.states.shape[0] == out["states"] and trace.outcome == "goal"
    proc = run("maze", "plan", "maze_b", "--budget", "3", "--json")
    assert proc.returncode == 3
    out = json.loads(proc.stdout)
    assert out["found"] is False and out["expansions"] == 3 and out["states"] == 0
    assert_one_line_error(run("maze", "plan", tmp_path / "missing.json"))
    assert_one_line_error(run("maze", "plan", "maze_a", "--budget", "0"))


@pytest.mark.parametrize("planner", ["rrt", "kpiece"])
def test_plan_with_ompl_planners(planner):
    proc = run("maze", "plan", "maze_a", "--planner", planner, "--budget", "50000", "--json", "--seed", "3")
    assert proc.stderr == ""  # no OMPL log lines, no nanobind leak warnings
    out = json.loads(proc.stdout)
    assert out["planner"] == planner and out["found"] is True and proc.returncode == 0
    assert out["expansions"] > 0 and out["duration_s"] > 0
