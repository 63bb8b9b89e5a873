"""Distances between descriptors: Hausdorff against brute force, invariance, matrices."""

from __future__ import annotations

import numpy as np
import pytest

from tprl.descriptor import describe
from tprl.distances import (METRICS, descriptor_distance, distance_matrix, hausdorff_distance,
                            hausdorff_icp, icp_align, kabsch, load_distance_matrix)
from tprl.errors import TprlError
from tprl.mesh import FaceMesh


def _rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def test_hausdorff_equals_brute_force(rng):
    for _ in range(20):
        A = rng.normal(size=(int(rng.integers(1, 40)), 3))
        B = rng.normal(size=(int(rng.integers(1, 40)), 3)) + rng.normal(size=3)
        d = np.linalg.norm(A[:, None] - B[None], axis=2)
        assert hausdorff_distance(A, B) == pytest.approx(max(d.min(axis=1).max(), d.min(axis=0).max()))


def test_kabsch_recovers_a_rigid_motion(rng):
    P = rng.normal(size=(30, 3))
    R, t = _rotation(rng), rng.normal(size=3)
    R2, t2 = kabsch(P, P @ R.T + t)
    np.testing.assert_allclose(R2, R, atol=1e-10)
    np.testing.assert_allclose(t2, t, atol=1e-10)


def test_weighted_kabsch_ignores_the_pairs_of_weight_zero(rng):
    P = rng.normal(size=(30, 3))
    R, t = _rotation(rng), rng.normal(size=3)
    Q = P @ R.T + t
    Q[:5] += rng.normal(size=(5, 3)) * 10  # outliers
    weights = np.r_[np.zeros(5), rng.uniform(0.5, 2.0, 25)]
    R2, t2 = kabsch(P, Q, weights=weights)
    np.testing.assert_allclose(R2, R, atol=1e-10)
    np.testing.assert_allclose(t2, t, atol=1e-10)


def test_kabsch_of_a_batch_is_kabsch_of_each_pair(rng):
    P, Q = rng.normal(size=(4, 20, 3)), rng.normal(size=(4, 20, 3))
    weights = rng.uniform(0.1, 1.0, size=(4, 20))
    for w in (None, weights):
        R, t = kabsch(P, Q, weights=w)
        assert R.shape == (4, 3, 3) and t.shape == (4, 3)
        for b in range(4):
            Rb, tb = kabsch(P[b], Q[b], weights=None if w is None else w[b])
            np.testing.assert_allclose(R[b], Rb, atol=1e-12)
            np.testing.assert_allclose(t[b], tb, atol=1e-12)
            assert np.linalg.det(R[b]) == pytest.approx(1.0)


def test_hausdorff_distance_after_a_motion_is_that_of_the_moved_set(rng):
    A, B = rng.normal(size=(40, 3)), rng.normal(size=(30, 3))
    R, t = _rotation(rng), rng.normal(size=3)
    assert hausdorff_distance(A, B, motion=(R, t)) == pytest.approx(hausdorff_distance(A @ R.T + t, B), abs=1e-12)


def test_icp_undoes_a_small_motion(rng):
    A = rng.uniform(-50, 50, size=(500, 3)) * [1, 1, 0.3]
    angle = np.radians(3)
    R = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    B = A @ R.T + [1.0, -0.5, 0.3]
    assert hausdorff_distance(A, B) > 2.0
    assert hausdorff_icp(A, B) < 1e-4


@pytest.fixture(scope="module")
def dome_descriptors(dome_face):
    rng = np.random.default_rng(5)
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    R = q * np.sign(np.diag(r))
    R = R if np.linalg.det(R) > 0 else -R
    t = rng.normal(size=3) * 80
    moved = FaceMesh(dome_face.V @ R.T + t, dome_face.F, {k: v @ R.T + t for k, v in dome_face.landmarks.items()})
    V = dome_face.V.copy()
    V[:, 2] += 3.0 * np.exp(-((V[:, 0] - 15) ** 2 + (V[:, 1] + 25) ** 2) / 200.0)  # a bump: another "face"
    other = FaceMesh(V, dome_face.F, dome_face.landmarks)
    return describe(dome_face), describe(moved), describe(other)


