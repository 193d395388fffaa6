"""The crossing trace ``stack-dog-trace/1`` (issue 6 §6): recorder, save / load round trip, one-line
errors naming the field, and the fig. 1.6 picture. No simulator: states are built by hand."""

from __future__ import annotations

import math
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from stack.dog.backend import QuadrupedState
from stack.errors import InvalidInputError
from stack.terrain.heightmap import heightmap_from_arrays
from stack.walk.trace import (
    STEP_OUTCOMES,
    SUMMARY_KEYS,
    TRACE_FORMAT,
    CrossingRecorder,
    CrossingTrace,
    load_crossing_trace,
    save_crossing_trace,
)

ROOT = Path(__file__).resolve().parents[1]
ARRAY_FIELDS = ("tick_time_s", "body_position_in_world_m", "body_quaternion_xyzw", "joint_angles_rad",
                "commanded_joint_angles_rad", "foot_contacts", "step_leg", "step_stance", "step_target",
                "step_start_time_s", "step_end_time_s", "step_outcome", "plan_time_s", "plan_planning_time_s",
                "plan_status", "plan_steps", "plan_reason")


def _terrain():
    """A 0.6 x 0.4 m board with two bumps, 1 cm cells."""
    x = np.arange(61) * 0.01
    y = np.arange(41) * 0.01
    X, Y = np.meshgrid(x, y)
    h = 0.03 * np.exp(-((X - 0.2) ** 2 + (Y - 0.2) ** 2) / 0.003) + 0.02 * np.exp(-((X - 0.45) ** 2 + (Y - 0.1) ** 2) / 0.002)
    return heightmap_from_arrays(h, 0.01, (0.0, 0.0), name="bumps")


def _state(k: int, x: float, y: float, noise: float = 0.0) -> QuadrupedState:
    q = np.linspace(-1, 1, 12) + 0.001 * k
    contacts = np.array([k % 4 != 0, True, True, True])
    yaw = 0.01 * k
    quat = [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]
    kw = dict(time_s=0.01 * k, body_velocity_in_world_m_s=np.zeros(3), body_angular_velocity_in_world_rad_s=np.zeros(3),
              joint_rates_rad_s=np.zeros(12), foot_contacts=contacts)
    truth = QuadrupedState(body_position_in_world_m=[x, y, 0.15], body_quaternion_xyzw=quat, joint_angles_rad=q, **kw)
    if noise == 0.0:
        return truth
    return QuadrupedState(body_position_in_world_m=[x + noise, y - noise, 0.15], body_quaternion_xyzw=quat,
                          joint_angles_rad=q + noise, truth=truth, **kw)


def _stance(x: float, y: float) -> np.ndarray:
    return np.array([[x + 0.07, y + 0.07, 0.01], [x + 0.07, y - 0.07, 0.01], [x - 0.07, y + 0.07, 0.0], [x - 0.07, y - 0.07, 0.0]])


