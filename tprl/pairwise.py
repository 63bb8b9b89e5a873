"""Pairwise distance matrices at database scale: in blocks, in parallel, on Dask.

Two ways to fill an (n, n) matrix faster than the pair-by-pair loop of
:func:`tprl.distances.distance_matrix`:

:func:`indexed_matrix`
    The ``indexed`` metric (Kabsch over the (k, j) points present in both
    descriptors, then the RMS distance) for all pairs at once in numpy.  The
    sums that Kabsch needs (counts, centroids, the 3 x 3 cross-covariances,
    the squared norms) are matrix products over the stacked points, computed
    for a block of rows at a time; the optimal rotation's contribution to the
    residual is the sum of the singular values of the cross-covariance, with
    the reflection fixed by the sign of its determinant, so the RMS follows
    in closed form.  Pairs whose residual is too small for the closed form to
    be accurate (near-identical descriptors) are recomputed by applying the
    rotation, still vectorized over pairs.
:func:`pairwise_matrix`
    Any metric (the ICP ones above all), the upper-triangle pairs split into
    tiles that run in parallel: joblib processes on this machine, or a Dask
    distributed cluster (an existing scheduler, or a local cluster started for
    the call).  Each pair is computed by the same function on the same two
    items as in the serial loop, so the matrix is identical to it.

Dask is optional (``pip install 'tprl[dask]'``) and imported only when used.
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from typing import Callable, Sequence

import numpy as np

from .distances import METRICS, PREPARED_METRICS, kabsch, open3d_threads, resolve_icp_backend
from .errors import ConfigError, ConfigTypeError, TprlError

__all__ = [
    "SCHEDULER_TIMEOUT",
    "cross_indexed_matrix",
    "cross_matrix",
    "indexed_matrix",
    "local_dask_cluster",
    "pairwise_matrix",
]

log = logging.getLogger(__name__)

#: Seconds to wait for a Dask scheduler to answer before giving up.
SCHEDULER_TIMEOUT = 5.0

#: Pairs whose closed-form residual is below this fraction of the total spread
#: of the two point sets are recomputed by applying the rotation (cancellation).
_REFINE_FRACTION = 1e-6


# --------------------------------------------------------------------------- indexed, vectorized

def indexed_matrix(descriptors: Sequence, *, block: int = 256) -> np.ndarray:
    """All pairwise ``indexed`` distances (Kabsch alignment, then RMS), vectorized.

    The same definition as the ``indexed`` metric of :mod:`tprl.distances`:
    for descriptors ``a`` and ``b``, the points ``(k, j)`` present in both are
    aligned by the least-squares rigid motion (Kabsch, proper rotation) and
    the RMS of the remaining distances is returned.

    Parameters
    ----------
    descriptors : sequence of Descriptor
        n descriptors with the same ``(K, M)``.
    block : int
        Rows of the matrix computed together; memory grows as
        ``block * n * 20 * 8`` bytes (about 100 MB for 256 rows of 2,500).

    Returns
    -------
    D : (n, n) float64
        Symmetric, zero on the diagonal.  Equal to
        ``distance_matrix(descriptors, "indexed").values`` up to rounding
        (about 1e-12 mm).

    Raises
    ------
    ValueError
        ``block < 1``, or descriptors of different shapes.
    TprlError
        A pair with fewer than 3 points present in both (the pair is named),
        or non-finite points.

    Examples
    --------
    >>> from tprl.descriptor import Descriptor, DescriptorConfig
    >>> rng = np.random.default_rng(0)
    >>> P = rng.normal(size=(2, 4, 3))
    >>> def d(points):
    ...     return Descriptor(points, np.ones((2, 4), bool), np.arange(1.0, 3.0), np.zeros(4),
    ...                       np.zeros(3), np.eye(3), np.eye(3), DescriptorConfig(levels=2, lines=4))
    >>> float(indexed_matrix([d(P), d(P + 5.0)])[0, 1]) < 1e-9
    True
    """
    block = _check_positive_int("block", block)
    X, W = stack_descriptors(descriptors)
    return _indexed_matrix(X, W, block)


def cross_indexed_matrix(rows: Sequence, cols: Sequence, *, block: int = 256) -> np.ndarray:
    """The ``indexed`` distance of every descriptor of ``rows`` to every one of ``cols``, vectorized.

    The rectangular counterpart of :func:`indexed_matrix` (a gallery against
    probes): the same definition, computed by applying each pair's Kabsch
    rotation, ``block`` pairs at a time.

    Returns
    -------
    D : (len(rows), len(cols)) float64

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> rng = np.random.default_rng(0)
    >>> P = rng.normal(size=(2, 3, 3))
    >>> d = lambda points: SimpleNamespace(points=points, mask=np.ones(points.shape[:2], bool))
    >>> D = cross_indexed_matrix([d(P)], [d(P), d(P + 5.0)])
    >>> bool(np.allclose(D, 0.0, atol=1e-9))
    True
    """
    block = _check_positive_int("block", block)
    rows, cols = list(rows), list(cols)
    X, W = stack_descriptors(rows + cols)
    n_rows, n_cols = len(rows), len(cols)
    if n_rows == 0 or n_cols == 0:
        return np.zeros((n_rows, n_cols))
    I, J = np.meshgrid(np.arange(n_rows), n_rows + np.arange(n_cols), indexing="ij")
    D = _indexed_pairs(X, W, I.ravel(), J.ravel(), block=block).reshape(n_rows, n_cols)
    if not np.isfinite(D).all():
        raise TprlError("the indexed distance matrix has non-finite values")
    return D


def stack_descriptors(descriptors):
    """Points (n, P, 3), zero where missing and centred per descriptor, and masks (n, P) float64."""
    descriptors = list(descriptors)
    n = len(descriptors)
    if n == 0:
        return np.zeros((0, 0, 3)), np.zeros((0, 0))
    shape = descriptors[0].mask.shape
    for i, d in enumerate(descriptors):
        if d.mask.shape != shape:
            raise TprlError(f"indexed distance needs descriptors of the same (K, M): "
                            f"descriptor 0 has {shape}, descriptor {i} has {d.mask.shape}")
    P = int(np.prod(shape))
    X = np.zeros((n, P, 3))
    W = np.zeros((n, P))
    for i, d in enumerate(descriptors):
        m = np.asarray(d.mask, dtype=bool).reshape(P)
        pts = np.asarray(d.points, dtype=np.float64).reshape(P, 3)
        if not np.isfinite(pts[m]).all():
            raise TprlError(f"descriptor {i} has non-finite points where its mask is True")
        X[i, m] = pts[m]
        if m.any():
            # Kabsch + RMS is invariant to translating either set: centring each
            # descriptor on its own points keeps the sums below small (less cancellation).
            X[i, m] -= X[i, m].mean(axis=0)
        W[i] = m
    return X, W


def _indexed_matrix(X, W, block):
    n = len(X)
    D = np.zeros((n, n))
    if n < 2:
        return D
    A = [np.ascontiguousarray(X[:, :, k]) for k in range(3)]   # (n, P) each, zero where missing
    N2 = np.einsum("npk,npk->np", X, X)                         # squared norms, zero where missing
    for r0 in range(0, n - 1, block):
        r1 = min(n, r0 + block)
        rows, cols = slice(r0, r1), slice(r0, n)
        cnt = W[rows] @ W[cols].T                               # (b, c) common points
        sx = np.stack([A[k][rows] @ W[cols].T for k in range(3)], axis=-1)   # (b, c, 3)
        sy = np.stack([W[rows] @ A[k][cols].T for k in range(3)], axis=-1)
        sxx = N2[rows] @ W[cols].T
        syy = W[rows] @ N2[cols].T
        H = np.empty(cnt.shape + (3, 3))
        for k in range(3):
            for l in range(3):
                H[..., k, l] = A[k][rows] @ A[l][cols].T
        # keep the upper triangle (i < j) of this row block only
        i_loc, j_loc = np.nonzero(np.arange(r0, n)[None, :] > np.arange(r0, r1)[:, None])
        cnt, sx, sy, sxx, syy, H = (v[i_loc, j_loc] for v in (cnt, sx, sy, sxx, syy, H))
        I, J = i_loc + r0, j_loc + r0
        few = cnt < 2.5
        if few.any():
            b = int(np.flatnonzero(few)[0])
            raise TprlError(f"indexed distance needs at least 3 points present in both descriptors, "
                            f"got {int(round(cnt[b]))} for the pair ({I[b]}, {J[b]})")
        cx, cy = sx / cnt[:, None], sy / cnt[:, None]
        H -= cnt[:, None, None] * cx[:, :, None] * cy[:, None, :]
        spread = (sxx - cnt * np.sum(cx * cx, axis=1)) + (syy - cnt * np.sum(cy * cy, axis=1))
        s = np.linalg.svd(H, compute_uv=False)                  # (p, 3), descending
        # det(V U^T) has the sign of det(H) (when H is singular, s[:, 2] = 0 and it does not matter)
        sign = np.where(np.linalg.det(H) < 0, -1.0, 1.0)
        trace = s[:, 0] + s[:, 1] + sign * s[:, 2]              # max over rotations of tr(R H)
        residual = spread - 2.0 * trace
        values = np.sqrt(np.maximum(residual, 0.0) / cnt)
        refine = np.flatnonzero(residual <= _REFINE_FRACTION * spread)
        if len(refine):
            values[refine] = _indexed_pairs(X, W, I[refine], J[refine], block=block)
        D[I, J] = values
        D[J, I] = values
    if not np.isfinite(D).all():
        raise TprlError("the indexed distance matrix has non-finite values")
    return D


def _indexed_pairs(X, W, I, J, *, block=256):
    """Indexed distances of the pairs (I[p], J[p]), by applying the Kabsch rotation (vectorized)."""
    out = np.empty(len(I))
    for s0 in range(0, len(I), block):
        i, j = I[s0:s0 + block], J[s0:s0 + block]
        w = W[i] * W[j]                                          # (b, P)
        cnt = w.sum(axis=1)
        few = cnt < 2.5
        if few.any():
            b = int(np.flatnonzero(few)[0])
            raise TprlError(f"indexed distance needs at least 3 points present in both descriptors, "
                            f"got {int(round(cnt[b]))} for the pair ({i[b]}, {j[b]})")
        P, Q = X[i], X[j]                                        # (b, P, 3)
        R, t = kabsch(P, Q, weights=w)                           # (b, 3, 3), (b, 3)
        diff = np.einsum("bkl,bpl->bpk", R, P) + t[:, None, :] - Q
        out[s0:s0 + block] = np.sqrt(np.einsum("bp,bpk,bpk->b", w, diff, diff) / cnt)
    return out


# --------------------------------------------------------------------------- any metric, in parallel

def pairwise_matrix(items: Sequence, metric: str | Callable = "hausdorff", *, jobs: int = 1, block: int = 64,
                    scheduler: str | None = None, dask_local: int | None = None,
                    progress: Callable | None = None, icp_backend: str | None = None, pairs=None) -> np.ndarray:
    """All pairwise distances between ``items``, computed in parallel tiles of pairs.

    Parameters
    ----------
    items : sequence
        Descriptors (for a named metric), or whatever ``metric`` takes (e.g.
        (n, 3) point arrays for the whole-surface baseline).  They must pickle.
    metric : str or callable (a, b) -> float
        A name from :data:`tprl.distances.METRICS`, or a picklable function
        (a top-level function or a :func:`functools.partial` of one).
    jobs : int
        Processes on this machine (joblib, loky backend); 1 runs in this
        process.  Ignored when Dask is used.
    block : int
        About this many pairs per task: tiles of ``ceil(sqrt(block))`` rows by
        as many columns of the upper triangle, so that a task needs only
        ``2 sqrt(block)`` items.
    scheduler : str, optional
        The address of a running Dask distributed scheduler, e.g.
        ``"tcp://127.0.0.1:8786"``.  Items are scattered to it once.
    dask_local : int, optional
        Start a local Dask cluster of this many worker processes (one thread
        each, no dashboard) for this call.
    progress : callable, optional
        Called with the number of pairs done after each tile.
    icp_backend : {"numba", "open3d"}, optional
        The ICP of the ``hausdorff`` metrics (:func:`tprl.distances.icp_align`;
        default tprl's when numba is installed).  With tprl's, the pairs of a
        tile are aligned together.  Not used by the other metrics (a callable
        chooses its own).
    pairs : (I, J) int arrays, optional
        Compute only these pairs (each with ``I[p] < J[p]``) and leave the
        others zero: the pairs a cache lacks (:meth:`tprl.cache.Cache.pair_values`).
        The tiles are the same; those without such a pair are skipped.

    Returns
    -------
    D : (n, n) float64
        Symmetric, zero on the diagonal; each pair ``i < j`` is
        ``metric(items[i], items[j])`` exactly as in
        :func:`tprl.distances.distance_matrix`, whatever the parallelism
        (and whichever other pairs are computed with it).

    Raises
    ------
    ValueError
        An unknown metric name or ICP backend, ``jobs < 1``, ``block < 1``,
        ``dask_local < 1``, or both ``scheduler`` and ``dask_local``.
    ImportError
        ``scheduler`` or ``dask_local`` without Dask installed.
    TprlError
        The scheduler does not answer within :data:`SCHEDULER_TIMEOUT` seconds,
        the metric fails on a pair (the pair is named), or a value is not finite.
    """
    name = _metric_name(metric)
    jobs = _check_positive_int("jobs", jobs)
    block = _check_positive_int("block", block)
    dask_local = _check_dask(scheduler, dask_local)
    icp_backend = resolve_icp_backend(icp_backend)  # named here: workers cap open3d's threads for it

    items = list(items)
    n = len(items)
    D = np.zeros((n, n))
    wanted = _wanted(pairs, D.shape, upper=True)
    _fill(D, items, items, (metric, icp_backend), _tiles(n, block), jobs, scheduler, dask_local, progress,
          upper=True, wanted=wanted)
    if not np.isfinite(D).all():
        raise TprlError(f"the {name} distance matrix has non-finite values")
    return D


def cross_matrix(rows: Sequence, cols: Sequence, metric: str | Callable = "hausdorff", *, jobs: int = 1,
                 block: int = 64, scheduler: str | None = None, dask_local: int | None = None,
                 progress: Callable | None = None, icp_backend: str | None = None, pairs=None) -> np.ndarray:
    """The distance of every item of ``rows`` to every item of ``cols`` (a gallery against probes).

    The rectangular counterpart of :func:`pairwise_matrix`, with the same
    parameters, tiles, parallelism and guarantees: each entry ``(i, j)`` is
    ``metric(rows[i], cols[j])``, whatever the parallelism; ``pairs`` (any
    (row, column) pairs) limits it to those.  An identification
    protocol needs only these distances, ``len(cols) / len(rows)`` times fewer
    than every pair of the whole set when the gallery holds one scan a subject.

    Returns
    -------
    D : (len(rows), len(cols)) float64

    Raises
    ------
    ValueError, TypeError, ImportError, TprlError
        As :func:`pairwise_matrix`.
    """
    name = _metric_name(metric)
    jobs, block = _check_positive_int("jobs", jobs), _check_positive_int("block", block)
    dask_local = _check_dask(scheduler, dask_local)
    icp_backend = resolve_icp_backend(icp_backend)  # named here: workers cap open3d's threads for it
    rows, cols = list(rows), list(cols)
    D = np.zeros((len(rows), len(cols)))
    _fill(D, rows, cols, (metric, icp_backend), _rectangle_tiles(len(rows), len(cols), block), jobs, scheduler,
          dask_local, progress, upper=False, wanted=_wanted(pairs, D.shape, upper=False))
    if not np.isfinite(D).all():
        raise TprlError(f"the {name} distance matrix has non-finite values")
    return D


def _metric_name(metric) -> str:
    if isinstance(metric, str):
        if metric not in METRICS:
            raise ConfigError(f"unknown metric {metric!r}; choose from {', '.join(METRICS)}")
        return metric
    if callable(metric):
        return getattr(metric, "__name__", "custom")
    raise TypeError(f"metric must be a name or a callable, got {type(metric).__name__}")


def _check_dask(scheduler, dask_local):
    if scheduler is not None and dask_local is not None:
        raise ConfigError(f"give either scheduler or dask_local, not both (got {scheduler!r} and {dask_local!r})")
    if scheduler is not None and not isinstance(scheduler, str):
        raise ConfigTypeError(f"scheduler must be an address string, got {type(scheduler).__name__}")
    return None if dask_local is None else _check_positive_int("dask_local", dask_local)


def _wanted(pairs, shape, *, upper):
    """The (rows, cols) bool mask of ``pairs`` (None: every pair), checked against the matrix."""
    if pairs is None:
        return None
    I, J = (np.asarray(a) for a in pairs)
    if I.ndim != 1 or I.shape != J.shape or (I.size and not (np.issubdtype(I.dtype, np.integer)
                                                             and np.issubdtype(J.dtype, np.integer))):
        raise ValueError(f"pairs must be two integer arrays of the same length, got shapes {I.shape} and {J.shape}")
    if I.size and (I.min() < 0 or J.min() < 0 or I.max() >= shape[0] or J.max() >= shape[1]):
        raise ValueError(f"pairs must index a {shape[0]} x {shape[1]} matrix")
    if upper and (I >= J).any():
        raise ValueError("pairs of a square matrix must have I < J (its upper triangle)")
    wanted = np.zeros(shape, dtype=bool)
    wanted[I, J] = True
    return wanted


def _fill(D, row_items, col_items, metric, tiles, jobs, scheduler, dask_local, progress, *, upper, wanted=None):
    """Compute ``tiles`` of ``metric`` (a metric and the ICP backend) over ``row_items`` x ``col_items`` into ``D``.

    Mirrored when ``upper``.

    ``wanted`` (D's shape, bool): only those pairs; the tiles holding none are skipped.
    """
    start = time.perf_counter()
    if wanted is not None:
        tiles = [((r0, r1), (c0, c1), wanted[r0:r1, c0:c1]) for (r0, r1), (c0, c1) in tiles
                 if wanted[r0:r1, c0:c1].any()]
    else:
        tiles = [(rows, cols, None) for rows, cols in tiles]
    if not tiles:
        pass
    elif scheduler is not None or dask_local is not None:
        for (rows, cols, mask), values in _run_dask(row_items, col_items, metric, tiles, scheduler, dask_local,
                                                    upper):
            _store(D, rows, cols, values, progress, upper, mask)
    elif jobs == 1 or len(tiles) == 1:
        for rows, cols, mask in tiles:
            values = _tile(metric, rows, cols, row_items[rows[0]:rows[1]], col_items[cols[0]:cols[1]], upper=upper,
                           wanted=mask)
            _store(D, rows, cols, values, progress, upper, mask)
    else:
        for (rows, cols, mask), values in _run_joblib(row_items, col_items, metric, tiles, jobs, upper):
            _store(D, rows, cols, values, progress, upper, mask)
    log.debug("%s matrix %s: %d tiles in %.2f s", _metric_name(metric[0]), D.shape, len(tiles),
              time.perf_counter() - start)


def _rectangle_tiles(n_rows, n_cols, block):
    """Tiles ((r0, r1), (c0, c1)) covering every (i, j) of an n_rows x n_cols rectangle, row-major."""
    side = math.isqrt(block - 1) + 1
    return [((r0, min(n_rows, r0 + side)), (c0, min(n_cols, c0 + side)))
            for r0 in range(0, n_rows, side) for c0 in range(0, n_cols, side)]


def _tiles(n, block):
    """Tiles ((r0, r1), (c0, c1)) covering the pairs i < j, row-major."""
    side = math.isqrt(block - 1) + 1         # ceil(sqrt(block))
    tiles = []
    for r0 in range(0, n - 1, side):
        for c0 in range(r0, n, side):
            rows, cols = (r0, min(n, r0 + side)), (c0, min(n, c0 + side))
            if cols[1] - 1 > rows[0]:        # at least one pair with i < j
                tiles.append((rows, cols))
    return tiles


def _tile_pairs(rows, cols, upper=True, wanted=None):
    return [(i, j) for i in range(*rows) for j in range(*cols)
            if (i < j or not upper) and (wanted is None or wanted[i - rows[0], j - cols[0]])]


def _tile(metric, rows, cols, row_items, col_items, threads=None, upper=True, wanted=None):
    """The distances of the pairs of one tile, in row-major order (runs on a worker).

    ``metric`` is a metric and the ICP backend; ``upper``: only the pairs
    i < j (a square matrix's upper triangle), else every pair; ``wanted``
    (the tile's shape, bool): only those pairs.

    A metric of :data:`~tprl.distances.PREPARED_METRICS` prepares each item
    of the tile once (its points in its frame), not once per pair, and
    compares all the tile's pairs in one call.  ``threads`` caps open3d's
    threads (1 in a worker process: one per core).
    """
    metric, icp_backend = metric
    pairs = _tile_pairs(rows, cols, upper, wanted)
    if isinstance(metric, str) and metric in PREPARED_METRICS:
        prepare, compare_pairs = PREPARED_METRICS[metric]
        # in a square matrix row k and column k are the same item: prepare it once
        row_prepared = {}
        col_prepared = row_prepared if upper else {}

        def item(k, items, first, prepared):
            if k not in prepared:
                prepared[k] = prepare(items[k - first])
            return prepared[k]

        left, right = [], []
        for i, j in pairs:
            try:
                left.append(item(i, row_items, rows[0], row_prepared))
                right.append(item(j, col_items, cols[0], col_prepared))
            except TprlError as exc:
                raise TprlError(f"pair ({i}, {j}): {exc}") from exc
        with open3d_threads(threads if icp_backend == "open3d" else None):
            return np.asarray(compare_pairs(left, right, icp_backend=icp_backend), dtype=np.float64)

    metric_fn = METRICS[metric] if isinstance(metric, str) else metric
    values = np.empty(len(pairs))
    with open3d_threads(threads):
        for p, (i, j) in enumerate(pairs):
            try:
                values[p] = metric_fn(row_items[i - rows[0]], col_items[j - cols[0]])
            except TprlError as exc:
                raise TprlError(f"pair ({i}, {j}): {exc}") from exc
    return values


def _store(D, rows, cols, values, progress, upper=True, wanted=None):
    pairs = _tile_pairs(rows, cols, upper, wanted)
    if len(pairs):
        I, J = np.array(pairs).T
        D[I, J] = values
        if upper:
            D[J, I] = values
    if progress is not None:
        progress(len(pairs))


def _run_joblib(row_items, col_items, metric, tiles, jobs, upper):
    from joblib import Parallel, delayed

    # Each task gets only the items of its tile (2 sqrt(block) of them); numpy
    # arrays above joblib's threshold are memory-mapped rather than copied.
    tasks = (delayed(_tile)(metric, rows, cols, row_items[rows[0]:rows[1]], col_items[cols[0]:cols[1]],
                            threads=1, upper=upper, wanted=mask)
             for rows, cols, mask in tiles)
    results = Parallel(n_jobs=jobs, backend="loky", return_as="generator")(tasks)
    yield from zip(tiles, results)


def _import_distributed():
    try:
        import distributed
    except ImportError as exc:
        raise ImportError("running pairwise distances on Dask needs dask.distributed: "
                          "pip install 'tprl[dask]'") from exc
    return distributed


def _connect(distributed, address, timeout=SCHEDULER_TIMEOUT):
    """A Client of the scheduler at ``address``, or a TprlError within about ``timeout`` seconds."""
    try:
        return distributed.Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise TprlError(f"cannot reach the Dask scheduler at {address} within {timeout:g} s: {exc}") from exc


@contextlib.contextmanager
def local_dask_cluster(n_workers: int):
    """A Dask ``LocalCluster`` of ``n_workers`` processes (one thread each, no dashboard) for a block of work.

    Yields its scheduler address, to pass as ``scheduler=`` to :func:`pairwise_matrix`
    (one cluster for several matrices instead of one per call).
    """
    _check_positive_int("n_workers", n_workers)
    distributed = _import_distributed()
    with distributed.LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                  dashboard_address=None, silence_logs=logging.WARNING) as cluster:
        yield cluster.scheduler_address


def _run_dask(row_items, col_items, metric, tiles, scheduler, dask_local, upper):
    distributed = _import_distributed()
    if dask_local is not None:
        with local_dask_cluster(dask_local) as address, _connect(distributed, address) as client:
            yield from _dask_tiles(distributed, client, row_items, col_items, metric, tiles, upper)
    else:
        with _connect(distributed, scheduler) as client:
            yield from _dask_tiles(distributed, client, row_items, col_items, metric, tiles, upper)


def _dask_tiles(distributed, client, row_items, col_items, metric, tiles, upper):
    # Scatter every item once; a task refers to its tile's items by future.
    row_futures = client.scatter(row_items, hash=False)
    col_futures = row_futures if col_items is row_items else client.scatter(col_items, hash=False)
    tasks = {}
    for rows, cols, mask in tiles:
        task = client.submit(_tile, metric, rows, cols, row_futures[rows[0]:rows[1]],
                             col_futures[cols[0]:cols[1]], threads=1, upper=upper, wanted=mask, pure=False)
        tasks[task] = (rows, cols, mask)
    try:
        for task, values in distributed.as_completed(list(tasks), loop=client.loop, with_results=True):
            yield tasks[task], values
    except BaseException:
        client.cancel(list(tasks))
        raise


def _check_positive_int(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigTypeError(f"{name} must be an integer, got {value!r}")
    if value < 1:
        raise ConfigError(f"{name} must be at least 1, got {value}")
    return int(value)
