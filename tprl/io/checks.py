"""What every reader and writer shares: locating lines, fan triangulation, and
the checks that turn parsed arrays into a :class:`~tprl.mesh.FaceMesh` (or
refuse to write an invalid one).  Every reading failure is a
:class:`~tprl.errors.MeshFormatError` naming the file and, where known, the line.
"""

from __future__ import annotations

import logging
import re
from typing import Optional

import numpy as np

from ..errors import MeshFormatError
from ..files import Locator
from ..mesh import FaceMesh

__all__ = ["line_at", "token_line", "content_rows", "check_polygon_sizes", "fan_triangulate",
           "make_mesh", "writable_mesh"]

logger = logging.getLogger("tprl.io")

_TOKEN = re.compile(rb"[^\s,]+")


def line_at(data: bytes, pos: int) -> int:
    """The 1-based line number of byte ``pos`` of ``data``."""
    return data.count(b"\n", 0, pos) + 1


def token_line(data: bytes, start: int, end: int, k: int) -> int:
    """The line of the ``k``-th token (0-based, separated by white space or commas) of ``data[start:end]``."""
    for i, match in enumerate(_TOKEN.finditer(data, start, end)):
        if i == k:
            return line_at(data, match.start())
    return line_at(data, end)


def content_rows(data: bytes) -> list:
    """(line number, tokens) of every line that is not blank or a ``#`` comment."""
    rows = []
    for lineno, raw in enumerate(data.splitlines(), 1):
        tokens = raw.split(b"#", 1)[0].split() if b"#" in raw else raw.split()
        if tokens:
            rows.append((lineno, tokens))
    return rows


def check_polygon_sizes(path, counts: np.ndarray, *, locate: Locator = None) -> None:
    """Every polygon must have at least 3 corners."""
    small = np.flatnonzero(counts < 3)
    if small.size:
        k = int(small[0])
        raise MeshFormatError(path, f"face {k} has {int(counts[k])} vertices; a face needs at least 3",
                              line=locate(k) if locate else None)


def fan_triangulate(counts: np.ndarray, flat: np.ndarray):
    """Split polygons into triangle fans ``(p0, p_j, p_j+1)``, ``j = 1 .. c-2``, around their first corner.

    ``counts`` (k,) gives each polygon's number of corners (all at least 3), ``flat``
    (sum(counts),) their corners one after the other.  Returns ``F`` (t, 3) int64 and the
    polygon (t,) each triangle comes from.
    """
    counts = np.asarray(counts, dtype=np.int64)
    flat = np.asarray(flat, dtype=np.int64)
    if counts.size and np.all(counts == 3):
        return flat.reshape(-1, 3).copy(), np.arange(counts.size, dtype=np.int64)
    n_tri = counts - 2
    polygon = np.repeat(np.arange(counts.size, dtype=np.int64), n_tri)
    j = np.arange(polygon.size, dtype=np.int64) - (np.cumsum(n_tri) - n_tri)[polygon] + 1
    start = (np.cumsum(counts) - counts)[polygon]
    return np.stack([flat[start], flat[start + j], flat[start + j + 1]], axis=1), polygon


def make_mesh(path, V, F, *, polygon: Optional[np.ndarray] = None, index_base: int = 0,
              locate_vertex: Locator = None, locate_face: Locator = None) -> FaceMesh:
    """Check ``V`` (n, 3) and 0-based triangles ``F`` (t, 3) read from ``path``; the FaceMesh named ``str(path)``.

    For messages: ``polygon`` (t,) is the file's face each triangle comes from, ``index_base`` 1
    when the file numbers vertices from 1 (OBJ), ``locate_vertex`` / ``locate_face`` give lines.
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    n = len(V)
    if n == 0:
        raise MeshFormatError(path, "the file has no vertices")
    if len(F) == 0:
        raise MeshFormatError(path, f"the file has no faces (only {n} vertices)")
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise MeshFormatError(
            path, f"vertex {i + index_base} has a NaN or infinite coordinate {V[i].tolist()} "
                  f"({int(bad.sum())} such vertices)", line=locate_vertex(i) if locate_vertex else None)
    outside = (F < 0) | (F >= n)
    if outside.any():
        row, col = (int(x) for x in np.argwhere(outside)[0])
        face = int(polygon[row]) if polygon is not None else row
        raise MeshFormatError(
            path, f"face {face} refers to vertex {int(F[row, col]) + index_base}, but the file has "
                  f"{n} vertices (valid indices {index_base} to {n - 1 + index_base})",
            line=locate_face(face) if locate_face else None)
    mesh = FaceMesh(V, F, name=str(path))
    logger.debug("read %s: %d vertices, %d triangles", path, mesh.n_vertices, mesh.n_faces)
    return mesh


def writable_mesh(path, mesh, F=None) -> FaceMesh:
    """``mesh`` (a FaceMesh, or ``V`` with ``F``) as a validated FaceMesh (named ``str(path)`` if built here).

    A ``TypeError`` for a FaceMesh with ``F`` or ``V`` without it, a ``ValueError`` for an invalid mesh.
    """
    if isinstance(mesh, FaceMesh):
        if F is not None:
            raise TypeError("pass either a FaceMesh or V and F, not a FaceMesh and F")
        return mesh
    if F is None:
        raise TypeError(f"expected a FaceMesh, or V and F; got {type(mesh).__name__} without F")
    return FaceMesh(mesh, F, name=str(path))