@pytest.mark.parametrize("metric", ["hausdorff", "hausdorff_normalized", "indexed"])
def test_identical_and_moved_descriptors_are_at_zero(dome_descriptors, metric):
    a, moved, other = dome_descriptors
    assert descriptor_distance(a, a, metric) < 1e-9
    assert descriptor_distance(a, moved, metric) < 1e-5
    assert descriptor_distance(a, other, metric) > 100 * max(descriptor_distance(a, moved, metric), 1e-9)


def test_normalized_hausdorff_is_in_the_unit_interval(dome_descriptors):
    a, _, other = dome_descriptors
    h = descriptor_distance(a, other, "hausdorff")
    n = descriptor_distance(a, other, "hausdorff_normalized")
    assert 0 < n < 1 and n < h


def test_matrix_is_symmetric_and_saved(dome_descriptors, tmp_path):
    items = list(dome_descriptors)
    M = distance_matrix(items, "indexed", labels=["a", "moved", "other"])
    np.testing.assert_array_equal(M.values, M.values.T)
    assert np.all(np.diag(M.values) == 0)
    M.save_npz(tmp_path / "m.npz")
    M.save_csv(tmp_path / "m.csv")
    back = load_distance_matrix(tmp_path / "m.npz")
    np.testing.assert_array_equal(back.values, M.values)
    assert back.labels == ("a", "moved", "other") and back.metric == "indexed"
    rows = (tmp_path / "m.csv").read_text().splitlines()
    assert rows[0] == ",a,moved,other" and rows[3].startswith("other,")
    assert float(rows[3].split(",")[1]) == pytest.approx(M.values[2, 0], rel=1e-8)


def test_bad_metric_and_mismatched_shapes(dome_descriptors, dome_face):
    a = dome_descriptors[0]
    with pytest.raises(ValueError, match="unknown metric 'cosine'"):
        descriptor_distance(a, a, "cosine")
    small = describe(dome_face, levels=5, lines=8)
    with pytest.raises(ValueError, match=r"same \(K, M\)"):
        descriptor_distance(a, small, "indexed")
    with pytest.raises(ValueError, match="2 labels for 3 items"):
        distance_matrix(list(dome_descriptors), "indexed", labels=["a", "b"])



def test_load_refuses_other_npz(tmp_path):
    np.savez(tmp_path / "bad.npz", x=np.zeros(2))
    with pytest.raises(TprlError, match="not a tprl distance matrix"):
        load_distance_matrix(tmp_path / "bad.npz")


# ------------------------------------------------------------------ the two ICP backends

def _overlapping_clouds(rng, n=400):
    """A wavy sheet and a moved, noisy, partly cut copy of it: ICP with outliers beyond max distance."""
    xy = rng.uniform(-50, 50, size=(n, 2))
    A = np.column_stack([xy, 8 * np.sin(xy[:, 0] / 15) * np.cos(xy[:, 1] / 20)])
    angle = np.radians(rng.uniform(2, 6))
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    B = A[A[:, 0] > -30] @ R.T + rng.normal(scale=2.0, size=3) + rng.normal(scale=0.3, size=(int((A[:, 0] > -30).sum()), 3))
    return A, B


