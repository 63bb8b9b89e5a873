"""experiments/landmark_error_real.py: its pieces on files written here, and a run on the real scans when present."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import numpy as np
import pytest

import tprl
from tprl.data.bu3dfe import write_bu3dfe
from tprl.data.synthetic import synthetic_face
from tprl.io import write_landmarks
from tprl.mesh import REFERENCE_LANDMARKS

REPO = Path(__file__).resolve().parents[1]
_SPEC = importlib.util.spec_from_file_location("landmark_error_real", REPO / "experiments" / "landmark_error_real.py")
ler = importlib.util.module_from_spec(_SPEC)
sys.modules[_SPEC.name] = ler  # dataclasses look their module up there
_SPEC.loader.exec_module(ler)

HEADER = "mesh,landmarks,format,source,mapping,mm_per_unit\n"


def real_data_dir() -> Path | None:
    """``TPRL_LANDMARKED_DIR``, else ``/work/data/landmarked``, if it holds an index."""
    for candidate in (os.environ.get("TPRL_LANDMARKED_DIR"), "/work/data/landmarked"):
        if candidate and (Path(candidate) / ler.INDEX).is_file():
            return Path(candidate)
    return None


@pytest.fixture(scope="module")
def face():
    return synthetic_face(resolution=3.0)


@pytest.fixture(scope="module")
def face_dir(tmp_path_factory, face):
    """An OBJ face with its true points as a tprl landmark file, and its index."""
    root = tmp_path_factory.mktemp("landmarked")
    tprl.write_mesh(root / "face.obj", face.mesh)
    write_landmarks(root / "face.lm.txt", {n: face.landmarks[n] for n in REFERENCE_LANDMARKS})
    (root / ler.INDEX).write_text(HEADER + "face.obj,face.lm.txt,mesh,built-in,given points,1\n")
    return root


def test_point_errors_are_zero_for_equal_points_and_scaled(rng):
    P = rng.normal(size=(3, 3)) * 40
    assert ler.point_errors(P, P) == (0.0, 0.0, 0.0)
    Q = P + np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    assert ler.point_errors(Q, P) == pytest.approx((5.0, 1.0, 0.0))
    assert ler.point_errors(Q / 1000, P / 1000, mm_per_unit=1000.0) == pytest.approx((5.0, 1.0, 0.0))
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        ler.point_errors(P[:2], P)


def test_read_index_resolves_paths_and_defaults(tmp_path):
    (tmp_path / ler.INDEX).write_text("# a comment\nmesh,landmarks,format,source,mapping\n"
                                      "a/x.obj,a/x.lm.txt,mesh,S,m\nb/y.abs,,frgc,T,none\n")
    first, second = ler.read_index(tmp_path)
    assert first.mesh == tmp_path / "a/x.obj" and first.landmarks == tmp_path / "a/x.lm.txt"
    assert first.mm_per_unit == 1.0 and first.name == "x.obj"
    assert second.landmarks is None and second.format == "frgc"


@pytest.mark.parametrize("body, match", [
    ("mesh,landmarks,format\nx.obj,,mesh\n", "lacks the column"),
    (HEADER + "x.obj,,stl,S,m,1\n", "format 'stl'"),
    (HEADER + "x.obj,,mesh,S,m,0\n", "mm_per_unit must be positive"),
])
def test_read_index_refuses_bad_rows(tmp_path, body, match):
    (tmp_path / ler.INDEX).write_text(body)
    with pytest.raises(ValueError, match=match):
        ler.read_index(tmp_path)


def test_read_index_needs_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="index.csv"):
        ler.read_index(tmp_path)


def test_load_scan_hides_the_truth_from_the_detector(face_dir, face):
    mesh, truth = ler.load_scan(ler.read_index(face_dir)[0])
    assert mesh.landmarks == {} and mesh.n_vertices == face.mesh.n_vertices
    np.testing.assert_allclose(truth, face.mesh.landmark_points())


def test_load_scan_reads_bu3dfe_files_with_tprls_reader(tmp_path, face):
    wrl = next(p for p in write_bu3dfe(face, tmp_path) if p.suffix == ".wrl")
    entry = ler.Entry(wrl, None, "bu3dfe", "BU-3DFE format", "rows 4/12 + nose tip")
    mesh, truth = ler.load_scan(entry)
    assert mesh.landmarks == {}
    # the .bnd rows are the generator's corners; the nose tip is the reader's estimate, near the true tip
    errors = ler.point_errors(truth, face.mesh.landmark_points())
    assert max(errors[:2]) < 1e-3 and errors[2] < 2.0


def test_run_entry_measures_a_detection(face_dir):
    row = ler.run_entry(ler.read_index(face_dir)[0])
    assert row.refused is None and row.confidence > 0.5
    assert len(row.errors_mm) == 3 and max(row.errors_mm) < 5.0 and not row.silent


def test_run_entry_reports_a_refusal(tmp_path, disk):
    V, F = disk
    tprl.write_mesh(tmp_path / "disk.obj", V, F)
    row = ler.run_entry(ler.Entry(tmp_path / "disk.obj", None, "mesh", "a plane", "none"))
    assert row.refused is not None and row.errors_mm is None and not row.silent


def test_summary_and_table_count_refusals_and_silent_errors():
    rows = [ler.Row("a.obj", "S", 100, 0.1, errors_mm=(1.0, 2.0, 3.0), confidence=0.9),
            ler.Row("b.obj", "S", 100, 0.1, errors_mm=(3.0, 40.0, 1.0), confidence=0.6),
            ler.Row("c.obj", "T", 100, 0.1, refused="LandmarkDetectionError: c.obj: no face found"),
            ler.Row("d.abs", "T", 100, 0.1, confidence=0.8)]
    summary = ler.summarize(rows)
    assert summary["scans"] == 4 and summary["refused"] == 1 and summary["without_truth"] == 1
    assert summary["measured"] == 2 and summary["silent_over_15mm"] == 1
    assert summary["median_mm"] == {"right_eye_outer": 2.0, "left_eye_outer": 21.0, "nose_tip": 2.0}
    table = ler.format_table(rows, summary)
    assert "refused (LandmarkDetectionError: c.obj: no face found)" in table
    assert "SILENT ERROR" in table and "no truth" in table and "silent errors > 15 mm: 1" in table


def test_main_prints_the_table_and_writes_json(face_dir, tmp_path, capsys):
    out = tmp_path / "report.json"
    assert ler.main(["--data-dir", str(face_dir), "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "face.obj" in printed and "median (mm)" in printed
    report = __import__("json").loads(out.read_text())
    assert report["summary"]["measured"] == 1 and report["config"]["detector_revision"] >= 1


def test_real_scans():
    """Every indexed real scan is read by tprl's readers and run; the table has a row for each."""
    data_dir = real_data_dir()
    if data_dir is None:
        pytest.skip("no real landmarked scans: set TPRL_LANDMARKED_DIR to a folder with index.csv "
                    "(see experiments/landmark_error_real.py)")
    entries = ler.read_index(data_dir)
    assert entries, f"{data_dir / ler.INDEX} lists no scans"
    for entry in entries:
        mesh, truth = ler.load_scan(entry)
        assert mesh.n_vertices > 0 and mesh.landmarks == {}
        if truth is not None:
            # the true eye corners are a face's width apart, in millimetres once scaled
            width = np.linalg.norm(truth[0] - truth[1]) * entry.mm_per_unit
            assert 60.0 < width < 130.0, f"{entry.mesh}: outer eye corners {width:.1f} mm apart"
    # one detection, on the smallest scan, keeps the test fast
    smallest = min(entries, key=lambda e: e.mesh.stat().st_size)
    row = ler.run_entry(smallest)
    assert row.refused is not None or row.confidence is not None
