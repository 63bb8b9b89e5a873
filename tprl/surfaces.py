"""Built-in analytic test surfaces, whose geodesic distances are known.

These are the surfaces the tests and the geodesics cross-check use: a sphere
(geodesics are great-circle arcs), a flat irregular disk (geodesics are
straight segments) and a bumpy disk (a face-sized open surface for the
pre-processing tests).  All are deterministic for a given ``seed``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay

__all__ = ["icosphere", "flat_disk", "bumpy_disk", "great_circle_distances"]


def icosphere(radius: float = 1.0, *, subdivisions: int = 4):
    """A sphere meshed by subdividing an icosahedron.

    Parameters
    ----------
    radius : float
        Sphere radius.
    subdivisions : int
        Number of 1-to-4 subdivisions; the vertex count is ``10 * 4**s + 2``
        (5 gives 10,242 vertices).

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64
        Outward-oriented triangles.

    Examples
    --------
    >>> V, F = icosphere(2.0, subdivisions=1)
    >>> V.shape, F.shape
    ((42, 3), (80, 3))
    >>> bool(np.allclose(np.linalg.norm(V, axis=1), 2.0))
    True
    """
    if subdivisions < 0 or int(subdivisions) != subdivisions:
        raise ValueError(f"subdivisions must be a non-negative integer, got {subdivisions!r}")
    if not radius > 0:
        raise ValueError(f"radius must be positive, got {radius!r}")
    t = (1.0 + 5.0**0.5) / 2.0
    V = np.array(
        [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0],
         [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
         [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=np.float64)
    F = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
         [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
         [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
         [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], dtype=np.int64)
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    for _ in range(int(subdivisions)):
        V, F = _subdivide_on_sphere(V, F)
    return np.ascontiguousarray(V * radius), F


def _subdivide_on_sphere(V, F):
    """One 1-to-4 split, new vertices projected back onto the unit sphere."""
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    E.sort(axis=1)
    uniq, inverse = np.unique(E, axis=0, return_inverse=True)
    mid = V[uniq[:, 0]] + V[uniq[:, 1]]
    mid /= np.linalg.norm(mid, axis=1, keepdims=True)
    m = inverse.reshape(3, -1).T + len(V)  # midpoints of edges 01, 12, 20 of each face
    a, b, c = F.T
    ab, bc, ca = m.T
    F_new = np.concatenate([
        np.stack([a, ab, ca], 1), np.stack([ab, b, bc], 1),
        np.stack([ca, bc, c], 1), np.stack([ab, bc, ca], 1)])
    return np.concatenate([V, mid]), F_new


def great_circle_distances(V, source, radius: float):
    """Exact geodesic distance on a sphere of ``radius`` from point ``source`` to each row of ``V``."""
    u = V / np.linalg.norm(V, axis=1, keepdims=True)
    s = np.asarray(source, dtype=np.float64)
    s = s / np.linalg.norm(s)
    return radius * np.arccos(np.clip(u @ s, -1.0, 1.0))


def flat_disk(radius: float = 1.0, *, n_vertices: int = 4000, seed: int = 0):
    """An irregular Delaunay triangulation of a disk in the plane ``z = 0``.

    The interior points are jittered on a hexagonal lattice (irregular, but
    without slivers); the boundary is a regular polygon.

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64
        Triangles oriented with normal ``+z``.
    """
    if n_vertices < 10:
        raise ValueError(f"n_vertices must be at least 10, got {n_vertices}")
    rng = np.random.default_rng(seed)
    n_boundary = max(8, int(round(2 * np.pi * np.sqrt(n_vertices / np.pi))))
    n_inner = n_vertices - n_boundary
    h = np.sqrt(np.pi * radius**2 / n_inner * 2 / np.sqrt(3))  # hexagonal lattice spacing
    k = int(np.ceil(radius / h)) + 1
    i, j = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1))
    x = (i + 0.5 * (j % 2)).ravel() * h
    y = j.ravel() * h * np.sqrt(3) / 2
    P = np.stack([x, y], 1) + rng.uniform(-0.25, 0.25, size=(x.size, 2)) * h
    P = P[np.linalg.norm(P, axis=1) < radius - 0.5 * h]
    theta = np.linspace(0, 2 * np.pi, n_boundary, endpoint=False)
    P = np.concatenate([P, radius * np.stack([np.cos(theta), np.sin(theta)], 1)])
    F = Delaunay(P).simplices.astype(np.int64)
    a, b, c = P[F[:, 0]], P[F[:, 1]], P[F[:, 2]]
    flip = ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])) < 0
    F[flip] = F[flip][:, [0, 2, 1]]
    V = np.concatenate([P, np.zeros((len(P), 1))], axis=1)
    return np.ascontiguousarray(V), np.ascontiguousarray(F)


def bumpy_disk(radius: float = 60.0, *, n_vertices: int = 4000, bump: float = 8.0, seed: int = 0):
    """A face-sized open surface: the flat disk lifted by a dome and smooth bumps.

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64
    """
    V, F = flat_disk(radius, n_vertices=n_vertices, seed=seed)
    x, y = V[:, 0] / radius, V[:, 1] / radius
    z = bump * (2.0 * (1 - x**2 - y**2) + 0.5 * np.sin(3 * np.pi * x) * np.cos(2 * np.pi * y))
    V[:, 2] = z
    return V, F
