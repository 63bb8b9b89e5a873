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
from .checks import token_line
from .rangegrid import grid_mesh

__all__ = ["read_abs"]

_ROWS = re.compile(rb"\s*(\d+)\s+rows\s*", re.IGNORECASE)
_COLUMNS = re.compile(rb"\s*(\d+)\s+columns\s*", re.IGNORECASE)
_HEADER_BYTES = 1024  # the three header lines are some 40 bytes
_STEP = 2**20  # bytes of numbers parsed at a time
_SPACE = re.compile(rb"\s")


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
        or no valid triangle.
    FileNotFoundError
        If ``path`` does not exist.
    """
    data = read_bytes(path, gunzip=True)
    rows, cols, start = _grid_size(path, data)
    n = rows * cols
    values = _values(path, data, start, 4 * n, f"a {rows} x {cols} grid needs 4 x {n} = {4 * n} values "
                                               "(flags, X, Y, Z)").reshape(4, rows, cols)
    valid = values[0] != 0
    P = np.ascontiguousarray(np.moveaxis(values[1:], 0, -1))
    return grid_mesh(P, valid, max_edge_ratio=max_edge_ratio, name=str(path))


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


def _values(path, data: bytes, start: int, count: int, needs: str) -> np.ndarray:
    """The ``count`` numbers of ``data[start:]``, parsed a step at a time.

    Only one step's tokens exist as Python objects at any time, and the result
    is allocated only if the file is long enough to hold ``count`` numbers (two
    bytes each at least), so a header that announces a huge grid costs nothing.
    """
    values = np.empty(count if 2 * count - 1 <= len(data) - start else 0)
    found, pos = 0, start
    while pos < len(data):
        space = _SPACE.search(data, min(pos + _STEP, len(data)))
        end = space.start() if space else len(data)
        tokens = data[pos:end].split()
        take = tokens[:max(values.size - found, 0)]
        if take:
            values[found:found + len(take)] = to_floats(path, take, "values",
                                                        locate=lambda k: token_line(data, pos, end, k))
        found, pos = found + len(tokens), end
    if found != count:
        raise MeshFormatError(path, f"{needs}, the file holds {found}" + (" (truncated)" if found < count else ""))
    return values
