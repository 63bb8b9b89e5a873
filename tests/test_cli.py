"""The command line: what it prints, what it writes, and how it fails."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tprl import surfaces
from tprl.cli import main
from tprl.io import read_landmarks, read_mesh, write_landmarks, write_mesh
from tprl.mesh import FaceMesh


def test_geodesics_check_builtin_disk(tmp_path, capsys):
    out = tmp_path / "check.json"
    assert main(["geodesics-check", "--builtin", "disk", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "dijkstra" in printed and "heat" in printed and "mean vs euclidean" in printed
    report = json.loads(out.read_text())
    rows = {r["method"]: r for r in report["rows"]}
    assert rows["exact"]["mean_error_vs_truth"] < 1e-9
    assert rows["heat"]["mean_error_vs_truth"] < rows["dijkstra"]["mean_error_vs_truth"]


def test_geodesics_check_on_a_file_with_landmarks(tmp_path, capsys):
    V, F = surfaces.flat_disk(30.0, n_vertices=800, seed=3)
    write_mesh(tmp_path / "disk.ply", V, F)
    write_landmarks(tmp_path / "marks.txt", {"a": V[5], "b": V[300], "c": V[600]})
    assert main(["geodesics-check", str(tmp_path / "disk.ply"), "--landmarks", str(tmp_path / "marks.txt"),
                 "--methods", "dijkstra,heat"]) == 0
    printed = capsys.readouterr().out
    assert "sources [5, 300, 600]" in printed
    assert "exact " not in printed.split("\n", 2)[2]  # exact is the reference, not a row


def test_bad_mesh_file_is_one_line_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "broken.off"
    bad.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n")
    out = tmp_path / "check.json"
    assert main(["geodesics-check", str(bad), "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tprl: error: ") and "broken.off" in err and err.count("\n") == 1
    assert not out.exists()


def test_missing_file(tmp_path, capsys):
    assert main(["geodesics-check", str(tmp_path / "nope.obj")]) == 2
    assert "nope.obj" in capsys.readouterr().err


def test_preprocess_writes_the_mesh_and_landmarks(tmp_path, capsys):
    V, F = surfaces.bumpy_disk(60.0, n_vertices=2000, seed=4)
    idx = [100, 700, 1500]
    write_mesh(tmp_path / "raw.obj", V, F)
    np.savetxt(tmp_path / "raw.lmk", V[idx])
    out, marks = tmp_path / "clean.ply", tmp_path / "clean.lmk"
    assert main(["preprocess", str(tmp_path / "raw.obj"), "-o", str(out), "--landmarks", str(tmp_path / "raw.lmk"),
                 "--landmarks-out", str(marks), "--target-vertices", "3000"]) == 0
    assert "remesh" in capsys.readouterr().out
    mesh = read_mesh(out)
    assert abs(mesh.n_vertices - 3000) <= 150
    moved = read_landmarks(marks)
    assert list(moved) == ["right_eye_outer", "left_eye_outer", "nose_tip"]
    for name, i in zip(moved, idx):
        assert np.linalg.norm(moved[name] - V[i]) < 3.0  # within about one edge length


def test_preprocess_has_the_pre_processing_defaults_and_other_remeshing_choices(tmp_path, capsys):
    V, F = surfaces.bumpy_disk(60.0, n_vertices=2000, seed=4)
    write_mesh(tmp_path / "raw.obj", V, F)
    assert main(["preprocess", str(tmp_path / "raw.obj"), "-o", str(tmp_path / "default.ply")]) == 0
    assert abs(read_mesh(tmp_path / "default.ply").n_vertices - 8000) <= 400   # PreprocessConfig's target
    assert main(["preprocess", str(tmp_path / "raw.obj"), "-o", str(tmp_path / "kept.ply"), "--no-remesh"]) == 0
    assert read_mesh(tmp_path / "kept.ply").n_vertices == len(V)
    assert main(["preprocess", str(tmp_path / "raw.obj"), "-o", str(tmp_path / "edge.ply"),
                 "--target-edge-length", "3"]) == 0
    assert "remesh" in capsys.readouterr().out
    assert main(["preprocess", str(tmp_path / "raw.obj"), "-o", str(tmp_path / "both.ply"),
                 "--target-edge-length", "3", "--target-vertices", "3000"]) == 2
    assert "at most one of target_vertices and target_edge_length" in capsys.readouterr().err


def test_preprocess_refuses_a_landmark_off_the_face(tmp_path, capsys):
    V, F = surfaces.bumpy_disk(60.0, n_vertices=1000, seed=5)
    write_mesh(tmp_path / "raw.obj", FaceMesh(V, F))
    np.savetxt(tmp_path / "raw.lmk", [V[1], V[2], V[3] + [0, 0, 40.0]])
    out = tmp_path / "clean.ply"
    assert main(["preprocess", str(tmp_path / "raw.obj"), "-o", str(out), "--landmarks", str(tmp_path / "raw.lmk")]) == 2
    err = capsys.readouterr().err
    assert "nose_tip" in err and "from the surface" in err
    assert not out.exists()


def test_version(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.startswith("tprl ")


def test_ctrl_c_ends_with_one_line_and_status_130(tmp_path, capsys, monkeypatch):
    import tprl.cli.face

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(tprl.cli.face, "_run_compare", interrupted)
    assert main(["compare", str(tmp_path / "a.npz"), str(tmp_path / "b.npz")]) == 130
    err = capsys.readouterr().err
    assert err == "tprl: interrupted\n"
