"""One scan of any database on its own: its landmark file (tprl.data.landmark_files), and the one-scan commands.

``tprl describe``, ``tprl preprocess``, ``tprl landmarks`` and :func:`tprl.describe_file` read a BU-3DFE
``.wrl`` with its ``.bnd``, a Bosphorus ``.bnt`` with its ``.lm3`` and an FRGC ``.abs``, written here in
those formats by the database readers' own test writers, and find the reference points the study's reader
of that database finds.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

import analytic_face as af
import tprl
from test_bosphorus import face_landmarks, lm3_text, write_scan
from test_bu3dfe import make_scan
from test_frgc import abs_text, builtin_grid
from tprl.cli import main
from tprl.data.bosphorus import read_bosphorus_scan
from tprl.data.bu3dfe import read_bu3dfe_scan, write_bu3dfe
from tprl.data.frgc import read_frgc_scan
from tprl.data.landmark_files import landmark_file_beside, read_scan_landmarks
from tprl.descriptor import describe, load_descriptor
from tprl.errors import LandmarkError, MeshFormatError, MissingLandmarkError
from tprl.io import read_landmarks, read_mesh
from tprl.mesh import REFERENCE_LANDMARKS
from tprl.preprocess import PreprocessConfig, preprocess

SMALL = ["--levels", "6", "--lines", "8"]


@pytest.fixture(scope="module")
def bu3dfe(tmp_path_factory):
    """A BU-3DFE scan as the database stores it (``F0001/F0001_NE00XX_F3D.wrl`` + ``.bnd``)."""
    folder = tmp_path_factory.mktemp("bu3dfe")
    (wrl,) = write_bu3dfe([make_scan(af.face_mesh(3.0), af.annotation())], folder)
    return wrl


@pytest.fixture(scope="module")
def bosphorus(tmp_path_factory):
    """A Bosphorus scan (``bs000_N_N_0.bnt`` + ``.lm3``)."""
    folder = tmp_path_factory.mktemp("bosphorus")
    write_scan(folder, "bs000_N_N_0")
    return folder / "bs000_N_N_0.bnt"


@pytest.fixture(scope="module")
def frgc(tmp_path_factory):
    """An FRGC scan (``04201d302.abs``) of a built-in face, and the study's reading of it (detected points)."""
    path = tmp_path_factory.mktemp("frgc") / "04201d302.abs"
    path.write_text(abs_text(*builtin_grid()[0]))
    return path, read_frgc_scan(path)


def reference_points(scan) -> np.ndarray:
    return scan.mesh.landmark_points(REFERENCE_LANDMARKS)


def described(tmp_path, capsys, *argv) -> tuple[np.ndarray, str]:
    """The reference points of ``tprl describe ARGV --no-preprocess`` (as given: no vertex moves), and its output."""
    out = tmp_path / "d.npz"
    assert main(["describe", *map(str, argv), "-o", str(out), "--no-preprocess", *SMALL]) == 0
    return load_descriptor(out).reference_points, capsys.readouterr().out


# ---------------------------------------------------------------- finding and reading the file


def test_the_landmark_file_beside_a_scan(bu3dfe, bosphorus, frgc, tmp_path):
    assert landmark_file_beside(bu3dfe) == (bu3dfe.with_suffix(".bnd"), "the BU-3DFE .bnd beside the scan")
    assert landmark_file_beside(bosphorus) == (bosphorus.with_suffix(".lm3"), "the Bosphorus .lm3 beside the scan")
    assert landmark_file_beside(frgc[0]) is None
    with pytest.raises(MissingLandmarkError, match=r"04201d302\.abs: FRGC scans come without a landmark file; .*auto"):
        landmark_file_beside(frgc[0], required=True)
    alone = tmp_path / "scan.wrl"
    shutil.copy(bu3dfe, alone)
    assert landmark_file_beside(alone) is None
    with pytest.raises(MissingLandmarkError, match=r"scan\.wrl: no landmarks given, and there is no scan\.bnd beside"):
        landmark_file_beside(alone, required=True)
    with pytest.raises(MissingLandmarkError, match=r"face\.obj: no landmarks given, and its format has no landmark"):
        landmark_file_beside(tmp_path / "face.obj", required=True)


