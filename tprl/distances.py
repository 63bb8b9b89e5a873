"""Distances between face descriptions (the paper's Section 6), and matrices of them.

Metrics, each a function of two :class:`~tprl.descriptor.Descriptor`:

``hausdorff``
    The paper's: align the two point sets with ICP (open3d, point to point),
    starting from the alignment the two descriptors' own radial frames give,
    then take the symmetric Hausdorff distance, in mm.
``hausdorff_normalized``
    The same distance divided by the diagonal of the bounding box of the two
    aligned sets together.  Every distance between a point of one set and a
    point of the other is at most that diagonal, so the value lies in [0, 1]:
    0 for identical sets, 1 only for two single points at opposite corners.
``indexed``
    Beyond the paper: 3PRL points are indexed by (level k, angle j), so two
    descriptors have known correspondences.  The closed-form rigid alignment
    (Kabsch) over the points present in both, then the RMS distance, in mm.

ICP from open3d stays in this module: the rest of tprl sees numpy arrays.
"""

from __future__ import annotations

import contextlib
import csv
import io as _io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from scipy.spatial import cKDTree

from .errors import TprlError

__all__ = [
    "METRICS",
    "kabsch",
    "kabsch_rotation",
    "hausdorff_distance",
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
        raise ValueError(f"Hausdorff distance of an empty set (sizes {len(A)} and {len(B)})")
    tree_a, tree_b = trees if trees is not None else (cKDTree(A), cKDTree(B))
    if motion is None:
        return float(max(tree_b.query(A)[0].max(), tree_a.query(B)[0].max()))
    R, t = motion
    # |(R a + t) - b| = |a - R^T (b - t)|: the distances from B to the moved A are those
    # from (B - t) R to A, so A's tree serves whatever the motion
    return float(max(tree_b.query(A @ R.T + t)[0].max(), tree_a.query((B - t) @ R)[0].max()))


def icp_align(source, target, *, max_distance: float = ICP_MAX_DISTANCE,
              max_iterations: int = ICP_MAX_ITERATIONS):
    """Rigidly align ``source`` onto ``target`` with point-to-point ICP (open3d).

    Parameters
    ----------
    source : (n, 3) float64
    target : (m, 3) float64
        Already roughly aligned (ICP refines, it does not search).
    max_distance : float
        Correspondences farther apart than this are ignored.

    Returns
    -------
    R : (3, 3) float64
    t : (3,) float64
        ``source @ R.T + t`` is aligned with ``target``.
    """
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(source, dtype=np.float64)))
    dst = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(target, dtype=np.float64)))
    reg = o3d.pipelines.registration
    result = reg.registration_icp(
        src, dst, float(max_distance), np.eye(4), reg.TransformationEstimationPointToPoint(),
        reg.ICPConvergenceCriteria(relative_fitness=1e-7, relative_rmse=1e-7, max_iteration=int(max_iterations)),
    )
    T = np.asarray(result.transformation)
    return T[:3, :3].copy(), T[:3, 3].copy()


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
                  icp_points: int | None = None) -> float:
    """ICP-align ``A`` onto ``B``, then their Hausdorff distance (optionally normalized to [0, 1]).

    ``A`` and ``B`` should already be roughly aligned (e.g. each in its
    canonical frame, :func:`canonical_points`).  With ``icp_points``, ICP
    uses an evenly strided subset of at most that many points of each set
    (deterministic), and the Hausdorff distance still uses every point.
    """
    return _cloud_distance(_Cloud.of(A), _Cloud.of(B), normalized=normalized, max_distance=max_distance,
                           icp_points=icp_points)


@dataclass(frozen=True, eq=False)
class _Cloud:
    """A point set ready for ICP + Hausdorff against many others: its points and their KD-tree.

    A distance matrix builds each item's cloud once per block of pairs
    (:mod:`tprl.pairwise`) instead of once per pair.
    """

    points: np.ndarray
    tree: cKDTree

    @classmethod
    def of(cls, points) -> "_Cloud":
        points = np.ascontiguousarray(points, dtype=np.float64)
        if len(points) == 0:
            raise ValueError("Hausdorff distance of an empty set")
        return cls(points, cKDTree(points))


