"""Triangulating a range image: the grid of 3D points a structured-light scanner returns.

Bosphorus (``.bnt``) and FRGC (``.abs``) store a face as a ``rows x cols``
grid of points, some of them invalid (background, missing data).  The mesh
is built over the valid ones:

- each grid cell whose 4 corners are valid gives 2 triangles, split along its
  shorter diagonal; a cell with 3 valid corners gives 1 triangle; cells with
  fewer give none;
- a triangle with an edge longer than ``max_edge_ratio`` times the grid
  spacing (the median length of the valid horizontal and vertical
  neighbour edges) is dropped: it bridges a depth jump (the side of the
  nose seen from the front, the border of the hair) rather than a surface.
  The default ratio, 5, keeps surfaces up to about 78 degrees from facing
  the sensor (an edge grows as 1 / cos of that angle);
- every triangle has the same winding in the grid, so the orientation is
  consistent; the whole mesh is then flipped, if needed, so that the
  area-weighted mean normal points to ``+z``, towards the sensor (both
  databases store depth growing towards the sensor).  This makes the
  result independent of whether a file stores its rows top-down or
  bottom-up;
- points that no triangle uses (invalid ones, isolated valid ones) are not
  in the mesh;
- a point marked valid with a non-finite coordinate is left out (logged); one
  beyond :data:`MAX_COORDINATE` (a kilometre, in millimetres: a damaged file,
  e.g. a flipped exponent byte) is an error naming the file, the point and
  its value.
"""

from __future__ import annotations

import logging

import numpy as np

from ..errors import MeshFormatError
from ..mesh import FaceMesh, compact

__all__ = ["MAX_COORDINATE", "grid_mesh"]

logger = logging.getLogger("tprl.io")

#: The largest coordinate of a valid point, in the grid's units (millimetres: a kilometre).  A face scan
#: spans some 300 mm; a value beyond this is a damaged file, and would overflow the triangulation's squares.
MAX_COORDINATE = 1.0e6


