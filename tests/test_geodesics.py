"""Geodesic potentials against analytic truth, and their bad-input errors."""

from __future__ import annotations

import numpy as np
import pytest

from tprl import surfaces
from tprl.errors import LandmarkError, TprlError, UnreachableVerticesError
from tprl.geodesic_check import builtin_case, geodesics_check, relative_errors
from tprl.geodesics import METHODS, GeodesicSolver, geodesic_distances

# The accuracy targets: mean relative error beyond 10% of the max distance.
TOLERANCE = {"exact": 0.001, "heat": 0.02, "dijkstra": 0.10}


def _random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@pytest.mark.parametrize("method", METHODS)
def test_sphere_matches_great_circles(sphere50, method):
    V, F = sphere50
    sources = np.array([0, 4321])
    D = geodesic_distances(V, F, sources, method=method)
    truth = np.stack([surfaces.great_circle_distances(V, V[s], 50.0) for s in sources])
    mean, _ = relative_errors(D, truth)
    assert mean <= TOLERANCE[method]
    assert np.all(D[np.arange(2), sources] == 0)


@pytest.mark.parametrize("method", METHODS)
def test_flat_disk_matches_euclidean(disk, method):
    V, F = disk
    sources = np.array([10, 1500, 3000])
    D = geodesic_distances(V, F, sources, method=method)
    truth = np.linalg.norm(V[None] - V[sources][:, None], axis=2)
    mean, _ = relative_errors(D, truth)
    assert mean <= TOLERANCE[method]
    if method == "exact":  # a convex flat domain: exact geodesics are straight lines
        np.testing.assert_allclose(D, truth, rtol=1e-9, atol=1e-9)


def test_dijkstra_is_never_shorter_than_exact(disk):
    V, F = disk
    D = geodesic_distances(V, F, [7], method="dijkstra")
    truth = np.linalg.norm(V - V[7], axis=1)
    assert np.all(D[0] >= truth - 1e-9)


