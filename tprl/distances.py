"""Distances between face descriptions (the paper's Section 6), and matrices of them.

Metrics, each a function of two :class:`~tprl.descriptor.Descriptor`:

``hausdorff``
    The paper's: align the two point sets with ICP (point to point, by
    open3d's rules; tprl's own compiled ICP when numba is installed, else
    open3d's, see :func:`icp_align`), starting from the alignment the two
    descriptors' own radial frames give, then take the symmetric Hausdorff
    distance, in mm.
``hausdorff_normalized``
    The same distance divided by the diagonal of the bounding box of the two
    aligned sets together.  Every distance between a point of one set and a
    point of the other is at most that diagonal, so the value lies in [0, 1]:
    0 for identical sets, 1 only for two single points at opposite corners.
``indexed``
    Beyond the paper: 3PRL points are indexed by (level k, angle j), so two
    descriptors have known correspondences.  The closed-form rigid alignment
    (Kabsch) over the points present in both, then the RMS distance, in mm.

ICP (open3d's, and tprl's numba kernels) stays in this module: the rest of tprl sees numpy arrays.
"""

from __future__ import annotations

import contextlib
import csv
import functools
import importlib.util
import io as _io
import logging
import threading
import types
import weakref
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from scipy.spatial import cKDTree

from .config.matching import CURVE_METRICS
from .errors import ConfigError, TprlError

log = logging.getLogger(__name__)

__all__ = [
    "METRICS",
    "kabsch",
    "kabsch_rotation",
    "hausdorff_distance",
    "ICP_BACKENDS",
    "default_icp_backend",
    "resolve_icp_backend",
    "icp_align",
    "canonical_points",
    "hausdorff_icp",
    "descriptor_distance",
    "compare",
    "DistanceMatrix",
    "distance_matrix",
    "load_distance_matrix",
]

#: Default ICP settings: correspondences farther than this (mm) are ignored.
ICP_MAX_DISTANCE = 20.0
ICP_MAX_ITERATIONS = 50
#: ICP stops when fitness and inlier RMSE both change by less than this (open3d's
#: ``relative_fitness`` and ``relative_rmse``, which are absolute differences).
ICP_CONVERGENCE = 1e-7
#: The ICP implementations (:func:`icp_align`): tprl's own (compiled by numba), and open3d's.
ICP_BACKENDS = ("numba", "open3d")


def kabsch(P, Q, weights=None):
    """The rigid motion ``x -> R x + t`` that best maps points ``P`` onto ``Q`` (weighted least squares).

    Vectorized: leading axes are independent problems (a batch of pairs).

    Parameters
    ----------
    P, Q : (..., n, 3) float64
        Corresponding points, ``P[..., i]`` to be moved onto ``Q[..., i]``;
        n >= 3 and not all collinear for a unique answer.
    weights : (..., n) float64, optional
        How much each pair counts (>= 0, not all 0; need not sum to 1).
        Default: all pairs equally.

    Returns
    -------
    R : (..., 3, 3) float64
        A proper rotation (det +1).
    t : (..., 3) float64
        ``P @ R.T + t`` is the fit of ``P`` to ``Q``.

    Examples
    --------
    >>> P = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> R, t = kabsch(P, P + [1.0, 2.0, 3.0])
    >>> bool(np.allclose(R, np.eye(3))), t.round(12).tolist()
    (True, [1.0, 2.0, 3.0])
    >>> R, t = kabsch(P, P + [[9.0, 0, 0], [1, 2, 3], [1, 2, 3], [1, 2, 3]], weights=[0.0, 1, 1, 1])
    >>> bool(np.allclose(R, np.eye(3))), t.round(12).tolist()
    (True, [1.0, 2.0, 3.0])
    """
    P = np.asarray(P, dtype=np.float64)
    Q = np.asarray(Q, dtype=np.float64)
    if weights is None:
        cp, cq = P.mean(axis=-2), Q.mean(axis=-2)
        M = np.swapaxes(Q - cq[..., None, :], -1, -2) @ (P - cp[..., None, :])
    else:
        w = np.asarray(weights, dtype=np.float64)
        total = w.sum(axis=-1)[..., None]
        cp = np.einsum("...p,...pk->...k", w, P) / total
        cq = np.einsum("...p,...pk->...k", w, Q) / total
        M = np.einsum("...p,...pk,...pl->...kl", w, Q - cq[..., None, :], P - cp[..., None, :])
    R = kabsch_rotation(M)
    return R, cq - (R @ cp[..., None])[..., 0]


def _rotate(R, x):
    """``R[i] @ x[i]`` for each row, spelled out (elementwise, so the same bits whatever the batch)."""
    return R[:, :, 0] * x[:, None, 0] + R[:, :, 1] * x[:, None, 1] + R[:, :, 2] * x[:, None, 2]


def kabsch_rotation(M):
    """The proper rotation ``R`` maximizing ``tr(R^T M)``: Kabsch's step from the cross-covariance to the rotation.

    Parameters
    ----------
    M : (..., 3, 3) float64
        ``sum_i w_i (q_i - c_q) (p_i - c_p)^T`` for points ``p_i`` to be moved
        onto ``q_i`` (see :func:`kabsch`), or its integral along two curves.

    Returns
    -------
    R : (..., 3, 3) float64
        det +1; ``R p_i`` is as close to ``q_i`` as a rotation makes it.
    """
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.ones(d.shape + (3,))
    D[..., 2] = np.where(d == 0, 1.0, d)  # det 0 (M singular): the third axis does not matter
    return (U * D[..., None, :]) @ Vt


def hausdorff_distance(A, B, *, motion=None, trees=None) -> float:
    """Symmetric Hausdorff distance ``max(max_a min_b |a - b|, max_b min_a |a - b|)``.

    Parameters
    ----------
    A : (n, 3) float64
    B : (m, 3) float64
        Non-empty point sets.
    motion : tuple (R, t), optional
        A rigid motion to apply to ``A`` first: the distance is then the one
        between ``A @ R.T + t`` and ``B``.
    trees : tuple of two scipy.spatial.cKDTree, optional
        The KD-trees of ``A`` (as given, not moved) and ``B``, if already built.

    Examples
    --------
    >>> hausdorff_distance(np.array([[0., 0, 0]]), np.array([[0., 0, 0], [3, 4, 0]]))
    5.0
    >>> hausdorff_distance(np.array([[0., 0, 0]]), np.array([[1., 0, 0]]), motion=(np.eye(3), [1.0, 0, 0]))
    0.0
    """
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    if len(A) == 0 or len(B) == 0:
        raise TprlError(f"Hausdorff distance of an empty set (sizes {len(A)} and {len(B)})")
    tree_a, tree_b = trees if trees is not None else (cKDTree(A), cKDTree(B))
    if motion is None:
        return float(max(tree_b.query(A)[0].max(), tree_a.query(B)[0].max()))
    R, t = motion
    # |(R a + t) - b| = |a - R^T (b - t)|: the distances from B to the moved A are those
    # from (B - t) R to A, so A's tree serves whatever the motion
    return float(max(tree_b.query(A @ R.T + t)[0].max(), tree_a.query((B - t) @ R)[0].max()))


