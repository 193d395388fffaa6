"""The step library (thesis §3.4.2): nearest-step selection against brute force, the slow-down
and penalty rules, the store round trip and its binding."""

from __future__ import annotations

import numpy as np
import pytest

from stack.errors import InvalidInputError
from stack.walk.step_library import (
    LibrarySource,
    StepLibrary,
    StepLibraryConfig,
    append_plan_to_store,
    load_step_library,
    open_step_store,
    stance_distances,
)

STAND = np.array([[0.0667, 0.08, 0.01], [0.0667, -0.08, 0.01], [-0.0667, 0.08, 0.01], [-0.0667, -0.08, 0.01]])


class Plan:
    """The parts of a planners.footstep.FootstepPlan a library reads."""

    def __init__(self, stances, legs, targets):
        self.stances = np.asarray(stances)
        self.legs = np.asarray(legs)
        self.targets = np.asarray(targets)


def random_plan(rng, n=6, offset=0.0):
    stances = [STAND + [offset, 0.0, 0.0]]
    legs, targets = [], []
    for i in range(n):
        leg = (0, 3, 1, 2)[i % 4]
        t = stances[-1][leg] + [rng.uniform(0.03, 0.1), rng.uniform(-0.01, 0.01), 0.0]
        s = stances[-1].copy()
        s[leg] = t
        legs.append(leg)
        targets.append(t)
        stances.append(s)
    return Plan(stances, legs, targets)


def brute_force(stances, penalties, query):
    best = None
    for i, s in enumerate(stances):
        v = sum(float(np.linalg.norm(s[f] - query[f])) for f in range(4)) + penalties[i]
        if best is None or v < best[1]:
            best = (i, v)
    return best


@pytest.mark.parametrize("n, kd", [(40, 512), (3000, 256)])
def test_nearest_step_equals_brute_force(n, kd):
    rng = np.random.default_rng(n)
    lib = StepLibrary(StepLibraryConfig(kdtree_min_steps=kd))
    lib.add_steps(STAND[None] + rng.normal(0, 0.05, (n, 4, 3)), rng.integers(0, 4, n), rng.normal(0, 0.1, (n, 3)))
    lib.penalties[:] = rng.uniform(0, 0.02, n) * (rng.random(n) < 0.3)
    for _ in range(60):
        q = STAND + rng.normal(0, 0.05, (4, 3))
        idx, vals = lib.nearest(q, k=2)
        i, v = brute_force(lib.stances, lib.penalties, q)
        assert idx[0] == i and vals[0] == pytest.approx(v, abs=1e-12)
        assert vals[1] >= vals[0]
    assert stance_distances(lib.stances[:2], lib.stances[0])[0] == 0.0


def test_plan_steps_are_indexed_by_their_start_stance():
    rng = np.random.default_rng(1)
    plan = random_plan(rng)
    lib = StepLibrary()
    lib.add_plan(plan)
    assert len(lib) == 6
    for i in range(6):
        idx, vals = lib.nearest(plan.stances[i], k=1)
        assert idx[0] == i and vals[0] == 0.0
        st = lib.step(i)
        assert st.leg == plan.legs[i] and np.array_equal(st.target, plan.targets[i])
        assert (st.next_target is None) == (i == 5)


def test_slow_down_of_a_repeated_step_and_the_penalty_rule():
    rng = np.random.default_rng(2)
    plan = random_plan(rng, n=4)
    cfg = StepLibraryConfig(recent_window=3, slow_factor=1.5, max_selections=2, penalty_margin_m=0.005)
    lib = StepLibrary(cfg)
    lib.add_plan(plan)
    query = plan.stances[1] + 0.002
    i1, slow1, v1 = lib.select(query)
    assert i1 == 1 and slow1 == 1.0  # first time: planned speed
    i2, slow2, _ = lib.select(query)
    assert i2 == 1 and slow2 == 1.5  # among the last steps taken: slowed down (§3.4.2)
    idx, vals = lib.nearest(query, k=2)
    gap = vals[1] - vals[0]
    i3, _, _ = lib.select(query)  # third selection > max_selections: penalised from now on
    assert i3 == 1 and lib.penalties[1] == pytest.approx(gap + 0.005)
    i4, _, _ = lib.select(query)
    assert i4 == idx[1]  # from the same state the second-best step wins
    lib.new_trial()
    assert lib.penalties.sum() == 0 and lib.counts.sum() == 0
    assert lib.select(query)[0] == 1


