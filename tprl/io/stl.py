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

import logging
import re

import numpy as np

from ..errors import MeshFormatError
from ..files import atomic_write, read_bytes, to_floats
from ..mesh import FaceMesh
from .checks import line_at, make_mesh, writable_mesh

__all__ = ["read_stl", "write_stl"]

logger = logging.getLogger(__name__)

_HEADER_SIZE = 84
_RECORD = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attribute", "<u2")])
_VERTEX = re.compile(rb"\bvertex\s+(\S+)\s+(\S+)\s+(\S+)", re.IGNORECASE)
_LOOP = re.compile(rb"\bouter\s+loop\b", re.IGNORECASE)
_SOLID = re.compile(rb"\s*solid", re.IGNORECASE)


def read_stl(path) -> FaceMesh:
    """Read an ASCII or binary STL file as :func:`tprl.io.read_mesh` does: ``V`` holds the distinct
    corner positions, sorted, ``F`` one row per facet.  A truncated or malformed file, a NaN or
    infinite corner or no facets is a MeshFormatError.
    """
    data = read_bytes(path)
    if len(data) >= _HEADER_SIZE:
        n = int(np.frombuffer(data, "<u4", 1, 80)[0])
        expected = _HEADER_SIZE + _RECORD.itemsize * n
        if len(data) == expected:
            return _read_binary(path, data, n)
    if _SOLID.match(data):
        return _read_ascii(path, data)
    if len(data) < _HEADER_SIZE:
        raise MeshFormatError(path, f"too short for a binary STL ({len(data)} bytes, at least {_HEADER_SIZE} "
                                    "needed) and it does not begin with 'solid'")
    if n > 0 and len(data) > expected:
        logger.warning("%s: ignoring %d bytes after the %d triangles of the binary STL", path, len(data) - expected, n)
        return _read_binary(path, data[:expected], n)
    raise MeshFormatError(path, "truncated or not an STL: it does not begin with 'solid', and read as binary STL "
                                f"its header announces {n} triangles ({expected} bytes), but the file has "
                                f"{len(data)} bytes")


def _read_binary(path, data: bytes, n: int) -> FaceMesh:
    if n == 0:
        raise MeshFormatError(path, "the file has no faces (a binary STL with 0 triangles)")
    records = np.frombuffer(data, _RECORD, n, _HEADER_SIZE)
    corners = records["corners"].reshape(-1, 3).astype(np.float64)
    return _merge_corners(path, corners)


def _read_ascii(path, data: bytes) -> FaceMesh:
    first_newline = data.find(b"\n")
    body_start = first_newline + 1 if first_newline >= 0 else len(data)  # skip 'solid <name>'
    matches = list(_VERTEX.finditer(data, body_start))
    if not matches:
        raise MeshFormatError(path, "the file has no faces (an ASCII STL without 'vertex' lines)")
    n_loops = len(_LOOP.findall(data, body_start))
    if len(matches) != 3 * n_loops:
        raise MeshFormatError(path, f"the file has {n_loops} 'outer loop' facets but {len(matches)} 'vertex' "
                                    "lines; each facet needs exactly 3")
    tokens = [t for m in matches for t in m.groups()]
    corners = to_floats(
        path, tokens, "vertex coordinate", locate=lambda k: line_at(data, matches[k // 3].start())
    ).reshape(-1, 3)
    return _merge_corners(path, corners, locate=lambda i: line_at(data, matches[i].start()))


def _merge_corners(path, corners: np.ndarray, *, locate=None) -> FaceMesh:
    """Shared vertices from (3m, 3) corners: exactly equal coordinates become one vertex."""
    bad = ~np.isfinite(corners).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise MeshFormatError(path, f"facet {i // 3} has a NaN or infinite corner {corners[i].tolist()}",
                              line=locate(i) if locate else None)
    V, inverse = _unique_rows(corners)
    return make_mesh(path, V, inverse.reshape(-1, 3))


def _unique_rows(P: np.ndarray):
    """Distinct rows of ``P`` (k, 3), sorted, and each row's index among them.

    Gives what ``np.unique(P, axis=0, return_inverse=True)`` gives, four times faster.
    """
    order = np.lexsort((P[:, 2], P[:, 1], P[:, 0]))
    S = P[order]
    new = np.ones(len(S), dtype=bool)
    np.any(S[1:] != S[:-1], axis=1, out=new[1:])
    inverse = np.empty(len(P), dtype=np.int64)
    inverse[order] = np.cumsum(new) - 1
    return S[new], inverse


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
