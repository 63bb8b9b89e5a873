"""Tests of tprl.data.bu3dfe (and tprl.data.faceframe): names, .bnd files, sides, nose tip, folders."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import analytic_face as af
from tprl.data import FaceDataset, FaceScan, ScanInfo
from tprl.data.bu3dfe import (
    BND_ROWS, bu3dfe_dataset, bu3dfe_frame, bu3dfe_landmarks, parse_bu3dfe_name, read_bnd,
    read_bu3dfe_scan, write_bu3dfe,
)
from tprl.data.faceframe import face_frame, is_subject_right, most_prominent_vertex
from tprl.errors import LandmarkError, MeshFormatError
from tprl.io import write_mesh

#: Rows of the two eyes and the two brows; swapping them lists the left eye first.
MIRRORED_ORDER = np.r_[8:16, 0:8, 26:36, 16:26, 36:83]


def random_rotation(rng) -> np.ndarray:
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    if np.linalg.det(Q) < 0:
        Q[:, 0] = -Q[:, 0]
    return Q


@pytest.fixture(scope="module")
def coarse_face():
    """A small analytic face (3 mm grid, ~2,700 vertices) and its 83 points."""
    return af.face_mesh(3.0), af.annotation()


def make_scan(mesh, P, subject="F0001", expression="NE", intensity=0, **meta):
    info = ScanInfo(subject, expression, intensity, f"test {subject}", meta)
    return FaceScan(info, mesh, P)


def write_bnd_text(path, indices, P, sep="\t", newline="\n"):
    rows = (f"{i}{sep}{x!r}{sep}{y!r}{sep}{z!r}" for i, (x, y, z) in zip(indices, np.asarray(P).tolist()))
    path.write_bytes((newline.join(rows) + newline).encode())


# ---------------------------------------------------------------- names


def test_parse_name():
    labels = parse_bu3dfe_name("ROOT/M0042/M0042_SU03AE_F3D.wrl")
    assert labels == {"sex": "M", "number": 42, "expression": "SU", "intensity": 3, "ethnicity": "AE",
                      "kind": "F3D", "subject": "M0042"}
    assert parse_bu3dfe_name("F0001_NE00WH_F3D")["intensity"] == 0
    assert parse_bu3dfe_name("f0001_ha04wh_raw.WRL")["kind"] == "RAW"


@pytest.mark.parametrize("name, match", [
    ("F001_NE00WH_F3D.wrl", "not a BU-3DFE file name"),
    ("X0001_NE00WH_F3D.wrl", "not a BU-3DFE file name"),
    ("F0001_NE00WH.wrl", "not a BU-3DFE file name"),
    ("F0001_XY01WH_F3D.wrl", "unknown BU-3DFE expression code 'XY'"),
    ("F0001_HA00WH_F3D.wrl", "HA needs 01 to 04"),
    ("F0001_NE01WH_F3D.wrl", "NE needs 00"),
    ("F0001_HA05WH_F3D.wrl", "intensity 05"),
])
def test_unparsable_names(name, match):
    with pytest.raises(MeshFormatError, match=match) as info:
        parse_bu3dfe_name(name)
    assert name in str(info.value)


# ---------------------------------------------------------------- .bnd files


@pytest.mark.parametrize("sep, newline", [("\t", "\n"), ("\t\t", "\r\n"), ("   ", "\n"), (" \t  ", "\r\n")])
def test_read_bnd_separators(tmp_path, sep, newline):
    P = np.random.default_rng(1).normal(size=(BND_ROWS, 3)) * 40
    path = tmp_path / "a.bnd"
    write_bnd_text(path, range(BND_ROWS), P, sep=sep, newline=newline)
    path.write_bytes(path.read_bytes() + newline.encode() * 2)  # trailing blank lines
    indices, points = read_bnd(path)
    np.testing.assert_array_equal(indices, np.arange(BND_ROWS))
    np.testing.assert_array_equal(points, P)


def test_read_bnd_mixed_separators_in_one_file(tmp_path):
    tab = "\t"
    lines = [f"{i}{' ' * (1 + i % 3)}{tab * (i % 2)}{i}.5{tab}  -{i}{tab}{tab}{2 * i}e-1" for i in range(BND_ROWS)]
    (tmp_path / "a.bnd").write_text("\n".join(lines))
    indices, points = read_bnd(tmp_path / "a.bnd")
    assert points[10].tolist() == [10.5, -10.0, 2.0]


@settings(max_examples=25, deadline=None)
@given(st.lists(st.sampled_from([" ", "\t", "  ", "\t\t", " \t"]), min_size=3, max_size=3),
       st.sampled_from(["\n", "\r\n"]), st.integers(0, 10**6))
def test_read_bnd_any_whitespace(tmp_path_factory, seps, newline, seed):
    P = np.round(np.random.default_rng(seed).normal(size=(BND_ROWS, 3)) * 50, 4)
    text = newline.join(f"{i}{seps[0]}{x}{seps[1]}{y}{seps[2]}{z}" for i, (x, y, z) in enumerate(P.tolist()))
    path = tmp_path_factory.mktemp("bnd") / "a.bnd"
    path.write_bytes(text.encode())
    np.testing.assert_array_equal(read_bnd(path)[1], P)


def test_bnd_with_too_few_rows(tmp_path):
    write_bnd_text(tmp_path / "short.bnd", range(82), np.zeros((82, 3)))
    with pytest.raises(MeshFormatError, match=r"short\.bnd: the file has 82 landmark rows; .* has 83"):
        read_bnd(tmp_path / "short.bnd")


@pytest.mark.parametrize("line, match", [
    ("5 1.0 2.0", "holds 3 values"),
    ("5.5 1 2 3", "'5.5' is not an integer vertex index"),
    ("5 1 two 3", "'two' is not a number"),
    ("5 1 nan 3", "NaN or infinite"),
])
def test_bnd_bad_rows(tmp_path, line, match):
    rows = [f"{i}\t0\t0\t0" for i in range(BND_ROWS)]
    rows[40] = line
    (tmp_path / "bad.bnd").write_text("\n".join(rows))
    with pytest.raises(MeshFormatError, match=match) as info:
        read_bnd(tmp_path / "bad.bnd")
    assert "bad.bnd, line 41" in str(info.value)


def test_bnd_index_beyond_the_mesh(tmp_path, coarse_face):
    mesh, P = coarse_face
    indices = np.arange(BND_ROWS)
    indices[5] = mesh.n_vertices + 7
    write_mesh(tmp_path / "F0001_NE00WH_F3D.wrl", mesh)
    write_bnd_text(tmp_path / "F0001_NE00WH_F3D.bnd", indices, P)
    with pytest.raises(LandmarkError, match=rf"F3D\.bnd, line 6: landmark row 5 refers to vertex "
                                            rf"{mesh.n_vertices + 7}; .*F3D\.wrl has {mesh.n_vertices} vertices"):
        read_bu3dfe_scan(tmp_path / "F0001_NE00WH_F3D.wrl")
    with pytest.raises(LandmarkError, match="row 5"):
        read_bnd(tmp_path / "F0001_NE00WH_F3D.bnd", n_vertices=mesh.n_vertices)
    indices[5] = -1
    write_bnd_text(tmp_path / "neg.bnd", indices, P)
    with pytest.raises(LandmarkError, match="row 5 refers to vertex -1"):
        read_bnd(tmp_path / "neg.bnd")


# ---------------------------------------------------------------- sides and frame


def test_frame_of_a_frontal_face():
    frame = bu3dfe_frame(af.annotation())
    np.testing.assert_allclose(frame.right, [-1, 0, 0], atol=1e-12)  # the subject's right is -x here
    assert frame.frontal[2] > 0.99 and frame.up[1] > 0.99
    assert np.isclose(np.linalg.det(frame.matrix()), 1.0)


@pytest.mark.parametrize("order", ["bu3dfe", "mirrored"])
def test_sides_in_random_poses(rng, order):
    P0 = af.annotation()
    rows = np.arange(BND_ROWS) if order == "bu3dfe" else MIRRORED_ORDER
    V0 = af.face_mesh(3.0).V
    for _ in range(20):
        R, t = random_rotation(rng), rng.normal(size=3) * 200
        P, V = P0 @ R.T + t, V0 @ R.T + t
        marks = bu3dfe_landmarks(P[rows], V)
        np.testing.assert_allclose(marks["right_eye_outer"], P[4])
        np.testing.assert_allclose(marks["left_eye_outer"], P[12])
        np.testing.assert_allclose(marks["right_eye_inner"], P[0])
        np.testing.assert_allclose(marks["left_eye_inner"], P[8])


def test_a_mirrored_face_swaps_the_sides():
    """A reflection turns the subject's left eye into a right eye: the labels follow the geometry."""
    P = af.annotation() * [-1, 1, 1]
    marks = bu3dfe_landmarks(P, af.face_mesh(3.0).V * [-1, 1, 1])
    np.testing.assert_array_equal(marks["right_eye_outer"], P[12])
    np.testing.assert_array_equal(marks["left_eye_inner"], P[0])