def test_library_source_prefers_a_new_plan_from_the_current_stance():
    rng = np.random.default_rng(3)
    src = LibrarySource()
    assert src.next_step(STAND, 0) is None
    src.add_plan(random_plan(rng, offset=0.2))
    here = STAND + [0.05, 0.0, 0.0]
    fresh = random_plan(rng, offset=0.05)
    src.add_plan(fresh)
    step = src.next_step(here, 0)
    assert step.key == 6 and step.leg == fresh.legs[0] and step.slow_factor == 1.0


def test_store_round_trip_and_binding(tmp_path):
    from stack.store import StoreBindingError

    rng = np.random.default_rng(4)
    path = tmp_path / "steps.sqlite"
    plans = [random_plan(rng), random_plan(rng, offset=0.3)]

    def data(plan):
        n = len(plan.legs)
        return [{"times": np.linspace(0, 0.5, 11), "joint_angles": rng.normal(size=(11, 12)),
                 "body_pose": np.column_stack([rng.normal(size=(11, 3)), np.tile([0, 0, 0, 1.0], (11, 1))])}
                for _ in range(n)]

    with open_step_store(path, terrain_name="flat", terrain_hash="ab" * 32, goal_xy=(1.5, 0.305), goal_radius_m=0.05) as store:
        ids = append_plan_to_store(store, plans[0], step_data=data, goal={"xy": [1.5, 0.305]})
        append_plan_to_store(store, plans[1])
        assert len(ids) == 6 and store.count("step") == 12
        got = store.get(ids[2])
        assert got.arrays["joint_angles"].shape == (11, 12) and got.meta["plan"] == 0 and got.meta["index"] == 2
        assert np.array_equal(got.arrays["stance"], plans[0].stances[2])
        assert np.array_equal(got.arrays["liftoff"], plans[0].stances[2][plans[0].legs[2]])
        assert np.array_equal(got.arrays["touchdown"], plans[0].targets[2])
    with open_step_store(path, terrain_name="flat", terrain_hash="ab" * 32, goal_xy=(1.5, 0.305), goal_radius_m=0.05,
                         create=False) as store:
        lib = load_step_library(store)
    assert len(lib) == 12 and set(lib.plan_ids.tolist()) == {0, 1}
    for p, plan in enumerate(plans):
        for i in range(6):
            k = 6 * p + i
            assert np.array_equal(lib.stances[k], plan.stances[i]) and lib.legs[k] == plan.legs[i]
    assert np.isnan(lib.next_targets[5]).all() and np.array_equal(lib.next_targets[4], plans[0].targets[5])
    before = path.read_bytes()
    with pytest.raises(StoreBindingError, match="layout_hash|terrain|flat"):
        open_step_store(path, terrain_name="flat", terrain_hash="cd" * 32, goal_xy=(1.5, 0.305), goal_radius_m=0.05)
    with pytest.raises(StoreBindingError, match="goal"):
        open_step_store(path, terrain_name="flat", terrain_hash="ab" * 32, goal_xy=(1.0, 0.305), goal_radius_m=0.05)
    assert path.read_bytes() == before


def test_config_validation():
    with pytest.raises(InvalidInputError, match="slow_factor"):
        StepLibraryConfig(slow_factor=0.5)
    with pytest.raises(InvalidInputError, match="max_selections"):
        StepLibraryConfig(max_selections=0)
    with pytest.raises(InvalidInputError, match="legs"):
        StepLibrary().add_steps(STAND[None], [7], [[0, 0, 0]])


