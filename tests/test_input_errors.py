"""Bad input files end in one clear error naming the file at fault: landmark files in every format
(off the surface, malformed, not a landmark file at all), reference points that coincide, and meshes
no step can use.  Every fixture is written here, in the exact format of its reader."""

from __future__ import annotations

import ast
import re
import struct

import numpy as np
import pytest

import analytic_face as af
import tprl
from tprl.cli import main
from tprl.data.bosphorus import BOSPHORUS_LANDMARKS, read_bnt, read_bosphorus_scan
from tprl.data.bu3dfe import read_bu3dfe_scan
from tprl.data.manifest import manifest_dataset
from tprl.data.synthetic import synthetic_face
from tprl.errors import (GeodesicError, LandmarkError, MeshFormatError, MissingLandmarkError, TprlError,
                         UnreachableVerticesError)
from tprl.geodesics import GeodesicSolver
from tprl.io import read_landmarks
from tprl.mesh import (LANDMARK_TOLERANCE, REFERENCE_LANDMARKS, FaceMesh, check_landmarks_on_surface,
                       check_surface, landmark_tolerance, mean_edge_length)
from tprl.pipeline import prepare_file
from tprl.preprocess import preprocess

KM = 1.0e6  # mm
ZMIN = -1.0e9
TPRL_NAMES = {tprl_name: name for name, tprl_name in BOSPHORUS_LANDMARKS.items()}


# ---------------------------------------------------------------- writers, in each reader's format


def bnt_bytes(spacing=3.0) -> bytes:
    """A Bosphorus .bnt of the analytic face: header, image name, count, then x, y, z, u, v."""
    x = np.arange(-74.0, 74.0 + 1e-9, spacing)
    y = np.arange(68.0, -88.0 - 1e-9, -spacing)
    X, Y = np.meshgrid(x, y)
    Z = af.height(X, Y)
    outside = (X / 80) ** 2 + (Y / 100) ** 2 >= 0.95
    X, Y, Z = (np.where(outside, ZMIN, A) for A in (X, Y, Z))
    rows, cols = Z.shape
    image = b"bs000_N_N_0.png"
    head = struct.pack("<HHdH", rows, cols, ZMIN, len(image)) + image + struct.pack("<I", 5 * rows * cols)
    U, V = np.meshgrid(np.linspace(0, 1, cols), np.linspace(0, 1, rows))
    return head + np.concatenate([A.ravel() for A in (X, Y, Z, U, V)]).astype("<f8").tobytes()


def face_marks() -> dict:
    """The analytic face's eye corners and nose tip, by tprl name."""
    P = af.annotation()
    return {"right_eye_outer": P[4], "left_eye_outer": P[12], "right_eye_inner": P[0], "left_eye_inner": P[8],
            "nose_tip": af.nose_tip()}


def lm3_text(marks: dict) -> str:
    lines = ["3D landmark coordinates", f"{len(marks)} landmarks:"]
    for name, p in marks.items():
        lines += [TPRL_NAMES[name], " ".join(f"{c:.6f}" for c in p)]
    return "\n".join(lines) + "\n"


def bnd_text(P, indices) -> str:
    return "".join(f"{i}\t{x!r}\t{y!r}\t{z!r}\n" for i, (x, y, z) in zip(indices, np.asarray(P).tolist()))


def marks_text(marks: dict) -> str:
    return "".join(f"{name} {x!r} {y!r} {z!r}\n" for name, (x, y, z) in ((n, np.asarray(p).tolist())
                                                                            for n, p in marks.items()))


def write_stl(path, corners) -> None:
    """Binary STL of (m, 3, 3) float32 corners, written as they are (their bytes in any order)."""
    corners = np.asarray(corners)
    head = b"tprl test".ljust(80, b" ") + struct.pack("<I", len(corners))
    facets = b"".join(struct.pack("<3f", 0.0, 0.0, 0.0) + c.tobytes() + b"\0\0" for c in corners)
    path.write_bytes(head + facets)


@pytest.fixture(scope="module")
def face():
    """The analytic face on a 3 mm grid (2,400 vertices)."""
    return af.face_mesh(3.0)