def test_face_frame_rules():
    frame = face_frame(lateral=[1, 0, 0], up=[0, 1, 0.2], forward=[0, -0.5, 3])
    np.testing.assert_allclose(frame.right, [-1, 0, 0], atol=1e-12)
    assert is_subject_right([-30, 0, 0], [30, 0, 0], frame)
    flipped = face_frame(lateral=[-1, 0, 0], up=[0, 1, 0], forward=[0, 0, 1])
    np.testing.assert_allclose(flipped.right, frame.right, atol=1e-12)  # the sign of lateral does not matter
    with pytest.raises(LandmarkError, match="parallel"):
        face_frame([0, 1, 0], [0, 2, 0], [0, 0, 1])
    with pytest.raises(LandmarkError, match="in the plane"):
        face_frame([1, 0, 0], [0, 1, 0], [3, 1, 0])


def test_most_prominent_vertex_needs_vertices_near():
    V = np.array([[0.0, 0, 0], [1, 0, 1]])
    with pytest.raises(LandmarkError, match="no vertex lies within"):
        most_prominent_vertex(V, [0, 0, 1], centre=[100, 0, 0], radius=5)
    with pytest.raises(ValueError, match="radius must be positive"):
        most_prominent_vertex(V, [0, 0, 1], centre=[0, 0, 0], radius=0)