def test_cli_library_mode_reuses_stored_steps_and_refuses_another_goal(capsys, tmp_path):
    import json

    from stack.cli.main import main
    from stack.store import BehaviorStore

    lib = tmp_path / "steps.sqlite"
    argv = ["dog", "cross", "flat", "--start", "0.3", "0.305", "0", "--goal", "0.6", "0.305", "--no-disturbances",
            "--mode", "library", "--library", str(lib), "--json"]
    runs = []
    for _ in range(2):
        code = main(argv)
        out, err = capsys.readouterr()
        assert code == 0, err
        runs.append(json.loads(out))
    first, second = runs
    assert first["reached"] and first["planner_invocations"] == 1 and first["library"]["plans_added"] == 1
    assert first["library"]["steps_before"] == 0 and first["library"]["steps_after"] >= first["steps"]
    # the second crossing from the same start takes every step from the library: no planning
    assert second["reached"] and second["planner_invocations"] == 0
    assert second["library"]["steps_before"] == second["library"]["steps_after"] == first["library"]["steps_after"]
    with BehaviorStore.open(lib, readonly=True) as store:
        steps = list(store.behaviors("step"))
        assert len(steps) == first["library"]["steps_after"]
        assert steps[0].arrays["joint_angles"].shape[1] == 12 and steps[0].arrays["body_pose"].shape[1] == 7
        assert store.domain == "dog" and store.layout_name == "flat"
    before = lib.read_bytes()
    code = main([*argv[:8], "0.7", *argv[9:]])
    _, err = capsys.readouterr()
    assert code == 2 and "goal" in err and err.count("\n") == 1
    assert lib.read_bytes() == before
    code = main(["dog", "cross", "flat", "--start", "0.3", "0.305", "0", "--goal", "0.6", "0.305", "--library", str(lib)])
    _, err = capsys.readouterr()
    assert code == 2 and "--library" in err


def test_max_distance_makes_the_robot_plan_instead_of_taking_a_far_step():
    rng = np.random.default_rng(6)
    plan = random_plan(rng, n=4)
    lib = StepLibrary(StepLibraryConfig(max_distance_m=0.05))
    lib.add_plan(plan)
    assert lib.select(plan.stances[0] + 0.005)[0] == 0  # 4 feet x 8.7 mm = 3.5 cm: taken
    assert lib.select(plan.stances[0] + 0.01) is None  # 4 feet x 17 mm = 6.9 cm: plan instead
    with pytest.raises(InvalidInputError, match="max_distance_m"):
        StepLibraryConfig(max_distance_m=0.0)


def test_only_executed_steps_count_for_the_experience_rules():
    rng = np.random.default_rng(7)
    src = LibrarySource()
    src.add_plan(random_plan(rng, n=4))
    stance = src.library.stances[1]
    for _ in range(5):  # selected, then refused by the safety monitor: never taken
        step = src.next_step(stance, 3)
        src.rejected(step)
    assert src.library.counts.sum() == 0 and src.library.penalties.sum() == 0
    step = src.next_step(stance, 3)
    src.step_done(step, "done")
    assert src.library.counts[1] == 1 and list(src.library.recent) == [1]
    assert src.next_step(stance, 3).slow_factor == 1.5  # selected again while among the recent steps


def test_max_foot_distance_excludes_steps_with_one_foot_far_off():
    lib = StepLibrary(StepLibraryConfig(max_foot_distance_m=0.03))
    near_sum = STAND.copy()
    near_sum[0] += [0.05, 0.0, 0.0]  # one foot 5 cm off: sum 5 cm
    spread = STAND + [0.02, 0.0, 0.0]  # every foot 2 cm off: sum 8 cm
    lib.add_steps(np.stack([near_sum, spread]), [0, 3], [[0.2, 0.1, 0.0], [0.0, -0.1, 0.0]])
    assert lib.select(STAND)[0] == 1  # the thesis' sum alone would take step 0
    assert StepLibrary().add_steps(np.stack([near_sum, spread]), [0, 3], np.zeros((2, 3))) is not None
    plain = StepLibrary()
    plain.add_steps(np.stack([near_sum, spread]), [0, 3], np.zeros((2, 3)))
    assert plain.select(STAND)[0] == 0
    far = StepLibrary(StepLibraryConfig(max_foot_distance_m=0.01))
    far.add_steps(np.stack([near_sum, spread]), [0, 3], np.zeros((2, 3)))
    assert far.select(STAND) is None  # nothing close enough: plan