def _recorded(*, ticks: int = 120, steps: bool = True, noise: float = 0.0005, embed: bool = True,
              summary: dict | None = None) -> CrossingTrace:
    hm = _terrain()
    rec = CrossingRecorder(terrain=hm, terrain_name="bumps board", start=(0.1, 0.2, 0.0), goal_xy=(0.5, 0.2),
                           goal_radius_m=0.05, embed_heightmap=embed)
    for k in range(ticks):
        x = 0.1 + 0.4 * k / max(ticks - 1, 1)
        y = 0.2 + 0.01 * math.sin(k / 10)
        s = _state(k, x, y, noise)
        rec.record_tick(state=s, commanded_joint_angles_rad=s.joint_angles_rad + 0.01)
        if steps and k % 10 == 0:
            stance = _stance(x, y)
            leg = (0, 3, 1, 2)[(k // 10) % 4]
            outcome = "unsafe" if k == 50 else "done"
            rec.record_step(leg=leg, stance=stance, target=stance[leg] + [0.04, 0.0, 0.005], start_time_s=0.01 * k,
                            end_time_s=0.01 * k + 0.08, outcome=outcome)
        if steps and k in (0, 60):
            rec.record_plan(time_s=0.01 * k, planning_time_s=0.25 + k / 1000, status="found", steps=12 - k // 10,
                            reason="start" if k == 0 else "unsafe")
    return rec.finish(summary)


def _assert_same(a: CrossingTrace, b: CrossingTrace) -> None:
    for name in ARRAY_FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and x.dtype.kind == y.dtype.kind and np.array_equal(x, y), name
    for name in ("measured_body_position_in_world_m", "measured_body_quaternion_xyzw"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None) and (x is None or np.array_equal(x, y)), name
    assert np.array_equal(a.start, b.start) and np.array_equal(a.goal_xy, b.goal_xy) and a.goal_radius_m == b.goal_radius_m
    assert (a.terrain_name, a.terrain_hash, a.summary) == (b.terrain_name, b.terrain_hash, b.summary)
    assert (a.heightmap is None) == (b.heightmap is None)
    if a.heightmap is not None:
        assert a.heightmap.content_hash() == b.heightmap.content_hash() and a.heightmap.name == b.heightmap.name


def _rewrite(src: Path, dst: Path, *, drop: tuple[str, ...] = (), **replace) -> Path:
    """Copy the archive ``src`` to ``dst`` without the keys ``drop`` and with ``replace``d arrays."""
    with np.load(src, allow_pickle=False) as data:
        payload = {k: data[k] for k in data.files if k not in drop}
    payload.update({k: np.asarray(v) for k, v in replace.items()})
    with open(dst, "wb") as fh:
        np.savez(fh, **payload)
    return dst


# ----------------------------------------------------------------------------- recorder and format
def test_round_trip_save_load_is_equal(tmp_path):
    trace = _recorded()
    assert trace.num_ticks == 120 and trace.num_steps == 12 and trace.num_plans == 2
    assert trace.measured_body_position_in_world_m is not None  # truth and measurement differ
    assert np.allclose(trace.body_position_in_world_m[0], [0.1, 0.2, 0.15])  # the truth is the body pose
    assert np.allclose(trace.measured_body_position_in_world_m[0], [0.1005, 0.1995, 0.15])
    assert trace.terrain_hash == _terrain().content_hash()
    path = save_crossing_trace(trace, tmp_path / "sub" / "run.npz")
    assert path.exists() and not list(path.parent.glob("*.tmp*"))  # atomic: no temporary left
    _assert_same(trace, load_crossing_trace(path))
    bare = _recorded(noise=0.0, embed=False)
    assert bare.heightmap is None and bare.measured_body_position_in_world_m is None and bare.terrain_hash
    back = load_crossing_trace(save_crossing_trace(bare, tmp_path / "bare.trace"))  # any suffix: written as given
    _assert_same(bare, back)
    with zipfile.ZipFile(tmp_path / "bare.trace") as z:
        assert "format.npy" in z.namelist()
    with np.load(tmp_path / "bare.trace") as data:
        assert str(data["format"]) == TRACE_FORMAT == "stack-dog-trace/1"


def test_the_summary_is_completed_from_the_recording_and_the_callers_entries_win():
    trace = _recorded()
    s = trace.summary
    assert set(SUMMARY_KEYS) <= set(s)
    assert s["reached"] is True and s["steps"] == 12 and s["planner_invocations"] == 2 and s["falls"] == 0
    assert s["planning_time_s"] == pytest.approx(0.25 + 0.31) and s["sim_time_s"] == pytest.approx(1.19)
    assert s["speed_cm_s"] == pytest.approx(40.0 / 1.19)
    given = _recorded(summary={"reached": False, "status": "stuck", "replans": ["start", "unsafe"], "falls": 0})
    assert given.summary["reached"] is False and given.summary["status"] == "stuck" and given.summary["steps"] == 12
    with pytest.raises(InvalidInputError, match="summary.reached"):
        _recorded(summary={"reached": "yes"})
    with pytest.raises(InvalidInputError, match="summary.steps"):
        _recorded(summary={"steps": -1})
    with pytest.raises(InvalidInputError, match="summary"):
        _recorded(summary={"wall": object()})


def test_recorder_validates_steps_and_plans():
    rec = CrossingRecorder(start=(0, 0, 0), goal_xy=(1, 0), goal_radius_m=0.05)
    stance = _stance(0.0, 0.0)
    with pytest.raises(InvalidInputError, match="outcome"):
        rec.record_step(leg=0, stance=stance, target=stance[0], start_time_s=0, end_time_s=1, outcome="tripped")
    with pytest.raises(InvalidInputError, match="leg"):
        rec.record_step(leg=4, stance=stance, target=stance[0], start_time_s=0, end_time_s=1, outcome="done")
    with pytest.raises(InvalidInputError, match="stance"):
        rec.record_step(leg=0, stance=stance[:3], target=stance[0], start_time_s=0, end_time_s=1, outcome="done")
    with pytest.raises(InvalidInputError, match="target"):
        rec.record_step(leg=0, stance=stance, target=[0, math.nan, 0], start_time_s=0, end_time_s=1, outcome="done")
    with pytest.raises(InvalidInputError, match="planning_time_s"):
        rec.record_plan(time_s=0.0, planning_time_s=math.inf)
    with pytest.raises(InvalidInputError, match="goal_radius_m"):
        CrossingRecorder(start=(0, 0, 0), goal_xy=(1, 0), goal_radius_m=0.0)
    with pytest.raises(InvalidInputError, match="start"):
        CrossingRecorder(start=(0, 0), goal_xy=(1, 0), goal_radius_m=0.05)
    rec.record_step(leg="HR", stance=stance, target=stance[3], start_time_s=0, end_time_s=1, outcome="fall")
    t = rec.finish()
    assert t.step_leg.tolist() == [3] and t.summary["falls"] == 1 and set(STEP_OUTCOMES) >= {"done", "unsafe", "unreachable", "fall"}


@pytest.mark.parametrize("drop", ["step_stance", "tick_time_s", "summary_json", "goal_xy", "plan_reason", "heightmap_resolution_m"])
def test_a_missing_field_is_rejected_naming_it(tmp_path, drop):
    src = save_crossing_trace(_recorded(), tmp_path / "ok.npz")
    bad = _rewrite(src, tmp_path / "bad.npz", drop=(drop,))
    with pytest.raises(InvalidInputError) as info:
        load_crossing_trace(bad)
    assert info.value.field == drop and drop in str(info.value) and "\n" not in str(info.value)
    assert str(bad) in str(info.value)


@pytest.mark.parametrize("field,value,reason", [
    ("body_position_in_world_m", np.zeros((120, 2)), "shape"),
    ("joint_angles_rad", np.full((120, 12), np.nan), "finite"),
    ("commanded_joint_angles_rad", np.zeros((119, 12)), "rows"),
    ("step_outcome", np.array(["done"] * 11 + ["tripped"]), "must be one of"),
    ("step_leg", np.full(12, 7), "legs 0-3"),
    ("body_quaternion_xyzw", np.zeros((120, 4)), "unit"),
    ("tick_time_s", np.arange(120)[::-1] * 0.01, "decrease"),
    ("goal_radius_m", np.array(-1.0), "positive"),
    ("summary_json", np.array("{not json"), "JSON"),
    ("heightmap_heights_m", np.zeros(5), "2-D"),
    ("terrain_hash", np.array("0" * 64), "does not match"),
])
def test_a_corrupt_field_is_rejected_in_one_line_naming_it(tmp_path, field, value, reason):
    src = save_crossing_trace(_recorded(), tmp_path / "ok.npz")
    bad = _rewrite(src, tmp_path / "bad.npz", **{field: value})
    with pytest.raises(InvalidInputError, match=reason) as info:
        load_crossing_trace(bad)
    message = str(info.value)
    assert field in message and "\n" not in message and len(message) < 300


def test_wrong_format_tag_not_an_archive_and_missing_files_are_rejected(tmp_path):
    src = save_crossing_trace(_recorded(), tmp_path / "ok.npz")
    with pytest.raises(InvalidInputError, match=r"format: must be 'stack-dog-trace/1' \(got 'stack-trace/1'\)"):
        load_crossing_trace(_rewrite(src, tmp_path / "maze.npz", format="stack-trace/1"))
    with pytest.raises(InvalidInputError, match="format: is missing"):
        load_crossing_trace(_rewrite(src, tmp_path / "untagged.npz", drop=("format",)))
    (tmp_path / "junk.npz").write_bytes(b"not a zip at all")
    with pytest.raises(InvalidInputError, match="cannot be read"):
        load_crossing_trace(tmp_path / "junk.npz")
    with pytest.raises(InvalidInputError, match="no such file"):
        load_crossing_trace(tmp_path / "nothing.npz")
    with pytest.raises(InvalidInputError, match="trace"):
        save_crossing_trace({"not": "a trace"}, tmp_path / "x.npz")


def test_empty_trace_round_trips(tmp_path):
    rec = CrossingRecorder(terrain=_terrain(), start=(0.1, 0.2, 0.5), goal_xy=(0.5, 0.2), goal_radius_m=0.05)
    trace = rec.finish({"reached": False, "status": "no_plan"})
    assert trace.num_ticks == trace.num_steps == trace.num_plans == 0
    assert trace.step_stance.shape == (0, 4, 3) and trace.joint_angles_rad.shape == (0, 12)
    assert trace.summary["sim_time_s"] == 0.0 and trace.summary["speed_cm_s"] == 0.0
    _assert_same(trace, load_crossing_trace(save_crossing_trace(trace, tmp_path / "empty.npz")))


def test_record_tick_is_cheap():
    rec = CrossingRecorder(start=(0, 0, 0), goal_xy=(1, 0), goal_radius_m=0.05)
    states = [_state(k, 0.001 * k, 0.0, 0.0005) for k in range(2000)]
    q = np.zeros(12)
    t0 = time.perf_counter()
    for s in states:
        rec.record_tick(state=s, commanded_joint_angles_rad=q)
    per_tick = (time.perf_counter() - t0) / len(states)
    # a guard against pathological costs only (it runs beside the other tests: 50 us failed
    # once on the loaded 2-core machine); the cost itself, 0.6 us, is in docs/walk_trace.md
    assert per_tick < 1e-3
    t0 = time.perf_counter()
    trace = rec.finish()
    assert trace.num_ticks == 2000 and time.perf_counter() - t0 < 5.0


# ----------------------------------------------------------------------------- the picture
_LEG_RGB = {"FL": (1.0, 0.0, 0.0), "FR": (0.0, 0.5, 0.0), "HL": (1.0, 0.843, 0.0), "HR": (0.0, 0.0, 1.0)}


def _colour_counts(png: Path) -> dict[str, int]:
    import matplotlib.image as mpimg

    rgb = mpimg.imread(png)[..., :3]
    return {leg: int((np.abs(rgb - np.array(c)).max(axis=-1) < 0.12).sum()) for leg, c in _LEG_RGB.items()}


def test_the_figure_is_a_png_with_the_leg_colours(tmp_path):
    from stack.walk.figures import save_crossing_figure

    trace = load_crossing_trace(save_crossing_trace(_recorded(), tmp_path / "run.npz"))
    out = save_crossing_figure(trace, tmp_path / "fig" / "run.png")
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and 20_000 < len(data) < 2_000_000
    import matplotlib.image as mpimg

    h, w = mpimg.imread(out).shape[:2]
    assert 400 < w < 2500 and 300 < h < 2500
    # the legend shows each colour once; the stance crosses add many more pixels of each
    empty = save_crossing_figure(_recorded(steps=False), tmp_path / "nosteps.png")
    full, none = _colour_counts(out), _colour_counts(empty)
    for leg in _LEG_RGB:
        assert full[leg] > none[leg] + 100, (leg, full[leg], none[leg])
    # no embedded heightmap: given one, or a white background
    bare = _recorded(embed=False)
    assert save_crossing_figure(bare, tmp_path / "given.png", heightmap=_terrain()).stat().st_size > 20_000
    assert save_crossing_figure(bare, tmp_path / "white.png", show_targets=False).stat().st_size > 10_000
    other = heightmap_from_arrays(np.zeros((5, 5)), 0.1, (0.0, 0.0))
    with pytest.raises(InvalidInputError, match="heightmap"):
        save_crossing_figure(bare, tmp_path / "wrong.png", heightmap=other)


def test_the_figure_of_an_empty_trace(tmp_path):
    from stack.walk.figures import save_crossing_figure

    rec = CrossingRecorder(terrain=_terrain(), start=(0.1, 0.2, 0.0), goal_xy=(0.5, 0.2), goal_radius_m=0.05)
    out = save_crossing_figure(rec.finish({"reached": False, "status": "no_plan"}), tmp_path / "empty.png")
    assert out.read_bytes()[:4] == b"\x89PNG"
    bare = CrossingRecorder(start=(0.1, 0.2, 0.0), goal_xy=(0.5, 0.2), goal_radius_m=0.05).finish()
    assert save_crossing_figure(bare, tmp_path / "bare.png").stat().st_size > 5_000


def test_layering_trace_is_plain_numpy_and_only_figures_draw():
    from test_layering import imported_modules

    assert not imported_modules(ROOT / "stack" / "walk" / "trace.py") & {"matplotlib", "pybullet", "stack._pybullet",
                                                                          "stack.walk.figures"}
    for path in (ROOT / "stack" / "walk").glob("*.py"):
        if path.name != "figures.py":
            mods = imported_modules(path)
            assert "matplotlib" not in mods and "stack.walk.figures" not in mods, path
