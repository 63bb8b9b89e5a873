"""Tests of tprl.data.bosphorus: .bnt range images, .lm3 landmarks, names and folders."""

from __future__ import annotations

import logging
import struct

import numpy as np
import pytest

import analytic_face as af
from tprl.data.bosphorus import (
    bosphorus_dataset, parse_bosphorus_name, read_bnt, read_bosphorus_scan, read_lm3,
)
from tprl.errors import MeshFormatError

ZMIN = -1.0e9


def face_grid(spacing=2.0, *, bottom_up=False):
    """The analytic face as a range image: X, Y, Z (rows, cols) with ZMIN outside the face."""
    x = np.arange(-74.0, 74.0 + 1e-9, spacing)
    y = np.arange(68.0, -88.0 - 1e-9, -spacing)  # top row first, as an image
    if bottom_up:
        y = y[::-1]
    X, Y = np.meshgrid(x, y)
    Z = af.height(X, Y)
    outside = (X / 80) ** 2 + (Y / 100) ** 2 >= 0.95
    X, Y, Z = (np.where(outside, ZMIN, A) for A in (X, Y, Z))
    return X, Y, Z


def bnt_bytes(X, Y, Z, *, image=b"bs000_N_N_0.png", zmin=ZMIN):
    rows, cols = Z.shape
    U, V = np.meshgrid(np.linspace(0, 1, cols), np.linspace(0, 1, rows))
    head = struct.pack("<HHdH", rows, cols, zmin, len(image)) + image + struct.pack("<I", 5 * rows * cols)
    return head + np.concatenate([A.ravel() for A in (X, Y, Z, U, V)]).astype("<f8").tobytes()


FILE_NAMES = {
    "right_eye_outer": "Outer right eye corner", "left_eye_outer": "Outer left eye corner",
    "right_eye_inner": "Inner right eye corner", "left_eye_inner": "Inner left eye corner",
    "nose_tip": "Nose tip",
}


def face_landmarks(*, swap_sides=False):
    """Bosphorus-named landmarks of the analytic face: eye corners, nose tip, mouth corners."""
    P = af.annotation()
    right, left = ("left", "right") if swap_sides else ("right", "left")
    return {
        f"Outer {right} eye corner": P[4], f"Outer {left} eye corner": P[12],
        f"Inner {right} eye corner": P[0], f"Inner {left} eye corner": P[8],
        "Nose tip": af.nose_tip(), "Left mouth corner": P[54], "Right mouth corner": P[48],
    }


def lm3_text(marks, newline="\n", blank_lines=True):
    """The .lm3 text of ``marks`` (Bosphorus names), optionally with blank lines between the pairs."""
    lines = ["3D landmark coordinates", "", f"{len(marks)} landmarks:"]
    for name, p in marks.items():
        lines += [name, " ".join(f"{c:.6f}" for c in p), ""]
    return newline.join(line for line in lines if line or blank_lines)


def write_scan(folder, stem, *, swap_sides=False, lm3=True):
    (folder / f"{stem}.bnt").write_bytes(bnt_bytes(*face_grid(), image=f"{stem}.png".encode()))
    if lm3:
        (folder / f"{stem}.lm3").write_text(lm3_text(face_landmarks(swap_sides=swap_sides)))


# ---------------------------------------------------------------- .bnt


@pytest.fixture
def read_bnt_bytes(tmp_path):
    """A function that writes bytes to a ``.bnt`` file and reads it."""

    def read(data, name="bs000_N_N_0.bnt"):
        path = tmp_path / name
        path.write_bytes(data)
        return read_bnt(path)

    return read


def test_read_bnt(read_bnt_bytes):
    X, Y, Z = face_grid()
    mesh = read_bnt_bytes(bnt_bytes(X, Y, Z))
    valid = Z != ZMIN
    assert mesh.n_vertices == valid.sum()  # every valid point of this face is in a triangle
    np.testing.assert_array_equal(mesh.V, np.stack([X[valid], Y[valid], Z[valid]], axis=1))
    a, b, c = (mesh.V[mesh.F[:, k]] for k in range(3))
    assert (np.cross(b - a, c - a)[:, 2] > 0).mean() > 0.99  # facing the sensor


