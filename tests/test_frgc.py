"""Tests of tprl.data.frgc: .abs range images, the nose-tip estimate, names and folders."""

from __future__ import annotations

import gzip
import json

import numpy as np
import pytest
from scipy.interpolate import LinearNDInterpolator

import analytic_face as af
from tprl.data.frgc import frgc_dataset, frgc_nose_tip, parse_frgc_name, read_abs, read_frgc_scan
from tprl.errors import MeshFormatError
from tprl.data.synthetic import synthetic_face
from tprl.mesh import REFERENCE_LANDMARKS, FaceMesh

INVALID = -999999.0


def face_grid(spacing=1.5, depth=-1200.0):
    """The analytic face as an FRGC range image, ``depth`` mm in front of the scanner (Z < 0)."""
    x = np.arange(-74.0, 74.0 + 1e-9, spacing)
    y = np.arange(68.0, -88.0 - 1e-9, -spacing)
    X, Y = np.meshgrid(x, y)
    Z = af.height(X, Y) + depth
    flags = ((X / 80) ** 2 + (Y / 100) ** 2 < 0.95).astype(int)
    X, Y, Z = (np.where(flags == 1, A, INVALID) for A in (X, Y, Z))
    return flags, X, Y, Z


def abs_text(flags, X, Y, Z, newline="\n"):
    rows, cols = flags.shape
    lines = [f"{rows} rows", f"{cols} columns", "pixels (flag X Y Z):",
             " ".join(str(int(f)) for f in flags.ravel())]
    lines += [" ".join(f"{v:.6f}" for v in A.ravel()) for A in (X, Y, Z)]
    return newline.join(lines) + newline


@pytest.fixture(scope="module")
def grid():
    return face_grid()


def builtin_grid(spacing=1.5, depth=-1200.0, expression="HA", intensity=2):
    """A built-in face (its subject's right on the viewer's left) as an FRGC range image, and its landmarks."""
    scan = synthetic_face(expression=expression, intensity=intensity)
    V = scan.mesh.V
    x = np.arange(-74.0, 74.0 + 1e-9, spacing)
    y = np.arange(100.0, -80.0 - 1e-9, -spacing)
    X, Y = np.meshgrid(x, y)
    Z = LinearNDInterpolator(V[:, :2], V[:, 2])(X, Y)
    flags = np.isfinite(Z).astype(int)
    X, Y, Z = (np.where(flags == 1, A, INVALID) for A in (X, Y, Z + depth))
    truth = {name: p + [0.0, 0.0, depth] for name, p in scan.landmarks.items()}
    return (flags, X, Y, Z), truth


@pytest.fixture(scope="module")
def face():
    return builtin_grid()


def test_frgc_scans_get_their_reference_points_detected(tmp_path, face):
    (tmp_path / "04201d302.abs").write_text(abs_text(*face[0]))
    scan = read_frgc_scan(tmp_path / "04201d302.abs")
    record = json.loads(scan.info.meta["landmarks"])
    assert record["source"] == "detected" and record["confidence"] > 0.5
    for name in REFERENCE_LANDMARKS:
        error = float(np.linalg.norm(scan.landmarks[name] - face[1][name]))
        assert error < (3.0 if name == "nose_tip" else 6.0), (name, error)
        np.testing.assert_allclose(record["points"][name], scan.landmarks[name], atol=1e-5)


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_read_abs(tmp_path, grid, newline):
    flags, X, Y, Z = grid
    (tmp_path / "02463d452.abs").write_bytes(abs_text(*grid, newline=newline).encode())
    mesh = read_abs(tmp_path / "02463d452.abs")
    valid = flags == 1
    np.testing.assert_allclose(mesh.V, np.stack([X[valid], Y[valid], Z[valid]], axis=1), atol=1e-6)
    a, b, c = (mesh.V[mesh.F[:, k]] for k in range(3))
    assert (np.cross(b - a, c - a)[:, 2] > 0).mean() > 0.99


