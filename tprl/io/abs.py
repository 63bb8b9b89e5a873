"""FRGC range images (``.abs``, and gzip-compressed ``.abs.gz``), read as triangle meshes.

::

    480 rows
    640 columns
    pixels (flag X Y Z):
    <rows*cols flags, 1 where the point is valid>
    <rows*cols X values>
    <rows*cols Y values>
    <rows*cols Z values>

in millimetres, row by row (point ``k`` is row ``k // cols``, column
``k % cols``); invalid points hold ``-999999``.  The values may be broken
into lines differently as long as there are ``4 * rows * cols`` of them.
The grid is triangulated by :func:`tprl.io.rangegrid.grid_mesh`, oriented
towards ``+z``: the scanner looks along ``-z``, so ``Z`` grows towards it.

The database's file names and its scans' reference points are read by
:mod:`tprl.data.frgc`.
"""

from __future__ import annotations

import re

import numpy as np

from ..errors import MeshFormatError
from ..files import read_bytes, show, to_floats
from ..mesh import FaceMesh
from .budget import check_grid
from .checks import token_blocks, token_line
from .rangegrid import grid_mesh

__all__ = ["read_abs"]

_ROWS = re.compile(rb"\s*(\d+)\s+rows\s*", re.IGNORECASE)
_COLUMNS = re.compile(rb"\s*(\d+)\s+columns\s*", re.IGNORECASE)
_HEADER_BYTES = 1024  # the three header lines are some 40 bytes


def read_abs(path, *, max_edge_ratio: float | None = 5.0) -> FaceMesh:
    """Read an FRGC ``.abs`` (or gzip-compressed ``.abs.gz``) range image as a triangle mesh.

    Parameters
    ----------
    path : str or path-like
    max_edge_ratio : float or None
        Triangles with an edge longer than this many grid spacings are
        dropped (see :func:`tprl.io.rangegrid.grid_mesh`).

    Returns
    -------
    mesh : FaceMesh
        ``V`` (n, 3) float64 the valid points that a triangle uses, in mm;
        ``F`` (m, 3) int64 oriented towards ``+z``; no landmarks.

    Raises
    ------
    MeshFormatError
        On a missing ``R rows`` / ``C columns`` line, a bad number, a number
        of values other than ``4 * rows * cols`` (the message gives both),
        more than :data:`tprl.io.budget.MAX_GRID_POINTS` points, or no
        valid triangle.
    FileNotFoundError
        If ``path`` does not exist.
    """
    data = read_bytes(path, gunzip=True)
    rows, cols, start = _grid_size(path, data)
    n = rows * cols
    if 2 * 4 * n - 1 <= len(data) - start:  # the file can hold the grid (else: truncated, counted below)
        check_grid(path, rows, cols)
    flags, P = _values(path, data, start, n, f"a {rows} x {cols} grid needs 4 x {n} = {4 * n} values "
                                             "(flags, X, Y, Z)")
    del data  # before the mesh is built: the text may be 128 MiB
    valid = (flags != 0).reshape(rows, cols)
    del flags
    return grid_mesh(P.reshape(rows, cols, 3), valid, max_edge_ratio=max_edge_ratio, name=str(path))


def _grid_size(path, data: bytes):
    """Rows and columns from the three header lines, and the offset of the numbers."""
    head = data[:_HEADER_BYTES].split(b"\n", 3)
    if len(head) < 4 and len(data) > _HEADER_BYTES:
        raise MeshFormatError(path, f"the first {_HEADER_BYTES} bytes hold fewer than the three header lines "
                                    "of an FRGC .abs file")
    if len(head) < 4:
        raise MeshFormatError(path, "the file is truncated: it ends within its three header lines")
    rows = _ROWS.fullmatch(head[0])
    cols = _COLUMNS.fullmatch(head[1])
    if rows is None:
        raise MeshFormatError(path, "the first line must be '<R> rows'; not an FRGC .abs file", line=1)
    if cols is None:
        raise MeshFormatError(path, "the second line must be '<C> columns'", line=2)
    for line, (match, what) in enumerate([(rows, "rows"), (cols, "columns")], 1):
        if len(match.group(1)) > 9:
            raise MeshFormatError(path, f"{show(match.group(1), 12)} {what}: too many for a range image", line=line)
    return int(rows.group(1)), int(cols.group(1)), sum(len(h) + 1 for h in head[:3])


def _values(path, data: bytes, start: int, n: int, needs: str):
    """The ``4 * n`` numbers of ``data[start:]``, parsed a block at a time: the flags (n,) and X Y Z (n, 3).

    Only one block's tokens exist as Python objects at any time, and the result
    is allocated only if the file is long enough to hold ``4 * n`` numbers (two
    bytes each at least), so a header that announces a huge grid costs nothing.
    """
    count = 4 * n
    fits = 2 * count - 1 <= len(data) - start
    flags, P = np.empty(n if fits else 0), np.empty((n if fits else 0, 3))
    planes = (flags, P[:, 0], P[:, 1], P[:, 2])  # value k goes to plane k // n, at k % n
    found = 0
    for pos, end, tokens in token_blocks(data, start, len(data)):
        take = tokens[:max(count - found, 0) if fits else 0]
        if take:
            values = to_floats(path, take, "values", locate=lambda k: token_line(data, pos, end, k))
            at = found
            while at < found + len(take):
                plane, offset = divmod(at, n)
                size = min(n - offset, found + len(take) - at)
                planes[plane][offset:offset + size] = values[at - found:at - found + size]
                at += size
        found += len(tokens)
    if found != count:
        raise MeshFormatError(path, f"{needs}, the file holds {found}" + (" (truncated)" if found < count else ""))
    return flags, P
