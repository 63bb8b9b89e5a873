"""The FaceMesh record and the mesh checks."""

from __future__ import annotations

import numpy as np
import pytest

from tprl import surfaces
from tprl.mesh import (FaceMesh, barycentric_coordinates, boundary_edges, compact, connected_components,
                       mesh_edges, unreferenced_vertices, validate_mesh)


def test_icosphere_topology_obeys_euler():
    V, F = surfaces.icosphere(1.0, subdivisions=3)
    E = mesh_edges(F)
    assert len(V) - len(E) + len(F) == 2
    assert len(boundary_edges(F)) == 0
    assert np.allclose(np.linalg.norm(V, axis=1), 1.0)
    # outward orientation: every face normal points away from the centre
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    assert np.all(np.einsum("ij,ij->i", n, V[F].mean(axis=1)) > 0)


def test_flat_disk_has_one_boundary_loop_of_the_polygon(disk):
    V, F = disk
    B = boundary_edges(F)
    on_rim = np.isclose(np.linalg.norm(V[:, :2], axis=1), 50.0)
    assert len(B) == on_rim.sum()
    assert np.all(on_rim[B])
    assert len(V) - len(mesh_edges(F)) + len(F) == 1  # a disk


def test_components_and_unreferenced():
    V, F = surfaces.icosphere(1.0, subdivisions=1)
    V2 = np.concatenate([V, V + 3, [[0.0, 0.0, 9.0]]])
    F2 = np.concatenate([F, F + len(V)])
    n, labels = connected_components(F2, len(V2))
    assert n == 3
    assert len(set(labels[: len(V)])) == 1 and labels[0] != labels[len(V)]
    np.testing.assert_array_equal(unreferenced_vertices(F2, len(V2)), [2 * len(V)])


def test_face_mesh_is_immutable_and_copies_input(small_sphere):
    V, F = small_sphere
    V_in = V.copy()
    mesh = FaceMesh(V_in, F, {"nose_tip": V[0]})
    V_in[0] = 99.0
    assert mesh.V[0, 0] != 99.0
    with pytest.raises(ValueError):
        mesh.V[0, 0] = 1.0
    moved = mesh.with_landmarks({"right_eye_outer": V[5] * 1.01, "left_eye_outer": V[9]})
    assert "nose_tip" in moved.landmarks and "nose_tip" in mesh.landmarks
    assert "right_eye_outer" not in mesh.landmarks
    np.testing.assert_array_equal(moved.landmark_vertices(), [5, 9, 0])


def test_missing_landmark_names_what_exists(small_sphere):
    mesh = FaceMesh(*small_sphere, {"nose_tip": [0.0, 0.0, 1.0]}, name="scan.obj")
    with pytest.raises(KeyError, match="scan.obj: no landmark 'right_eye_outer' \\(has: nose_tip\\)"):
        mesh.landmark_points()


def test_remove_unreferenced_keeps_the_surface(small_sphere):
    V, F = small_sphere
    V2 = np.concatenate([[[5.0, 5.0, 5.0]], V])
    mesh = FaceMesh(V2, F + 1).remove_unreferenced()
    np.testing.assert_array_equal(mesh.V, V)
    np.testing.assert_array_equal(mesh.F, F)


def test_edges_are_sorted_and_an_edge_of_three_faces_is_not_on_the_boundary():
    F = np.array([[3, 1, 0], [0, 1, 2], [1, 0, 4]])  # edge 0-1 shared by three faces
    E = mesh_edges(F)
    assert (E[:, 0] < E[:, 1]).all()
    assert E.tolist() == sorted(E.tolist())
    B = boundary_edges(F)
    assert B.tolist() == [[0, 2], [0, 3], [0, 4], [1, 2], [1, 3], [1, 4]]
    assert mesh_edges(np.zeros((0, 3), dtype=np.int64)).shape == (0, 2)


def test_components_are_numbered_by_their_first_vertex():
    F = np.array([[5, 6, 7], [0, 2, 3]])
    n, labels = connected_components(F, 10)
    assert n == 6
    np.testing.assert_array_equal(labels, [0, 1, 0, 0, 2, 3, 3, 3, 4, 5])


def test_compact_keeps_the_order_and_maps_dropped_vertices_to_minus_one(rng):
    V = rng.normal(size=(8, 3))
    W, G, new_index = compact(V, np.array([[6, 1, 3], [3, 1, 4]]))
    np.testing.assert_array_equal(W, V[[1, 3, 4, 6]])
    np.testing.assert_array_equal(G, [[3, 0, 1], [1, 0, 2]])
    np.testing.assert_array_equal(new_index, [-1, 0, -1, 1, 2, -1, 3, -1])


def test_barycentric_coordinates_rebuild_the_point(rng):
    A, B, C = (rng.normal(size=(50, 3)) for _ in range(3))
    L_true = rng.dirichlet([1.0, 1.0, 1.0], size=50)
    P = L_true[:, :1] * A + L_true[:, 1:2] * B + L_true[:, 2:] * C
    np.testing.assert_allclose(barycentric_coordinates(P, A, B, C), L_true, atol=1e-9)
    outside = barycentric_coordinates(2 * A - B, A, B, C, clip=True)
    assert (outside >= 0).all() and np.allclose(outside.sum(axis=1), 1.0)


def test_barycentric_coordinates_in_a_degenerate_triangle_pick_the_nearest_corner():
    A, B, C = np.zeros((1, 3)), np.array([[1.0, 0, 0]]), np.array([[2.0, 0, 0]])
    L = barycentric_coordinates(np.array([[1.9, 0.0, 0.0]]), A, B, C)
    np.testing.assert_array_equal(L, [[0.0, 0.0, 1.0]])


@pytest.mark.parametrize(
    "V, F, message",
    [
        (np.zeros((0, 3)), np.zeros((0, 3), int), "no vertices"),
        (np.zeros((3, 3)), np.array([[0, 1, 2.5]]), "integer indices"),
        (np.array([[0, 0, 0], [1, 0, 0], [0, np.inf, 0]]), np.array([[0, 1, 2]]), "index 2"),
        (np.eye(3), np.array([[0, 1, -1]]), r"face 0 is \[0, 1, -1\]"),
        (np.eye(3), np.array([[0, 1]]), r"F must have shape \(m, 3\), got \(1, 2\)"),
    ],
)
def test_validate_mesh_says_what_is_wrong(V, F, message):
    with pytest.raises(ValueError, match=message):
        validate_mesh(V, F, name="input")


def test_landmark_must_be_a_point(small_sphere):
    with pytest.raises(ValueError, match="landmark 'nose_tip' must be a finite"):
        FaceMesh(*small_sphere, {"nose_tip": [0.0, np.nan, 1.0]})