def test_each_format_is_read_as_its_database_reads_it(bu3dfe, bosphorus, tmp_path):
    scan = read_bu3dfe_scan(bu3dfe)
    marks = read_scan_landmarks(bu3dfe.with_suffix(".bnd"), read_mesh(bu3dfe))
    assert list(marks) == list(scan.landmarks)
    np.testing.assert_array_equal(np.array(list(marks.values())), np.array(list(scan.landmarks.values())))
    scan = read_bosphorus_scan(bosphorus)
    marks = read_scan_landmarks(bosphorus.with_suffix(".lm3"), read_mesh(bosphorus))
    assert list(marks) == list(scan.landmarks)
    np.testing.assert_array_equal(np.array(list(marks.values())), np.array(list(scan.landmarks.values())))
    tprl.write_landmarks(tmp_path / "marks.txt", dict(scan.landmarks))
    text = read_scan_landmarks(tmp_path / "marks.txt", read_mesh(bosphorus), names=REFERENCE_LANDMARKS)
    np.testing.assert_array_equal(text["nose_tip"], scan.landmarks["nose_tip"])


def test_the_sides_of_an_lm3_are_checked_whatever_the_scan_is_called(bosphorus, tmp_path):
    shutil.copy(bosphorus, tmp_path / "1.bnt")
    (tmp_path / "1.lm3").write_text(lm3_text(face_landmarks(swap_sides=True)))
    marks = read_scan_landmarks(tmp_path / "1.lm3", read_mesh(tmp_path / "1.bnt"))
    np.testing.assert_allclose(marks["right_eye_outer"], af.annotation()[4], atol=1e-6)  # the subject's right


# ---------------------------------------------------------------- tprl describe and describe_file


def test_describe_a_bu3dfe_scan_with_and_without_its_bnd_named(bu3dfe, tmp_path, capsys):
    truth = reference_points(read_bu3dfe_scan(bu3dfe))
    found, printed = described(tmp_path, capsys, bu3dfe)
    np.testing.assert_array_equal(found, truth)
    assert f"landmarks: {bu3dfe.with_suffix('.bnd')} (the BU-3DFE .bnd beside the scan)" in printed
    named, printed = described(tmp_path, capsys, bu3dfe, "--landmarks", bu3dfe.with_suffix(".bnd"))
    np.testing.assert_array_equal(named, truth)
    assert "landmarks:" not in printed
    shutil.copy(bu3dfe, tmp_path / "scan.wrl")  # any name: the .bnd's rules, not the name's labels
    renamed, _ = described(tmp_path, capsys, tmp_path / "scan.wrl", "--landmarks", bu3dfe.with_suffix(".bnd"))
    np.testing.assert_array_equal(renamed, truth)


def test_describe_a_bosphorus_scan(bosphorus, tmp_path, capsys):
    truth = reference_points(read_bosphorus_scan(bosphorus))
    found, printed = described(tmp_path, capsys, bosphorus)
    np.testing.assert_array_equal(found, truth)
    assert f"landmarks: {bosphorus.with_suffix('.lm3')} (the Bosphorus .lm3 beside the scan)" in printed
    shutil.copy(bosphorus, tmp_path / "1.bnt")
    shutil.copy(bosphorus.with_suffix(".lm3"), tmp_path / "1.lm3")
    named, _ = described(tmp_path, capsys, tmp_path / "1.bnt", "--landmarks", tmp_path / "1.lm3")
    np.testing.assert_array_equal(named, truth)