def grid_mesh(P, valid, *, max_edge_ratio: float | None = 5.0, name: str = "range grid") -> FaceMesh:
    """Triangulate a grid of 3D points over its valid neighbours.

    Parameters
    ----------
    P : (rows, cols, 3) array_like of float
        The points, row by row.
    valid : (rows, cols) array_like of bool
        Which points exist.  Points with a non-finite coordinate are invalid
        whatever ``valid`` says.
    max_edge_ratio : float or None
        Drop triangles with an edge longer than this many grid spacings;
        None keeps them all.
    name : str
        The mesh's name (the file it was read from), for messages.

    Returns
    -------
    mesh : FaceMesh
        ``V`` (n, 3) float64 the used points in grid order, ``F`` (m, 3)
        int64 oriented with mean normal ``+z``, named ``name``.

    Raises
    ------
    ValueError
        On wrong shapes or a non-positive ``max_edge_ratio``.
    MeshFormatError
        If no triangle can be built (fewer than 3 valid neighbouring points),
        or a valid point has a coordinate beyond :data:`MAX_COORDINATE`.

    Examples
    --------
    >>> y, x = np.mgrid[0:3, 0:4].astype(float)
    >>> P = np.stack([x, y, np.zeros_like(x)], axis=-1)
    >>> valid = np.ones((3, 4), dtype=bool); valid[0, 0] = False
    >>> mesh = grid_mesh(P, valid)
    >>> mesh.n_vertices, mesh.n_faces
    (11, 11)
    """
    P = np.asarray(P, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    if P.ndim != 3 or P.shape[2] != 3:
        raise ValueError(f"{name}: P must have shape (rows, cols, 3), got {P.shape}")
    if valid.shape != P.shape[:2]:
        raise ValueError(f"{name}: valid must have shape {P.shape[:2]}, got {valid.shape}")
    if max_edge_ratio is not None and not max_edge_ratio > 0:
        raise ValueError(f"max_edge_ratio must be positive or None, got {max_edge_ratio!r}")
    rows, cols = valid.shape
    finite = np.isfinite(P).all(axis=2)
    if (valid & ~finite).any():
        logger.warning("%s: %d points marked valid have a non-finite coordinate; they are left out", name,
                       int((valid & ~finite).sum()))
    valid = valid & finite
    far = valid & (np.abs(P) > MAX_COORDINATE).any(axis=2)
    if far.any():
        r, c = (int(k) for k in np.argwhere(far)[0])
        raise MeshFormatError(name, f"{int(far.sum())} of its {int(valid.sum())} valid points have a coordinate "
                                    f"beyond ±{MAX_COORDINATE:g} mm (e.g. row {r}, column {c}: "
                                    f"[{', '.join(f'{x:.3g}' for x in P[r, c])}]): the file is damaged; "
                                    "copy it again from the database")
    if rows < 2 or cols < 2:
        raise MeshFormatError(name, f"a {rows} x {cols} grid has no cells to triangulate")
    F = _cell_triangles(P, valid)
    if len(F) and max_edge_ratio is not None:
        F = F[_short_edges(P.reshape(-1, 3), valid, F, max_edge_ratio)]
    if len(F) == 0:
        raise MeshFormatError(
            name, f"the {rows} x {cols} grid has {int(valid.sum())} valid points but no triangle "
                  "of valid neighbours"
        )
    V = P.reshape(-1, 3)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    if np.cross(b - a, c - a).sum(axis=0)[2] < 0:
        F = F[:, [0, 2, 1]]
    V, F, _ = compact(V, F)
    return FaceMesh(V, F, name=str(name))


def _cell_triangles(P: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Triangles (into the flattened grid) of every cell with 3 or 4 valid corners.

    With a = (r, c), b = (r, c+1), c = (r+1, c), d = (r+1, c+1), every
    triangle below has the same winding in the (column, row) plane.
    """
    rows, cols = valid.shape
    r, c = np.mgrid[0 : rows - 1, 0 : cols - 1]
    a = (r * cols + c).ravel()
    b, cc, d = a + 1, a + cols, a + cols + 1
    ok = valid.ravel()
    va, vb, vc, vd = ok[a], ok[b], ok[cc], ok[d]
    n_valid = va.astype(int) + vb + vc + vd
    V = P.reshape(-1, 3)
    full = n_valid == 4
    split_ad = ((V[a] - V[d]) ** 2).sum(axis=1) <= ((V[b] - V[cc]) ** 2).sum(axis=1)
    on_ad, on_bc = full & split_ad, full & ~split_ad
    three = n_valid == 3
    parts = [
        np.stack([a, cc, d], 1)[on_ad], np.stack([a, d, b], 1)[on_ad],
        np.stack([a, cc, b], 1)[on_bc], np.stack([b, cc, d], 1)[on_bc],
        np.stack([b, cc, d], 1)[three & ~va],
        np.stack([a, cc, d], 1)[three & ~vb],
        np.stack([a, d, b], 1)[three & ~vc],
        np.stack([a, cc, b], 1)[three & ~vd],
    ]
    return np.concatenate(parts).astype(np.int64)


def _short_edges(V: np.ndarray, valid: np.ndarray, F: np.ndarray, ratio: float) -> np.ndarray:
    """Mask of the triangles whose longest edge is at most ``ratio`` grid spacings."""
    rows, cols = valid.shape
    G = V.reshape(rows, cols, 3)
    horizontal = np.linalg.norm(G[:, 1:] - G[:, :-1], axis=2)[valid[:, 1:] & valid[:, :-1]]
    vertical = np.linalg.norm(G[1:] - G[:-1], axis=2)[valid[1:] & valid[:-1]]
    spacing = np.concatenate([horizontal, vertical])
    spacing = spacing[spacing > 0]
    if spacing.size == 0:
        return np.ones(len(F), dtype=bool)
    limit = ratio * float(np.median(spacing))
    T = V[F]
    longest = np.max(np.stack([
        np.linalg.norm(T[:, 1] - T[:, 0], axis=1),
        np.linalg.norm(T[:, 2] - T[:, 1], axis=1),
        np.linalg.norm(T[:, 0] - T[:, 2], axis=1),
    ]), axis=0)
    return longest <= limit