@pytest.fixture
def face_obj(tmp_path, face):
    path = tmp_path / "face.obj"
    tprl.write_mesh(path, face)
    return path, tprl.read_mesh(path)


# Each builder writes a scan in one format and returns (read: the call that reads it, the landmark file or
# how the message calls the landmarks, the mesh as its reader gives it).

def _bosphorus(folder, marks, face):
    (folder / "bs000_N_N_0.bnt").write_bytes(bnt_bytes())
    (folder / "bs000_N_N_0.lm3").write_text(lm3_text(marks))
    return (lambda: read_bosphorus_scan(folder / "bs000_N_N_0.bnt")), folder / "bs000_N_N_0.lm3", \
        read_bnt(folder / "bs000_N_N_0.bnt")


def _bu3dfe(folder, P, face):
    mesh_path = folder / "F0001_NE00WH_F3D.wrl"
    tprl.write_mesh(mesh_path, face)
    nearest = np.argmin(((face.V[None] - af.annotation()[:, None]) ** 2).sum(axis=2), axis=1)
    (folder / "F0001_NE00WH_F3D.bnd").write_text(bnd_text(P, nearest))
    return (lambda: read_bu3dfe_scan(mesh_path)), folder / "F0001_NE00WH_F3D.bnd", tprl.read_mesh(mesh_path)


def _text_file(folder, marks, face, *, through):
    mesh_path = folder / "face.obj"
    tprl.write_mesh(mesh_path, face)
    path = folder / "face.lmk"
    path.write_text(marks_text(marks))
    mesh = tprl.read_mesh(mesh_path)
    if through == "read_landmarks":
        return (lambda: read_landmarks(path, mesh=mesh)), path, mesh
    if through == "manifest":
        (folder / "scans.csv").write_text("mesh,landmarks,subject,expression\nface.obj,face.lmk,s01,NE\n")
        return (lambda: manifest_dataset(folder / "scans.csv")[0]), path, mesh
    return (lambda: prepare_file(mesh_path, path, preprocess_config=False)), path, mesh


def _mapping(folder, marks, face):
    mesh_path = folder / "face.obj"
    tprl.write_mesh(mesh_path, face)
    return (lambda: prepare_file(mesh_path, marks, preprocess_config=False)), \
        f"the landmarks given for {mesh_path}", tprl.read_mesh(mesh_path)


def _landmarks_of(result) -> dict:
    """The landmarks a reader returned: a dict, a FaceScan, or prepare_file's (mesh, detected)."""
    if isinstance(result, tuple):
        result = result[0]
    return result if isinstance(result, dict) else result.landmarks


FORMATS = {
    "lm3": lambda folder, face, shift: _bosphorus(folder, _shifted(face_marks(), "nose_tip", shift), face),
    "bnd": lambda folder, face, shift: _bu3dfe(folder, af.annotation() + np.outer(np.arange(83) == 5, [0, 0, shift]),
                                               face),
    "text file": lambda folder, face, shift: _text_file(folder, _shifted(face_marks(), "nose_tip", shift), face,
                                                        through="read_landmarks"),
    "prepare_file": lambda folder, face, shift: _text_file(folder, _shifted(face_marks(), "nose_tip", shift), face,
                                                           through="prepare_file"),
    "manifest": lambda folder, face, shift: _text_file(folder, _shifted(face_marks(), "nose_tip", shift), face,
                                                       through="manifest"),
    "mapping": lambda folder, face, shift: _mapping(folder, _shifted(face_marks(), "nose_tip", shift), face),
}
#: The landmark each format's far point is called in the message, and its line in the file (if any).
FAR_NAME = {"lm3": ("nose_tip", None), "bnd": ("row 5", None), "text file": ("nose_tip", 5),
            "prepare_file": ("nose_tip", 5), "manifest": ("nose_tip", 5), "mapping": ("nose_tip", None)}


def _shifted(marks, name, shift):
    return {**marks, name: marks[name] + np.array([0.0, 0.0, shift])}


# ---------------------------------------------------------------- one rule: on the surface


