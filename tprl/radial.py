"""The centre C_e, the radial frame and the radial curves (the paper's Section 4).

``C_e`` is the centroid of the level-0 set of the three-polar potential (the
vertices within ``eps`` of its minimum), moved onto the surface.  The radial
curves are the sections of the face by half-planes through ``C_e`` that turn
around an axis normal to the face, at angles ``2 pi j / M``.

The frame is built from the three reference points alone, so that the
representation needs no pose normalization and is invariant under rigid
motions (:func:`radial_frame`):

- the **axis** is the normal of the reference-point triangle, oriented out of
  the face: ``(r3 - r1) x (r2 - r1)`` with r1 the right eye outer corner, r2
  the left one and r3 the nose tip (in right-handed coordinates this points
  from the face towards the viewer);
- the **up** direction, angle 0, points from ``C_e`` towards the midpoint of
  the eye corners, projected onto the plane normal to the axis;
- angles grow from up towards ``side = axis x up`` (the subject's right side
  for an upright face in right-handed coordinates).

A radial curve can be extracted two ways: the paper's *band* of vertices
within ``eps_p`` of the half-plane (:func:`radial_band`), or the exact section
of the mesh, a polyline from ``C_e`` outwards (:func:`radial_curves`).
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from .errors import TprlError
from .mesh import barycentric_coordinates, boundary_edges

__all__ = [
    "RadialFrame",
    "radial_frame",
    "surface_normal",
    "level_zero_center",
    "radial_band",
    "RadialCurves",
    "radial_curves",
    "section_segments",
]


@dataclass(frozen=True)
class RadialFrame:
    """An orthonormal frame around ``C_e``.

    Attributes
    ----------
    center : (3,) float64
        ``C_e``, on the surface.
    axis : (3,) float64
        Unit normal to the face, out of it; every cutting half-plane contains it.
    up : (3,) float64
        Unit direction of angle 0 (towards the eyes), orthogonal to ``axis``.
    side : (3,) float64
        ``axis x up``, the direction of angle ``pi / 2``.
    """

    center: np.ndarray
    axis: np.ndarray
    up: np.ndarray
    side: np.ndarray

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3) rotation whose rows are ``up``, ``side``, ``axis``."""
        return np.stack([self.up, self.side, self.axis])

    def directions(self, angles):
        """In-plane direction ``d(theta) = cos(theta) up + sin(theta) side`` of each half-plane, (M, 3)."""
        angles = np.asarray(angles, dtype=np.float64)
        return np.cos(angles)[:, None] * self.up + np.sin(angles)[:, None] * self.side

    def normals(self, angles):
        """Unit normal ``axis x d(theta)`` of each cutting plane, (M, 3)."""
        angles = np.asarray(angles, dtype=np.float64)
        return np.cos(angles)[:, None] * self.side - np.sin(angles)[:, None] * self.up


def surface_normal(V, center, reference_normal, radius: float):
    """Normal of the surface around ``center``: the least-variance direction of the vertices within ``radius``.

    Found by principal component analysis, so it does not depend on how the
    triangles are oriented; its sign is chosen to agree with ``reference_normal``.
    """
    near = V[np.linalg.norm(V - center, axis=1) <= radius]
    if len(near) < 3:
        raise TprlError(f"fewer than 3 vertices within {radius:.3g} of C_e: cannot estimate the surface normal")
    X = near - near.mean(axis=0)
    normal = np.linalg.eigh(X.T @ X)[1][:, 0]
    return normal if normal @ reference_normal >= 0 else -normal