def _cloud_distance(a: _Cloud, b: _Cloud, *, normalized=False, max_distance=ICP_MAX_DISTANCE, icp_points=None):
    """ICP-align ``a`` onto ``b``, then the symmetric Hausdorff distance, with the clouds' own trees."""
    A, B = a.points, b.points
    if icp_points is not None and max(len(A), len(B)) > icp_points:
        R, t = icp_align(_strided(A, icp_points), _strided(B, icp_points), max_distance=max_distance)
    else:
        R, t = icp_align(A, B, max_distance=max_distance)
    h = hausdorff_distance(A, B, motion=(R, t), trees=(a.tree, b.tree))
    if not normalized:
        return h
    both = np.concatenate([A @ R.T + t, B])
    diagonal = float(np.linalg.norm(both.max(axis=0) - both.min(axis=0)))
    return h / diagonal if diagonal > 0 else 0.0


def _strided(P, n):
    step = max(1, int(np.ceil(len(P) / n)))
    return P[::step]


def _descriptor_cloud(d) -> _Cloud:
    """A descriptor's points in its own radial frame, ready for ICP + Hausdorff."""
    points = canonical_points(d.points_valid(), d.center, d.frame)
    if len(points) == 0:
        raise TprlError("a descriptor has no point (0 points found)")
    return _Cloud.of(points)


def _hausdorff(a, b, *, normalized=False):
    return _cloud_distance(_descriptor_cloud(a), _descriptor_cloud(b), normalized=normalized)


def _indexed(a, b):
    if a.mask.shape != b.mask.shape:
        raise ValueError(f"indexed distance needs descriptors of the same (K, M): {a.mask.shape} vs {b.mask.shape}")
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
#: uniform weights; ``fusion`` needs fitted impostor statistics, see :func:`tprl.compare`).
METRICS: dict[str, Callable] = {
    "hausdorff": _hausdorff,
    "hausdorff_normalized": lambda a, b: _hausdorff(a, b, normalized=True),
    "indexed": _indexed,
    **{name: _matcher(name) for name in ("elastic_radial", "elastic_levels", "indexed_weighted", "fusion")},
}

#: The metrics that can prepare each item once for many pairs: name -> (prepare, compare), with
#: ``METRICS[name](a, b) == compare(prepare(a), prepare(b))`` exactly (the same arithmetic).
PREPARED_METRICS: dict[str, tuple[Callable, Callable]] = {
    "hausdorff": (_descriptor_cloud, _cloud_distance),
    "hausdorff_normalized": (_descriptor_cloud, lambda a, b: _cloud_distance(a, b, normalized=True)),
}


def descriptor_distance(a, b, metric: str = "hausdorff") -> float:
    """The distance between two descriptors under a named metric (see :data:`METRICS`)."""
    if metric not in METRICS:
        raise ValueError(f"unknown metric {metric!r}; choose from {', '.join(METRICS)}")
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
        ``indexed_weighted``, ``fusion``; see :mod:`tprl.matching`).
    weights : optional
        The curve matchers' weights: ``"upper"``, a file from ``tprl fit-weights``
        or :class:`~tprl.matching.CurveWeights` (default uniform).  ``fusion``
        of one pair needs fitted ones (their impostor statistics normalize it).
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
        raise ValueError(f"unknown metric {metric!r}; choose from {', '.join(METRICS)}")
    from .matching import CURVE_METRICS, MatchConfig, pair_distance

    if metric in CURVE_METRICS:
        return pair_distance(metric, a, b, MatchConfig(**match_options), weights)
    if weights is not None or match_options:
        raise ValueError(f"weights and match options are for the curve matchers, not {metric!r}")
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
            raise ValueError(f"unknown metric {metric!r}; choose from {', '.join(METRICS)}")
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