# ---------------------------------------------------------------- nose tip

NOSES = [dict(), dict(nose=14.0), dict(nose=26.0), dict(nose_y=-10.0, nose_width=9.0),
         dict(nose=16.0, nose_y=0.0, nose_width=5.0)]


def test_nose_tip_error_on_analytic_faces(rng):
    """The estimated tip against the surface's true highest point, in mm, on 1 mm and 0.7 mm meshes."""
    errors = []
    for shape in NOSES:
        truth = af.nose_tip(**shape)
        P = af.annotation(**shape)
        for spacing in (1.0, 0.7):
            mesh = af.face_mesh(spacing, **shape)
            R, t = random_rotation(rng), rng.normal(size=3) * 100
            tip = bu3dfe_landmarks(P @ R.T + t, mesh.V @ R.T + t)["nose_tip"]
            errors.append(float(np.linalg.norm((tip - t) @ R - truth)))
    print(f"\nnose-tip error on {len(errors)} analytic faces: mean {np.mean(errors):.2f} mm, "
          f"max {np.max(errors):.2f} mm")
    assert max(errors) < 1.0


# ---------------------------------------------------------------- writer and reader


def test_round_trip(tmp_path, coarse_face):
    mesh, P = coarse_face
    scans = [make_scan(mesh, P, "F0003", "HA", 4, ethnicity="BL"),
             make_scan(mesh, P[MIRRORED_ORDER] + 0.25, "F0003", "NE", 0, ethnicity="BL"),
             make_scan(mesh, P, "M0010", "SU", 2)]
    written = write_bu3dfe(scans, tmp_path / "db")
    assert [p.relative_to(tmp_path / "db").as_posix() for p in written] == [
        "F0003/F0003_HA04BL_F3D.wrl", "F0003/F0003_NE00BL_F3D.wrl", "M0010/M0010_SU02XX_F3D.wrl"]
    dataset = bu3dfe_dataset(tmp_path / "db")
    assert [i.key for i in dataset.infos] == ["F0003_NE00", "F0003_HA04", "M0010_SU02"]
    assert dataset.skipped == () and dataset.excluded == ()
    neutral = dataset[0]
    np.testing.assert_array_equal(neutral.mesh.V, mesh.V)
    np.testing.assert_array_equal(neutral.mesh.F, mesh.F)
    np.testing.assert_array_equal(neutral.annotation, P[MIRRORED_ORDER] + 0.25)
    np.testing.assert_array_equal(neutral.landmarks["right_eye_outer"], P[4] + 0.25)
    assert neutral.info.meta == {"database": "BU-3DFE", "sex": "F", "ethnicity": "BL", "kind": "F3D"}
    indices, _ = read_bnd(written[0].with_suffix(".bnd"))
    nearest = np.argmin(((mesh.V[None] - P[:, None]) ** 2).sum(axis=2), axis=1)
    np.testing.assert_array_equal(indices, nearest)
    assert not list((tmp_path / "db").rglob(".*"))  # no temporary files left


def test_writer_renames_other_subject_ids(tmp_path, coarse_face, caplog):
    mesh, P = coarse_face
    scans = [make_scan(mesh, P, "synth-a", sex="M"), make_scan(mesh, P, "synth-b"), make_scan(mesh, P, "F0001")]
    with caplog.at_level(logging.INFO, logger="tprl.data"):
        written = write_bu3dfe(scans, tmp_path)
    assert [p.name for p in written] == ["M0001_NE00XX_F3D.wrl", "F0002_NE00XX_F3D.wrl", "F0001_NE00XX_F3D.wrl"]
    assert "'synth-a' is written as BU-3DFE subject M0001" in caplog.text


