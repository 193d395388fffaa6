"""`stack terrain build | show | check | list`: outputs, exit codes, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from stack.cli.main import main
from stack.terrain import load_heightmap
from stack.terrain.registry import load_registered_heightmap, terrain_path

ROOT = Path(__file__).resolve().parents[1]


def run(*args):
    return subprocess.run([sys.executable, "-m", "stack", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)


def one_line_error(capsys, argv, rc=2) -> str:
    assert main([str(a) for a in argv]) == rc
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def test_build_check_show_round_trip(tmp_path, capsys):
    out = tmp_path / "rocks.npz"
    assert main(["terrain", "build", "rocks_board", "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    hm = load_heightmap(out)
    assert hm.content_hash() == load_registered_heightmap("rocks_board").content_hash() and hm.name == "rocks_board"
    assert main(["terrain", "check", str(out)]) == 0
    assert capsys.readouterr().out.startswith("ok: rocks_board: 123 x 123 cells at 5 mm")
    spec_file = terrain_path("gap")
    assert main(["terrain", "check", str(spec_file)]) == 0
    assert "ok: gap (3 boards" in capsys.readouterr().out
    for source in (out, spec_file):
        png = tmp_path / f"{Path(source).stem}.png"
        assert main(["terrain", "show", str(source), "--out", str(png)]) == 0
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    capsys.readouterr()
    assert main(["terrain", "list"]) == 0
    assert "modular_rocks: Thesis §3.4.3" in capsys.readouterr().out


def test_bad_inputs_exit_2_with_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    np.savez(bad, heights=np.zeros((4, 4)), resolution=np.float64(-1.0), origin=np.zeros(2))
    assert "resolution: must be positive" in one_line_error(capsys, ["terrain", "check", bad])
    nan = tmp_path / "nan.npz"
    np.savez(nan, heights=np.full((4, 4), np.nan), resolution=np.float64(0.01), origin=np.zeros(2))
    assert "heights: must be finite" in one_line_error(capsys, ["terrain", "check", nan])
    missing = tmp_path / "missing.npz"
    np.savez(missing, heights=np.zeros((4, 4)), resolution=np.float64(0.01))
    assert "origin: required key is missing" in one_line_error(capsys, ["terrain", "show", missing, "--out", tmp_path / "m.png"])
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"PK\x03\x04 not really a zip")
    assert "file:" in one_line_error(capsys, ["terrain", "check", garbage])
    spec = tmp_path / "s.json"
    spec.write_text(json.dumps({"format": "stack-terrain/1", "name": "x", "boards": [{"type": "rocks", "position": [0, 0]}]}))
    assert "boards[0].type: must be one of" in one_line_error(capsys, ["terrain", "build", spec, "--out", tmp_path / "o.npz"])
    assert "unknown terrain" in one_line_error(capsys, ["terrain", "check", "lava"])
    assert "--out: must be a .npz" in one_line_error(capsys, ["terrain", "build", "gap", "--out", tmp_path / "o.txt"])
    assert "--out: must be a .png" in one_line_error(capsys, ["terrain", "show", "gap", "--out", tmp_path / "o.jpg"])
    good = tmp_path / "good.npz"
    assert main(["terrain", "build", "gap", "--out", str(good)]) == 0
    capsys.readouterr()
    assert "not a heightmap" in one_line_error(capsys, ["terrain", "build", good, "--out", tmp_path / "again.npz"])
    assert "no such file" in one_line_error(capsys, ["terrain", "check", tmp_path / "none.json"])
    assert "required" in one_line_error(capsys, ["terrain", "build", "gap"])


def test_the_console_process_prints_no_traceback(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"\x93NUMPY garbage")
    proc = run("terrain", "check", bad)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr and "file: is not a heightmap" in proc.stderr
    ok = run("terrain", "check", "modular_rocks")
    assert ok.returncode == 0 and ok.stderr == "" and ok.stdout.startswith("ok: modular_rocks")