def test_gait_mismatch_prefers_the_expected_leg_unless_another_is_much_nearer():
    lib = StepLibrary(StepLibraryConfig(gait_mismatch_m=0.05))
    a = STAND + [0.01, 0.0, 0.0]  # 4 cm summed, leg FL
    b = STAND + [0.002, 0.0, 0.0]  # 0.8 cm summed, leg HR
    lib.add_steps(np.stack([a, b]), [0, 3], np.zeros((2, 3)))
    assert lib.select(STAND, expected_leg=0)[0] == 0  # 4 cm < 0.8 + 5 cm
    assert lib.select(STAND, expected_leg=3)[0] == 1
    assert lib.select(STAND)[0] == 1  # without a gait phase: the thesis' lookup
    with pytest.raises(InvalidInputError, match="gait_mismatch_m"):
        StepLibraryConfig(gait_mismatch_m=-1.0)


def test_a_replan_after_library_steps_may_start_with_any_leg():
    """The first plan of a crossing may come after library steps: it may then start with any leg
    and fall back to the monitor's rules (it used to allow only the gait's next leg: after a
    stored FL step planned for another start, 10 cm ahead and 3 cm out, HR had no valid step and
    the robot was stuck after one step)."""
    from stack.dog.pybullet_backend import PyBulletBackendConfig, PyBulletQuadrupedBackend, standing_start
    from stack.dog.backend import JointCommand
    from stack.terrain.registry import load_registered_heightmap
    from stack.walk.crossing import CrossingConfig, cross_terrain
    from stack.walk.executor import measured_stance
    from stack.walk.stance import FL

    hm = load_registered_heightmap("flat")
    with PyBulletQuadrupedBackend(hm, PyBulletBackendConfig(seed=0)) as backend:
        surface = backend.terrain_heightmap
        body, q = standing_start(surface, xy_in_world=(0.3, 0.27), yaw_rad=0.0, params=backend.params, half_width_m=0.08)
        backend.reset(body=body, joint_angles_rad=q)
        for _ in range(30):
            state = backend.step(JointCommand.hold(q))
        stance = measured_stance(state)
        lib = StepLibrary()
        target = stance[FL] + [0.097, 0.032, 0.0]
        lib.add_steps(stance[None], [FL], target[None])
        source = LibrarySource(lib)
        result = cross_terrain(backend, surface, (0.8, 0.27), config=CrossingConfig(), source=source)
    assert result.steps > 1 and result.planner_invocations >= 1
    assert result.status == "reached", result.status


def test_library_picture_is_written(tmp_path):
    from stack.terrain.registry import load_registered_heightmap
    from stack.walk.figures import save_step_library_figure

    rng = np.random.default_rng(3)
    lib = StepLibrary()
    for k in range(3):
        lib.add_plan(random_plan(rng, offset=0.05 * k))
    out = save_step_library_figure(lib, tmp_path / "sub" / "fig3_9.png", load_registered_heightmap("flat"), goal_xy=(1.5, 0.3))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000
    with pytest.raises(InvalidInputError, match="library"):
        save_step_library_figure(object(), tmp_path / "x.png")


