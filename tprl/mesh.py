"""The triangle-mesh record that travels through the pipeline, and its checks.

Every public entry of tprl that takes ``(V, F)`` validates them once with
:func:`validate_mesh`; private helpers trust what they are given.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from .errors import MissingLandmarkError

__all__ = [
    "FaceMesh",
    "REFERENCE_LANDMARKS",
    "validate_mesh",
    "validate_points",
    "mesh_edges",
    "edge_lengths",
    "mean_edge_length",
    "connected_components",
    "unreferenced_vertices",
    "boundary_edges",
]

#: Names of the paper's three reference points, in the order the CLI and the
#: landmark files use: right eye outer corner, left eye outer corner, nose tip.
REFERENCE_LANDMARKS = ("right_eye_outer", "left_eye_outer", "nose_tip")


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


def mesh_edges(F):
    """Unique undirected edges of a triangle mesh.

    Parameters
    ----------
    F : (m, 3) int64

    Returns
    -------
    E : (e, 2) int64
        Each edge once, with ``E[:, 0] < E[:, 1]``, sorted lexicographically.
    """
    return _unique_edges(F)[0]


def _unique_edges(F):
    """Unique sorted edges and how many triangles use each (1-D keys: much faster than axis=0)."""
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    E.sort(axis=1)
    n = np.int64(E.max()) + 1
    keys, counts = np.unique(E[:, 0] * n + E[:, 1], return_counts=True)
    return np.stack([keys // n, keys % n], axis=1), counts


def edge_lengths(V, E):
    """Euclidean lengths of edges ``E`` (e, 2) of vertices ``V`` (n, 3)."""
    return np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)


def mean_edge_length(V, F):
    """Mean length of the unique edges of ``(V, F)``."""
    return float(edge_lengths(V, mesh_edges(F)).mean())


def connected_components(F, n_vertices):
    """Label each vertex with the connected component (through faces) it belongs to.

    Vertices used by no face get a component of their own.

    Returns
    -------
    n_components : int
    labels : (n_vertices,) int64
    """
    E = mesh_edges(F)
    A = sp.coo_matrix(
        (np.ones(len(E), dtype=np.int8), (E[:, 0], E[:, 1])), shape=(n_vertices, n_vertices)
    )
    n, labels = csgraph.connected_components(A, directed=False)
    return int(n), labels.astype(np.int64)


def unreferenced_vertices(F, n_vertices):
    """Indices of the vertices that no face uses."""
    used = np.zeros(n_vertices, dtype=bool)
    used[F.ravel()] = True
    return np.flatnonzero(~used)


def boundary_edges(F):
    """Edges used by exactly one triangle, as an (b, 2) array (sorted vertex pairs)."""
    E, counts = _unique_edges(F)
    return E[counts == 1]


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

    The arrays are validated and made read-only on construction, so a
    ``FaceMesh`` can be shared freely; every operation returns a new one.
    """

    V: np.ndarray
    F: np.ndarray
    landmarks: Mapping[str, np.ndarray] = field(default_factory=dict)
    name: str = "mesh"

    def __post_init__(self):
        V, F = validate_mesh(self.V, self.F, name=self.name)
        if V is self.V:
            V = V.copy()
        if F is self.F:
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
        return FaceMesh(self.V, self.F, merged, self.name)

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
        used = np.zeros(self.n_vertices, dtype=bool)
        used[self.F.ravel()] = True
        new_index = np.cumsum(used) - 1
        return FaceMesh(self.V[used], new_index[self.F], self.landmarks, self.name)