@pytest.mark.parametrize("where", ["inside", "edge", "vertex"])
def test_point_source_on_flat_disk_is_exact(disk, where):
    """A point source is inserted into the mesh, so exact distances stay straight lines from it."""
    V, F = disk
    tri = F[1234]
    bary = {"inside": [0.2, 0.3, 0.5], "edge": [0.5, 0.5, 0.0], "vertex": [1.0, 0.0, 0.0]}[where]
    p = np.asarray(bary) @ V[tri]
    D = geodesic_distances(V, F, p[None, :], method="exact")
    assert D.shape == (1, len(V))
    np.testing.assert_allclose(D[0], np.linalg.norm(V - p, axis=1), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("method", METHODS)
def test_point_sources_on_sphere(sphere50, rng, method):
    V, F = sphere50
    P = rng.normal(size=(2, 3))
    P = 50.0 * P / np.linalg.norm(P, axis=1, keepdims=True)
    D = geodesic_distances(V, F, P, method=method)
    truth = np.stack([surfaces.great_circle_distances(V, p, 50.0) for p in P])
    assert relative_errors(D, truth)[0] <= TOLERANCE[method]


def test_point_off_the_surface_is_refused(small_sphere):
    V, F = small_sphere
    with pytest.raises(LandmarkError, match=r"sources\[0\].*lies 0\.5.* from the surface"):
        geodesic_distances(V, F, np.array([[0.0, 0.0, 1.5]]))


@pytest.mark.parametrize("method", ["heat", "dijkstra"])
def test_rigid_motion_and_vertex_order_change_nothing(small_sphere, rng, method):
    V, F = small_sphere
    R, t = _random_rotation(rng), rng.normal(size=3) * 10
    perm = rng.permutation(len(V))
    inverse = np.argsort(perm)
    D = geodesic_distances(V, F, [3, 100], method=method)
    moved = geodesic_distances(V @ R.T + t, F, [3, 100], method=method)
    reordered = geodesic_distances(V[perm], inverse[F], inverse[[3, 100]], method=method)
    np.testing.assert_allclose(moved, D, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(reordered[:, inverse], D, rtol=1e-7, atol=1e-9)


def test_solver_reuses_its_factorization(small_sphere):
    V, F = small_sphere
    solver = GeodesicSolver(V, F, method="heat")
    first = solver.distances([0, 1])
    data = solver._parts[0][2]
    second = solver.distances([0, 1])
    assert solver._parts[0][2] is data
    np.testing.assert_array_equal(first, second)
    np.testing.assert_allclose(first, geodesic_distances(V, F, [0, 1], method="heat"))


def _two_spheres():
    V, F = surfaces.icosphere(1.0, subdivisions=2)
    return np.concatenate([V, V + [5.0, 0, 0]]), np.concatenate([F, F + len(V)]), len(V)


@pytest.mark.parametrize("method", METHODS)
def test_other_component_is_unreachable(method):
    V, F, n = _two_spheres()
    with pytest.raises(UnreachableVerticesError, match=rf"{n} of {2 * n} vertices .* without source 0"):
        geodesic_distances(V, F, [0], method=method)
    D = geodesic_distances(V, F, [0, n], method=method, on_unreachable="inf")
    assert np.all(np.isinf(D[0, n:])) and np.all(np.isinf(D[1, :n]))
    # each component on its own gives the same distances as the sphere alone
    alone = geodesic_distances(V[:n], F[: len(F) // 2], [0], method=method)
    np.testing.assert_allclose(D[0, :n], alone[0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(D[1, n:], alone[0], rtol=1e-9, atol=1e-12)


def test_unreferenced_vertices_are_refused(small_sphere):
    V, F = small_sphere
    V = np.concatenate([V, [[9.0, 9.0, 9.0]]])
    with pytest.raises(ValueError, match=r"1 vertices are used by no face \(first: \[642\]\)"):
        geodesic_distances(V, F, [0], method="heat")


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda V, F: (np.where(np.arange(len(V))[:, None] == 5, np.nan, V), F), r"NaN or infinite .* index 5"),
        (lambda V, F: (V, np.concatenate([F, [[0, 1, len(V)]]])), r"face indices must lie in \[0, 641\]"),
        (lambda V, F: (V, F[:0]), r"no faces"),
        (lambda V, F: (V[:, :2], F), r"V must have shape \(n, 3\), got \(642, 2\)"),
    ],
)
def test_bad_meshes_are_refused(small_sphere, mutate, message):
    V, F = mutate(*small_sphere)
    with pytest.raises(ValueError, match=message):
        geodesic_distances(V, F, [0])


def test_bad_arguments_are_refused(small_sphere):
    V, F = small_sphere
    with pytest.raises(ValueError, match="method must be one of dijkstra, heat, exact; got 'fmm'"):
        geodesic_distances(V, F, [0], method="fmm")
    with pytest.raises(ValueError, match="source vertex 642 is out of range: the mesh has 642 vertices"):
        geodesic_distances(V, F, [642])
    with pytest.raises(ValueError, match="sources is empty"):
        geodesic_distances(V, F, np.array([], dtype=int))
    with pytest.raises(ValueError, match="heat_time_factor must be a positive number"):
        GeodesicSolver(V, F, heat_time_factor=0)


def test_callers_arrays_are_untouched(small_sphere):
    V, F = small_sphere
    V0, F0 = V.copy(), F.copy()
    geodesic_distances(V, F, np.array([[0.0, 0.0, 1.0]]), method="dijkstra")
    np.testing.assert_array_equal(V, V0)
    np.testing.assert_array_equal(F, F0)


def test_cross_check_orders_the_methods_on_the_disk():
    V, F, sources, truth, name = builtin_case("disk")
    check = geodesics_check(V, F, sources, truth=truth, truth_name=name)
    exact, heat, dijkstra = check.row("exact"), check.row("heat"), check.row("dijkstra")
    assert exact.mean_error_vs_exact == 0.0
    assert exact.mean_error_vs_truth < 1e-9
    assert heat.mean_error_vs_truth < dijkstra.mean_error_vs_truth <= TOLERANCE["dijkstra"]
    assert all(r.seconds > 0 for r in check.rows)
    assert "euclidean" in check.table()


def test_relative_errors_known_values():
    ref = np.array([[0.0, 1.0, 2.0, 10.0]])
    D = np.array([[5.0, 1.1, 2.0, 9.0]])
    mean, worst = relative_errors(D, ref, min_fraction=0.05)  # below 0.5: vertex 0 is left out
    assert mean == pytest.approx((0.1 + 0.0 + 0.1) / 3)
    assert worst == pytest.approx(0.1)


def test_several_points_in_one_triangle_and_on_its_edges(disk):
    """Later points are found again among the pieces of a triangle split by earlier ones."""
    V, F = disk
    tri = V[F[2000]]
    bary = np.array([[0.2, 0.3, 0.5], [0.6, 0.2, 0.2], [0.5, 0.5, 0.0], [0.1, 0.1, 0.8], [0.0, 0.3, 0.7]])
    P = bary @ tri
    D = geodesic_distances(V, F, P, method="exact")
    truth = np.linalg.norm(V[None] - P[:, None], axis=2)
    np.testing.assert_allclose(D, truth, rtol=1e-9, atol=1e-9)


def test_a_failed_heat_factorization_is_retried_on_a_renumbered_copy(disk, monkeypatch, caplog):
    # libigl's factorization fails on a few clean meshes for their own vertex numbering only
    import igl

    import tprl.geodesics as geodesics

    V, F = disk
    sources = np.array([0, 17, 400])
    expected = GeodesicSolver(V, F).distances(sources)
    real = igl.heat_geodesics_precompute
    calls = []

    def fails_first(Vp, Fp, t, data):
        calls.append(Vp)
        if len(calls) == 1:
            raise RuntimeError("heat_geodesics: Precomputation failed.")
        return real(Vp, Fp, t, data)

    monkeypatch.setattr(geodesics.igl, "heat_geodesics_precompute", fails_first)
    with caplog.at_level("INFO", logger="tprl.geodesics"):
        D = GeodesicSolver(V, F).distances(sources)
    assert len(calls) == 2 and not np.array_equal(calls[1], V)     # the second try is renumbered
    np.testing.assert_allclose(D, expected, rtol=0, atol=1e-9 * expected.max())
    assert "renumbering 1 of the same mesh" in caplog.text


def test_a_heat_factorization_that_always_fails_is_a_clear_error(disk, monkeypatch):
    import tprl.geodesics as geodesics
    from tprl.errors import GeodesicError

    def fails(*args):
        raise RuntimeError("heat_geodesics: Precomputation failed.")

    monkeypatch.setattr(geodesics.igl, "heat_geodesics_precompute", fails)
    V, F = disk
    with pytest.raises(GeodesicError, match=r"could not factorize .* \(3823 vertices, .* smallest angle .* "
                                            r"with its own vertex numbering or 3 others: .* try the dijkstra"):
        GeodesicSolver(V, F).distances(np.array([0]))
    assert isinstance(GeodesicError("x"), TprlError)


@pytest.mark.slow
def test_the_built_in_face_whose_own_numbering_fails_is_described():
    # F0038_FE03 of the built-in population (seed 0) is one of the faces on which libigl's
    # factorization failed with the mesh's own numbering (pymeshlab 2025.7, libigl 2.6.3)
    from tprl.study import StudyConfig, _describe_scan, load_source

    config = StudyConfig(protocol="full", subjects=38, metrics="hausdorff", cache=False)
    data = load_source(config)
    index = [i.key for i in data.infos].index("F0038_FE03")
    _, described, _, _ = _describe_scan(data, index, config)
    assert described["3prl"].mask.all()


def _disk_points(V, F):
    """Three points inside triangles of the disk (none on a vertex), and their triangles' corners."""
    bary = np.array([[0.2, 0.3, 0.5], [0.6, 0.3, 0.1], [0.25, 0.25, 0.5]])
    return np.stack([b @ V[F[t]] for b, t in zip(bary, (100, 2000, 3500))])


@pytest.mark.parametrize("method", ["heat", "dijkstra"])
def test_points_given_at_construction_share_one_setup(disk, setup_counts, method):
    V, F = disk
    P = _disk_points(V, F)
    solver = GeodesicSolver(V, F, method=method, points=P)
    together = solver.distances(P)
    apart = [solver.distances(p) for p in P]
    vertices = solver.distances([0, 9])
    assert setup_counts[method] == 1 and solver.setups == 1
    for i in range(3):  # one refined mesh: each point measures the same alone or with the others
        np.testing.assert_array_equal(apart[i][0], together[i])
    assert together.shape == (3, len(V)) and vertices.shape == (2, len(V))
    # the old way, a refinement per call: one set-up per call
    setup_counts[method] = 0
    plain = GeodesicSolver(V, F, method=method)
    for p in P:
        plain.distances(p)
    assert setup_counts[method] == 3 and plain.setups == 3


def test_inserted_points_keep_exact_geodesics_exact(disk):
    """The refined mesh is the same surface: from an inserted point or a vertex, straight lines on the disk."""
    V, F = disk
    P = _disk_points(V, F)
    solver = GeodesicSolver(V, F, method="exact", points=P)
    D = solver.distances(P)
    # libigl's exact geodesics are exact to about 1e-7 mm here, for a point inserted alone as well
    np.testing.assert_allclose(D, np.linalg.norm(V[None] - P[:, None], axis=2), rtol=0, atol=1e-6)
    np.testing.assert_allclose(solver.distances([5])[0], np.linalg.norm(V - V[5], axis=1), rtol=0, atol=1e-6)
    for i in range(3):  # and the same as inserting each point for its own call
        np.testing.assert_allclose(D[i], geodesic_distances(V, F, P[i], method="exact")[0], rtol=0, atol=1e-9)


def test_heat_potentials_move_little_when_more_points_are_inserted(disk):
    V, F = disk
    P = _disk_points(V, F)
    alone = geodesic_distances(V, F, P[0], method="heat")
    shared = GeodesicSolver(V, F, method="heat", points=P).distances(P[0])
    truth = np.linalg.norm(V - P[0], axis=1)
    assert not np.array_equal(alone, shared)  # two more vertices: a slightly different mesh
    assert np.abs(shared - alone).max() < 0.02 * truth.max()
    assert relative_errors(shared, truth[None])[0] <= TOLERANCE["heat"]


def test_a_point_not_given_at_construction_is_inserted_for_its_call(disk):
    V, F = disk
    P = _disk_points(V, F)
    solver = GeodesicSolver(V, F, method="exact", points=P[:2])
    other = P[2] + [1e-3, 0.0, 0.0]  # not one of the points given
    D = solver.distances(np.stack([P[0], other]))
    np.testing.assert_allclose(D, np.linalg.norm(V[None] - np.stack([P[0], other])[:, None], axis=2),
                               rtol=0, atol=1e-6)
    heat = GeodesicSolver(V, F, method="heat", points=P[:2])
    heat.distances(P[:2])
    heat.distances(other)
    assert heat.setups == 2


def test_points_at_construction_are_checked(small_sphere, disk):
    V, F = small_sphere
    with pytest.raises(LandmarkError, match=r"points\[1\] = .* lies 0\.5.* from the surface"):
        GeodesicSolver(V, F, points=[[0.0, 0.0, 1.0], [0.0, 0.0, 1.5]])
    with pytest.raises(ValueError, match=r"points must have shape \(k, 3\), got \(2, 2\)"):
        GeodesicSolver(V, F, points=np.zeros((2, 2)))
    V, F = disk
    on_vertex = GeodesicSolver(V, F, method="heat", points=V[[3, 7]])  # points on vertices add none
    assert len(on_vertex.V) == len(V)
    np.testing.assert_array_equal(on_vertex.distances(V[[3, 7]]), on_vertex.distances([3, 7]))


def test_inserted_points_in_another_component_are_unreachable():
    V, F, n = _two_spheres()
    P = np.array([[0.0, 0.0, 1.0], [5.0, 0.0, 1.0]])
    solver = GeodesicSolver(V, F, method="heat", points=P)
    with pytest.raises(UnreachableVerticesError, match=rf"{n} of {2 * n} vertices .* without source 0"):
        solver.distances(P[0])
    D = solver.distances(P, on_unreachable="inf")
    assert np.all(np.isinf(D[0, n:])) and np.all(np.isinf(D[1, :n])) and D.shape == (2, 2 * n)
    assert solver.setups == 2  # one factorization per component
