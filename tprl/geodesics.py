"""Geodesic potentials: distance from reference points to every vertex of a mesh.

The paper computes U_r(p), the geodesic distance from a reference point r to
every vertex p, with Dijkstra's algorithm on the mesh edges.  Three methods
are offered behind one entry, :func:`geodesic_distances`, and a reusable
per-mesh :class:`GeodesicSolver`:

``"dijkstra"``
    Shortest paths along mesh edges (scipy's csgraph), the paper's baseline.
    Fast, but paths are confined to edges: on a well-shaped mesh they are a
    few percent longer than the true geodesics (about 8% on a sphere).
``"heat"``
    The heat method of Crane et al. (2013), as implemented by libigl
    (``heat_geodesics_precompute`` / ``heat_geodesics_solve``): two sparse
    factorizations once per mesh, then two back-substitutions per source.
    The time step is ``t = heat_time_factor * h**2`` with ``h`` the mean edge
    length; libigl's own default is a factor of 1.
``"exact"``
    The exact polyhedral geodesics of Mitchell, Mount & Papadimitriou, as
    implemented by libigl (``exact_geodesic``).  Exact on the mesh, but takes
    seconds per source on a 10k-vertex mesh.

Sources are vertex indices, or points on the surface.  A point source is
inserted into the mesh as a new vertex (its triangle, or its edge, is split),
so every method measures from the point itself rather than from the nearest
vertex; the extra vertex is dropped from the output.  The points a solver will
be asked about (a face's landmarks) are best given when it is built
(``GeodesicSolver(V, F, points=P)``): they are inserted once, and the one
refined mesh, with its one factorization, serves every later call from any of
them.  A point not given there is inserted for its call alone, at the cost of
a new set-up (factorization) for that call.

Vertices in a connected component that holds no source cannot be reached.
By default this raises :class:`~tprl.errors.UnreachableVerticesError` rather
than returning infinities that would silently poison a sum of potentials.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from .config.geodesics import METHODS
from .errors import GeodesicError, LandmarkError, UnreachableVerticesError
from .mesh import barycentric_coordinates, connected_components, edge_lengths, mesh_edges, validate_mesh

__all__ = ["METHODS", "GeodesicSolver", "geodesic_distances", "SurfacePoints", "locate_on_surface"]

log = logging.getLogger("tprl.geodesics")


@dataclass(frozen=True)
class SurfacePoints:
    """Points located on a triangle mesh.

    Attributes
    ----------
    points : (k, 3) float64
        The closest points on the surface.
    faces : (k,) int64
        The triangle holding each point.
    barycentric : (k, 3) float64
        Barycentric coordinates of each point in its triangle.
    offsets : (k,) float64
        Distance from each query point to the surface.
    """

    points: np.ndarray
    faces: np.ndarray
    barycentric: np.ndarray
    offsets: np.ndarray


def locate_on_surface(V, F, P, *, tolerance: float | None = None, name: str = "sources"):
    """Project points onto a mesh, refusing points that are too far from it.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    P : (k, 3) float64
        Query points.
    tolerance : float, optional
        Largest accepted distance from the surface; default 2% of the
        bounding-box diagonal of ``V``.  ``np.inf`` accepts any point.
    name : str
        How to call the points in the error message.

    Returns
    -------
    SurfacePoints

    Raises
    ------
    LandmarkError
        If a point lies farther than ``tolerance`` from the surface; the
        message says which point and how far.
    """
    V, F = validate_mesh(V, F)
    P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
    if not np.isfinite(P).all():
        raise ValueError(f"{name} hold NaN or infinite coordinates")
    if tolerance is None:
        tolerance = 0.02 * float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    d2, faces, closest = igl.point_mesh_squared_distance(P, V, F)
    offsets = np.sqrt(d2)
    far = np.flatnonzero(offsets > tolerance)
    if far.size:
        i = int(far[0])
        raise LandmarkError(
            f"{name}[{i}] = {P[i].tolist()} lies {offsets[i]:.4g} from the surface "
            f"(tolerance {tolerance:.4g}); is it in the same units and pose as the mesh?"
        )
    faces = faces.astype(np.int64)
    bary = barycentric_coordinates(closest, V[F[faces, 0]], V[F[faces, 1]], V[F[faces, 2]], clip=True)
    return SurfacePoints(closest, faces, bary, offsets)


def _insert_points(V, F, located: SurfacePoints, snap: float = 1e-6):
    """Insert located points into the mesh as vertices.

    A point whose barycentric coordinate on some corner exceeds ``1 - snap``
    is that corner; one with a coordinate below ``snap`` lies on the opposite
    edge, and that edge (with both triangles beside it) is split; otherwise
    its triangle is split in three.  A split triangle keeps its row and its
    pieces are appended, so later points are found again among the pieces of
    their original triangle, without searching the whole mesh.

    Returns
    -------
    V2 : (n + r, 3) float64
    F2 : (m2, 3) int64
        The refined mesh; vertices ``0..n-1`` are the original ones.
    index : (k,) int64
        The vertex of each point in the refined mesh.
    """
    V2 = [V]
    n = len(V)
    F2 = F.copy()
    origin = np.arange(len(F))  # the input triangle each current triangle comes from
    index = np.empty(len(located.points), dtype=np.int64)
    for i, (p, face, bary) in enumerate(zip(located.points, located.faces, located.barycentric)):
        pieces = np.flatnonzero(origin == face)
        if len(pieces) > 1:  # the triangle was split by an earlier point: find the piece holding p
            P = np.concatenate(V2)
            tri = P[F2[pieces]]
            b = barycentric_coordinates(np.repeat(p[None], len(pieces), 0), tri[:, 0], tri[:, 1], tri[:, 2])
            best = int(np.argmax(b.min(axis=1)))
            face, bary = int(pieces[best]), np.clip(b[best], 0.0, 1.0) / np.clip(b[best], 0.0, 1.0).sum()
        tri = F2[face]
        corner = int(np.argmax(bary))
        if bary[corner] > 1.0 - snap:
            index[i] = tri[corner]
            continue
        new = n
        n += 1
        V2.append((bary @ np.concatenate(V2)[tri])[None, :])
        index[i] = new
        low = int(np.argmin(bary))
        if bary[low] >= snap:  # strictly inside: 1-to-3 split
            a, b_, c = tri
            F2[face] = [a, b_, new]
            F2 = np.concatenate([F2, [[b_, c, new], [c, a, new]]])
            origin = np.concatenate([origin, [origin[face]] * 2])
            continue
        # on the edge opposite corner `low`: split both triangles sharing it
        a, b_ = tri[(low + 1) % 3], tri[(low + 2) % 3]
        sharing = np.flatnonzero((F2 == a).any(axis=1) & (F2 == b_).any(axis=1))
        added, added_origin = [], []
        for s in sharing:
            t = F2[s]
            r = next(r for r in range(3) if {t[r], t[(r + 1) % 3]} == {a, b_})
            u, v, w = t[r], t[(r + 1) % 3], t[(r + 2) % 3]  # the edge is (u, v) in t's own orientation
            F2[s] = [u, new, w]
            added.append([new, v, w])
            added_origin.append(origin[s])
        F2 = np.concatenate([F2, np.array(added, dtype=np.int64)])
        origin = np.concatenate([origin, added_origin])
    return np.concatenate(V2), F2, index


class GeodesicSolver:
    """Geodesic distances on one mesh, from any number of source sets.

    The expensive set-up (the edge graph for Dijkstra, the two sparse
    factorizations for the heat method) is done once, on first use, and reused
    by every call of :meth:`distances` whose sources are vertices or points
    given in ``points``.  Those points are inserted into the mesh when the
    solver is built, so the solver works on that refined mesh (the same
    surface, more vertices) and every source, vertex or point, is measured on
    it.  A point source not in ``points`` is inserted into a copy of the
    refined mesh for its call only, which costs a set-up of its own.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles.  Every vertex must be used by some face.
    method : {"dijkstra", "heat", "exact"}
        See the module documentation.
    heat_time_factor : float
        Heat method time step, in units of the squared mean edge length.
    name : str, optional
        The mesh's name (its file), which error messages begin with.
    points : (k, 3) float array_like, optional
        Points on (or near) the surface to insert now: the point sources of
        the later calls (a face's landmarks).  A later call names them by the
        same coordinates.
    tolerance : float, optional
        Largest accepted distance of ``points`` from the surface (default 2%
        of the bounding-box diagonal).

    Attributes
    ----------
    V : (n + r, 3) float64
    F : (m2, 3) int64
        The mesh the solver works on: the input mesh with ``points`` inserted;
        its first n vertices are the input's.
    n_vertices : int
        n, the vertices of the input mesh (the columns of every result).
    setups : int
        How many set-ups (edge graphs, heat factorizations of a connected
        component) this solver has made, its own and those of the one-off
        refinements for points it was not given.

    Examples
    --------
    >>> from tprl.surfaces import icosphere
    >>> V, F = icosphere(1.0, subdivisions=3)
    >>> solver = GeodesicSolver(V, F, method="heat")
    >>> D = solver.distances([0, 5])
    >>> D.shape
    (2, 642)
    >>> bool(abs(D[0].max() - np.pi) < 0.1)   # the antipode is pi away on the unit sphere
    True

    Landmarks inserted once, then any of them as sources, on one factorization:

    >>> P = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    >>> solver = GeodesicSolver(V, F, method="heat", points=P)
    >>> D3, D1 = solver.distances(P), solver.distances(P[2])
    >>> bool(np.array_equal(D3[2], D1[0])), solver.setups
    (True, 1)
    """

    def __init__(self, V, F, *, method: str = "heat", heat_time_factor: float = 1.0, points=None,
                 tolerance: float | None = None, name: str | None = None):
        if method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
        if not (np.isfinite(heat_time_factor) and heat_time_factor > 0):
            raise ValueError(f"heat_time_factor must be a positive number, got {heat_time_factor!r}")
        V, F = validate_mesh(V, F, name=name or "mesh", allow_unreferenced=False)
        self.n_vertices = len(V)
        self.name = name
        self.method = method
        self.heat_time_factor = float(heat_time_factor)
        self._inserted = {}  # the coordinates of each point given -> its vertex in the refined mesh
        if points is not None:
            P = _points_array(points, "points")
            if len(P):
                located = locate_on_surface(V, F, P, tolerance=tolerance, name="points")
                V, F, index = _insert_points(V, F, located)
                self._inserted = {tuple(p): int(i) for p, i in zip(P.tolist(), index)}
        self.V, self.F = V, F
        self.n_components, self.labels = connected_components(F, len(V))
        self.setups = 0
        self._graph = None
        self._parts = {}  # component label -> (vertex ids, local F, heat data or None)

    def distances(self, sources, *, on_unreachable: str = "raise", tolerance: float | None = None):
        """Geodesic distance from each source to every vertex.

        Parameters
        ----------
        sources : (k,) int array_like, or (k, 3) / (3,) float array_like
            Vertex indices (an integer dtype), or points on (or near) the
            surface (a float dtype).  Points given as ``points`` when the
            solver was built (the same coordinates) reuse its set-up; any
            other point is projected onto the surface and inserted for this
            call only.
        on_unreachable : {"raise", "inf"}
            What to do when a source's connected component does not hold every
            vertex: raise :class:`~tprl.errors.UnreachableVerticesError`
            (default), or return ``np.inf`` for the unreached vertices.
        tolerance : float, optional
            For point sources not inserted when the solver was built: the
            largest accepted distance from the surface (default 2% of the
            bounding-box diagonal).

        Returns
        -------
        D : (k, n) float64
            ``D[i, p]`` is the distance from source ``i`` to vertex ``p`` of the
            input mesh.
        """
        if on_unreachable not in ("raise", "inf"):
            raise ValueError(f"on_unreachable must be 'raise' or 'inf', got {on_unreachable!r}")
        kind, src = parse_sources(sources, self.n_vertices)
        if kind == "vertices":
            D = self._vertex_distances(src)
        else:
            index = [self._inserted.get(tuple(p)) for p in src.tolist()]
            if None not in index:
                D = self._vertex_distances(np.array(index, dtype=np.int64))
            else:
                D = self._one_off_distances(src, tolerance)
        D = D[:, : self.n_vertices]
        if on_unreachable == "raise":
            _raise_if_unreachable(D, src if kind == "vertices" else None, self.name)
        return D

    def _one_off_distances(self, P, tolerance):
        """Distances from points not inserted yet: inserted into a copy of the solver's mesh, for this call."""
        located = locate_on_surface(self.V, self.F, P, tolerance=tolerance)
        V2, F2, index = _insert_points(self.V, self.F, located)
        if len(V2) == len(self.V):  # every point is a vertex already
            return self._vertex_distances(index)
        refined = GeodesicSolver(V2, F2, method=self.method, heat_time_factor=self.heat_time_factor,
                                 name=self.name)
        D = refined._vertex_distances(index)
        self.setups += refined.setups
        return D

    # -- per-method kernels ------------------------------------------------

    def _vertex_distances(self, sources):
        """Distances from vertices of the solver's mesh to all of its vertices (``len(self.V)`` columns)."""
        if self.method == "dijkstra":
            return csgraph.dijkstra(self._edge_graph(), directed=False, indices=sources)
        D = np.full((len(sources), len(self.V)), np.inf)
        for i, s in enumerate(sources):
            ids, Fc, data = self._part(self.labels[s])
            local = int(np.searchsorted(ids, s))
            if self.method == "heat":
                d = data.solve(local)
            else:
                d = igl.exact_geodesic(
                    V=np.ascontiguousarray(self.V[ids]), F=Fc,
                    VS=np.array([local], dtype=np.int64), VT=np.arange(len(ids), dtype=np.int64),
                )
            D[i, ids] = d
        return D

    def _edge_graph(self):
        if self._graph is None:
            self._graph = _edge_graph(self.V, self.F)
            self.setups += 1
        return self._graph

    def _part(self, label):
        """The connected component ``label`` as its own mesh (and its heat factorization)."""
        if label not in self._parts:
            ids = np.flatnonzero(self.labels == label)
            if self.n_components == 1:
                Fc = self.F
            else:
                local = np.full(len(self.V), -1, dtype=np.int64)
                local[ids] = np.arange(len(ids))
                Fc = np.ascontiguousarray(local[self.F[np.isin(self.F[:, 0], ids)]])
            data = None
            if self.method == "heat":
                Vc = np.ascontiguousarray(self.V[ids])
                h = float(edge_lengths(Vc, mesh_edges(Fc)).mean())
                data = _HeatFactorization.of(Vc, Fc, self.heat_time_factor * h * h, self.name)
                self.setups += 1
            self._parts[label] = (ids, Fc, data)
        return self._parts[label]

    def prefactor(self):
        """Do the set-up now (for timing, or before forking workers): the edge graph or the heat
        factorizations of every component; the exact method has none."""
        if self.method == "dijkstra":
            self._edge_graph()
        elif self.method == "heat":
            for label in range(self.n_components):
                self._part(label)
        return self


def _points_array(points, name: str) -> np.ndarray:
    """Points as a (k, 3) float64 array (a single (3,) point as one row)."""
    P = np.asarray(points, dtype=np.float64)
    if P.shape == (3,):
        P = P[None, :]
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"{name} must have shape (k, 3), got {P.shape}")
    return P