def test_writer_needs_the_83_points(tmp_path, coarse_face):
    mesh, P = coarse_face
    with pytest.raises(ValueError, match="has no annotation"):
        write_bu3dfe(make_scan(mesh, None), tmp_path)
    with pytest.raises(ValueError, match=r"shape \(83, 3\), got \(3, 3\)"):
        write_bu3dfe(make_scan(mesh, P[:3]), tmp_path)
    with pytest.raises(TypeError, match="FaceScan"):
        write_bu3dfe([mesh], tmp_path)
    with pytest.raises(ValueError, match="would both be written as F0001_NE00XX_F3D"):
        write_bu3dfe([make_scan(mesh, P), make_scan(mesh, P)], tmp_path)


# ---------------------------------------------------------------- folders with bad files


@pytest.fixture
def messy_folder(tmp_path, coarse_face):
    """Two good scans, then three bad files and one RAW mesh."""
    mesh, P = coarse_face
    root = tmp_path / "db"
    write_bu3dfe([make_scan(mesh, P, "F0001", "NE", 0), make_scan(mesh, P, "F0001", "AN", 2)], root)
    subject = root / "F0001"
    write_mesh(subject / "F0001_HAPPY_F3D.wrl", mesh)                      # unparsable name
    write_mesh(subject / "F0001_DI01WH_F3D.wrl", mesh)                     # no .bnd
    write_mesh(subject / "F0001_FE03WH_F3D.wrl", mesh)                     # short .bnd
    write_bnd_text(subject / "F0001_FE03WH_F3D.bnd", range(80), P[:80])
    write_mesh(subject / "F0001_NE00WH_RAW.wrl", mesh)                     # excluded, not bad
    return root


def test_folder_without_skip_bad_raises_on_the_first_bad_file(messy_folder):
    with pytest.raises(MeshFormatError, match=r"F0001_DI01WH_F3D\.wrl: has no landmark file F0001_DI01WH_F3D\.bnd"):
        bu3dfe_dataset(messy_folder)


def test_folder_with_skip_bad_reports_and_goes_on(messy_folder, caplog):
    with caplog.at_level(logging.INFO, logger="tprl.data"):
        dataset = bu3dfe_dataset(messy_folder, skip_bad=True)
    assert [i.key for i in dataset.infos] == ["F0001_NE00", "F0001_AN02"]
    reasons = {p.name: r for p, r in dataset.skipped}
    assert set(reasons) == {"F0001_HAPPY_F3D.wrl", "F0001_DI01WH_F3D.wrl", "F0001_FE03WH_F3D.wrl"}
    assert "not a BU-3DFE file name" in reasons["F0001_HAPPY_F3D.wrl"]
    assert "80 landmark rows" in reasons["F0001_FE03WH_F3D.wrl"]
    assert [p.name for p, _ in dataset.excluded] == ["F0001_NE00WH_RAW.wrl"]
    assert caplog.text.count("skipping bad file") == 3
    assert "3 bad files skipped" in repr(dataset)
    assert all(scan.mesh.n_vertices > 0 for scan in dataset)
    assert isinstance(dataset.select(expressions=["AN"]), FaceDataset)


def test_check_finds_bad_meshes_while_listing(tmp_path, coarse_face):
    mesh, P = coarse_face
    write_bu3dfe([make_scan(mesh, P, "F0001"), make_scan(mesh, P, "F0002")], tmp_path)
    (tmp_path / "F0002" / "F0002_NE00XX_F3D.wrl").write_text("#VRML V2.0 utf8\nShape { geometry IndexedFaceSet {")
    dataset = bu3dfe_dataset(tmp_path)  # listing reads names and .bnd files only
    assert len(dataset) == 2
    with pytest.raises(MeshFormatError, match="F0002_NE00XX_F3D.wrl"):
        dataset[1]
    checked = bu3dfe_dataset(tmp_path, check=True, skip_bad=True)
    assert [i.subject for i in checked.infos] == ["F0001"]
    assert "F0002_NE00XX_F3D.wrl" in checked.skipped[0].reason


def test_missing_folder(tmp_path):
    with pytest.raises(FileNotFoundError):
        bu3dfe_dataset(tmp_path / "nowhere")


def test_synthetic_population_round_trip(tmp_path):
    from tprl.data.synthetic import synthetic_population

    population = synthetic_population(1, seed=3).select(expressions=["NE", "HA"], intensities=[4])
    write_bu3dfe(population, tmp_path)
    dataset = bu3dfe_dataset(tmp_path)
    assert len(dataset) == len(population)
    for original, scan in zip(population, dataset):
        np.testing.assert_allclose(scan.annotation, original.annotation)
        np.testing.assert_allclose(scan.landmarks["right_eye_outer"], original.landmarks["right_eye_outer"])