def test_describe_an_frgc_scan_needs_its_landmarks_asked_for(frgc, tmp_path, capsys):
    path, scan = frgc
    assert main(["describe", str(path), "-o", str(tmp_path / "d.npz"), "--no-preprocess"]) == 2
    err = capsys.readouterr().err
    assert "04201d302.abs: FRGC scans come without a landmark file" in err and err.count("\n") == 1
    assert not (tmp_path / "d.npz").exists()
    found, printed = described(tmp_path, capsys, path, "--landmarks", "auto")
    np.testing.assert_array_equal(found, reference_points(scan))  # the FRGC reader's detection
    assert "landmarks detected" in printed


def test_describe_file_gives_the_study_s_description(bu3dfe):
    options = {"target_vertices": 3000, "levels": 6, "lines": 8}
    mine = tprl.describe_file(bu3dfe, **options)
    scan = read_bu3dfe_scan(bu3dfe)  # what the study does with the scan it reads
    theirs = describe(preprocess(scan.mesh, PreprocessConfig(target_vertices=3000)).mesh, levels=6, lines=8)
    np.testing.assert_array_equal(mine.reference_points, theirs.reference_points)
    np.testing.assert_array_equal(mine.points, theirs.points)


# ---------------------------------------------------------------- tprl preprocess and tprl landmarks


def test_preprocess_takes_the_landmark_file_beside_the_scan(bosphorus, tmp_path, capsys):
    out, marks = tmp_path / "clean.ply", tmp_path / "clean.txt"
    assert main(["preprocess", str(bosphorus), "-o", str(out), "--landmarks-out", str(marks),
                 "--target-vertices", "3000"]) == 0
    assert f"landmarks: {bosphorus.with_suffix('.lm3')} (the Bosphorus .lm3 beside the scan)" in capsys.readouterr().out
    truth = preprocess(read_bosphorus_scan(bosphorus).mesh, PreprocessConfig(target_vertices=3000)).mesh
    written = read_landmarks(marks, names=None)
    assert list(written) == list(truth.landmarks)
    np.testing.assert_allclose(written["nose_tip"], truth.landmarks["nose_tip"])
    assert read_mesh(out).n_vertices == truth.n_vertices


def test_landmarks_reads_a_range_image(frgc, tmp_path, capsys):
    path, scan = frgc
    assert main(["landmarks", str(path), "-o", str(tmp_path / "found.txt")]) == 0
    found = read_landmarks(tmp_path / "found.txt")
    np.testing.assert_allclose(np.array([found[n] for n in REFERENCE_LANDMARKS]), reference_points(scan))


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize("case, error, match", [
    ("short_bnd", MeshFormatError, r"bad\.bnd: the file has 3 landmark rows; a BU-3DFE \.bnd file has 83"),
    ("no_nose", MissingLandmarkError, r"bad\.lm3: no landmark 'nose_tip'"),
    ("far_bnd", LandmarkError, r"bad\.bnd: landmark 'row 0' is .* from the surface of .*F0001_NE00XX_F3D\.wrl"),
])
def test_a_bad_landmark_file_is_named(bu3dfe, bosphorus, tmp_path, case, error, match):
    if case == "short_bnd":
        mesh = bu3dfe
        (tmp_path / "bad.bnd").write_text("0 1 2 3\n1 2 3 4\n2 3 4 5\n")
    elif case == "no_nose":
        mesh = bosphorus
        marks = {k: v for k, v in face_landmarks().items() if k != "Nose tip"}
        (tmp_path / "bad.lm3").write_text(lm3_text(marks))
    else:
        mesh = bu3dfe
        rows = bu3dfe.with_suffix(".bnd").read_text().splitlines()
        index, x, y, z = rows[0].split("\t")
        rows[0] = "\t".join([index, x, y, repr(float(z) + 40.0)])
        (tmp_path / "bad.bnd").write_text("\n".join(rows) + "\n")
    landmarks = tmp_path / ("bad.lm3" if case == "no_nose" else "bad.bnd")
    with pytest.raises(error, match=match):
        tprl.describe_file(mesh, landmarks, preprocess_config=False)