def radial_frame(center, reference_points, *, axis=None, up_from=None, name: str = "reference points"):
    """The radial frame of a face from ``C_e`` and the three reference points.

    Parameters
    ----------
    center : (3,) float64
        ``C_e``.
    reference_points : (3, 3) float64
        Right eye outer corner, left eye outer corner, nose tip (rows).
    axis : (3,) float64, optional
        Use this axis instead of the normal of the reference-point triangle
        (e.g. :func:`surface_normal` at ``C_e``); it is normalized, and must
        not be parallel to the direction of the eye-corner midpoint.
    up_from : (3,) float64, optional
        The point "up" starts from, towards the eye-corner midpoint; ``C_e``
        by default (the design's).  When C_e lies near the eye line (a
        potential of the eye corners alone), the nose tip gives a
        well-conditioned direction instead.

    Returns
    -------
    RadialFrame

    Raises
    ------
    TprlError
        If the reference points coincide or are collinear (no normal), or if
        ``C_e`` lies on the axis through the eye-corner midpoint (no up direction).
    """
    R = np.asarray(reference_points, dtype=np.float64)
    if R.shape != (3, 3) or not np.isfinite(R).all():
        raise ValueError(f"{name} must be a finite (3, 3) array (right eye, left eye, nose tip), got {R.shape}")
    c = np.asarray(center, dtype=np.float64)
    r1, r2, r3 = R
    scale = max(np.linalg.norm(r2 - r1), np.linalg.norm(r3 - r1), np.linalg.norm(r3 - r2))
    sides = [np.linalg.norm(r2 - r1), np.linalg.norm(r3 - r1), np.linalg.norm(r3 - r2)]
    if min(sides) <= 1e-9 * max(scale, 1e-300):
        pair = ["right eye / left eye", "right eye / nose tip", "left eye / nose tip"][int(np.argmin(sides))]
        raise TprlError(f"{name}: two reference points coincide ({pair}); no radial frame can be built")
    normal = np.cross(r3 - r1, r2 - r1)
    if np.linalg.norm(normal) <= 1e-6 * scale**2:
        raise TprlError(f"{name}: the reference points are collinear; their triangle has no normal for the radial axis")
    if axis is None:
        axis = normal / np.linalg.norm(normal)
    else:
        given = np.asarray(axis, dtype=np.float64)
        if given.shape != (3,) or not np.isfinite(given).all() or np.linalg.norm(given) == 0:
            raise ValueError(f"axis must be a finite non-zero (3,) vector, got {axis!r}")
        axis = given / np.linalg.norm(given)
    up = 0.5 * (r1 + r2) - (c if up_from is None else np.asarray(up_from, dtype=np.float64))
    up = up - (up @ axis) * axis
    if np.linalg.norm(up) <= 1e-9 * scale:
        raise TprlError(f"{name}: C_e lies on the axis through the eye-corner midpoint; no 'up' direction")
    up = up / np.linalg.norm(up)
    return RadialFrame(c, axis, up, np.cross(axis, up))


#: Smallest barycentric coordinate of C_e in its triangle (see :func:`level_zero_center`).
_CENTER_MARGIN = 0.05
#: A barycentric coordinate below this puts a point on the opposite edge (or on a vertex, two of them).
_ON_EDGE = 1e-6


def level_zero_center(V, F, U3, eps: float, *, boundary_vertices=None):
    """``C_e``: the centroid of the level-0 set ``{p : U3(p) <= min U3 + eps}``, moved onto the surface.

    Returns
    -------
    center : (3,) float64
        The closest surface point to the centroid.
    face : int
        The triangle holding it.
    barycentric : (3,) float64
        Its barycentric coordinates, each kept at least 0.05: the centre lies
        well inside its triangle (it moves by at most a twentieth of an edge),
        so that every cutting plane crosses that triangle in a segment long
        enough to tell its outward end reliably.

    boundary_vertices : (b,) int64, optional
        The mesh's boundary vertices, if already known.

    Raises
    ------
    TprlError
        If the level-0 set touches the mesh boundary (the minimum of the
        potential lies on the border: wrong reference points, or a face cut
        too tightly).
    """
    zero = np.flatnonzero(U3 <= U3.min() + eps)
    if boundary_vertices is None:
        boundary_vertices = np.unique(boundary_edges(F))
    on_border = np.intersect1d(zero, boundary_vertices)
    if on_border.size:
        raise TprlError(
            f"the level-0 set of the potential ({zero.size} vertices within eps={eps:.3g} of its minimum) "
            f"touches the mesh boundary at vertex {int(on_border[0])}; check the reference points "
            "(are they on this face?) or crop less"
        )
    centroid = V[zero].mean(axis=0)
    # The closest surface point is searched among the triangles near the level-0 set
    # (those with a vertex below min + 3 eps), not the whole mesh: same answer, no tree to build.
    near = np.flatnonzero((U3[F] <= U3.min() + 3 * eps).any(axis=1))
    _, faces, closest = igl.point_mesh_squared_distance(centroid[None, :], V, F[near])
    face = int(near[faces[0]])
    bary = _barycentric_in(closest[0], V[F[face]])
    on = bary > _ON_EDGE
    if not on.all():
        # the closest point is on an edge or a vertex, shared by several triangles: which one libigl
        # returns depends on rounding (on the pose), so take the lowest-numbered of them instead
        shared = F[face][on]
        candidates = near[np.isin(F[near], shared).sum(axis=1) == len(shared)]
        face = int(candidates.min())
        bary = _barycentric_in(closest[0], V[F[face]])
    bary = np.maximum(bary, _CENTER_MARGIN)
    bary /= bary.sum()
    return bary @ V[F[face]], face, bary


