"""The triangle-mesh record that travels through the pipeline, and its checks.

Every public entry of tprl that takes ``(V, F)`` validates them once with
:func:`validate_mesh`; private helpers trust what they are given.

libigl is imported by the functions that call it, not with the module: the
mesh record, the file readers (:mod:`tprl.io`) and the command line's
argument parsing do not need it (its import takes about 0.2 s).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from .config.landmarks import REFERENCE_LANDMARKS
from .errors import LandmarkError, MeshFormatError, MissingLandmarkError
from .files import show

__all__ = [
    "FaceMesh",
    "REFERENCE_LANDMARKS",
    "LANDMARK_TOLERANCE",
    "MAX_SPREAD",
    "validate_mesh",
    "validate_points",
    "check_surface",
    "landmark_tolerance",
    "check_landmarks_on_surface",
    "mesh_edges",
    "edge_lengths",
    "mean_edge_length",
    "connected_components",
    "unreferenced_vertices",
    "boundary_edges",
    "compact",
    "barycentric_coordinates",
]

#: How far from the surface of its mesh a landmark may lie, as a fraction of the bounding-box diagonal
#: of the vertices the faces use (about 5 mm on a face), or one mean edge length where that is more (a
#: mesh so coarse that its triangles cut under the annotated surface).  A landmark farther away is in
#: other units or another pose, or belongs to another scan: every landmark reader refuses it.
LANDMARK_TOLERANCE = 0.02
#: Most bounding-box diagonals, in median edge lengths, of a mesh :func:`check_surface` accepts.  A
#: scan spans a few hundred to a few thousand; a million means vertices strewn far beyond the mesh's
#: own resolution (the bytes of a binary file read in the wrong order, say), which no step can use.
MAX_SPREAD = 1e6
#: A triangle whose area is below this fraction of the squared mean edge length has no area (the
#: threshold of the pre-processing's ``DEGENERATE_AREA``, which removes such triangles).
_ZERO_AREA = 1e-8


def validate_mesh(V, F, *, name: str = "mesh", allow_unreferenced: bool = True):
    """Check a triangle mesh and return it as libigl's native arrays.

    Parameters
    ----------
    V : (n, 3) array_like of float
        Vertex positions.
    F : (m, 3) array_like of int
        Triangles, as indices into ``V``.
    name : str
        How to call the mesh in error messages (a file name, an argument name).
    allow_unreferenced : bool
        If False, vertices that no face uses are an error.

    Returns
    -------
    V : (n, 3) float64, C-contiguous
    F : (m, 3) int64, C-contiguous
        The same data; copied only when the dtype or layout had to change.

    Raises
    ------
    ValueError
        On a wrong shape, no vertices or faces, a non-finite coordinate, an
        index out of range or (with ``allow_unreferenced=False``) unused vertices.
    """
    V = np.asarray(V)
    F = np.asarray(F)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"{name}: V must have shape (n, 3), got {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"{name}: F must have shape (m, 3), got {F.shape}")
    if len(V) == 0:
        raise ValueError(f"{name}: the mesh has no vertices")
    if len(F) == 0:
        raise ValueError(f"{name}: the mesh has no faces ({len(V)} vertices, 0 triangles)")
    if not np.issubdtype(V.dtype, np.number) or np.issubdtype(V.dtype, np.complexfloating):
        raise ValueError(f"{name}: V must be real numbers, got dtype {V.dtype}")
    if not np.issubdtype(F.dtype, np.integer):
        if np.issubdtype(F.dtype, np.floating) and np.all(np.isfinite(F)) and np.all(F == np.round(F)):
            F = F.astype(np.int64)
        else:
            raise ValueError(f"{name}: F must hold integer indices, got dtype {F.dtype}")
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        rows = np.flatnonzero(bad)
        raise ValueError(
            f"{name}: {rows.size} vertices have NaN or infinite coordinates "
            f"(first at index {rows[0]}: {V[rows[0]].tolist()})"
        )
    lo, hi = F.min(), F.max()
    if lo < 0 or hi >= len(V):
        row = int(np.flatnonzero((F < 0).any(axis=1) | (F >= len(V)).any(axis=1))[0])
        raise ValueError(
            f"{name}: face indices must lie in [0, {len(V) - 1}], "
            f"face {row} is {F[row].tolist()}"
        )
    if not allow_unreferenced:
        unused = unreferenced_vertices(F, len(V))
        if unused.size:
            raise ValueError(
                f"{name}: {unused.size} vertices are used by no face "
                f"(first: {unused[:5].tolist()}); remove them first, "
                "e.g. with tprl.preprocess or FaceMesh.remove_unreferenced()"
            )
    return V, F


def validate_points(P, *, name: str = "points"):
    """Check an ``(n, 3)`` array of finite points; a single ``(3,)`` point is promoted."""
    P = np.asarray(P, dtype=np.float64)
    if P.ndim == 1 and P.shape == (3,):
        P = P[None, :]
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {P.shape}")
    if not np.isfinite(P).all():
        raise ValueError(f"{name} holds NaN or infinite coordinates")
    return np.ascontiguousarray(P)


def check_surface(V, F, *, name: str = "mesh") -> None:
    """Refuse a mesh that no step of the pipeline can work on, before a solver meets it.

    The rule: the vertices span at most :data:`MAX_SPREAD` median edge lengths, some triangle
    has an area (not every vertex on one line or one point), and some vertex lies inside the
    surface rather than on its border (one to three triangles, a strip or a fan are not a
    surface).  The coordinates are finite already (:func:`validate_mesh`).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
        As :func:`validate_mesh` returns them.
    name : str
        The mesh's file, for the message.

    Raises
    ------
    MeshFormatError
        Naming ``name`` and what is wrong.

    Examples
    --------
    >>> V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> try:
    ...     check_surface(V, np.array([[0, 1, 2]]), name="one.obj")
    ... except MeshFormatError as error:
    ...     print(error)  # doctest: +ELLIPSIS
    one.obj: every vertex of its 1 triangle lies on the border: ...
    """
    import igl

    triangles = f"{len(F)} triangle" + ("s" if len(F) > 1 else "")
    # One sort of the half-edges gives both the edges and the border (libigl's edges and
    # boundary_facets sort them once each: this is about 3 times faster on a 190,000-triangle scan).
    half = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    half = half[half[:, 0] != half[:, 1]]  # a face with a repeated vertex has no edge to itself
    keys, uses = np.unique(half[:, 0] * len(V) + half[:, 1], return_counts=True)
    E = np.column_stack([keys // len(V), keys % len(V)])
    lengths = edge_lengths(V, E)
    flat = MeshFormatError(name, f"none of its {triangles} has an area (its vertices lie on one line or coincide): "
                                 "not a surface")
    if not (lengths > 0).any():
        raise flat
    used = _used(F, len(V))
    diagonal = _diagonal(V[used])
    median = float(np.median(lengths))
    if diagonal > MAX_SPREAD * median:  # first: a few huge edges would make every triangle look flat
        raise MeshFormatError(name, f"its vertices span {diagonal:.3g} (bounding-box diagonal) with a median edge "
                                    f"of {median:.3g}: more than {MAX_SPREAD:.0e} edges across (largest coordinate "
                                    f"{np.abs(V[used]).max():.3g}); were its bytes read in the wrong order?")
    h = float(lengths.mean())
    if not (igl.doublearea(V, F) / 2.0 >= _ZERO_AREA * h * h).any():
        raise flat
    border = np.zeros(len(V), dtype=bool)
    border[E[uses == 1].ravel()] = True  # an edge of one triangle: boundary_edges' rule
    if border[used].all():
        raise MeshFormatError(name, f"every vertex of its {triangles} lies on the border: a few "
                                    "triangles, a strip or a fan, not a surface to describe")


def landmark_tolerance(V, F) -> float:
    """How far from the surface of ``(V, F)`` a landmark may lie (see :data:`LANDMARK_TOLERANCE`).

    Examples
    --------
    >>> V = np.array([[0.0, 0, 0], [100, 0, 0], [0, 100, 0], [100, 100, 0]])
    >>> round(landmark_tolerance(V, np.array([[0, 1, 2], [1, 3, 2]])), 3)  # a mean edge of 108 mm
    108.284
    """
    return max(LANDMARK_TOLERANCE * _diagonal(V[_used(F, len(V))]), mean_edge_length(V, F))


def _used(F, n_vertices) -> np.ndarray:
    """(n_vertices,) bool: the vertices some face uses."""
    used = np.zeros(n_vertices, dtype=bool)
    used[F.ravel()] = True
    return used


def _diagonal(P) -> float:
    return float(np.linalg.norm(P.max(axis=0) - P.min(axis=0)))


def check_landmarks_on_surface(V, F, points, names, *, source: str, mesh_name: str | None = None, lines=None,
                               tolerance: float | None = None) -> np.ndarray:
    """Refuse landmarks farther from the surface of ``(V, F)`` than the tolerance.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    points : (k, 3) array_like of float
        The landmarks.
    names : sequence of str
        Their names, for the message.
    source : str
        Where they come from (their file), the start of the message.
    mesh_name : str, optional
        The mesh they are checked against, named in the message when it is not ``source``.
    lines : sequence of int, optional
        The line of each landmark in ``source``.
    tolerance : float, optional
        Largest accepted distance; by default :func:`landmark_tolerance`.

    Returns
    -------
    distances : (k,) float64
        Of each landmark from the surface.

    Raises
    ------
    LandmarkError
        Naming ``source`` (and line), the first landmark too far, its distance and the tolerance.
    """
    import igl

    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(P) == 0:
        return np.zeros(0)
    default = tolerance is None
    tolerance = landmark_tolerance(V, F) if default else float(tolerance)
    squared, _, closest = igl.point_mesh_squared_distance(P, V, F)
    distances = np.sqrt(squared)
    far = np.flatnonzero(~(distances <= tolerance))
    if far.size:
        i = int(far[0])
        where = f"{source}, line {lines[i]}" if lines is not None else source
        surface = f"the surface of {mesh_name}" if mesh_name else "the surface"
        rule = f"{LANDMARK_TOLERANCE:.0%} of the bounding-box diagonal or one mean edge length; " if default else ""
        others = f"; {far.size - 1} more landmarks are too far" if far.size > 1 else ""
        if _on_border(V, F, closest[i]):
            why = ("it lies over missing surface (its nearest surface point is on the border of a hole or of "
                   "the scan): the scan has no surface there to describe it on")
        else:
            why = "are the landmarks in the mesh's units and pose?"
        raise LandmarkError(f"{where}: landmark {show(str(names[i]).encode())} is {distances[i]:.3g} from {surface}, "
                            f"more than the tolerance {tolerance:.3g} ({rule}mesh units, mm for a face){others}; "
                            f"{why}")
    return distances


def _on_border(V, F, point) -> bool:
    """Whether ``point`` (3,), a closest surface point, lies on a boundary edge of ``(V, F)``."""
    E = boundary_edges(F)
    if len(E) == 0:
        return False
    A, B = V[E[:, 0]], V[E[:, 1]]
    AB = B - A
    t = np.clip(((point - A) * AB).sum(axis=1) / np.maximum((AB * AB).sum(axis=1), 1e-300), 0.0, 1.0)
    gap = np.linalg.norm(A + t[:, None] * AB - point, axis=1).min()
    return bool(gap <= 1e-6 * max(_diagonal(V), 1e-300))


def mesh_edges(F):
    """Unique undirected edges of a triangle mesh (``igl.edges``).

    Parameters
    ----------
    F : (m, 3) int64

    Returns
    -------
    E : (e, 2) int64
        Each edge once, with ``E[:, 0] < E[:, 1]``, sorted lexicographically
        (libigl sorts by the second column: the rows are reordered so that sums
        over the edges, e.g. the mean edge length, do not depend on libigl's order).
        A face with a repeated vertex adds no edge from that vertex to itself.

    Examples
    --------
    >>> mesh_edges(np.array([[0, 1, 2], [2, 1, 3]])).tolist()
    [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3]]
    """
    import igl

    if len(F) == 0:  # libigl cannot take an empty F
        return np.zeros((0, 2), dtype=np.int64)
    return _lexicographic(igl.edges(F))


def _lexicographic(E):
    """The rows of ``E`` (e, 2) sorted by their first, then their second entry."""
    return E[np.lexsort((E[:, 1], E[:, 0]))]


def edge_lengths(V, E):
    """Euclidean lengths of edges ``E`` (e, 2) of vertices ``V`` (n, 3)."""
    return np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)


def mean_edge_length(V, F):
    """Mean length of the unique edges of ``(V, F)``."""
    return float(edge_lengths(V, mesh_edges(F)).mean())


def connected_components(F, n_vertices):
    """Label each vertex with the connected component (through faces) it belongs to (``igl.vertex_components``).

    Components are numbered in the order of their lowest vertex index;
    vertices used by no face get a component of their own.

    Returns
    -------
    n_components : int
    labels : (n_vertices,) int64

    Examples
    --------
    >>> n, labels = connected_components(np.array([[0, 1, 3], [4, 5, 6]]), 8)
    >>> n, labels.tolist()
    (4, [0, 0, 1, 0, 2, 2, 2, 3])
    """
    import igl

    # libigl labels the vertices up to max(F) (unused ones included), in index order
    labels = igl.vertex_components(F) if len(F) else np.zeros(0, dtype=np.int64)
    n = int(labels.max()) + 1 if len(labels) else 0
    tail = n_vertices - len(labels)
    return n + tail, np.concatenate([labels, np.arange(n, n + tail, dtype=np.int64)])


def unreferenced_vertices(F, n_vertices):
    """Indices of the vertices that no face uses.

    (libigl's ``remove_unreferenced`` says the same with the vertices in hand;
    this needs only their number.)
    """
    return np.flatnonzero(~_used(F, n_vertices))


def boundary_edges(F):
    """Edges used by exactly one triangle (``igl.boundary_facets``), as an (b, 2) array.

    Each row is sorted, and the rows are in lexicographic order, like
    :func:`mesh_edges`; an edge of three or more triangles is not a boundary edge.

    Examples
    --------
    >>> boundary_edges(np.array([[0, 1, 2], [2, 1, 3]])).tolist()
    [[0, 1], [0, 2], [1, 3], [2, 3]]
    """
    import igl

    return _lexicographic(np.sort(igl.boundary_facets(F)[0], axis=1))


def compact(V, F):
    """``(V, F)`` without the vertices no face uses (``igl.remove_unreferenced``), as new arrays.

    The vertices that stay keep their order.

    Returns
    -------
    V : (r, d) float64
    F : (m, 3) int64
        ``F`` renumbered.
    new_index : (n,) int64
        The new index of each old vertex, -1 for a vertex dropped.

    Examples
    --------
    >>> V = np.arange(15.0).reshape(5, 3)
    >>> W, G, new_index = compact(V, np.array([[0, 2, 4]]))
    >>> W[:, 0].tolist(), G.tolist(), new_index.tolist()
    ([0.0, 6.0, 12.0], [[0, 1, 2]], [0, -1, 1, -1, 2])
    """
    import igl

    V, F, new_index, _ = igl.remove_unreferenced(V, F)
    return V, F, new_index


def barycentric_coordinates(P, A, B, C, *, clip: bool = False):
    """Barycentric coordinates of points in triangles, rows matched (``igl.barycentric_coordinates``).

    Parameters
    ----------
    P : (k, 3) float64
        The points.
    A, B, C : (k, 3) float64
        The corners of each point's triangle.
    clip : bool
        Clip the coordinates to [0, 1] and renormalize them, for points known
        to lie in their triangle (up to rounding).  Without, a point outside its
        triangle gets a negative coordinate.

    Returns
    -------
    L : (k, 3) float64
        ``L[:, 0] A + L[:, 1] B + L[:, 2] C`` is the point (projected onto the
        triangle's plane).  A degenerate triangle (zero area, where libigl
        divides by zero) gives all the weight to its corner nearest the point.

    Examples
    --------
    >>> A, B, C = np.eye(3)[None, 0], np.eye(3)[None, 1], np.eye(3)[None, 2]
    >>> barycentric_coordinates(np.array([[0.5, 0.25, 0.25]]), A, B, C).tolist()
    [[0.5, 0.25, 0.25]]
    >>> barycentric_coordinates(np.array([[2.0, -1.0, 0.0]]), A, B, C, clip=True).tolist()
    [[1.0, 0.0, 0.0]]
    """
    import igl

    L = igl.barycentric_coordinates(P, A, B, C)
    degenerate = ~np.isfinite(L).all(axis=1)
    if degenerate.any():
        d2 = np.stack([((P[degenerate] - X[degenerate]) ** 2).sum(axis=1) for X in (A, B, C)], axis=1)
        L[degenerate] = np.eye(3)[d2.argmin(axis=1)]
    if clip:
        L = np.clip(L, 0.0, 1.0)
        L /= L.sum(axis=1, keepdims=True)
    return L


@dataclass(frozen=True, eq=False)
class FaceMesh:
    """A triangle mesh with named landmarks, as it travels through the pipeline.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions, in millimetres for faces.
    F : (m, 3) int64
        Triangles.
    landmarks : mapping of str to (3,) float64
        Named points on (or near) the surface, e.g. ``"nose_tip"``.
    name : str
        Where the mesh came from (a file path, a generator), for messages.
    synthesized : (m,) bool, optional
        The triangles that lie on surface the pre-processing synthesized
        (hole filling, :func:`tprl.preprocess.preprocess`) rather than on
        scanned surface; None when nothing was synthesized (or nothing is
        known).  The description measures how much of each curve crosses them
        (``Descriptor.radial_synthesized``, ``Descriptor.level_synthesized``).

    The arrays are validated and made read-only on construction, so a
    ``FaceMesh`` can be shared freely; every operation returns a new one.
    They are copied, unless an array is read-only already and owns its memory
    (another FaceMesh's, or a reader's that hands its arrays over): such an
    array is shared, so that a large scan is held once.
    """

    V: np.ndarray
    F: np.ndarray
    landmarks: Mapping[str, np.ndarray] = field(default_factory=dict)
    name: str = "mesh"
    synthesized: np.ndarray | None = None

    def __post_init__(self):
        V, F = validate_mesh(self.V, self.F, name=self.name)
        if V is self.V and (V.flags.writeable or V.base is not None):
            V = V.copy()
        if F is self.F and (F.flags.writeable or F.base is not None):
            F = F.copy()
        V.flags.writeable = False
        F.flags.writeable = False
        marks = {}
        for key, point in dict(self.landmarks).items():
            p = np.array(point, dtype=np.float64).reshape(-1)
            if p.shape != (3,) or not np.isfinite(p).all():
                raise ValueError(f"{self.name}: landmark {key!r} must be a finite (3,) point, got {point!r}")
            p.flags.writeable = False
            marks[str(key)] = p
        object.__setattr__(self, "V", V)
        object.__setattr__(self, "F", F)
        object.__setattr__(self, "landmarks", marks)
        if self.synthesized is not None:
            flags = np.asarray(self.synthesized)
            if flags.shape != (len(F),) or flags.dtype != bool:
                raise ValueError(f"{self.name}: synthesized must be a ({len(F)},) bool array (one flag per "
                                 f"triangle), got {flags.dtype} of shape {flags.shape}")
            flags = flags.copy()
            flags.flags.writeable = False
            object.__setattr__(self, "synthesized", flags if flags.any() else None)

    @property
    def n_vertices(self) -> int:
        return len(self.V)

    @property
    def n_faces(self) -> int:
        return len(self.F)

    def with_landmarks(self, landmarks: Mapping[str, np.ndarray]) -> "FaceMesh":
        """A copy with ``landmarks`` added to (or replacing) the existing ones."""
        merged = dict(self.landmarks)
        merged.update(landmarks)
        return FaceMesh(self.V, self.F, merged, self.name, self.synthesized)

    def landmark_points(self, names=REFERENCE_LANDMARKS) -> np.ndarray:
        """The landmarks ``names`` stacked as a (len(names), 3) array."""
        missing = [n for n in names if n not in self.landmarks]
        if missing:
            have = ", ".join(sorted(self.landmarks)) or "none"
            raise MissingLandmarkError(f"{self.name}: no landmark {missing[0]!r} (has: {have})")
        return np.stack([self.landmarks[n] for n in names])

    def landmark_vertices(self, names=REFERENCE_LANDMARKS) -> np.ndarray:
        """Index of the vertex nearest to each landmark in ``names``."""
        P = self.landmark_points(names)
        d2 = ((self.V[None, :, :] - P[:, None, :]) ** 2).sum(axis=2)
        return d2.argmin(axis=1).astype(np.int64)

    def remove_unreferenced(self) -> "FaceMesh":
        """A copy without the vertices no face uses (landmarks are kept as points)."""
        V, F, _ = compact(self.V, self.F)
        return FaceMesh(V, F, self.landmarks, self.name, self.synthesized)