def test_row_order_does_not_matter(read_bnt_bytes):
    top_down = read_bnt_bytes(bnt_bytes(*face_grid()))
    bottom_up = read_bnt_bytes(bnt_bytes(*face_grid(bottom_up=True)))

    def triangles(mesh):  # each triangle as its corners, rotated to start at the smallest, in winding order
        T = mesh.V[mesh.F].round(6)
        keys = []
        for t in T.tolist():
            k = min(range(3), key=lambda i: t[i])
            keys.append(tuple(map(tuple, t[k:] + t[:k])))
        return set(keys)

    assert triangles(top_down) == triangles(bottom_up)


def test_truncated_bnt(read_bnt_bytes):
    data = bnt_bytes(*face_grid())
    with pytest.raises(MeshFormatError, match=rf"bs000_N_N_0\.bnt: the file is truncated: a \d+ x \d+ grid "
                                              rf"needs {len(data)} bytes, the file has {len(data) - 100}"):
        read_bnt_bytes(data[:-100])
    with pytest.raises(MeshFormatError, match="its header needs 14 bytes, the file has 9"):
        read_bnt_bytes(data[:9])
    with pytest.raises(MeshFormatError, match="image name.* needs 33 bytes, the file has 20"):
        read_bnt_bytes(data[:20])


def test_bad_count(read_bnt_bytes):
    X, Y, Z = face_grid()
    data = bytearray(bnt_bytes(X, Y, Z))
    at = 14 + len(b"bs000_N_N_0.png")
    data[at: at + 4] = struct.pack("<I", 7)
    with pytest.raises(MeshFormatError, match=r"value count of 7, not 5 x"):
        read_bnt_bytes(bytes(data))


def test_trailing_bytes_are_ignored_with_a_warning(read_bnt_bytes, caplog):
    with caplog.at_level(logging.WARNING):
        mesh = read_bnt_bytes(bnt_bytes(*face_grid()) + b"\0" * 8)
    assert mesh.n_faces > 0 and "8 bytes after the data are ignored" in caplog.text


# ---------------------------------------------------------------- .lm3


@pytest.mark.parametrize("newline, blank_lines", [("\n", True), ("\r\n", True), ("\r\n", False)])
def test_read_lm3(tmp_path, newline, blank_lines):
    marks = face_landmarks()
    (tmp_path / "a.lm3").write_bytes(lm3_text(marks, newline, blank_lines).encode())
    read = read_lm3(tmp_path / "a.lm3")
    assert list(read) == ["right_eye_outer", "left_eye_outer", "right_eye_inner", "left_eye_inner",
                          "nose_tip", "left_mouth_corner", "right_mouth_corner"]
    np.testing.assert_allclose(read["nose_tip"], af.nose_tip(), atol=1e-6)


@pytest.mark.parametrize("text, match", [
    ("header\nOuter left eye corner\n1 2 3\n", "no 'N landmarks:' line"),
    ("header\n2 landmarks:\nNose tip\n1 2 3\n", "announces 2 landmarks but holds 1"),
    ("header\n1 landmarks:\nNose tip\n1 2\n", "expected 'x y z'"),
    ("header\n1 landmarks:\nNose tip\n1 two 3\n", "expected 'x y z'"),
    ("header\n2 landmarks:\nNose tip\n1 2 3\nNose tip\n1 2 3\n", "appears twice"),
    ("header\n2 landmarks:\nNose tip\n1 2 3\nChin middle\n", "pairs of lines"),
])
def test_bad_lm3(tmp_path, text, match):
    (tmp_path / "bad.lm3").write_text(text)
    with pytest.raises(MeshFormatError, match=match) as info:
        read_lm3(tmp_path / "bad.lm3")
    assert "bad.lm3" in str(info.value)