@pytest.mark.parametrize("fmt", FORMATS)
def test_a_landmark_a_kilometre_off_the_surface_is_refused_in_every_format(tmp_path, face, fmt):
    read, source, mesh = FORMATS[fmt](tmp_path, face, KM)
    name, line = FAR_NAME[fmt]
    with pytest.raises(LandmarkError) as info:
        read()
    message = str(info.value)
    where = f"{source}, line {line}" if line else str(source)
    assert message.startswith(f"{where}: landmark '{name}' is 1e+06 from the surface")
    assert f"more than the tolerance {landmark_tolerance(mesh.V, mesh.F):.3g} (2% of the bounding-box" in message


@pytest.mark.parametrize("fmt", FORMATS)
def test_the_landmarks_of_every_format_on_their_surface_pass(tmp_path, face, fmt):
    read, _, _ = FORMATS[fmt](tmp_path, face, 0.0)
    np.testing.assert_allclose(_landmarks_of(read())["right_eye_outer"], af.annotation()[4], atol=1e-5)


def test_the_tolerance_is_two_percent_of_the_diagonal_or_one_mean_edge(tmp_path):
    # a flat 100 x 100 square: the distance of a point above it is its height
    x = np.linspace(0.0, 100.0, 51)
    X, Y = np.meshgrid(x, x)
    V = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    k = np.arange(50 * 51).reshape(50, 51)[:, :50].ravel()
    F = np.concatenate([np.column_stack([k, k + 1, k + 51]), np.column_stack([k + 1, k + 52, k + 51])])
    tolerance = landmark_tolerance(V, F)
    assert tolerance == pytest.approx(LANDMARK_TOLERANCE * 100.0 * np.sqrt(2))
    mesh = FaceMesh(V, F, name="square.obj")
    for height, fails in ((0.99 * tolerance, False), (1.01 * tolerance, True)):
        path = tmp_path / "marks.txt"
        path.write_text(f"1 1 0\n99 1 0\n50 50 {height!r}\n")
        if fails:
            with pytest.raises(LandmarkError, match=rf"marks\.txt, line 3: landmark 'nose_tip' is {height:.3g} from "
                                                    rf"the surface of square\.obj, more than the tolerance "
                                                    rf"{tolerance:.3g}"):
                read_landmarks(path, mesh=mesh)
        else:
            assert read_landmarks(path, mesh=mesh)["nose_tip"][2] == height
    # two triangles: the mean edge is more than 2% of the diagonal
    square = np.array([[0.0, 0, 0], [100, 0, 0], [0, 100, 0], [100, 100, 0]])
    two = np.array([[0, 1, 2], [1, 3, 2]])
    assert landmark_tolerance(square, two) == pytest.approx(mean_edge_length(square, two))


def test_a_larger_landmark_tolerance_of_the_preprocessing_holds_at_read_time(face_obj, tmp_path):
    mesh_path, mesh = face_obj
    path = tmp_path / "marks.txt"
    path.write_text(marks_text(_shifted(face_marks(), "nose_tip", 10.0)))  # 10 mm, more than 2% (6 mm)
    assert landmark_tolerance(mesh.V, mesh.F) < 10.0
    with pytest.raises(LandmarkError, match=r"marks\.txt, line 5: landmark 'nose_tip' is 10\.\d from the surface"):
        prepare_file(mesh_path, path, remesh=False)
    prepared, _ = prepare_file(mesh_path, path, remesh=False, landmark_tolerance=15.0)
    assert prepared.n_vertices == mesh.n_vertices


@pytest.mark.parametrize("expression", ["NE", "SU"])
def test_the_built_in_faces_are_on_their_surface(expression):
    scan = synthetic_face(expression=expression, intensity=0 if expression == "NE" else 4, seed=3).mesh
    d = check_landmarks_on_surface(scan.V, scan.F, scan.landmark_points(), REFERENCE_LANDMARKS, source="built-in")
    assert d.max() < 1e-6 * landmark_tolerance(scan.V, scan.F)


def test_the_surrey_faces_are_on_their_surface(sfm_dir):
    from tprl.data.sfm import sfm_population

    for scan in sfm_population(2, sfm_dir=sfm_dir, seed=1):
        points = np.stack(list(scan.landmarks.values()))
        d = check_landmarks_on_surface(scan.mesh.V, scan.mesh.F, points, list(scan.landmarks), source="sfm")
        assert d.max() < 0.05 * landmark_tolerance(scan.mesh.V, scan.mesh.F)


