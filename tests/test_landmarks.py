"""Tests of tprl.landmarks: reference points from the geometry alone, and the refusals."""

from __future__ import annotations

import json

import numpy as np
import pymeshlab
import pytest
from scipy.spatial import Delaunay

from tprl.cli import main
from tprl.data.artifacts import Artifacts, random_pose
from tprl.data.synthetic import synthetic_face
from tprl.io import read_landmarks, write_mesh
from tprl.landmarks import DetectConfig, LandmarkDetectionError, detect, with_detected_landmarks
from tprl.errors import TprlError
from tprl.mesh import REFERENCE_LANDMARKS, FaceMesh

#: What the detector reaches on built-in faces (README: median about 1.5 mm, 95th percentile under 6 mm).
EYE_LIMIT, NOSE_LIMIT = 6.0, 3.0


def _errors(found, mesh):
    return np.linalg.norm(found.as_array() - mesh.landmark_points(), axis=1)


@pytest.mark.parametrize("expression, intensity, seed", [("NE", 0, 1), ("HA", 4, 2), ("SU", 2, 3), ("AN", 3, 4)])
def test_finds_the_points_of_a_face_in_any_pose(expression, intensity, seed):
    scan = synthetic_face(expression=expression, intensity=intensity,
                          artifacts=Artifacts(rotation=180.0, translation=80.0), seed=seed)
    found = detect(scan.mesh)
    e = _errors(found, scan.mesh)
    assert e[:2].max() < EYE_LIMIT and e[2] < NOSE_LIMIT, e
    assert found.confidence > 0.5 and found.residual < 2.0
    # the right eye is the subject's right: on the subject's right of the nose, seen in the fitted frame
    right = found.points["right_eye_outer"] - found.points["nose_tip"]
    assert right @ np.cross(found.pose.frontal, found.pose.up) > 0
    np.testing.assert_array_equal(found.vertices, scan.mesh.with_landmarks(found.points).landmark_vertices())


def test_points_move_with_the_scan(rng):
    mesh = synthetic_face(expression="FE", intensity=2).mesh
    R, t = random_pose(rng, max_rotation=180.0, max_translation=100.0)
    moved = FaceMesh(mesh.V @ R.T + t, mesh.F, name="moved")
    a, b = detect(mesh), detect(moved)
    assert np.linalg.norm(a.as_array() @ R.T + t - b.as_array(), axis=1).max() < 1.5


def test_same_mesh_same_points():
    mesh = synthetic_face(expression="DI", intensity=1, artifacts=Artifacts(rotation=90.0), seed=5).mesh
    np.testing.assert_array_equal(detect(mesh).as_array(), detect(mesh).as_array())


def test_raw_scans_after_cleaning():
    for seed in (0, 1):
        scan = synthetic_face(expression="HA", intensity=2, artifacts=Artifacts.raw(), seed=seed)
        mesh, found = with_detected_landmarks(scan.mesh)
        e = np.linalg.norm(mesh.landmark_points() - scan.mesh.landmark_points(), axis=1)
        assert e[:2].max() < EYE_LIMIT and e[2] < NOSE_LIMIT, (seed, e)
        # the scan itself is untouched: its own landmarks other than the three are kept
        assert mesh.n_vertices == scan.mesh.n_vertices and "right_eye_inner" in mesh.landmarks


def test_an_open_mouth_does_not_turn_the_face_upside_down():
    # built-in seed 0's first subject in fear at intensity 4, as a raw scan: with the mouth open, the
    # template upside down on the nose matched the whole face about as well as the right pose (both
    # eye corners 122 mm off, confidence 0.86: silently wrong, detector revision 3)
    from tprl.data.synthetic import synthetic_population

    scan = synthetic_population(1, seed=0, artifacts=Artifacts.raw())[12]
    assert scan.key == "M0001_FE04"
    _, found = with_detected_landmarks(scan.mesh)
    e = _errors(found, scan.mesh)
    assert e[:2].max() < EYE_LIMIT and e[2] < NOSE_LIMIT, e


def test_surrey_faces(sfm_dir):
    from tprl.data.sfm import sfm_population

    faces = sfm_population(1, sfm_dir=sfm_dir, seed=2, artifacts=Artifacts(rotation=180.0))
    for index in (0, 7, 20):
        e = _errors(detect(faces[index].mesh), faces[index].mesh)
        # another population than the one the detector was designed on: a few mm worse (README)
        assert e[:2].max() < 10.0 and e[2] < 5.0, (faces[index].key, e)


# -- refusals ------------------------------------------------------------------------------


def _sphere(radius):
    ms = pymeshlab.MeshSet()
    ms.create_sphere(radius=radius, subdiv=4)
    m = ms.current_mesh()
    return m.vertex_matrix(), m.face_matrix().astype(np.int64)