def test_icp_backends_agree_on_random_sets(rng):
    for max_distance, max_iterations in ((20.0, 50), (2.0, 50), (20.0, 3)):
        for _ in range(4):
            A, B = _overlapping_clouds(rng)
            R1, t1 = icp_align(A, B, max_distance=max_distance, max_iterations=max_iterations, backend="open3d")
            R2, t2 = icp_align(A, B, max_distance=max_distance, max_iterations=max_iterations, backend="numba")
            assert np.abs(R1 - np.eye(3)).max() > 1e-3           # ICP did move the source
            np.testing.assert_allclose(R2, R1, rtol=0, atol=1e-9)
            np.testing.assert_allclose(t2, t1, rtol=0, atol=1e-8)
            for normalized in (False, True):
                h1 = hausdorff_icp(A, B, normalized=normalized, max_distance=max_distance, icp_backend="open3d")
                h2 = hausdorff_icp(A, B, normalized=normalized, max_distance=max_distance, icp_backend="numba")
                assert h2 == pytest.approx(h1, rel=1e-9)


def test_icp_without_correspondences_does_not_move():
    A = np.random.default_rng(1).normal(size=(50, 3))
    for backend in ("open3d", "numba"):
        R, t = icp_align(A, A + 100.0, max_distance=5.0, backend=backend)
        np.testing.assert_array_equal(R, np.eye(3))
        np.testing.assert_array_equal(t, np.zeros(3))


def test_icp_stops_after_max_iterations():
    A, B = _overlapping_clouds(np.random.default_rng(2))
    assert np.array_equal(icp_align(A, B, max_iterations=0, backend="numba")[0], np.eye(3))
    one = icp_align(A, B, max_iterations=1, backend="numba")
    np.testing.assert_allclose(one[0], icp_align(A, B, max_iterations=1, backend="open3d")[0], atol=1e-12)
    assert not np.allclose(one[0], icp_align(A, B, backend="numba")[0], atol=1e-6)


def test_compiled_kd_search_is_exact(rng):
    from tprl.distances import _Cloud, _Forest

    clouds = [_Cloud.of(rng.normal(size=(n, 3)) * [30, 30, 5]) for n in (5, 300, 1000)]
    forest = _Forest.of(clouds)
    X = rng.normal(size=(200, 3)) * 40
    for tree, cloud in enumerate(clouds):
        index, d2 = forest.search(X, np.full(len(X), tree), 8)
        brute = ((X[:, None, :] - cloud.points[None]) ** 2).sum(axis=2)
        k = min(8, len(cloud.points))
        np.testing.assert_allclose(d2[:, :k], np.sort(brute, axis=1)[:, :k], rtol=1e-12)
        assert np.all(index[:, :k] - forest.point_starts[tree] == np.argsort(brute, axis=1, kind="stable")[:, :k])
        assert np.all(index[:, k:] == -1) and np.all(np.isinf(d2[:, k:]))


def test_compiled_largest_nearest_distance_is_exact(rng):
    from tprl.distances import _Cloud, _largest_nearest_d2

    clouds = [_Cloud.of(rng.normal(size=(n, 3)) * [30, 30, 5]) for n in (1, 300, 1000, 300)]
    queries = [rng.normal(size=(n, 3)) * 40 for n in (50, 1, 400, 200)]
    brute = [((X[:, None, :] - c.points[None]) ** 2).sum(axis=2).min(axis=1).max() for X, c in zip(queries, clouds)]
    np.testing.assert_allclose(_largest_nearest_d2(queries, clouds), brute, rtol=1e-12, atol=0)


def test_unknown_icp_backend():
    A = np.zeros((3, 3))
    with pytest.raises(ValueError, match="unknown ICP backend 'scipy'"):
        icp_align(A, A, backend="scipy")
    with pytest.raises(ValueError, match="unknown ICP backend"):
        hausdorff_icp(A, A, icp_backend="numpy")


def _face_descriptors(config):
    from tprl.preprocess import preprocess
    from tprl.study import load_source

    faces = load_source(config)
    return [describe(preprocess(faces[i].mesh, target_vertices=3000).mesh) for i in range(len(faces))]