# ---------------------------------------------------------------- errors name the landmark file


BAD_TEXT = {
    "wrong count": ("1 2 3\n4 5 6\n", MeshFormatError, "found 2 landmark rows without names, expected 3"),
    "NaN": ("1 2 3\nnan 5 6\n7 8 9\n", MeshFormatError, "line 2: the row has a NaN"),
    "index out of range": ("0\n1\n99999999\n", LandmarkError, "line 3: vertex index 99999999 is out of range"),
    "missing reference": ("right_eye_outer 0\nleft_eye_outer 1\n", LandmarkError, "no landmark 'nose_tip'"),
    "empty": ("", MeshFormatError, "the file is empty"),
}


@pytest.mark.parametrize("case", BAD_TEXT)
@pytest.mark.parametrize("through", ["prepare_file", "manifest"])
def test_an_error_in_a_landmark_text_file_names_it(tmp_path, face, case, through):
    text, error, message = BAD_TEXT[case]
    read, path, _ = _text_file(tmp_path, {}, face, through=through)
    path.write_text(text)
    with pytest.raises(error) as info:
        read()
    assert str(info.value).startswith(str(path)) and message in str(info.value)


def test_a_landmark_folder_names_it(face_obj, tmp_path):
    mesh_path, _ = face_obj
    (tmp_path / "marks").mkdir()
    with pytest.raises(MeshFormatError, match=r"marks: is a folder, not a file"):
        prepare_file(mesh_path, tmp_path / "marks", preprocess_config=False)


@pytest.mark.parametrize("text, message", [
    ("3D landmark coordinates\n2 landmarks:\nNose tip\n1 2 3\n", "announces 2 landmarks but holds 1"),
    ("3D landmark coordinates\n1 landmarks:\nNose tip\nnan 2 3\n", "line 4: landmark 'Nose tip': expected 'x y z'"),
])
def test_an_error_in_an_lm3_file_names_it(tmp_path, face, text, message):
    read, lm3, _ = _bosphorus(tmp_path, face_marks(), face)
    lm3.write_text(text)
    with pytest.raises(MeshFormatError) as info:
        read()
    assert str(info.value).startswith(str(lm3)) and message in str(info.value)


def test_an_lm3_file_without_the_nose_tip_names_it(tmp_path, face):
    marks = face_marks()
    del marks["nose_tip"]
    read, lm3, _ = _bosphorus(tmp_path, marks, face)
    with pytest.raises(MissingLandmarkError, match=rf"^{re.escape(str(lm3))}: no landmark 'nose_tip' among its 4"):
        read()


@pytest.mark.parametrize("edit, error, message", [
    (lambda rows: rows[:-1], MeshFormatError, "the file has 82 landmark rows"),
    (lambda rows: rows[:3] + ["3\tnan\t1\t2"] + rows[4:], MeshFormatError, "line 4: the point [nan, 1.0, 2.0]"),
    (lambda rows: rows[:3] + ["999999\t1\t1\t2"] + rows[4:], LandmarkError, "line 4: landmark row 3 refers to vertex"),
    # the outer eye corners on one point: said as the text reader says it, not as a degenerate frame
    (lambda rows: rows[:4] + rows[12:13] + rows[5:], LandmarkError,
     "the reference points right_eye_outer and left_eye_outer coincide (both at"),
])
def test_an_error_in_a_bnd_file_names_it(tmp_path, face, edit, error, message):
    read, bnd, _ = _bu3dfe(tmp_path, af.annotation(), face)
    bnd.write_text("\n".join(edit(bnd.read_text().splitlines())) + "\n")
    with pytest.raises(error) as info:
        read()
    assert str(info.value).startswith(str(bnd)) and message in str(info.value)


# ---------------------------------------------------------------- a file that is not a landmark file