def _plane():
    g = np.linspace(-90.0, 90.0, 50)
    X, Y = np.meshgrid(g, g)
    P = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    return P, Delaunay(P[:, :2]).simplices.astype(np.int64)


def _not_faces():
    V, F = _sphere(80.0)
    face = synthetic_face().mesh
    tip = face.landmarks["nose_tip"]
    cut = np.linalg.norm(face.V - tip, axis=1) < 18.0
    back = V[:, 2] < 0
    return {
        "sphere": (V, F),
        "plane": _plane(),
        "blob": (V * [0.6, 1.2, 0.35] + 8 * np.sin(V[:, [1]] / 15.0), F),
        "back_of_head": (V * [0.95, 1.15, 1.0], F[back[F].all(axis=1)]),
        "nose_cut_off": (face.V, face.F[~cut[face.F].any(axis=1)]),
        "in_metres": (face.V / 1000.0, face.F),
    }


@pytest.mark.parametrize("what", ["sphere", "plane", "blob", "back_of_head", "nose_cut_off", "in_metres"])
def test_no_face_is_refused_with_the_reason(what):
    V, F = _not_faces()[what]
    mesh = FaceMesh(V, F, name=f"{what}.ply").remove_unreferenced()
    with pytest.raises(LandmarkDetectionError, match=rf"^{what}\.ply: no face found: .*(scale|covers|residual)"):
        detect(mesh)


def test_two_faces_are_refused():
    face = synthetic_face().mesh
    V = np.vstack([face.V, face.V + [220.0, 0.0, 0.0]])
    F = np.vstack([face.F, face.F + face.n_vertices])
    with pytest.raises(LandmarkDetectionError, match=r"two\.ply: it holds 2 faces.*crop the scan to one face"):
        detect(FaceMesh(V, F, name="two.ply"))


def test_a_face_beside_a_small_fragment_is_found():
    scan = synthetic_face(expression="SA", intensity=2, artifacts=Artifacts(fragment=True), seed=3)
    e = _errors(detect(scan.mesh), scan.mesh)
    assert e[:2].max() < EYE_LIMIT and e[2] < NOSE_LIMIT


def test_config_is_checked():
    with pytest.raises(ValueError, match="DetectConfig.trim is a fraction"):
        DetectConfig(trim=1.5)
    with pytest.raises(ValueError, match="min_scale 1.3 is above max_scale"):
        DetectConfig(min_scale=1.3)
    with pytest.raises(ValueError, match="DetectConfig.samples must be at least 100"):
        DetectConfig(samples=10)
    with pytest.raises(ValueError, match="robust_scale must be a finite number > 0"):
        DetectConfig(robust_scale=0.0)
    assert DetectConfig(robust_scale=4).robust_scale == 4.0
    with pytest.raises(TypeError, match="mesh must be a FaceMesh"):
        detect(np.zeros((3, 3)))
    with pytest.raises(TypeError):
        detect(synthetic_face().mesh, not_an_option=1)


def test_record_is_json_and_marks_the_points_as_detected():
    found = detect(synthetic_face().mesh)
    record = json.loads(json.dumps(found.record()))
    assert record["source"] == "detected" and set(record["points"]) == set(REFERENCE_LANDMARKS)
    np.testing.assert_allclose(record["points"]["nose_tip"], found.points["nose_tip"], atol=1e-6)


# -- the command line ------------------------------------------------------------------------


def test_cli_writes_a_landmark_file_that_describe_reads(tmp_path, capsys):
    scan = synthetic_face(expression="HA", intensity=1, artifacts=Artifacts(rotation=120.0), seed=7)
    write_mesh(tmp_path / "face.ply", scan.mesh)
    assert main(["landmarks", str(tmp_path / "face.ply"), "-o", str(tmp_path / "face.txt"),
                 "--figure", str(tmp_path / "face.png")]) == 0
    marks = read_landmarks(tmp_path / "face.txt")
    assert list(marks) == list(REFERENCE_LANDMARKS) and (tmp_path / "face.png").stat().st_size > 1000
    e = np.linalg.norm(np.stack(list(marks.values())) - scan.mesh.landmark_points(), axis=1)
    assert e[:2].max() < EYE_LIMIT and e[2] < NOSE_LIMIT
    assert "confidence" in capsys.readouterr().out


def test_cli_refuses_a_sphere_and_writes_nothing(tmp_path, capsys):
    write_mesh(tmp_path / "ball.ply", FaceMesh(*_sphere(80.0)))
    assert main(["landmarks", str(tmp_path / "ball.ply"), "-o", str(tmp_path / "ball.txt")]) == 2
    assert "ball.ply: no face found" in capsys.readouterr().err
    assert not (tmp_path / "ball.txt").exists()