def _barycentric_in(p, triangle):
    """Barycentric coordinates (3,) of a point ``p`` (3,) in its ``triangle`` (3, 3), clipped to it."""
    return barycentric_coordinates(p[None, :], *triangle[:, None, :], clip=True)[0]


def radial_band(V, frame: RadialFrame, angles, eps_p: float):
    """The paper's radial curves on a mesh: which vertices lie within ``eps_p`` of the half-plane at each angle.

    The half-plane at angle ``theta`` holds the axis and the direction
    ``d(theta)``; a vertex is in its band if its distance to the plane is at
    most ``eps_p`` and it lies on the ray's side (``d . (p - C_e) > 0``).

    Parameters
    ----------
    V : (n, 3) float64
    frame : RadialFrame
    angles : float or (M,) float64
    eps_p : float

    Returns
    -------
    inside : (n,) bool for one angle, (M, n) bool for M angles

    Examples
    --------
    >>> frame = RadialFrame(np.zeros(3), np.array([0.0, 0, 1]), np.array([0.0, 1, 0]), np.array([-1.0, 0, 0]))
    >>> V = np.array([[0.0, 5, 0], [0.0, -5, 0], [-5.0, 0, 0], [0.5, 5, 0]])
    >>> radial_band(V, frame, [0.0, np.pi / 2], 0.1).astype(int).tolist()
    [[1, 0, 0, 0], [0, 0, 1, 0]]
    """
    angles = np.asarray(angles, dtype=np.float64)
    flat = angles.reshape(-1)
    X = V - frame.center
    inside = (np.abs(X @ frame.normals(flat).T) <= eps_p) & (X @ frame.directions(flat).T > 0)  # (n, M)
    return inside.T.reshape(angles.shape + (len(V),))


@dataclass(frozen=True)
class RadialCurves:
    """The exact radial curves of a face, as polylines from ``C_e`` outwards.

    Attributes
    ----------
    angles : (M,) float64
    points : tuple of M (p_j, 3) float64 arrays
        Polyline ``j``, starting at ``C_e``, in order along the curve.
    values : tuple of M (p_j,) float64 arrays
        The potential interpolated at each polyline point.
    arc_length : tuple of M (p_j,) float64 arrays
        Distance along the curve from ``C_e``.
    """

    angles: np.ndarray
    points: tuple
    values: tuple
    arc_length: tuple


