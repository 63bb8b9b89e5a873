"""The radial frame, C_e and the exact radial curves."""

from __future__ import annotations

import heapq
from collections import defaultdict

import numpy as np
import pytest

from tprl import surfaces
from tprl.errors import TprlError
from tprl.levels import zero_crossing_segments
from tprl.mesh import compact
from tprl.radial import RadialFrame, level_zero_center, radial_band, radial_curves, radial_frame, section_segments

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


def _reference_sections(V, F, U, frame, angles, start_face):
    """The radial curves the slow, obvious way: each plane, each triangle, each edge in Python, then Dijkstra."""
    curves = []
    for theta in angles:
        normal, direction = frame.normals([theta])[0], frame.directions([theta])[0]
        s = (V - frame.center) @ normal
        crossing, links, start_ends = {}, defaultdict(list), []
        for f, triangle in enumerate(F):
            ends = []
            for a, b in ((triangle[0], triangle[1]), (triangle[1], triangle[2]), (triangle[2], triangle[0])):
                if (s[a] >= 0) != (s[b] >= 0):  # a vertex at zero counts as positive
                    w = s[a] / (s[a] - s[b])
                    edge = (min(a, b), max(a, b))
                    crossing[edge] = (V[a] + w * (V[b] - V[a]), U[a] + w * (U[b] - U[a]))
                    ends.append(edge)
            if f == start_face:
                start_ends = ends
            elif ends:
                length = np.linalg.norm(crossing[ends[0]][0] - crossing[ends[1]][0])
                links[ends[0]].append((length, ends[1]))
                links[ends[1]].append((length, ends[0]))
        first = max(start_ends, key=lambda e: (crossing[e][0] - frame.center) @ direction)
        dist, heap = {}, [(np.linalg.norm(crossing[first][0] - frame.center), first)]
        while heap:
            d, edge = heapq.heappop(heap)
            if edge not in dist:
                dist[edge] = d
                heap.extend((d + length, other) for length, other in links[edge] if other not in dist)
        order = sorted(dist, key=dist.get)
        curves.append((np.array([frame.center] + [crossing[e][0] for e in order]),
                       np.array([np.nan] + [crossing[e][1] for e in order]),
                       np.array([0.0] + [dist[e] for e in order])))
    return curves


def _disk_cut(shape):
    """A disk of radius 50 (flat, or bumpy), the triangle at its centre holding C_e, and a frame around z."""
    V, F = (surfaces.bumpy_disk if shape == "bumpy" else surfaces.flat_disk)(50.0, n_vertices=1500, seed=3)
    center, face, _ = level_zero_center(V, F, np.linalg.norm(V[:, :2], axis=1), 1.0)
    # the plane at angle 0 is x = center_x exactly: its normal is -x and the products hold no rounding
    frame = RadialFrame(center, np.array([0.0, 0, 1]), np.array([0.0, 1, 0]), np.array([-1.0, 0, 0]))
    if shape == "through vertices":  # the vertices near that plane moved onto it
        V = V.copy()
        near = (np.abs(V[:, 0] - center[0]) < 0.3) & (np.abs(V[:, 1] - center[1]) > 5)
        V[near, 0] = center[0]
    elif shape == "fin":  # one more triangle on an edge that plane crosses: its section branches there
        a, b = next((a, b) for a, b in F[:, :2] if V[a, 0] < center[0] < V[b, 0] and 20 < V[a, 1] < 30)
        V = np.vstack([V, 0.5 * (V[a] + V[b]) + [0.0, 3.0, 5.0]])
        F = np.vstack([F, [[a, b, len(V) - 1]]])
    return V, F, frame, face


@pytest.mark.parametrize("shape", ["bumpy", "through vertices", "fin"])
def test_radial_curves_match_a_slow_reference(shape):
    V, F, frame, face = _disk_cut(shape)
    U = np.linalg.norm(V - [3.0, -2.0, 0.0], axis=1)
    angles = 2 * np.pi * np.arange(12) / 12
    curves = radial_curves(V, F, U, frame, angles, face)
    for P, u, s, (P_ref, u_ref, s_ref) in zip(curves.points, curves.values, curves.arc_length,
                                               _reference_sections(V, F, U, frame, angles, face)):
        assert len(P) == len(P_ref) > 10
        np.testing.assert_allclose(P, P_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(u[1:], u_ref[1:], rtol=0, atol=1e-12)
        np.testing.assert_allclose(s, s_ref, rtol=0, atol=1e-12)
    if shape == "through vertices":  # zero-length links where the section at angle 0 runs through a vertex
        assert np.sum(np.diff(curves.arc_length[0]) < 1e-12) >= 3
    if shape == "fin":  # the branch up the fin is in that section too, in order of distance from C_e
        assert np.sum(curves.points[0][:, 2] > 0) == 1


def test_radial_curves_on_a_sphere_cap_are_great_circle_arcs():
    R = 50.0
    V, F = surfaces.icosphere(R, subdivisions=4)
    V, F, _ = compact(V, F[(V[F, 2] > 0).all(axis=1)])  # the upper hemisphere
    face = int(np.argmax(V[F, 2].min(axis=1)))  # a triangle at the top
    center = V[F[face]].mean(axis=0)
    axis = center / np.linalg.norm(center)  # every cutting plane holds the sphere's centre
    up = np.cross(axis, [1.0, 0.0, 0.0])
    up /= np.linalg.norm(up)
    frame = RadialFrame(center, axis, up, np.cross(axis, up))
    angles = 2 * np.pi * np.arange(36) / 36
    curves = radial_curves(V, F, V[:, 2], frame, angles, face)
    for theta, P, s in zip(angles, curves.points, curves.arc_length):
        X = P - center
        np.testing.assert_allclose(X @ frame.normals([theta])[0], 0, atol=1e-9)  # on the plane
        assert np.all(np.diff(X @ frame.directions([theta])[0]) > 0)  # going down the ray's side
        radius = np.linalg.norm(P, axis=1)
        assert np.all(radius <= R + 1e-9) and np.all(radius >= R - 0.1)  # on the edges, inside the sphere
        great_circle = R * np.arccos(np.clip(P @ axis / radius, -1, 1))
        np.testing.assert_allclose(s, great_circle, rtol=2e-3, atol=0.05)
        assert P[-1, 2] < 4.0  # down to the hemisphere's border


@pytest.mark.parametrize("M", [1, 36, 70])
def test_section_segments_are_zero_crossing_segments(M, rng):
    V, F = surfaces.bumpy_disk(60.0, n_vertices=2000, seed=4)
    S = V[:, :2] @ rng.normal(size=(2, M)) + rng.normal(size=M) * 5
    S = S.T.copy()
    S[:, ::7] = 0.0  # vertices exactly on the zero set
    expected = zero_crossing_segments(V, F, S)
    got = section_segments(V, F, S)
    assert len(got[0]) > 10 * M
    for a, b in zip(got, expected):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