NOT_LANDMARKS = {
    "passwd": ("root:x:0:0:root:/root:/bin/bash\n" + "daemon:x:1:1:daemon:/usr/sbin:/usr/sbin/nologin\n" * 30
               + "x" * 5000 + "\n").encode(),
    "binary": bytes(np.random.default_rng(3).integers(0, 256, 4000, dtype=np.uint8)),
    "control characters": b"\x1b[31m\x00\x07" * 200 + b" 1 2 3\n",
    "one long token": b"A" * 100_000 + b"\n",
}


@pytest.mark.parametrize("content", NOT_LANDMARKS)
@pytest.mark.parametrize("fmt", ["text file", "lm3", "bnd"])
def test_a_file_that_is_not_a_landmark_file_is_not_quoted(tmp_path, face, content, fmt):
    read, path, _ = FORMATS[fmt](tmp_path, face, 0.0)
    path.write_bytes(NOT_LANDMARKS[content])
    with pytest.raises(TprlError) as info:
        read()
    message = str(info.value)
    assert message.startswith(str(path))
    rest = message.replace(str(tmp_path), "")  # what the message says besides the file names
    assert len(rest) < 400 and rest.isprintable(), rest
    for quoted in re.findall(r"'(?:[^'\\]|\\.)*'", rest):  # an excerpt: at most 40 characters, escaped
        assert len(ast.literal_eval(quoted)) <= 43, quoted
    assert "daemon" not in rest and "AAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAA" not in rest


# ---------------------------------------------------------------- reference points that coincide


@pytest.mark.parametrize("given", ["vertex indices", "equal coordinates", "coordinates 0.01 mm apart"])
@pytest.mark.parametrize("preprocessed", [False, True])
def test_reference_points_that_coincide_are_reported_as_such(face_obj, tmp_path, given, preprocessed):
    mesh_path, mesh = face_obj
    eye = mesh.V[int(np.argmin(np.linalg.norm(mesh.V - af.annotation()[4], axis=1)))]
    nose = af.nose_tip()
    rows = {"vertex indices": "7\n7\n7\n",
            "equal coordinates": marks_text({"right_eye_outer": eye, "left_eye_outer": eye, "nose_tip": eye}),
            "coordinates 0.01 mm apart": marks_text({"right_eye_outer": eye, "left_eye_outer": eye + [0.01, 0, 0],
                                                     "nose_tip": nose})}[given]
    path = tmp_path / "marks.txt"
    path.write_text(rows)
    options = dict(target_vertices=2000) if preprocessed else dict(preprocess_config=False)
    with pytest.raises(LandmarkError, match=rf"^{re.escape(str(path))}: the reference points right_eye_outer and "
                                            r"left_eye_outer coincide \((both at|0\.01 apart)"):
        tprl.describe_file(mesh_path, path, levels=6, lines=8, **options)


def test_points_that_coincide_after_the_preprocessing_reach_the_descriptors_check(face):
    marks = face_marks()
    marks["left_eye_outer"] = marks["right_eye_outer"]
    mesh = preprocess(face.with_landmarks(marks), target_vertices=2000).mesh
    with pytest.raises(LandmarkError, match=r"^analytic face \(3\.0 mm\): the reference points right_eye_outer and "
                                            r"left_eye_outer coincide \(both at"):
        tprl.describe(mesh, levels=6, lines=8)


def test_the_descriptor_refuses_points_that_coincide_on_its_own_mesh(face):
    marks = face_marks()
    near = {**marks, "left_eye_outer": marks["right_eye_outer"] + [0.0, 0.01, 0.0]}
    with pytest.raises(LandmarkError, match=r"^analytic face \(3\.0 mm\): the reference points right_eye_outer and "
                                            r"left_eye_outer coincide \(0\.01 apart"):
        tprl.describe(face.with_landmarks(near), levels=6, lines=8)


def test_a_manifest_row_whose_points_coincide_names_its_landmark_file(tmp_path, face):
    eye = face_marks()["right_eye_outer"]
    read, path, _ = _text_file(tmp_path, {"right_eye_outer": eye, "left_eye_outer": eye, "nose_tip": af.nose_tip()},
                               face, through="manifest")
    with pytest.raises(LandmarkError, match=rf"^{re.escape(str(path))}: the reference points .* coincide"):
        read()


# ---------------------------------------------------------------- meshes no step can use


