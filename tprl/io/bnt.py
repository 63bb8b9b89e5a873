"""Bosphorus range images (``.bnt``), read as triangle meshes.

Binary, little-endian::

    uint16 rows, uint16 cols, float64 zmin,
    uint16 n, n bytes: the name of the texture image,
    uint32 count (= 5 * rows * cols),
    float64 x[rows*cols], y[rows*cols], z[rows*cols], u[rows*cols], v[rows*cols]

``x y z`` are in millimetres; ``u v`` (the normalised image coordinates) are
not used.  A point is invalid where ``z == zmin`` (the background).  Point
``k`` is taken as grid row ``k // cols``, column ``k % cols`` (row-major);
whether the rows run top-down or bottom-up (Bosphorus' own Matlab reader
flips them for display) changes nothing here, since the triangulation only
needs the neighbours and is then oriented towards ``+z``, the sensor (see
:mod:`tprl.io.rangegrid`, which also drops triangles across depth jumps).

The database's landmark files (``.lm3``) and file names are read by
:mod:`tprl.data.bosphorus`.
"""

from __future__ import annotations

import logging
import struct

import numpy as np

from ..errors import MeshFormatError
from ..files import read_bytes
from ..mesh import FaceMesh
from .budget import check_grid
from .rangegrid import grid_mesh

__all__ = ["read_bnt"]

logger = logging.getLogger("tprl.io")

_HEADER = struct.Struct("<HHdH")
_COUNT = struct.Struct("<I")


def read_bnt(path, *, max_edge_ratio: float | None = 5.0) -> FaceMesh:
    """Read a Bosphorus ``.bnt`` range image as a triangle mesh.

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
        On a file shorter than its header says (the message gives the bytes
        expected and found), a count that is not ``5 * rows * cols``, more
        than :data:`tprl.io.budget.MAX_GRID_POINTS` points, a valid point
        beyond :data:`tprl.io.rangegrid.MAX_COORDINATE` (a damaged file), or no
        valid triangle.
    FileNotFoundError
        If ``path`` does not exist.
    """
    data = read_bytes(path)
    rows, cols, zmin, name_length = _unpack(path, data, _HEADER, 0, "header")
    at = _HEADER.size + name_length
    (count,) = _unpack(path, data, _COUNT, at, f"header (with its {name_length}-byte image name)")
    at += _COUNT.size
    if count != 5 * rows * cols:
        raise MeshFormatError(
            path, f"the header says {rows} x {cols} points but holds a value count of {count}, "
                  f"not 5 x {rows} x {cols} = {5 * rows * cols}"
        )
    expected = at + 8 * count
    if len(data) < expected:
        raise MeshFormatError(
            path, f"the file is truncated: a {rows} x {cols} grid needs {expected} bytes, "
                  f"the file has {len(data)}"
        )
    check_grid(path, rows, cols)
    if len(data) > expected:
        logger.warning("%s: %d bytes after the data are ignored", path, len(data) - expected)
    values = np.frombuffer(data, dtype="<f8", count=count, offset=at).reshape(5, rows, cols)
    P = np.ascontiguousarray(np.moveaxis(values[:3], 0, -1), dtype=np.float64)
    valid = values[2] != zmin
    del data, values  # before the mesh is built: the file may be 128 MiB
    return grid_mesh(P, valid, max_edge_ratio=max_edge_ratio, name=str(path))


def _unpack(path, data: bytes, layout: struct.Struct, at: int, what: str):
    if len(data) < at + layout.size:
        raise MeshFormatError(
            path, f"the file is truncated: its {what} needs {at + layout.size} bytes, the file has {len(data)}"
        )
    return layout.unpack_from(data, at)