def radial_curves(V, F, U, frame: RadialFrame, angles, start_face: int):
    """The exact sections of the mesh by the half-planes at ``angles``, traced from ``C_e``.

    Every plane section is computed for all triangles at once
    (:func:`section_segments`, the segments of :func:`tprl.levels.zero_crossing_segments`
    found without testing every plane against every triangle); the piece
    that starts at ``C_e`` on the ray's side is then ordered by arc length
    with one graph search (scipy's Dijkstra from the M starts at once), so no
    Python loop runs over triangles.  Other pieces of the section (the
    surface folding back across the plane elsewhere) are not reachable from
    ``C_e`` and are left out.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    U : (n,) float64
        A potential to interpolate along the curves (e.g. ``U3``).
    frame : RadialFrame
    angles : (M,) float64
    start_face : int
        The triangle holding ``C_e`` (from :func:`level_zero_center`).

    Returns
    -------
    RadialCurves
    """
    angles = np.asarray(angles, dtype=np.float64)
    M = len(angles)
    normals = frame.normals(angles)
    directions = frame.directions(angles)
    S = normals @ (V - frame.center).T  # (M, n) signed distance to each plane
    points, edges, plane, face, weights = section_segments(V, F, S)

    # The segment in C_e's triangle is replaced by C_e -> its end on the ray's side.
    in_start = face == start_face
    start_seg = np.full(M, -1, dtype=np.int64)
    start_seg[plane[in_start]] = np.flatnonzero(in_start)
    keep = ~in_start

    # nodes: one per (plane, mesh edge) crossing point, numbered in that order, then one start node per plane;
    # a node's point is the one its last segment end computed (the two triangles on an edge round differently)
    n = int(V.shape[0])
    keys = (plane[:, None] * n + edges[..., 0]) * n + edges[..., 1]  # (s, 2)
    uniq, node = np.unique(keys.reshape(-1), return_inverse=True)
    node = node.reshape(-1, 2)
    n_nodes = len(uniq)
    last_end = np.empty(n_nodes, dtype=np.int64)
    last_end[node.reshape(-1)] = np.arange(node.size)

    for_plane = np.flatnonzero(start_seg >= 0)
    segs = start_seg[for_plane]
    ray_side = np.einsum("sej,sj->se", points[segs] - frame.center, directions[for_plane])
    end = np.argmax(ray_side, axis=1)
    start_nodes = n_nodes + np.arange(len(for_plane))
    rows = np.concatenate([node[keep, 0], start_nodes])
    cols = np.concatenate([node[keep, 1], node[segs, end]])
    step = points[:, 1] - points[:, 0]
    # segment lengths summed left to right, as np.linalg.norm(step, axis=1) does here, but several times faster
    length = np.sqrt(step[:, 0] * step[:, 0] + step[:, 1] * step[:, 1] + step[:, 2] * step[:, 2])
    lengths = np.concatenate([length[keep], np.linalg.norm(points[segs, end] - frame.center, axis=1)])
    total = n_nodes + len(for_plane)
    # tiny floor: csgraph drops explicit zero weights (a section through a vertex has zero-length links)
    G = sp.csr_matrix((np.maximum(lengths, 1e-300), (rows, cols)), shape=(total, total))
    dist = csgraph.dijkstra(G, directed=False, indices=start_nodes, min_only=True)[:n_nodes]

    # the nodes reached, plane by plane (the numbering's order), each plane's from C_e outwards (ties: by number)
    reached = np.flatnonzero(np.isfinite(dist))
    bounds = np.searchsorted(uniq[reached] // (n * n), np.arange(M + 1)).tolist()
    for a, b in zip(bounds[:-1], bounds[1:]):
        reached[a:b] = reached[a:b][np.argsort(dist[reached[a:b]], kind="stable")]
    ends = last_end[reached]
    curve_points = np.take(points.reshape(-1, 3), ends, axis=0)
    curve_edges = np.take(edges.reshape(-1, 2), ends, axis=0)
    curve_weights = np.take(weights.reshape(-1), ends)
    curve_values = (1.0 - curve_weights) * U[curve_edges[:, 0]] + curve_weights * U[curve_edges[:, 1]]
    curve_arc = dist[reached]
    start_value = float(_value_at(frame.center, V, F, U, start_face))
    out_points, out_values, out_arc = [], [], []
    for a, b in zip(bounds[:-1], bounds[1:]):
        out_points.append(np.concatenate([frame.center[None, :], curve_points[a:b]]))
        out_values.append(np.concatenate([[start_value], curve_values[a:b]]))
        out_arc.append(np.concatenate([[0.0], curve_arc[a:b]]))
    return RadialCurves(angles, tuple(out_points), tuple(out_values), tuple(out_arc))


#: For the sides (bit 0, 1, 2 set when corner 0, 1, 2 is positive) of a crossed triangle: its lone corner.
_LONE_CORNER = np.array([0, 0, 1, 2, 2, 1, 0, 0])
#: The corners of a triangle turned to start at corner 0, 1 or 2.
_TURNED = np.array([[0, 1, 2], [1, 2, 0], [2, 0, 1]])


def section_segments(V, F, S):
    """:func:`tprl.levels.zero_crossing_segments` for fields that each change sign on few triangles (plane sections).

    The same segments in the same order, to the last bit, found without
    testing every field on every triangle: the signs of a vertex for all M
    fields are the bits of 64-bit words, so one XOR per triangle finds every
    field that crosses it, and only the crossing (field, triangle) pairs are
    interpolated.  (The 36 radial planes of a face cross a fifth of its
    triangles, most of them once.)

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    S : (M, n) float64
        M scalar fields on the vertices; a vertex at exactly zero counts as positive.

    Returns
    -------
    points, edges, field, face, weights
        As :func:`tprl.levels.zero_crossing_segments`.

    Examples
    --------
    >>> V = np.array([[0.0, 0, 0], [2, 0, 0], [0, 2, 0]])
    >>> points, edges, field, face, weights = section_segments(V, np.array([[0, 1, 2]]), np.array([[-1.0, 1, 3]]))
    >>> points.tolist(), edges.tolist(), weights.tolist()
    ([[[1.0, 0.0, 0.0], [0.0, 0.5, 0.0]]], [[[0, 1], [0, 2]]], [[0.5, 0.25]])
    """
    M, n = S.shape
    positive = np.zeros((n, 64 * -(-M // 64)), dtype=bool)
    positive[:, :M] = S.T >= 0
    words = np.packbits(positive, axis=1, bitorder="little").view("<u8")  # (n, W): bit j is the sign for field j
    # (np.take rather than fancy indexing throughout: the same values, gathered several times faster)
    corners = np.take(words, F, axis=0)  # (m, 3, W)
    differs = (corners[:, 0] ^ corners[:, 1]) | (corners[:, 0] ^ corners[:, 2])
    crossed = np.flatnonzero(differs.any(axis=1))
    bits = np.unpackbits(np.take(differs, crossed, axis=0).view(np.uint8).T, axis=0, count=M, bitorder="little")
    pair = np.flatnonzero(bits.view(bool))  # (M, c) bits: by field, then triangle
    field = pair // len(crossed)
    face = np.take(crossed, pair - field * len(crossed))
    s = len(face)
    # corner k of pair i at k s + i in `corner` and `value`; then turned to put the lone corner first
    corner = np.take(F, face, axis=0).T.reshape(-1)
    value = np.take(S, np.tile(field * n, 3) + corner)
    side = value >= 0
    lone = np.take(_LONE_CORNER, side[:s] + 2 * side[s:2 * s] + 4 * side[2 * s:])
    turned = [np.take(_TURNED[:, k], lone) * s + np.arange(s) for k in range(3)]
    i0, i1, i2 = (np.take(corner, t) for t in turned)
    s0, s1, s2 = (np.take(value, t) for t in turned)
    # zero_crossing_segments's arithmetic, operation for operation, on the coordinates one at a time
    VT = np.ascontiguousarray(V.T)
    X0 = np.take(VT, i0, axis=1)
    points = np.empty((s, 2, 3))
    edges = np.empty((s, 2, 2), dtype=np.int64)
    weights = np.empty((s, 2))
    for e, (i, si) in enumerate([(i1, s1), (i2, s2)]):
        w = s0 / (s0 - si)  # from i0 towards i
        points[:, e] = (X0 + w * (np.take(VT, i, axis=1) - X0)).T
        edges[:, e, 0] = lo = np.minimum(i0, i)
        edges[:, e, 1] = np.maximum(i0, i)
        weights[:, e] = np.where(lo == i0, w, 1.0 - w)
    return points, edges, field, face, weights


def _value_at(p, V, F, U, face):
    return _barycentric_in(p, V[F[face]]) @ U[F[face]]
