"""STL, the triangle-soup format of 3D printers and scanners.

Binary STL is an 80-byte header, a little-endian ``uint32`` triangle count and
50 bytes per triangle (normal, three corners as float32, a ``uint16``
attribute).  ASCII STL is ``solid ... facet normal ... outer loop vertex x y z
... endloop endfacet ... endsolid``.  A file is read as binary when its size is
exactly ``84 + 50 * count`` -- some binary files begin with the word ``solid``
too, so that word alone decides nothing.

STL stores every triangle's corners separately; the reader merges corners with
exactly equal coordinates into shared vertices (in sorted order).
"""

from __future__ import annotations

import itertools
import logging
import re

import numpy as np

from ..errors import MeshFormatError
from ..files import atomic_write, read_bytes, to_floats
from ..mesh import FaceMesh
from .budget import check_triangles, check_vertices
from .checks import line_at, make_mesh, writable_mesh

__all__ = ["read_stl", "write_stl"]

logger = logging.getLogger(__name__)

_HEADER_SIZE = 84
_RECORD = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attribute", "<u2")])
_VERTEX = re.compile(rb"\bvertex\s+(\S+)\s+(\S+)\s+(\S+)", re.IGNORECASE)
_LOOP = re.compile(rb"\bouter\s+loop\b", re.IGNORECASE)
_SOLID = re.compile(rb"\s*solid", re.IGNORECASE)
_BATCH = 2**16  # 'vertex' lines parsed at a time


def read_stl(path) -> FaceMesh:
    """Read an ASCII or binary STL file as :func:`tprl.io.read_mesh` does: ``V`` holds the distinct
    corner positions, sorted, ``F`` one row per facet.  A truncated or malformed file, a NaN or
    infinite corner, no facets, or more triangles or distinct corners than :mod:`tprl.io.budget`
    allows is a MeshFormatError.
    """
    data = read_bytes(path)
    corners = None
    if len(data) >= _HEADER_SIZE:
        n = int(np.frombuffer(data, "<u4", 1, 80)[0])
        expected = _HEADER_SIZE + _RECORD.itemsize * n
        if len(data) == expected:
            corners = _binary_corners(path, data, n)
    if corners is None and _SOLID.match(data):
        corners = _ascii_corners(path, data)
    if corners is None and len(data) < _HEADER_SIZE:
        raise MeshFormatError(path, f"too short for a binary STL ({len(data)} bytes, at least {_HEADER_SIZE} "
                                    "needed) and it does not begin with 'solid'")
    if corners is None and n > 0 and len(data) > expected:
        logger.warning("%s: ignoring %d bytes after the %d triangles of the binary STL", path, len(data) - expected, n)
        corners = _binary_corners(path, data, n)
    if corners is None:
        raise MeshFormatError(path, "truncated or not an STL: it does not begin with 'solid', and read as binary STL "
                                    f"its header announces {n} triangles ({expected} bytes), but the file has "
                                    f"{len(data)} bytes")
    del data
    taken = [corners]  # a binary file's corners are a view of it: both let go once the vertices are gathered
    del corners
    return _merge_corners(path, taken)


def _binary_corners(path, data: bytes, n: int) -> np.ndarray:
    """The (n, 3, 3) float32 corners of a binary STL's n facets: a view of ``data``; NaN or infinite ones refused."""
    if n == 0:
        raise MeshFormatError(path, "the file has no faces (a binary STL with 0 triangles)")
    check_triangles(path, n, found=f"its header announces {n} triangles")
    corners = np.frombuffer(data, _RECORD, n, _HEADER_SIZE)["corners"]
    bad = ~np.isfinite(corners).all(axis=2)
    if bad.any():
        facet, corner = (int(x) for x in np.argwhere(bad)[0])
        raise MeshFormatError(path, f"facet {facet} has a NaN or infinite corner "
                                    f"{corners[facet, corner].astype(np.float64).tolist()}")
    return corners


