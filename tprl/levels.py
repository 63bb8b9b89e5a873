"""Three-polar potential and its level curves (the paper's Section 3).

With ``U_r`` the geodesic potential of reference point ``r``, the three-polar
potential is ``U3 = U_r1 + U_r2 + U_r3``.  Its level curves are taken at the
values ``lambda_k = U3* + k / K * (alpha_K - U3*)``, ``k = 1..K``, where
``U3* = min U3`` (level 0 is the minimum itself, a point, so it carries no
curve).  Three choices of ``alpha_K`` are offered (:func:`level_values`):

``"max"``
    The paper's literal choice, the maximum of ``U3`` on the mesh.  The outer
    levels then pass only through the far corners of the face, and most radial
    curves leave the mesh before reaching them.
``"boundary"``
    The lowest ``U3`` on the mesh boundary.  Every level is then a closed curve
    around the minimum that stays on the face (the last one touches the border
    at one point), so every (level, angle) pair can be found.
a number (mm)
    An absolute span: ``alpha_K = U3* + span``.  The same levels on every face,
    so level ``k`` means the same geodesic size across faces.

A level curve can be extracted two ways: the paper's *band* of vertices
``{p : |U3(p) - lambda| <= eps}`` (:func:`level_band`), or the exact curve of
the piecewise-linear ``U3`` by linear interpolation along triangle edges
(:func:`level_curves`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import check_count
from .errors import TprlError
from .mesh import boundary_edges

__all__ = [
    "three_polar_potential",
    "LevelValues",
    "level_values",
    "level_band",
    "level_segments",
    "zero_crossing_segments",
    "level_curves",
    "chain_segments",
]


def three_polar_potential(U):
    """Sum of the geodesic potentials of the reference points.

    Parameters
    ----------
    U : (r, n) float64
        ``U[i]`` is the geodesic distance from reference point ``i`` to every vertex.

    Returns
    -------
    U3 : (n,) float64

    Examples
    --------
    >>> three_polar_potential(np.array([[0.0, 1.0], [2.0, 0.0], [1.0, 1.0]]))
    array([3., 2.])
    """
    U = np.asarray(U, dtype=np.float64)
    if U.ndim != 2 or U.shape[0] == 0:
        raise ValueError(f"U must have shape (r, n) with r >= 1, got {U.shape}")
    if not np.isfinite(U).all():
        raise ValueError("U holds NaN or infinite distances: is every vertex reachable from every reference point?")
    return U.sum(axis=0)


@dataclass(frozen=True)
class LevelValues:
    """The level values of a potential.

    Attributes
    ----------
    values : (K,) float64
        ``lambda_1 .. lambda_K`` (level 0, the minimum, is ``minimum``).
    minimum : float
        ``U3*``, the minimum of the potential.
    alpha : float
        ``alpha_K``, the last level value.
    alpha_choice : str
        ``"max"``, ``"boundary"`` or ``"span"``.
    """

    values: np.ndarray
    minimum: float
    alpha: float
    alpha_choice: str


def level_values(U3, F, *, levels: int = 20, alpha="boundary", boundary_vertices=None):
    """The K level values ``lambda_k = U3* + k/K (alpha_K - U3*)``, ``k = 1..K``.

    Parameters
    ----------
    U3 : (n,) float64
        The potential on the vertices.
    F : (m, 3) int64
        Triangles (to find the boundary, for ``alpha="boundary"``).
    levels : int
        K, the number of level curves (1 to 1000).
    alpha : {"max", "boundary"} or float
        How ``alpha_K`` is chosen; a number is a span above ``U3*`` (see the
        module documentation).
    boundary_vertices : (b,) int64, optional
        The mesh's boundary vertices, if already known.

    Returns
    -------
    LevelValues
    """
    levels = check_count("levels", levels, 1, 1000)
    U3 = np.asarray(U3, dtype=np.float64)
    minimum = float(U3.min())
    if isinstance(alpha, str):
        if alpha == "max":
            top = float(U3.max())
        elif alpha == "boundary":
            if boundary_vertices is None:
                boundary_vertices = np.unique(boundary_edges(F))
            if len(boundary_vertices) == 0:
                raise TprlError("alpha='boundary' needs a mesh with a boundary; this one is closed (use 'max' or a span)")
            top = float(U3[boundary_vertices].min())
        else:
            raise ValueError(f"alpha must be 'max', 'boundary' or a span in mesh units, got {alpha!r}")
        choice = alpha
    else:
        span = float(alpha)
        if not (np.isfinite(span) and span > 0):
            raise ValueError(f"an alpha span must be a positive number, got {alpha!r}")
        top, choice = minimum + span, "span"
    if not top > minimum:
        raise TprlError(
            f"alpha_K ({choice}) = {top:.4g} is not above the minimum of the potential {minimum:.4g}: "
            "the minimum lies on the mesh boundary"
        )
    values = minimum + np.arange(1, levels + 1) / levels * (top - minimum)
    return LevelValues(values, minimum, top, choice)


def level_band(U3, values, eps: float):
    """The paper's level sets on a mesh: which vertices have ``|U3 - lambda| <= eps``, for each value ``lambda``.

    Parameters
    ----------
    U3 : (n,) float64
        The potential at the vertices.
    values : float or (K,) float64
        The level values.
    eps : float
        Half-width of the band.

    Returns
    -------
    inside : (n,) bool for one value, (K, n) bool for K values

    Examples
    --------
    >>> level_band(np.array([0.0, 1.0, 2.0, 3.0]), [1.0, 2.5], 0.5).astype(int).tolist()
    [[0, 1, 0, 0], [0, 0, 1, 1]]
    """
    values = np.asarray(values, dtype=np.float64)
    return np.abs(np.asarray(U3) - values[..., None]) <= eps


def level_segments(V, F, U3, values):
    """The exact level curves of the piecewise-linear potential, as segments.

    In every triangle where ``U3 - lambda`` changes sign, the level set is a
    segment between two points found by linear interpolation along the edges.
    Vectorized over triangles and levels.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    U3 : (n,) float64
    values : (K,) float64

    Returns
    -------
    points : (s, 2, 3) float64
        The two ends of each segment.
    edges : (s, 2, 2) int64
        For each end, the mesh edge (sorted vertex pair) it lies on.
    level : (s,) int64
        Index into ``values`` of each segment's level.
    """
    values = np.atleast_1d(np.asarray(values, dtype=np.float64))
    points, edges, level, _, _ = zero_crossing_segments(V, F, U3[None, :] - values[:, None])
    return points, edges, level


def zero_crossing_segments(V, F, S):
    """Where each of several piecewise-linear fields crosses zero, as segments.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    S : (K, n) float64
        K scalar fields on the vertices.  A vertex at exactly zero counts as
        positive, a consistent tie-break so that no segment is lost or doubled.

    Returns
    -------
    points : (s, 2, 3) float64
        The two ends of each segment (linear interpolation along the edges).
    edges : (s, 2, 2) int64
        The mesh edge (sorted vertex pair) each end lies on.
    field : (s,) int64
        Which field the segment belongs to.
    face : (s,) int64
        The triangle holding it.
    weights : (s, 2) float64
        For each end, the interpolation weight ``w`` along its edge
        ``(e0, e1)``: the end is ``(1 - w) V[e0] + w V[e1]``.
    """
    positive = (S >= 0)[:, F]  # (K, m, 3) bool: gather booleans, not floats
    n_pos = positive[..., 0].view(np.int8) + positive[..., 1].view(np.int8) + positive[..., 2].view(np.int8)
    k, t = np.nonzero((n_pos == 1) | (n_pos == 2))
    p = positive[k, t]
    lone = np.where(n_pos[k, t] == 1, np.argmax(p, axis=1), np.argmin(p, axis=1))
    tri = F[t]
    rows = np.arange(len(t))
    i0 = tri[rows, lone]
    ends, edges, weights = [], [], []
    for step in (1, 2):
        i1 = tri[rows, (lone + step) % 3]
        s0, s1 = S[k, i0], S[k, i1]
        w = s0 / (s0 - s1)  # from i0 towards i1
        ends.append(V[i0] + w[:, None] * (V[i1] - V[i0]))
        lo = np.minimum(i0, i1)
        edges.append(np.stack([lo, np.maximum(i0, i1)], 1))
        weights.append(np.where(lo == i0, w, 1.0 - w))
    return (np.stack(ends, 1), np.stack(edges, 1), k.astype(np.int64), t.astype(np.int64),
            np.stack(weights, 1))


def chain_segments(points, edges):
    """Join segments that share an end (a mesh edge) into polylines.

    Parameters
    ----------
    points : (s, 2, 3) float64
    edges : (s, 2, 2) int64
        The mesh edge each end lies on; two segments meet where they share one.

    Returns
    -------
    list of (p, 3) float64
        One polyline per connected chain; a closed curve repeats its first point at the end.
    """
    s = len(points)
    if s == 0:
        return []
    n = int(edges.max()) + 1
    keys = (edges[..., 0] * n + edges[..., 1]).reshape(-1)  # end j of segment i at 2*i + j
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    partner = np.full(2 * s, -1, dtype=np.int64)
    same = np.flatnonzero(sorted_keys[1:] == sorted_keys[:-1])
    partner[order[same]] = order[same + 1]
    partner[order[same + 1]] = order[same]
    used = np.zeros(s, dtype=bool)
    polylines = []
    ends = partner.tolist()
    flat = points.reshape(-1, 3)
    # start from open ends first, then from whatever is left (closed loops)
    starts = [e for e in range(2 * s) if ends[e] < 0] + list(range(0, 2 * s, 2))
    for start in starts:
        seg = start // 2
        if used[seg]:
            continue
        chain = [start]
        end = start
        while True:
            seg = end // 2
            used[seg] = True
            other = end ^ 1
            chain.append(other)
            nxt = ends[other]
            if nxt < 0 or used[nxt // 2]:
                break
            end = nxt
        polylines.append(flat[chain])  # the start, then the far end of each segment in turn
    return polylines



def level_curves(V, F, U3, values):
    """The exact level curves as polylines, one list per level value.

    Returns
    -------
    list (len(values)) of list of (p, 3) float64
    """
    points, edges, level = level_segments(V, F, U3, values)
    return [chain_segments(points[level == k], edges[level == k]) for k in range(len(np.atleast_1d(values)))]