# ---------------------------------------------------------------- scans, names, folders


def test_names():
    assert parse_bosphorus_name("bs000_N_N_0.bnt")["expression"] == "NE"
    happy = parse_bosphorus_name("x/bs012_E_HAPPY_1.bnt")
    assert (happy["subject"], happy["expression"], happy["intensity"], happy["take"]) == ("bs012", "HA", 4, 1)
    au = parse_bosphorus_name("bs001_LFAU_12LW_0.bnt")
    assert (au["group"], au["code"], au["expression"]) == ("LFAU", "12LW", None)
    with pytest.raises(MeshFormatError, match="not a Bosphorus file name"):
        parse_bosphorus_name("face_01.bnt")


@pytest.mark.parametrize("swap_sides", [False, True])
def test_scan_sides_are_checked_by_position(tmp_path, swap_sides, caplog):
    write_scan(tmp_path, "bs003_E_SURPRISE_0", swap_sides=swap_sides)
    with caplog.at_level(logging.INFO, logger="tprl.data"):
        scan = read_bosphorus_scan(tmp_path / "bs003_E_SURPRISE_0.bnt")
    P = af.annotation()
    np.testing.assert_allclose(scan.landmarks["right_eye_outer"], P[4], atol=1e-6)  # x < 0: the subject's right
    np.testing.assert_allclose(scan.landmarks["left_eye_inner"], P[8], atol=1e-6)
    assert ("swapping the sides" in caplog.text) == swap_sides
    assert (scan.subject, scan.expression, scan.intensity) == ("bs003", "SU", 4)
    assert scan.info.meta == {"database": "Bosphorus", "code": "E_SURPRISE", "take": "0"}


def test_non_emotion_scan_cannot_be_a_face_scan(tmp_path):
    write_scan(tmp_path, "bs003_YR_R10_0")
    with pytest.raises(MeshFormatError, match="cannot be a FaceScan: it is a yaw rotation"):
        read_bosphorus_scan(tmp_path / "bs003_YR_R10_0.bnt")


@pytest.fixture
def folder(tmp_path):
    for subject in ("bs000", "bs001"):
        (tmp_path / subject).mkdir()
        for code in ("N_N_0", "E_HAPPY_0", "E_ANGER_0", "LFAU_9_0", "O_EYE_0"):
            write_scan(tmp_path / subject, f"{subject}_{code}")
    return tmp_path


def test_dataset(folder):
    dataset = bosphorus_dataset(folder)
    assert [i.key for i in dataset.infos] == ["bs000_NE00", "bs000_AN04", "bs000_HA04",
                                              "bs001_NE00", "bs001_AN04", "bs001_HA04"]
    assert sorted(p.name for p, _ in dataset.excluded) == sorted(
        f"{s}_{c}.bnt" for s in ("bs000", "bs001") for c in ("LFAU_9_0", "O_EYE_0"))
    assert any("an occlusion" in r for _, r in dataset.excluded)
    scan = dataset.select(subjects=["bs001"], expressions=["HA"])[0]
    assert scan.mesh.n_faces > 1000 and "nose_tip" in scan.landmarks


def test_dataset_bad_files(folder):
    write_scan(folder / "bs001", "bs001_E_FEAR_0", lm3=False)
    (folder / "bs001" / "scan_7.bnt").write_bytes(b"")
    with pytest.raises(MeshFormatError, match=r"bs001_E_FEAR_0\.bnt: has no landmark file bs001_E_FEAR_0\.lm3"):
        bosphorus_dataset(folder)
    dataset = bosphorus_dataset(folder, skip_bad=True)
    assert len(dataset) == 6
    assert sorted(p.name for p, _ in dataset.skipped) == ["bs001_E_FEAR_0.bnt", "scan_7.bnt"]