def test_candidates_offer_the_next_nearest_steps_after_the_monitor_rejects_one():
    """``StepLibraryConfig.candidates`` (not in the thesis): the safety monitor may reject up to
    that many steps from one stance, nearest first, before the robot plans; with
    ``fallback_same_leg`` the steps after the first are only the gait's next leg's."""
    stances = np.stack([STAND + [d, 0.0, 0.0] for d in (0.001, 0.002, 0.003)])
    legs = [3, 3, 0]

    def source(**kw):
        src = LibrarySource(StepLibrary(StepLibraryConfig(**kw)))
        src.library.add_steps(stances, legs, np.zeros((3, 3)))
        return src

    def offered(src, expected_leg=0):
        keys = []
        step = src.next_step(STAND, expected_leg)
        while step is not None:
            keys.append(step.key)
            src.unsafe(step)
            step = src.next_step(STAND, expected_leg)
        return keys

    assert offered(source()) == [0]  # the thesis' rule: the nearest, then plan
    assert offered(source(candidates=2)) == [0, 1]
    assert offered(source(candidates=5)) == [0, 1, 2]
    assert offered(source(candidates=5, fallback_same_leg=True)) == [0, 2]
    assert offered(source(candidates=5, fallback_same_leg=True), expected_leg=3) == [0, 1]
    src = source(candidates=3)
    src.unsafe(src.next_step(STAND, 0))
    step = src.next_step(STAND, 0)
    assert step.key == 1
    src.step_done(step, "done")  # a new stance: every step may be offered again
    assert src.next_step(STAND, 0).key == 0
    assert src.library.counts.tolist() == [0, 1, 0]  # rejected steps are not counted as taken
    with pytest.raises(InvalidInputError, match="candidates"):
        StepLibraryConfig(candidates=0)
    with pytest.raises(InvalidInputError, match="fallback_same_leg"):
        StepLibraryConfig(fallback_same_leg=1)


def test_other_legs_are_offered_once_a_legs_support_triangle_fails_the_incircle_rule():
    """``other_legs_after_incircle`` (not in the thesis): a step rejected for the in-circle of its
    support triangle rules out every step of that leg from the stance, so the next offers are the
    other legs' (even with ``fallback_same_leg``); other rules keep the same-leg fallback."""
    stances = np.stack([STAND + [d, 0.0, 0.0] for d in (0.001, 0.002, 0.003, 0.004)])
    legs = [0, 0, 1, 2]

    def offered(reasons, **kw):
        src = LibrarySource(StepLibrary(StepLibraryConfig(candidates=6, fallback_same_leg=True, **kw)))
        src.library.add_steps(stances, legs, np.zeros((4, 3)))
        keys, step = [], src.next_step(STAND, 0)
        while step is not None:
            keys.append(step.key)
            src.unsafe(step, reasons.get(step.key, "unreachable"))
            step = src.next_step(STAND, 0)
        return keys

    assert offered({0: "incircle"}) == [0, 1]  # off: the same leg only
    assert offered({0: "incircle"}, other_legs_after_incircle=True) == [0, 2, 3]
    assert offered({0: "unreachable"}, other_legs_after_incircle=True) == [0, 1]
    assert offered({0: "incircle", 2: "incircle"}, other_legs_after_incircle=True) == [0, 2, 3]
    # a step taken (or a new plan) forgets the blocked legs
    src = LibrarySource(StepLibrary(StepLibraryConfig(candidates=6, fallback_same_leg=True,
                                                      other_legs_after_incircle=True)))
    src.library.add_steps(stances, legs, np.zeros((4, 3)))
    src.unsafe(src.next_step(STAND, 0), "incircle")
    step = src.next_step(STAND, 0)
    assert step.key == 2
    src.step_done(step, "done")
    assert src.next_step(STAND, 0).key == 0
    with pytest.raises(InvalidInputError, match="other_legs_after_incircle"):
        StepLibraryConfig(other_legs_after_incircle="yes")