def test_describe_with_auto_landmarks_records_them(tmp_path):
    from tprl.descriptor import load_descriptor

    scan = synthetic_face(expression="NE", artifacts=Artifacts(rotation=60.0), seed=2)
    write_mesh(tmp_path / "face.ply", scan.mesh)
    out = tmp_path / "face.npz"
    assert main(["describe", str(tmp_path / "face.ply"), "--landmarks", "auto", "--target-vertices", "3000",
                 "--levels", "8", "--lines", "12", "-o", str(out)]) == 0
    descriptor = load_descriptor(out)
    record = descriptor.meta["landmarks"]
    assert record["source"] == "detected" and record["confidence"] > 0.5
    e = np.linalg.norm(descriptor.reference_points - scan.mesh.landmark_points(), axis=1)
    assert e[:2].max() < EYE_LIMIT + 2.0 and e[2] < NOSE_LIMIT + 2.0  # moved onto the remeshed vertices


@pytest.mark.parametrize("unit, size", [("m", 1000.0), ("inch", 25.4)])
def test_a_face_in_metres_or_inches_is_converted_with_a_logged_line(unit, size, caplog):
    scan = synthetic_face(expression="HA", intensity=2, seed=5)
    given = FaceMesh(scan.mesh.V / size, scan.mesh.F, name=f"in_{unit}.obj")
    with caplog.at_level("WARNING", logger="tprl.landmarks"):
        mesh, found = with_detected_landmarks(given)
    assert found.unit == unit and found.record()["unit"] == unit
    assert f"in_{unit}.obj: no face in millimetres, but a face in {unit}" in caplog.text
    # the mesh is returned in millimetres, and the points found are those of the face in millimetres
    np.testing.assert_allclose(mesh.V, scan.mesh.V, rtol=1e-12, atol=1e-9)
    e = _errors(found, scan.mesh)
    assert e[:2].max() < EYE_LIMIT and e[2] < NOSE_LIMIT


def test_a_face_in_millimetres_is_not_converted():
    scan = synthetic_face(seed=6)
    mesh, found = with_detected_landmarks(scan.mesh)
    assert found.unit == "mm" and np.array_equal(mesh.V, scan.mesh.V)


def test_a_sphere_in_metres_is_refused_in_every_unit():
    V, F = _sphere(0.08)
    with pytest.raises(TprlError, match=r"^ball\.ply: "):
        with_detected_landmarks(FaceMesh(V, F, name="ball.ply"))


def test_fragments_far_from_the_face_do_not_move_the_points():
    """A sensor's stray pieces hundreds of mm away (UoY scans): the fit uses the face-sized piece."""
    scan = synthetic_face(expression="SU", intensity=2, seed=7)
    face = scan.mesh
    rng = np.random.default_rng(0)
    V, F = [face.V], [face.F]
    offset = face.n_vertices
    for _ in range(12):
        centre = face.V.mean(axis=0) + rng.uniform(-400, 400, 3) * [1, 1, 2] + [0, 0, 300]
        tri = centre + rng.normal(scale=6.0, size=(3, 3))
        V.append(tri)
        F.append(np.array([[offset, offset + 1, offset + 2]]))
        offset += 3
    mesh = FaceMesh(np.vstack(V), np.vstack(F), name="fragments.obj")
    found = detect(mesh)
    e = np.linalg.norm(found.as_array() - face.landmark_points(), axis=1)
    assert e[:2].max() < EYE_LIMIT and e[2] < NOSE_LIMIT
    assert found.vertices.max() < face.n_vertices  # on the face, numbered in the whole mesh


def test_a_face_above_shoulders_is_not_two_faces():
    """A whole capture's shoulders are a second large piece; it must not count as a second face."""
    scan = synthetic_face(seed=8)
    face = scan.mesh
    g = np.linspace(-160.0, 160.0, 41)
    X, Z = np.meshgrid(g, np.linspace(-60.0, 40.0, 13))
    bottom = face.V[:, 1].min()
    P = np.stack([X.ravel(), bottom - 90.0 + 0.002 * X.ravel() ** 2, Z.ravel() - 40.0], axis=1)
    S = Delaunay(P[:, [0, 2]]).simplices.astype(np.int64)
    mesh = FaceMesh(np.vstack([face.V, P]), np.vstack([face.F, S + face.n_vertices]), name="capture.obj")
    e = np.linalg.norm(detect(mesh).as_array() - face.landmark_points(), axis=1)
    assert e[:2].max() < EYE_LIMIT and e[2] < NOSE_LIMIT
