"""Smoke tests: every script in scripts/ runs end to end with small settings (benchmarks are
scripts, not timed tests: nothing here asserts a speed)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_script(name, *args, timeout=300):
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / name), *map(str, args)], capture_output=True,
                          text=True, cwd=ROOT, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


def test_demo(tmp_path):
    tmp_path = tmp_path / "not" / "yet"  # a fresh clone has no results/ directory
    out = run_script("demo.py", "--runs", "10", "--dog-starts", "1", "--out", tmp_path)
    assert "successes per 10 starts" in out
    assert "LittleDog on truncated_rocks: 1 library-driven crossings" in out and "planner invocations" in out
    for name in ("maze_a_library.sqlite", "learning_curve.png", "library_evolution.png", "trace.png",
                 "truncated_rocks_step_library.sqlite", "dog_crossing.png", "dog_step_library.png"):
        assert (tmp_path / name).stat().st_size > 0
    from stack.store import BehaviorStore

    with BehaviorStore.open(tmp_path / "truncated_rocks_step_library.sqlite", readonly=True) as store:
        assert store.domain == "dog" and store.layout_name == "truncated_rocks"
        assert len(list(store.behaviors("step"))) > 0


def test_exp_maze_learning_quick(tmp_path):
    out = run_script("exp_maze_learning.py", "--quick", "--out", tmp_path / "o", "--work", tmp_path / "w")
    summary = json.loads((tmp_path / "o" / "maze_learning.json").read_text())
    policies = summary["mazes"]["maze_a"]["policies"]
    assert list(policies) == ["feedback"]
    assert len(policies["feedback"]["sequences"][0]["successes"]) == 30
    assert set(summary["mazes"]["maze_a"]["open_loop_first_plan"]) >= {"successes", "with_feedback", "trials"}
    assert (tmp_path / "o" / "fig3_4_learning_curves.png").exists()
    assert "starts 21-30" in out


def test_bench_maze_physics():
    out = run_script("bench_maze_physics.py", "--batch", "2000", "--single", "500", "--repeats", "1")
    assert "single step: median" in out and "state-steps/s" in out


def test_bench_astar_quick():
    assert "speed-up of the multiplier" in run_script("bench_astar.py", "--quick")


def test_bench_library_lookup_small():
    out = run_script("bench_library_lookup.py", "--sizes", "1000", "--calls", "500", "--batch", "1000")
    assert "1000" in out.replace(",", "")


@pytest.mark.slow
def test_bench_ompl_quick():
    # the quick preset with fewer starts and a smaller budget: the script end to end on real OMPL
    # (the figures of docs/benchmarks.md come from the full run)
    out = run_script("bench_ompl.py", "--quick", "--starts", "2", "--budget", "20000", timeout=600)
    assert "| maze_a |" in out


def test_exp_maze_hardware_quick(tmp_path):
    # the quick conditions on 12 starts (the model is refitted after every run from the first on),
    # in two processes (the sequences are independent and seeded)
    run_script("exp_maze_hardware.py", "--quick", "--runs", "12", "--jobs", "2", "--out", tmp_path / "o",
               "--work", tmp_path / "w", timeout=600)
    summary = json.loads((tmp_path / "o" / "maze_pybullet_learning.json").read_text())
    assert summary["runs"] == 12 and set(summary["conditions"]) == {"analytic", "thesis_nearest", "actuator"}
    assert (tmp_path / "o" / "fig3_6_pybullet_learning.png").stat().st_size > 10_000


def test_exp_maze_transfer_quick(tmp_path):
    # --quick on a pool of the generator's default (fast to draw) mazes, one test maze, one
    # training count: the whole pipeline (pool, training cache, runs, resume, figures, JSON).
    args = ("--quick", "--difficulty", "medium", "--min-path", "0.15", "--max-path", "0.40", "--tests", "1",
            "--train-counts", "1", "--max-sweeps", "300", "--train-sweeps", "300",
            "--work", tmp_path / "w", "--out", tmp_path / "o", "--cache", tmp_path / "c")
    out = run_script("exp_maze_transfer.py", *args)
    assert "runs done: 8/8" in out
    summary = json.loads((tmp_path / "o" / "dp_transfer.json").read_text())
    assert summary["runs_done"] == summary["runs_total"] == 8
    assert set(summary["fig2_4"]) == {"sequence_0", "sequence_1", "sequence_0_policy_trials"}
    assert summary["fig2_4"]["sequence_0"]["n_train"] == [1]
    for name in ("fig2_3_reward_curves", "fig2_4_relative_computation", "fig2_5_descriptions", "fig2_6_actions",
                 "fig2_7_full_update_fraction"):
        assert (tmp_path / "o" / f"{name}.png").stat().st_size > 10_000
    # Resume: a second call redoes only the run whose result file is gone.
    (tmp_path / "w" / "runs" / "test00_transfer_velocity_a9_f0.02_values_seq0_n01.json").unlink()
    assert "runs: 7 done, 1 to do" in run_script("exp_maze_transfer.py", *args)
    assert json.loads((tmp_path / "o" / "dp_transfer.json").read_text())["fig2_7"] == summary["fig2_7"]


def test_bench_dog_ik_quick():
    out = run_script("bench_dog_ik.py", "--calls", "200", "--batch", "1000")
    assert "IK" in out


def test_bench_dog_backend_quick():
    out = run_script("bench_dog_backend.py", "--seconds", "0.5", "--repeats", "1")
    assert "x" in out


def test_render_dog_stand(tmp_path):
    out = run_script("render_dog_stand.py", "--seconds", "0.2", "--size", "160", "120", "--out", tmp_path / "d.png")
    assert "fell: False" in out and (tmp_path / "d.png").stat().st_size > 1000


def test_bench_terrain_queries():
    assert "grid_sphere" in run_script("bench_terrain.py", "--only", "queries", "--repeats", "1")


def test_exp_dog_crossings_quick(tmp_path):
    """Issue 6 §7: the crossing experiment's --quick mode (one 0.4 m flat crossing) end to end."""
    run_script("exp_dog_crossings.py", "--quick", "--out", tmp_path, timeout=600)
    data = json.loads((tmp_path / "dog_crossings.json").read_text())
    row = data["crossings"][0]
    assert row["terrain"] == "flat" and row["reached"] is True and row["planner_invocations"] == 1
    assert (tmp_path / "fig1_6_crossing.png").read_bytes()[:4] == b"\x89PNG"


