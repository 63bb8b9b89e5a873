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

Memory: a grid of more than :data:`tprl.io.budget.MAX_GRID_POINTS` points is
refused before anything is built; the triangles are built from the cells that
have them (never an array of every cell's candidate triangles), and the edge
lengths and orientation are measured a block of triangles at a time, so that
beyond the grid and the mesh itself a few tens of MB are allocated at a time.
"""

from __future__ import annotations

import logging

import numpy as np

from ..errors import MeshFormatError
from ..mesh import FaceMesh
from . import budget

__all__ = ["MAX_COORDINATE", "grid_mesh"]

logger = logging.getLogger("tprl.io")

#: The largest coordinate of a valid point, in the grid's units (millimetres: a kilometre).  A face scan
#: spans some 300 mm; a value beyond this is a damaged file, and would overflow the triangulation's squares.
MAX_COORDINATE = 1.0e6

_BLOCK = 2**18  # cells or triangles measured at a time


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
        If the grid has more than :data:`tprl.io.budget.MAX_GRID_POINTS`
        points, no triangle can be built (fewer than 3 valid neighbouring
        points), or a valid point has a coordinate beyond :data:`MAX_COORDINATE`.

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
    budget.check_grid(name, rows, cols)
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
    V = P.reshape(-1, 3)
    F = _cell_triangles(V, valid)
    if len(F) and max_edge_ratio is not None:
        F = _kept(F, _short_edges(P, valid, V, F, max_edge_ratio))
    if len(F) == 0:
        raise MeshFormatError(
            name, f"the {rows} x {cols} grid has {int(valid.sum())} valid points but no triangle "
                  "of valid neighbours"
        )
    if _normal_z(V, F) < 0:
        F[:, [1, 2]] = F[:, [2, 1]]
    V, F = _compact(V, F)
    V.flags.writeable = F.flags.writeable = False  # handed over to the mesh, not copied
    return FaceMesh(V, F, name=str(name))


def _blocks(n: int):
    """Slices of ``range(n)``, :data:`_BLOCK` at a time."""
    for start in range(0, n, _BLOCK):
        yield slice(start, min(start + _BLOCK, n))


def _cell_triangles(V: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Triangles (into the flattened grid ``V``) of every cell with 3 or 4 valid corners.

    With a = (r, c), b = (r, c+1), c = (r+1, c), d = (r+1, c+1), every
    triangle below has the same winding in the (column, row) plane.  The
    triangles come in eight groups, each in cell order: a full cell split along
    a-d gives (a, c, d) and (a, d, b), along b-c (a, c, b) and (b, c, d); a cell
    without d, c, b or a gives the triangle of the other three.
    """
    rows, cols = valid.shape
    n_valid = valid[:-1, :-1].astype(np.uint8)
    n_valid += valid[:-1, 1:]
    n_valid += valid[1:, :-1]
    n_valid += valid[1:, 1:]
    full = _corner_a(np.flatnonzero(n_valid == 4), cols)
    split_ad = np.empty(full.size, dtype=bool)
    for part in _blocks(full.size):  # along the shorter diagonal
        a = full[part]
        split_ad[part] = ((V[a] - V[a + cols + 1]) ** 2).sum(axis=1) <= ((V[a + 1] - V[a + cols]) ** 2).sum(axis=1)
    on_ad, on_bc = full[split_ad], full[~split_ad]
    del full, split_ad
    three = n_valid == 3
    del n_valid
    missing = [_corner_a(np.flatnonzero(three & ~corner), cols)
               for corner in (valid[:-1, :-1], valid[:-1, 1:], valid[1:, :-1], valid[1:, 1:])]
    del three
    a, b, c, d = 0, 1, cols, cols + 1  # offsets of the corners from a
    groups = [(on_ad, (a, c, d)), (on_ad, (a, d, b)), (on_bc, (a, c, b)), (on_bc, (b, c, d)),
              (missing[0], (b, c, d)), (missing[1], (a, c, d)), (missing[2], (a, d, b)), (missing[3], (a, c, b))]
    F = np.empty((sum(len(cells) for cells, _ in groups), 3), dtype=np.int64)
    at = 0
    for cells, offsets in groups:
        for k, offset in enumerate(offsets):
            np.add(cells, offset, out=F[at:at + len(cells), k])
        at += len(cells)
    return F


def _corner_a(cells: np.ndarray, cols: int) -> np.ndarray:
    """The grid index of corner a of each cell (cells numbered row by row over the (rows-1) x (cols-1) cells)."""
    return cells + cells // (cols - 1)


def _short_edges(P: np.ndarray, valid: np.ndarray, V: np.ndarray, F: np.ndarray, ratio: float) -> np.ndarray:
    """Mask of the triangles whose longest edge is at most ``ratio`` grid spacings."""
    spacing = np.empty(int(np.count_nonzero(valid[:, 1:] & valid[:, :-1]))
                       + int(np.count_nonzero(valid[1:] & valid[:-1])))
    at, step = 0, max(1, _BLOCK // P.shape[1])
    for r in range(0, P.shape[0], step):  # the valid horizontal and vertical neighbour edges, some rows at a time
        G, ok = P[r:r + step + 1], valid[r:r + step + 1]
        for lengths in (np.linalg.norm(G[:step, 1:] - G[:step, :-1], axis=2)[ok[:step, 1:] & ok[:step, :-1]],
                        np.linalg.norm(G[1:] - G[:-1], axis=2)[ok[1:] & ok[:-1]]):
            lengths = lengths[lengths > 0]
            spacing[at:at + lengths.size] = lengths
            at += lengths.size
    if at == 0:
        return np.ones(len(F), dtype=bool)
    limit = ratio * float(np.median(spacing[:at], overwrite_input=True))
    del spacing
    keep = np.empty(len(F), dtype=bool)
    for part in _blocks(len(F)):
        T = V[F[part]]
        longest = np.max(np.stack([
            np.linalg.norm(T[:, 1] - T[:, 0], axis=1),
            np.linalg.norm(T[:, 2] - T[:, 1], axis=1),
            np.linalg.norm(T[:, 0] - T[:, 2], axis=1),
        ]), axis=0)
        keep[part] = longest <= limit
    return keep


def _kept(F: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """The rows of ``F`` where ``keep``, moved to its start in place a block at a time (no second ``F``)."""
    at = 0
    for part in _blocks(len(F)):
        rows = F[part][keep[part]]
        F[at:at + len(rows)] = rows
        at += len(rows)
    F.resize((at, 3), refcheck=False)
    return F


def _normal_z(V: np.ndarray, F: np.ndarray) -> float:
    """The z component of the sum of the triangles' cross products (twice their area-weighted normal),
    added up in triangle order."""
    total = 0.0
    for part in _blocks(len(F)):
        a, b, c = (V[F[part, k]] for k in range(3))
        u, w = b - a, c - a
        z = u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0]
        z[0] += total
        total = float(np.cumsum(z)[-1])
    return total


def _compact(V: np.ndarray, F: np.ndarray):
    """The points that a triangle uses, in grid order, and ``F`` renumbered (in place) to them.

    What :func:`tprl.mesh.compact` gives, without a copy of ``F`` (libigl's copies both).
    """
    used = np.zeros(len(V), dtype=bool)
    used[F.ravel()] = True
    new_index = np.cumsum(used, dtype=np.int64)
    new_index -= 1
    for part in _blocks(len(F)):
        F[part] = new_index[F[part]]
    return V[used], F