def _ascii_corners(path, data: bytes) -> np.ndarray:
    """The (3m, 3) float64 corners of an ASCII STL's m facets, parsed a batch of them at a time."""
    first_newline = data.find(b"\n")
    body_start = first_newline + 1 if first_newline >= 0 else len(data)  # skip 'solid <name>'
    n_corners = sum(1 for _ in _VERTEX.finditer(data, body_start))
    if not n_corners:
        raise MeshFormatError(path, "the file has no faces (an ASCII STL without 'vertex' lines)")
    n_loops = sum(1 for _ in _LOOP.finditer(data, body_start))
    if n_corners != 3 * n_loops:
        raise MeshFormatError(path, f"the file has {n_loops} 'outer loop' facets but {n_corners} 'vertex' "
                                    "lines; each facet needs exactly 3")
    check_triangles(path, n_loops, found=f"the file has {n_loops} facets")
    corners, done = np.empty((n_corners, 3)), 0
    matches = _VERTEX.finditer(data, body_start)
    while batch := list(itertools.islice(matches, _BATCH)):
        tokens = [t for m in batch for t in m.groups()]
        part = corners[done:done + len(batch)]
        part.flat = to_floats(path, tokens, "vertex coordinate", locate=lambda k: line_at(data, batch[k // 3].start()))
        bad = ~np.isfinite(part).all(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise MeshFormatError(path, f"facet {(done + i) // 3} has a NaN or infinite corner {part[i].tolist()}",
                                  line=line_at(data, batch[i].start()))
        done += len(batch)
    return corners


def _merge_corners(path, taken: list) -> FaceMesh:
    """Shared vertices from corners (m, 3, 3) or (3m, 3), the one item of ``taken``: exactly equal
    coordinates become one vertex, in sorted order.

    What ``np.unique(P, axis=0, return_inverse=True)`` gives, four times faster and a column at a
    time.  The corners are taken out of the list, and let go (and with them a binary file's bytes)
    once the vertices are gathered.
    """
    corners = taken.pop()
    # x, y and z of every corner in file order, each contiguous; then the corners (a binary file) go
    columns = [np.ascontiguousarray(corners[:, :, j].reshape(-1) if corners.ndim == 3 else corners[:, j])
               for j in range(3)]
    del corners
    order = np.lexsort(columns[::-1])
    new = np.zeros(len(order), dtype=bool)  # a corner that differs from the one before it in sorted order
    new[0] = True
    for column in columns:
        sorted_column = column[order]
        new[1:] |= sorted_column[1:] != sorted_column[:-1]
        del sorted_column
    check_vertices(path, int(new.sum()), found=f"its {len(order)} corners are {int(new.sum())} distinct points")
    first = order[new]
    V = np.empty((len(first), 3))
    for j, column in enumerate(columns):
        V[:, j] = column[first]
    del columns, first
    index = np.cumsum(new, dtype=np.int64)
    index -= 1
    del new
    inverse = np.empty(len(order), dtype=np.int64)
    inverse[order] = index
    del order, index
    inverse.shape = (-1, 3)
    return make_mesh(path, V, inverse)


def write_stl(path, mesh: FaceMesh) -> None:
    """Write ``mesh`` as a binary STL file (float32 corners, facet normals; (0, 0, 0) if degenerate), atomically."""
    mesh = writable_mesh(path, mesh)
    largest = float(np.abs(mesh.V).max())
    if largest > np.finfo(np.float32).max:
        raise MeshFormatError(path, f"{mesh.name}: a coordinate of {largest:g} does not fit the float32 of STL")
    corners = mesh.V[mesh.F]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
    records = np.zeros(mesh.n_faces, dtype=_RECORD)
    records["normal"] = normals
    records["corners"] = corners
    header = b"binary STL written by tprl".ljust(80, b" ")
    with atomic_write(path) as file:
        file.write(header)
        file.write(np.array([mesh.n_faces], dtype="<u4").tobytes())
        file.write(records.tobytes())
