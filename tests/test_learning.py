"""Library growth (thesis §3.3.1), its persistence in the store, and the `stack maze learn` contract."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from stack.library import TrajectoryLibrary
from stack.maze import registry
from stack.maze.learning import LearningConfig, LibraryLearner
from stack.maze.library_store import StoreSink, load_library, open_maze_store
from stack.maze.model_plant import ModelPlant, ModelPlantConfig
from stack.maze.physics import MazePhysicsConfig
from stack.maze.planning import maze_astar
from stack.store import BehaviorStore

ROOT = Path(__file__).resolve().parents[1]
MAZE_A = registry.load_registered("maze_a")


def learner(tmp_path=None, *, noise=0.01, seed=0, **cfg):
    plant = ModelPlant(MAZE_A, ModelPlantConfig(physics=MazePhysicsConfig(noise_scale=noise), seed=seed))
    library = TrajectoryLibrary()
    sink = None
    store = None
    if tmp_path is not None:
        store = open_maze_store(tmp_path / "lib.sqlite", MAZE_A)
        sink = StoreSink(store)
    return LibraryLearner(MAZE_A, plant, maze_astar(MAZE_A), library, LearningConfig(seed=seed, **cfg), sink=sink), store


def test_growth_initial_random_and_after_failure(tmp_path):
    lrn, store = learner(tmp_path, initial_random_trajectories=3)
    records = [lrn.run() for _ in range(6)]
    labels = [t.label for t in lrn.library.trajectories]
    assert labels[0] == "initial"
    assert labels[1:4].count("random_near_path") >= 1
    failures = [r for r in records if not r.success]
    if failures:
        assert "after_failure" in labels
        assert lrn.library.penalties().max() > 0  # segments before a failure were discounted
    # Everything is mirrored in the store, discounts included.
    assert store.count(kind="trajectory") == lrn.library.n_trajectories
    loaded, _ = load_library(store)
    np.testing.assert_array_equal(loaded.pairs().states, lrn.library.pairs().states)
    np.testing.assert_array_equal(loaded.penalties(), lrn.library.penalties())
    store.close()


def test_no_progress_adds_a_trajectory_where_the_marble_is_stuck():
    lrn, _ = learner(noise=0.0, no_progress_window_s=1.0)
    # A library whose only trajectory pushes the marble into the lower-left corner.
    s = MAZE_A.start_state
    states, actions = [s], []
    for _ in range(20):
        r = lrn.plant.model.step(s, np.array([-0.007, -0.007]))
        s = r.state
        states.append(s)
        actions.append([-0.007, -0.007])
    lrn.library.add_trajectory(np.array(states), np.array(actions), label="bad")
    record = lrn.run()
    labels = [t.label for t in lrn.library.trajectories]
    assert "no_progress" in labels
    assert lrn.library.penalties().max() > 0
    assert record.trajectories_added >= 1


def test_learning_is_reproducible():
    a, _ = learner(seed=3)
    b, _ = learner(seed=3)
    ra = [a.run().success for _ in range(4)]
    rb = [b.run().success for _ in range(4)]
    assert ra == rb
    np.testing.assert_array_equal(a.library.pairs().states, b.library.pairs().states)


def run_cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "stack", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout)


def test_learn_cli_contract_and_continuation(tmp_path):
    lib = tmp_path / "a.sqlite"
    p = run_cli("maze", "learn", "maze_a", "--runs", "4", "--library", lib, "--json", "--seed", "1")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert len(out["successes"]) == 4 and set(out["successes"]) <= {0, 1}
    assert out["trajectories"] >= 1 and out["library_pairs"] > 0 and out["plan_time_s"] > 0
    p2 = run_cli("maze", "learn", "maze_a", "--runs", "2", "--library", lib, "--json", "--seed", "1")
    out2 = json.loads(p2.stdout)
    assert out2["trajectories"] >= out["trajectories"] and out2["library_pairs"] >= out["library_pairs"]
    with BehaviorStore.open(lib) as store:
        assert store.count(kind="trajectory") == out2["trajectories"]
    info = run_cli("maze", "library", "info", lib)
    assert info.returncode == 0 and "maze_a" in info.stdout
    # A library of another maze and a corrupt file: exit 2, one line, file untouched.
    before = lib.read_bytes()
    p = run_cli("maze", "learn", "maze_b", "--runs", "1", "--library", lib)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "maze_a" in p.stderr
    assert lib.read_bytes() == before
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(os.urandom(3000))
    junk_bytes = junk.read_bytes()
    p = run_cli("maze", "learn", "maze_a", "--runs", "1", "--library", junk)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert junk.read_bytes() == junk_bytes


def test_a_killed_learn_leaves_a_library_that_opens(tmp_path):
    lib = tmp_path / "k.sqlite"
    proc = subprocess.Popen([sys.executable, "-m", "stack", "maze", "learn", "maze_a", "--runs", "200", "--library",
                             str(lib)], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline:
        time.sleep(0.5)
        if lib.exists():
            try:
                with BehaviorStore.open(lib, readonly=True) as s:
                    if s.count() >= 3:
                        break
            except Exception:
                pass
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    with BehaviorStore.open(lib) as store:
        assert store.count(kind="trajectory") >= 3
        store.integrity_check()
        library, _ = load_library(store)
    assert library.n_pairs > 0


def test_learn_cli_model_update_on_the_pybullet_plant(tmp_path):
    lib = tmp_path / "mu.sqlite"
    p = run_cli("maze", "learn", "maze_a", "--runs", "3", "--plant", "pybullet", "--model-update", "--library", lib,
                "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["model_update"] is True and out["noise"] == 0.0 and len(out["successes"]) == 3
    with BehaviorStore.open(lib) as store:
        assert len(store.triplets()) > 0
    p = run_cli("maze", "learn", "maze_a", "--runs", "1", "--model-update")
    assert p.returncode == 2 and "--library" in p.stderr
