"""Tests of tprl.pairwise: the vectorized indexed matrix and the parallel pairwise matrices."""

from __future__ import annotations

import functools
import socket
import time

import numpy as np
import pytest

from tprl.descriptor import Descriptor, DescriptorConfig
from tprl.distances import METRICS, distance_matrix, hausdorff_icp
from tprl.errors import TprlError
from tprl.pairwise import (_indexed_pairs, _tiles, cross_indexed_matrix, cross_matrix, indexed_matrix,
                           pairwise_matrix, stack_descriptors)


def _rotation(rng):
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _descriptors(n, *, levels=5, lines=8, missing=0.1, seed=0):
    """Random smooth domes (K x M points) in random poses, with some points masked."""
    rng = np.random.default_rng(seed)
    r = np.arange(1, levels + 1)[:, None] * 10.0
    angles = 2 * np.pi * np.arange(lines) / lines
    out = []
    for _ in range(n):
        z = 40 - r ** 2 / 90 + rng.normal(scale=1.0, size=(levels, lines))
        points = np.stack(np.broadcast_arrays(r * np.cos(angles), r * np.sin(angles), z), axis=-1)
        R, t = _rotation(rng), rng.normal(scale=30.0, size=3)
        points = points @ R.T + t
        mask = rng.random((levels, lines)) >= missing
        points[~mask] = np.nan
        out.append(Descriptor(points, mask, np.linspace(1.0, 50.0, levels), angles, t, R.T, np.eye(3),
                              DescriptorConfig(levels=levels, lines=lines)))
    return out


@pytest.fixture(scope="module")
def small():
    return _descriptors(6, seed=3)


@pytest.fixture(scope="module")
def hausdorff_serial(small):
    return distance_matrix(small, "hausdorff").values


# ------------------------------------------------------------------ indexed_matrix

@pytest.mark.parametrize("block", [1, 7, 256])
def test_indexed_matrix_equals_the_loop(block):
    ds = _descriptors(30, levels=20, lines=36, seed=1)
    ds.append(Descriptor(ds[4].points @ _rotation(np.random.default_rng(9)).T + 100.0, ds[4].mask,
                         *(getattr(ds[4], f) for f in ("level_values", "angles", "center", "frame",
                                                       "reference_points", "config"))))
    expected = distance_matrix(ds, "indexed").values
    D = indexed_matrix(ds, block=block)
    assert D.shape == (31, 31)
    np.testing.assert_allclose(D, expected, rtol=0, atol=1e-9)
    assert np.array_equal(D, D.T) and not D.diagonal().any()
    assert D[4, 30] < 1e-9                      # a rigid motion of a descriptor is at distance 0


def test_indexed_pairs_by_rotation_agree_with_closed_form():
    ds = _descriptors(8, seed=2)
    X, W = stack_descriptors(ds)
    I, J = np.triu_indices(8, 1)
    np.testing.assert_allclose(_indexed_pairs(X, W, I, J, block=5), indexed_matrix(ds)[I, J], atol=1e-9)


def test_indexed_matrix_does_not_modify_descriptors():
    ds = _descriptors(4, seed=5)
    before = [d.points.copy() for d in ds]
    indexed_matrix(ds)
    for d, p in zip(ds, before):
        assert np.array_equal(d.points, p, equal_nan=True)


def test_indexed_matrix_too_few_common_points_names_the_pair():
    ds = _descriptors(4, seed=4, missing=0.0)
    sparse = ds[2].mask.copy()
    sparse[:] = False
    sparse[0, :2] = True
    points = np.where(sparse[..., None], ds[2].points, np.nan)
    ds[2] = Descriptor(points, sparse, *(getattr(ds[2], f) for f in ("level_values", "angles", "center", "frame",
                                                                     "reference_points", "config")))
    with pytest.raises(TprlError, match=r"at least 3 points.*got 2 for the pair \(0, 2\)"):
        indexed_matrix(ds)


def test_indexed_matrix_bad_input():
    with pytest.raises(ValueError, match="same"):
        indexed_matrix(_descriptors(2, levels=5) + _descriptors(1, levels=4))
    with pytest.raises(ValueError, match="block must be at least 1"):
        indexed_matrix(_descriptors(2), block=0)
    assert indexed_matrix([]).shape == (0, 0)
    assert indexed_matrix(_descriptors(1)).shape == (1, 1)


# ------------------------------------------------------------------ pairwise_matrix, local

def test_tiles_cover_each_upper_pair_once():
    for n, block in ((1, 4), (2, 1), (7, 4), (10, 64), (11, 9)):
        pairs = [(i, j) for (r0, r1), (c0, c1) in _tiles(n, block)
                 for i in range(r0, r1) for j in range(c0, c1) if i < j]
        assert sorted(pairs) == [(i, j) for i in range(n) for j in range(i + 1, n)]
        assert len(pairs) == len(set(pairs))


@pytest.mark.parametrize("jobs", [1, 2])
def test_pairwise_matrix_joblib_identical_to_serial(small, hausdorff_serial, jobs):
    done = []
    D = pairwise_matrix(small, "hausdorff", jobs=jobs, block=4, progress=done.append)
    assert np.array_equal(D, hausdorff_serial)
    assert sum(done) == 15 and len(done) > 1


def _points_metric(a, b):
    return hausdorff_icp(a, b, icp_points=10)


def test_pairwise_matrix_callable_on_point_arrays(small):
    clouds = [d.points_valid() for d in small[:4]]
    metric = functools.partial(hausdorff_icp, icp_points=10)
    expected = distance_matrix(clouds, metric).values
    assert np.array_equal(pairwise_matrix(clouds, metric, jobs=2, block=2), expected)
    assert np.array_equal(pairwise_matrix(clouds, _points_metric, jobs=1, block=2), expected)


