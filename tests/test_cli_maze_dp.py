"""The `stack maze dp` contract (issue 4 §6): JSON fields, exit codes 0 / 3 / 2, one-line errors,
the training cache. Small boards on a coarse grid (4 mm, 25 mm/s: 31 x 21 x 5 x 5 nodes) so
every call takes seconds."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STACK = [sys.executable, "-m", "stack"]
GRID = ("--position-resolution", "0.004", "--velocity-resolution", "0.025")
#: A short budget (trials at 200, 250, 300) keeps the calls short; the protocol is tested in
#: tests/test_gpi.py.
BUDGET = ("--max-sweeps", "300")
TRAIN_SWEEPS = ("--train-sweeps", "400")  # as tests/test_transfer.py: enough on this small board
N_STATES = 31 * 21 * 5 * 5


def run(*args):
    return subprocess.run([*STACK, "maze", "dp", *map(str, args)], capture_output=True, text=True, cwd=ROOT,
                          timeout=300)


def assert_one_line_error(proc, rc=2):
    assert proc.returncode == rc, (proc.returncode, proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr and lines[0].startswith("error: ")
    assert proc.stdout == ""
    return lines[0]


def maze_doc(name, walls, holes, start, goal):
    return {
        "format": "stack-maze/1", "name": name, "board": {"width": 0.12, "height": 0.08},
        "walls": [{"from": list(a), "to": list(b), "thickness": t} for a, b, t in walls],
        "holes": [{"center": list(c), "radius": r} for c, r in holes],
        "start": list(start), "goal": {"center": list(goal[0]), "radius": goal[1]},
    }


# The mazes of tests/test_transfer.py: a wall from the bottom (train) or the top (test).
TRAIN = maze_doc("train", [((0.06, 0.0), (0.06, 0.045), 0.004)], [((0.035, 0.06), 0.005), ((0.09, 0.035), 0.005)],
                 (0.015, 0.015), ((0.105, 0.015), 0.008))
TEST = maze_doc("test", [((0.05, 0.08), (0.05, 0.035), 0.004)], [((0.08, 0.02), 0.005), ((0.025, 0.03), 0.005)],
                (0.015, 0.065), ((0.105, 0.065), 0.008))
#: The goal walled in: no policy reaches it.
SEALED = maze_doc("sealed", [((0.08, 0.0), (0.08, 0.08), 0.004)], [], (0.02, 0.04), ((0.105, 0.04), 0.008))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("mazes")
    out = {}
    for doc in (TRAIN, TEST, SEALED):
        p = d / f"{doc['name']}.json"
        p.write_text(json.dumps(doc))
        out[doc["name"]] = p
    (d / "garbage.json").write_text("{not json")
    out["garbage"] = d / "garbage.json"
    out["cache"] = d / "cache"
    return out


def test_value_iteration_json(files):
    proc = run(files["test"], "--json", "--no-cache", *GRID, *BUDGET)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 1
    out = json.loads(lines[0])
    assert out["solved"] is True and out["method"] == "vi" and out["trial_outcome"] == "goal"
    assert out["n_states"] == N_STATES and out["n_actions"] == 9
    # Trials at 200, 250, ...; value iteration costs N * A backups per sweep.
    assert out["sweeps_to_solve"] in (200, 250, 300)
    assert out["backups_to_solve"] == out["sweeps_to_solve"] * N_STATES * 9
    assert 0 < out["trial_reward"] < 1000
    assert out["curve"][0][:2] == [200 * N_STATES * 9, 200] and [p[1] for p in out["curve"]] == [200, 250, 300]


def test_transfer_json_and_training_cache(files):
    args = (files["test"], "--method", "transfer", "--train", files["train"], "--json", "--cache", files["cache"],
            "--full-update-fraction", "0.02", "--seed", "3", *GRID, *BUDGET, *TRAIN_SWEEPS)
    first = run(*args)
    assert first.returncode in (0, 3), first.stderr
    a = json.loads(first.stdout)
    assert a["training_from_cache"] == [False] and a["initial_policy"]["from_cache"] is False
    assert a["train"] == ["train"] and a["features"] == "velocity" and a["full_update_fraction"] == 0.02
    assert a["training_solved"] == [True] and a["train_sweeps"] == 400
    m = round(0.02 * N_STATES)
    per_sweep = N_STATES + m * 9  # policy evaluation everywhere + full backups in 2 % of the states
    assert a["curve"][0][0] == 200 * per_sweep
    assert a["gpi_stats"]["full_backups"] == m * a["total_sweeps"]
    if a["solved"]:
        assert a["backups_to_solve"] == a["sweeps_to_solve"] * per_sweep
    second = run(*args)
    b = json.loads(second.stdout)
    assert second.returncode == first.returncode
    assert b["training_from_cache"] == [True] and b["initial_policy"]["from_cache"] is True
    for key in ("solved", "backups_to_solve", "sweeps_to_solve", "trial_reward", "curve"):
        assert a[key] == b[key]  # deterministic for a seed
    assert any(files["cache"].glob("vi_*.npz")) and any((files["cache"] / "policies").glob("init_*.npz"))


def test_quadrant_description_and_25_actions_and_policy_trials(files):
    proc = run(files["test"], "--method", "transfer", "--train", files["train"], "--features", "quadrant",
               "--actions", "25", "--trial", "policy", "--json", "--cache", files["cache"], *GRID, *BUDGET, *TRAIN_SWEEPS)
    assert proc.returncode in (0, 3), proc.stderr
    out = json.loads(proc.stdout)
    assert out["features"] == "quadrant" and out["n_actions"] == 25 and out["trial"] == "policy"
    assert [p[1] for p in out["curve"]] == [200, 250, 300][: len(out["curve"])]


def test_unsolved_exits_3_with_the_same_object(files):
    proc = run(files["sealed"], "--json", "--no-cache", "--max-sweeps", "250", *GRID)
    assert proc.returncode == 3, proc.stderr
    out = json.loads(proc.stdout)
    assert out["solved"] is False and out["backups_to_solve"] is None and out["sweeps_to_solve"] is None
    assert out["trial_reward"] == -2100 and out["total_sweeps"] == 250
    text = run(files["sealed"], "--no-cache", "--max-sweeps", "200", *GRID)
    assert text.returncode == 3 and "not solved" in text.stderr and text.stdout == ""


def test_text_output(files):
    proc = run(files["test"], "--no-cache", *GRID, *BUDGET)
    assert proc.returncode == 0 and "solved after" in proc.stdout and "backups" in proc.stdout


@pytest.mark.parametrize("bad", [
    ("{missing}",),
    ("{garbage}",),
    ("{test}", "--method", "transfer"),
    ("{test}", "--train", "{train}"),
    ("{test}", "--method", "transfer", "--train", "{missing}"),
    ("{test}", "--full-update-fraction", "0"),
    ("{test}", "--full-update-fraction", "1.5"),
    ("{test}", "--full-update-fraction", "nan"),
    ("{test}", "--features", "colour"),
    ("{test}", "--actions", "16"),
    ("{test}", "--seed", "-1"),
    ("{test}", "--max-sweeps", "0"),
    ("{test}", "--method", "transfer", "--train", "{train}", "--train-sweeps", "x"),
    ("{test}", "--position-resolution", "-0.004"),
    ("nonexistent_registered_name",),
])
def test_bad_arguments_exit_2_with_one_line(files, bad):
    mapping = {"missing": files["test"].parent / "missing.json", "garbage": files["garbage"],
               "test": files["test"], "train": files["train"]}
    args = [a.format(**mapping) for a in bad]
    assert_one_line_error(run(*args, "--json", "--no-cache", *GRID))


# ----------------------------------------------------------------------------- in-process pieces
def test_cached_solutions_fill_the_same_classifier_as_the_dp_problem():
    """The CLI's transfer path fills the classifier from cached value-iteration solutions
    (``IntermediatePolicy.add_solution``) without rebuilding the training maze's DP problem; it
    must equal ``add_maze`` with the problem."""
    import numpy as np

    from stack.maze import parse_maze
    from stack.maze.dp import DPGridConfig, MazeDPConfig, build_maze_dp
    from stack.maze.dp_protocol import solve_value_iteration
    from stack.maze.transfer import IntermediatePolicy, initial_policy
    from stack.maze.transfer_experiment import build_classifier

    cfg = MazeDPConfig(grid=DPGridConfig(position_resolution_m=0.004, velocity_resolution_m_s=0.025))
    train, test = parse_maze(TRAIN), parse_maze(TEST)
    dp = build_maze_dp(train, cfg)
    sol = solve_value_iteration(train, dp_config=cfg, sweeps=300, dp=dp)
    by_dp = IntermediatePolicy("velocity")
    by_dp.add_maze(train, dp, sol.policy, values=sol.values, informed=sol.goal_weight >= 0.5)
    by_solution = build_classifier([train], [sol], cfg)
    assert len(by_dp) == len(by_solution) > 0
    test_dp = build_maze_dp(test, cfg)
    np.testing.assert_array_equal(initial_policy(test, test_dp, by_dp), initial_policy(test, test_dp, by_solution))


def test_relative_computation_charges_unsolved_runs_the_whole_budget():
    from stack.maze.transfer_experiment import ExperimentConfig, PoolSpec, RunSpec, relative_computation

    config = ExperimentConfig(pool=PoolSpec(train=4, test=2), train_counts=(1, 2), sequences=((0, 1), (2, 3)),
                              tests=(0, 1), fractions=(0.005,))

    def doc(solved, to_solve, total):
        return {"result": {"solved": solved, "backups_to_solve": to_solve if solved else None,
                           "sweeps_to_solve": 300 if solved else None, "total_backups": total, "trial_reward": 0.0}}

    results = {RunSpec(test=0, method="vi").run_id(): doc(True, 1000, 5000),
               RunSpec(test=1, method="vi").run_id(): doc(True, 2000, 5000)}
    for t, (a, b) in ((0, (doc(True, 100, 900), doc(False, None, 600))), (1, (doc(True, 400, 900), doc(True, 200, 900)))):
        results[RunSpec(test=t, method="transfer", n_train=1).run_id()] = a
        results[RunSpec(test=t, method="transfer", n_train=2).run_id()] = b
    rel = relative_computation(config, results)
    assert rel["mean"] == [pytest.approx((0.1 + 0.2) / 2), pytest.approx((0.6 + 0.1) / 2)]
    assert rel["unsolved"] == [0, 1] and rel["runs"] == [2, 2]
    assert rel["mean_solved"] == [pytest.approx(0.15), pytest.approx(0.1)]
    # A maze value iteration does not solve is left out and listed.
    results[RunSpec(test=1, method="vi").run_id()] = doc(False, None, 5000)
    rel = relative_computation(config, results)
    assert rel["vi_unsolved_mazes"] == [1] and rel["mean"] == [pytest.approx(0.1), pytest.approx(0.6)]


@pytest.mark.parametrize("structured", [True, False])
def test_classifier_queries_with_an_undefined_goal_direction_are_exact(structured):
    """Queries whose goal direction is zero (goal unreachable) take a shortcut in
    ``IntermediatePolicy.query`` (the other features, per class of samples); it returns a true
    nearest neighbour (brute force), for samples with unit-or-zero goal directions and, as a
    fallback to the plain tree, for samples without that structure."""
    import numpy as np

    from stack.maze import parse_maze
    from stack.maze.transfer import IntermediatePolicy

    rng = np.random.default_rng(7)
    clf = IntermediatePolicy("velocity")
    clf.describe(parse_maze(TRAIN))  # fixes the layout: speed, goal (2), wall (2), hole (2)

    def rows(n, zero_fraction):
        f = rng.uniform(-1, 1, (n, 7))
        f[:, 0] = rng.uniform(0, 0.07, n)
        angle = rng.uniform(0, 2 * np.pi, n)
        f[:, 1], f[:, 2] = np.cos(angle), np.sin(angle)
        if not structured:
            f[:, 1:3] *= rng.uniform(0.2, 1.0, (n, 1))
        f[rng.random(n) < zero_fraction, 1:3] = 0.0
        return f

    data = rows(3000, 0.05)
    clf.add(data, rng.uniform(-0.001, 0.001, (3000, 2)))
    queries = rows(800, 0.5)
    actions, distance, index = clf.query(queries)
    scaled_data, scaled_q = data * clf.feature_weights, queries * clf.feature_weights
    brute = np.sqrt(((scaled_q[:, None, :] - scaled_data[None, :, :]) ** 2).sum(axis=2))
    np.testing.assert_allclose(distance, brute.min(axis=1), rtol=0, atol=1e-12)
    np.testing.assert_allclose(brute[np.arange(800), index], brute.min(axis=1), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(np.argmin(brute, axis=1), index)  # no ties in random data
    assert (np.all(queries[:, 1:3] == 0, axis=1)).sum() > 300
