"""Three-polar potential, level values and exact level curves."""

from __future__ import annotations

import numpy as np
import pytest

from tprl.errors import TprlError
from tprl.levels import (chain_segments, level_band, level_curves, level_segments, level_values,
                         three_polar_potential)


def test_level_values_follow_the_paper_formula(disk):
    V, F = disk
    U3 = np.linalg.norm(V, axis=1) + 3.0  # min 3 at the centre, 53 on the border
    lv = level_values(U3, F, levels=5, alpha="max")
    np.testing.assert_allclose(lv.values, U3.min() + np.arange(1, 6) / 5 * (U3.max() - U3.min()))
    assert lv.minimum == U3.min() and lv.alpha == U3.max()
    border = level_values(U3, F, levels=4, alpha="boundary")
    assert border.alpha == pytest.approx(53.0)
    span = level_values(U3, F, levels=4, alpha=20.0)
    np.testing.assert_allclose(span.values, U3.min() + [5, 10, 15, 20])
    assert span.alpha_choice == "span"


def test_level_values_bad_input(disk, small_sphere):
    V, F = disk
    U3 = np.linalg.norm(V, axis=1)
    with pytest.raises(ValueError, match="levels must be an integer from 1 to 1000, got 0"):
        level_values(U3, F, levels=0)
    with pytest.raises(ValueError, match="alpha must be 'max', 'boundary' or a span"):
        level_values(U3, F, alpha="top")
    with pytest.raises(TprlError, match="needs a mesh with a boundary"):
        Vs, Fs = small_sphere
        level_values(Vs[:, 0], Fs, alpha="boundary")
    with pytest.raises(TprlError, match="not above the minimum"):
        level_values(-np.linalg.norm(V, axis=1), F, alpha="boundary")  # the minimum is on the border


def test_potential_refuses_unreachable_values():
    with pytest.raises(ValueError, match="NaN or infinite"):
        three_polar_potential(np.array([[0.0, np.inf]]))


def test_exact_level_of_a_linear_function_is_a_straight_line(disk):
    V, F = disk
    U = V[:, 0] + 2 * V[:, 1]
    points, edges, level = level_segments(V, F, U, [0.0, 10.0])
    values = points[..., 0] + 2 * points[..., 1]
    np.testing.assert_allclose(values, np.repeat(np.array([0.0, 10.0])[level][:, None], 2, axis=1), atol=1e-9)
    # every end lies on the mesh edge it names
    a, b = V[edges[..., 0]], V[edges[..., 1]]
    cross = np.linalg.norm(np.cross(points - a, b - a), axis=-1)
    assert cross.max() < 1e-9


def test_level_circles_on_a_sphere_are_closed_loops(small_sphere):
    V, F = small_sphere
    curves = level_curves(V, F, V[:, 2], [-0.5, 0.0, 0.5])
    for z, pieces in zip([-0.5, 0.0, 0.5], curves):
        assert len(pieces) == 1
        P = pieces[0]
        np.testing.assert_allclose(P[0], P[-1])
        np.testing.assert_allclose(P[:, 2], z, atol=1e-12)
        length = np.linalg.norm(np.diff(P, axis=0), axis=1).sum()
        assert length == pytest.approx(2 * np.pi * np.sqrt(1 - z * z), rel=0.01)


def test_chain_segments_opens_and_closes():
    # two segments in a row, sharing the edge (1, 2)
    points = np.array([[[0, 0, 0], [1, 0, 0]], [[1, 0, 0], [2, 0, 0]]], dtype=float)
    edges = np.array([[[0, 1], [1, 2]], [[1, 2], [2, 3]]])
    (line,) = chain_segments(points, edges)
    assert len(line) == 3
    assert {tuple(line[0]), tuple(line[-1])} == {(0.0, 0, 0), (2.0, 0, 0)}
    assert chain_segments(np.zeros((0, 2, 3)), np.zeros((0, 2, 2), int)) == []


def test_level_band_counts(disk):
    V, F = disk
    r = np.linalg.norm(V, axis=1)
    band = level_band(r, 20.0, 1.0)
    assert band.shape == r.shape and band.any()
    assert np.all(np.abs(r[band] - 20.0) <= 1.0)
    assert np.sum(np.abs(r - 20.0) <= 1.0) == band.sum()


def test_level_band_of_many_values_is_one_band_per_value(disk):
    V, F = disk
    r = np.linalg.norm(V, axis=1)
    values = np.array([10.0, 20.0, 30.0])
    bands = level_band(r, values, 1.0)
    assert bands.shape == (3, len(V))
    for value, band in zip(values, bands):
        np.testing.assert_array_equal(band, level_band(r, value, 1.0))