def _assert_backends_agree(descriptors):
    """Every ordered pair: the two backends' distances equal to 1e-9 (measured: about 1e-13)."""
    for metric in ("hausdorff", "hausdorff_normalized"):
        for a in descriptors:
            for b in descriptors:
                if a is b:
                    continue
                d1 = METRICS[metric](a, b, icp_backend="open3d")
                d2 = METRICS[metric](a, b, icp_backend="numba")
                assert d2 == pytest.approx(d1, rel=1e-9), (metric, d1, d2)


def test_icp_backends_agree_on_built_in_faces():
    from tprl.study import StudyConfig

    _assert_backends_agree(_face_descriptors(StudyConfig(subjects=2, expressions=("NE", "SU"))))


@pytest.mark.sfm
def test_icp_backends_agree_on_surrey_faces(sfm_dir):
    from tprl.study import StudyConfig

    _assert_backends_agree(_face_descriptors(StudyConfig(source="sfm", data_dir=str(sfm_dir), subjects=2,
                                                         expressions=("NE", "HA"))))


def test_without_numba_the_default_icp_is_open3d(monkeypatch):
    import tprl.distances as distances

    A, B = _overlapping_clouds(np.random.default_rng(3))
    assert distances.default_icp_backend() == "numba"
    monkeypatch.setattr(distances, "_numba_installed", lambda: False)
    assert distances.default_icp_backend() == "open3d"
    assert hausdorff_icp(A, B) == hausdorff_icp(A, B, icp_backend="open3d")


@pytest.fixture(scope="module")
def face_surfaces():
    """Built-in face meshes' vertices, two subjects x two expressions (8,428 each), and one of 1,500."""
    from tprl.study import StudyConfig, load_source

    faces = load_source(StudyConfig(subjects=2, expressions=("NE", "HA")))
    surfaces = [f.mesh.V.astype(np.float64) for f in faces]
    return surfaces + [surfaces[0][::5][:1500] + [0.5, -0.3, 0.2]]


def test_strided_icp_matches_icp_on_the_subsets_then_hausdorff_on_all(face_surfaces):
    from tprl.distances import _Cloud, _cloud_distances, _strided

    n = 2000
    pairs = [(0, 1), (1, 2), (3, 0), (2, 3), (4, 1), (0, 4)]
    for normalized in (False, True):
        expected = []
        for i, j in pairs:
            A, B = face_surfaces[i], face_surfaces[j]
            R, t = icp_align(_strided(A, n), _strided(B, n), backend="numba")
            h = hausdorff_distance(A, B, motion=(R, t))
            both = np.concatenate([A @ R.T + t, B])
            expected.append(h / np.linalg.norm(both.max(axis=0) - both.min(axis=0)) if normalized else h)
        alone = [hausdorff_icp(face_surfaces[i], face_surfaces[j], icp_points=n, normalized=normalized)
                 for i, j in pairs]
        clouds = [_Cloud.of(s) for s in face_surfaces]
        batched = _cloud_distances([clouds[i] for i, _ in pairs], [clouds[j] for _, j in pairs],
                                   normalized=normalized, icp_points=n, icp_backend="numba")
        np.testing.assert_allclose(alone, expected, rtol=1e-9, atol=0)
        np.testing.assert_allclose(batched, expected, rtol=1e-9, atol=0)
    # the ICP did run on subsets: on every point it finds other motions
    whole = hausdorff_icp(face_surfaces[0], face_surfaces[1])
    assert abs(whole - hausdorff_icp(face_surfaces[0], face_surfaces[1], icp_points=n)) > 1e-6 * whole


def test_hausdorff_icp_sees_an_array_changed_in_place(face_surfaces):
    A, B = face_surfaces[0].copy(), face_surfaces[2]
    before = hausdorff_icp(A, B, icp_points=2000)
    A[:100] += 15.0                        # the same object, other values: its old KD-trees no longer serve
    assert hausdorff_icp(A, B, icp_points=2000) == hausdorff_icp(A.copy(), B, icp_points=2000) != before
