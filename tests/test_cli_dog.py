"""``stack dog stand TERRAIN --seconds T [--json] [--gui]`` (issue 5 §4)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from stack.cli.main import main
from stack.dog.kinematics import standing_body_height_m


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_stand_on_flat_ground_json(capsys):
    code, out, err = run(capsys, "dog", "stand", "flat", "--seconds", "2", "--json")
    assert code == 0 and err == ""
    report = json.loads(out)
    assert report["terrain"] == "flat" and report["fell"] is False and report["fall_reason"] is None
    assert report["body_height_m"] == pytest.approx(standing_body_height_m(), abs=0.003)
    assert report["max_tilt_deg"] < 0.5 and report["realtime_factor"] > 1.0
    assert report["simulated_s"] == pytest.approx(2.0)
    assert all(report["feet_in_contact"].values())
    assert set(report) >= {"fell", "body_height_m", "max_tilt_deg", "realtime_factor", "peak_torque_nm"}
    assert all(report["peak_torque_nm"][k] < report["torque_limit_nm"][k] for k in report["peak_torque_nm"])


def test_stand_on_a_registered_rocks_board(capsys):
    from stack.terrain import registry

    if "rocks_board" not in registry.registered_terrains():  # pragma: no cover
        pytest.skip("rocks_board not registered")
    code, out, _ = run(capsys, "dog", "stand", "rocks_board", "--seconds", "2", "--json")
    report = json.loads(out)
    assert code == 0 and report["fell"] is False and report["terrain"] == "rocks_board"
    assert 0.13 < report["body_height_m"] < 0.16 and report["max_tilt_deg"] < 10
    assert report["terrain_resolution_m"] == pytest.approx(0.01)


def test_stand_on_a_heightmap_file_with_text_output(capsys, tmp_path):
    from stack.terrain.heightmap import heightmap_from_arrays, save_heightmap

    x = np.arange(61) * 0.01
    heights = 0.01 * np.sin(x[None, :] * 20) * np.cos(x[:, None] * 15) + 0.03  # gentle bumps, 3 cm up
    path = save_heightmap(heightmap_from_arrays(heights, 0.01, (0.0, 0.0), name="bumps"), tmp_path / "bumps.npz")
    code, out, err = run(capsys, "dog", "stand", str(path), "--seconds", "1", "--x", "0.3", "--y", "0.3", "--yaw-deg", "30")
    assert code == 0 and err == ""
    assert out.startswith("stood 1.00 s on bumps:") and "x real time" in out and out.count("\n") == 1


@pytest.mark.parametrize("argv, needle", [
    (["dog", "stand", "no_such_terrain"], "unknown terrain"),
    (["dog", "stand", "flat", "--seconds", "0"], "--seconds"),
    (["dog", "stand", "flat", "--seconds", "nan"], "--seconds"),
    (["dog", "stand", "flat", "--x", "0.1"], "--x/--y"),
    (["dog", "stand", "flat", "--seed", "-3"], "--seed"),
    (["dog", "stand", "rocks_board", "--x", "5", "--y", "5"], "feet"),
    (["dog", "stand"], "TERRAIN"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, argv, needle):
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("error:") and needle in err


def test_malformed_heightmap_file_is_exit_2(capsys, tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, heights=np.full((4, 4), np.nan), resolution=0.01, origin=np.zeros(2))
    code, _, err = run(capsys, "dog", "stand", str(bad), "--seconds", "1")
    assert code == 2 and err.count("\n") == 1 and "bad.npz" in err


def test_gui_without_display_is_one_line(capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    code, out, err = run(capsys, "dog", "stand", "flat", "--seconds", "1", "--gui")
    assert code == 1 and out == "" and err.count("\n") == 1 and "display" in err


def test_console_entry_point_prints_clean_json():
    """The installed script path (python -m stack): stdout is one JSON line, stderr stays empty
    (no PyBullet banner)."""
    proc = subprocess.run([sys.executable, "-m", "stack", "dog", "stand", "flat", "--seconds", "0.5", "--json"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert json.loads(proc.stdout)["fell"] is False