def icp_align(source, target, *, max_distance: float = ICP_MAX_DISTANCE,
              max_iterations: int = ICP_MAX_ITERATIONS, backend: str | None = None):
    """Rigidly align ``source`` onto ``target`` with point-to-point ICP.

    Both backends follow open3d's ``registration_icp`` (0.20, point to
    point, from the identity): a point of the moved source corresponds to
    its nearest target point when their squared distance is below
    ``max_distance ** 2``; the fitness is the fraction of source points with
    a correspondence and the inlier RMSE the RMS of their distances; each
    iteration moves the source by the least-squares rigid motion of its
    correspondences (Kabsch), then finds them again, until fitness and RMSE
    both change by less than :data:`ICP_CONVERGENCE` or ``max_iterations``
    motions are done.  No correspondence at all: no motion.

    ``"numba"``, tprl's own, stops as soon as an iteration finds the
    correspondences of the one before: open3d's next motion would be the
    Kabsch motion of points it already fits best, the identity up to
    rounding, and then it would stop.  It finds the same exact nearest
    neighbours with few KD-tree searches (:func:`_icp_batch`), sums in a
    fixed order on one thread, and gives a pair the same bits alone or
    batched with others (:mod:`tprl.pairwise`).

    Parameters
    ----------
    source : (n, 3) float64
    target : (m, 3) float64
        Already roughly aligned (ICP refines, it does not search).
    max_distance : float
        Correspondences farther apart than this are ignored.
    max_iterations : int
    backend : {"numba", "open3d"}, optional
        tprl's ICP (compiled by numba) or open3d's; default tprl's when
        numba is installed, else open3d's.  On 3PRL descriptors of faces the
        two give Hausdorff distances equal to about 1e-13 (nearest-neighbour
        ties aside).

    Returns
    -------
    R : (3, 3) float64
    t : (3,) float64
        ``source @ R.T + t`` is aligned with ``target``.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> A = rng.uniform(-50, 50, size=(300, 3))
    >>> c, s = np.cos(0.05), np.sin(0.05)
    >>> B = A @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + [1.0, 0, 0]
    >>> R, t = icp_align(A, B)
    >>> float(np.abs(A @ R.T + t - B).max()) < 1e-9
    True
    """
    backend = resolve_icp_backend(backend)
    if backend == "open3d":
        return _icp_open3d(source, target, max_distance=max_distance, max_iterations=max_iterations)
    result = _icp_batch([np.asarray(source, dtype=np.float64)], [_Cloud.of(target)], max_distance=max_distance,
                        max_iterations=max_iterations)
    return result.R[0], result.t[0]


def default_icp_backend() -> str:
    """The ICP backend used when none is named: ``"numba"`` (tprl's) when numba is installed, else ``"open3d"``."""
    return "numba" if _numba_installed() else "open3d"


def resolve_icp_backend(backend: str | None) -> str:
    """The ICP backend to use: ``backend`` (checked), or :func:`default_icp_backend` for None."""
    if backend is None:
        return default_icp_backend()
    if backend not in ICP_BACKENDS:
        raise ConfigError(f"unknown ICP backend {backend!r}; choose from {', '.join(ICP_BACKENDS)}")
    return backend


def _icp_open3d(source, target, *, max_distance, max_iterations):
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(source, dtype=np.float64)))
    dst = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(target, dtype=np.float64)))
    reg = o3d.pipelines.registration
    result = reg.registration_icp(
        src, dst, float(max_distance), np.eye(4), reg.TransformationEstimationPointToPoint(),
        reg.ICPConvergenceCriteria(relative_fitness=ICP_CONVERGENCE, relative_rmse=ICP_CONVERGENCE,
                                   max_iteration=int(max_iterations)),
    )
    T = np.asarray(result.transformation)
    return T[:3, :3].copy(), T[:3, 3].copy()


@dataclass(frozen=True, eq=False)
class _IcpResult:
    """Motions of a batch of ICP problems and, at them, each source point's exact nearest target point.

    ``X[starts[p]:starts[p] + n_p]`` is source p moved by ``(R[p], t[p])``,
    ``nearest`` its points' nearest neighbours (rows of ``forest.points``,
    the targets' points) and ``max_d2[p]`` the largest squared distance.
    """

    R: np.ndarray
    t: np.ndarray
    X: np.ndarray
    starts: np.ndarray
    nearest: np.ndarray
    max_d2: np.ndarray
    forest: "_Forest"
    tree_of_pair: np.ndarray


#: How many nearest target points the compiled ICP keeps for each source point (see :func:`_icp_batch`).
_ICP_CANDIDATES = 8
#: Columns of the per problem output of :func:`_icp_sums_kernel`.
_W, _CS, _CQ, _M, _D2, _CHANGED, _MAX_D2 = 0, slice(1, 4), slice(4, 7), slice(7, 16), 16, 17, 18


