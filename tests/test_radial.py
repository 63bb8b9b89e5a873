"""The radial frame, C_e and the exact radial curves."""

from __future__ import annotations

import numpy as np
import pytest

from tprl.errors import TprlError
from tprl.radial import level_zero_center, radial_band, radial_curves, radial_frame

UPRIGHT = np.array([[-45.0, 35.0, 0.0], [45.0, 35.0, 0.0], [0.0, 0.0, 30.0]])  # right eye, left eye, nose


def _rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def test_frame_of_an_upright_face():
    frame = radial_frame(np.array([0.0, 20.0, 15.0]), UPRIGHT)
    M = frame.matrix
    np.testing.assert_allclose(M @ M.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(M) == pytest.approx(1.0)
    assert frame.axis[2] > 0.5  # out of the face, towards the viewer (+z)
    assert frame.up[1] > 0.5  # towards the eyes
    assert frame.side[0] < -0.9  # the subject's right (x < 0)
    # angle 0 is up, angle pi/2 is side; normals are orthogonal to the axis and the direction
    d = frame.directions([0.0, np.pi / 2])
    np.testing.assert_allclose(d, [frame.up, frame.side], atol=1e-12)
    n = frame.normals(np.linspace(0, 2 * np.pi, 7))
    np.testing.assert_allclose(n @ frame.axis, 0, atol=1e-12)


def test_frame_moves_with_the_face(rng):
    R, t = _rotation(rng), rng.normal(size=3) * 50
    c = np.array([0.0, 20.0, 15.0])
    a = radial_frame(c, UPRIGHT)
    b = radial_frame(c @ R.T + t, UPRIGHT @ R.T + t)
    np.testing.assert_allclose(b.matrix, a.matrix @ R.T, atol=1e-12)


@pytest.mark.parametrize("points, message", [
    (np.array([[0.0, 0, 0], [0, 0, 0], [0, -30, 20]]), "coincide"),
    (np.array([[-45.0, 0, 0], [45, 0, 0], [10, 0, 0]]), "collinear"),
])
def test_frame_bad_reference_points(points, message):
    with pytest.raises(TprlError, match=message):
        radial_frame(np.zeros(3), points)


def test_radial_curves_on_a_flat_disk_are_straight_rays(disk):
    V, F = disk
    U = np.linalg.norm(V, axis=1)
    center, face, _ = level_zero_center(V, F, U, 0.5)
    refs = np.array([[-20.0, 15.0, 0.0], [20.0, 15.0, 0.0], [0.0, -10.0, 0.0]])
    frame = radial_frame(center, refs)
    angles = 2 * np.pi * np.arange(12) / 12
    curves = radial_curves(V, F, U, frame, angles, face)
    for j, (P, s) in enumerate(zip(curves.points, curves.arc_length)):
        X = P - center
        d = frame.directions([angles[j]])[0]
        np.testing.assert_allclose(X @ frame.normals([angles[j]])[0], 0, atol=1e-9)
        along = X @ d
        assert np.all(np.diff(along) > -1e-9)  # outwards, in order
        np.testing.assert_allclose(s, along, atol=1e-9)  # arc length of a straight ray
        assert np.linalg.norm(P[-1, :2]) == pytest.approx(50.0, abs=0.5)  # it reaches the border


def test_level_zero_set_on_the_border_is_refused(disk):
    V, F = disk
    U = np.linalg.norm(V - [50.0, 0, 0], axis=1)  # minimum on the border
    with pytest.raises(TprlError, match="touches the mesh boundary"):
        level_zero_center(V, F, U, 1.0)


def test_radial_band_is_one_sided(disk):
    V, F = disk
    frame = radial_frame(np.zeros(3), np.array([[-20.0, 15, 0], [20, 15, 0], [0, -10, 0]]))
    band = radial_band(V, frame, 0.0, 1.0)
    assert band.shape == (len(V),) and band.any()
    X = V[band]
    assert np.all(np.abs(X @ frame.normals([0.0])[0]) <= 1.0) and np.all(X @ frame.up > 0)


def test_radial_band_of_many_angles_is_one_band_per_angle(disk):
    V, F = disk
    frame = radial_frame(np.zeros(3), np.array([[-20.0, 15, 0], [20, 15, 0], [0, -10, 0]]))
    angles = 2 * np.pi * np.arange(8) / 8
    bands = radial_band(V, frame, angles, 1.0)
    assert bands.shape == (8, len(V))
    for angle, band in zip(angles, bands):
        np.testing.assert_array_equal(band, radial_band(V, frame, angle, 1.0))
