"""Tests of the ``tprl data synth`` and ``tprl data info`` commands."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import types

import numpy as np
import pytest

import analytic_face as af
from tprl.data import EXPRESSIONS, FaceDataset, FaceScan, ScanInfo
from tprl.data.bu3dfe import bu3dfe_dataset, write_bu3dfe
from tprl.cli.data import add_commands as add_data_commands
from tprl.errors import MeshFormatError, TprlError
from tprl.io import write_mesh


def run(argv):
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command", required=True)
    add_data_commands(sub)
    args = parser.parse_args(argv)
    return args.run(args)


@pytest.fixture(scope="module")
def face():
    return af.face_mesh(4.0), af.annotation()


def population(face, subjects, seed=0):
    """A stand-in for tprl.data.synthetic.synthetic_population: S x (NE + 6 x 4) analytic faces."""
    mesh, P = face
    infos = [ScanInfo(f"F{s + 1:04d}", e, i, f"fake seed {seed}")
             for s in range(subjects) for e in EXPRESSIONS for i in ((0,) if e == "NE" else (1, 2, 3, 4))]

    def load(info):
        shift = np.array([int(info.subject[1:]), EXPRESSIONS.index(info.expression), info.intensity]) * 0.1
        return FaceScan(info, mesh.with_landmarks({}), P + shift)

    return FaceDataset(infos, load, name="fake")


@pytest.fixture
def fake_synthetic(monkeypatch, face):
    calls = []
    module = types.ModuleType("tprl.data.synthetic")

    def synthetic_population(subjects, *, seed=0):
        calls.append((subjects, seed))
        return population(face, subjects, seed)

    module.synthetic_population = synthetic_population
    monkeypatch.setitem(sys.modules, "tprl.data.synthetic", module)
    return calls


def test_synth_writes_bu3dfe_layout(tmp_path, fake_synthetic, capsys):
    out = tmp_path / "pop"
    assert run(["data", "synth", str(out), "--subjects", "2", "--seed", "7",
                "--expressions", "NE,HA", "SU", "--intensities", "2", "4"]) == 0
    assert fake_synthetic == [(2, 7)]
    assert "wrote 10 scans of 2 subjects" in capsys.readouterr().out
    names = sorted(p.name for p in out.rglob("*.wrl"))
    assert names[:5] == ["F0001_HA02XX_F3D.wrl", "F0001_HA04XX_F3D.wrl", "F0001_NE00XX_F3D.wrl",
                         "F0001_SU02XX_F3D.wrl", "F0001_SU04XX_F3D.wrl"]
    assert len(bu3dfe_dataset(out)) == 10


@pytest.mark.parametrize("argv, match", [
    (["--expressions", "NE", "XX"], "unknown code 'XX'"),
    (["--intensities", "0"], "levels are 1 to 4"),
    (["--intensities", "high"], "expected levels 1 to 4"),
    (["--sfm-dir", "/nowhere"], "--sfm-dir applies to --source sfm only"),
])
def test_synth_bad_options(tmp_path, fake_synthetic, argv, match):
    with pytest.raises(ValueError, match=match):
        run(["data", "synth", str(tmp_path), *argv])


def test_synth_bad_subject_count(tmp_path, capsys):
    with pytest.raises(SystemExit):
        run(["data", "synth", str(tmp_path), "--subjects", "0"])
    assert "expected at least 1" in capsys.readouterr().err


def test_synth_sfm_passes_the_folder(tmp_path, monkeypatch, face):
    calls = []
    module = types.ModuleType("tprl.data.sfm")
    module.sfm_population = lambda subjects, *, sfm_dir=None, seed=0: calls.append((subjects, sfm_dir, seed)) or \
        population(face, subjects, seed)
    monkeypatch.setitem(sys.modules, "tprl.data.sfm", module)
    assert run(["data", "synth", str(tmp_path), "--source", "sfm", "--sfm-dir", "/models/sfm",
                "--subjects", "1", "--expressions", "NE"]) == 0
    assert calls == [(1, __import__("pathlib").Path("/models/sfm"), 0)]


def test_info_json_on_a_folder(tmp_path, face, capsys):
    write_bu3dfe(population(face, 2).select(expressions=["NE", "AN"], intensities=[3]), tmp_path)
    assert run(["data", "info", str(tmp_path), "--json"]) == 0
    captured = capsys.readouterr()
    scans = json.loads(captured.out)
    assert captured.err == ""
    assert [(s["subject"], s["expression"], s["intensity"]) for s in scans] == [
        ("F0001", "NE", 0), ("F0001", "AN", 3), ("F0002", "NE", 0), ("F0002", "AN", 3)]
    mesh, P = face
    first = scans[0]
    assert set(first) == {"path", "database", "subject", "expression", "intensity", "n_vertices", "n_faces",
                          "landmarks"}
    assert first["path"].endswith("F0001/F0001_NE00XX_F3D.wrl") and first["database"] == "BU-3DFE"
    assert (first["n_vertices"], first["n_faces"]) == (mesh.n_vertices, mesh.n_faces)
    assert set(first["landmarks"]) == {"right_eye_outer", "left_eye_outer", "nose_tip",
                                       "right_eye_inner", "left_eye_inner"}
    np.testing.assert_allclose(first["landmarks"]["right_eye_outer"], P[4] + [0.1, 0, 0])


def test_info_text_on_a_file(tmp_path, face, capsys):
    path = write_bu3dfe(population(face, 1)[:1], tmp_path)[0]
    assert run(["data", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "BU-3DFE F0001 NE00" in out and "right_eye_outer" in out and "1 scans of 1 subjects" in out


def test_info_on_a_plain_mesh_file(tmp_path, face, capsys):
    write_mesh(tmp_path / "face.ply", face[0])
    assert run(["data", "info", str(tmp_path / "face.ply"), "--json"]) == 0
    (entry,) = json.loads(capsys.readouterr().out)
    assert entry["subject"] is None and entry["expression"] is None and entry["landmarks"] == {}
    assert entry["n_faces"] == face[0].n_faces


def test_info_skip_bad(tmp_path, face, capsys, caplog):
    write_bu3dfe(population(face, 2).select(expressions=["NE"]), tmp_path)
    (tmp_path / "F0002" / "F0002_NE00XX_F3D.wrl").write_text("#VRML V2.0 utf8\n")  # a broken mesh
    write_mesh(tmp_path / "F0002" / "F0002_HAPPY.wrl", face[0])  # an unparsable name
    with pytest.raises(MeshFormatError, match="F0002_HAPPY.wrl: not a BU-3DFE file name"):
        run(["data", "info", str(tmp_path), "--json"])
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="tprl.data"):
        assert run(["data", "info", str(tmp_path), "--json", "--skip-bad"]) == 0
    captured = capsys.readouterr()
    assert [s["subject"] for s in json.loads(captured.out)] == ["F0001"]
    assert "tprl: 2 bad files skipped" in captured.err
    warnings = [r.getMessage() for r in caplog.records if "skipping bad file" in r.getMessage()]
    assert len(warnings) == 2  # each bad file reported once: the name at listing, the mesh at loading
    assert "F0002_HAPPY.wrl" in warnings[0] and "no IndexedFaceSet" in warnings[1]
    assert run(["data", "info", str(tmp_path), "--skip-bad"]) == 0
    assert "1 scans of 1 subjects, 2 bad files skipped" in capsys.readouterr().out


def test_info_on_an_empty_folder(tmp_path):
    with pytest.raises(TprlError, match="no BU-3DFE .* scans in this folder"):
        run(["data", "info", str(tmp_path)])
    with pytest.raises(FileNotFoundError):
        run(["data", "info", str(tmp_path / "nowhere")])


def test_synth_with_the_real_synthetic_population(tmp_path, capsys):
    assert run(["data", "synth", str(tmp_path), "--subjects", "1", "--expressions", "NE", "HA",
                "--intensities", "4"]) == 0
    assert "wrote 2 scans of 1 subjects" in capsys.readouterr().out
    assert run(["data", "info", str(tmp_path), "--json"]) == 0
    scans = json.loads(capsys.readouterr().out)
    assert [s["expression"] for s in scans] == ["NE", "HA"]