def test_exp_table3_1_quick(tmp_path):
    """Issue 7 §2: the Table 3.1 script's --quick mode end to end (two flat starts, both modes)."""
    run_script("exp_table3_1.py", "--quick", "--out", tmp_path, timeout=600)
    data = json.loads((tmp_path / "table3_1.json").read_text())
    runs = data["runs"]
    assert {r["mode"] for r in runs} == {"sequential", "library"} and len(runs) == 4
    seq = [r for r in runs if r["mode"] == "sequential"]
    lib = [r for r in runs if r["mode"] == "library"]
    assert all(r["reached"] for r in runs)
    # the library keeps the first start's plan: the second start needs no new plan
    assert lib[1]["planner_invocations"] == 0 and seq[1]["planner_invocations"] >= 1
    assert "Thesis sums" in (tmp_path / "table3_1.md").read_text()
    assert (tmp_path / "fig3_9_step_library.png").stat().st_size > 10_000  # the library picture
    # the library mode alone, beside the first run's sequential rows: the same table
    again = tmp_path / "again"
    run_script("exp_table3_1.py", "--quick", "--out", again, "--sequential-from", tmp_path / "table3_1.json",
               timeout=600)
    data2 = json.loads((again / "table3_1.json").read_text())
    assert data2["settings"]["sequential_from"] == str(tmp_path / "table3_1.json")
    assert data2["sums"]["c_over_seeds"] == data["sums"]["c_over_seeds"]  # planning wall times differ
    key = [(r["mode"], r["start_index"], r["planner_invocations"], r["sim_time_s"], r["steps"]) for r in runs]
    assert [(r["mode"], r["start_index"], r["planner_invocations"], r["sim_time_s"], r["steps"])
            for r in data2["runs"]] == key
    # rows from other disturbances are refused
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "exp_table3_1.py"), "--quick", "--out",
                           str(tmp_path / "no"), "--disturbances", "heavy", "--sequential-from",
                           str(tmp_path / "table3_1.json")], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2 and "disturbances" in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr


@pytest.mark.parametrize("flag, bad", [("--set", "footholds.no_such_field=1"), ("--set", "planner.weight=-1"),
                                       ("--set", "footholds.interior_cost"), ("--library-set", "no_such_field=1"),
                                       ("--library-set", "candidates=0")])
def test_exp_table3_1_refuses_a_bad_setting_before_it_runs(tmp_path, flag, bad):
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "exp_table3_1.py"), "--quick", "--out", str(tmp_path),
                           flag, bad], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and bad.split("=")[0] in proc.stderr, proc.stderr
    assert not (tmp_path / "table3_1.json").exists()


def test_exp_walk_variants_compares_a_variant_with_the_baseline_on_the_same_crossings(tmp_path):
    """The variants script: a faster flight foot on one flat crossing (no disturbances) changes the
    crossing against the baseline; a bad variant is refused before anything runs (exit 2, one
    line); the sign test is the exact binomial one."""
    out = run_script("exp_walk_variants.py", "--variant", "foot06", "executor.timing.max_foot_speed_m_s=0.6",
                     "--terrains", "flat", "--start-y", "0.305", "--seeds", "0", "--disturbances", "off",
                     "--workers", "1", "--out", tmp_path, timeout=600)
    assert "| baseline | 1 / 1 |" in out and "| foot06 | 1 / 1 |" in out
    data = json.loads((tmp_path / "walk_variants.json").read_text())
    rows = {r["variant"]: r for r in data["crossings"]}
    assert set(rows) == {"baseline", "foot06"} and all(r["reached"] for r in rows.values())
    # the same crossing, only the foot speed changed: the flights are shorter
    assert rows["foot06"]["sim_time_s"] < rows["baseline"]["sim_time_s"]
    assert data["variants"] == {"baseline": {}, "foot06": {"executor.timing.max_foot_speed_m_s": 0.6}}
    for bad in ("executor.timing.max_foot_speed=0.6", "footholds.lateral_cost=abc", "backend.slip_rate_per_s=-1"):
        proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "exp_walk_variants.py"), "--variant", "v", bad,
                               "--out", str(tmp_path / "bad")], capture_output=True, text=True, cwd=ROOT, timeout=120)
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and bad.split("=")[0] in proc.stderr, proc.stderr
        assert not (tmp_path / "bad").exists()
    import importlib.util

    spec = importlib.util.spec_from_file_location("exp_walk_variants", ROOT / "scripts" / "exp_walk_variants.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.sign_test_p(0, 0) == 1.0 and mod.sign_test_p(5, 5) == 1.0
    assert mod.sign_test_p(0, 5) == pytest.approx(2 / 32) and mod.sign_test_p(9, 1) == pytest.approx(2 * 11 / 1024)
    # --reuse takes an earlier run's crossings only from the same clean code and disturbances,
    # matched by their changes (not their names)
    previous = {"code_version": "abc", "disturbances": "off", "variants": data["variants"], "crossings": data["crossings"]}
    got = mod.reusable_rows(previous, commit="abc", disturbances="off")
    job = ("renamed", {"executor.timing.max_foot_speed_m_s": 0.6}, "flat", 0.305, 0, "off")
    assert len(got) == 2 and got[mod._job_key(job)]["sim_time_s"] == rows["foot06"]["sim_time_s"]
    assert mod._job_key(("baseline", {}, "flat", 0.305, 1, "off")) not in got  # another seed
    assert mod.reusable_rows(previous, commit="abc+dirty", disturbances="off") == {}
    assert mod.reusable_rows(previous, commit="abd", disturbances="off") == {}
    assert mod.reusable_rows(previous, commit="abc", disturbances="standard") == {}