def _tiny_meshes():
    one = (np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0]]), np.array([[0, 1, 2]]))
    fan = (np.array([[0.0, 0, 0], [10, 0, 0], [8, 8, 1], [0, 10, 0], [-8, 8, 1]]),
           np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4]]))
    line = (np.column_stack([np.arange(12.0), 2 * np.arange(12.0), np.zeros(12)]),
            np.array([[i, i + 1, i + 2] for i in range(10)]))
    return {"one triangle": (*one, "every vertex of its 1 triangle lies on the border"),
            "three triangles": (*fan, "every vertex of its 3 triangles lies on the border"),
            "collinear vertices": (*line, "none of its 10 triangles has an area")}


TINY = _tiny_meshes()


@pytest.mark.parametrize("case", TINY)
@pytest.mark.parametrize("preprocessed", [False, True])
def test_a_tiny_or_flat_mesh_fails_before_the_solver_naming_it(tmp_path, case, preprocessed):
    V, F, message = TINY[case]
    path = tmp_path / "tiny.obj"
    tprl.write_mesh(path, V, F)
    (tmp_path / "tiny.txt").write_text("0\n1\n2\n")
    options = dict(target_vertices=500) if preprocessed else dict(preprocess_config=False)
    with pytest.raises(MeshFormatError, match=rf"^{re.escape(str(path))}: {message}"):
        tprl.describe_file(path, tmp_path / "tiny.txt", levels=4, lines=4, **options)
    with pytest.raises(MeshFormatError, match=rf"^tiny: {message}"):
        preprocess(FaceMesh(V, F, name="tiny"))


def test_a_byte_swapped_stl_fails_naming_it(tmp_path, face):
    corners = face.V[face.F].astype("<f4").byteswap().view("<f4")  # the bytes of each float reversed
    corners = corners[np.isfinite(corners).all(axis=(1, 2))]  # the facets the reader accepts
    path = tmp_path / "swapped.stl"
    write_stl(path, corners)
    (tmp_path / "marks.txt").write_text(marks_text(face_marks()))
    for options in (dict(preprocess_config=False), dict(target_vertices=2000)):
        with pytest.raises(MeshFormatError, match=rf"^{re.escape(str(path))}: its vertices span .* with a median "
                                                  r"edge of .*wrong order"):
            tprl.describe_file(path, tmp_path / "marks.txt", levels=4, lines=4, **options)
        with pytest.raises(MeshFormatError, match=rf"^{re.escape(str(path))}: its vertices span"):
            tprl.describe_file(path, "auto", levels=4, lines=4, **options)


def test_a_usable_mesh_passes_the_rule(face):
    check_surface(face.V, face.F, name="face")  # no error
    closed = tprl.surfaces.icosphere(1.0, subdivisions=1)
    check_surface(*closed, name="sphere")  # every vertex inside: no border at all


def test_solver_errors_carry_the_mesh_name():
    V, F, _ = TINY["one triangle"]
    with pytest.raises(GeodesicError, match=r"^one\.obj: heat geodesics: libigl could not factorize"):
        GeodesicSolver(V, F, method="heat", name="one.obj").distances([0])
    W, G = tprl.surfaces.icosphere(1.0, subdivisions=1)
    two = (np.concatenate([W, W + 5.0]), np.concatenate([G, G + len(W)]))
    with pytest.raises(UnreachableVerticesError, match=r"^spheres\.ply: 42 of 84 vertices"):
        GeodesicSolver(*two, method="dijkstra", name="spheres.ply").distances([0])


# ---------------------------------------------------------------- what a command-line user still tripped on (issue 25)