def _edge_graph(V, F):
    """The mesh's edges as a sparse graph weighted by their lengths (Dijkstra's set-up)."""
    E = mesh_edges(F)
    n = len(V)
    return sp.csr_matrix((edge_lengths(V, E), (E[:, 0], E[:, 1])), shape=(n, n))


#: Renumberings of a mesh tried when libigl's factorization fails on its own numbering.
HEAT_RENUMBERINGS = 3


@dataclass(frozen=True, eq=False)
class _HeatFactorization:
    """libigl's heat-method precomputation of one mesh, possibly of a renumbered copy of it.

    On some clean meshes (good triangles, manifold, one component: 3 of the
    2,500 built-in faces of the full protocol) libigl's factorization fails (or,
    on one of 1,300 Surrey faces, solves to NaN everywhere) for the
    mesh's own vertex numbering, and succeeds for another numbering of the
    same mesh, or after a rigid shift: a pivot that is numerically zero for
    one elimination order.  The operators do not depend on the numbering, so
    the distances of a renumbered copy are the same distances (to rounding).
    ``rank[v]`` is the position of original vertex v in the copy (None: the
    mesh as given).
    """

    data: object
    rank: np.ndarray | None

    @classmethod
    def of(cls, V, F, t: float, name: str | None = None) -> "_HeatFactorization":
        rng = np.random.default_rng(0)  # the renumberings are seeded: the same mesh gives the same distances
        error = None
        for attempt in range(1 + HEAT_RENUMBERINGS):
            order = None if attempt == 0 else rng.permutation(len(V))
            rank = None if order is None else np.argsort(order)
            Vp, Fp = (V, F) if order is None else (np.ascontiguousarray(V[order]), np.ascontiguousarray(rank[F]))
            data = igl.HeatGeodesicsData()
            try:
                igl.heat_geodesics_precompute(Vp, Fp, t, data)
            except RuntimeError as exc:
                error = exc
                continue
            # A factorization can also "succeed" and solve to NaN everywhere (seen on one of 1,300
            # Surrey faces): check one solve, and treat NaN as a failed factorization.
            if not np.isfinite(igl.heat_geodesics_solve(data, np.array([0], dtype=np.int64))).all():
                error = RuntimeError("the factorization solves to NaN")
                continue
            if order is not None:
                log.info("heat geodesics: libigl's factorization failed on the mesh's own vertex numbering; "
                         "used renumbering %d of the same mesh", attempt)
            return cls(data, rank)
        raise GeodesicError(
            f"{name + ': ' if name else ''}heat geodesics: libigl could not factorize the operators of this mesh "
            f"({len(V)} vertices, {len(F)} faces; {_degeneracy(V, F)}), with its own vertex numbering or "
            f"{HEAT_RENUMBERINGS} others: {error}; try the dijkstra or exact method")

    def solve(self, source: int) -> np.ndarray:
        """Distances from local vertex ``source`` to every vertex, in the mesh's own numbering."""
        s = source if self.rank is None else int(self.rank[source])
        d = np.maximum(igl.heat_geodesics_solve(self.data, np.array([s], dtype=np.int64)), 0.0)
        return d if self.rank is None else d[self.rank]


