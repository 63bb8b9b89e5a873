"""One call from a scan file to a descriptor: tprl.describe_file and tprl.pipeline.prepare_file."""

from __future__ import annotations

import numpy as np
import pytest

import tprl
from tprl.cli import main
from tprl.data.artifacts import Artifacts
from tprl.data.synthetic import synthetic_face
from tprl.descriptor import load_descriptor
from tprl.pipeline import prepare_file
from tprl.preprocess import PreprocessConfig, preprocess

SMALL = dict(target_vertices=3000, levels=8, lines=12)


@pytest.fixture(scope="module")
def face_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("face")
    face = synthetic_face(expression="HA", intensity=2, resolution=2.5).mesh
    tprl.write_mesh(folder / "face.obj", face)
    tprl.write_landmarks(folder / "face.txt", face.landmarks)
    return folder / "face.obj", folder / "face.txt", face


def test_describe_file_is_the_five_calls_it_replaces(face_files):
    mesh_path, marks_path, _ = face_files
    d = tprl.describe_file(mesh_path, marks_path, **SMALL)
    mesh = tprl.read_mesh(mesh_path)
    mesh = mesh.with_landmarks(tprl.read_landmarks(marks_path, mesh=mesh))
    by_hand = tprl.describe(preprocess(mesh, PreprocessConfig(), target_vertices=3000).mesh, levels=8, lines=12)
    np.testing.assert_array_equal(d.points, by_hand.points)
    np.testing.assert_array_equal(d.mask, by_hand.mask)


def test_landmarks_as_a_mapping_and_a_config_object(face_files):
    mesh_path, marks_path, face = face_files
    a = tprl.describe_file(mesh_path, dict(face.landmarks), preprocess_config=PreprocessConfig(target_vertices=3000),
                           descriptor_config=tprl.DescriptorConfig(levels=8, lines=12))
    b = tprl.describe_file(mesh_path, marks_path, **SMALL)
    np.testing.assert_array_equal(a.points, b.points)


def test_the_cli_describes_through_the_same_path(face_files, tmp_path):
    mesh_path, marks_path, _ = face_files
    out = tmp_path / "d.npz"
    assert main(["describe", str(mesh_path), "--landmarks", str(marks_path), "-o", str(out),
                 "--target-vertices", "3000", "--levels", "8", "--lines", "12"]) == 0
    np.testing.assert_array_equal(load_descriptor(out).points, tprl.describe_file(mesh_path, marks_path, **SMALL).points)


def test_detected_points_are_recorded(tmp_path):
    scan = synthetic_face(artifacts=Artifacts(rotation=120.0, translation=30.0), seed=2).mesh
    path = tmp_path / "scan.ply"
    tprl.write_mesh(path, tprl.FaceMesh(scan.V, scan.F))  # no landmarks in the file
    mesh, detected = prepare_file(path, "auto", target_vertices=3000)
    assert detected is not None and detected.confidence >= 0.5
    truth = scan.landmark_points()
    assert np.linalg.norm(detected.as_array() - truth, axis=1).max() < 6.0
    d = tprl.describe_file(path, "auto", **SMALL)
    assert d.meta["landmarks"]["source"] == "detected"
    np.testing.assert_allclose(np.array(d.meta["landmarks"]["points"]["nose_tip"]), detected.points["nose_tip"], atol=1e-5)


def test_without_preprocessing_the_mesh_is_described_as_it_is(face_files):
    mesh_path, marks_path, face = face_files
    mesh, _ = prepare_file(mesh_path, marks_path, preprocess_config=False)
    np.testing.assert_array_equal(mesh.V, tprl.read_mesh(mesh_path).V)


@pytest.mark.parametrize("call, error, message", [
    (lambda m, l: tprl.describe_file(m, l, level=8), TypeError, "unknown option 'level'"),
    (lambda m, l: prepare_file(m, l, raw=True, preprocess_config=False), ValueError, "need the pre-processing"),
    (lambda m, l: prepare_file(m, l, preprocess_config="fast"), TypeError, "must be a PreprocessConfig"),
    (lambda m, l: prepare_file(m, l, raw=True, preprocess_config=PreprocessConfig()), ValueError, "not both"),
])
def test_bad_options_are_named(face_files, call, error, message):
    mesh_path, marks_path, _ = face_files
    with pytest.raises(error, match=message):
        call(mesh_path, marks_path)


def test_a_missing_file_names_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.obj"):
        tprl.describe_file(tmp_path / "nope.obj", "auto")


def test_describe_writes_the_figure_and_the_descriptor_together_or_neither(face_files, tmp_path, monkeypatch):
    mesh_path, marks_path, _ = face_files
    args = ["describe", str(mesh_path), "--landmarks", str(marks_path), "--target-vertices", "3000",
            "--levels", "8", "--lines", "12"]
    # the descriptor cannot be written (its folder does not exist): no figure either
    assert main(args + ["-o", str(tmp_path / "nowhere" / "d.npz"), "--figure", str(tmp_path / "d.png")]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    # the figure cannot be drawn: no descriptor either
    import tprl.viz

    def broken(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(tprl.viz, "save_figure", broken)
    assert main(args + ["-o", str(tmp_path / "d.npz"), "--figure", str(tmp_path / "d.png")]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    monkeypatch.undo()
    assert main(args + ["-o", str(tmp_path / "d.npz"), "--figure", str(tmp_path / "d.png")]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.npz", "d.png"]