def test_pairwise_matrix_metric_failure_names_the_pair(small):
    empty = Descriptor(np.full_like(small[0].points, np.nan), np.zeros_like(small[0].mask),
                       *(getattr(small[0], f) for f in ("level_values", "angles", "center", "frame",
                                                        "reference_points", "config")))
    with pytest.raises(TprlError, match=r"pair \(0, 1\).*no point"):
        pairwise_matrix([small[0], empty], "hausdorff")


def test_pairwise_matrix_bad_arguments(small):
    with pytest.raises(ValueError, match="jobs must be at least 1"):
        pairwise_matrix(small, "hausdorff", jobs=0)
    with pytest.raises(ValueError, match="either scheduler or dask_local"):
        pairwise_matrix(small, "hausdorff", scheduler="tcp://127.0.0.1:8786", dask_local=2)
    with pytest.raises(ValueError, match="unknown metric"):
        pairwise_matrix(small, "nope")
    with pytest.raises(ValueError, match="dask_local must be at least 1"):
        pairwise_matrix(small, "hausdorff", dask_local=0)
    with pytest.raises(TypeError, match="jobs must be an integer"):
        pairwise_matrix(small, "hausdorff", jobs=1.5)
    assert pairwise_matrix(small[:1], "hausdorff").shape == (1, 1)


# ------------------------------------------------------------------ pairwise_matrix, Dask

def test_pairwise_matrix_dask_local_identical_to_serial(small, hausdorff_serial):
    pytest.importorskip("distributed")
    done = []
    D = pairwise_matrix(small, "hausdorff", dask_local=2, block=4, progress=done.append)
    assert np.array_equal(D, hausdorff_serial)
    assert sum(done) == 15


def test_pairwise_matrix_on_a_running_scheduler(small, hausdorff_serial):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                                  host="127.0.0.1") as cluster:
        D = pairwise_matrix(small, "hausdorff_normalized", scheduler=cluster.scheduler_address, block=4)
    assert np.array_equal(D, distance_matrix(small, "hausdorff_normalized").values)


def test_unreachable_scheduler_fails_within_seconds(small):
    pytest.importorskip("distributed")
    with socket.socket() as s:                      # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    start = time.perf_counter()
    with pytest.raises(TprlError, match=f"cannot reach the Dask scheduler at {address} within 5 s"):
        pairwise_matrix(small, "hausdorff", scheduler=address)
    assert time.perf_counter() - start < 30  # 5 s timeout; generous for a loaded CI machine, far from a hang


# ------------------------------------------------------------------ gallery x probe (rectangular)

@pytest.mark.parametrize("block", [1, 4, 64])
def test_cross_matrix_is_the_block_of_the_square_matrix(small, hausdorff_serial, block):
    # ICP aligns the first item onto the second, so only pairs i < j are the square matrix's own values
    rows, cols = [0, 1], [2, 3, 5]
    D = cross_matrix([small[i] for i in rows], [small[j] for j in cols], "hausdorff", block=block)
    np.testing.assert_array_equal(D, hausdorff_serial[np.ix_(rows, cols)])
    D = cross_matrix(small[4:], small[:2], "hausdorff", block=block)
    np.testing.assert_array_equal(D, [[METRICS["hausdorff"](a, b) for b in small[:2]] for a in small[4:]])


def test_cross_matrix_with_two_jobs_is_identical(small, hausdorff_serial):
    D = cross_matrix(small[:2], small[2:], "hausdorff", jobs=2, block=4)
    np.testing.assert_array_equal(D, hausdorff_serial[:2, 2:])


def test_cross_matrix_takes_a_callable_and_an_empty_side(small):
    points = [np.random.default_rng(i).normal(size=(50, 3)) for i in range(3)]
    metric = functools.partial(hausdorff_icp, icp_points=20)
    D = cross_matrix(points[:1], points, metric)
    assert D.shape == (1, 3) and D[0, 0] < 1e-6 < D[0, 1]
    assert cross_matrix([], small, "hausdorff").shape == (0, len(small))


def test_cross_indexed_matrix_equals_the_square_one():
    ds = _descriptors(9, levels=6, lines=10, seed=4)
    full = indexed_matrix(ds)
    np.testing.assert_allclose(cross_indexed_matrix(ds[:3], ds[3:]), full[:3, 3:], rtol=1e-9, atol=1e-9)


def test_cross_matrix_bad_metric():
    with pytest.raises(ValueError, match="unknown metric"):
        cross_matrix([], [], "nope")


# ------------------------------------------------------------------ ICP backends

def test_pairwise_matrix_icp_backends_agree(small, hausdorff_serial):
    ds = _descriptors(12, levels=20, lines=36, seed=7)
    fast = pairwise_matrix(ds, "hausdorff", jobs=2, block=9, icp_backend="numba")
    reference = pairwise_matrix(ds, "hausdorff", jobs=2, block=9, icp_backend="open3d")
    np.testing.assert_allclose(fast, reference, rtol=1e-9, atol=0)
    assert np.array_equal(fast, distance_matrix(ds, "hausdorff").values)   # batched tiles: the pair alone
    D = cross_matrix(small[:2], small[2:], "hausdorff_normalized", block=4, icp_backend="open3d")
    np.testing.assert_allclose(D, cross_matrix(small[:2], small[2:], "hausdorff_normalized", icp_backend="numba"),
                               rtol=1e-9, atol=0)


def test_pairwise_matrix_unknown_icp_backend(small):
    with pytest.raises(ValueError, match="unknown ICP backend 'numpy'"):
        pairwise_matrix(small, "hausdorff", icp_backend="numpy")
    with pytest.raises(ValueError, match="unknown ICP backend"):
        cross_matrix(small, small, "hausdorff", icp_backend="o3d")