def test_read_abs_gz_and_other_line_breaks(tmp_path, grid):
    text = abs_text(*grid)
    head, body = text.split("\n", 3)[:3], text.split("\n", 3)[3]
    rewrapped = "\n".join(head) + "\n" + "\n".join(body.split())  # one value per line
    (tmp_path / "02463d452.abs.gz").write_bytes(gzip.compress(rewrapped.encode()))
    mesh = read_abs(tmp_path / "02463d452.abs.gz")
    assert mesh.n_vertices == grid[0].sum()


def test_nose_tip_estimate(tmp_path, grid):
    (tmp_path / "04201d302.abs").write_text(abs_text(*grid))
    scan = read_frgc_scan(tmp_path / "04201d302.abs", detect=False)
    truth = af.nose_tip() + [0, 0, -1200.0]
    error = float(np.linalg.norm(scan.landmarks["nose_tip"] - truth))
    print(f"\nFRGC nose-tip error on the analytic face (1.5 mm grid): {error:.2f} mm")
    assert error < 1.1
    assert list(scan.landmarks) == ["nose_tip"]
    assert (scan.subject, scan.expression, scan.intensity) == ("04201", "NE", 0)
    assert scan.info.meta == {"database": "FRGC", "recording": "302", "expression": "unknown"}


def test_nose_tip_ignores_small_pieces(tmp_path, grid):
    (tmp_path / "02463d452.abs").write_text(abs_text(*grid))
    mesh = read_abs(tmp_path / "02463d452.abs")
    fragment = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=float) + [200, 0, 500]
    n = mesh.n_vertices
    with_fragment = FaceMesh(np.concatenate([mesh.V, fragment]), np.concatenate([mesh.F, [[n, n + 1, n + 2]]]))
    assert frgc_nose_tip(with_fragment)[2] < 0  # the face's tip, not the fragment at z = 500


@pytest.mark.parametrize("cut, match", [
    (lambda t: t.rsplit(" ", 50)[0],
     r"needs 4 x \d+ = \d+ values \(flags, X, Y, Z\), the file holds \d+ \(truncated\)"),
    (lambda t: "\n".join(t.split("\n")[:2]), "ends within its three header lines"),
    (lambda t: t.replace(" rows", " lines", 1), "first line must be '<R> rows'"),
    (lambda t: t.replace(" columns", "", 1), "second line must be '<C> columns'"),
    (lambda t: t.replace(" 1 ", " one ", 1), "'one' is not a number"),
])
def test_bad_abs(tmp_path, grid, cut, match):
    (tmp_path / "02463d452.abs").write_text(cut(abs_text(*grid)))
    with pytest.raises(MeshFormatError, match=match) as info:
        read_abs(tmp_path / "02463d452.abs")
    assert "02463d452.abs" in str(info.value)


def test_names():
    assert parse_frgc_name("02463d452.abs") == {"subject": "02463", "recording": "452"}
    with pytest.raises(MeshFormatError, match="not an FRGC file name"):
        parse_frgc_name("2463d452.abs")


def test_dataset(tmp_path, face):
    (tmp_path / "Fall2003").mkdir()
    text = abs_text(*face[0])
    for name in ("04201d302.abs", "02463d452.abs", "02463d454.abs"):
        (tmp_path / "Fall2003" / name).write_text(text)
    (tmp_path / "Fall2003" / "scan.abs").write_text(text)
    with pytest.raises(MeshFormatError, match=r"scan\.abs: not an FRGC file name"):
        frgc_dataset(tmp_path)
    dataset = frgc_dataset(tmp_path, skip_bad=True)
    assert [i.subject for i in dataset.infos] == ["02463", "02463", "04201"]
    assert [p.name for p, _ in dataset.skipped] == ["scan.abs"]
    assert dataset.subjects == ("02463", "04201")
    (tmp_path / "Fall2003" / "02463d454.abs").write_text(text[: len(text) // 2])
    checked = frgc_dataset(tmp_path, skip_bad=True, check=True)
    assert len(checked) == 2 and "truncated" in checked.skipped[0].reason