def _degeneracy(V, F) -> str:
    """What may make a mesh's Laplacian singular: its smallest triangle area and angle."""
    area = igl.doublearea(V, F) / 2.0
    e = [np.linalg.norm(V[F[:, (k + 1) % 3]] - V[F[:, k]], axis=1) for k in range(3)]
    with np.errstate(divide="ignore", invalid="ignore"):
        # the angle opposite each edge, by the law of cosines
        cos = [np.clip((e[(k + 1) % 3] ** 2 + e[(k + 2) % 3] ** 2 - e[k] ** 2) / (2 * e[(k + 1) % 3] * e[(k + 2) % 3]),
                       -1, 1) for k in range(3)]
    angle = np.degrees(np.nanmin(np.arccos(cos))) if len(F) else float("nan")
    return f"smallest triangle area {area.min():.3g}, smallest angle {angle:.3g} degrees"


def parse_sources(sources, n_vertices):
    """Tell vertex indices (integer dtype) from surface points (float dtype)."""
    arr = np.asarray(sources)
    if arr.size == 0:
        raise ValueError("sources is empty: give at least one vertex index or point")
    if np.issubdtype(arr.dtype, np.integer):
        idx = arr.astype(np.int64).reshape(-1)
        bad = (idx < 0) | (idx >= n_vertices)
        if bad.any():
            raise ValueError(
                f"source vertex {int(idx[bad][0])} is out of range: the mesh has {n_vertices} vertices"
            )
        return "vertices", idx
    if np.issubdtype(arr.dtype, np.floating):
        if arr.shape == (3,):
            arr = arr[None, :]
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise ValueError(
                f"point sources must have shape (k, 3), got {arr.shape}; "
                "vertex indices must have an integer dtype"
            )
        return "points", arr.astype(np.float64)
    raise TypeError(f"sources must be integer vertex indices or float points, got dtype {arr.dtype}")