def test_candidates_after_a_step_that_ended_early():
    """``candidates_after_early_end``: right after a step that ended early (a caught tip) at most
    that many steps are offered from the stance; after a completed step, ``candidates`` again."""
    stances = np.stack([STAND + [d, 0.0, 0.0] for d in (0.001, 0.002, 0.003)])

    def offered(src):
        keys, step = [], src.next_step(STAND, 0)
        while step is not None:
            keys.append(step.key)
            src.unsafe(step, "unreachable")
            step = src.next_step(STAND, 0)
        return keys

    src = LibrarySource(StepLibrary(StepLibraryConfig(candidates=3, candidates_after_early_end=1)))
    src.library.add_steps(stances, [0, 0, 0], np.zeros((3, 3)))
    assert offered(src) == [0, 1, 2]
    src.step_done(src.library.step(2), "tipping")
    assert offered(src) == [0]
    src.step_done(src.library.step(0), "done")
    assert offered(src) == [0, 1, 2]
    with pytest.raises(InvalidInputError, match="candidates_after_early_end"):
        StepLibraryConfig(candidates_after_early_end=0)


def test_lookup_after_recovery_is_the_librarys_choice():
    """After a recovery plan's steps sequential execution plans at once; the library plans at once
    unless ``lookup_after_recovery`` (then it asks for a step that passes the ordinary monitor)."""
    from stack.walk.crossing import SequentialSource

    assert SequentialSource().replan_after_recovery is True
    assert LibrarySource().replan_after_recovery is True
    assert LibrarySource(StepLibrary(StepLibraryConfig(lookup_after_recovery=True))).replan_after_recovery is False
    with pytest.raises(InvalidInputError, match="lookup_after_recovery"):
        StepLibraryConfig(lookup_after_recovery=None)


def plan_with_a_step_in_place(rng):
    """Four steps; the second puts its foot (HR) back where it was (thesis §3.4.3)."""
    plan = random_plan(rng, n=4)
    stances, legs, targets = [s.copy() for s in plan.stances], list(plan.legs), [t.copy() for t in plan.targets]
    targets[1] = stances[1][legs[1]].copy()  # in place: stance after it = stance before it
    for i in range(2, 5):
        stances[i] = stances[i - 1].copy()
        stances[i][legs[i - 1]] = targets[i - 1]
        if i < 4:
            targets[i] = stances[i][legs[i]] + [0.05, 0.0, 0.0]
    return Plan(stances, legs, targets)


@pytest.mark.parametrize("kd", [512, 1])
def test_the_library_skips_a_step_in_place_and_takes_the_plans_next_step(kd, tmp_path):
    rng = np.random.default_rng(9)
    plan = plan_with_a_step_in_place(rng)
    assert np.array_equal(plan.stances[1], plan.stances[2])  # the lookup cannot tell them apart
    lib = StepLibrary(StepLibraryConfig(kdtree_min_steps=kd))
    lib.add_plan(plan)
    assert lib.in_place.tolist() == [False, True, False, False]
    query = plan.stances[1] + rng.normal(0, 0.003, (4, 3))
    for _ in range(3):  # never the step in place, however often the robot stands there
        i, slow, _ = lib.select(query)
        assert i == 2
    idx, vals = lib.nearest(plan.stances[1], k=4)
    assert 1 not in idx[np.isfinite(vals)].tolist()
    # the thesis' tie to the lower index: the step in place wins, then again (slowed down)
    plain = StepLibrary(StepLibraryConfig(kdtree_min_steps=kd, skip_in_place=False))
    plain.add_plan(plan)
    assert plain.select(query)[:2] == (1, 1.0) and plain.select(query)[:2] == (1, 1.5)
    # the flags come back from the store
    with open_step_store(tmp_path / "s.sqlite", terrain_name="flat", terrain_hash="cd" * 32, goal_xy=(1.0, 0.3),
                         goal_radius_m=0.05) as store:
        append_plan_to_store(store, plan)
        append_plan_to_store(store, random_plan(rng))
        again = load_step_library(store)
    assert again.in_place.tolist() == [False, True, False, False] + [False] * 6
    with pytest.raises(InvalidInputError, match="skip_in_place"):
        StepLibraryConfig(skip_in_place=1)