def _refused(capsys, *argv, written=()) -> str:
    """Run ``tprl argv``: exit status 2, none of ``written`` made, no warning; its one line of error."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy RuntimeWarning, a library's UserWarning: none reaches the user
        code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert code == 2 and not any(p.exists() for p in written), err
    assert len(err.splitlines()) == 1 and err.startswith("tprl: error: "), err
    return err.removeprefix("tprl: error: ").rstrip("\n")


def test_lm3_and_bnd_points_that_coincide_are_said_to_coincide_as_the_text_reader_says(tmp_path, face, capsys):
    eye = face_marks()["right_eye_outer"]
    read_lm3, lm3, _ = _bosphorus(tmp_path, {name: eye for name in face_marks()}, face)
    read_bnd, bnd, _ = _bu3dfe(tmp_path, np.repeat(af.annotation()[4:5], 83, axis=0), face)
    coincide = (r": the reference points right_eye_outer and left_eye_outer coincide \(both at .*: check the landmark "
                r"file$")
    for read, path, scan in ((read_lm3, lm3, "bs000_N_N_0.bnt"), (read_bnd, bnd, "F0001_NE00WH_F3D.wrl")):
        with pytest.raises(LandmarkError, match="^" + re.escape(str(path)) + coincide):
            read()
        assert re.match(re.escape(str(path)) + coincide, _refused(capsys, "data", "info", tmp_path / scan))
        out = tmp_path / "out.npz"
        assert re.match(re.escape(str(path)) + coincide, _refused(capsys, "describe", tmp_path / scan, "-o", out,
                                                                   written=[out]))


def test_an_lm3_name_that_is_not_utf8_is_named_at_its_line(tmp_path, face, capsys):
    read, lm3, _ = _bosphorus(tmp_path, face_marks(), face)
    lm3.write_bytes(lm3.read_bytes().replace(b"Nose tip", b"Nose tip\xe9"))
    expected = (f"{lm3}, line 11: the landmark name 'Nose tip\\xe9' is not UTF-8 text; correct it (Bosphorus names a "
                "landmark in ASCII, e.g. 'Nose tip')")
    with pytest.raises(MeshFormatError) as info:
        read()
    assert str(info.value) == expected
    assert _refused(capsys, "data", "info", tmp_path / "bs000_N_N_0.bnt") == expected


def test_an_lm3_without_the_nose_tip_lists_the_names_it_has(tmp_path, face):
    read, lm3, _ = _bosphorus(tmp_path, face_marks(), face)
    lm3.write_text(lm3.read_text().replace("Nose tip", "Nose tipé"))  # UTF-8, but another name
    with pytest.raises(MissingLandmarkError, match=r"no landmark 'nose_tip' among its 5 \('right_eye_outer', .*, "
                                                   r"'nose_tip\\xc3\\xa9'; occluded\?\)"):
        read()


@pytest.mark.parametrize("high_byte", [0x5F, 0x6F, 0x7F])
def test_a_bnt_with_flipped_exponent_bytes_is_refused_without_numpy_warnings(tmp_path, face, capsys, high_byte):
    _bosphorus(tmp_path, face_marks(), face)
    path = tmp_path / "bs000_N_N_0.bnt"
    data = bytearray(path.read_bytes())
    start = 33  # the header and its 15-byte image name
    values = np.frombuffer(bytes(data[start:]), dtype="<f8").reshape(5, -1)
    valid = np.flatnonzero(values[2] != ZMIN)
    for k in valid[::97]:  # the x of some valid points: their exponent byte made huge
        data[start + 8 * k + 7] = high_byte
    path.write_bytes(bytes(data))
    message = _refused(capsys, "data", "info", path)
    assert re.fullmatch(rf"{re.escape(str(path))}: \d+ of its \d+ valid points have a coordinate beyond ±1e\+06 mm "
                        r"\(e\.g\. row \d+, column \d+: \[[-+.e\d]+, [-+.e\d]+, [-+.e\d]+\]\): the file is damaged; "
                        r"copy it again from the database", message), message
    with pytest.raises(MeshFormatError, match="valid points have a coordinate beyond"):
        read_bnt(path)


def test_a_range_image_point_marked_valid_but_not_finite_is_left_out_and_logged(caplog):
    from tprl.io.rangegrid import grid_mesh

    y, x = np.mgrid[0:4, 0:5].astype(float)
    P = np.stack([x, y, np.zeros_like(x)], axis=-1)
    P[0, 0] = np.nan
    with caplog.at_level("WARNING", logger="tprl.io"):
        mesh = grid_mesh(P, np.ones((4, 5), dtype=bool), name="grid.bnt")
    assert mesh.n_vertices == 19
    assert any("grid.bnt: 1 points marked valid have a non-finite coordinate; they are left out" in r.getMessage()
               for r in caplog.records)


def test_a_mesh_path_that_is_a_folder_says_so(tmp_path, capsys):
    for name in ("scans", "scans.obj"):
        (tmp_path / name).mkdir()
        expected = rf"^{re.escape(str(tmp_path / name))}: is a folder, not a file: give a mesh file \(\.obj, .*\)$"
        with pytest.raises(MeshFormatError, match=expected):
            tprl.read_mesh(tmp_path / name)
        out = tmp_path / "out.npz"
        assert re.match(expected, _refused(capsys, "describe", tmp_path / name, "-o", out, written=[out]))


def _with_a_piece_apart(face, tmp_path, *, nose_on_it: bool):
    """The face and a 4-vertex square 40 mm in front of its nose; the nose tip on the square, or on the face."""
    tip = af.nose_tip()
    c = tip + [0.0, 0.0, 40.0]
    square = np.array([c + [-5, -5, 0], c + [5, -5, 0], c + [5, 5, 0], c + [-5, 5, 0]])
    n = face.n_vertices
    mesh = tmp_path / "two.obj"
    tprl.write_mesh(mesh, np.vstack([face.V, square]), np.vstack([face.F, [[n, n + 1, n + 2], [n, n + 2, n + 3]]]))
    marks = tmp_path / "two.txt"
    marks.write_text(marks_text({**{k: face_marks()[k] for k in ("right_eye_outer", "left_eye_outer")},
                                 "nose_tip": c if nose_on_it else tip}))
    return mesh, marks


def test_a_landmark_on_another_component_without_preprocessing_is_named_without_library_advice(face, tmp_path,
                                                                                              capsys):
    mesh, marks = _with_a_piece_apart(face, tmp_path, nose_on_it=True)
    out = tmp_path / "out.npz"
    message = _refused(capsys, "describe", mesh, "--landmarks", marks, "--no-preprocess", "-o", out, written=[out])
    assert message == (f"{mesh}: the landmarks lie on different connected components of the surface (right_eye_outer "
                       "and left_eye_outer on one of 2402 vertices, nose_tip on one of 4 vertices): they must all lie "
                       "on the face; check the landmarks")
    # with the pre-processing: the same cause, in the pre-processing's words, and no function option either
    message = _refused(capsys, "describe", mesh, "--landmarks", marks, "-o", out, written=[out])
    assert "nose_tip on component 1" in message and "keep_component=" not in message
    with pytest.raises(LandmarkError, match="different connected components"):
        tprl.describe_file(mesh, marks, levels=4, lines=4, preprocess_config=False)


def test_stray_pieces_without_preprocessing_get_the_command_s_advice_and_the_library_s(face, tmp_path, capsys):
    mesh, marks = _with_a_piece_apart(face, tmp_path, nose_on_it=False)
    out = tmp_path / "out.npz"
    what = (f"{mesh}: 4 of 2406 vertices lie in connected components apart from the one of the landmarks "
            "right_eye_outer, left_eye_outer, nose_tip (e.g. vertex 2402): no geodesic reaches them")
    message = _refused(capsys, "describe", mesh, "--landmarks", marks, "--no-preprocess", "-o", out, written=[out])
    assert message == f"{what}; drop --no-preprocess: the pre-processing keeps only the component that holds the " \
                      "landmarks"
    message = _refused(capsys, "geodesics-check", mesh, "--methods", "dijkstra")
    assert message.startswith(f"{mesh}: 4 of 2406 vertices") and "on_unreachable" not in message
    assert message.endswith("every source must reach every vertex: check a mesh of one connected component "
                            "(tprl preprocess keeps the face's)")
    # a library caller gets the library's advice
    with pytest.raises(UnreachableVerticesError) as info:
        tprl.describe_file(mesh, marks, levels=4, lines=4, preprocess_config=False)
    assert str(info.value) == f"{what}; keep only the face's component first (tprl.preprocess with " \
                              "keep_component='landmarks')"
    assert info.value.unreachable.tolist() == [2402, 2403, 2404, 2405]
    assert main(["describe", str(mesh), "--landmarks", str(marks), "-o", str(out)]) == 0  # pre-processed: fine