def _raise_if_unreachable(D, vertices=None, name=None):
    unreached = ~np.isfinite(D)
    if not unreached.any():
        return
    i = int(np.flatnonzero(unreached.any(axis=1))[0])
    missing = np.flatnonzero(unreached[i])
    which = f"source {i}" + (f" (vertex {int(vertices[i])})" if vertices is not None else "")
    raise UnreachableVerticesError(
        f"{name + ': ' if name else ''}{missing.size} of {D.shape[1]} vertices lie in a connected component without "
        f"{which}, e.g. vertex {int(missing[0])}",
        missing,
        advice="keep only the face's component first (tprl.preprocess with keep_component='landmarks'), or pass "
               "on_unreachable='inf' to get np.inf there explicitly",
    )


def geodesic_distances(V, F, sources, *, method: str = "heat", heat_time_factor: float = 1.0,
                       on_unreachable: str = "raise", tolerance: float | None = None):
    """Geodesic distance from each source to every vertex of a mesh.

    A one-call form of :class:`GeodesicSolver`; build the solver instead when
    the same mesh is queried more than once.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    sources : (k,) int array_like, or (k, 3) float array_like
        Vertex indices, or points on the surface.
    method : {"dijkstra", "heat", "exact"}
    heat_time_factor : float
        Heat method time step in units of the squared mean edge length.
    on_unreachable : {"raise", "inf"}
    tolerance : float, optional
        Largest distance of a point source from the surface.

    Returns
    -------
    D : (k, n) float64

    Examples
    --------
    >>> from tprl.surfaces import flat_disk
    >>> V, F = flat_disk(1.0, n_vertices=500)
    >>> D = geodesic_distances(V, F, [0], method="exact")
    >>> bool(np.allclose(D[0], np.linalg.norm(V - V[0], axis=1)))
    True
    """
    solver = GeodesicSolver(V, F, method=method, heat_time_factor=heat_time_factor)
    return solver.distances(sources, on_unreachable=on_unreachable, tolerance=tolerance)
