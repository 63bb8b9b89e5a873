"""Tests of tprl.io.rangegrid: triangulating a range image over its valid points."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tprl.io.rangegrid import grid_mesh
from tprl.errors import MeshFormatError
from tprl.mesh import mesh_edges


def plane_grid(rows, cols, spacing=1.0):
    y, x = np.mgrid[0:rows, 0:cols].astype(float) * spacing
    return np.stack([x, y, 0.1 * x], axis=-1)


def mean_normal(mesh):
    a, b, c = (mesh.V[mesh.F[:, k]] for k in range(3))
    return np.cross(b - a, c - a).sum(axis=0)


def test_full_and_partial_cells():
    P = plane_grid(3, 4)
    valid = np.ones((3, 4), dtype=bool)
    assert grid_mesh(P, valid).n_faces == 2 * 2 * 3
    valid[1, 1] = False  # touches 4 cells: each keeps 1 triangle
    mesh = grid_mesh(P, valid)
    assert mesh.n_faces == 12 - 4 and mesh.n_vertices == 11
    valid[:] = False
    valid[0, :2] = valid[1, 0] = True
    assert grid_mesh(P, valid).n_faces == 1


@pytest.mark.parametrize("flip_rows", [False, True])
def test_orientation_towards_plus_z_whatever_the_row_order(flip_rows):
    P = plane_grid(6, 7)
    if flip_rows:
        P = P[::-1]
    mesh = grid_mesh(P, np.ones((6, 7), dtype=bool))
    assert mean_normal(mesh)[2] > 0
    a, b, c = (mesh.V[mesh.F[:, k]] for k in range(3))
    assert (np.cross(b - a, c - a)[:, 2] > 0).all()  # every triangle, not only on average


def test_depth_jump_is_not_bridged():
    P = plane_grid(10, 10)
    P[:, 5:, 2] += 40.0  # a 40 mm step between columns 4 and 5
    kept = grid_mesh(P, np.ones((10, 10), dtype=bool))
    spans = np.ptp(kept.V[kept.F][:, :, 2], axis=1)
    assert spans.max() < 1.0 and kept.n_faces == 2 * 9 * 8
    bridged = grid_mesh(P, np.ones((10, 10), dtype=bool), max_edge_ratio=None)
    assert bridged.n_faces == 2 * 9 * 9


def test_shorter_diagonal():
    P = plane_grid(2, 2)
    P[1, 1, 2] = 5.0  # d is far up: split along b-c
    mesh = grid_mesh(P, np.ones((2, 2), dtype=bool), max_edge_ratio=None)
    diagonal = {tuple(e) for e in mesh_edges(mesh.F)} - {(0, 1), (0, 2), (1, 3), (2, 3)}
    assert diagonal == {(1, 2)}


def test_bad_input():
    with pytest.raises(ValueError, match=r"P must have shape \(rows, cols, 3\)"):
        grid_mesh(np.zeros((4, 3)), np.ones((4, 3), dtype=bool))
    with pytest.raises(ValueError, match="valid must have shape"):
        grid_mesh(plane_grid(3, 3), np.ones((3, 4), dtype=bool))
    with pytest.raises(MeshFormatError, match="no triangle of valid neighbours"):
        grid_mesh(plane_grid(3, 3), np.eye(3, dtype=bool), name="diag.bnt")
    P = plane_grid(3, 3)
    P[1, 1] = np.nan  # non-finite points are invalid whatever the mask says
    assert grid_mesh(P, np.ones((3, 3), dtype=bool)).n_vertices == 8


@settings(max_examples=40, deadline=None)
@given(hnp.arrays(bool, st.tuples(st.integers(2, 8), st.integers(2, 8))))
def test_any_mask(valid):
    """Only valid points are used, each cell gives the right number of triangles, and the
    orientation is consistent: no interior edge is used twice in the same direction."""
    P = plane_grid(*valid.shape)
    cells = valid[:-1, :-1].astype(int) + valid[:-1, 1:] + valid[1:, :-1] + valid[1:, 1:]
    expected = int(2 * (cells == 4).sum() + (cells == 3).sum())
    if expected == 0:
        with pytest.raises(MeshFormatError):
            grid_mesh(P, valid)
        return
    mesh = grid_mesh(P, valid)
    assert mesh.n_faces == expected
    on_grid = np.round(mesh.V[:, :2]).astype(int)
    assert valid[on_grid[:, 1], on_grid[:, 0]].all()
    directed = np.concatenate([mesh.F[:, [0, 1]], mesh.F[:, [1, 2]], mesh.F[:, [2, 0]]])
    assert len({tuple(e) for e in directed.tolist()}) == len(directed)