def _icp_batch(sources, targets, *, max_distance, max_iterations):
    """Point-to-point ICP of each ``sources[p]`` onto ``targets[p]`` (a :class:`_Cloud`), all at once.

    The rules are open3d's (see :func:`icp_align`).  Iteration k + 1's
    motion is the Kabsch motion (:func:`kabsch_rotation`) from the source as
    given to its correspondences at motion k: the same as open3d's product
    of updates.  What makes it fast is how the exact nearest neighbours are
    known (:func:`_icp_resolve_kernel`): most points need no search.  The
    kernels run one problem after another, summing in order, so a
    problem's result does not depend on the batch, nor on the machine's
    threads.
    """
    kernels = _icp_kernels()
    n_pairs = len(sources)
    sizes = np.array([len(s) for s in sources], dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    S = np.ascontiguousarray(np.concatenate(sources), dtype=np.float64)
    owner = np.repeat(np.arange(n_pairs), sizes)
    forest = _Forest.of(targets)
    tree_of_pair = forest.index(targets)
    tree_of_point = tree_of_pair[owner]
    r2 = float(max_distance) * float(max_distance)

    # the state of each point (see _icp_resolve_kernel), from a search at the identity
    n, K = len(S), _ICP_CANDIDATES
    candidates, d2 = forest.search(S, tree_of_point, K)
    state = _NeighbourState(candidates[:, 0].copy(), S.copy(), _gap(d2), candidates, S.copy(),
                            np.sqrt(d2[:, -1]))
    X, need = S.copy(), np.empty(n, dtype=np.int64)
    previous, inlier = np.full(n, -1, dtype=np.int64), np.zeros(n, dtype=bool)
    R, t = np.broadcast_to(np.eye(3), (n_pairs, 3, 3)).copy(), np.zeros((n_pairs, 3))
    alive = np.ones(n_pairs, dtype=bool)
    out = np.zeros((n_pairs, 19))
    kernels.sums(S, np.arange(n_pairs), starts, sizes, X, forest.points, state.nearest, previous, inlier, r2, out)
    out_R, out_t, max_d2 = R.copy(), t.copy(), out[:, _MAX_D2].copy()
    fitness, rmse = _fitness_rmse(out, sizes)
    old_fitness, old_rmse = fitness, rmse
    for iteration in range(int(max_iterations) + 1):
        done = (out[:, _W] == 0) | (iteration == max_iterations)
        if iteration > 0:
            # open3d's test, and the early stop: the same correspondences as the iteration before
            # make its next update the identity (up to rounding), after which its test stops it
            done |= (out[:, _CHANGED] == 0) | ((np.abs(old_fitness - fitness) < ICP_CONVERGENCE)
                                               & (np.abs(old_rmse - rmse) < ICP_CONVERGENCE))
        done &= alive
        out_R[done], out_t[done], max_d2[done] = R[done], t[done], out[done, _MAX_D2]
        alive &= ~done
        if not alive.any():
            break
        live = np.flatnonzero(alive)
        R[live] = kabsch_rotation(out[live, _M].reshape(-1, 3, 3))
        t[live] = out[live, _CQ] - _rotate(R[live], out[live, _CS])
        needed = kernels.resolve(S, live, starts, sizes, R, t, forest.points, state.nearest, state.x0, state.gap,
                                 state.candidates, state.searched, state.far, X, need)
        if needed:
            rows = need[:needed].copy()
            state.searched_at(rows, X[rows], *forest.search(X[rows], tree_of_point[rows], K))
        old_fitness, old_rmse = fitness, rmse
        kernels.sums(S, live, starts, sizes, X, forest.points, state.nearest, previous, inlier, r2, out)
        fitness, rmse = _fitness_rmse(out, sizes)
    X = S.copy()
    kernels.move(S, owner, out_R, out_t, X)
    return _IcpResult(out_R, out_t, X, starts, state.nearest, max_d2, forest, tree_of_pair)


def _gap(d2):
    """Distance from the nearest to the second nearest, from the squared distances of a search (inf: none)."""
    return np.sqrt(d2[:, 1]) - np.sqrt(d2[:, 0]) if d2.shape[1] > 1 else np.full(len(d2), np.inf)


def _fitness_rmse(out, sizes):
    W = out[:, _W]
    rmse = np.sqrt(np.divide(out[:, _D2], W, out=np.zeros(len(W)), where=W > 0))
    return W / sizes, rmse


@dataclass(eq=False)
class _NeighbourState:
    """What :func:`_icp_resolve_kernel` knows of each point's nearest target point (flat over a batch).

    ``nearest`` is exact at the point's present position.  It was found at
    ``x0``, every other target point then at least ``gap`` farther.
    ``candidates`` are the nearest target points found by the point's last
    KD-tree search, at ``searched``, every other target point at least
    ``far`` from there.
    """

    nearest: np.ndarray
    x0: np.ndarray
    gap: np.ndarray
    candidates: np.ndarray
    searched: np.ndarray
    far: np.ndarray

    def searched_at(self, rows, X, candidates, d2):
        self.nearest[rows], self.x0[rows], self.gap[rows] = candidates[:, 0], X, _gap(d2)
        self.candidates[rows], self.searched[rows], self.far[rows] = candidates, X, np.sqrt(d2[:, -1])


@dataclass(frozen=True, eq=False)
class _Forest:
    """The KD-trees (:func:`_kd_build_kernel`) of several point clouds, flattened for the kernels.

    Point, node and permutation indices are rows of the flat arrays; tree
    i's root is node ``roots[i]``.
    """

    points: np.ndarray
    perm: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    dim: np.ndarray
    split: np.ndarray
    left: np.ndarray
    right: np.ndarray
    roots: np.ndarray
    point_starts: np.ndarray
    clouds: tuple

    @classmethod
    def of(cls, clouds):
        """The forest of the distinct clouds (by identity) among ``clouds``."""
        distinct = tuple(_distinct(clouds)[0])
        point_starts = np.concatenate([[0], np.cumsum([len(c.points) for c in distinct])]).astype(np.int64)
        node_counts = [len(c.kd[1]) for c in distinct]
        roots = np.concatenate([[0], np.cumsum(node_counts)[:-1]]).astype(np.int64)
        parts = list(zip(*(c.kd for c in distinct)))
        perm = np.concatenate([p + b for p, b in zip(parts[0], point_starts)])
        lo, hi = (np.concatenate([a + b for a, b in zip(parts[i], point_starts)]) for i in (1, 2))
        left, right = (np.concatenate([np.where(a >= 0, a + r, -1) for a, r in zip(parts[i], roots)]) for i in (5, 6))
        return cls(np.concatenate([c.points for c in distinct]), perm, lo, hi, np.concatenate(parts[3]),
                   np.concatenate(parts[4]), left, right, roots, point_starts, distinct)

    def index(self, clouds):
        """Which tree each of ``clouds`` is."""
        position = {id(c): i for i, c in enumerate(self.clouds)}
        return np.array([position[id(c)] for c in clouds], dtype=np.int64)

    def search(self, X, tree, k):
        """The k nearest points (rows of ``points``, -1 when a tree has fewer) of each ``X[i]`` in tree ``tree[i]``.

        Returns the indices and the squared distances (inf for none), nearest first.
        """
        X = np.ascontiguousarray(X, dtype=np.float64)
        index, d2 = np.empty((len(X), k), dtype=np.int64), np.empty((len(X), k))
        _icp_kernels().search(self.points, self.perm, self.lo, self.hi, self.dim, self.split, self.left, self.right,
                              self.roots, np.asarray(tree, dtype=np.int64), X, index, d2)
        return index, d2


# ------------------------------------------------------------------ compiled kernels
# Plain Python, compiled by numba when it is installed (:func:`_icp_kernels`); each handles
# its items one after another with no shared sums, hence the same bits whatever the batch.

def _kd_build_kernel(P, leaf):
    """A KD-tree of points ``P`` (n, 3): node i covers ``perm[lo[i]:hi[i]]``, split at ``split[i]`` on ``dim[i]``.

    Children ``left[i]``, ``right[i]`` (-1 for a leaf, of at most ``leaf``
    points); the left child's points have coordinates <= split, the right
    child's >= split.  Node 0 is the root.
    """
    n = P.shape[0]
    perm = np.arange(n)
    cap = 2 * n + 1
    lo, hi = np.zeros(cap, np.int64), np.zeros(cap, np.int64)
    dim, split = np.zeros(cap, np.int64), np.zeros(cap)
    left, right = np.full(cap, -1, np.int64), np.full(cap, -1, np.int64)
    hi[0] = n
    count = 1
    stack = np.empty(cap, np.int64)
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        a, b = lo[node], hi[node]
        if b - a <= leaf:
            continue
        widest, extent = 0, -1.0
        for d in range(3):
            low, high = np.inf, -np.inf
            for i in range(a, b):
                v = P[perm[i], d]
                low, high = min(low, v), max(high, v)
            if high - low > extent:
                widest, extent = d, high - low
        values = np.empty(b - a)
        for i in range(a, b):
            values[i - a] = P[perm[i], widest]
        order = np.argsort(values, kind="mergesort")
        segment = perm[a:b].copy()
        for i in range(b - a):
            perm[a + i] = segment[order[i]]
        middle = (a + b) // 2
        dim[node], split[node] = widest, P[perm[middle], widest]
        lo[count], hi[count], lo[count + 1], hi[count + 1] = a, middle, middle, b
        left[node], right[node] = count, count + 1
        stack[top], stack[top + 1] = count, count + 1
        top += 2
        count += 2
    return perm, lo[:count], hi[:count], dim[:count], split[:count], left[:count], right[:count]


def _kd_search_kernel(P, perm, lo, hi, dim, split, left, right, roots, tree, X, index, d2):
    """The ``index.shape[1]`` nearest points of each ``X[q]`` in tree ``tree[q]`` of a :class:`_Forest`.

    Depth first, nearer child first, skipping a child whose side of its
    parent's split is no nearer than the k-th point found so far.
    """
    k = index.shape[1]
    stack_node, stack_bound = np.empty(256, np.int64), np.empty(256)
    for q in range(X.shape[0]):
        x0, x1, x2 = X[q, 0], X[q, 1], X[q, 2]
        for j in range(k):
            index[q, j], d2[q, j] = -1, np.inf
        stack_node[0], stack_bound[0] = roots[tree[q]], 0.0
        top = 1
        while top > 0:
            top -= 1
            node = stack_node[top]
            if stack_bound[top] >= d2[q, k - 1]:
                continue
            while left[node] >= 0:
                offset = X[q, dim[node]] - split[node]
                near, other = (left[node], right[node]) if offset < 0 else (right[node], left[node])
                if offset * offset < d2[q, k - 1]:
                    stack_node[top], stack_bound[top] = other, offset * offset
                    top += 1
                node = near
            for i in range(lo[node], hi[node]):
                j = perm[i]
                e0, e1, e2 = x0 - P[j, 0], x1 - P[j, 1], x2 - P[j, 2]
                e = e0 * e0 + e1 * e1 + e2 * e2
                if e < d2[q, k - 1]:
                    at = k - 1
                    while at > 0 and d2[q, at - 1] > e:
                        index[q, at], d2[q, at] = index[q, at - 1], d2[q, at - 1]
                        at -= 1
                    index[q, at], d2[q, at] = j, e


def _kd_farthest_kernel(P, perm, lo, hi, dim, split, left, right, roots, tree, X, starts, sizes, out):
    """For each p, the largest squared distance from a point of group p of ``X`` to its nearest in tree ``tree[p]``.

    Group p is ``X[starts[p]:starts[p] + sizes[p]]``.  A point's search stops as soon as it finds a point no farther than the
    largest so far: its own nearest cannot raise it (Taha and Hanbury's
    early break).  Every other point gets the full search of
    :func:`_kd_search_kernel`, so the result is exactly the largest of its
    distances.
    """
    stack_node, stack_bound = np.empty(256, np.int64), np.empty(256)
    for p in range(starts.shape[0]):
        largest = 0.0
        for q in range(starts[p], starts[p] + sizes[p]):
            x0, x1, x2 = X[q, 0], X[q, 1], X[q, 2]
            best = np.inf
            stack_node[0], stack_bound[0] = roots[tree[p]], 0.0
            top = 1
            while top > 0 and best > largest:
                top -= 1
                node = stack_node[top]
                if stack_bound[top] >= best:
                    continue
                while left[node] >= 0:
                    offset = X[q, dim[node]] - split[node]
                    near, other = (left[node], right[node]) if offset < 0 else (right[node], left[node])
                    if offset * offset < best:
                        stack_node[top], stack_bound[top] = other, offset * offset
                        top += 1
                    node = near
                for i in range(lo[node], hi[node]):
                    j = perm[i]
                    e0, e1, e2 = x0 - P[j, 0], x1 - P[j, 1], x2 - P[j, 2]
                    e = e0 * e0 + e1 * e1 + e2 * e2
                    if e < best:
                        best = e
            if best > largest:
                largest = best
        out[p] = largest


def _icp_move_kernel(S, owner, R, t, X):
    """``X[i] = R[p] S[i] + t[p]``, p = owner[i]."""
    for i in range(S.shape[0]):
        p = owner[i]
        for a in range(3):
            X[i, a] = R[p, a, 0] * S[i, 0] + R[p, a, 1] * S[i, 1] + R[p, a, 2] * S[i, 2] + t[p, a]


def _icp_resolve_kernel(S, live, starts, sizes, R, t, T, nearest, x0, gap, candidates, searched, far, X, need):
    """Move the points of the problems ``live`` (into ``X``) and find their exact nearest target points.

    A point's nearest is unchanged while it is less than ``gap / 2`` from
    ``x0``.  Else the nearest of its ``candidates`` is the nearest if it is
    closer than ``far`` less the distance from ``searched``: no other target
    point can be; ``x0`` and ``gap`` then move here.  Else the point needs a
    search: the points that do are written to ``need``, and their number
    returned.  Every test keeps a margin far above the rounding.
    """
    k = candidates.shape[1]
    needed = 0
    for p in live:
        for i in range(starts[p], starts[p] + sizes[p]):
            for a in range(3):
                X[i, a] = R[p, a, 0] * S[i, 0] + R[p, a, 1] * S[i, 1] + R[p, a, 2] * S[i, 2] + t[p, a]
            margin = 1e-9 * (1.0 + abs(X[i, 0]) + abs(X[i, 1]) + abs(X[i, 2]))
            m0, m1, m2 = X[i, 0] - x0[i, 0], X[i, 1] - x0[i, 1], X[i, 2] - x0[i, 2]
            if 2.0 * np.sqrt(m0 * m0 + m1 * m1 + m2 * m2) + margin < gap[i]:
                continue
            best, second, chosen = np.inf, np.inf, -1
            for j in range(k):
                c = candidates[i, j]
                if c < 0:
                    continue
                e0, e1, e2 = X[i, 0] - T[c, 0], X[i, 1] - T[c, 1], X[i, 2] - T[c, 2]
                e = e0 * e0 + e1 * e1 + e2 * e2
                if e < best:
                    best, second, chosen = e, best, c
                elif e < second:
                    second = e
            m0, m1, m2 = X[i, 0] - searched[i, 0], X[i, 1] - searched[i, 1], X[i, 2] - searched[i, 2]
            bound = far[i] - np.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
            closest = np.sqrt(best)
            if closest + margin < bound:
                nearest[i] = chosen
                x0[i, 0], x0[i, 1], x0[i, 2] = X[i, 0], X[i, 1], X[i, 2]
                gap[i] = min(np.sqrt(second), bound) - closest
            else:
                need[needed] = i
                needed += 1
    return needed


def _icp_sums_kernel(S, live, starts, sizes, X, T, nearest, previous, inlier, r2, out):
    """For each problem of ``live``: its correspondences at ``X``, what the next motion and open3d's test need.

    ``out[p]``: the number of correspondences, the centroids of their
    source points (as given) and target points, the cross-covariance
    ``sum (q - c_q)(s - c_s)^T``, the sum of squared distances, how many
    points changed correspondence since the last call, and the largest
    squared distance of any point to its nearest.
    """
    for p in live:
        a, b = starts[p], starts[p] + sizes[p]
        count, d2_sum, changed, largest = 0.0, 0.0, 0.0, 0.0
        cs, cq, M = np.zeros(3), np.zeros(3), np.zeros((3, 3))
        # sums of s - s_ref and q - q_ref, for two points of the sets: small numbers, whatever the frame
        s_ref, q_ref = S[a].copy(), T[nearest[a]].copy()
        for i in range(a, b):
            c = nearest[i]
            e0, e1, e2 = X[i, 0] - T[c, 0], X[i, 1] - T[c, 1], X[i, 2] - T[c, 2]
            e = e0 * e0 + e1 * e1 + e2 * e2
            largest = max(largest, e)
            is_inlier = e < r2
            if is_inlier != inlier[i] or c != previous[i]:
                changed += 1.0
            inlier[i], previous[i] = is_inlier, c
            if is_inlier:
                count += 1.0
                d2_sum += e
                for u in range(3):
                    cs[u] += S[i, u] - s_ref[u]
                    cq[u] += T[c, u] - q_ref[u]
                    for v in range(3):
                        M[u, v] += (T[c, u] - q_ref[u]) * (S[i, v] - s_ref[v])
        if count > 0:
            for u in range(3):
                for v in range(3):
                    M[u, v] -= cq[u] * cs[v] / count
            for u in range(3):
                cs[u] = cs[u] / count + s_ref[u]
                cq[u] = cq[u] / count + q_ref[u]
        out[p, 0] = count
        out[p, 1:4] = cs
        out[p, 4:7] = cq
        out[p, 7:16] = M.ravel()
        out[p, 16], out[p, 17], out[p, 18] = d2_sum, changed, largest


_KERNELS = {"build": _kd_build_kernel, "search": _kd_search_kernel, "farthest": _kd_farthest_kernel,
            "move": _icp_move_kernel, "resolve": _icp_resolve_kernel, "sums": _icp_sums_kernel}


@functools.lru_cache(maxsize=None)
def _icp_kernels():
    """The kernels above, compiled by numba if it is installed (cached on disk), else as Python."""
    try:
        import numba
    except ImportError:
        log.warning("numba is not installed: tprl's ICP runs as Python, about 100 times slower than open3d's; "
                    "pip install numba, or use icp_backend='open3d'")
        return types.SimpleNamespace(**_KERNELS)
    return types.SimpleNamespace(**{name: numba.njit(cache=True, nogil=True)(f) for name, f in _KERNELS.items()})


def _numba_installed() -> bool:
    return importlib.util.find_spec("numba") is not None


def _distinct(clouds):
    """The distinct objects of ``clouds`` (by identity), and the index of each item among them."""
    index, distinct = {}, []
    for c in clouds:
        if id(c) not in index:
            index[id(c)] = len(distinct)
            distinct.append(c)
    return distinct, np.array([index[id(c)] for c in clouds], dtype=np.intp)


@contextlib.contextmanager
def open3d_threads(n: int | None):
    """Run open3d (ICP) on at most ``n`` threads inside the block (None: leave its setting).

    open3d ignores ``OMP_NUM_THREADS``, so worker processes that each use
    one core must say so, or every worker starts one thread per core.
    """
    if n is None:
        yield
        return
    import open3d as o3d

    before = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(int(n))
    try:
        yield
    finally:
        o3d.utility.set_max_threads(before)


def canonical_points(points, center, frame):
    """Points expressed in a face's own radial frame: ``(p - C_e) @ frame.T``.

    Two faces put in their canonical frames are aligned as far as their
    reference points allow; ICP starts from there.
    """
    return (np.asarray(points) - center) @ np.asarray(frame).T


def hausdorff_icp(A, B, *, normalized: bool = False, max_distance: float = ICP_MAX_DISTANCE,
                  icp_points: int | None = None, icp_backend: str | None = None) -> float:
    """ICP-align ``A`` onto ``B``, then their Hausdorff distance (optionally normalized to [0, 1]).

    ``A`` and ``B`` should already be roughly aligned (e.g. each in its
    canonical frame, :func:`canonical_points`).  With ``icp_points``, ICP
    uses an evenly strided subset of at most that many points of each set
    (deterministic), and the Hausdorff distance still uses every point.
    ``icp_backend`` is :func:`icp_align`'s ``backend``.

    The KD-trees of an array given again (the same object, unchanged) are
    not built again: a matrix of such distances (:mod:`tprl.pairwise`)
    builds each item's once per tile of pairs, not once per pair.
    """
    return float(_cloud_distances([_CLOUDS.of(A)], [_CLOUDS.of(B)], normalized=normalized,
                                  max_distance=max_distance, icp_points=icp_points, icp_backend=icp_backend)[0])


@dataclass(frozen=True, eq=False)
class _Cloud:
    """A point set ready for ICP + Hausdorff against many others: its points, and its KD-trees when asked.

    A distance matrix builds each item's cloud once per block of pairs
    (:mod:`tprl.pairwise`) instead of once per pair.
    """

    points: np.ndarray
    _subsets: dict = field(default_factory=dict, repr=False)

    @classmethod
    def of(cls, points) -> "_Cloud":
        points = np.ascontiguousarray(points, dtype=np.float64)
        if len(points) == 0:
            raise TprlError("Hausdorff distance of an empty set")
        return cls(points)

    def strided(self, n: int) -> "_Cloud":
        """The cloud of :func:`_strided` ``(points, n)``, made once (itself when that is every point)."""
        step = _stride(len(self.points), n)
        if step == 1:
            return self
        if step not in self._subsets:
            self._subsets[step] = _Cloud.of(self.points[::step])
        return self._subsets[step]

    @functools.cached_property
    def tree(self) -> cKDTree:
        return cKDTree(self.points)

    @functools.cached_property
    def kd(self) -> tuple:
        """The KD-tree of the compiled ICP (:func:`_kd_build_kernel`)."""
        return _icp_kernels().build(self.points, _KD_LEAF)


#: Points per leaf of the compiled ICP's KD-trees.
_KD_LEAF = 16


class _CloudCache:
    """The clouds of the last arrays :func:`hausdorff_icp` was given, by identity, at most ``size`` of them.

    An entry serves only the very array object it was made from (held by a
    weak reference), while its values are those of the entry's own copy;
    entries of freed arrays go at the next new entry.  (A matrix's metric
    called pair by pair on its items gets the same objects again; a cloud's
    KD-trees are its costly part.)
    """

    def __init__(self, size: int):
        self._size = size
        self._entries = OrderedDict()        # id(array) -> (weak reference to it, cloud)
        self._lock = threading.Lock()

    def of(self, points) -> _Cloud:
        key = id(points)
        with self._lock:
            entry = self._entries.get(key)
            if entry is not None and entry[0]() is points:
                cloud = entry[1]
                if cloud.points.shape == np.shape(points) and np.array_equal(cloud.points, points):
                    self._entries.move_to_end(key)
                    return cloud
        cloud = _Cloud.of(np.array(points, dtype=np.float64))
        try:
            ref = weakref.ref(points)
        except TypeError:                    # a list, say: nothing to know it again by
            return cloud
        with self._lock:
            for dead in [k for k, (r, _) in self._entries.items() if r() is None]:
                del self._entries[dead]
            self._entries[key] = (ref, cloud)
            self._entries.move_to_end(key)
            while len(self._entries) > self._size:
                self._entries.popitem(last=False)
        return cloud


#: Room for the items of a few tiles of :func:`tprl.pairwise.pairwise_matrix` (8 x 8 pairs by default).
_CLOUDS = _CloudCache(64)


def _cloud_distances(left, right, *, normalized=False, max_distance=ICP_MAX_DISTANCE, icp_points=None,
                     icp_backend=None):
    """For each p, ICP-align ``left[p]`` onto ``right[p]`` (clouds), then their symmetric Hausdorff distance.

    With tprl's ICP the pairs are aligned together (those whose ICP uses
    ``icp_points`` of each set apart from the others); each value is the
    same as for its pair alone.
    """
    backend = resolve_icp_backend(icp_backend)
    values = np.empty(len(left))
    strided = np.array([icp_points is not None and max(len(a.points), len(b.points)) > icp_points
                        for a, b in zip(left, right)], dtype=bool)
    if backend == "numba":
        runs = ((np.flatnonzero(~strided), _icp_hausdorff),
                (np.flatnonzero(strided), functools.partial(_strided_icp_hausdorff, icp_points=icp_points)))
        for group, run in runs:
            if len(group):
                values[group] = run([left[p] for p in group], [right[p] for p in group], normalized=normalized,
                                    max_distance=max_distance)
        return values
    for p, (a, b) in enumerate(zip(left, right)):
        A, B = a.points, b.points
        if strided[p]:
            A, B = _strided(A, icp_points), _strided(B, icp_points)
        R, t = icp_align(A, B, max_distance=max_distance, backend=backend)
        h = hausdorff_distance(a.points, b.points, motion=(R, t), trees=(a.tree, b.tree))
        values[p] = h / _diagonal(a.points @ R.T + t, b.points) if normalized else h
    return values


def _diagonal(A, B):
    """The diagonal of the bounding box of two point sets together (inf when 0: the distance is then 0)."""
    both = np.concatenate([A, B])
    diagonal = float(np.linalg.norm(both.max(axis=0) - both.min(axis=0)))
    return diagonal if diagonal > 0 else np.inf


def _icp_hausdorff(left, right, *, normalized, max_distance):
    """:func:`_cloud_distances` of whole clouds with tprl's ICP, all pairs at once."""
    icp = _icp_batch([a.points for a in left], right, max_distance=max_distance, max_iterations=ICP_MAX_ITERATIONS)
    return _hausdorff_after_icp(icp, left, right, normalized=normalized)


def _strided_icp_hausdorff(left, right, *, normalized, max_distance, icp_points):
    """:func:`_cloud_distances` with tprl's ICP on :func:`_strided` subsets, then Hausdorff on every point.

    The ICP of all pairs at once; then, as :func:`hausdorff_distance` under
    each motion, the largest distance from a point to its exact nearest
    neighbour in the other set, from the compiled KD-trees of the clouds
    (each built once per cloud, :func:`_kd_farthest_kernel`).
    """
    icp = _icp_batch([a.strided(icp_points).points for a in left], [b.strided(icp_points) for b in right],
                     max_distance=max_distance, max_iterations=ICP_MAX_ITERATIONS)
    # the moved points exactly as hausdorff_distance computes them
    moved = [a.points @ R.T + t for a, R, t in zip(left, icp.R, icp.t)]
    back = [(b.points - t) @ R for b, R, t in zip(right, icp.R, icp.t)]
    h2 = np.maximum(_largest_nearest_d2(moved, right), _largest_nearest_d2(back, left))
    h = np.sqrt(h2)
    if not normalized:
        return h
    return h / np.array([_diagonal(X, b.points) for X, b in zip(moved, right)])


def _largest_nearest_d2(queries, clouds):
    """For each p, the largest squared distance from a point of ``queries[p]`` to its nearest in ``clouds[p]``."""
    forest = _Forest.of(clouds)
    sizes = np.array([len(q) for q in queries], dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    out = np.empty(len(queries))
    _icp_kernels().farthest(forest.points, forest.perm, forest.lo, forest.hi, forest.dim, forest.split, forest.left,
                            forest.right, forest.roots, forest.index(clouds), np.concatenate(queries), starts, sizes,
                            out)
    return out


def _hausdorff_after_icp(icp, left, right, *, normalized):
    """The symmetric Hausdorff distances of the pairs of clouds aligned by ``icp`` (:func:`_icp_batch`).

    The distances from each moved point of ``left[p]`` to ``right[p]`` are
    the last ICP iteration's.  A point of ``right[p]`` that is the nearest
    of some moved point of ``left[p]`` is no farther from it than the
    largest of those: only the others need a search in ``left[p]``'s tree
    for the distance the other way.
    """
    h2 = icp.max_d2.copy()
    sizes_b = np.array([len(b.points) for b in right], dtype=np.int64)
    slot_starts = np.concatenate([[0], np.cumsum(sizes_b)[:-1]]).astype(np.int64)
    target_starts = icp.forest.point_starts[icp.tree_of_pair]
    owner = np.repeat(np.arange(len(left)), np.diff(icp.starts, append=len(icp.X)))
    hit = np.zeros(int(sizes_b.sum()), dtype=bool)
    hit[slot_starts[owner] + icp.nearest - target_starts[owner]] = True
    slots = np.flatnonzero(~hit)
    if len(slots):
        pair = np.searchsorted(slot_starts, slots, side="right") - 1
        B = icp.forest.points[target_starts[pair] + slots - slot_starts[pair]]
        # |b - (R a + t)| = |R^T (b - t) - a|: search the moved B in A's own tree
        Y = _rotate(np.swapaxes(icp.R, 1, 2)[pair], B - icp.t[pair])
        sources = _Forest.of(left)
        d2 = sources.search(Y, sources.index(left)[pair], 1)[1][:, 0]
        np.maximum.at(h2, pair, d2)
    h = np.sqrt(h2)
    if not normalized:
        return h
    lo, hi = np.minimum.reduceat(icp.X, icp.starts), np.maximum.reduceat(icp.X, icp.starts)
    for p, b in enumerate(right):
        lo[p], hi[p] = np.minimum(lo[p], b.points.min(axis=0)), np.maximum(hi[p], b.points.max(axis=0))
    diagonal = np.linalg.norm(hi - lo, axis=1)
    return np.divide(h, diagonal, out=np.zeros(len(h)), where=diagonal > 0)


def _cloud_distance(a: _Cloud, b: _Cloud, *, normalized=False, max_distance=ICP_MAX_DISTANCE, icp_points=None,
                    icp_backend=None):
    """ICP-align ``a`` onto ``b``, then the symmetric Hausdorff distance, with the clouds' own trees."""
    return float(_cloud_distances([a], [b], normalized=normalized, max_distance=max_distance, icp_points=icp_points,
                                  icp_backend=icp_backend)[0])


def _strided(P, n):
    """At most ``n`` points of ``P``, evenly strided."""
    return P[::_stride(len(P), n)]


def _stride(size, n):
    return max(1, int(np.ceil(size / n)))


def _descriptor_cloud(d) -> _Cloud:
    """A descriptor's points in its own radial frame, ready for ICP + Hausdorff."""
    points = canonical_points(d.points_valid(), d.center, d.frame)
    if len(points) == 0:
        raise TprlError("a descriptor has no point (0 points found)")
    return _Cloud.of(points)


def _hausdorff(a, b, *, normalized=False, icp_backend=None):
    return _cloud_distance(_descriptor_cloud(a), _descriptor_cloud(b), normalized=normalized, icp_backend=icp_backend)


def _hausdorff_pairs(left, right, *, normalized=False, icp_backend=None):
    """:func:`_hausdorff` of prepared descriptors (:func:`_descriptor_cloud`), pair by pair of two lists."""
    return _cloud_distances(left, right, normalized=normalized, icp_backend=icp_backend)


def _indexed(a, b):
    if a.mask.shape != b.mask.shape:
        raise TprlError(f"indexed distance needs descriptors of the same (K, M): {a.mask.shape} vs {b.mask.shape}")
    both = a.mask & b.mask
    if both.sum() < 3:
        raise TprlError(f"indexed distance needs at least 3 points present in both descriptors, got {int(both.sum())}")
    P, Q = a.points[both], b.points[both]
    R, t = kabsch(P, Q)
    return float(np.sqrt(np.mean(np.sum((P @ R.T + t - Q) ** 2, axis=1))))


def _matcher(name):
    """A curve matcher of :mod:`tprl.matching` with its default options, as a pair function."""
    def distance(a, b):
        from .matching import pair_distance

        return pair_distance(name, a, b)

    distance.__name__ = name
    return distance


#: The named metrics between two descriptors (the curve matchers with their default options:
#: uniform weights; ``fusion`` needs fitted impostor statistics and ``fusion_learned`` a fitted model,
#: and both take the built-in weights', see
#: :func:`tprl.compare`); their
#: names, in this order, are :data:`tprl.config.distances.DESCRIPTOR_METRICS`.
METRICS: dict[str, Callable] = {
    "hausdorff": _hausdorff,
    "hausdorff_normalized": functools.partial(_hausdorff, normalized=True),
    "indexed": _indexed,
    **{name: _matcher(name) for name in CURVE_METRICS},
}

#: The metrics that can prepare each item once for many pairs: name -> (prepare, compare_pairs), with
#: ``compare_pairs(left, right, icp_backend=...)`` the values of the pairs ``(left[p], right[p])`` of
#: prepared items, each exactly ``METRICS[name](a, b, icp_backend=...)`` (the same arithmetic,
#: whatever the other pairs).
PREPARED_METRICS: dict[str, tuple[Callable, Callable]] = {
    "hausdorff": (_descriptor_cloud, _hausdorff_pairs),
    "hausdorff_normalized": (_descriptor_cloud, functools.partial(_hausdorff_pairs, normalized=True)),
}


def descriptor_distance(a, b, metric: str = "hausdorff") -> float:
    """The distance between two descriptors under a named metric (see :data:`METRICS`)."""
    if metric not in METRICS:
        raise ConfigError(f"unknown metric {metric!r}; choose from {', '.join(METRICS)}")
    return METRICS[metric](a, b)


def compare(a, b, metric: str = "hausdorff", *, weights=None, **match_options) -> float:
    """The distance between two faces' descriptors (objects or ``.npz`` files) under a named metric.

    Parameters
    ----------
    a, b : Descriptor or path
        Descriptors, or files written by :meth:`Descriptor.save` (``tprl describe``).
    metric : str
        A name of :data:`METRICS`: ``hausdorff``, ``hausdorff_normalized``,
        ``indexed``, or a curve matcher (``elastic_radial``, ``elastic_levels``,
        ``indexed_weighted``, ``fusion``, ``fusion_learned``; see :mod:`tprl.matching`).
    weights : optional
        The curve matchers' weights: ``"upper"``, ``"builtin"`` (shipped with
        tprl), a file from ``tprl fit-weights`` or :class:`~tprl.matching.CurveWeights`
        (default uniform).  ``fusion`` of one pair needs fitted ones (their
        impostor statistics normalize it), and ``fusion_learned`` their learned
        model: without weights both take ``"builtin"``.
    **match_options
        Fields of :class:`~tprl.matching.MatchConfig` (``combine``, ``trim``,
        ``quality``, ``rotation``, ...), for the curve matchers.

    Examples
    --------
    >>> import tprl
    >>> from tprl.study import StudyConfig, load_source
    >>> faces = load_source(StudyConfig(subjects=1, expressions=("NE", "HA")))
    >>> a, b = (tprl.describe(tprl.preprocess.preprocess(faces[i].mesh, target_vertices=3000).mesh)
    ...         for i in range(2))
    >>> tprl.compare(a, a, "elastic_radial")
    0.0
    >>> tprl.compare(a, b, "indexed") > 0
    True
    """
    from .descriptor import Descriptor, load_descriptor

    a, b = (d if isinstance(d, Descriptor) else load_descriptor(d) for d in (a, b))
    if metric not in METRICS:
        raise ConfigError(f"unknown metric {metric!r}; choose from {', '.join(METRICS)}")
    from .matching import MatchConfig, pair_distance

    if metric in CURVE_METRICS:
        return pair_distance(metric, a, b, MatchConfig(**match_options), weights)
    if weights is not None or match_options:
        raise ConfigError(f"weights and match options are for the curve matchers, not {metric!r}")
    return METRICS[metric](a, b)


@dataclass(frozen=True, eq=False)
class DistanceMatrix:
    """A matrix of distances between labelled items: all pairs (square), or a gallery against probes.

    Attributes
    ----------
    values : (n, n) or (n, m) float64
        All pairs: symmetric, zero on the diagonal.  Gallery x probes: row i
        is gallery item i, column j probe j.
    labels : tuple of str
        One per row, e.g. ``"F0001_HA04"``.
    metric : str
    meta : dict
    column_labels : tuple of str, optional
        One per column when they are not the rows (a gallery x probe matrix).
    """

    values: np.ndarray
    labels: tuple
    metric: str
    meta: dict = field(default_factory=dict)
    column_labels: tuple | None = None

    @property
    def columns(self) -> tuple:
        """The column labels (the row labels of a square matrix)."""
        return self.labels if self.column_labels is None else self.column_labels

    def save_npz(self, path) -> None:
        from .io import atomic_write

        extra = {} if self.column_labels is None else {"column_labels": np.array(self.column_labels, dtype=str)}
        with atomic_write(path) as handle:
            np.savez(handle, values=self.values, labels=np.array(self.labels, dtype=str),
                     metric=np.array(self.metric), **extra)

    def save_csv(self, path) -> None:
        from .io import write_text_atomic

        out = _io.StringIO()
        writer = csv.writer(out)
        writer.writerow(["", *self.columns])
        for label, row in zip(self.labels, self.values):
            writer.writerow([label, *(f"{v:.9g}" for v in row)])
        write_text_atomic(path, out.getvalue())


def load_distance_matrix(path) -> DistanceMatrix:
    """Read a matrix written by :meth:`DistanceMatrix.save_npz`."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            columns = tuple(str(s) for s in data["column_labels"]) if "column_labels" in data else None
            return DistanceMatrix(data["values"], tuple(str(s) for s in data["labels"]), str(data["metric"]),
                                  column_labels=columns)
    except (KeyError, ValueError, OSError) as exc:
        if isinstance(exc, FileNotFoundError):
            raise
        raise TprlError(f"{path}: not a tprl distance matrix ({exc})") from exc


def distance_matrix(items: Sequence, metric: str | Callable = "hausdorff", *, labels=None,
                    progress: Callable | None = None) -> DistanceMatrix:
    """All pairwise distances between ``items``.

    Parameters
    ----------
    items : sequence
        Descriptors (for a named metric) or whatever ``metric`` takes.
    metric : str or callable (a, b) -> float
        A name from :data:`METRICS`, or a function.
    labels : sequence of str, optional
        Row labels; default ``"0", "1", ...``.
    progress : callable, optional
        Called with the number of pairs done after each pair (for progress bars).

    Returns
    -------
    DistanceMatrix
        Each pair is computed once, for ``i < j``, and mirrored, so the matrix
        is symmetric even where the metric (ICP) is not exactly.
    """
    name = metric if isinstance(metric, str) else getattr(metric, "__name__", "custom")
    if isinstance(metric, str):
        if metric not in METRICS:
            raise ConfigError(f"unknown metric {metric!r}; choose from {', '.join(METRICS)}")
        metric = METRICS[metric]
    n = len(items)
    labels = tuple(str(i) for i in range(n)) if labels is None else tuple(labels)
    if len(labels) != n:
        raise ValueError(f"{len(labels)} labels for {n} items")
    D = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            D[i, j] = D[j, i] = metric(items[i], items[j])
            if progress is not None:
                progress(1)
    if not np.isfinite(D).all():
        raise TprlError(f"the {name} distance matrix has non-finite values")
    return DistanceMatrix(D, labels, name)
